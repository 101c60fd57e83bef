"""What a follower should do over its horizon: its slot, the heading and speed that hold it, from the leader's plan.

The leader publishes its predicted trajectory (a :class:`LeaderPlan`); the formation schedule is known ahead, so the
follower's slot is previewed over the whole horizon, coming phase changes included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicles.formation import FormationSchedule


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
        """Leader eta at the given times: linear interpolation (yaw unwrapped), constant-rate extrapolation."""
        eta = self.eta.copy()
        eta[:, 3:6] = np.unwrap(eta[:, 3:6], axis=0)
        out = np.empty((len(times), 6))
        t0, t1 = self.times[0], self.times[-1]
        rate_end = (eta[-1] - eta[-2]) / (self.times[-1] - self.times[-2])
        rate_start = (eta[1] - eta[0]) / (self.times[1] - self.times[0])
        for i in range(6):
            out[:, i] = np.interp(times, self.times, eta[:, i])
        late = times > t1
        out[late] = eta[-1] + np.outer(times[late] - t1, rate_end)
        early = times < t0
        out[early] = eta[0] + np.outer(times[early] - t0, rate_start)
        return out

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
                       n_p: int, current: np.ndarray, preview: bool = True) -> Reference:
    """The reference over the horizon: the slot's position and, from the slot's velocity less the current, the
    course, speed and flight-path angle through the water that hold it (``heading``, ``surge``, ``pitch``)."""
    times = t0 + ts * np.arange(n_p + 1)
    leader = plan.sample(times)
    if not preview:
        leader = np.tile(plan.sample(np.array([t0]))[0], (n_p + 1, 1))
        times = np.full(n_p + 1, t0)
    position = schedule.desired_positions(follower, times, leader)
    velocity = np.gradient(position, ts, axis=0) if preview else np.zeros_like(position)
    water = velocity - np.asarray(current, dtype=float)[None, :]
    horizontal = np.hypot(water[:, 0], water[:, 1])
    valid = horizontal > 0.1
    course = np.where(valid, np.arctan2(water[:, 1], water[:, 0]), leader[:, 5])
    path = np.where(valid, -np.arctan2(water[:, 2], np.maximum(horizontal, 1e-6)), 0.0)
    return Reference(position, np.unwrap(course), path, horizontal, valid, leader[:, 0:3])
