"""Tracking errors measured against the formation actually commanded (the paper's Err_x, Err_y, Err_z)."""

from __future__ import annotations

import numpy as np

from vehicles.formation import FormationSchedule, level_frame_error

# pool runs: depth and heading count as acquired when |error| first comes within these (a scenario's [pool] may
# set its own; fleet/report.py applies them)
POOL_DEPTH_TOLERANCE_M = 0.1
POOL_HEADING_TOLERANCE_DEG = 1.0


def formation_errors(times: np.ndarray, leader_eta: np.ndarray, follower_eta: np.ndarray,
                     schedule: FormationSchedule, follower: str) -> np.ndarray:
    """(n, 3) errors [surge, sway, heave] in the leader's level frame at each logged time."""
    out = np.empty((len(times), 3))
    for i, t in enumerate(times):
        slot = schedule.desired_position(follower, float(t), leader_eta[i])
        out[i] = level_frame_error(follower_eta[i, 0:3], slot, float(leader_eta[i, 5]))
    return out


def steady_state_error(times: np.ndarray, errors: np.ndarray, start: float, end: float,
                       fraction: float = 0.25) -> np.ndarray:
    """Mean absolute error per axis over the last ``fraction`` of [start, end)."""
    begin = end - fraction * (end - start)
    mask = (times >= begin) & (times < end)
    if not np.any(mask):
        raise ValueError(f"no samples in [{begin}, {end})")
    return np.mean(np.abs(errors[mask]), axis=0)


def percentiles(values) -> dict[str, float] | None:
    """p50, p99, max, mean and count of a set of timings (None when there are none)."""
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return None
    return {"p50": float(np.percentile(arr, 50)), "p99": float(np.percentile(arr, 99)), "max": float(arr.max()),
            "mean": float(arr.mean()), "n": int(arr.size)}
