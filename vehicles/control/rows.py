"""Soft constraint rows of the follower's QP, emitted only where an admissible increment could violate them.

Every soft constraint of the MPC has the form  lo <= nominal_k + g_k . z <= hi  along the horizon, with a slack
variable. Increments are boxed (actuator rates and the trust region), so |g_k . z| <= |g_k| . z_reach; a bound
that holds for the whole box can never be active and its row is left out. That changes nothing in the solution and
keeps the QP small: most yaw-rate, pitch and cone rows are far from their limits. Compiled: it runs for every
constraint family at every step.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def reachable_rows(nominal: np.ndarray, grad: np.ndarray, lo: np.ndarray, hi: np.ndarray, z_reach: np.ndarray,
                   slack_column: int, n_z: int):
    """Rows (m, n_z), lower and upper bounds (m,) of the reachable bounds among lo <= nominal + grad . z <= hi.

    An upper bound becomes  grad . z - slack <= hi - nominal,  a lower bound  grad . z + slack >= lo - nominal;
    infinite bounds give no row."""
    n, n_dec = grad.shape
    rows = np.zeros((2 * n, n_z))
    row_lo = np.empty(2 * n)
    row_hi = np.empty(2 * n)
    m = 0
    for i in range(n):
        reach = 0.0
        for j in range(n_dec):
            reach += abs(grad[i, j]) * z_reach[j]
        if nominal[i] + reach > hi[i]:
            rows[m, :n_dec] = grad[i]
            rows[m, slack_column] = -1.0
            row_lo[m] = -np.inf
            row_hi[m] = hi[i] - nominal[i]
            m += 1
        if nominal[i] - reach < lo[i]:
            rows[m, :n_dec] = grad[i]
            rows[m, slack_column] = 1.0
            row_lo[m] = lo[i] - nominal[i]
            row_hi[m] = np.inf
            m += 1
    return rows[:m], row_lo[:m], row_hi[:m]
