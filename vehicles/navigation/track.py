"""Kinematic truth for the navigation's tests and bench: a leader and a follower on the same manoeuvres, without
dynamics or a controller, and a run of a :class:`~vehicles.navigation.Navigator` along them.

Both vehicles fly at one surge speed (plus an optional sway and heave) with one piecewise-constant yaw rate, and
roll and pitch swing gently (a few tenths of a degree to degrees, so the attitude enters the sensors). With the
same body velocity and attitude history their NED offset stays what it was at the start: the range to the leader
is constant while its bearing in the follower's body frame turns through every manoeuvre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vehicles.frames import rzyx, tzyx
from vehicles.models.base import VehicleModel
from vehicles.navigation.config import NavigationConfig
from vehicles.navigation.filter import N_STATE
from vehicles.navigation.navigator import NavCounts, Navigator

# straight, a 120 degree turn to starboard, straight, a 180 degree turn to port, straight (t_start s, yaw rate rad/s)
S_TURNS = ((0.0, 0.0), (120.0, math.radians(2.0)), (180.0, 0.0), (300.0, -math.radians(2.0)), (390.0, 0.0))


def _yaw_rate(t: float, schedule: Sequence[tuple[float, float]]) -> float:
    rate = 0.0
    for start, r in schedule:
        if t >= start:
            rate = r
    return rate


def _attitude(t: float, roll_amp: float, pitch_amp: float) -> tuple[float, float, float, float]:
    """Roll and pitch (rad) and their rates at t."""
    wr, wp = 2 * math.pi / 17.0, 2 * math.pi / 29.0
    return (roll_amp * math.sin(wr * t), pitch_amp * math.sin(wp * t),
            roll_amp * wr * math.cos(wr * t), pitch_amp * wp * math.cos(wp * t))


def kinematic_track(duration: float, start: Sequence[float] = (0.0, 0.0, 5.0, 0.0, 0.0, 0.0), speed: float = 1.5,
                    yaw_rates: Sequence[tuple[float, float]] = ((0.0, 0.0),), sway: float = 0.0, heave: float = 0.0,
                    roll_amp_deg: float = 2.0, pitch_amp_deg: float = 1.0, ts: float = 1.0,
                    h: float = 0.02) -> np.ndarray:
    """States [eta, nu] (12 numbers) at t = 0, ts, ..., duration: body velocity [speed, sway, heave], the yaw rate
    of the schedule's newest (t_start, rate) entry, roll and pitch swinging with the given amplitudes. Integrated
    with midpoint steps of h; the body rates are the Euler rates through the inverse of T(roll, pitch)."""
    n_ticks = round(duration / ts)
    steps = round(ts / h)
    eta = np.array(start, dtype=float)
    v_body = np.array([speed, sway, heave])
    ra, pa = math.radians(roll_amp_deg), math.radians(pitch_amp_deg)
    out = np.empty((n_ticks + 1, 12))
    t = 0.0

    def state(t: float, eta: np.ndarray) -> np.ndarray:
        roll, pitch, droll, dpitch = _attitude(t, ra, pa)
        x = np.empty(12)
        x[0:3] = eta[0:3]
        x[3], x[4], x[5] = roll, pitch, eta[5]
        x[6:9] = v_body
        x[9:12] = np.linalg.solve(tzyx(roll, pitch), np.array([droll, dpitch, _yaw_rate(t, yaw_rates)]))
        return x

    out[0] = state(0.0, eta)
    for k in range(1, n_ticks + 1):
        for _ in range(steps):
            tm = t + 0.5 * h
            roll, pitch, _, _ = _attitude(tm, ra, pa)
            psi_m = eta[5] + 0.5 * h * _yaw_rate(t, yaw_rates)
            eta[0:3] += h * (rzyx(roll, pitch, psi_m) @ v_body)
            eta[5] += h * _yaw_rate(tm, yaw_rates)
            t += h
        t = k * ts
        out[k] = state(t, eta)
    return out


def formation_truth(duration: float, offset: Sequence[float] = (-15.0, 10.0, 0.0),
                    yaw_rates: Sequence[tuple[float, float]] = S_TURNS, speed: float = 1.5,
                    start: Sequence[float] = (0.0, 0.0, 5.0, 0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(leader states, follower states) at every tick: the follower starts at ``offset`` [surge, sway, heave] in
    the leader's level frame and flies the same manoeuvres."""
    leader = kinematic_track(duration, start, speed, yaw_rates)
    psi = start[5]
    f_start = np.array(start, dtype=float)
    f_start[0] += math.cos(psi) * offset[0] - math.sin(psi) * offset[1]
    f_start[1] += math.sin(psi) * offset[0] + math.cos(psi) * offset[1]
    f_start[2] += offset[2]
    follower = kinematic_track(duration, f_start, speed, yaw_rates)
    return leader, follower


def leader_dead_reckoning(leader: np.ndarray, heading_bias_deg: float = 1.0, scale: float = 0.003,
                          ts: float = 1.0) -> np.ndarray:
    """(n, 3): where a leader believes it is that navigates by dead reckoning from its true start with a constant
    heading bias and DVL scale error (its published plan, with its own navigation's error): the trapezoid of its
    true NED velocity turned by the bias and scaled, tick to tick. Its error grows at about bias times speed and
    turns with the leader."""
    b = math.radians(heading_bias_deg)
    vel = np.array([rzyx(x[3], x[4], x[5] + b) @ x[6:9] for x in leader]) * (1.0 + scale)
    out = np.empty((leader.shape[0], 3))
    out[0] = leader[0, 0:3]
    for k in range(1, leader.shape[0]):
        out[k] = out[k - 1] + 0.5 * ts * (vel[k - 1] + vel[k])
    return out


@dataclass(frozen=True)
class Flight:
    """A navigator's run along a truth: per tick the true and estimated follower states, the filter's states and
    covariances, the leader's true and believed positions, and the counts at the end."""

    truth: np.ndarray  # (n, n_state)
    estimate: np.ndarray  # (n, n_state)
    state: np.ndarray  # (n, N_STATE)
    covariance: np.ndarray  # (n, N_STATE, N_STATE)
    leader_true: np.ndarray  # (n, 3)
    leader_believed: np.ndarray  # (n, 3)
    true_bias: np.ndarray  # (n,): the AHRS's heading bias
    true_scale: float  # the DVL's scale error
    counts: NavCounts

    def position_error(self) -> np.ndarray:
        """Estimated minus true follower position (n, 3)."""
        return self.estimate[:, 0:3] - self.truth[:, 0:3]

    def relative_error(self) -> np.ndarray:
        """(n, 3): the follower's position relative to the leader as the follower believes it (estimate minus the
        leader's believed position) minus the true relative position. What a formation's slot error comes from."""
        return (self.estimate[:, 0:3] - self.leader_believed) - (self.truth[:, 0:3] - self.leader_true)

    def nees(self) -> np.ndarray:
        """(n,): the position's normalised estimation error squared against its covariance (3 degrees of freedom),
        for a leader believed where it is."""
        err = self.position_error()
        return np.einsum("ki,kij,kj->k", err, np.linalg.inv(self.covariance[:, 0:3, 0:3]), err)


def fly(config: NavigationConfig, model: VehicleModel, leader: np.ndarray | None, follower: np.ndarray,
        leader_offset: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0), ts: float = 1.0,
        leader_believed: np.ndarray | None = None) -> Flight:
    """Run a navigator along ``follower`` (states with at least eta and nu; the actuators are zeros), seeing the
    leader at ``leader`` (states; None: no leader) and believing it at ``leader_believed`` ((n, 3); None: its true
    position) plus ``leader_offset`` (3, or (n, 3))."""
    n = follower.shape[0]
    truth = np.zeros((n, model.n_state))
    truth[:, 0:12] = follower[:, 0:12]
    nav = Navigator(config, model, truth[0])
    est, state, cov = np.empty_like(truth), np.empty((n, N_STATE)), np.empty((n, N_STATE, N_STATE))
    lt = np.full((n, 3), np.nan) if leader is None else leader[:, 0:3].copy()
    lb = (lt if leader_believed is None else leader_believed) + np.asarray(leader_offset, dtype=float)
    bias = np.empty(n)
    for k in range(n):
        e = nav.update(k * ts, truth[k], None if leader is None else lt[k], None if leader is None else lb[k])
        est[k], state[k], cov[k] = e.x, e.state, e.covariance
        bias[k] = nav.sensors.ahrs.bias
    return Flight(truth, est, state, cov, lt, lb, bias, nav.sensors.dvl.scale, nav.estimate.counts)
