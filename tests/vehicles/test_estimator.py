"""The current estimator: convergence, and its preparation between ticks changing no number."""

import numpy as np

from vehicles.control.estimator import CurrentEstimator
from vehicles.models import make_env, remus100
from vehicles.models.dynamics import advance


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
