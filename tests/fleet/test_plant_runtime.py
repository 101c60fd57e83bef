"""A fleet whose simulated plants differ from their models flies in its processes as it does in process."""

from __future__ import annotations

import tomllib

import numpy as np

from fleet.simulation import Simulation
from tests.fleet.runs import CASE1, logged_states, run_fleet
from vehicles.scenario import load_scenario_file

PLANTS = """
[vehicles.plant]
{}
"""


def test_perturbed_plants_fly_the_same_in_vehicle_processes(tmp_path):
    """Each vehicle process builds its plant from the scenario as the in-process simulation does: the leader's,
    and both followers' (one with more drag, less thrust and weaker fins, one with less drag), to 1e-9."""
    text = CASE1.read_text().replace("duration = 800.0", "duration = 40.0")
    tables = {"auv0": "mass = 1.1", "auv1": "drag = 1.3\nthrust = 0.9\nfin_lift = 0.8", "auv2": "drag = 0.7"}
    blocks = text.split("[[vehicles]]")
    for i, block in enumerate(blocks[1:], start=1):
        vid = tomllib.loads(block.split("[vehicles.mpc")[0])["id"]
        blocks[i] = block.rstrip("\n") + "\n" + PLANTS.format(tables[vid]) + "\n"
    scenario_file = tmp_path / "case1-plants.toml"
    scenario_file.write_text("[[vehicles]]".join(blocks))
    scenario, _ = load_scenario_file(scenario_file)
    assert all(v.plant is not None for v in scenario.vehicles)
    expected = Simulation(scenario).run()
    done = run_fleet(tmp_path / "run", scenario=scenario_file)
    assert done.returncode == 0, done.stderr
    for vid in ("auv0", "auv1", "auv2"):
        _, states = logged_states(tmp_path / "run" / "run.mcap", "case1", vid)
        assert states.shape == expected.states(vid).shape
        assert np.max(np.abs(states - expected.states(vid))) <= 1e-9
