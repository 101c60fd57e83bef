"""What a follower's navigation sensors give at a tick, from the true state (the simulation's truth; on a real
vehicle, the instruments themselves).

* **DVL** (bottom lock): body velocity over ground [u, v, w] times (1 + s), s a constant scale error drawn once a
  run, plus white noise on each axis.
* **AHRS**: roll and pitch with white noise; heading with white noise plus a bias that wanders as a random walk
  (its step over dt has the 1-sigma ``walk * sqrt(dt)``), the bias at the start drawn from its initial spread; body
  rates [p, q, r] with white noise.
* **Depth**: down with white noise.
* **Absolute fix** (optional): north and east with white noise, every period.
* **Relative fix** (optional): range, bearing and elevation from the follower to its leader's TRUE position in the
  follower's true body frame (the conventions of vehicles/sensors.py), with noise; lost with a probability, and
  outside the modem's range band.

Sampling: every instrument is read at the tick itself (a DVL pings and an AHRS runs at several hertz; the value at
the tick stands for them, and the filter integrates between ticks by the trapezoid). The noise of a reading is
independent from tick to tick.

Determinism: each sensor has its own generator, spawned from the table's seed (``numpy.random.SeedSequence``), and
each ``measure`` call draws the same count of numbers whatever the outcome (a fix not due, dropped, out of range,
or a non-finite input still draws), as :meth:`vehicles.sensors.Camera.observe` does; the numbers are drawn in blocks
(:class:`Normals`), which gives the very numbers drawing them call by call would. Two runs with the same seed see
the same readings, and adding or removing an absolute fix leaves the other sensors' noise unchanged.

Speed: :meth:`SensorSuite.measure` reads the DVL, the AHRS and the depth sensor in one compiled call (numba): beside
a follower's MPC step, each Python call of a tick costs several times what it costs alone (docs/performance.md).
The relative fix, due every few ticks, stays in Python arithmetic (``body_polar``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numba as nb
import numpy as np

from vehicles.frames import wrap_angle
from vehicles.navigation.config import (AbsoluteFixConfig, AhrsConfig, DepthConfig, DvlConfig, NavigationConfig,
                                        RelativeFixConfig, bias_walk_rad_per_sqrt_s)

STREAMS = ("dvl", "ahrs", "depth", "absolute_fix", "relative_fix", "start")  # the seed's children, in this order
EPS_T = 1e-9  # s: a fix due at t counts as due at a tick within this of t


def generators(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per stream of :data:`STREAMS`, from one seed."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(STREAMS, children)}


def _all_finite(values: Sequence[float]) -> bool:
    """Every one of a few numbers finite (in about half the time of a generator through ``all``)."""
    return all(map(math.isfinite, values))


def body_polar(eta: Sequence[float], target: Sequence[float]) -> tuple[float, float, float]:
    """:func:`vehicles.sensors.body_polar` in scalar arithmetic (a tenth of its time): bearing, elevation (rad)
    and range (m) of the NED point ``target`` in the body frame of pose ``eta``. Python's own (math.hypot is
    Python's, not the C library's that compiled code calls: they differ in the last bit of one in some hundreds)."""
    dn, de, dd = target[0] - eta[0], target[1] - eta[1], target[2] - eta[2]
    cf, sf = math.cos(eta[3]), math.sin(eta[3])
    ct, st = math.cos(eta[4]), math.sin(eta[4])
    cp, sp = math.cos(eta[5]), math.sin(eta[5])
    # d_body = R(roll, pitch, yaw)' d, R = Rz Ry Rx (vehicles.frames.rzyx), written out
    x = cp * ct * dn + sp * ct * de - st * dd
    y = (-sp * cf + cp * st * sf) * dn + (cp * cf + sf * st * sp) * de + ct * sf * dd
    z = (sp * sf + cp * cf * st) * dn + (-cp * sf + st * sp * cf) * de + ct * cf * dd
    return math.atan2(y, x), math.atan2(z, math.hypot(x, y)), math.sqrt(x * x + y * y + z * z)


class _Periodic:
    """Due at t0 + k * period, k = 1, 2, ...; a tick that passes several due times takes one fix."""

    def __init__(self, period: float, t0: float) -> None:
        self.period, self.t0, self.k = period, t0, 1

    def due(self, t: float) -> bool:
        if not math.isfinite(t) or t < self.t0 + self.k * self.period - EPS_T:
            return False
        self.k = math.floor((t - self.t0) / self.period + EPS_T) + 1
        return True


class Normals:
    """A generator's standard normals, ``width`` a call. Drawn ``block`` calls at a time (one numpy call instead of
    one a tick); numpy's Generator fills an array element by element from its stream, so the numbers are those that
    drawing ``width`` at each call would give. ``next_row``: the next ``width``, a row of the block (a float64
    view: a new block is a new array, so a row once given never changes)."""

    def __init__(self, rng: np.random.Generator, width: int, block: int = 256) -> None:
        self.rng, self.width, self.block = rng, width, block
        self.rows = np.empty((0, width))
        self.i = 0

    def next_row(self) -> np.ndarray:
        if self.i == self.rows.shape[0]:
            self.rows = self.rng.standard_normal((self.block, self.width))
            self.i = 0
        self.i += 1
        return self.rows[self.i - 1]



@nb.njit(cache=True, nogil=True)
def _dvl_into(x: np.ndarray, noise: np.ndarray, k: float, sigma: float, out: np.ndarray) -> None:
    """out = k [u, v, w] + sigma noise."""
    for i in range(3):
        out[i] = k * x[6 + i] + sigma * noise[i]


@nb.njit(cache=True, nogil=True)
def _ahrs_into(x: np.ndarray, noise: np.ndarray, bias: float, s_rp: float, s_h: float, s_rate: float,
               out: np.ndarray) -> None:
    """out = [roll, pitch, heading + bias (wrapped when finite), p, q, r] plus noise."""
    out[0] = x[3] + s_rp * noise[0]
    out[1] = x[4] + s_rp * noise[1]
    heading = x[5] + bias + s_h * noise[2]
    out[2] = wrap_angle(heading) if math.isfinite(heading) else heading
    for i in range(3):
        out[3 + i] = x[9 + i] + s_rate * noise[3 + i]


@nb.njit(cache=True, nogil=True)
def _walked(bias: float, walk: float, since: float, t: float, noise: float) -> tuple[float, float]:
    """The heading bias walked from time ``since`` to t, and the time it is of (not backwards, not to a non-finite
    t: then unchanged)."""
    if math.isfinite(t) and t > since:
        return bias + walk * math.sqrt(t - since) * noise, t
    return bias, since


@nb.njit(cache=True, nogil=True)
def own_readings(x: np.ndarray, t: float, bias: float, since: float, dvl_noise: np.ndarray,
                  ahrs_noise: np.ndarray, depth_noise: np.ndarray, params: np.ndarray, dvl: np.ndarray,
                  ahrs: np.ndarray) -> tuple[float, float, float]:
    """The DVL, the AHRS and the depth sensor at one tick in one compiled call (what :meth:`Dvl.measure`,
    :meth:`Ahrs.measure` and :meth:`DepthSensor.measure` give). ``params`` = [DVL 1 + s, DVL sigma, bias walk,
    roll and pitch sigma, heading sigma, rate sigma, depth sigma]. Returns the depth, the bias and its time."""
    _dvl_into(x, dvl_noise, params[0], params[1], dvl)
    bias, since = _walked(bias, params[2], since, t, ahrs_noise[6])
    _ahrs_into(x, ahrs_noise, bias, params[3], params[4], params[5], ahrs)
    return x[2] + params[6] * depth_noise[0], bias, since


def _floats(values: Sequence[float]) -> list[float]:
    """Python floats (an array's by tolist, the scalar arithmetic's inputs)."""
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


def _state(x: Sequence[float]) -> np.ndarray:
    return x if type(x) is np.ndarray and x.dtype == np.float64 and x.ndim == 1 else np.asarray(x, dtype=float)


class Dvl:
    """Body velocity over ground; ``scale`` is this run's true scale error."""

    def __init__(self, config: DvlConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.scale = config.scale_error * float(rng.standard_normal())
        self.noise = Normals(rng, 3)

    def measure(self, x: Sequence[float]) -> np.ndarray:
        """[u, v, w] measured (non-finite where the state is)."""
        out = np.empty(3)
        _dvl_into(_state(x), self.noise.next_row(), 1.0 + self.scale, self.config.velocity_sigma, out)
        return out


class Ahrs:
    """Attitude and rates; ``bias`` is the heading's true bias now (rad)."""

    def __init__(self, config: AhrsConfig, rng: np.random.Generator, t0: float = 0.0) -> None:
        self.config = config
        self.bias = math.radians(config.heading_bias_initial_deg) * float(rng.standard_normal())
        self.walk = bias_walk_rad_per_sqrt_s(config)
        self.t = t0
        self.noise = Normals(rng, 7)
        self.s_rp, self.s_h = math.radians(config.roll_pitch_sigma_deg), math.radians(config.heading_sigma_deg)
        self.s_rate = math.radians(config.rate_sigma_deg_s)

    def measure(self, t: float, x: Sequence[float]) -> np.ndarray:
        """[roll, pitch, heading, p, q, r] measured at time t (heading in [-pi, pi) when finite); the bias walks from
        the last call's time to t (not backwards, not over a non-finite time)."""
        n = self.noise.next_row()
        self.bias, self.t = _walked(self.bias, self.walk, self.t, float(t), n[6])
        out = np.empty(6)
        _ahrs_into(_state(x), n, self.bias, self.s_rp, self.s_h, self.s_rate, out)
        return out


class DepthSensor:
    def __init__(self, config: DepthConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.noise = Normals(rng, 1)

    def measure(self, x: Sequence[float]) -> float:
        return float(x[2]) + self.config.sigma_m * float(self.noise.next_row()[0])


class AbsoluteFixSensor:
    def __init__(self, config: AbsoluteFixConfig, rng: np.random.Generator, t0: float = 0.0) -> None:
        self.config = config
        self.noise = Normals(rng, 2)
        self.schedule = _Periodic(config.period_s, t0)

    def measure(self, t: float, x: Sequence[float]) -> np.ndarray | None:
        """[north, east] when a fix is due at t, else None."""
        row = self.noise.next_row()  # drawn at every call, due or not
        if not self.schedule.due(t):
            return None
        (north, east), sigma, n = _floats(x[0:2]), self.config.sigma_m, row.tolist()
        return np.array((north + sigma * n[0], east + sigma * n[1]))


@dataclass(slots=True)  # a value, never changed once made; not frozen, which costs microseconds a tick
class RelativeFix:
    """One fix of the leader: range (m), bearing and elevation (rad) in the follower's body frame, with the 1-sigma
    the sensor claims for each (the range's from its own measured range)."""

    range: float
    bearing: float
    elevation: float
    range_std: float
    bearing_std: float
    elevation_std: float

    def is_finite(self) -> bool:
        return _all_finite((self.range, self.bearing, self.elevation, self.range_std, self.bearing_std,
                            self.elevation_std)) and self.range > 0.0


class RelativeFixSensor:
    """The leader seen from the follower; counts the fixes due that were lost (``dropouts``) and those out of the
    range band (``out_of_range``)."""

    def __init__(self, config: RelativeFixConfig, rng: np.random.Generator, t0: float = 0.0) -> None:
        self.config = config
        self.noise = Normals(rng, 4)  # bearing, elevation, range, and the dropout's draw
        self.schedule = _Periodic(config.period_s, t0)
        # a dropout is a fourth normal draw below this quantile: one draw call per fix
        self.dropout_below = NormalDist().inv_cdf(config.dropout) if config.dropout > 0.0 else -math.inf
        self.sb, self.se = math.radians(config.bearing_sigma_deg), math.radians(config.elevation_sigma_deg)
        self.dropouts = 0
        self.out_of_range = 0

    def measure(self, t: float, x: Sequence[float], leader: Sequence[float] | None) -> RelativeFix | None:
        """The fix at t, or None: not due, no leader, a non-finite input, out of the range band, or a dropout."""
        row = self.noise.next_row()  # drawn at every call, due or not
        if not self.schedule.due(t) or leader is None or len(leader) < 3:
            return None
        n, x, leader = row.tolist(), _floats(x), _floats(leader)
        c = self.config
        if not _all_finite((x[0], x[1], x[2], x[3], x[4], x[5], leader[0], leader[1], leader[2])):
            return None
        bearing, elevation, distance = body_polar(x, leader)
        if distance * math.cos(elevation) < c.min_range_m or distance > c.max_range_m:  # horizontal: too near
            self.out_of_range += 1
            return None
        if n[3] < self.dropout_below:
            self.dropouts += 1
            return None
        sr = c.range_sigma_m + c.range_sigma_fraction * distance
        measured = max(distance + sr * n[2], 1e-3)
        return RelativeFix(measured, wrap_angle(bearing + self.sb * n[0]), elevation + self.se * n[1],
                           c.range_sigma_m + c.range_sigma_fraction * measured, self.sb, self.se)


@dataclass(slots=True)  # a value, never changed once made; not frozen, which costs microseconds a tick
class Readings:
    """Everything the instruments give at one tick (any value may be non-finite: the filter refuses those)."""

    t: float
    dvl: np.ndarray  # [u, v, w], m/s
    ahrs: np.ndarray  # [roll, pitch, heading, p, q, r], rad and rad/s
    depth: float  # m
    absolute: np.ndarray | None = None  # [north, east], m, when a fix came
    relative: RelativeFix | None = None  # when a fix of the leader came


class SensorSuite:
    """The sensors a navigation table names, each on its own stream of the seed."""

    def __init__(self, config: NavigationConfig, t0: float = 0.0) -> None:
        self.config = config
        rng = generators(config.seed)
        self.dvl = Dvl(config.dvl, rng["dvl"])
        self.ahrs = Ahrs(config.ahrs, rng["ahrs"], t0)
        self.depth = DepthSensor(config.depth, rng["depth"])
        self.absolute = None if config.absolute_fix is None else AbsoluteFixSensor(config.absolute_fix,
                                                                                   rng["absolute_fix"], t0)
        self.relative = None if config.relative_fix is None else RelativeFixSensor(config.relative_fix,
                                                                                   rng["relative_fix"], t0)
        self.start_rng = rng["start"]  # the navigator's start error
        ahrs = self.ahrs
        self._params = np.array([1.0 + self.dvl.scale, config.dvl.velocity_sigma, ahrs.walk, ahrs.s_rp, ahrs.s_h,
                                 ahrs.s_rate, config.depth.sigma_m])  # for own_readings

    def measure(self, t: float, x: np.ndarray, leader: np.ndarray | None = None) -> Readings:
        """The readings at time t of the true state x (12 or more numbers: eta, nu, ...) and, for the relative
        fix, the leader's true position (NED, 3 numbers; None: no leader in the water)."""
        if len(x) < 12:
            raise ValueError(f"a state of at least 12 numbers (eta, nu), got {len(x)}")
        x, t = _state(x), float(t)
        absolute, relative = self.fixes(t, x, leader)
        dvl, ahrs = np.empty(3), np.empty(6)
        a = self.ahrs
        depth, a.bias, a.t = own_readings(x, t, a.bias, a.t, *self.own_draws(), dvl, ahrs)
        return Readings(t, dvl, ahrs, depth, absolute, relative)

    def fixes(self, t: float, x: np.ndarray, leader: np.ndarray | None) -> tuple[np.ndarray | None,
                                                                                 RelativeFix | None]:
        """The absolute and the relative fix at time t (a float) of the true state x (a float64 array), each
        None when none came."""
        absolute = None if self.absolute is None else self.absolute.measure(t, x)
        return absolute, None if self.relative is None else self.relative.measure(t, x, leader)

    def own_draws(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """This tick's noise of the DVL, the AHRS and the depth sensor, and their parameters: what
        :func:`own_readings` takes after the bias and its time (drawn once a tick, by :meth:`measure` or by a caller
        of :func:`own_readings`)."""
        return self.dvl.noise.next_row(), self.ahrs.noise.next_row(), self.depth.noise.next_row(), self._params


__all__ = ["STREAMS", "AbsoluteFixSensor", "Ahrs", "DepthSensor", "Dvl", "Readings", "RelativeFix",
           "RelativeFixSensor", "SensorSuite", "body_polar", "generators", "own_readings"]
