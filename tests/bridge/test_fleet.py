"""A mixed fleet under `fleet run`: a leader bridged over MAVLink to the test vehicle, a simulated follower."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from fleet.mcaplog import read_topic
from tests.bridge.conftest import ROOT, free_udp_port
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
connection = "udpin:127.0.0.1:{port}"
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
mpc = {{ min_input = [100.0, -1.0, -1.0] }}
"""


def test_fleet_run_flies_a_leader_bridged_to_the_mavlink_test_vehicle(tmp_path):
    port = free_udp_port()
    scenario = tmp_path / "mixed.toml"
    scenario.write_text(SCENARIO.format(duration=12.0, port=port))
    vehicle = subprocess.Popen([sys.executable, "-m", "bridge.testvehicle", "--link", f"udpout:127.0.0.1:{port}",
                                "--position-delay", "1.0", "--start", "0", "0", "2", "0"], cwd=ROOT, env=ENV,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        done = subprocess.run(fleet_command("run", str(scenario), "--out", str(tmp_path / "out"), "--no-progress"),
                              capture_output=True, text=True, env=ENV, timeout=180)
    finally:
        vehicle.terminate()
        vehicle.wait(timeout=10)
    assert done.returncode == 0, done.stderr + (tmp_path / "out" / "logs" / "rov0.log").read_text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["outcome"] == "completed" and summary["ticks"] == 12
    assert summary["run_time_s"] >= 10.0  # the bridged vehicle paces the lockstep fleet: one period per tick
    times, leader = logged_states(tmp_path / "out" / "run.mcap", "mixed", "rov0")
    assert leader[-1, 0] - leader[0, 0] > 2.0  # the real (test) vehicle moved north under its program
    assert np.all(np.isfinite(leader))
    status = read_topic(tmp_path / "out" / "run.mcap", "fleet/mixed/auv/rov0/status")
    assert status and all(s["status"] in ("solved",) or s["status"].startswith("bridge:") for s in status)
