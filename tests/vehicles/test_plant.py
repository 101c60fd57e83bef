"""The simulated plant refuses what would break its state."""

import numpy as np
import pytest

from vehicles.plant import SimulatedPlant
from vehicles.scenario import load_scenario_file
from tests.fleet.runs import CASE1


def follower():
    scenario, _ = load_scenario_file(CASE1)
    return scenario.vehicles[1], scenario.dt


def test_a_step_that_would_diverge_is_refused_and_the_state_kept():
    spec, dt = follower()
    plant = SimulatedPlant(spec.model, spec.x0, dt)
    before = plant.state()
    huge_force = np.r_[np.zeros(6), np.full(6, 1e4)]  # finite, within the clock's limits, but the model blows up
    with pytest.raises(ValueError, match="diverged"):
        plant.apply(spec.x0[12:], huge_force, 1.0)
    assert np.array_equal(plant.state(), before)
    after = plant.apply(spec.x0[12:], np.zeros(12), 1.0)  # and it goes on from there
    assert np.isfinite(after).all() and not np.array_equal(after, before)


def test_non_finite_inputs_are_refused():
    spec, dt = follower()
    plant = SimulatedPlant(spec.model, spec.x0, dt)
    with pytest.raises(ValueError, match="non-finite"):
        plant.apply(spec.x0[12:], np.full(12, np.nan), 1.0)
