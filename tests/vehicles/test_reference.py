"""A plan's positions as a follower stacks them for separation, and the QP solver it is solved with."""

import numpy as np

from vehicles.control.qp import DenseQp
from vehicles.control.reference import Plan


def _plan(times, north):
    eta = np.zeros((len(times), 6))
    eta[:, 0] = north
    eta[:, 5] = np.linspace(3.0, 3.4, len(times))  # through +-pi: sampling unwraps it
    return Plan(np.asarray(times, dtype=float), eta, np.zeros((len(times), 6)))


def test_positions_into_writes_the_samples_positions_and_says_whether_they_are_finite():
    plan = _plan(np.arange(0.0, 41.0), np.linspace(0.0, 60.0, 41))
    at = np.arange(3.5, 50.0, 1.0)  # inside, and beyond the end (extrapolated)
    out = np.full((len(at), 3), np.nan)
    assert plan.positions_into(at, out)
    assert np.array_equal(out, plan.sample(at)[:, 0:3])
    # a finite plan whose last segment is steep enough to overflow when extrapolated
    steep = _plan([0.0, 1.0, 2.0], [0.0, 1.0, 1e308])
    assert not steep.positions_into(np.array([0.5, 5.0]), np.zeros((2, 3)))


def test_at_is_the_samples_row_read_only_and_kept_for_the_same_time():
    plan = _plan(np.arange(0.0, 41.0), np.linspace(0.0, 60.0, 41))
    row = plan.at(7.25)
    assert np.array_equal(row, plan.sample(np.array([7.25]))[0]) and not row.flags.writeable
    assert plan.at(7.25) is row  # the second ask at the tick: no new sample
    assert np.array_equal(plan.at(45.0), plan.sample(np.array([45.0]))[0])  # another time: sampled afresh


def _qp(n, m, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    g = rng.normal(size=(m, n))
    return (a @ a.T + np.eye(n), rng.normal(size=n), g, -np.ones(m), np.ones(m), -np.full(n, 2.0),
            np.full(n, 2.0))


def test_one_solver_set_up_again_gives_what_a_new_solver_gives_to_the_bit():
    reused = DenseQp()
    for n, m, seed in ((9, 86, 1), (9, 60, 2), (12, 100, 3), (9, 86, 1)):  # sizes change from step to step
        got, fresh = reused.solve(*_qp(n, m, seed)), DenseQp().solve(*_qp(n, m, seed))
        assert got.ok and got.status == "solved" and got.iterations == fresh.iterations
        assert np.array_equal(got.z, fresh.z)
