"""The current estimator's compiled refresh against the numpy code it replaced, to the bit; and its convergence."""

import numpy as np

from vehicles.control.estimator import _ROWS, PROBE, CurrentEstimator, _pinv, _sensitivity
from vehicles.models import make_env, remus100
from vehicles.models.dynamics import advance


def test_pinv_is_numpys_to_the_bit_rank_deficient_and_scaled_included():
    rng = np.random.default_rng(7)
    for i in range(3000):
        a = rng.normal(size=(6, 3)) * 10.0 ** rng.uniform(-8, 3)
        if i % 5 == 0:
            a[:, 2] = a[:, 0] * rng.normal()  # rank 2: one singular value under the cutoff
        if i % 7 == 0:
            a[:, 1] = 0.0
        assert np.array_equal(_pinv(a.copy(), 1e-6), np.linalg.pinv(a, rcond=1e-6)), i
    assert np.array_equal(_pinv(np.zeros((6, 3)), 1e-6), np.linalg.pinv(np.zeros((6, 3)), rcond=1e-6))


def test_sensitivity_is_the_three_numpy_predictions_to_the_bit():
    model = remus100()
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = np.zeros(model.n_state)
        x[6:9] = rng.uniform(-0.5, 1.8, 3)
        x[3:6] = rng.uniform(-0.3, 0.3, 3)
        x[model.actuator_slice] = [rng.uniform(300, 1500), *rng.uniform(-0.2, 0.2, 2)]
        u = np.array([rng.uniform(300, 1500), *rng.uniform(-0.2, 0.2, 2)])
        estimate = rng.uniform(-0.5, 0.5, 3)

        def predicted(current):
            return advance(model.model_id, x, u, make_env(current), model.params, 1.0, 0.1)[_ROWS]
        base = predicted(estimate)
        expected = np.empty((6, 3))
        for i in range(3):
            probe = estimate.copy()
            probe[i] += PROBE
            expected[:, i] = (predicted(probe) - base) / PROBE
        got = _sensitivity(model.model_id, x, u, estimate, base, model.params, 1.0, 0.1)
        assert np.array_equal(got, expected)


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


def test_prepared_updates_equal_unprepared_ones_with_skipped_commits_and_a_forget():
    """prepare() between ticks only moves work earlier: the estimates are the same to the bit, also when a step
    commits nothing (a fallback), when the estimator forgets (stale telemetry), and when prepare runs twice."""
    model = remus100()
    truth = make_env(np.array([0.2, -0.1, 0.0]))

    def estimates(prepare_calls: int) -> np.ndarray:
        estimator = CurrentEstimator(model, 1.0)
        x = np.zeros(model.n_state)
        x[6] = 1.5
        x[model.actuator_slice] = [900.0, 0.0, 0.0]
        u = np.array([900.0, 0.02, 0.0])
        out = []
        for k in range(40):
            out.append(estimator.update(x))
            if k % 7 != 3:
                estimator.commit(x, u)
            if k == 20:
                estimator.forget()
            x = advance(model.model_id, x, u, truth, model.params, 1.0, 0.05)
            for _ in range(prepare_calls):
                estimator.prepare()
        return np.array(out)
    lazy = estimates(0)
    assert np.array_equal(estimates(1), lazy) and np.array_equal(estimates(2), lazy)
    assert np.linalg.norm(lazy[-1] - truth[0:3]) < np.linalg.norm(truth[0:3])  # it did estimate something
