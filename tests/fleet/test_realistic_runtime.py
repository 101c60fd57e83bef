"""A realistic fleet (plants off their models, followers on their own navigation) flies in its processes as it
does in process: the true states and the navigation estimates alike."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from fleet import resources
from fleet.mcaplog import read_topic
from fleet.simulation import Simulation
from tests.fleet.runs import logged_states, run_fleet
from vehicles.scenario import load_scenario_file

DURATION = 40.0


def test_a_realistic_fleet_flies_the_same_in_vehicle_processes_and_logs_its_estimates(tmp_path):
    path = resources.scenario("case1-realistic")
    scenario, _ = load_scenario_file(path)
    assert all(v.navigation is not None and v.navigation.relative_fix is not None for v in scenario.followers)
    expected = Simulation(dataclasses.replace(scenario, duration=DURATION)).run()
    done = run_fleet(tmp_path / "run", "--duration", str(DURATION), scenario=path)
    assert done.returncode in (0, 3), done.stderr  # completed, or degraded (and then it says why)
    mcap = tmp_path / "run" / "run.mcap"
    for vid in ("auv0", "auv1", "auv2"):
        _, states = logged_states(mcap, scenario.fleet, vid)
        assert np.max(np.abs(states - expected.states(vid))) <= 1e-9
    for vid in ("auv1", "auv2"):
        nav = read_topic(mcap, f"fleet/{scenario.fleet}/auv/{vid}/nav")
        estimates = np.array([m["eta"] + m["nu"] for m in nav])
        assert len(nav) == int(DURATION) and [m["k"] for m in nav] == list(range(int(DURATION)))
        assert np.max(np.abs(estimates - np.array(expected.vehicles[vid].nav)[:, 0:12])) <= 1e-9
        truth = expected.states(vid)[:-1, 0:3]
        assert 0.0 < np.sqrt(np.mean(np.sum((estimates[:, 0:2] - truth[:, 0:2]) ** 2, axis=1))) < 1.0  # not the truth
        assert nav[-1]["counts"]["relative_used"] > 10
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["outcome"] == ("degraded" if done.returncode == 3 else "completed")
