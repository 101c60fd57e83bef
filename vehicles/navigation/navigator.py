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
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba as nb
import numpy as np

from vehicles.models.base import VehicleModel
from vehicles.navigation import filter as kf
from vehicles.navigation.config import NavigationConfig, bias_walk_rad_per_sqrt_s, chi2_quantile
from vehicles.navigation.sensors import Readings, RelativeFix, SensorSuite, own_readings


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


@nb.njit(cache=True, nogil=True)
def _sense_and_fuse(x: np.ndarray, t: float, bias: float, since: float, dvl_noise: np.ndarray,
                    ahrs_noise: np.ndarray, depth_noise: np.ndarray, params: np.ndarray, dvl: np.ndarray,
                    ahrs: np.ndarray, memory: np.ndarray, constants: np.ndarray, tally: np.ndarray, dt: float,
                    started: bool, absolute: np.ndarray, relative: np.ndarray, leader: np.ndarray, fixes: int,
                    dropped: int, out_of_range: int, estimate: np.ndarray) -> tuple[float, float]:
    """A simulated tick in one compiled call: the DVL, AHRS and depth readings of the true state x
    (``sensors.own_readings``, into ``dvl`` and ``ahrs``), then the filter's tick on them and the fixes
    (``filter.fuse``, the vehicle's actuators read from x). Returns the AHRS's walked bias and its time."""
    depth, bias, since = own_readings(x, t, bias, since, dvl_noise, ahrs_noise, depth_noise, params, dvl, ahrs)
    kf.fuse(memory, constants, tally, dvl, ahrs, depth, dt, started, x[12:], absolute, relative, leader, fixes,
            dropped, out_of_range, estimate)
    return bias, since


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
        n_act = model.n_state - 12
        # the filter's memory and constants, each one buffer for kf.fuse; the names below are views into them
        self._memory, self._constants = np.zeros(kf.M_ACTUATORS + n_act), np.zeros(kf.N_CONSTANTS)
        self._tally = np.zeros(kf.N_TALLY, dtype=np.int64)  # the counts (NavCounts' order), the gated streaks
        m, c = self._memory, self._constants
        self._xs, self._last, self._prev = m[kf.M_XS:kf.M_P], m[kf.M_LAST:kf.M_PREV], m[kf.M_PREV:kf.M_RATES]
        self._p = m[kf.M_P:kf.M_LAST].reshape(kf.N_STATE, kf.N_STATE)
        self._rates, self._att, self._att_var = m[kf.M_RATES:kf.M_ATT], m[kf.M_ATT:kf.M_ATT_VAR], \
            m[kf.M_ATT_VAR:kf.M_DISAGREEMENT]
        self._disagreement, self._actuators = m[kf.M_DISAGREEMENT:kf.M_ACTUATORS], m[kf.M_ACTUATORS:]
        self._var_att, self._noise = c[kf.C_VAR_ATT:kf.C_VAR_RATE], c[kf.C_NOISE:kf.C_DEPTH_VARIANCE]
        roll_pitch, heading = math.radians(ahrs.roll_pitch_sigma_deg), math.radians(ahrs.heading_sigma_deg)
        self._var_att[:] = [roll_pitch**2, roll_pitch**2, heading**2]
        relative = config.relative_fix is not None  # the frame drift is a state only with a relative fix
        drift0, drift_walk = (f.leader_drift_sigma_m_s, f.leader_drift_walk_m_s_per_sqrt_s) if relative else (0, 0)
        self._noise[:] = [config.dvl.velocity_sigma**2, roll_pitch**2, heading**2, bias_walk_rad_per_sqrt_s(ahrs)**2,
                          f.position_walk_m_per_sqrt_s**2, drift_walk**2]
        c[kf.C_VAR_RATE] = math.radians(ahrs.rate_sigma_deg_s) ** 2
        c[kf.C_DEPTH_VARIANCE] = config.depth.sigma_m**2
        c[kf.C_GATE:kf.C_GATE + 3] = [chi2_quantile(f.gate_probability, m) for m in (1, 2, 3)]
        c[kf.C_ABSOLUTE_VARIANCE] = 0.0 if config.absolute_fix is None else config.absolute_fix.sigma_m**2
        c[kf.C_MIN_HORIZONTAL] = 0.5 * config.relative_fix.min_range_m if relative else 0.0
        c[kf.C_REACQUIRE] = f.reacquire_after
        sigma0 = f.initial_position_sigma_m
        self._xs[0:3] = x0[0:3] + sigma0 * self.sensors.start_rng.standard_normal(3)
        self._p[:, :] = np.diag([sigma0**2] * 3 + [math.radians(ahrs.heading_bias_initial_deg)**2,
                                                   config.dvl.scale_error**2] + [drift0**2] * 2)
        self._last[:] = np.concatenate([x0[6:9], x0[3:6]])  # the last good [u, v, w, roll, pitch, heading] ...
        self._rates[:] = x0[9:12]  # ... and [p, q, r]
        self._att[:], self._att_var[:] = x0[3:6], self._var_att  # the smoothed attitude and its variance
        self._prev[:] = self._last  # the reading dead reckoning starts from
        self._actuators[:] = x0[model.actuator_slice]
        # what a reading of the wrong shape becomes: NaNs, which the filter refuses and counts
        self._nan = {size: np.full(size, math.nan) for size in (3, 6, n_act)}
        self._no_actuators = np.empty(0)  # none read this tick
        self._absolute, self._relative_fix, self._leader = np.zeros(2), np.zeros(6), np.zeros(3)  # a tick's fixes
        self._dvl, self._ahrs = np.empty(3), np.empty(6)  # a simulated tick's own readings (update)
        self._t = float(t0)
        self._started = False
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
            self._tally[kf.T_REFUSED] += 1  # the sensor sees no leader (and still draws its numbers)
            leader = None
        t = float(t)
        if not self._takes(t):  # refused by fuse, after the sensors drew their numbers
            readings = self.sensors.measure(t, x_true, leader)
            return self.fuse(readings, leader_believed_position, x_true[self.model.actuator_slice])
        s, a = self.sensors, self.sensors.ahrs  # what measure and fuse do, the readings straight to the filter
        fixes = self._fixes(*s.fixes(t, x_true, leader), leader_believed_position)
        x = np.empty(self.model.n_state)
        a.bias, a.t = _sense_and_fuse(x_true, t, a.bias, a.t, *s.own_draws(), self._dvl, self._ahrs, self._memory,
                                      self._constants, self._tally, t - self._t, self._started, self._absolute,
                                      self._relative_fix, self._leader, fixes, *self._lost_fixes(), x)
        self._t, self._started = t, True
        self._estimate = self._make_estimate(x)
        return self._estimate

    def fuse(self, readings: Readings, leader_believed_position: Any = None, actuators: Any = None) -> NavEstimate:
        """One tick from readings: dead reckoning from the last tick to ``readings.t``, then the depth, the
        absolute fix and the relative fix (``kf.fuse``, once the readings are checked here). ``actuators``: the
        vehicle's own measured actuator states (None: the last ones)."""
        tally = self._tally
        t = readings.t
        if not self._takes(t):
            tally[kf.T_TICKS] += 1
            tally[kf.T_REFUSED] += 1
            return self._refresh_counts()
        dvl, ahrs = self._reading(readings.dvl, 3), self._reading(readings.ahrs, 6)
        try:
            depth = float(readings.depth)
        except (TypeError, ValueError):
            depth = math.nan
        read = self._no_actuators if actuators is None else self._reading(actuators, self._actuators.shape[0])
        fixes = self._fixes(readings.absolute, readings.relative, leader_believed_position)
        x = np.empty(self.model.n_state)
        kf.fuse(self._memory, self._constants, tally, dvl, ahrs, depth, t - self._t, self._started, read,
                self._absolute, self._relative_fix, self._leader, fixes, *self._lost_fixes(), x)
        self._t, self._started = t, True
        self._estimate = self._make_estimate(x)
        return self._estimate

    def _takes(self, t: float) -> bool:
        """A tick at t is fused: finite, not before the last, and after it once started."""
        return math.isfinite(t) and t >= self._t and not (self._started and t == self._t)

    def _fixes(self, absolute: Any, relative: RelativeFix | None, leader_believed: Any) -> int:
        """The fixes for ``kf.fuse`` (its ABSOLUTE_GIVEN and RELATIVE_GIVEN, each copied into its buffer), those
        not finite refused and counted, as a relative fix without a leader to range to."""
        tally, fixes = self._tally, 0
        if absolute is not None and self.config.absolute_fix is not None:
            z = np.asarray(absolute, dtype=float)
            if z.shape == (2,) and _finite(z):
                self._absolute[:] = z
                fixes |= kf.ABSOLUTE_GIVEN
            else:
                tally[kf.T_REFUSED] += 1
        if relative is not None:
            leader = None if leader_believed is None else self._reading(leader_believed, 3)
            if leader is None or not relative.is_finite() or not kf.all_finite(leader):
                tally[kf.T_REFUSED] += 1
            else:
                self._leader[:] = leader
                r = self._relative_fix
                r[0], r[1], r[2], r[3], r[4], r[5] = (relative.range, relative.bearing, relative.elevation,
                                                      relative.range_std, relative.bearing_std,
                                                      relative.elevation_std)
                fixes |= kf.RELATIVE_GIVEN
        return fixes

    def _lost_fixes(self) -> tuple[int, int]:
        """The simulated relative sensor's counts of fixes dropped and out of range (-1, -1: no such sensor)."""
        sensor = self.sensors.relative
        return (-1, -1) if sensor is None else (sensor.dropouts, sensor.out_of_range)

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

    def _counts(self) -> NavCounts:
        return NavCounts(*self._tally[0:kf.T_STREAK].tolist())

    def _refresh_counts(self) -> NavEstimate:
        e = self._estimate
        self._estimate = NavEstimate(e.t, e.x, e.state, e.covariance, e.attitude_std, self._counts())
        return self._estimate

    def _make_estimate(self, x: np.ndarray | None = None) -> NavEstimate:
        """The estimate of now; ``x``: its state, when ``kf.fuse`` filled it already."""
        xs, p = self._xs, self._p
        if x is None:
            x = np.empty(self.model.n_state)
            kf.fill_estimate(xs, self._last, self._att, self._rates, x)  # the smoothed attitude, the heading less
            x[12:] = self._actuators  # the bias
        roll, pitch, heading = self._att_var.tolist()
        std = (math.sqrt(roll), math.sqrt(pitch), math.sqrt(heading + max(float(p[kf.BIAS, kf.BIAS]), 0.0)))
        return NavEstimate(self._t, x, xs.copy(), p.copy(), std, self._counts())
