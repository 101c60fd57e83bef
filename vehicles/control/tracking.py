"""The follower's tracking cost over the horizon as a quadratic in the decision variables (compiled).

Outputs tracked at each instant k = 1..Np, each residual r_k(z) ~= e_k + a_k . z:

* position (north, east, down) against the slot;
* course, speed and flight-path angle through the water against the slot's (see MpcFollower docs): tracking
  these rather than heading, surge and pitch makes the references independent of the vehicle's own sideslip and
  angle of attack, so no reference depends on the previous commands (which would feed back through it);
* the bow's heading against the slot's course, for a vehicle that moves sideways as easily as forwards (a
  BlueROV2): its course says nothing of where its bow points, and with no term on it the heading wanders
  (weight 0 leaves it out).

Weights decay along the horizon (``decay``), where the linear prediction is least accurate. The cost
sum of (w r)^2 is returned as H = 2 A'A and g = 2 A'e, accumulated row by row without building A.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from vehicles.frames import wrap_angle


@nb.njit(cache=True, nogil=True)
def _accumulate(h: np.ndarray, g: np.ndarray, row: np.ndarray, residual: float, weight: float) -> None:
    n = row.shape[0]
    w2 = weight * weight
    for i in range(n):
        a_i = row[i] * w2
        g[i] += 2.0 * a_i * residual
        for j in range(n):
            h[i, j] += 2.0 * a_i * row[j]


@nb.njit(cache=True, nogil=True)
def tracking_cost(free: np.ndarray, sens: np.ndarray, ref_position: np.ndarray, ref_course: np.ndarray,
                  course_valid: np.ndarray, ref_path: np.ndarray, ref_speed: np.ndarray, current: np.ndarray,
                  w_position: np.ndarray, w_course: float, w_path: float, w_speed: float, w_bow: float,
                  decay: np.ndarray):
    """H (n_dec, n_dec) and g (n_dec,) of the tracking cost; arrays are over instants 0..Np (0 is not costed)."""
    n_p = free.shape[0] - 1
    n_dec = sens.shape[2]
    h = np.zeros((n_dec, n_dec))
    g = np.zeros(n_dec)
    row = np.empty(n_dec)
    for k in range(1, n_p + 1):
        d = decay[k - 1]
        for axis in range(3):
            _accumulate(h, g, sens[k, axis], free[k, axis] - ref_position[k, axis], w_position[axis] * d)
        psi, theta = free[k, 5], free[k, 4]
        c, s = math.cos(psi), math.sin(psi)
        u_r = free[k, 6] - (c * current[0] + s * current[1])
        v_r = free[k, 7] - (-s * current[0] + c * current[1])
        w_r = free[k, 8] - current[2]
        horiz2 = max(u_r * u_r + v_r * v_r, 1e-6)
        vert2 = max(u_r * u_r + w_r * w_r, 1e-6)
        speed = math.sqrt(horiz2)
        if course_valid[k]:
            course = psi + math.atan2(v_r, u_r)
            for j in range(n_dec):
                row[j] = sens[k, 5, j] + (u_r * sens[k, 7, j] - v_r * sens[k, 6, j]) / horiz2
            _accumulate(h, g, row, wrap_angle(course - ref_course[k]), w_course * d)
            if w_bow > 0.0:
                _accumulate(h, g, sens[k, 5], wrap_angle(psi - ref_course[k]), w_bow * d)
        path = theta - math.atan2(w_r, u_r)
        for j in range(n_dec):
            row[j] = sens[k, 4, j] - (u_r * sens[k, 8, j] - w_r * sens[k, 6, j]) / vert2
        _accumulate(h, g, row, path - ref_path[k], w_path * d)
        for j in range(n_dec):
            row[j] = (u_r * sens[k, 6, j] + v_r * sens[k, 7, j]) / speed
        _accumulate(h, g, row, speed - ref_speed[k], w_speed * d)
    return h, g


@nb.njit(cache=True, nogil=True)
def cost_matrices(free: np.ndarray, sens: np.ndarray, ref_position: np.ndarray, ref_course: np.ndarray,
                  course_valid: np.ndarray, ref_path: np.ndarray, ref_speed: np.ndarray, current: np.ndarray,
                  w_position: np.ndarray, w_course: float, w_path: float, w_speed: float, w_bow: float,
                  decay: np.ndarray, increment_diag: np.ndarray, slack_quadratic: float, slack_linear: float):
    """The follower QP's P (n_z, n_z) and c (n_z,), n_z = n_dec + 3: the tracking cost, plus the increments'
    weights on P's diagonal, and each of the three slacks' quadratic and linear penalties."""
    h, g = tracking_cost(free, sens, ref_position, ref_course, course_valid, ref_path, ref_speed, current,
                         w_position, w_course, w_path, w_speed, w_bow, decay)
    n_dec = g.shape[0]
    n_z = n_dec + 3
    p_mat = np.zeros((n_z, n_z))
    c_vec = np.zeros(n_z)
    for i in range(n_dec):
        for j in range(n_dec):
            p_mat[i, j] = h[i, j] + (2.0 * increment_diag[i] if i == j else 0.0)  # h + 2 diag(increment)
        c_vec[i] = g[i]
    for i in range(3):
        p_mat[n_dec + i, n_dec + i] = 2.0 * slack_quadratic
        c_vec[n_dec + i] = slack_linear
    return p_mat, c_vec
