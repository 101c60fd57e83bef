"""The follower controllers fly a thruster vehicle (the BlueROV2) as they fly the REMUS 100."""

import math
import tomllib

import numpy as np
import pytest

from fleet.backend import SimBackend
from fleet.resources import scenarios
from fleet.simulation import Simulation
from vehicles.metrics import formation_errors, steady_state_error
from vehicles.models import get_model
from vehicles.scenario import load_scenario

MIXED = scenarios()["mixed"]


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


# a light, low-drag BlueROV2 like ArduSub's simulated one: 10.5 kg, no added mass or linear damping in surge, sway
# and heave, 3.1 v^2 N of drag on each
LIGHT = {"mass": 10.5, "x_udot": 0.0, "y_vdot": 0.0, "z_wdot": 0.0, "x_u": 0.0, "z_w": 0.0,
         "x_uu": 3.1, "y_vv": 3.1, "z_ww": 3.1}
CASES = {
    # the light vehicle, its controller's model a little off (an identification's error)
    "light-surge-inertia-1pc-high": ({**LIGHT, "x_udot": 0.105}, LIGHT, None),
    "light-every-inertia-10pc-high": ({**LIGHT, "x_udot": 1.05, "y_vdot": 1.05, "z_wdot": 1.05, "n_rdot": 0.28},
                                      LIGHT, None),
    # a heavier, draggier, stronger vehicle than the nominal model it is flown on
    "drag-plant-nominal-model": ({}, None, {"drag": 0.6, "thrust": 1.3, "mass": 0.8, "added_mass": 0.5}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_mixed_scenarios_tuning_holds_a_vehicle_that_is_not_its_model(case):
    """mixed.toml's BlueROV2 tuning as shipped, on a plant that its controller's model gets wrong: within 0.3 m of
    the slot from 60 s on, every step solved. With two moves and a weight of 30 on the increments (n_c 2, the REMUS
    100's) the light vehicle's command alternates from one period to the next and grows (13.8 m over 600 s at 1 % in
    surge), and the drag plant is lost (over 200 m)."""
    model_params, light_plant, plant_factors = CASES[case]
    data = simulated_mixed_fleet("mpc")
    rov2 = next(v for v in data["vehicles"] if v["id"] == "rov2")
    rov2["model_params"] = model_params
    if plant_factors is not None:
        rov2["plant"] = plant_factors
    scenario = load_scenario(data, "mixed.toml")
    sim = Simulation(scenario)
    if light_plant is not None:
        spec = scenario.vehicle("rov2")
        sim.nodes["rov2"].backend = SimBackend(get_model("bluerov2", **light_plant), spec.x0, scenario.dt)
    log = sim.run(300.0)
    errors = formation_errors(log.times, log.states("auv0")[:, 0:6], log.states("rov2")[:, 0:6],
                              scenario.schedule, "rov2")
    assert np.max(np.linalg.norm(errors[log.times >= 60.0], axis=1)) <= 0.3
    assert set(log.vehicles["rov2"].status) == {"solved"}


@pytest.mark.parametrize("bow_heading", [None, 0.0])
def test_a_follower_that_moves_sideways_holds_its_bow_on_the_slots_course_only_with_bow_heading(bow_heading):
    """The light vehicle, its model exact, starts 40 degrees off the leader's heading. Its course is the slot's
    whatever its bow does (surge and sway alike), so with mixed.toml's bow_heading its bow comes round within 2
    degrees by 30 s and stays; without the term (0) nothing holds it and it wanders beyond 5 degrees. (A larger
    weight than mixed.toml's, 1.5, loses the drag plant of the test above on the nominal model.)"""
    data = simulated_mixed_fleet("mpc")
    rov2 = next(v for v in data["vehicles"] if v["id"] == "rov2")
    rov2["model_params"] = dict(LIGHT)
    rov2["eta"][5] = math.radians(40.0)
    if bow_heading is not None:
        rov2["mpc"]["weights"]["bow_heading"] = bow_heading
    scenario = load_scenario(data, "mixed.toml")
    sim = Simulation(scenario)
    sim.nodes["rov2"].backend = SimBackend(get_model("bluerov2", **LIGHT), scenario.vehicle("rov2").x0, scenario.dt)
    log = sim.run(120.0)
    later = log.times >= 30.0
    off = np.degrees(np.abs(log.states("rov2")[later, 5] - log.states("auv0")[later, 5]))
    errors = formation_errors(log.times, log.states("auv0")[:, 0:6], log.states("rov2")[:, 0:6],
                              scenario.schedule, "rov2")
    assert np.max(np.linalg.norm(errors[log.times >= 60.0], axis=1)) <= 0.05
    if bow_heading is None:
        assert np.max(off) <= 2.0
    else:
        assert np.max(off) > 5.0
