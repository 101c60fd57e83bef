"""What a follower should do over its horizon: its slot, the heading and speed that hold it, from the leader's plan.

The leader publishes its predicted trajectory (a :class:`LeaderPlan`); the formation schedule is known ahead, so the
follower's slot is previewed over the whole horizon, coming phase changes included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from vehicles.formation import FormationSchedule


@nb.njit(cache=True, nogil=True)
def _sample(src_t: np.ndarray, src_eta: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Compiled :meth:`Plan.sample` (called for the leader and every neighbour at every step)."""
    n = src_t.shape[0]
    eta = src_eta.copy()
    for i in range(3, 6):  # unwrap the angles
        shift = 0.0
        for j in range(1, n):
            step = src_eta[j, i] - src_eta[j - 1, i]
            if step > math.pi:
                shift -= 2.0 * math.pi * math.floor((step + math.pi) / (2.0 * math.pi))
            elif step < -math.pi:
                shift += 2.0 * math.pi * math.floor((-step + math.pi) / (2.0 * math.pi))
            eta[j, i] = src_eta[j, i] + shift
    out = np.empty((times.shape[0], 6))
    j = 0
    for m in range(times.shape[0]):
        t = times[m]
        if t <= src_t[0]:
            lo = 0
        elif t >= src_t[n - 1]:
            lo = n - 2
        else:
            while j > 0 and src_t[j] > t:
                j -= 1
            while j < n - 2 and src_t[j + 1] <= t:
                j += 1
            lo = j
        w = (t - src_t[lo]) / (src_t[lo + 1] - src_t[lo])
        if t < src_t[0] or t > src_t[n - 1]:  # extrapolate at the end segment's rate
            anchor = 0 if t < src_t[0] else n - 1
            for i in range(6):
                rate = (eta[lo + 1, i] - eta[lo, i]) / (src_t[lo + 1] - src_t[lo])
                out[m, i] = eta[anchor, i] + rate * (t - src_t[anchor])
        else:
            for i in range(6):
                out[m, i] = eta[lo, i] + w * (eta[lo + 1, i] - eta[lo, i])
    return out


@dataclass(frozen=True)
class Plan:
    """A vehicle's predicted trajectory: times (n,), eta (n, 6) and nu (n, 6) at those times.

    The leader publishes one for its followers; each follower publishes its own for its neighbours."""

    times: np.ndarray
    eta: np.ndarray
    nu: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.times)
        if n < 2 or self.eta.shape != (n, 6) or self.nu.shape != (n, 6):
            raise ValueError(f"plan: need n >= 2 times with (n, 6) eta and nu, got {len(self.times)}, "
                             f"{self.eta.shape}, {self.nu.shape}")
        if not (np.all(np.isfinite(self.times)) and np.all(np.isfinite(self.eta)) and np.all(np.isfinite(self.nu))):
            raise ValueError("plan: non-finite values")
        if np.any(np.diff(self.times) <= 0):
            raise ValueError("plan: times must increase")

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Eta at the given times: linear interpolation (angles unwrapped), constant-rate extrapolation."""
        return _sample(np.ascontiguousarray(self.times, dtype=np.float64),
                       np.ascontiguousarray(self.eta, dtype=np.float64),
                       np.ascontiguousarray(times, dtype=np.float64))

    @classmethod
    def from_state(cls, t: float, eta: np.ndarray, nu: np.ndarray, horizon: float, ts: float) -> "Plan":
        """A constant-velocity, constant-turn-rate extrapolation, used when no plan has been received."""
        times = t + np.arange(0.0, horizon + ts / 2, ts)
        rot_vel = np.array([math.cos(eta[5]) * nu[0] - math.sin(eta[5]) * nu[1],
                            math.sin(eta[5]) * nu[0] + math.cos(eta[5]) * nu[1]])
        etas = np.zeros((len(times), 6))
        psi, pos = float(eta[5]), np.array(eta[0:3], dtype=float)
        for k, _ in enumerate(times):
            etas[k, 0:3] = pos
            etas[k, 3:6] = [eta[3], eta[4], psi]
            speed = math.hypot(*rot_vel)
            course = psi + math.atan2(nu[1], nu[0])
            pos = pos + ts * np.array([speed * math.cos(course), speed * math.sin(course), 0.0])
            psi += ts * float(nu[5])
        return cls(times, etas, np.tile(np.asarray(nu, dtype=float), (len(times), 1)))


def _central_difference(values: np.ndarray, step: float) -> np.ndarray:
    """np.gradient along axis 0 (central inside, one-sided at the ends), without its overhead."""
    out = np.empty_like(values)
    out[1:-1] = (values[2:] - values[:-2]) / (2.0 * step)
    out[0] = (values[1] - values[0]) / step
    out[-1] = (values[-1] - values[-2]) / step
    return out


@dataclass(frozen=True)
class Reference:
    """Per sampling instant k = 0..Np: slot position (NED) and the water-relative course (``heading``),
    flight-path angle (``pitch``) and horizontal speed (``surge``) that hold it."""

    position: np.ndarray
    heading: np.ndarray
    pitch: np.ndarray
    surge: np.ndarray
    heading_valid: np.ndarray
    leader_position: np.ndarray


def follower_reference(schedule: FormationSchedule, follower: str, plan: Plan, t0: float, ts: float,
                       n_p: int, current: np.ndarray, preview: bool = True,
                       schedule_preview: float | None = None) -> Reference:
    """The reference over the horizon: the slot's position and, from the slot's velocity less the current, the
    course, speed and flight-path angle through the water that hold it (``heading``, ``surge``, ``pitch``).

    ``schedule_preview``: how many seconds of the formation schedule to look ahead (None: the whole horizon)."""
    times = t0 + ts * np.arange(n_p + 1)
    leader = plan.sample(times)
    if not preview:
        leader = np.tile(plan.sample(np.array([t0]))[0], (n_p + 1, 1))
        times = np.full(n_p + 1, t0)
    offset_times = None if schedule_preview is None else np.minimum(times, t0 + schedule_preview)
    position = schedule.desired_positions(follower, times, leader, offset_times)
    velocity = _central_difference(position, ts) if preview else np.zeros_like(position)
    water = velocity - np.asarray(current, dtype=float)[None, :]
    horizontal = np.hypot(water[:, 0], water[:, 1])
    valid = horizontal > 0.1
    course = np.where(valid, np.arctan2(water[:, 1], water[:, 0]), leader[:, 5])
    path = np.where(valid, -np.arctan2(water[:, 2], np.maximum(horizontal, 1e-6)), 0.0)
    return Reference(position, np.unwrap(course), path, horizontal, valid, leader[:, 0:3])
