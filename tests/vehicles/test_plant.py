"""The simulated plant refuses what would break its state."""

import numpy as np
import pytest

from vehicles.models import get_model, make_env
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


@pytest.mark.parametrize("name", ["remus100", "bluerov2"])
def test_each_model_integrates_at_its_largest_step_and_diverges_at_twice_it(name):
    """A scenario's dt may be at most the model's max_dt: there, held at full input either way for 200 s, the
    plant stays finite; at twice the step RK4 diverges (what the scenario reader protects a run from)."""
    model = get_model(name)
    env = make_env(np.array([0.1, 0.0, 0.0]))

    def flies(dt: float) -> bool:
        for command in (model.input_upper, model.input_lower):
            plant = SimulatedPlant(model, model.initial_state([0, 0, 20, 0, 0, 0], [0.5, 0, 0, 0, 0, 0]), dt)
            try:
                for _ in range(200):
                    plant.apply(command.copy(), env, 1.0)
            except ValueError:  # the plant refuses a step that diverges
                return False
        return True

    assert flies(model.max_dt)
    assert not flies(2 * model.max_dt)
