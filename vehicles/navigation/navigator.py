"""A follower's navigation: its sensors and the filter, called once a tick.

::

    nav = Navigator(config, model, x0)                  # at the start, from the start state
    est = nav.update(t, x_true, leader_true, leader_believed)   # every tick: the sensors, then the filter
    est.x                                               # the model's state layout, as estimated
    est.plain()                                         # plain numbers for a log message

:meth:`Navigator.update` draws the readings from the true state (the simulation); :meth:`Navigator.fuse` takes
readings from anywhere (a real vehicle's instruments). Nothing non-finite gets into the estimate: a reading, a
leader position or a tick time that is not finite is refused and counted, and the estimate carries on by dead
reckoning on the last good readings.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from vehicles.models.base import VehicleModel
from vehicles.navigation import filter as kf
from vehicles.navigation.config import NavigationConfig, bias_walk_rad_per_sqrt_s, chi2_quantile
from vehicles.navigation.sensors import Readings, SensorSuite


class NavCounts(NamedTuple):
    """What the navigator did since the start. A fix "used" is fused; "rejected", refused by the chi-square gate (an
    outlier); a relative fix "dropped" is one due and lost by the modem, "out of range" one due with the leader outside
    the modem's range band or too near for a bearing (both counted by the simulated sensor, so zero when readings come
    from elsewhere through :meth:`Navigator.fuse`). "refused": inputs not finite (a reading, a leader position, a tick's
    time: each counts once), and a relative fix without a leader's believed position or without this tick's attitude.
    "ticks": calls, refused ones included. "reacquisitions": a fix used after ``reacquire_after`` gated ones of its kind
    in a row widened the position covariance."""

    ticks: int = 0
    refused: int = 0
    depth_used: int = 0
    depth_rejected: int = 0
    absolute_used: int = 0
    absolute_rejected: int = 0
    relative_used: int = 0
    relative_rejected: int = 0
    relative_dropped: int = 0
    relative_out_of_range: int = 0
    reacquisitions: int = 0

    @property
    def fixes_used(self) -> int:
        """Absolute and relative fixes fused (the depth sensor's readings are not fixes)."""
        return self.absolute_used + self.relative_used

    @property
    def fixes_rejected(self) -> int:
        return self.absolute_rejected + self.relative_rejected


COUNT_NAMES = NavCounts._fields


def horizontal_sigma(nn: Any, ne: Any, ee: Any) -> Any:
    """The horizontal 1-sigma a position covariance claims: the square root of the larger eigenvalue of its
    north-east block (numbers, or arrays of them), the figure a follower's monitor judges. Python floats stay in
    Python's arithmetic (a follower asks once a tick), the same numbers as numpy's."""
    sqrt, at_least = (math.sqrt, max) if type(nn) is float else (np.sqrt, np.maximum)
    largest = 0.5 * (nn + ee) + sqrt(0.25 * (nn - ee) ** 2 + ne * ne)
    return sqrt(at_least(largest, 0.0))


@dataclass(slots=True)  # a value, never changed once made; not frozen, which costs microseconds a tick
class NavEstimate:
    """The navigation estimate at time ``t``.

    ``x``: the model's full state layout. eta = [north, east, down] from the filter, [roll, pitch] and the heading less
    the estimated bias as the AHRS reads them, smoothed by the body rates (``filter.smooth_attitude``); nu = the DVL's
    [u, v, w] less the estimated scale error, the AHRS's [p, q, r]; the actuator states as the vehicle measures them
    (passed through). ``state``: the filter's states [north, east, down, heading bias, DVL scale error, frame drift
    north and east] (m, rad, -, m/s); ``covariance``: their 7 x 7 covariance, whose top-left 3 x 3 is the position's.
    The frame drift is the speed at which the leader's believed position slides over the ground (zero, with a zero
    variance, unless a relative fix and ``filter.leader_drift_*`` say otherwise). ``attitude_std``: 1-sigma of roll,
    pitch and heading as estimated (the smoothed angles', and for the heading the bias's uncertainty too)."""

    t: float
    x: np.ndarray
    state: np.ndarray
    covariance: np.ndarray
    attitude_std: tuple[float, float, float]
    counts: NavCounts

    @property
    def position(self) -> np.ndarray:
        return self.x[0:3]

    @property
    def position_covariance(self) -> np.ndarray:
        return self.covariance[0:3, 0:3]

    @property
    def horizontal_sigma(self) -> float:
        """m: the position's horizontal 1-sigma (:func:`horizontal_sigma`)."""
        (nn, ne), (_, ee) = self.covariance[0:2, 0:2].tolist()
        return horizontal_sigma(nn, ne, ee)

    @property
    def heading_bias(self) -> float:
        """rad: the AHRS reads the heading plus this."""
        return float(self.state[kf.BIAS])

    @property
    def heading_bias_variance(self) -> float:
        return float(self.covariance[kf.BIAS, kf.BIAS])

    @property
    def leader_drift(self) -> np.ndarray:
        """[north, east] m/s: how fast the leader's believed position slides over the ground, as estimated."""
        return self.state[kf.DRIFT_N:kf.DRIFT_E + 1]

    @property
    def dvl_scale(self) -> float:
        """The DVL reads (1 + this) times the velocity."""
        return float(self.state[kf.SCALE])

    def message_fields(self) -> dict[str, Any]:
        """What a ``nav`` message carries of the estimate (fleet/messages.py ``Nav``), as plain numbers: ``eta``,
        ``nu``, ``position_cov``, ``heading_bias``, ``heading_bias_std`` (as in :meth:`plain`) and ``counts``, the
        counts by name."""
        x, c = self.x.tolist(), self.covariance[0:kf.BIAS + 1, 0:kf.BIAS + 1].tolist()
        return {"eta": x[0:6], "nu": x[6:12],
                "position_cov": [c[0][0], c[0][1], c[0][2], c[1][1], c[1][2], c[2][2]],
                "heading_bias": float(self.state[kf.BIAS]),
                "heading_bias_std": math.sqrt(max(c[kf.BIAS][kf.BIAS], 0.0)), "counts": self.counts._asdict()}

    def plain(self) -> dict[str, Any]:
        """Python floats, ints and lists of floats, for a log message: ``t``, ``eta``, ``nu``, ``act``,
        ``position_cov`` (the position covariance's upper triangle: nn, ne, nd, ee, ed, dd; m^2),
        ``heading_bias`` and ``heading_bias_std`` (rad), ``dvl_scale`` and ``dvl_scale_std``, ``attitude_std``
        (rad), ``leader_drift`` (m/s, north and east), and every count of :class:`NavCounts` by its name."""
        c, x, xs = self.covariance.tolist(), self.x.tolist(), self.state.tolist()
        out: dict[str, Any] = {
            "t": float(self.t), "eta": x[0:6], "nu": x[6:12], "act": x[12:],
            "position_cov": [c[0][0], c[0][1], c[0][2], c[1][1], c[1][2], c[2][2]],
            "heading_bias": xs[kf.BIAS], "heading_bias_std": math.sqrt(max(c[kf.BIAS][kf.BIAS], 0.0)),
            "dvl_scale": xs[kf.SCALE], "dvl_scale_std": math.sqrt(max(c[kf.SCALE][kf.SCALE], 0.0)),
            "attitude_std": [float(v) for v in self.attitude_std],
            "leader_drift": xs[kf.DRIFT_N:kf.DRIFT_E + 1],
        }
        out.update(self.counts._asdict())
        return out


def _finite(a: np.ndarray) -> bool:
    return a.dtype == np.float64 and kf.all_finite(a)


class Navigator:
    """One vehicle's sensors and navigation filter. ``x0``: the start state in the model's layout (the launch
    position, known to ``filter.initial_position_sigma_m``); ``t0``: its time."""

    def __init__(self, config: NavigationConfig, model: VehicleModel, x0: Any, t0: float = 0.0) -> None:
        x0 = np.array(x0, dtype=float)
        if x0.shape != (model.n_state,) or not _finite(x0) or not math.isfinite(t0):
            raise ValueError(f"Navigator: x0 must be {model.n_state} finite numbers ({model.name}) and t0 finite")
        if model.actuator_slice != slice(12, model.n_state):
            raise ValueError(f"Navigator: the actuator states must follow eta and nu ({model.name})")
        self.config, self.model = config, model
        self.sensors = SensorSuite(config, t0)
        f, ahrs = config.filter, config.ahrs
        self._n = dict.fromkeys(COUNT_NAMES, 0)
        self._streak = {"depth": 0, "absolute": 0, "relative": 0}
        self._gate = {m: chi2_quantile(f.gate_probability, m) for m in (1, 2, 3)}
        roll_pitch, heading = math.radians(ahrs.roll_pitch_sigma_deg), math.radians(ahrs.heading_sigma_deg)
        self._var_att = np.array([roll_pitch**2, roll_pitch**2, heading**2])
        self._roll_pitch_std = roll_pitch
        self._act = model.actuator_slice
        relative = config.relative_fix is not None  # the frame drift is a state only with a relative fix
        drift0, drift_walk = (f.leader_drift_sigma_m_s, f.leader_drift_walk_m_s_per_sqrt_s) if relative else (0, 0)
        self._noise = np.array([config.dvl.velocity_sigma**2, roll_pitch**2, heading**2,
                                bias_walk_rad_per_sqrt_s(ahrs)**2, f.position_walk_m_per_sqrt_s**2, drift_walk**2])
        sigma0 = f.initial_position_sigma_m
        self._xs = np.zeros(kf.N_STATE)
        self._xs[0:3] = x0[0:3] + sigma0 * self.sensors.start_rng.standard_normal(3)
        self._p = np.diag([sigma0**2] * 3 + [math.radians(ahrs.heading_bias_initial_deg)**2,
                                             config.dvl.scale_error**2] + [drift0**2] * 2)
        self._last = np.concatenate([x0[6:9], x0[3:6]])  # the last good [u, v, w, roll, pitch, heading] ...
        self._rates = x0[9:12].copy()  # ... and [p, q, r]
        self._att, self._att_var = x0[3:6].copy(), self._var_att.copy()  # the smoothed attitude and its variance
        self._var_rate = math.radians(ahrs.rate_sigma_deg_s) ** 2
        self._depth_variance = config.depth.sigma_m**2
        # what a reading of the wrong shape becomes: NaNs, which the filter refuses and counts
        self._nan = {size: np.full(size, math.nan) for size in (3, 6, model.n_state - 12)}
        self._no_actuators = np.empty(0)  # none read this tick
        self._prev = self._last.copy()  # the reading dead reckoning starts from
        self._actuators = x0[model.actuator_slice].copy()
        self._t = float(t0)
        self._started = False
        self._disagreement = np.zeros(3)
        self._no_bearing = 0
        self._z3, self._sigma3, self._leader = np.zeros(3), np.zeros(3), np.zeros(3)
        rel = config.relative_fix
        self._min_horizontal = 0.5 * rel.min_range_m if rel is not None else 0.0
        self._filter_state = (self._xs, self._p, self._last, self._prev, self._rates, self._att, self._att_var)
        self._filter_constants = (self._var_att, self._var_rate, self._noise, self._depth_variance, self._gate[1],
                                  self._disagreement)  # kf.advance's arguments: arrays changed in place, numbers
        self._estimate = self._make_estimate()

    @property
    def estimate(self) -> NavEstimate:
        """The newest estimate (before the first tick: the start)."""
        return self._estimate

    def update(self, t: float, x_true: Any, leader_true_position: Any = None,
               leader_believed_position: Any = None) -> NavEstimate:
        """One tick: the sensors read the true state ``x_true`` (model layout) and, for the relative fix, the
        leader's true position (NED; None: none this tick); the filter fuses them, the relative fix against
        ``leader_believed_position`` (NED: where the follower believes the leader is, from its published plan)."""
        x_true = np.asarray(x_true, dtype=float)
        if x_true.shape != (self.model.n_state,):
            raise ValueError(f"Navigator.update: x_true must have shape ({self.model.n_state},), got {x_true.shape}")
        leader = None if leader_true_position is None else np.asarray(leader_true_position, dtype=float)
        if leader is not None and not (leader.shape == (3,) and kf.all_finite(leader)):
            self._n["refused"] += 1  # the sensor sees no leader (and still draws its numbers)
            leader = None
        readings = self.sensors.measure(t, x_true, leader)
        return self.fuse(readings, leader_believed_position, x_true[self.model.actuator_slice])

    def fuse(self, readings: Readings, leader_believed_position: Any = None, actuators: Any = None) -> NavEstimate:
        """One tick from readings: dead reckoning from the last tick to ``readings.t``, then the depth, the
        absolute fix and the relative fix. ``actuators``: the vehicle's own measured actuator states (None: the
        last ones)."""
        n = self._n
        n["ticks"] += 1
        t = readings.t
        if not math.isfinite(t) or t < self._t or (self._started and t == self._t):
            n["refused"] += 1
            return self._refresh_counts()
        dvl, ahrs = self._reading(readings.dvl, 3), self._reading(readings.ahrs, 6)
        try:
            depth = float(readings.depth)
        except (TypeError, ValueError):
            depth = math.nan
        read = self._no_actuators if actuators is None else self._reading(actuators, self._actuators.shape[0])
        x = np.empty(self.model.n_state)
        refused, depth_status = kf.advance(*self._filter_state, dvl, ahrs, depth, t - self._t, self._started,
                                           *self._filter_constants, read, self._actuators, x)
        n["refused"] += refused.bit_count()
        fixes = n["absolute_used"] + n["relative_used"] + n["reacquisitions"]
        ahrs_now = not refused & kf.AHRS_REFUSED
        self._t, self._started = t, True
        if depth_status == kf.USED:  # the usual case, without the gate's bookkeeping
            self._streak["depth"] = 0
            n["depth_used"] += 1
        elif depth_status != kf.NOT_TRIED:
            self._fix("depth", kf.update_depth, self._xs, self._p, depth, self._depth_variance, self._gate[1],
                      self._disagreement, status=depth_status)
        if readings.absolute is not None and self.config.absolute_fix is not None:
            z = np.asarray(readings.absolute, dtype=float)
            if z.shape == (2,) and _finite(z):
                self._fix("absolute", kf.update_absolute, self._xs, self._p, float(z[0]), float(z[1]),
                          self.config.absolute_fix.sigma_m**2, self._gate[2], self._disagreement)
            else:
                n["refused"] += 1
        self._relative(readings, leader_believed_position, ahrs_now)
        if n["absolute_used"] + n["relative_used"] + n["reacquisitions"] != fixes:  # a fix moved the estimate on
            kf.fill_estimate(self._xs, self._last, self._att, self._rates, x)
        self._estimate = self._make_estimate(x)
        return self._estimate

    def _reading(self, values: Any, size: int) -> np.ndarray:
        """``values`` as ``size`` float64 numbers; NaNs (refused by the filter) when they are not."""
        if type(values) is np.ndarray and values.dtype == np.float64:
            a = values
        else:
            try:
                a = np.asarray(values, dtype=float)
            except (TypeError, ValueError):
                return self._nan[size]
        return a if a.shape == (size,) else self._nan[size]

    def _relative(self, readings: Readings, leader_believed: Any, ahrs_now: bool) -> None:
        sensor = self.sensors.relative
        if sensor is not None:  # the (simulated) sensor's own counts of lost fixes, and the filter's
            self._n["relative_dropped"] = sensor.dropouts
            self._n["relative_out_of_range"] = sensor.out_of_range + self._no_bearing
        fix = readings.relative
        if fix is None:
            return
        if leader_believed is None or not ahrs_now:  # no leader to range to, or no attitude of this tick
            self._n["refused"] += 1
            return
        leader = self._reading(leader_believed, 3)
        if not fix.is_finite() or not kf.all_finite(leader):
            self._n["refused"] += 1
            return
        self._leader[:] = leader
        self._z3[0], self._z3[1], self._z3[2] = fix.range, fix.bearing, fix.elevation
        self._sigma3[0], self._sigma3[1], self._sigma3[2] = fix.range_std, fix.bearing_std, fix.elevation_std
        self._fix("relative", kf.update_relative, self._xs, self._p, self._last[3:6], self._leader, self._z3,
                  self._sigma3, self._var_att, self._gate[3], self._min_horizontal, self._disagreement)

    def _fix(self, kind: str, update: Callable[..., tuple[int, float]], *args: Any, status: int | None = None) -> None:
        """One fix through the gate (``status``: what ``update(*args)`` already returned, if it was called). After ``reacquire_after`` gated fixes of this kind in a row, the position
        covariance is widened by the outer product of the disagreement (the position this fix implies less the
        estimate): the fix then passes the gate (its normalised innovation falls below 1) and moves the estimate
        most of the way to it."""
        n = self._n
        if status is None:
            status, _ = update(*args)
        if status == kf.GATED:
            self._streak[kind] += 1
            after = self.config.filter.reacquire_after
            if after and self._streak[kind] >= after:
                e = self._disagreement
                self._p[0:3, 0:3] += np.outer(e, e)
                status, _ = update(*args)
                if status == kf.USED:
                    n["reacquisitions"] += 1
        if status == kf.USED:
            self._streak[kind] = 0
            n[f"{kind}_used"] += 1
        elif status == kf.GATED:
            n[f"{kind}_rejected"] += 1
        elif kind == "relative":  # the leader predicted right above or below: no bearing
            self._no_bearing += 1
            n["relative_out_of_range"] += 1
        else:
            n["refused"] += 1

    def _refresh_counts(self) -> NavEstimate:
        e = self._estimate
        self._estimate = NavEstimate(e.t, e.x, e.state, e.covariance, e.attitude_std, NavCounts(*self._n.values()))
        return self._estimate

    def _make_estimate(self, x: np.ndarray | None = None) -> NavEstimate:
        """The estimate of now; ``x``: its state, when ``kf.advance`` (and a fix after it) filled it already."""
        xs, p = self._xs, self._p
        if x is None:
            x = np.empty(self.model.n_state)
            kf.fill_estimate(xs, self._last, self._att, self._rates, x)  # the smoothed attitude, the heading less
            x[self._act] = self._actuators  # the bias
        roll, pitch, heading = self._att_var.tolist()
        std = (math.sqrt(roll), math.sqrt(pitch), math.sqrt(heading + max(float(p[kf.BIAS, kf.BIAS]), 0.0)))
        return NavEstimate(self._t, x, xs.copy(), p.copy(), std, NavCounts(*self._n.values()))
