import base64
import json
import random
import threading

import jsonschema
import msgpack
import numpy as np
import pytest

from fleet import keys
from fleet import messages as m
from fleet.schemas import message_schema
from vehicles.formation import FormationSchedule, Phase

PHASES = [{"t": 0.0, "offsets": {"auv1": [-10.0, 10.0, 0.0], "auv2": [-10.0, -10.0, 0.0]}},
          {"t": 120.0, "offsets": {"auv1": [-20.0, 0.0, 2.0], "auv2": [-10.0, 0.0, 0.0]}}]

SAMPLES = {
    "state": dict(id="auv1", k=12, t=1.2, eta=[1, 2, 3, 0.1, 0.2, 0.3], nu=[1.5, 0, 0, 0, 0, 0.01],
                  act=[1200.0, 0.05, -0.02]),
    "plan": dict(id="leader", k=3, t=0.3, times=[0.3, 0.4, 0.5], eta=np.arange(18.0).reshape(3, 6),
                 nu=np.ones((3, 6))),
    "cmd": dict(id="auv1", k=4, t=0.4, u=[1500.0, 0.1, -0.1]),
    "status": dict(id="auv1", k=5, t=0.5, solve_ms=3.2, qp_ms=2.1, status="solved", mode="track",
                   iterations=7, slack={"depth": 0.0, "separation": 0.3}, rejected=2, deadline_misses=1),
    "health": dict(id="auv1", k=5, t=0.5, mode="degraded", causes=["off_slot", "leader_silent"]),
    "nav": dict(id="auv1", k=5, t=0.5, eta=[1, 2, 3, 0.1, 0.2, 0.3], nu=[1.5, 0, 0, 0, 0, 0.01],
                position_cov=[0.04, 0.0, 0.0, 0.05, 0.0, 0.0025], heading_bias=0.01, heading_bias_std=0.005,
                counts={"relative_used": 3, "relative_rejected": 0}),
    "formation": dict(seq=2, transition="smooth", blend_time=30.0, phases=PHASES),
    "formation_request": {"transition": "instant", "blend_time": 60.0, "phases": PHASES[:1], "seq": 7,
                          "from": "operator"},
    "clock": dict(k=10, t=1.0, stop=False, ids=["auv0", "auv1"], env=np.arange(24.0).reshape(2, 12) / 4,
                  plans=[10, 7]),
    "control": dict(command="stop"),
    "packet": dict(id="auv1", k=12, t=1.2, data=bytes(range(32))),
    "link": dict(t=3.5, sender="auv0", to="auv1", k=3, sent_t=3.0, outcome="delivered", range_m=12.5, delay_s=0.508,
                 size=32),
}
ARRAY_FIELDS = {"eta", "nu", "act", "u", "times", "env", "position_cov"}


def raw(sample, **changes):
    """A hand-made wire map of a sample, bypassing encode's checks, with some fields changed or removed."""
    body = m.wire_message(sample, SAMPLES[sample])
    for name, value in changes.items():
        if value is DROP:
            body.pop(name)
        elif isinstance(value, AsIs):
            body[name] = value.value
        else:
            body[name] = m.wire_value(sample, name, value)
    return msgpack.packb(body, use_bin_type=True)


DROP = object()


class AsIs:
    """A changed field that goes on the wire exactly as given (raw() packs the others as encode would)."""

    def __init__(self, value):
        self.value = value


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_round_trip(kind):
    msg = m.decode(m.encode(kind, **SAMPLES[kind]), kind)
    assert msg["v"] == m.VERSION and msg["kind"] == kind
    assert set(msg) == set(SAMPLES[kind]) | {"v", "kind"}
    for name, value in SAMPLES[kind].items():
        if name in ARRAY_FIELDS:
            assert isinstance(msg[name], np.ndarray) and msg[name].dtype == float
            assert not msg[name].flags.writeable
            assert np.array_equal(msg[name], np.asarray(value, dtype=float))
        else:
            assert msg[name] == value
    assert json.loads(json.dumps(m.to_json(msg))) == m.to_json(msg)


def test_a_plain_msgpack_reader_decodes_a_state():
    payload = m.encode_state("auv1", 7, 0.7, np.arange(15.0))
    plain = msgpack.unpackb(payload)
    assert plain == {"v": m.VERSION, "kind": "state", "id": "auv1", "k": 7, "t": 0.7,
                     "eta": [0.0, 1.0, 2.0, 3.0, 4.0, 5.0], "nu": [6.0, 7.0, 8.0, 9.0, 10.0, 11.0],
                     "act": [12.0, 13.0, 14.0]}
    assert all(type(v) is float for v in plain["eta"] + plain["nu"] + plain["act"] + [plain["t"]])


def test_a_plan_travels_packed_and_numpy_reads_it_as_it_was_sent():
    eta = np.random.default_rng(1).normal(size=(41, 6))
    payload = m.encode("plan", id="a", k=1, t=1.0, times=np.arange(41.0), eta=eta, nu=np.zeros((41, 6)))
    plain = msgpack.unpackb(payload)
    assert type(plain["eta"]) is bytes and np.array_equal(np.frombuffer(plain["eta"], "<f8").reshape(41, 6), eta)
    assert m.to_json(m.decode(payload, "plan"))["eta"] == eta.tolist()  # the log's JSON keeps lists


@pytest.mark.parametrize("change,words", [
    (dict(eta=np.zeros((6, 41))), "plan.eta: expected packed float64 bytes"),  # transposed: not 6 rows of 41
    (dict(eta=np.zeros(41 * 6)), "plan.eta: expected packed float64 bytes"),  # flat
    (dict(times=np.array([True] * 41)), "plan.times: expected packed float64 bytes"),
    (dict(times=[str(v) for v in range(41)]), "plan.times: expected packed float64 bytes"),
    (dict(nu=np.full((41, 6), np.nan)), "plan.nu[0, 0]: expected a finite number"),
])
def test_encode_refuses_a_plan_that_packing_would_otherwise_disguise(change, words):
    fields = dict(id="a", k=1, t=1.0, times=np.arange(41.0), eta=np.zeros((41, 6)), nu=np.zeros((41, 6)))
    with pytest.raises(m.MessageError) as info:
        m.encode("plan", **{**fields, **change})
    assert words in str(info.value)


def test_encode_accepts_numpy_and_sends_floats():
    payload = m.encode("cmd", id="a", k=np.int64(3), t=np.float64(0.25), u=np.array([1, 2], dtype=np.int32))
    assert msgpack.unpackb(payload) == {"v": m.VERSION, "kind": "cmd", "id": "a", "k": 3, "t": 0.25, "u": [1.0, 2.0]}


def test_state_vector_round_trips():
    x = np.linspace(-1, 1, 15)
    assert np.array_equal(m.state_vector(m.decode(m.encode_state("a", 0, 0.0, x))), x)


def test_the_clock_carries_each_vehicle_its_own_environment():
    envs = {"auv0": np.linspace(0, 1, 12), "auv1": np.linspace(-1, 0, 12), "auv2": np.zeros(12)}
    clock = m.decode(m.encode_clock(7, 0.7, envs), "clock")
    assert clock["k"] == 7 and clock["ids"] == ["auv0", "auv1", "auv2"]
    for vid, env in envs.items():
        mine = m.clock_env(clock, vid)
        assert np.array_equal(mine, env) and mine.flags.writeable  # a copy the plant may use as it likes
    assert m.clock_env(clock, "auv9") is None  # a vehicle the supervisor does not know of gets nothing
    assert m.clock_env(m.decode(m.encode("clock", k=0, t=0.0, stop=True)), "auv0") is None
    with pytest.raises(m.MessageError, match="12 numbers"):
        m.encode_clock(0, 0.0, {"a": np.zeros(6)})


@pytest.mark.parametrize("change,reason,words", [
    (dict(ids=DROP), "missing_field", "ids and env come together"),
    (dict(ids=["auv0"]), "size", "1 ids but 2 environment rows"),
    (dict(ids=["auv0", "auv0"]), "value", "ids must be distinct"),
    (dict(ids=["auv0", "a/b"]), "value", "clock.ids[1]"),
    (dict(ids=AsIs(["auv0", 3])), "type", "clock.ids[1]"),
    (dict(env=AsIs(np.zeros(23).tobytes())), "size", "not a whole number of rows of 12"),
    (dict(env=np.full((2, 12), np.inf)), "non_finite", "clock.env[0, 0]"),
    (dict(env=np.vstack([np.zeros(12), np.r_[np.zeros(6), 1e12, np.zeros(5)]])), "value",  # finite, absurd
     "clock.env[1, 6]: 1000000000000.0 is beyond the physical limit"),
    (dict(plans=[10]), "size", "2 ids but 1 plan ticks"),
    (dict(plans=[10, 11]), "value", "a plan of tick 11 is ahead of the clock's tick 10"),
    (dict(plans=[10, -1]), "value", "clock.plans[1]: expected an integer >= 0"),
    (dict(plans=AsIs([10, 1.0])), "type", "clock.plans[1]: expected an integer"),
    (dict(plans=AsIs([True, 1])), "type", "clock.plans[0]: expected an integer"),
    (dict(ids=DROP, env=DROP), "missing_field", "plans come with ids"),
])
def test_a_clock_whose_environment_does_not_add_up_is_refused(change, reason, words):
    with pytest.raises(m.MessageError) as info:
        m.decode(raw("clock", **change), "clock")
    assert info.value.reason == reason and words in str(info.value)


def _part(kind, **changes):
    """A sample's fields for a tick's part: its id comes from the tick."""
    fields = {k: v for k, v in SAMPLES[kind].items() if k != "id"}
    return {**fields, **changes}


def test_a_tick_carries_whole_messages_of_its_parts():
    payload = m.encode_tick("auv1", cmd=_part("cmd", k=11), status=_part("status", k=11), state=_part("state"))
    tick = m.decode_from("fleet/f/auv/auv1/tick", payload)
    assert tick["id"] == "auv1" and sorted(tick["parts"]) == ["cmd", "state", "status"]
    for kind, part in tick["parts"].items():  # each part is what it would be had it come on its own
        alone = m.decode(m.encode(kind, **{**SAMPLES[kind], "k": part["k"]}), kind)
        assert part.keys() == alone.keys()
        for name, value in alone.items():
            assert np.array_equal(part[name], value) if name in ARRAY_FIELDS else part[name] == value, (kind, name)
    ready = m.decode(m.encode_tick("auv1", state=_part("state")), "tick")  # a vehicle's first: the state alone
    assert list(ready["parts"]) == ["state"]
    assert m.state_vector(ready["parts"]["state"]).shape == (15,)
    assert json.loads(json.dumps(m.to_json(tick))) == m.to_json(tick)


def _raw_tick(parts, vid="auv1"):
    return msgpack.packb({"v": m.VERSION, "kind": "tick", "id": vid, "parts": parts}, use_bin_type=True)


def _wire_part(kind, **changes):
    return msgpack.unpackb(raw(kind, **changes))


@pytest.mark.parametrize("parts,reason,words", [
    ({"state": _wire_part("state", eta=[0.0, 0.0, float("nan"), 0.0, 0.0, 0.0])}, "non_finite",
     "tick.parts.state.eta[2]: expected a finite number, got nan"),
    ({"cmd": _wire_part("cmd"), "state": _wire_part("state", id="auv2")}, "id_mismatch", "carries a state of 'auv2'"),
    ({"plan": _wire_part("plan")}, "unknown_field", "unknown part 'plan'"),
    ({}, "size", "at least one part"),
    ({"cmd": {**_wire_part("cmd"), "v": 3}}, "version", "tick.parts.cmd.v: unsupported message version 3"),
    ({"cmd": {**_wire_part("cmd"), "kind": "state"}}, "kind", "tick.parts.cmd.kind: expected a 'cmd' message"),
    ({"cmd": {k: v for k, v in _wire_part("cmd").items() if k != "v"}}, "version", "tick.parts.cmd"),
    ({"status": [1, 2]}, "not_map", "tick.parts.status"),
    ({"cmd": _wire_part("cmd", u=DROP)}, "missing_field", "tick.parts.cmd: missing field 'u'"),
    ({"status": _wire_part("status", solve_ms=-1.0)}, "value", "tick.parts.status.solve_ms: expected a number >= 0.0, "
                                                              "got -1.0"),
    ({"status": _wire_part("status", slack={"depth": float("nan")})}, "non_finite",
     "tick.parts.status.slack['depth']: expected a finite number, got nan"),
    ({"cmd": _wire_part("cmd", k=4), "status": _wire_part("status", k=5)}, "value", "cmd 4, status 5"),
    ({"cmd": _wire_part("cmd", k=4), "state": _wire_part("state", k=4)}, "value", "its state of k + 1"),
    ({"cmd": _wire_part("cmd"), "status": _wire_part("status"), "state": _wire_part("state"), "env": {}},
     "unknown_field", "unknown part 'env'"),
])
def test_a_tick_with_one_bad_part_is_refused_whole(parts, reason, words):
    with pytest.raises(m.MessageError) as info:
        m.decode(_raw_tick(parts), "tick")
    assert info.value.reason == reason and words in str(info.value) and info.value.kind == "tick"


def test_the_clock_says_which_plan_of_each_vehicle_to_use():
    envs = {vid: np.zeros(12) for vid in ("auv0", "auv1", "auv2")}
    clock = m.decode(m.encode_clock(9, 0.9, envs, {"auv0": 9, "auv1": 4, "auv2": 0}), "clock")
    assert clock["plans"] == [9, 4, 0]
    assert [m.clock_plan_k(clock, vid) for vid in envs] == [9, 4, 0]
    plain = m.decode(m.encode_clock(9, 0.9, envs), "clock")  # none named: every vehicle's plan of this tick
    assert "plans" not in plain and m.clock_plan_k(plain, "auv1") == 9
    assert m.clock_plan_k(clock, "auv7") == 9  # a vehicle the clock does not name


def test_a_tick_names_the_newest_plan_its_vehicle_has_sent():
    tick = m.decode(m.encode_tick("auv1", plan_k=12, cmd=_part("cmd", k=11), state=_part("state")), "tick")
    assert tick["plan_k"] == 12  # plan k + 1 goes out before the tick of k
    assert "plan_k" not in m.decode(m.encode_tick("auv1", state=_part("state")), "tick")
    with pytest.raises(m.MessageError, match="plan 13 is ahead of the tick's state"):
        m.encode_tick("auv1", plan_k=13, cmd=_part("cmd", k=11), state=_part("state"))


def test_encode_tick_refuses_a_bad_part_at_the_sender():
    with pytest.raises(m.MessageError, match=r"tick.parts.cmd.u\[0\]: expected a finite number, got inf"):
        m.encode_tick("auv1", cmd=_part("cmd", u=[float("inf"), 0.0, 0.0]))
    with pytest.raises(m.MessageError, match="unknown part 'env'"):
        m.encode_tick("auv1", env={"k": 0})
    with pytest.raises(m.MessageError, match="tick.parts.state: expected a msgpack map"):
        m.encode_tick("auv1", state=None)


def test_schedule_round_trip_and_semantic_check():
    schedule = FormationSchedule((Phase(0.0, {"a": (0, 5, 0)}), Phase(50.0, {"a": (0, -5, 0)})), "smooth", 20.0)
    formation = m.decode(m.encode_formation(schedule, 4), "formation")
    assert formation["seq"] == 4 and m.decode_schedule(formation) == schedule
    request = m.decode(m.encode_formation_request(schedule, "operator"), "formation_request")
    assert request["from"] == "operator" and m.decode_schedule(request) == schedule
    unordered = m.decode(m.encode("formation", seq=1, transition="instant", blend_time=1.0,
                                  phases=[{"t": 5.0, "offsets": {"a": [0, 1, 0]}},
                                          {"t": 1.0, "offsets": {"a": [0, 2, 0]}}]))
    with pytest.raises(m.MessageError, match="must increase") as info:
        m.decode_schedule(unordered)
    assert info.value.reason == "value"


REJECTED = [
    # (payload, expected kind or None, reason, words the message must contain)
    (b"\xc1", None, "not_msgpack", "not msgpack"),
    (b"\xa2\xff\xfe", None, "not_msgpack", "not msgpack"),
    (msgpack.packb({1: 2}), None, "not_msgpack", "not msgpack"),
    (msgpack.packb([1, 2]), None, "not_map", "expected a msgpack map"),
    (msgpack.packb(3.5), "state", "not_map", "got float"),
    (b"\x00" * (m.MAX_PAYLOAD + 1), None, "too_large", "exceeds"),
    (raw("state", act=[0.0] * (m.MAX_PAYLOAD // 9 + 1)), "state", "too_large", "exceeds"),
    (raw("state", v=m.VERSION + 1), "state", "version", f"version {m.VERSION + 1}"),
    (raw("state", v=1), "state", "version", "version 1"),
    (raw("state", v=DROP), "state", "version", "version None"),
    (raw("state", v=True), "state", "version", "version True"),
    (raw("state", v=1.0), "state", "version", "version 1.0"),
    (raw("state", kind="odometry"), None, "kind", "unknown message kind 'odometry'"),
    (raw("state", kind=DROP), None, "kind", "unknown message kind None"),
    (raw("cmd"), "state", "kind", "expected a 'state' message, got 'cmd'"),
    (raw("state", nu=DROP), "state", "missing_field", "state: missing field 'nu'"),
    (raw("status", rejected=DROP), "status", "missing_field", "status: missing field 'rejected'"),
    (raw("state", colour="red"), "state", "unknown_field", "state: unknown field 'colour'; known: ['v', 'kind', 'id',"),
    (raw("control", colour="a"), "control", "unknown_field", "control: unknown field 'colour'"),
    (raw("state", eta="abcdef"), "state", "type", "state.eta: expected a list"),
    (raw("state", eta=[1, 2, 3, 4, 5, True]), "state", "type", r"state.eta[5]: expected a number, got bool"),
    (raw("state", eta=[1, 2, 3, 4, 5, "6"]), "state", "type", "state.eta[5]"),
    (raw("state", eta=[1, 2, 3, 4, 5, None]), "state", "type", "state.eta[5]"),
    (raw("state", t=True), "state", "type", "state.t: expected a number, got bool"),
    (raw("state", t="0.5"), "state", "type", "state.t"),
    (raw("state", k=1.0), "state", "type", "state.k: expected an integer, got float"),
    (raw("state", k=False), "state", "type", "state.k: expected an integer, got bool"),
    (raw("state", id=b"auv1"), "state", "type", "state.id: expected a string, got bytes"),
    (raw("state", t=msgpack.ExtType(5, b"x")), "state", "type", "state.t"),
    (raw("clock", stop=1), "clock", "type", "clock.stop: expected true or false"),
    (raw("status", slack=[1.0]), "status", "type", "status.slack: expected a map"),
    (raw("state", eta=[1, 2, 3, 4, 5, float("nan")]), "state", "non_finite", "state.eta[5]: expected a finite"),
    (raw("state", t=float("inf")), "state", "non_finite", "state.t"),
    (raw("status", slack={"depth": float("-inf")}), "status", "non_finite", "status.slack['depth']"),
    (raw("plan", nu=[[0.0] * 6, [0.0] * 6, [0.0] * 5 + [float("nan")]]), "plan", "non_finite", "plan.nu[2, 5]"),
    (raw("state", eta=[1, 2, 3, 4, 5]), "state", "size", "state.eta: expected 6 items, got 5"),
    (raw("state", act=[0.0] * 17), "state", "size", "state.act: expected at most 16 items, got 17"),
    (raw("cmd", u=[]), "cmd", "size", "cmd.u: expected 1 to 16 items, got 0"),
    (raw("plan", times=[0.0]), "plan", "size", "plan.times: expected 2 to 200 items"),
    (raw("plan", times=[0.0, 1.0]), "plan", "size", "times has 2 entries but eta has 3 rows"),
    (raw("plan", eta=np.zeros(19).tobytes()), "plan", "size", "plan.eta: 152 bytes is not a whole number of rows"),
    (raw("plan", eta=AsIs([[0.0] * 6] * 3)), "plan", "type", "plan.eta: expected packed float64 bytes"),
    (raw("plan", times=np.zeros(3, dtype=np.float32).tobytes()), "plan", "size", "plan.times: 12 bytes"),
    (raw("status", status="x" * 65), "status", "size", "status.status: expected at most 64 characters, got 65"),
    (raw("status", slack={f"c{i}": 0.0 for i in range(17)}), "status", "size",
     "status.slack: expected at most 16 entries, got 17"),
    (raw("formation", phases=[]), "formation", "size", "formation.phases: expected 1 to 64 items"),
    (raw("formation", phases=[{"t": 0.0, "offsets": {"a": [1.0, 2.0]}}]), "formation", "size",
     "formation.phases[0].offsets['a']: expected 3 items"),
    (raw("formation", phases=[{"t": 0.0}]), "formation", "missing_field", "formation.phases[0]"),
    (raw("formation", phases=[{"t": 0.0, "offsets": {}, "x": 1}]), "formation", "unknown_field",
     "formation.phases[0]: unknown field 'x'; known: ['t', 'offsets']"),
    (raw("formation", phases=[{"t": 0.0, "offset": {}}]), "formation", "unknown_field", "unknown field 'offset'"),
    (raw("formation", phases=[{"t": 0.0, "offsets": {"a": [1.0, 2.0, float("inf")]}}]), "formation", "non_finite",
     "formation.phases[0].offsets['a'][2]: expected a finite number, got inf"),
    (raw("formation", phases=[[0.0, {}]]), "formation", "type", "formation.phases[0]: expected a map, got list"),
    (raw("formation_request", **{"from": "x" * 65}), "formation_request", "size",
     "formation_request.from: expected at most 64 characters, got 65"),
    (raw("state", id="a" * 65), "state", "size", "state.id: expected at most 64 characters, got 65"),
    (m.encode_tick("auv1", state=_part("state")), "state", "kind", "expected a 'state' message, got 'tick'"),
    (raw("formation", phases=[{"t": 0.0, "offsets": {"a/b": [0, 0, 0]}}]), "formation", "value",
     "formation.phases[0].offsets key: vehicle id 'a/b': only letters, digits, '_' and '-' are allowed, not '/'"),
    (raw("state", k=-1), "state", "value", "state.k: expected an integer >= 0, got -1"),
    (raw("state", id="auv*"), "state", "value", "not '*'"),
    (raw("status", solve_ms=-0.1), "status", "value", "status.solve_ms: expected a number >= 0.0"),
    (raw("formation", blend_time=0.0), "formation", "value", "blend_time: expected a number > 0.0"),
    (raw("formation", transition="jump"), "formation", "value", "expected one of ['instant', 'smooth']"),
    (raw("control", command="go"), "control", "value", "expected one of ['stop', 'refuse']"),
    (raw("plan", times=[0.0, 0.2, 0.2]), "plan", "value", "strictly increasing"),
]


@pytest.mark.parametrize("payload,kind,reason,words", REJECTED)
def test_rejections(payload, kind, reason, words):
    with pytest.raises(m.MessageError) as info:
        m.decode(payload, kind)
    assert info.value.reason == reason
    assert words in str(info.value)
    assert isinstance(info.value, ValueError)


def test_every_reason_but_the_key_ones_is_exercised():
    assert {r for _, _, r, _ in REJECTED} | {"not_bytes", "key", "id_mismatch"} == set(m.REASONS)


def test_random_bytes_are_rejected():
    rng = random.Random(1)
    for _ in range(300):
        with pytest.raises(m.MessageError):
            m.decode(rng.randbytes(rng.randint(1, 64)), "state")


def test_non_bytes_payload():
    with pytest.raises(m.MessageError, match="must be bytes") as info:
        m.decode("a string")
    assert info.value.reason == "not_bytes"


def test_encode_refuses_garbage():
    bad = dict(SAMPLES["state"], eta=[0, 0, 0, 0, 0, float("nan")])
    with pytest.raises(m.MessageError, match="finite"):
        m.encode("state", **bad)
    with pytest.raises(m.MessageError, match="unknown message kind"):
        m.encode("odometry", id="a")
    with pytest.raises(m.MessageError, match="missing field"):
        m.encode("cmd", id="a", k=0, t=0.0)


def test_decode_from_checks_the_key():
    payload = m.encode("cmd", **SAMPLES["cmd"])
    assert m.decode_from(keys.cmd("f1", "auv1"), payload)["id"] == "auv1"
    for key, reason in [(keys.cmd("f1", "auv2"), "id_mismatch"), (keys.state("f1", "auv1"), "kind"),
                        (keys.alive("f1", "auv1"), "key"), ("other/f1/cmd", "key")]:
        with pytest.raises(m.MessageError) as info:
            m.decode_from(key, payload)
        assert info.value.reason == reason, key


def test_reject_counter_counts_by_kind_and_reason_across_threads():
    counter = m.RejectCounter()
    good = m.encode("cmd", **SAMPLES["cmd"])
    assert counter.decode(keys.cmd("f1", "auv1"), good)["k"] == 4
    bad_payloads = [(keys.state("f1", "auv1"), b"\xc1"), (keys.state("f1", "auv1"), raw("state", t=float("nan"))),
                    (keys.cmd("f1", "auv9"), good)]

    def hammer():
        for _ in range(200):
            for key, payload in bad_payloads:
                assert counter.decode(key, payload) is None

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert counter.total == 4 * 200 * 3
    assert counter.as_dict() == {"cmd": {"id_mismatch": 800}, "state": {"non_finite": 800, "not_msgpack": 800}}
    assert counter.last


def test_a_clock_naming_the_same_ids_again_is_still_checked_whole():
    good = raw("clock")
    assert m.decode(good, "clock")["ids"] == ["auv0", "auv1"]
    for ids, words in ((["auv0", "auv0"], "ids must be distinct"), (["auv0", "auv1\n"], r"clock.ids\[1\]: vehicle id")):
        with pytest.raises(m.MessageError, match=words):
            m.decode(raw("clock", ids=ids), "clock")
        assert m.decode(good, "clock")["ids"] == ["auv0", "auv1"]


# Payloads as this version writes them (v6), byte for byte: what any build of this version must read as it is
GOLDEN = {
    "cmd": "86a17607a46b696e64a3636d64a26964a461757631a16b04a174cb3fd999999999999aa17593cb4097700000000000cb3fb99999"
           "9999999acbbfb999999999999a",
    "clock": "88a17607a46b696e64a5636c6f636ba16b0aa174cb3ff0000000000000a473746f70c2a369647392a461757630a461757631"
             "a3656e76c4c0" + np.arange(24.0).__truediv__(4).astype("<f8").tobytes().hex() + "a5706c616e73920a07",
}


@pytest.mark.parametrize("kind", sorted(GOLDEN))
def test_the_wire_bytes_are_those_of_this_version(kind):
    payload = bytes.fromhex(GOLDEN[kind])
    assert m.encode(kind, **SAMPLES[kind]) == payload
    msg = m.decode(payload, kind)
    assert m.to_json(msg) == m.to_json(m.decode(m.encode(kind, **SAMPLES[kind])))


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_encode_writes_what_plain_msgpack_writes(kind):
    """Maps of str keys, floats as float64, strs as str, packed arrays as bin: msgpack's own writer gives the same
    bytes for what its reader reads."""
    payload = m.encode(kind, **SAMPLES[kind])
    assert msgpack.packb(msgpack.unpackb(payload), use_bin_type=True) == payload


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_the_log_schema_accepts_what_decode_gives_and_refuses_what_it_refuses(kind):
    validator = jsonschema.Draft202012Validator(message_schema(kind))
    jsonschema.Draft202012Validator.check_schema(message_schema(kind))
    good = m.to_json(m.decode(m.encode(kind, **SAMPLES[kind]), kind))
    assert validator.is_valid(good), list(validator.iter_errors(good))
    assert not validator.is_valid({**good, "extra": 1})
    assert not validator.is_valid({**good, "v": m.VERSION + 1})
    name = next(iter(SAMPLES[kind]))
    assert not validator.is_valid({k: v for k, v in good.items() if k != name})  # a required field
    if name in ("id", "seq", "k"):
        assert not validator.is_valid({**good, name: -1 if name != "id" else "a/b"})


def test_the_log_schema_of_a_tick_holds_its_parts():
    tick = m.to_json(m.decode(m.encode_tick("auv1", cmd=_part("cmd", k=11), status=_part("status", k=11),
                                            state=_part("state")), "tick"))
    validator = jsonschema.Draft202012Validator(message_schema("tick"))
    assert validator.is_valid(tick)
    tick["parts"]["state"]["eta"] = tick["parts"]["state"]["eta"][:5]
    assert not validator.is_valid(tick)


@pytest.mark.parametrize("text", ["", "AAAAAAAAAAA=", base64.b64encode(np.arange(3.0).tobytes()).decode()])
def test_text_is_not_taken_for_packed_bytes(text):
    """A packed field takes only msgpack bin, never a base64 text."""
    for kind, name in (("plan", "times"), ("clock", "env")):
        with pytest.raises(m.MessageError) as info:
            m.decode(raw(kind, **{name: AsIs(text)}), kind)
        assert info.value.reason == "type" and info.value.kind == kind and f"{kind}.{name}: expected packed" in \
            str(info.value)
        with pytest.raises(m.MessageError, match=f"{kind}.{name}: expected packed"):
            m.encode(kind, **{**SAMPLES[kind], name: text})


def test_a_ticks_parts_come_in_one_order_whichever_way_they_were_sent():
    wire = msgpack.unpackb(m.encode_tick("auv1", state=_part("state"), status=_part("status", k=11),
                                         health=_part("health", k=11), nav=_part("nav", k=11),
                                         cmd=_part("cmd", k=11), packet=_part("packet")))
    wire["parts"] = dict(reversed(list(wire["parts"].items())))
    assert list(m.decode(msgpack.packb(wire), "tick")["parts"]) == list(m.TICK_PARTS)


def test_a_clock_delivers_acoustic_packets_to_vehicles_it_names():
    packets = [{"to": 1, "sender": 0, "k": 9, "data": b"\x01\x02"}]
    clock = m.decode(m.encode_clock(10, 10.0, {"auv0": np.zeros(12), "auv1": np.zeros(12)}, packets=packets), "clock")
    assert clock["packets"] == packets
    for bad, why in (({"to": 2, "sender": 0, "k": 9, "data": b"\x01"}, "clock.packets"),  # no vehicle 2
                     ({"to": 1, "sender": 0, "k": 11, "data": b"\x01"}, "clock.packets"),  # sent after the clock
                     ({"to": 1, "sender": 0, "k": 9, "data": b""}, "data")):  # empty
        with pytest.raises(m.MessageError, match=why):
            m.encode_clock(10, 10.0, {"auv0": np.zeros(12), "auv1": np.zeros(12)}, packets=[bad])


def test_a_packet_in_a_tick_is_of_its_states_tick():
    state = _part("state", k=12)
    assert m.decode(m.encode_tick("auv1", state=state, packet=_part("packet", k=12)), "tick")["parts"]["packet"]["k"] \
        == 12
    with pytest.raises(m.MessageError, match="different ticks"):
        m.encode_tick("auv1", state=state, packet=_part("packet", k=11))


def test_trailing_or_missing_bytes_are_not_msgpack():
    payload = m.encode_tick("auv3", state={"k": 5, "t": 5.0, **m.state_fields(np.arange(15.0))})
    for bad in (payload + b"\x00", payload[:-1], b"\xc1" + payload):
        with pytest.raises(m.MessageError) as info:
            m.decode(bad, "tick")
        assert info.value.reason == "not_msgpack"


def test_an_unknown_expected_kind_is_refused():
    with pytest.raises(m.MessageError) as info:
        m.decode(m.encode("cmd", **SAMPLES["cmd"]), "odometry")
    assert info.value.reason == "kind"


# --- broken messages of every kind, made at random: refused with a reason, never a crash; encode agrees ----------
_BAD_VALUES = [None, True, False, "x", "", -1, 0, 3, 2**63, 1.5, -0.0, float("nan"), float("inf"), 1e308, [], {},
               [1.0], [float("nan")], [True], ["a"], {"a": 1.0}, {"a": float("inf")}, "a" * 65, "auv1\n",
               "bad id", b"\x00", [1.0] * 17, bytes(48), bytes(47), bytes(16), np.full(6, np.nan).tobytes(),
               np.full(18, 1e308).tobytes(), np.arange(18.0)[::-1].copy().tobytes(), ["auv1", "auv1"],
               ["auv1", "bad id"], ["auv0", "auv3"], [0, 1], [-1, 0], [True, 0], "AAAAAAAAAAA=",
               [1.0, 2.0, float("nan"), 4.0, 5.0, 6.0], [1.0, 2.0, 3.0, True, 5.0, 6.0], [1.0, 2.0, 3.0, 4.0, 5.0, 6],
               [{"t": 0.0, "offsets": {}}], [{"t": 0.0, "offsets": {"a": [0.0, 0.0]}}], msgpack.ExtType(1, b"")]


def _mutants(wire, rng, n):
    """Copies of a wire form with one field (at the top or in a part) dropped, added or given another value."""
    for _ in range(n):
        copy = msgpack.unpackb(msgpack.packb(wire))
        where = copy
        if "parts" in copy and rng.random() < 0.7:
            where = copy["parts"][rng.choice(sorted(copy["parts"]))]
        name = sorted(where)[rng.integers(len(where))]
        what = rng.integers(3)
        if what == 0:
            del where[name]
        elif what == 1:
            where[f"extra{rng.integers(3)}"] = 1.0
        else:
            where[name] = _BAD_VALUES[rng.integers(len(_BAD_VALUES))]
        yield copy


def test_broken_messages_of_every_kind_are_refused_with_a_reason_and_encode_agrees():
    rng = np.random.default_rng(7)
    wires = [msgpack.unpackb(m.encode(kind, **fields)) for kind, fields in SAMPLES.items()]
    wires.append(msgpack.unpackb(m.encode_tick("auv1", plan_k=12, cmd=_part("cmd", k=11),
                                               status=_part("status", k=11), state=_part("state"))))
    accepted = refused = 0
    for wire in wires:
        kind = wire["kind"]
        for mutant in _mutants(wire, rng, 300):
            payload = msgpack.packb(mutant, use_bin_type=True)
            fields = {k: v for k, v in mutant.items() if k not in ("v", "kind")}
            try:
                msg = m.decode(payload, kind)
            except m.MessageError as exc:
                refused += 1
                assert exc.reason in m.REASONS and exc.kind == kind and str(exc), mutant
                if exc.reason not in ("version", "kind"):  # encode writes the message's own v and kind
                    with pytest.raises(m.MessageError) as again:
                        m.encode(kind, **fields)
                    if m.wire_message(kind, fields) == mutant:  # (encode packs a list given for a packed field)
                        assert (again.value.reason, str(again.value)) == (exc.reason, str(exc)), mutant
                continue
            accepted += 1
            assert m.to_json(m.decode(m.encode(kind, **fields), kind)) == m.to_json(msg), mutant
    assert accepted > 50 and refused > 1000
