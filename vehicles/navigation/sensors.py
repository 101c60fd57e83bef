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
or a non-finite input still draws), as :meth:`vehicles.sensors.Camera.observe` does. Two runs with the same seed
see the same readings, and adding or removing an absolute fix leaves the other sensors' noise as it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from vehicles.navigation.config import (AbsoluteFixConfig, AhrsConfig, DepthConfig, DvlConfig, NavigationConfig,
                                        RelativeFixConfig, bias_walk_rad_per_sqrt_s)
from vehicles.sensors import body_polar

STREAMS = ("dvl", "ahrs", "depth", "absolute_fix", "relative_fix", "start")  # the seed's children, in this order
EPS_T = 1e-9  # s: a fix due at t counts as due at a tick within this of t


def generators(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per stream of :data:`STREAMS`, from one seed."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(STREAMS, children)}


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class _Periodic:
    """Due at t0 + k * period, k = 1, 2, ...; a tick that passes several due times takes one fix."""

    def __init__(self, period: float, t0: float) -> None:
        self.period, self.t0, self.k = period, t0, 1

    def due(self, t: float) -> bool:
        if not math.isfinite(t) or t < self.t0 + self.k * self.period - EPS_T:
            return False
        self.k = int(math.floor((t - self.t0) / self.period + EPS_T)) + 1
        return True


class Dvl:
    """Body velocity over ground; ``scale`` is this run's true scale error."""

    def __init__(self, config: DvlConfig, rng: np.random.Generator) -> None:
        self.config, self.rng = config, rng
        self.scale = config.scale_error * float(rng.standard_normal())

    def measure(self, x: np.ndarray) -> np.ndarray:
        """[u, v, w] measured (non-finite where the state is)."""
        noise = self.rng.standard_normal(3)
        return (1.0 + self.scale) * np.asarray(x[6:9], dtype=float) + self.config.velocity_sigma * noise


class Ahrs:
    """Attitude and rates; ``bias`` is the heading's true bias now (rad)."""

    def __init__(self, config: AhrsConfig, rng: np.random.Generator, t0: float = 0.0) -> None:
        self.config, self.rng = config, rng
        self.bias = math.radians(config.heading_bias_initial_deg) * float(rng.standard_normal())
        self.walk = bias_walk_rad_per_sqrt_s(config)
        self.t = t0
        self.sigma = np.array([math.radians(config.roll_pitch_sigma_deg)] * 2 + [math.radians(config.heading_sigma_deg)]
                              + [math.radians(config.rate_sigma_deg_s)] * 3)

    def measure(self, t: float, x: np.ndarray) -> np.ndarray:
        """[roll, pitch, heading, p, q, r] measured at time t (heading in [-pi, pi)); the bias walks from the last
        call's time to t (not backwards, not over a non-finite time)."""
        noise = self.rng.standard_normal(7)
        if math.isfinite(t) and t > self.t:
            self.bias += self.walk * math.sqrt(t - self.t) * float(noise[6])
            self.t = t
        out = np.empty(6)
        out[0:3] = x[3:6]
        out[3:6] = x[9:12]
        out += self.sigma * noise[0:6]
        out[2] = _wrap(out[2] + self.bias) if math.isfinite(out[2]) else out[2]
        return out


class DepthSensor:
    def __init__(self, config: DepthConfig, rng: np.random.Generator) -> None:
        self.config, self.rng = config, rng

    def measure(self, x: np.ndarray) -> float:
        return float(x[2]) + self.config.sigma_m * float(self.rng.standard_normal())


class AbsoluteFixSensor:
    def __init__(self, config: AbsoluteFixConfig, rng: np.random.Generator, t0: float = 0.0) -> None:
        self.config, self.rng = config, rng
        self.schedule = _Periodic(config.period_s, t0)

    def measure(self, t: float, x: np.ndarray) -> np.ndarray | None:
        """[north, east] when a fix is due at t, else None."""
        noise = self.rng.standard_normal(2)
        if not self.schedule.due(t):
            return None
        return np.asarray(x[0:2], dtype=float) + self.config.sigma_m * noise


@dataclass(frozen=True, slots=True)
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
        return all(math.isfinite(v) for v in (self.range, self.bearing, self.elevation, self.range_std,
                                              self.bearing_std, self.elevation_std)) and self.range > 0.0


class RelativeFixSensor:
    """The leader seen from the follower; counts the fixes due that were lost (``dropouts``) and those out of the
    range band (``out_of_range``)."""

    def __init__(self, config: RelativeFixConfig, rng: np.random.Generator, t0: float = 0.0) -> None:
        self.config, self.rng = config, rng
        self.schedule = _Periodic(config.period_s, t0)
        # a dropout is a fourth normal draw below this quantile: one draw call per fix
        self.dropout_below = NormalDist().inv_cdf(config.dropout) if config.dropout > 0.0 else -math.inf
        self.sb, self.se = math.radians(config.bearing_sigma_deg), math.radians(config.elevation_sigma_deg)
        self.dropouts = 0
        self.out_of_range = 0

    def measure(self, t: float, x: np.ndarray, leader: np.ndarray | None) -> RelativeFix | None:
        """The fix at t, or None: not due, no leader, a non-finite input, out of the range band, or a dropout."""
        noise = self.rng.standard_normal(4)
        if not self.schedule.due(t) or leader is None:
            return None
        c = self.config
        leader = np.asarray(leader, dtype=float)
        if leader.shape[0] < 3 or not (np.all(np.isfinite(leader[0:3])) and np.all(np.isfinite(x[0:6]))):
            return None
        bearing, elevation, distance = body_polar(x[0:6], leader[0:3])
        if distance * math.cos(elevation) < c.min_range_m or distance > c.max_range_m:  # horizontal: too near
            self.out_of_range += 1
            return None
        if noise[3] < self.dropout_below:
            self.dropouts += 1
            return None
        sr = c.range_sigma_m + c.range_sigma_fraction * distance
        measured = max(distance + sr * float(noise[2]), 1e-3)
        return RelativeFix(measured, _wrap(bearing + self.sb * float(noise[0])),
                           elevation + self.se * float(noise[1]),
                           c.range_sigma_m + c.range_sigma_fraction * measured, self.sb, self.se)


@dataclass(frozen=True, slots=True)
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

    def measure(self, t: float, x: np.ndarray, leader: np.ndarray | None = None) -> Readings:
        """The readings at time t of the true state x (12 or more numbers: eta, nu, ...) and, for the relative
        fix, the leader's true position (NED, 3 numbers; None: no leader in the water)."""
        x = np.asarray(x, dtype=float)
        if x.ndim != 1 or x.shape[0] < 12:
            raise ValueError(f"a state of at least 12 numbers (eta, nu), got shape {x.shape}")
        absolute = None if self.absolute is None else self.absolute.measure(t, x)
        relative = None if self.relative is None else self.relative.measure(t, x, leader)
        return Readings(float(t), self.dvl.measure(x), self.ahrs.measure(t, x), self.depth.measure(x), absolute,
                        relative)


__all__ = ["STREAMS", "Ahrs", "AbsoluteFixSensor", "DepthSensor", "Dvl", "Readings", "RelativeFix",
           "RelativeFixSensor", "SensorSuite", "generators"]
