"""A scenario's [vehicles.plant] table: what it loads, what it refuses, and a plant that really differs."""

import math

import numpy as np
import pytest

from fleet.backend import make_backend, sim_backend
from fleet.cases import case1
from vehicles.models import get_model, make_env
from vehicles.models.dynamics import advance
from vehicles.plant import PlantTable, plant_model
from vehicles.scenario import ScenarioError, load_scenario

ROV = {"model": "bluerov2", "actuators": [0.0] * 8}


def with_plant(table, vehicle=1, **fields):
    data = case1()
    data["vehicles"][vehicle].update(fields, plant=table)
    return data


def test_no_table_is_the_nominal_model_itself():
    sc = load_scenario(case1())
    assert all(v.plant is None and v.plant_model is v.model for v in sc.vehicles)
    assert load_scenario(with_plant({})).vehicles[1].plant is None  # an empty table changes nothing
    for name in ("remus100", "bluerov2"):  # every factor at 1: the model's own array, to the bit
        model = get_model(name)
        given = {"mass": 1.0, "added_mass": 1.0, "drag": 1.0, "thrust": 1.0, "buoyancy_n": 0.0}
        assert np.array_equal(plant_model(model, PlantTable(**given)).params, model.params)


def test_the_table_perturbs_the_plant_only():
    sc = load_scenario(with_plant({"drag": 1.3, "thrust": 0.9, "fin_lift": 0.8}))
    spec, nominal = sc.vehicles[1], get_model("remus100")
    assert np.array_equal(spec.model.params, nominal.params)  # what the controller predicts with
    assert not np.array_equal(spec.plant_model.params, nominal.params)
    assert sim_backend(spec, sc).model is spec.plant_model
    assert make_backend(spec, sc).model is spec.plant_model  # a vehicle process's plant, the same
    assert sim_backend(sc.vehicles[2], sc).model is sc.vehicles[2].model  # the other follower is nominal
    leader = load_scenario(with_plant({"mass": 1.2}, vehicle=0)).vehicles[0]  # a leader may have one too
    assert leader.plant is not None


REFUSED = [
    ({"drag": 0.4}, {}, r"bad.toml: vehicles\[1\]\.plant\.drag: expected a factor from 0.5 to 2 .*got 0.4"),
    ({"thrust": 2.5}, {}, r"vehicles\[1\]\.plant\.thrust: expected a factor from 0.5 to 2"),
    ({"mass": math.nan}, {}, r"vehicles\[1\]\.plant\.mass: expected a finite number"),
    ({"fin_lift": 0.8}, ROV, r"vehicles\[1\]\.plant\.fin_lift: the bluerov2 has no fins"),
    ({"buoyancy_n": 16.0}, {}, (r"vehicles\[1\]\.plant\.buoyancy_n: expected at most 15.2 N either way \(5% of "
                                r"the remus100's weight")),
    ({"buoyancy_n": -7.0}, ROV, r"vehicles\[1\]\.plant\.buoyancy_n: expected at most 6.63 N"),
    ({"lift": 1.1}, {}, r"vehicles\[1\]\.plant: unknown field 'lift'; known: mass, added_mass, drag"),
    ({"drag": 1.1}, {"backend": "mavlink", "connection": "udpin:0.0.0.0:14550", **ROV},
     r"vehicles\[1\]\.plant: only with backend 'sim'"),
]


@pytest.mark.parametrize("table, fields, message", REFUSED)
def test_a_bad_table_is_refused_at_load_naming_the_field(table, fields, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(with_plant(table, **fields), "bad.toml")


def open_loop(model, x0, u, seconds=30.0):
    return advance(model.model_id, x0, u, make_env(), model.params, seconds, 0.05)


def test_a_perturbed_remus100_flies_otherwise_in_open_loop():
    """The same start and commands, 30 s without a controller: each factor moves the plant the way physics says."""
    nominal = get_model("remus100")
    cruise = nominal.initial_state([0, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0.0, 0.0])
    turn = np.array([896.0, math.radians(10.0), 0.0])
    ahead = np.array([896.0, 0.0, 0.0])

    def flown(u, x0=cruise, **factors):
        return open_loop(nominal, x0, u), open_loop(plant_model(nominal, PlantTable(**factors)), x0, u)

    base, more_drag = flown(ahead, drag=1.3)
    assert more_drag[6] < base[6] - 0.1 and more_drag[0] < base[0] - 2.0  # slower, behind
    base, less_thrust = flown(ahead, thrust=0.9)
    assert less_thrust[6] < base[6] - 0.03
    base, weaker_fins = flown(turn, fin_lift=0.8)
    assert 0.7 < weaker_fins[11] / base[11] < 0.9  # a turn's rate follows the rudder's lift
    base, floating = flown(ahead, buoyancy_n=10.0)
    assert floating[2] < base[2] - 0.5  # rises
    rest = nominal.initial_state([0, 0, 20, 0, 0, 0], actuators=[896.0, 0.0, 0.0])
    base, heavier = flown(ahead, rest, mass=1.5)
    assert heavier[0] < base[0] - 0.5  # a heavier hull gathers way more slowly
    base, more_added = open_loop(nominal, cruise, turn, 1.0), open_loop(
        plant_model(nominal, PlantTable(added_mass=2.0)), cruise, turn, 1.0)
    assert more_added[11] < 0.9 * base[11]  # the added inertia in yaw, as big as the hull's, slows a turn's start


def test_a_perturbed_bluerov2_flies_otherwise_in_open_loop():
    nominal = get_model("bluerov2")
    x0 = nominal.initial_state([0, 0, 5, 0, 0, 0])
    surge = np.array([30.0, 0.0, 0.0, 0.0])
    base = open_loop(nominal, x0, surge)
    weaker = open_loop(plant_model(nominal, PlantTable(thrust=0.8)), x0, surge)
    # at a steady speed the drag, 13.7 u + 141 u^2, balances the thrust: 80 % of 30 N gives this speed
    expected = (-13.7 + math.sqrt(13.7**2 + 4 * 141 * 24.0)) / (2 * 141)
    assert weaker[6] == pytest.approx(expected, rel=1e-3) and weaker[6] < base[6]
    draggier = open_loop(plant_model(nominal, PlantTable(drag=1.5)), x0, surge)
    assert draggier[6] < base[6] - 0.03
    sinking = open_loop(plant_model(nominal, PlantTable(buoyancy_n=-5.0)), x0, np.zeros(4))
    assert sinking[2] > x0[2] + 0.5
