"""The estimators: convergence, their preparation between ticks changing no number, the disturbance estimator's
bounds, case 1 holding its slots with plants that differ from their model, and a navigating follower's current
keeping pace with a turn."""

import dataclasses

import numpy as np
import pytest

from fleet import resources
from fleet.cases import case1, case1_parts
from fleet.seeds import reseeded
from fleet.simulation import Simulation
from vehicles.control import mpc
from vehicles.control.estimator import CurrentEstimator, DisturbanceEstimator
from vehicles.metrics import formation_errors, steady_state_error, steady_window
from vehicles.models import make_env, remus100
from vehicles.models.dynamics import advance
from vehicles.plant import PlantTable, plant_model
from vehicles.scenario import load_scenario_file


def test_the_estimate_converges_on_a_constant_current():
    model = remus100()
    truth = np.array([0.2, -0.1, 0.0])
    estimator = CurrentEstimator(model, 1.0)
    x = np.zeros(model.n_state)
    x[6] = 1.5
    x[model.actuator_slice] = [900.0, 0.0, 0.0]
    u = np.array([900.0, 0.0, 0.0])
    for _ in range(60):
        estimator.commit(x, u)
        x = advance(model.model_id, x, u, make_env(truth), model.params, 1.0, 0.05)
        estimate = estimator.update(x)
    assert np.allclose(estimate, truth, atol=0.01)


@pytest.mark.parametrize("speed", [3.0, 10.0])
def test_both_estimates_converge_on_a_current_as_strong_as_a_scenario_may_give(speed):
    """3 m/s and the scenario check's 10 m/s, across the course of a vehicle started at 1.5 m/s: both estimators
    end at the water's current. Bounded below it, the rest of the current is a force times a speed through the
    water that the vehicle does not have, squared (the disturbance estimator's kilonewtons)."""
    model = remus100()
    truth = np.array([0.0, speed, 0.0])
    u = np.array([900.0, 0.0, 0.0])
    for estimator in (CurrentEstimator(model, 1.0), DisturbanceEstimator(model, 1.0)):
        x = model.initial_state([0, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [900.0, 0.0, 0.0])
        for _ in range(300):
            estimator.commit(x, u)
            x = advance(model.model_id, x, u, make_env(truth), model.params, 1.0, 0.05)
            estimate = estimator.update(x)[0:3]
        assert np.allclose(estimate, truth, atol=0.01), (type(estimator).__name__, estimate)


def prepared_and_lazy(make, plant, x, u, env) -> tuple[np.ndarray, ...]:
    """The estimates of 40 periods of a plant, prepared 0, 1 and 2 times between ticks, with a step that commits
    nothing every seventh period (a fallback) and a forget at the 21st (stale telemetry)."""
    def estimates(prepare_calls: int) -> np.ndarray:
        estimator, state, out = make(), x.copy(), []
        for k in range(40):
            out.append(estimator.update(state))
            if k % 7 != 3:
                estimator.commit(state, u)
            if k == 20:
                estimator.forget()
            state = advance(plant.model_id, state, u, env, plant.params, 1.0, 0.05)
            for _ in range(prepare_calls):
                estimator.prepare()
        return np.array(out)
    return tuple(estimates(n) for n in (0, 1, 2))


def test_prepared_updates_equal_unprepared_ones_with_skipped_commits_and_a_forget():
    """prepare() between ticks only moves work earlier: the estimates are the same to the bit, also when a step
    commits nothing (a fallback), when the estimator forgets (stale telemetry), and when prepare runs twice."""
    model = remus100()
    truth = make_env(np.array([0.2, -0.1, 0.0]))
    x = np.zeros(model.n_state)
    x[6] = 1.5
    x[model.actuator_slice] = [900.0, 0.0, 0.0]
    lazy, once, twice = prepared_and_lazy(lambda: CurrentEstimator(model, 1.0), model, x,
                                          np.array([900.0, 0.02, 0.0]), truth)
    assert np.array_equal(once, lazy) and np.array_equal(twice, lazy)
    assert np.linalg.norm(lazy[-1] - truth[0:3]) < np.linalg.norm(truth[0:3])  # it did estimate something


# --- the current and a body-fixed force -------------------------------------------------------------------------
CURRENT = np.array([0.0, 0.1, 0.0])
OFF = {"drag": 1.3, "thrust": 0.9, "fin_lift": 0.8}


def turning(model, plant, estimator, seconds, rudder_deg=4.0):
    """A REMUS 100 held at 896 rpm and a rudder for ``seconds`` in CURRENT, the estimator fed every period: the
    one-period prediction's position error with each estimate, each current estimate and heading."""
    x = model.initial_state([0, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0.0, 0.0])
    u = np.array([896.0, np.radians(rudder_deg), 0.0])
    errors, currents, headings = [], [], []
    env = make_env()
    for _ in range(int(seconds)):
        estimator.commit(x, u)
        predicted = advance(model.model_id, x, u, env, model.params, 1.0, 0.05)
        x = advance(plant.model_id, x, u, make_env(CURRENT), plant.params, 1.0, 0.05)
        errors.append(np.linalg.norm(x[0:3] - predicted[0:3]))
        out = estimator.update(x)
        env = out if out.shape == (12,) else make_env(out)
        currents.append(env[0:3])
        headings.append(x[5])
    return np.array(errors), np.array(currents), np.unwrap(headings)


def test_in_a_turn_the_current_and_the_force_come_apart():
    """A plant with more drag, less thrust and weaker fins turning in a current: the force that turns with the hull
    goes to the force, and the next period is predicted to a fraction of a millimetre; the current alone must turn
    with the hull to stand for that force, and mispredicts by centimetres. Over the last full circle both current
    estimates average to the true one; the current alone swings round it three times as far."""
    model = remus100()
    plant = plant_model(model, PlantTable(**OFF))
    both = DisturbanceEstimator(model, 1.0)
    errors, currents, headings = turning(model, plant, both, 700)
    assert errors[-100:].max() < 0.001
    assert both.force_coefficients[0] < -1.0  # N per (m/s)^2: more drag and less thrust than the model's
    alone, alone_currents, _ = turning(model, plant, CurrentEstimator(model, 1.0), 700)
    assert alone[-100:].min() > 0.005
    circle = np.abs(headings - headings[-1]) <= 2 * np.pi
    assert np.allclose(currents[circle].mean(axis=0), CURRENT, atol=0.01)
    assert np.allclose(alone_currents[circle].mean(axis=0), CURRENT, atol=0.02)
    swing = np.abs(currents[circle] - CURRENT).max()
    assert 3 * swing < np.abs(alone_currents[circle] - CURRENT).max()


def test_with_the_model_right_the_force_stays_near_zero():
    model = remus100()
    estimator = DisturbanceEstimator(model, 1.0)
    turning(model, model, estimator, 300)
    assert np.allclose(estimator.current, CURRENT, atol=2e-3)
    assert np.all(np.abs(estimator.force_coefficients * 1.5**2) < 0.05)  # N, N m at 1.5 m/s


def test_disturbance_estimator_prepared_updates_equal_unprepared_ones():
    model = remus100()
    x = model.initial_state([0, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [900.0, 0.0, 0.0])
    plant = plant_model(model, PlantTable(**OFF))
    lazy, once, twice = prepared_and_lazy(lambda: DisturbanceEstimator(model, 1.0), plant, x,
                                          np.array([900.0, 0.05, 0.0]), make_env(CURRENT))
    assert np.array_equal(once, lazy) and np.array_equal(twice, lazy)
    assert np.any(lazy[-1, 6:12] != 0.0)  # it did estimate a force


def test_a_wild_measurement_moves_the_estimate_by_bounded_steps_only():
    model = remus100()
    estimator = DisturbanceEstimator(model, 1.0)
    x = model.initial_state([0, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0.0, 0.0])
    u = np.array([896.0, 0.0, 0.0])
    for _ in range(100):  # a vehicle teleported 50 m and spun every period
        estimator.commit(x, u)
        before = estimator.theta.copy()
        x = x.copy()
        x[0:2] += 50.0
        x[5] += 1.0
        x[11] = 0.5
        estimator.update(x)
        step = estimator.theta - before
        assert np.linalg.norm(step[0:3]) <= estimator.max_change + 1e-12
        assert np.all(np.abs(step[3:]) <= estimator.max_force_change + 1e-12)
    assert np.linalg.norm(estimator.current) <= estimator.max_speed + 1e-12
    assert np.all(np.abs(estimator.force_coefficients) <= estimator.max_force)
    estimator.forget()  # a stale measurement: the next update compares nothing
    held = estimator.theta.copy()
    estimator.update(x)
    assert np.array_equal(estimator.theta, held)


def _worst(sim, log):
    leader = log.states("auv0")
    straight, turns = np.zeros(2), np.zeros(2)  # steady state, RMS over the part's last half
    for vid in ("auv1", "auv2"):
        errors = formation_errors(log.times, leader[:, 0:6], log.states(vid)[:, 0:6], sim.scenario.schedule, vid)
        for part, start, end in case1_parts():
            steady = float(np.max(steady_state_error(log.times, errors, start, end)))
            half = steady_window(log.times, start, end, 0.5)
            rms = float(np.max(np.sqrt(np.mean(errors[half] ** 2, axis=0))))
            worst = straight if part == "straight" else turns
            worst[:] = np.maximum(worst, [steady, rms])
    return straight, turns


def test_case1_holds_its_slots_when_the_followers_plants_differ_from_their_model():
    """Case 1 at 1.5 m/s, every follower's plant with 30 % more drag, 10 % less thrust and 20 % less fin lift than
    the model it predicts with: at most 0.1 m in the straight part and 0.2 m in the turns (steady state and RMS);
    with the current estimate alone the turns are metres off."""
    data = case1()
    for v in data["vehicles"][1:]:
        v["plant"] = dict(OFF)
    sim = Simulation(data)
    straight, turns = _worst(sim, sim.run())
    assert np.all(straight <= 0.1) and np.all(turns <= 0.2), (straight, turns)
    for v in data["vehicles"][1:]:
        v["mpc"]["estimate_force"] = False
    sim = Simulation(data)
    _, turns = _worst(sim, sim.run())
    assert turns[0] > 1.0


def test_forgetting_the_force_keeps_the_current_and_starts_the_force_afresh():
    model = remus100()
    plant = plant_model(model, PlantTable(**OFF))
    estimator = DisturbanceEstimator(model, 1.0)
    turning(model, plant, estimator, 300)
    current, learnt = estimator.current, estimator.force_coefficients
    assert np.any(np.abs(learnt) > 0.1)
    estimator.forget_force()
    assert np.array_equal(estimator.current, current) and np.all(estimator.force_coefficients == 0.0)
    assert np.allclose(estimator.cov[3:, 3:], np.diag([1.0, 0.25]) ** 2) and np.all(estimator.cov[0:3, 3:] == 0.0)


def _low_drag_turn_sway(monkeypatch: pytest.MonkeyPatch, walk: float) -> float:
    """case1-realistic-low-drag, run 16 of ``fleet seeds``: auv2's steady sway error (true state) in its first turn,
    its navigating controller's current walking at ``walk``."""
    monkeypatch.setattr(mpc, "NAVIGATION_CURRENT_WALK", walk)
    scenario, _ = load_scenario_file(resources.scenario("case1-realistic-low-drag"))
    scenario = dataclasses.replace(reseeded(scenario, 16), duration=500.0)
    log = Simulation(scenario).run()
    errors = formation_errors(log.times, log.states("auv0")[:, 0:6], log.states("auv2")[:, 0:6], scenario.schedule,
                              "auv2")
    return float(steady_state_error(log.times, errors, 300.0, 500.0)[1])


def test_a_navigating_followers_current_keeps_pace_with_a_turn(monkeypatch):
    """On its navigation estimate a follower learns its water from noisy measurements; with the exact state's walk
    the current it holds for a lighter plant's sway lags the turn (0.33 m here), with NAVIGATION_CURRENT_WALK
    it keeps pace."""
    shipped = mpc.NAVIGATION_CURRENT_WALK
    slow = _low_drag_turn_sway(monkeypatch, 2e-3)
    paced = _low_drag_turn_sway(monkeypatch, shipped)
    assert slow > 0.3 and paced < 0.2, (slow, paced)
