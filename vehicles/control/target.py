"""The target as the follower knows it: a constant-velocity Kalman filter in NED fed by camera detections.

A follower that tracks a target by camera (the paper's pool test) must not use the target's true state. What it has
is its own navigation state and, in some frames, a detection (bearing, elevation, range in its body frame). Each
detection is turned into a NED position with its covariance (``vehicles.sensors``) and fused into a
constant-velocity model, the right model for the paper's target (straight, 0.5 m/s): it averages the camera noise
over many frames and bridges dropouts and moments out of view by prediction. The estimate becomes a
:class:`~vehicles.control.reference.Plan`, the same type a leader publishes, so the MPC tracks it unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicles.control.reference import Plan
from vehicles.sensors import Detection, detection_covariance, detection_to_ned

CHI2_3_999 = 16.27  # 99.9 % point of chi-square with 3 degrees of freedom: the innovation gate


@dataclass(frozen=True)
class EstimatorConfig:
    """Process noise (white acceleration, m^2/s^3) per axis group, the initial velocity uncertainty, the gate."""

    accel_noise_h: float = 2e-4  # horizontal: a target that keeps its course and speed
    accel_noise_v: float = 2e-5  # vertical: a target that keeps its depth
    initial_speed_std: float = 1.0  # m/s, horizontal velocity before any is observed
    initial_vertical_std: float = 0.2  # m/s
    gate: float = CHI2_3_999  # squared Mahalanobis distance above which a detection is refused as an outlier
    min_speed: float = 0.1  # m/s: below this the heading of the target is not taken from its velocity
    heading_speed_std: float = 0.05  # m/s: nor while the velocity's 1-sigma uncertainty is above this

    def __post_init__(self) -> None:
        for name in ("accel_noise_h", "accel_noise_v", "initial_speed_std", "initial_vertical_std", "gate",
                     "min_speed", "heading_speed_std"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"estimator: {name} must be a finite number > 0, got {value!r}")


class TargetEstimator:
    """State [north, east, down, v_north, v_east, v_down] and its covariance; empty until the first detection."""

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.x: np.ndarray | None = None
        self.p: np.ndarray | None = None
        self.t: float | None = None
        self.accepted = 0
        self.refused = 0
        self.last_update: float | None = None

    @property
    def initialised(self) -> bool:
        return self.x is not None

    def reset(self) -> None:
        """Forget the target (it was lost): the next detection starts a new track."""
        self.x = self.p = self.t = self.last_update = None

    def predict(self, t: float) -> None:
        """Propagate the estimate to time t (no-op before the first detection or for t not after the estimate)."""
        if self.x is None or not math.isfinite(t) or t <= self.t:
            return
        self.x, self.p = self._predicted(t)
        self.t = t

    def _predicted(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The state and covariance propagated to time t (the estimate itself unchanged)."""
        dt = max(t - self.t, 0.0)
        f = np.eye(6)
        f[0:3, 3:6] = dt * np.eye(3)
        q = np.zeros((6, 6))
        for axis, spectral in ((0, self.config.accel_noise_h), (1, self.config.accel_noise_h),
                               (2, self.config.accel_noise_v)):
            q[axis, axis] = spectral * dt**3 / 3.0
            q[axis, axis + 3] = q[axis + 3, axis] = spectral * dt**2 / 2.0
            q[axis + 3, axis + 3] = spectral * dt
        return f @ self.x, f @ self.p @ f.T + q

    def update(self, eta: np.ndarray, det: Detection) -> bool:
        """Fuse one detection seen from own pose ``eta``. Returns whether it was used: a non-finite detection or
        pose, or one outside the innovation gate, changes nothing."""
        eta = np.asarray(eta, dtype=float)
        if not det.is_finite() or eta.shape[0] < 6 or not np.all(np.isfinite(eta[0:6])):
            self.refused += 1
            return False
        z = detection_to_ned(eta, det)
        r = detection_covariance(eta, det)
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(r))):
            self.refused += 1
            return False
        if self.x is None:
            self.x = np.concatenate([z, np.zeros(3)])
            c = self.config
            self.p = np.zeros((6, 6))
            self.p[0:3, 0:3] = r
            self.p[3:6, 3:6] = np.diag([c.initial_speed_std**2, c.initial_speed_std**2, c.initial_vertical_std**2])
            self.t = self.last_update = det.t
            self.accepted += 1
            return True
        x_pred, p_pred = self._predicted(det.t)
        innovation = z - x_pred[0:3]
        s = p_pred[0:3, 0:3] + r
        try:
            s_inv = np.linalg.inv(s)
        except np.linalg.LinAlgError:
            self.refused += 1
            return False
        if float(innovation @ s_inv @ innovation) > self.config.gate:
            self.refused += 1
            return False
        gain = p_pred[:, 0:3] @ s_inv
        i_kh = np.eye(6)
        i_kh[:, 0:3] -= gain
        p_new = i_kh @ p_pred @ i_kh.T + gain @ r @ gain.T  # Joseph form: stays symmetric positive definite
        self.x = x_pred + gain @ innovation
        self.p = 0.5 * (p_new + p_new.T)
        self.t = max(self.t, det.t)
        self.last_update = det.t
        self.accepted += 1
        return True

    def position(self) -> np.ndarray:
        assert self.x is not None, "no target estimate yet"
        return self.x[0:3].copy()

    def velocity(self) -> np.ndarray:
        assert self.x is not None, "no target estimate yet"
        return self.x[3:6].copy()

    def heading(self, fallback: float) -> float:
        """The target's course from its estimated velocity; ``fallback`` while that is too slow or too uncertain to
        tell. Right after acquisition the velocity is a guess (measured: three detections at 15 m put a target moving
        at 0.5 m/s north-east at 0.76 m/s south-west), and a course from it swings the slot to the far side."""
        v = self.velocity()
        speed = math.hypot(v[0], v[1])
        speed_std = math.sqrt(max(self.p[3, 3], self.p[4, 4]))
        if speed < max(self.config.min_speed, 3.0 * speed_std) or speed_std > self.config.heading_speed_std:
            return float(fallback)
        return math.atan2(v[1], v[0])

    def plan(self, t: float, horizon: int, ts: float, fallback_heading: float) -> Plan:
        """The estimated trajectory from time t over ``horizon`` periods: constant velocity, level, heading along
        the velocity. Always finite (a Plan refuses anything else)."""
        self.predict(t)
        times = t + ts * np.arange(horizon + 1)
        v = self.velocity()
        eta = np.zeros((horizon + 1, 6))
        eta[:, 0:3] = self.position()[None, :] + (times - t)[:, None] * v[None, :]
        eta[:, 5] = self.heading(fallback_heading)
        nu = np.zeros((horizon + 1, 6))
        nu[:, 0] = math.hypot(v[0], v[1])
        nu[:, 2] = v[2]
        return Plan(times, eta, nu)
