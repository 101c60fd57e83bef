"""The filter's compiled kernels against plain numpy: the Kalman update, the gate, the dead-reckoning step and its
Jacobian, and the relative fix's measurement model by finite differences."""

import math

import numpy as np
import pytest

from vehicles.frames import rzyx
from vehicles.navigation import filter as kf
from vehicles.sensors import body_polar

RNG = np.random.default_rng(0)
N = kf.N_STATE


def spd(n: int, scale: float = 1.0) -> np.ndarray:
    a = RNG.standard_normal((n, n))
    return scale * (a @ a.T + n * np.eye(n))


def test_kalman_update_is_the_textbook_update():
    p = spd(N)
    xs = RNG.standard_normal(N)
    h = RNG.standard_normal((3, N))
    r = spd(3, 0.5)
    nu = 0.3 * RNG.standard_normal(3)
    s = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(s)
    x_ref, p_ref = xs + k @ nu, (np.eye(N) - k @ h) @ p
    xs2, p2 = xs.copy(), p.copy()
    status, nis = kf.kalman_update(xs2, p2, nu, h, r, 100.0)
    assert status == kf.USED and nis == pytest.approx(nu @ np.linalg.solve(s, nu))
    assert np.allclose(xs2, x_ref) and np.allclose(p2, p_ref) and np.array_equal(p2, p2.T)


def test_the_gate_refuses_and_changes_nothing():
    p, xs = spd(N), np.zeros(N)
    h = np.zeros((1, N))
    h[0, 2] = 1.0
    before = (xs.copy(), p.copy())
    status, nis = kf.kalman_update(xs, p, np.array([100.0]), h, np.array([[0.01]]), 10.83)
    assert status == kf.GATED and nis > 10.83
    assert np.array_equal(xs, before[0]) and np.array_equal(p, before[1])
    status, _ = kf.kalman_update(xs, p, np.array([np.nan]), h, np.array([[0.01]]), 10.83)
    assert status == kf.GATED and np.array_equal(xs, before[0])
    status, _ = kf.kalman_update(xs, np.zeros((N, N)), np.array([0.1]), h, np.array([[0.0]]), 10.83)
    assert status == kf.UNUSABLE  # S = 0: nothing to weigh


def reading(u, v, w, roll, pitch, heading):
    return np.array([u, v, w, roll, pitch, heading], dtype=float)


def test_propagate_moves_by_the_corrected_velocity_and_its_jacobian_is_right():
    prev = reading(1.5, 0.2, -0.1, 0.05, -0.03, 0.7)
    now = reading(1.4, 0.1, 0.0, 0.02, 0.01, 0.8)
    dt = 1.0

    def moved(b, s):
        u0 = rzyx(prev[3], prev[4], prev[5] - b) @ prev[0:3]
        u1 = rzyx(now[3], now[4], now[5] - b) @ now[0:3]
        return 0.5 * dt * (u0 + u1) / (1.0 + s)

    xs = np.array([1.0, 2.0, 3.0, 0.01, 0.004, 0.02, -0.01])
    p0 = np.diag([0.0, 0.0, 0.0, 1e-4, 1e-5, 1e-4, 2e-4])
    p = p0.copy()
    x_new = xs.copy()
    assert kf.propagate(x_new, p, prev, now, dt, np.zeros(6))
    assert np.allclose(x_new[0:3], xs[0:3] + moved(xs[3], xs[4]) + dt * np.array([0.02, -0.01, 0.0]))
    assert np.array_equal(x_new[3:], xs[3:])
    eps = 1e-7
    f = np.eye(N)
    f[0, 5] = f[1, 6] = dt
    f[0:3, 3] = (moved(xs[3] + eps, xs[4]) - moved(xs[3] - eps, xs[4])) / (2 * eps)
    f[0:3, 4] = (moved(xs[3], xs[4] + eps) - moved(xs[3], xs[4] - eps)) / (2 * eps)
    assert np.allclose(p, f @ p0 @ f.T, rtol=1e-6, atol=1e-14)


def test_propagate_adds_the_process_noise():
    prev = now = reading(1.5, 0.0, 0.0, 0.0, 0.0, 0.0)  # north at 1.5 m/s
    p = np.zeros((N, N))
    noise = np.array([0.02**2, 0.0, math.radians(0.5)**2, 1e-9, 0.005**2, 1e-6])
    assert kf.propagate(np.zeros(N), p, prev, now, 2.0, noise)
    drift = 1e-6 * 8.0 / 3.0  # an integrated random walk of the frame drift: q dt^3 / 3
    assert p[0, 0] == pytest.approx(4.0 * 0.02**2 + 2.0 * 0.005**2 + drift)  # along the track: the DVL
    assert p[1, 1] == pytest.approx(4.0 * (0.02**2 + (1.5 * math.radians(0.5))**2) + 2.0 * 0.005**2 + drift)
    assert p[3, 3] == pytest.approx(2e-9) and p[5, 5] == pytest.approx(2e-6) and p[0, 5] == pytest.approx(2e-6)
    assert not kf.propagate(np.zeros(N), p, reading(1e200, 0, 0, 0, 0, 0), now, 1e200, noise)  # overflow: refused
    assert np.isfinite(p).all()


def predicted_fix(xs, ahrs, leader, alpha=(0.0, 0.0, 0.0)):
    """range, bearing, elevation of the leader from the estimate, by vehicles.sensors.body_polar; alpha: a small
    rotation of the attitude about the NED axes."""
    rot = rzyx(ahrs[0], ahrs[1], ahrs[2] - xs[3])
    a = np.array([[0, -alpha[2], alpha[1]], [alpha[2], 0, -alpha[0]], [-alpha[1], alpha[0], 0]])
    rot = (np.eye(3) + a) @ rot
    d_body = rot.T @ (leader - xs[0:3])
    eta = np.zeros(6)
    b, e, r = body_polar(eta, d_body)
    return np.array([r, b, e])


def test_relative_update_is_the_ekf_of_its_measurement_model():
    xs = np.array([3.0, -2.0, 6.0, 0.02, 0.001, 0.01, 0.0])
    p = np.diag([0.5, 0.4, 0.01, 1e-4, 1e-5, 1e-4, 1e-4])
    p[0, 1] = p[1, 0] = 0.1
    ahrs = np.array([0.03, -0.02, 1.1])
    leader = np.array([15.0, 10.0, 8.0])
    z = predicted_fix(xs, ahrs, leader) + np.array([0.3, 0.01, -0.005])
    sigma = np.array([0.2, math.radians(1.0), math.radians(1.0)])
    var_att = np.radians([0.1, 0.1, 0.5]) ** 2
    eps = 1e-6
    h = np.zeros((3, N))
    for i in range(N):
        d = np.zeros(N)
        d[i] = eps
        h[:, i] = (predicted_fix(xs + d, ahrs, leader) - predicted_fix(xs - d, ahrs, leader)) / (2 * eps)
    j = np.zeros((3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        j[:, i] = (predicted_fix(xs, ahrs, leader, d) - predicted_fix(xs, ahrs, leader, -d)) / (2 * eps)
    r = np.diag(sigma**2) + j @ np.diag(var_att) @ j.T
    nu = z - predicted_fix(xs, ahrs, leader)
    s = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(s)
    x_ref, p_ref = xs + k @ nu, (np.eye(N) - k @ h) @ p
    xs2, p2, e = xs.copy(), p.copy(), np.zeros(3)
    status, nis = kf.update_relative(xs2, p2, ahrs, leader, z, sigma, var_att, 16.27, 0.5, e)
    assert status == kf.USED and nis == pytest.approx(nu @ np.linalg.solve(s, nu), rel=1e-5)
    assert np.allclose(xs2, x_ref, rtol=1e-6, atol=1e-9) and np.allclose(p2, p_ref, rtol=1e-5, atol=1e-12)
    # the disagreement is the own position that the measured fix implies, less the estimate
    rot = rzyx(ahrs[0], ahrs[1], ahrs[2] - xs[3])
    body = z[0] * np.array([math.cos(z[2]) * math.cos(z[1]), math.cos(z[2]) * math.sin(z[1]), math.sin(z[2])])
    assert np.allclose(e, leader - rot @ body - xs[0:3])


def test_a_leader_right_above_gives_no_bearing():
    xs = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.0])
    status, _ = kf.update_relative(xs, np.eye(N), np.zeros(3), np.array([0.1, 0.0, 0.0]), np.array([10.0, 0, -1.5]),
                                   np.array([0.1, 0.02, 0.02]), np.zeros(3), 16.27, 0.5, np.zeros(3))
    assert status == kf.UNUSABLE
