import json
import math

import jsonschema
import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from fleet import keys
from fleet import messages as m
from fleet.mcaplog import McapLogger, ned_to_enu_pose, read_metadata, read_topic
from fleet.schemas import SCHEMAS, message_schema
from tests.fleet.test_messages import SAMPLES
from vehicles.frames import rzyx

FLEET = "f1"
SCENARIO = 'name = "two abreast"\nduration = 3.0\n'
IDS = ("leader", "auv1")


def state(vid, k, t):
    x = np.zeros(15)
    x[0:6] = [10.0 * t, 5.0 + (vid == "auv1"), 2.0, 0.01, 0.02, 0.3]
    return m.decode(m.encode_state(vid, k, t, x))


def others():
    """One decoded message of every other kind, on its key."""
    msgs = {kind: m.decode(m.encode(kind, **fields)) for kind, fields in SAMPLES.items() if kind != "state"}
    by_kind = {"plan": keys.plan(FLEET, "leader"), "cmd": keys.cmd(FLEET, "auv1"),
               "status": keys.status(FLEET, "auv1"), "health": keys.health(FLEET, "auv1"),
               "nav": keys.nav(FLEET, "auv1"), "formation": keys.formation(FLEET),
               "formation_request": keys.formation_request(FLEET), "clock": keys.clock(FLEET),
               "control": keys.control(FLEET), "packet": keys.packet(FLEET, "auv1"), "link": keys.link(FLEET)}
    return [(by_kind[kind], msg) for kind, msg in msgs.items()]


@pytest.fixture
def log_path(tmp_path):
    path = tmp_path / "run.mcap"
    with McapLogger(path, FLEET, SCENARIO, "two abreast", scene_period_s=1.0) as log:
        for k in range(31):  # 0 to 3 s at 10 Hz
            t = k / 10
            for vid in IDS:
                log.log(keys.state(FLEET, vid), state(vid, k, t), t)
        for key, msg in others():
            log.log(key, msg, 3.0)
        counts = dict(log.counts)
        log.close({"ok": True, "rms_error_m": {"auv1": 0.4}, "note": "fine"})
    assert counts[keys.state(FLEET, "leader")] == 31 and counts["/tf"] == 62
    return path


def test_every_message_matches_its_channel_schema(log_path):
    seen = {}
    with open(log_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 31 * 2 * 2 + len(SAMPLES) - 1 + 5  # states, /tf, others, /scene
        last_time = {}
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert json.loads(schema.data) == SCHEMAS[schema.name]
            jsonschema.validate(json.loads(message.data), json.loads(schema.data),
                                cls=jsonschema.Draft202012Validator)
            assert message.log_time == message.publish_time >= last_time.get(channel.id, 0)
            last_time[channel.id] = message.log_time
            seen[channel.topic] = schema.name
    assert seen == {
        keys.state(FLEET, "leader"): "auvfleet.state", keys.state(FLEET, "auv1"): "auvfleet.state",
        keys.plan(FLEET, "leader"): "auvfleet.plan", keys.cmd(FLEET, "auv1"): "auvfleet.cmd",
        keys.status(FLEET, "auv1"): "auvfleet.status", keys.health(FLEET, "auv1"): "auvfleet.health",
        keys.nav(FLEET, "auv1"): "auvfleet.nav", keys.formation(FLEET): "auvfleet.formation",
        keys.formation_request(FLEET): "auvfleet.formation_request",
        keys.clock(FLEET): "auvfleet.clock", keys.control(FLEET): "auvfleet.control",
        keys.packet(FLEET, "auv1"): "auvfleet.packet", keys.link(FLEET): "auvfleet.link",
        "/tf": "foxglove.FrameTransform", "/scene": "foxglove.SceneUpdate"}
    assert len(summary.schemas) == len(SAMPLES) + 2  # one schema per kind, not per topic


def test_contract_fields_and_sim_time_base(log_path):
    states = read_topic(log_path, keys.state(FLEET, "auv1"))
    assert [s["t"] for s in states] == [k / 10 for k in range(31)]
    assert states[10]["eta"] == [10.0, 6.0, 2.0, 0.01, 0.02, 0.3] and len(states[10]["nu"]) == 6
    with open(log_path, "rb") as f:
        times = [msg.log_time for _, _, msg in make_reader(f).iter_messages(topics=[keys.state(FLEET, "auv1")])]
    assert times == [round(k / 10 * 1e9) for k in range(31)]
    (formation,) = read_topic(log_path, keys.formation(FLEET))
    assert formation["phases"][1] == {"t": 120.0, "offsets": {"auv1": [-20.0, 0.0, 2.0], "auv2": [-10.0, 0.0, 0.0]}}
    (status,) = read_topic(log_path, keys.status(FLEET, "auv1"))
    assert status["t"] == 0.5 and status["solve_ms"] == 3.2


def test_foxglove_topics(log_path):
    tf = read_topic(log_path, "/tf")
    assert [(x["parent_frame_id"], x["child_frame_id"]) for x in tf[:2]] == [("world", "leader"), ("world", "auv1")]
    assert tf[21]["translation"] == {"x": 6.0, "y": 10.0, "z": -2.0}  # auv1 at t = 1 s: ENU from NED (10, 6, 2)
    assert tf[21]["timestamp"] == {"sec": 1, "nsec": 0}
    scenes = read_topic(log_path, "/scene")
    # leader appears, auv1 appears, then once a second of simulation time: t = 1, 2, 3 s
    assert [len(s["entities"]) for s in scenes] == [1, 2, 2, 2, 2]
    entity = scenes[-1]["entities"][1]
    assert entity["frame_id"] == entity["id"] == "auv1" and entity["frame_locked"]
    hull, nose = entity["cylinders"]
    assert hull["size"]["x"] == hull["size"]["y"] == 0.19
    assert hull["size"]["z"] + nose["size"]["z"] == pytest.approx(1.6)
    assert nose["pose"]["position"]["x"] > 0 > hull["pose"]["position"]["x"]  # nose forward


def test_attachment_and_metadata(log_path):
    with open(log_path, "rb") as f:
        (attachment,) = list(make_reader(f).iter_attachments())
    assert attachment.name == "scenario.toml" and attachment.media_type == "application/toml"
    assert attachment.data.decode() == SCENARIO
    meta = read_metadata(log_path)
    assert meta["run"]["fleet"] == FLEET and meta["run"]["scenario"] == "two abreast"
    assert meta["run"]["software_version"]
    summary = meta["summary"]
    assert summary["ok"] == "true" and summary["note"] == "fine"
    assert json.loads(summary["rms_error_m"]) == {"auv1": 0.4}
    assert json.loads(summary["logged_messages"])["/tf"] == 62


def rotation(q):
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_ned_to_enu_conversion():
    ned_to_enu = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    frd_to_flu = np.diag([1.0, -1, -1])
    rng = np.random.default_rng(3)
    for _ in range(50):
        eta = np.concatenate([rng.normal(0, 50, 3), rng.uniform(-1.2, 1.2, 2), rng.uniform(-math.pi, math.pi, 1)])
        translation, q = ned_to_enu_pose(eta)
        assert [translation["x"], translation["y"], translation["z"]] == [eta[1], eta[0], -eta[2]]
        expected = ned_to_enu @ rzyx(*eta[3:6]) @ frd_to_flu
        assert np.allclose(rotation(q), expected, atol=1e-12)
    _, q = ned_to_enu_pose([0, 0, 0, 0, 0, math.pi / 2])  # heading east: forward is ENU +x, no rotation
    assert np.allclose(rotation(q), np.eye(3), atol=1e-12)


def test_close_twice_late_messages_and_wrong_keys(tmp_path):
    path = tmp_path / "small.mcap"
    log = McapLogger(path, FLEET, None, "none")
    key = keys.state(FLEET, "auv1")
    log.log(key, state("auv1", 2, 0.2), 0.2)
    log.log(key, state("auv1", 1, 0.1), 0.1)  # late: written at its channels' last time, counted
    assert log.reordered == 2  # on the state channel and on /tf
    with pytest.raises(ValueError, match="cannot be logged"):
        log.log(keys.cmd(FLEET, "auv1"), state("auv1", 3, 0.3), 0.3)
    with pytest.raises(ValueError, match="not of fleet"):
        log.log(keys.state("f2", "auv1"), state("auv1", 3, 0.3), 0.3)
    with pytest.raises(ValueError, match="carries no messages"):
        log.log(keys.alive(FLEET, "auv1"), state("auv1", 3, 0.3), 0.3)
    tick = m.decode(m.encode_tick("auv1", state={"k": 3, "t": 0.3, **m.state_fields(np.zeros(15))}), "tick")
    with pytest.raises(ValueError, match="carries no messages"):  # a tick is logged as its parts, not as a tick
        log.log(keys.tick(FLEET, "auv1"), tick, 0.3)
    with pytest.raises(ValueError, match="from 0 to"):
        log.log(key, state("auv1", 3, 0.3), -1.0)
    with pytest.raises(ValueError, match="from 0 to"):  # beyond MCAP's 64-bit nanoseconds: refused, harmless
        log.log(key, state("auv1", 3, 0.3), 1e11)
    log.close()
    log.close()
    with pytest.raises(ValueError, match="closed"):
        log.log(key, state("auv1", 4, 0.4), 0.4)
    assert [s["k"] for s in read_topic(path, key)] == [2, 1]
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert [msg.log_time for _, _, msg in reader.iter_messages(topics=[key])] == [200_000_000] * 2
        assert list(reader.iter_attachments()) == []
    assert read_metadata(path)["summary"]["reordered"] == "2"


def test_schemas_are_valid_and_not_vacuous():
    for schema in SCHEMAS.values():
        jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(message_schema("state"))
    good = m.to_json(m.decode(m.encode("state", **SAMPLES["state"])))
    assert validator.is_valid(good)
    for bad in ({**good, "eta": good["eta"][:5]}, {**good, "extra": 1}, {**good, "k": -1}, {**good, "v": m.VERSION + 1},
                {k: v for k, v in good.items() if k != "nu"}, {**good, "id": "a/b"}):
        assert not validator.is_valid(bad)


KILLED_WRITER = """
import sys, time
import numpy as np
from fleet import keys, messages as m
from fleet.mcaplog import McapLogger
log = McapLogger(sys.argv[1], "f1", None, "killed", chunk_size=4096)
for k in range(500):
    log.log(keys.state("f1", "auv1"), m.decode(m.encode_state("auv1", k, k * 0.1, np.zeros(15))), k * 0.1)
print("written", flush=True)
time.sleep(120)
"""


def _stream_states(path):
    """The ticks of auv1's states that a stream reader gets back from a log without its footer."""
    import struct

    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    topics, ks = {}, []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message) and topics[record.channel_id] == keys.state(FLEET, "auv1"):
                    ks.append(json.loads(record.data)["k"])
        except (McapError, EOFError, struct.error):
            pass  # the unfinished last record (cut inside its header, its body or a chunk)
    return ks


def test_a_killed_writer_leaves_its_completed_chunks_readable(tmp_path):
    """SIGKILL mid-run (no close, no footer): the chunks written so far read back, in order, up to the unfinished
    one (500 states and their /tf are about 37 chunks of 4 KiB)."""
    import selectors
    import signal
    import subprocess
    import sys

    path = tmp_path / "killed.mcap"
    with subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(path)], stdout=subprocess.PIPE,
                          text=True) as child:
        try:
            with selectors.DefaultSelector() as sel:
                sel.register(child.stdout, selectors.EVENT_READ)
                assert sel.select(timeout=120), "the writer said nothing within 120 s"
            assert child.stdout.readline().strip() == "written"
        finally:
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=30)
    ks = _stream_states(path)
    assert len(ks) > 400 and ks == list(range(len(ks)))


def test_flush_if_due_puts_the_messages_on_disk_while_nothing_more_comes(tmp_path):
    """A caller with nothing to log for a while (the fleet computing a slow tick) flushes when due: what it logged
    reaches the disk, readable although the log is not closed."""
    import time

    path = tmp_path / "idle.mcap"
    log = McapLogger(path, FLEET, None, "idle", flush_every_s=0.5)
    for k in range(5):
        log.log(keys.state(FLEET, "auv1"), state("auv1", k, k / 10), k / 10)
    log.flush_if_due()  # not due: the chunk stays in memory
    assert _stream_states(path) == []
    time.sleep(0.6)
    log.flush_if_due()
    assert _stream_states(path) == [0, 1, 2, 3, 4]
    log.close()
    log.flush_if_due()  # closed: nothing to do


FULL_DISK = """
import resource, signal, sys
import numpy as np
from fleet import keys, messages as m
from fleet.mcaplog import McapLogger
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write beyond the limit fails with EFBIG, as on a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))
log = McapLogger(sys.argv[1], "f1", None, "full", chunk_size=4096, flush_every_s=0.0)
k = 0
try:
    for k in range(2000):
        log.log(keys.state("f1", "auv1"), m.decode(m.encode_state("auv1", k, k * 0.1, np.zeros(15))), k * 0.1)
    print("no error")
except OSError as exc:
    print("failed at", k, "|", exc)
for what, call in (("again", lambda: log.log(keys.state("f1", "auv1"), m.decode(m.encode_state("auv1", 0, 0.0,
                   np.zeros(15))), 500.0)), ("close", log.close)):
    try:
        call()
        print(what, "no error")
    except OSError as exc:
        print(what, "|", exc)
"""


def test_a_log_that_cannot_be_written_says_so():
    """The SDK's writer only warns when a write fails; the log asks it at each flush and raises OSError from then on,
    for every later message and at close (the supervisor then fails the run, test_supervisor)."""
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = f"{tmp}/full.mcap"
        out = subprocess.run([sys.executable, "-c", FULL_DISK, path], capture_output=True, text=True, timeout=120)
        lines = out.stdout.splitlines()
        assert out.returncode == 0, out.stderr
        assert lines[0].startswith("failed at") and "cannot write the log" in lines[0], lines
        assert int(lines[0].split()[2]) < 100  # at about 20 kB, not 2000 messages later
        assert lines[1].startswith("again |") and lines[2].startswith("close |"), lines
        assert len(_stream_states(path)) > 10  # what was written before stays readable


# --- the size limit ---------------------------------------------------------------------------------------------------
LIMIT = 300_000  # bytes
CHUNK = 16 * 1024
SUMMARY_ALLOWANCE = 64 * 1024  # the close's summary section: chunk indexes, statistics, the summary metadata


def plan(vid, k, t, rng):
    """A plan of 41 random points: some 10 kB of JSON that compresses by about half, the bulk of a log."""
    return m.decode(m.encode("plan", id=vid, k=k, t=t, times=t + 0.1 * np.arange(41.0),
                             eta=rng.normal(0, 10, (41, 6)), nu=rng.normal(0, 1, (41, 6))))


def topics_of(path, kind):
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted(c.topic for c in summary.channels.values() if c.topic.endswith("/" + kind))


def test_past_max_bytes_only_states_and_formations_are_written_and_the_rest_is_counted(tmp_path):
    """Fed some 20 times the limit, mostly plans: from the limit on every state (with /tf, /scene) and the
    formation schedule are still written, nothing else; the left-out messages are counted by kind, the file is
    within a chunk of the limit when the limit comes and grows after it by the states only."""
    rng = np.random.default_rng(7)
    feed = []  # (key, message, t), 600 ticks of two vehicles, a formation change at 50 s
    for k in range(600):
        t = k / 10
        for vid in IDS:
            feed += [(keys.state(FLEET, vid), state(vid, k, t), t), (keys.plan(FLEET, vid), plan(vid, k, t, rng), t),
                     (keys.cmd(FLEET, vid), m.decode(m.encode("cmd", id=vid, k=k, t=t, u=[1500.0, 0.0, 0.0])), t)]
        if k == 500:
            feed.append((keys.formation(FLEET), m.decode(m.encode("formation", **SAMPLES["formation"])), t))
    fed = {kind: [t for key, msg, t in feed if msg["kind"] == kind] for kind in ("plan", "cmd")}
    assert sum(len(orjson.dumps(msg, option=orjson.OPT_SERIALIZE_NUMPY)) for _, msg, _ in feed) > 20 * LIMIT
    path, states_only = tmp_path / "limited.mcap", tmp_path / "states.mcap"
    with McapLogger(states_only, FLEET, SCENARIO, "states", chunk_size=CHUNK) as log:
        for key, msg, t in feed:
            if msg["kind"] == "state":
                log.log(key, msg, t)
    size_at_limit = None
    with McapLogger(path, FLEET, SCENARIO, "limited", chunk_size=CHUNK, max_bytes=LIMIT) as log:
        for key, msg, t in feed:
            log.log(key, msg, t)
            if size_at_limit is None and log.limit_reached_at is not None:
                size_at_limit = path.stat().st_size
        reached, left_out, limit = log.limit_reached_at, dict(log.left_out), log.limit_summary()
        log.close({"outcome": "completed"})
    assert reached is not None and 0 < reached < 10 and log.stopped_at is None
    assert LIMIT - CHUNK - 16 * 1024 <= size_at_limit <= LIMIT + CHUNK  # the estimate's bounds (McapLogger)
    assert path.stat().st_size <= LIMIT + CHUNK + states_only.stat().st_size + SUMMARY_ALLOWANCE
    for vid in IDS:  # every state to the end, and its frame
        assert [s["k"] for s in read_topic(path, keys.state(FLEET, vid))] == list(range(600))
    assert len(read_topic(path, "/tf")) == 1200 and read_topic(path, "/scene")[-1]["entities"][1]["id"] == "auv1"
    assert len(read_topic(path, keys.formation(FLEET))) == 1
    for kind in ("plan", "cmd"):  # before the limit everything, after it nothing, and each one left out counted
        times = sorted(msg["t"] for topic in topics_of(path, kind) for msg in read_topic(path, topic))
        assert times == fed[kind][:len(times)] and times[-1] <= reached < fed[kind][len(times)] + 0.1
        assert left_out[kind] == len(fed[kind]) - len(times) > 0
    assert set(left_out) == {"plan", "cmd"}
    meta = read_metadata(path)
    assert json.loads(meta["summary"]["log_limit"]) == limit == {
        "max_bytes": LIMIT, "reached_at_s": reached, "stopped_at_s": None, "left_out": left_out}
    assert meta["log_limit"] == {"max_bytes": str(LIMIT), "reached_at_s": str(reached), "stopped_at_s": "null"}
    assert meta["summary"]["outcome"] == "completed"


def test_states_alone_stop_at_twice_the_limit(tmp_path):
    """A runaway of states: from STOP_FACTOR times the limit nothing more is written; the states in the log are
    the first ones, in order, and the rest are counted; the file stays within a chunk and its summary of that."""
    from fleet.mcaplog import STOP_FACTOR

    path = tmp_path / "runaway.mcap"
    rng = np.random.default_rng(3)
    base = state("auv1", 0, 0.0)
    key = keys.state(FLEET, "auv1")
    n = 6000
    with McapLogger(path, FLEET, None, "runaway", chunk_size=CHUNK, max_bytes=LIMIT) as log:
        for k in range(n):  # some 4 MB of states and frames, noisy enough to compress to about 1.5 MB
            t = k / 10
            log.log(key, {**base, "k": k, "t": t, "eta": rng.normal(0, 100, 6), "nu": rng.normal(0, 1, 6)}, t)
        reached, stopped, left_out = log.limit_reached_at, log.stopped_at, dict(log.left_out)
    assert 0 < reached < stopped < n / 10 and set(left_out) == {"state"}
    ks = [s["k"] for s in read_topic(path, key)]
    assert ks == list(range(len(ks))) and len(ks) + left_out["state"] == n
    assert read_topic(path, key)[-1]["t"] <= stopped and len(read_topic(path, "/tf")) == len(ks)
    assert STOP_FACTOR * LIMIT - CHUNK <= path.stat().st_size <= STOP_FACTOR * LIMIT + CHUNK + SUMMARY_ALLOWANCE
    limit = json.loads(read_metadata(path)["summary"]["log_limit"])
    assert limit["stopped_at_s"] == stopped and limit["left_out"] == {"state": left_out["state"]}


def test_without_a_limit_nothing_is_left_out(log_path):
    assert json.loads(read_metadata(log_path)["summary"]["log_limit"]) == {
        "max_bytes": None, "reached_at_s": None, "stopped_at_s": None, "left_out": {}}
    assert "log_limit" not in read_metadata(log_path)


@pytest.mark.parametrize("bad", [0, -1, 1.5e9, True, "2048", float("nan")])
def test_a_bad_max_bytes_is_refused(tmp_path, bad):
    with pytest.raises(ValueError, match="max_bytes must be a whole number of bytes > 0"):
        McapLogger(tmp_path / "x.mcap", FLEET, None, "bad", max_bytes=bad)
    assert not (tmp_path / "x.mcap").exists()


def test_max_bytes_may_be_any_whole_number_type(tmp_path):
    with McapLogger(tmp_path / "y.mcap", FLEET, None, "numpy", max_bytes=np.int64(1 << 30)) as log:
        assert log.max_bytes == 1 << 30 and type(log.max_bytes) is int
