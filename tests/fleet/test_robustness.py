"""A running fleet under bad input, interruption and failure; presence to plain Zenoh clients."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import threading
import time

import msgpack
import numpy as np
import psutil
import zenoh
from mcap.reader import make_reader

from fleet.messages import VERSION
from fleet.mcaplog import read_topic
from tests.fleet.runs import CASE1, ENV, fleet_command, logged_states, run_fleet, start_fleet, wait_for
from vehicles.scenario import load_scenario_file
from fleet.simulation import Simulation

IDS = ("auv0", "auv1", "auv2")


def malformed_payloads() -> list[bytes]:
    """One of each kind of bad message: garbage, not a map, wrong version, wrong types, NaN, a wrong id."""
    rng = np.random.default_rng(7)
    good_state = {"v": VERSION, "kind": "state", "id": "auv1", "k": 3, "t": 3.0, "eta": [0.0] * 6, "nu": [0.0] * 6,
                  "act": [0.0] * 3}
    return [
        rng.bytes(64),
        msgpack.packb([1, 2, 3]),
        msgpack.packb({**good_state, "v": 99}),
        msgpack.packb({**good_state, "eta": "north"}),
        msgpack.packb({**good_state, "eta": [math.nan] * 6}),
        msgpack.packb({**good_state, "t": True}),
        msgpack.packb({**good_state, "id": "auv9"}),
        msgpack.packb({"v": VERSION, "kind": "tick", "id": "auv1", "parts": {"state": {**good_state, "k": "3"}}}),
        msgpack.packb({"v": VERSION, "kind": "tick", "id": "auv1", "parts": {"state": {**good_state, "id": "auv2"}}}),
        msgpack.packb({"v": VERSION, "kind": "clock", "k": -1, "t": 0.0}),
        msgpack.packb({"v": VERSION, "kind": "clock", "k": 0, "t": 0.0, "ids": ["auv1"],  # a NaN current
                       "env": np.full(12, math.nan).tobytes()}, use_bin_type=True),
    ]


def every_key(fleet: str) -> list[str]:
    # "env" is no message kind (the clock carries the environment): a key outside the space, refused too
    per_vehicle = [f"fleet/{fleet}/auv/{vid}/{kind}" for vid in IDS for kind in ("tick", "state", "plan", "cmd",
                                                                                   "env", "status")]
    return per_vehicle + [f"fleet/{fleet}/{k}" for k in ("formation", "formation/request", "clock", "control")]


def test_malformed_payloads_on_every_key_are_rejected_and_change_nothing(tmp_path):
    """Also: a plain Zenoh session with msgpack alone (no project code) decodes the fleet's states (each inside its
    vehicle's tick message). The fleet runs --insecure: the payloads reach the checks behind the access control
    (which, by default, refuses them on every key but a sender's own: tests/fleet/test_security.py)."""
    duration = 300
    proc, endpoint = start_fleet(tmp_path, "--insecure", "--duration", str(duration))
    states: list[dict] = []
    lock = threading.Lock()

    injecting = threading.Event()

    def on_state(sample: zenoh.Sample) -> None:
        if not injecting.is_set():  # afterwards the test's own garbage arrives here too
            with lock:
                states.append(msgpack.unpackb(sample.payload.to_bytes())["parts"]["state"])

    conf = zenoh.Config.from_json5(json.dumps({"mode": "client", "connect": {"endpoints": [endpoint]},
                                               "scouting": {"multicast": {"enabled": False}}}))
    wait_for(lambda: (tmp_path / "run.mcap").exists(), 60, "the router")  # the log opens once the router is up
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber("fleet/case1/auv/*/tick", on_state)
        wait_for(lambda: len(states) > 30, 60, "states from the running fleet")
        injecting.set()
        for _ in range(3):  # while the fleet runs
            for key in every_key("case1"):
                for payload in malformed_payloads():
                    session.put(key, payload)
            time.sleep(0.3)
        sub.undeclare()
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr

    with lock:
        plain = [s for s in states if s["id"] == "auv1"]
    assert plain and all(len(s["eta"]) == 6 and isinstance(s["t"], float) for s in plain)

    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["rejected_total"] >= 3 * len(every_key("case1"))  # the supervisor sees every key
    statuses = read_topic(tmp_path / "run.mcap", "fleet/case1/auv/auv1/status")
    assert statuses[-1]["rejected"] > 0  # the follower rejected what was sent to its keys
    scenario, _ = load_scenario_file(CASE1)
    clean = Simulation(scenario).run(duration)
    for vid in IDS:
        _, logged = logged_states(tmp_path / "run.mcap", "case1", vid)
        assert np.max(np.abs(logged - clean.states(vid))) <= 1e-9, vid


def _children(pid: int) -> list[psutil.Process]:
    return psutil.Process(pid).children(recursive=True)


def test_sigint_mid_run_leaves_no_process_and_a_readable_log(tmp_path):
    proc, _ = start_fleet(tmp_path)
    wait_for(lambda: len(_children(proc.pid)) >= 3 and (tmp_path / "run.mcap").exists(), 60, "the fleet")
    children = _children(proc.pid)
    time.sleep(1.5)  # mid-run: the 800 s of case 1 take 3 to 6 s at this machine's real-time factors
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        assert {m.name: m.metadata for m in reader.iter_metadata()}["summary"]["outcome"] == "interrupted"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "interrupted" and 0 < summary["ticks"] < 800


def test_a_vehicle_that_dies_without_restarts_fails_the_run_with_its_name(tmp_path):
    proc, _ = start_fleet(tmp_path, "--restarts", "0")
    wait_for(lambda: len(_children(proc.pid)) >= 3, 60, "the fleet")
    time.sleep(2.0)
    victim = next(c for c in _children(proc.pid) if c.name() == "fleet-auv2" or "auv2" in c.cmdline())
    victim.kill()
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "auv2" in stderr and "FAILED" in stderr
    assert json.loads((tmp_path / "summary.json").read_text())["outcome"] == "failed"


def test_a_broken_scenario_is_refused_naming_the_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(CASE1.read_text().replace("duration = 800.0", 'duration = "long"'))
    done = subprocess.run(fleet_command("run", str(bad), "--out", str(tmp_path / "out")), capture_output=True,
                          text=True, env=ENV, timeout=60)
    assert done.returncode == 2
    assert str(bad) in done.stderr and "duration" in done.stderr
    broken = tmp_path / "broken.toml"
    broken.write_text("[formation\n")
    done = subprocess.run(fleet_command("run", str(broken)), capture_output=True, text=True, env=ENV, timeout=60)
    assert done.returncode == 2 and "not valid TOML" in done.stderr


def test_the_formation_of_a_running_fleet_changes_from_the_command_line(tmp_path):
    proc, endpoint = start_fleet(tmp_path, "--duration", "1500")  # long enough to still run when the requests come
    wait_for(lambda: (tmp_path / "run.mcap").exists(), 60, "the fleet")
    swap = tmp_path / "swap.toml"
    swap.write_text('[formation]\ntransition = "smooth"\nblend_time = 60.0\n'
                    '[[formation.phases]]\nt = 0.0\noffsets = { auv1 = [-10.0, 10.0, 0.0], auv2 = [-10.0, -10.0, 0.0] }\n'
                    '[[formation.phases]]\nt = 200.0\noffsets = { auv1 = [-10.0, -10.0, 0.0], auv2 = [-10.0, 10.0, 0.0] }\n')
    bad = tmp_path / "bad.toml"
    bad.write_text('[formation]\n[[formation.phases]]\nt = 0.0\noffsets = { auv1 = [0.0, 5.0, 0.0] }\n')
    for f in (bad, swap):
        sent = subprocess.run(fleet_command("formation", str(f), "--fleet", "case1", "--connect", endpoint,
                                            "--credentials", str(tmp_path / "credentials" / "operator.json")),
                              capture_output=True, text=True, env=ENV, timeout=60)
        assert sent.returncode == 0, sent.stderr
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    formations = read_topic(tmp_path / "run.mcap", "fleet/case1/formation")
    assert [f["seq"] for f in formations] == [0, 1]  # the bad one (auv2 missing) was refused by the leader
    assert formations[1]["transition"] == "smooth" and len(formations[1]["phases"]) == 2
    assert read_topic(tmp_path / "run.mcap", "fleet/case1/auv/auv0/status")[-1]["rejected"] == 1
    times, leader = logged_states(tmp_path / "run.mcap", "case1", "auv0")
    _, auv1 = logged_states(tmp_path / "run.mcap", "case1", "auv1")
    psi = leader[-1, 5]
    sway = -math.sin(psi) * (auv1[-1, 0] - leader[-1, 0]) + math.cos(psi) * (auv1[-1, 1] - leader[-1, 1])
    assert sway < -5.0  # auv1 went over to port


def test_real_time_runs_on_the_wall_clock(tmp_path):
    start = time.monotonic()
    done = run_fleet(tmp_path, "--clock", "realtime", "--duration", "6")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["clock"] == "realtime" and summary["ticks"] == 6
    assert 5.0 <= summary["run_time_s"] <= 9.0
    assert all("deadline_misses" in v for v in summary["vehicles"].values())
    assert time.monotonic() - start >= 5.0  # the first tick runs in lockstep, the other five on the wall clock


def test_real_time_with_plans_sent_when_they_change(tmp_path):
    """The bench's formation on the wall clock with sparse plans: with a tolerance no plan exceeds, followers send
    their first plan and then one every max_age_s (10 s), and every vehicle still finds the plans the clocks name
    (a named plan it could not have would be counted as rejected)."""
    from fleet.bench import scenario_text

    scenario = tmp_path / "bench2.toml"
    scenario.write_text(scenario_text(2, 12.0, plan_tolerance=1000.0))
    done = run_fleet(tmp_path / "run", "--clock", "realtime", scenario=scenario)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["ticks"] == 12 and summary["rejected_total"] == 0
    assert all("late_inputs" in v for v in summary["vehicles"].values())
    mcap = tmp_path / "run" / "run.mcap"
    served = len(read_topic(mcap, "fleet/bench2/auv/auv0/state"))
    assert len(read_topic(mcap, "fleet/bench2/auv/auv0/plan")) == served  # the leader's, every tick
    for vid in ("auv1", "auv2"):
        assert [msg["k"] for msg in read_topic(mcap, f"fleet/bench2/auv/{vid}/plan")] == [0, 10]
        assert all(m["rejected"] == 0 for m in read_topic(mcap, f"fleet/bench2/auv/{vid}/status"))
