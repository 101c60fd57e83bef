"""Soft constraint rows of the follower's QP, emitted only where an admissible increment could violate them.

Every soft constraint of the MPC has the form  lo <= nominal_k + g_k . z <= hi  along the horizon, with a slack
variable. Increments are boxed (actuator rates and the trust region), so |g_k . z| <= |g_k| . z_reach; a bound
that holds for the whole box can never be active and its row is left out. That changes nothing in the solution and
keeps the QP small: most yaw-rate, pitch and cone rows are far from their limits. Compiled: it runs for every
constraint family at every step.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# rad: an instant whose free response has the leader farther off the bow than this gets no cone row (cone_terms)
CONE_FREE_RESPONSE_LIMIT = math.pi / 2


@nb.njit(cache=True, nogil=True)
def _emit(rows: np.ndarray, row_lo: np.ndarray, row_hi: np.ndarray, m: int, nominal: float, grad: np.ndarray,
          lo: float, hi: float, z_reach: np.ndarray, slack_column: int) -> int:
    """The rows of one bound  lo <= nominal + grad . z <= hi  that the box can reach, written from row m (see
    :func:`reachable_rows`); returns the next free row."""
    n_dec = grad.shape[0]
    reach = 0.0
    for j in range(n_dec):
        reach += abs(grad[j]) * z_reach[j]
    if nominal + reach > hi:
        rows[m, :n_dec] = grad
        rows[m, slack_column] = -1.0
        row_lo[m] = -np.inf
        row_hi[m] = hi - nominal
        m += 1
    if nominal - reach < lo:
        rows[m, :n_dec] = grad
        rows[m, slack_column] = 1.0
        row_lo[m] = lo - nominal
        row_hi[m] = np.inf
        m += 1
    return m


@nb.njit(cache=True, nogil=True)
def reachable_rows(nominal: np.ndarray, grad: np.ndarray, lo: np.ndarray, hi: np.ndarray, z_reach: np.ndarray,
                   slack_column: int, n_z: int):
    """Rows (m, n_z), lower and upper bounds (m,) of the reachable bounds among lo <= nominal + grad . z <= hi.

    An upper bound becomes  grad . z - slack <= hi - nominal,  a lower bound  grad . z + slack >= lo - nominal;
    infinite bounds give no row."""
    n = grad.shape[0]
    rows = np.zeros((2 * n, n_z))
    row_lo = np.empty(2 * n)
    row_hi = np.empty(2 * n)
    m = 0
    for i in range(n):
        m = _emit(rows, row_lo, row_hi, m, nominal[i], grad[i], lo[i], hi[i], z_reach, slack_column)
    return rows[:m], row_lo[:m], row_hi[:m]


@nb.njit(cache=True, nogil=True)
def _wrap(angle: float) -> float:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@nb.njit(cache=True, nogil=True)
def cone_terms(leader_position: np.ndarray, free: np.ndarray, sens: np.ndarray, slot: np.ndarray,
               slot_course: np.ndarray, cone: float, only_when_consistent: bool):
    """Bearing of the leader relative to own heading at instants 1..Np where the cone applies, its gradient
    d(angle)/dz, as (angles, gradients). With ``only_when_consistent`` an instant counts only when the commanded
    slot itself sees the leader inside the cone (docs/mpc.md).

    An instant where the free response has the leader beyond CONE_FREE_RESPONSE_LIMIT (abeam) is left out: the free
    response holds the inputs, and where it has turned that far the instant lies in the held inputs' tail, which
    the next solve replaces. A row there is linearised far from where the vehicle will fly, the increments cannot
    meet it, and its slack (shared by every cone row) decides the step; which side it lies on changes from one
    solve to the next, and a follower astern of a turning leader chattered about its slot (docs/mpc.md)."""
    n_p = free.shape[0] - 1
    n_dec = sens.shape[2]
    angles = np.empty(n_p)
    grads = np.empty((n_p, n_dec))
    m = 0
    for k in range(1, n_p + 1):
        rel_n = leader_position[k, 0] - free[k, 0]
        rel_e = leader_position[k, 1] - free[k, 1]
        dist2 = rel_n * rel_n + rel_e * rel_e
        if dist2 <= 1.0:
            continue
        if only_when_consistent:
            slot_angle = _wrap(np.arctan2(leader_position[k, 1] - slot[k, 1], leader_position[k, 0] - slot[k, 0])
                               - slot_course[k])
            if abs(slot_angle) > cone:
                continue
        angles[m] = _wrap(np.arctan2(rel_e, rel_n) - free[k, 5])
        if abs(angles[m]) > CONE_FREE_RESPONSE_LIMIT:
            continue
        d_north = rel_e / dist2
        d_east = -rel_n / dist2
        for j in range(n_dec):
            grads[m, j] = d_north * sens[k, 0, j] + d_east * sens[k, 1, j] - sens[k, 5, j]
        m += 1
    return angles[:m], grads[:m]


@nb.njit(cache=True, nogil=True)
def separation_terms(free: np.ndarray, sens: np.ndarray, other: np.ndarray, within: float):
    """Distance to another vehicle's predicted positions at instants 1..Np where it is closer than ``within``,
    and its gradient d(distance)/dz (linearised about the free response), as (distances, gradients)."""
    n_p = free.shape[0] - 1
    n_dec = sens.shape[2]
    dists = np.empty(n_p)
    grads = np.empty((n_p, n_dec))
    m = 0
    for k in range(1, n_p + 1):
        d0 = free[k, 0] - other[k, 0]
        d1 = free[k, 1] - other[k, 1]
        d2 = free[k, 2] - other[k, 2]
        dist = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if dist >= within:
            continue
        inv = 1.0 / max(dist, 1e-6)
        dists[m] = dist
        for j in range(n_dec):
            grads[m, j] = (d0 * sens[k, 0, j] + d1 * sens[k, 1, j] + d2 * sens[k, 2, j]) * inv
        m += 1
    return dists[:m], grads[:m]


@nb.njit(cache=True, nogil=True)
def increment_box(lower: np.ndarray, upper: np.ndarray, u_prev: np.ndarray, rate_step: np.ndarray,
                  scale: np.ndarray, n_c: int):
    """Bounds of the decision variables (normalised increments, then three slacks >= 0) and the increments'
    reach (the largest magnitude each can take, for :func:`follower_rows`). The first increment goes at most a
    rate step and stays within the actuator bounds, or moves back toward them (0 is always inside its box); later
    ones are a rate step either way. Minimum and maximum by numpy's scalar rule (the first operand on a tie), element
    by element."""
    n_u = scale.shape[0]
    n_dec = n_u * n_c
    z_lo = np.zeros(n_dec + 3)
    z_hi = np.full(n_dec + 3, np.inf)
    for a in range(n_u):
        room_lo, step_lo = lower[a] - u_prev[a], -rate_step[a]
        room_hi, step_hi = upper[a] - u_prev[a], rate_step[a]
        lo = (room_lo if room_lo >= step_lo else step_lo) / scale[a]  # np.maximum
        hi = (room_hi if room_hi <= step_hi else step_hi) / scale[a]  # np.minimum
        z_lo[a] = lo if lo <= 0.0 else 0.0
        z_hi[a] = hi if hi >= 0.0 else 0.0
        for i in range(1, n_c):
            z_lo[i * n_u + a] = -rate_step[a] / scale[a]
            z_hi[i * n_u + a] = rate_step[a] / scale[a]
    reach = np.empty(n_dec)
    for j in range(n_dec):
        low = -z_lo[j]
        reach[j] = low if low >= z_hi[j] else z_hi[j]
    return z_lo, z_hi, reach


@nb.njit(cache=True, nogil=True)
def follower_rows(free: np.ndarray, sens: np.ndarray, z_reach: np.ndarray, n_z: int, scale: np.ndarray,
                  du_lo: np.ndarray, du_hi: np.ndarray, n_c: int, speed: np.ndarray, turn_radius: float,
                  theta_max: float, cone: float, cone_on: bool, only_when_consistent: bool,
                  leader_position: np.ndarray, slot: np.ndarray, slot_course: np.ndarray, others: np.ndarray,
                  separation: np.ndarray, horizon: float):
    """Every constraint row of the follower's QP, in MpcFollower's order: cumulative input bounds beyond the first
    increment (hard; ``du_lo``, ``du_hi`` = input bounds less the previous input), then, by
    :func:`reachable_rows`, yaw rate (|r| <= max(speed, 0.3) / turn_radius) and pitch (slack 0),
    sensor cone (slack 1) and separation from each of ``others`` (k, Np + 1, 3) (slack 2): at least
    ``separation[q]`` from other q, where it comes within that plus ``horizon``."""
    n_p = free.shape[0] - 1
    n_u = scale.shape[0]
    n_dec = sens.shape[2]
    rows = np.zeros(((n_c - 1) * n_u + 2 * n_p * (3 + others.shape[0]), n_z))
    row_lo = np.empty(rows.shape[0])
    row_hi = np.empty(rows.shape[0])
    m = 0
    for i in range(1, n_c):
        for a in range(n_u):
            for j in range(i + 1):
                rows[m, j * n_u + a] = scale[a]
            row_lo[m] = du_lo[a]
            row_hi[m] = du_hi[a]
            m += 1
    for k in range(1, n_p + 1):
        r_max = max(speed[k], 0.3) / turn_radius
        m = _emit(rows, row_lo, row_hi, m, free[k, 11], sens[k, 11, :], -r_max, r_max, z_reach, n_dec)
    for k in range(1, n_p + 1):
        m = _emit(rows, row_lo, row_hi, m, free[k, 4], sens[k, 4, :], -theta_max, theta_max, z_reach, n_dec)
    if cone_on:
        angles, grads = cone_terms(leader_position, free, sens, slot, slot_course, cone, only_when_consistent)
        for i in range(angles.shape[0]):
            m = _emit(rows, row_lo, row_hi, m, angles[i], grads[i], -cone, cone, z_reach, n_dec + 1)
    for q in range(others.shape[0]):
        dists, grads = separation_terms(free, sens, others[q], separation[q] + horizon)
        for i in range(dists.shape[0]):
            m = _emit(rows, row_lo, row_hi, m, dists[i], grads[i], separation[q], np.inf, z_reach, n_dec + 2)
    if m == 0:  # PIQP wants at least one row: a harmless one
        rows = np.zeros((1, n_z))
        row_lo = np.full(1, -np.inf)
        row_hi = np.full(1, np.inf)
        return rows, row_lo, row_hi
    return rows[:m], row_lo[:m], row_hi[:m]
