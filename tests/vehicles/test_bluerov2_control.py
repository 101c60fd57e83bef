"""The follower controllers fly a thruster vehicle (the BlueROV2) as they fly the REMUS 100."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from vehicles.metrics import formation_errors, steady_state_error
from vehicles.scenario import load_scenario
from fleet.simulation import Simulation

MIXED = Path(__file__).resolve().parents[2] / "deploy" / "scenarios" / "mixed.toml"


def simulated_mixed_fleet(controller: str) -> dict:
    """deploy/scenarios/mixed.toml with both BlueROV2 followers simulated, starting from rest."""
    data = tomllib.loads(MIXED.read_text())
    for v in data["vehicles"]:
        for key in ("backend", "connection", "bridge"):
            v.pop(key, None)
        if v["id"] != "auv0":
            v["nu"] = [0.0] * 6
            if controller == "pid":
                v["controller"] = "pid"
                v.pop("mpc", None)
    return data


@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_bluerov2_followers_hold_their_slots_behind_a_remus_leader(controller):
    scenario = load_scenario(simulated_mixed_fleet(controller), "mixed.toml")
    log = Simulation(scenario).run(120.0)
    leader = log.states("auv0")
    for vid in ("rov1", "rov2"):
        spec = scenario.vehicle(vid)
        errors = formation_errors(log.times, leader[:, 0:6], log.states(vid)[:, 0:6], scenario.schedule, vid)
        assert np.all(steady_state_error(log.times, errors, 0.0, 120.0) <= 0.3), vid
        commands = np.array(log.vehicles[vid].commands)
        assert np.all(commands >= spec.model.input_lower - 1e-9) and np.all(commands <= spec.model.input_upper + 1e-9)
        assert set(log.vehicles[vid].status) == {"solved"}
