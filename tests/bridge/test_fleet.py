"""A mixed fleet under `fleet run`: a leader bridged over MAVLink to the test vehicle, a simulated follower."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import time

import numpy as np

from fleet import resources
from fleet.mcaplog import read_topic
from tests.bridge.conftest import wait_for
from tests.fleet.runs import ENV, fleet_command, logged_states

SCENARIO = """
name = "mixed"
fleet = "mixed"
duration = {duration}
[environment.current]
speed = 0.05
direction_deg = 90.0
[formation]
[[formation.phases]]
t = 0.0
offsets = {{ auv1 = [-12.0, 0.0, 0.0] }}

[[vehicles]]
id = "rov0"
role = "leader"
model = "bluerov2"
backend = "mavlink"
connection = "{connection}"
bridge = {{ position_timeout = 30.0 }}
eta = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
program = [{{ t = 0.0, surge = 40.0 }}]

[[vehicles]]
id = "auv1"
role = "follower"
controller = "mpc"
eta = [-12.0, 0.0, 2.0, 0.0, 0.0, 0.0]
nu = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
actuators = [300.0, 0.0, 0.0]
mpc = {{ limits = {{ min_input = [100.0, -1.0, -1.0] }} }}
"""


def test_fleet_run_flies_a_leader_bridged_to_the_mavlink_test_vehicle(tmp_path, vehicles):
    vehicle = vehicles("--position-delay", "1.0", "--start", "0", "0", "2", "0")
    scenario = tmp_path / "mixed.toml"
    scenario.write_text(SCENARIO.format(duration=12.0, connection=vehicle.bridge_link))
    done = subprocess.run(fleet_command("run", str(scenario), "--out", str(tmp_path / "out"), "--no-progress"),
                          capture_output=True, text=True, env=ENV, timeout=180)
    assert done.returncode == 0, done.stderr + (tmp_path / "out" / "logs" / "rov0.log").read_text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["outcome"] == "completed" and summary["ticks"] == 12
    assert summary["run_time_s"] >= 10.0  # the bridged vehicle paces the lockstep fleet: one period per tick
    times, leader = logged_states(tmp_path / "out" / "run.mcap", "mixed", "rov0")
    assert leader[-1, 0] - leader[0, 0] > 2.0  # the real (test) vehicle moved north under its program
    assert np.all(np.isfinite(leader))
    status = read_topic(tmp_path / "out" / "run.mcap", "fleet/mixed/auv/rov0/status")
    assert status and all(s["status"] in ("solved",) or s["status"].startswith("bridge:") for s in status)


MIXED = resources.scenario("mixed")


def test_the_mixed_fleet_scenario_holds_formation_with_a_bridged_follower(tmp_path, vehicles):
    """REMUS 100 leader, a simulated BlueROV2 follower and one bridged to the MAVLink test vehicle."""
    from vehicles.formation import FormationSchedule
    from vehicles.metrics import formation_errors, steady_state_error

    vehicle = vehicles("--position-delay", "2.0", "--start", "-6", "-4", "2", "0")
    duration = 70.0  # the steady-state window (its last quarter) starts some 30 s after the telemetry cut
    scenario = tmp_path / "mixed.toml"
    scenario.write_text(MIXED.read_text().replace("udpin:127.0.0.1:14551", vehicle.bridge_link)
                        .replace("duration = 180.0", f"duration = {duration}"))
    fleet = subprocess.Popen(fleet_command("run", str(scenario), "--out", str(tmp_path / "out"), "--no-progress"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    wait_for(lambda: (tmp_path / "out" / "run.mcap").exists(), 120)
    time.sleep(18.0)
    vehicle.signal(signal.SIGUSR1)  # the test vehicle goes silent: a telemetry cut
    time.sleep(4.0)
    vehicle.signal(signal.SIGUSR1)  # and comes back
    _, stderr = fleet.communicate(timeout=400)
    assert fleet.returncode == 3, stderr  # degraded: a vehicle flew under a fault
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["faulted"] == ["rov2"] and 1 <= summary["vehicles"]["rov2"]["faulted_s"] <= 15
    mcap = tmp_path / "out" / "run.mcap"
    status = [s["status"] for s in read_topic(mcap, "fleet/mixed/auv/rov2/status")]
    cut = [i for i, s in enumerate(status) if s.startswith("bridge:")]
    assert cut and status[cut[0]].startswith("bridge:telemetry"), status  # stable codes, no ages: few keys
    assert {code for key in summary["vehicles"]["rov2"]["status"] if key != "solved"
            for code in key.removeprefix("bridge:").split(",")} <= {"telemetry", "heartbeat"}
    stale = [m["faults"] for m in read_topic(mcap, "fleet/mixed/auv/rov2/state") if "faults" in m]
    assert stale and stale[0]["telemetry"] <= 2.0  # noticed within 2 s of the cut, the state marked
    assert len(cut) <= 15 and all(s == "solved" for s in status[-20:])  # and resumed once fresh
    sticks = vehicle.events("manual_control")
    assert sticks and all(e["accepted"] and e["sysid"] == 255 for e in sticks)  # only from the configured GCS id
    times, leader = logged_states(mcap, "mixed", "auv0")
    schedule = FormationSchedule.from_dict(read_topic(mcap, "fleet/mixed/formation")[-1])
    for vid in ("rov1", "rov2"):
        _, follower = logged_states(mcap, "mixed", vid)
        assert follower.shape == (len(times), 20)  # the BlueROV2's state: eta, nu, eight thrusts
        errors = formation_errors(times, leader[:, 0:6], follower[:, 0:6], schedule, vid)
        steady = steady_state_error(times, errors, 0.0, duration)
        print(vid, "steady-state |error| [surge, sway, heave] m:", np.round(steady, 3))
        assert np.all(steady <= 0.3), (vid, steady)


def test_a_bridged_vehicle_whose_process_is_lost_is_restarted_and_flies_on_from_its_telemetry(tmp_path, vehicles):
    """The bridged leader's process SIGKILLed mid-run: the launcher restarts it, the new process connects to the
    same (test) vehicle and takes over from the vehicle's own telemetry; the follower flies on meanwhile."""
    import psutil

    vehicle = vehicles("--position-delay", "1.0", "--start", "0", "0", "2", "0")
    scenario = tmp_path / "mixed.toml"
    scenario.write_text(SCENARIO.format(duration=20.0, connection=vehicle.bridge_link))
    fleet = subprocess.Popen(fleet_command("run", str(scenario), "--out", str(tmp_path / "out"), "--no-progress"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        seen = []
        while not any(" 30%" in line for line in seen[-1:]):
            line = fleet.stderr.readline()
            assert line, "".join(seen)
            seen.append(line)
        next(c for c in psutil.Process(fleet.pid).children() if c.name().endswith("rov0")).kill()
        _, rest = fleet.communicate(timeout=180)
    finally:
        for child in psutil.Process().children(recursive=True):
            if child.pid != vehicle.proc.pid:
                child.kill()
    assert fleet.returncode == 3, "".join(seen) + rest  # degraded: a vehicle was lost
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["lost"] == {"rov0": 1} and summary["ticks"] == 20
    assert [e["what"] for e in summary["events"] if e.get("id") == "rov0"] == ["lost", "restarting", "rejoined"]
    times, leader = logged_states(tmp_path / "out" / "run.mcap", "mixed", "rov0")
    assert np.all(np.isfinite(leader)) and leader[-1, 0] - leader[0, 0] > 2.0  # it flew on its program again


def test_a_bridged_vehicle_meets_the_real_time_deadlines(tmp_path, vehicles):
    """Under the real-time clock a bridged vehicle returns its state a margin before the period ends (its
    telemetry then, carried on to the period's end by its own velocity), so it reaches the supervisor in time."""
    vehicle = vehicles("--position-delay", "1.0", "--start", "0", "0", "2", "0")
    scenario = tmp_path / "mixed.toml"
    scenario.write_text(SCENARIO.format(duration=20.0, connection=vehicle.bridge_link))
    done = subprocess.run(fleet_command("run", str(scenario), "--out", str(tmp_path / "out"), "--no-progress",
                                        "--clock", "realtime"), capture_output=True, text=True, env=ENV, timeout=180)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["ticks"] == 20, done.stderr
    rov0 = summary["vehicles"]["rov0"]
    assert rov0["deadline_misses"] == 0, summary["deadline_misses_first"]
    assert rov0["deadline_slack_ms"]["p50"] >= 150.0, rov0  # the margin (a quarter of the 1 s period) is kept
    times, leader = logged_states(tmp_path / "out" / "run.mcap", "mixed", "rov0")
    assert np.all(np.isfinite(leader)) and leader[-1, 0] - leader[0, 0] > 2.0


FRAMED = """
name = "framed"
fleet = "framed"
duration = 8.0
[frame]
origin = [56.0, 10.0]
[formation]
[[formation.phases]]
t = 0.0
offsets = {{ auv1 = [-12.0, 0.0, 0.0] }}

[[vehicles]]
id = "rov0"
role = "leader"
model = "bluerov2"
backend = "mavlink"
connection = "{connection}"
bridge = {{ position_timeout = 30.0 }}
eta = [84.85, 84.85, 2.0, 0.0, 0.0, 0.0]
program = [{{ t = 0.0, surge = 40.0 }}]

[[vehicles]]
id = "auv1"
role = "follower"
controller = "mpc"
eta = [72.85, 84.85, 2.0, 0.0, 0.0, 0.0]
nu = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
actuators = [300.0, 0.0, 0.0]
mpc = {{ limits = {{ min_input = [100.0, -1.0, -1.0] }} }}
"""


def test_a_bridged_vehicle_away_from_the_fleets_origin_reboots_mid_run_and_the_run_says_so(tmp_path, vehicles):
    """The bridged leader starts 120 m north-east of the scenario's [frame] origin, its own EKF origin elsewhere;
    its autopilot reboots mid-run (SIGUSR2 with --usr2 reboot: disarmed, a new EKF origin where it is). Its logged
    positions are in the fleet's frame and do not jump; the summary counts the fault codes raised, the report the
    origin change, and the states from before the new origin came are left out of tracking."""
    from bridge import convert
    from fleet.report.cli import build_report

    fleet_e7 = (560_000_000, 100_000_000)
    home = [f"{v * 1e-7:.9f}" for v in convert.offset_geodetic(84.85, 84.85, *fleet_e7)]
    origin = [f"{v * 1e-7:.9f}" for v in convert.offset_geodetic(-50.0, 200.0, *fleet_e7)]
    # after its reboot, no telemetry until the bridge asks again (its stale fault 1 s on), and no position for 2.5 s:
    # at least one tick's state is stale
    vehicle = vehicles("--position-delay", "2.5", "--home", *home, "--origin", *origin, "--start", "0", "0", "2", "0",
                       "--usr2", "reboot")
    scenario = tmp_path / "framed.toml"
    scenario.write_text(FRAMED.format(connection=vehicle.bridge_link))
    out = tmp_path / "out"
    fleet = subprocess.Popen(fleet_command("run", str(scenario), "--out", str(out), "--no-progress"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    seen = []
    while not re.search(r"sim +3 s", "".join(seen[-1:])):  # three ticks flown
        line = fleet.stderr.readline()
        assert line, "".join(seen)
        seen.append(line)
    vehicle.signal(signal.SIGUSR2)  # the autopilot reboots
    _, rest = fleet.communicate(timeout=120)
    assert fleet.returncode == 3, "".join(seen) + rest  # degraded: the vehicle flew under faults
    summary = json.loads((out / "summary.json").read_text())
    rov0 = summary["vehicles"]["rov0"]
    print("rov0 faults raised:", rov0["faults_raised"], "faulted_s:", rov0["faulted_s"])
    assert summary["faulted"] == ["rov0"] and rov0["faults_raised"]["ekf_origin"] == 1
    assert {"disarmed", "telemetry"} <= set(rov0["faults_raised"])  # a reboot disarms; its streams stop
    mcap = out / "run.mcap"
    times, states = logged_states(mcap, "framed", "rov0")
    steps = np.linalg.norm(np.diff(states[:, 0:2], axis=0), axis=1)
    print("rov0 positions (fleet frame):", np.round(states[:, 0:2], 2).tolist(), "largest step", steps.max())
    assert np.linalg.norm(states[0, 0:2] - [84.85, 84.85]) < 0.2 and steps.max() < 1.0  # placed, no jump
    # the last state: the vehicle drifting, disarmed, placed again from its new origin
    truth = convert.ned_from_geodetic(*vehicle.events("state")[-1]["geo_e7"], *fleet_e7)
    print("rov0 last position off the truth (m):", np.linalg.norm(states[-1, 0:2] - truth))
    assert np.linalg.norm(states[-1, 0:2] - truth) < 0.15
    report = build_report(out, figures=False)
    stale = report["vehicles"]["stale_states"]["rov0"]
    assert report["vehicles"]["origin_changes"] == {"rov0": 1} and 1 <= stale <= 3
    assert any(w.startswith("rov0: its EKF origin changed 1 time") for w in report["warnings"])
