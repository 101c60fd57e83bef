"""The ``[vehicles.navigation]`` table: the noise of each sensor, the filter's own settings and the seed.

Every field is optional. The defaults are a small AUV's fit (a bottom-locked DVL, a MEMS-to-tactical-grade AHRS
whose heading has a slowly wandering bias, a pressure depth sensor) and no position fix at all, so a table with only
``[vehicles.navigation.relative_fix]`` is a follower that dead-reckons and ranges to its leader. Angles are in
degrees in the table (what a data sheet gives) and in radians everywhere in the code. docs/navigation.md describes
each parameter with the equations that use it.
"""

from __future__ import annotations

import math
from statistics import NormalDist
from typing import Annotated

import msgspec
from msgspec import Meta

from vehicles.control.estimator import StateNoise
from vehicles.schema import Config, Count

AngleStd = Annotated[float, Meta(ge=0.0, le=30.0)]  # deg: beyond 30 degrees 1-sigma an angle says nothing
PositiveAngleStd = Annotated[float, Meta(gt=0.0, le=30.0)]  # deg: a measurement the filter weighs (1 / sigma^2)
Fraction = Annotated[float, Meta(ge=0.0, le=0.1)]  # a scale error or a range-proportional noise: at most 10 %
Probability = Annotated[float, Meta(ge=0.0, lt=1.0)]
Period = Annotated[float, Meta(gt=0.0, le=86_400.0)]  # s: at most one a day
Distance = Annotated[float, Meta(gt=0.0, le=1e6)]  # m: a 1-sigma or a range
SECONDS_PER_HOUR = 3600.0


class DvlConfig(Config):
    """The Doppler velocity log, bottom-locked: body velocity over ground [u, v, w] at each tick."""

    velocity_sigma: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.02  # m/s, 1-sigma white noise on each axis
    scale_error: Fraction = 0.003  # 1-sigma of the constant scale-factor error, drawn once a run (0.003: 0.3 %)


class AhrsConfig(Config):
    """The attitude and heading reference: roll, pitch, heading and the body rates [p, q, r] at each tick.

    The heading carries a bias that wanders as a random walk: after a time T its change has the 1-sigma
    ``heading_bias_walk_deg_per_sqrt_hour * sqrt(T / 1 h)``. "About 1 degree in 10 minutes" (1-sigma) is
    1 / sqrt(1/6) = 2.45 deg/sqrt(h), the default; "at most about 1 degree in 10 minutes" read as a 2-sigma bound is
    half that. The bias at the start is drawn with the 1-sigma ``heading_bias_initial_deg``."""

    roll_pitch_sigma_deg: AngleStd = 0.1  # 1-sigma white noise of roll and of pitch
    heading_sigma_deg: AngleStd = 0.5  # 1-sigma white noise of the heading, on top of its bias
    heading_bias_initial_deg: AngleStd = 0.5  # 1-sigma of the heading bias at the start
    heading_bias_walk_deg_per_sqrt_hour: Annotated[float, Meta(ge=0.0, le=100.0)] = 2.45  # random-walk intensity
    rate_sigma_deg_s: AngleStd = 0.05  # deg/s, 1-sigma white noise of each body rate


class DepthConfig(Config):
    """The pressure depth sensor: down at each tick."""

    sigma_m: Distance = 0.05  # 1-sigma white noise


class AbsoluteFixConfig(Config):
    """A fix of north and east in the earth frame every ``period_s`` (a surfacing GNSS fix, or the ship's USBL
    tracking the vehicle and telling it by acoustic modem), the first one ``period_s`` after the start."""

    period_s: Period = 60.0
    sigma_m: Distance = 2.0  # 1-sigma white noise of north and of east


class RelativeFixConfig(Config):
    """Range, bearing and elevation from the follower to its leader in the follower's body frame every
    ``period_s`` (an inverted USBL or a ranging modem on the follower; the first ``period_s`` after the start).
    Bearing = atan2(y, x), positive to starboard; elevation = atan2(z, hypot(x, y)), positive when the leader is
    deeper (the camera's convention, vehicles/sensors.py). A fix is lost with probability ``dropout``, and always
    outside [min_range_m, max_range_m] (too near, the bearing of a vehicle above or beside the transducer means
    little; too far, the modem is out of range)."""

    period_s: Period = 2.0
    range_sigma_m: Distance = 0.1  # 1-sigma of the range: this constant ...
    range_sigma_fraction: Fraction = 0.005  # ... plus this fraction of the range
    bearing_sigma_deg: PositiveAngleStd = 1.0
    elevation_sigma_deg: PositiveAngleStd = 1.0
    dropout: Probability = 0.1
    min_range_m: Distance = 1.0
    max_range_m: Distance = 1000.0

    def check(self) -> None:
        if self.max_range_m <= self.min_range_m:
            raise ValueError(f"max_range_m: expected > min_range_m ({self.min_range_m:g}), got {self.max_range_m:g}")


class FilterConfig(Config):
    """The filter's own settings (the sensors' noise it takes from their tables)."""

    initial_position_sigma_m: Annotated[float, Meta(ge=0.0, le=1e4)] = 1.0  # 1-sigma of the start position on
    # each axis: the estimate starts at the given start state plus an error drawn with it
    position_walk_m_per_sqrt_s: Annotated[float, Meta(ge=0.0, le=10.0)] = 0.005  # a position random walk on top
    # of dead reckoning: what the filter allows the leader's believed position to wander by, unmodelled motion
    # The frame drift, with a relative fix only: a leader's believed position (its plan, from its own navigation)
    # that slides over the ground carries the follower's estimate along with it. A steady slide (a current the
    # leader's navigation does not know) is estimated by two more states, north and east, when these are > 0; they
    # cost accuracy when the leader's believed position does not slide (docs/navigation.md gives both figures).
    leader_drift_sigma_m_s: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.0  # 1-sigma at the start, each axis
    leader_drift_walk_m_s_per_sqrt_s: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.0  # its random walk
    gate_probability: Annotated[float, Meta(ge=0.5, le=0.999999)] = 0.999  # chi-square gate of every fix
    reacquire_after: Annotated[int, Meta(ge=0, le=10_000)] = 5  # this many gated fixes of one kind in a row: the
    # estimate, not the fix, is wrong; its covariance is widened along the disagreement and the fix used (0: never)


class NavigationConfig(Config):
    """A vehicle's navigation: the sensors it has and the filter that fuses them. Without this table the vehicle
    reads the plant's exact state."""

    dvl: DvlConfig = msgspec.field(default_factory=DvlConfig)
    ahrs: AhrsConfig = msgspec.field(default_factory=AhrsConfig)
    depth: DepthConfig = msgspec.field(default_factory=DepthConfig)
    absolute_fix: AbsoluteFixConfig | None = None
    relative_fix: RelativeFixConfig | None = None
    filter: FilterConfig = msgspec.field(default_factory=FilterConfig)
    seed: Count = 0  # of every sensor's noise and of the start error (give each vehicle its own)

    def check(self) -> None:
        f = self.filter
        if self.relative_fix is None and (f.leader_drift_sigma_m_s > 0.0 or f.leader_drift_walk_m_s_per_sqrt_s > 0.0):
            raise ValueError("filter: the leader_drift settings need a relative_fix table (the frame drift is that "
                             "of the leader's believed position)")


def chi2_quantile(probability: float, dof: int) -> float:
    """The ``probability`` point of the chi-square distribution with ``dof`` (1, 2 or 3) degrees of freedom: the
    gate of a fix with that many components. Closed forms of the CDF, inverted by bisection (no scipy at run time).
    """
    if dof not in (1, 2, 3) or not 0.0 < probability < 1.0:
        raise ValueError(f"chi2_quantile: dof 1 to 3 and 0 < probability < 1, got {dof}, {probability}")
    if dof == 1:
        return NormalDist().inv_cdf(0.5 + 0.5 * probability) ** 2
    if dof == 2:
        return -2.0 * math.log1p(-probability)

    def cdf3(x: float) -> float:
        return math.erf(math.sqrt(0.5 * x)) - math.sqrt(2.0 * x / math.pi) * math.exp(-0.5 * x)

    lo, hi = 0.0, 200.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf3(mid) < probability else (lo, mid)
    return 0.5 * (lo + hi)


def state_noise(config: NavigationConfig, period: float) -> StateNoise:
    """How much the estimate errs from one tick to the next, for the controller's disturbance estimator: the
    DVL's white noise carried over a period (position) and read twice (velocity), the rates' read twice, and the
    smoothed heading's (the reading's noise averaged by the rates over a period: the geometric mean of the two).
    On an S-shaped track with the target setting these give 0.028 m, 0.16 deg, 0.028 m/s and 0.07 deg/s against
    0.03 m, 0.10 deg, 0.028 m/s and 0.071 deg/s measured (the position's and heading's fixes add little)."""
    root2 = math.sqrt(2.0)
    dvl, ahrs = config.dvl.velocity_sigma, config.ahrs
    rate = math.radians(ahrs.rate_sigma_deg_s)
    heading = math.sqrt(math.radians(ahrs.heading_sigma_deg) * rate * period)
    return StateNoise(position_m=root2 * dvl * period, heading_rad=heading, velocity_mps=root2 * dvl,
                      yaw_rate_rps=root2 * rate)


def bias_walk_rad_per_sqrt_s(config: AhrsConfig) -> float:
    """The heading-bias random walk in rad/sqrt(s): its change over dt seconds has the 1-sigma this * sqrt(dt)."""
    return math.radians(config.heading_bias_walk_deg_per_sqrt_hour) / math.sqrt(SECONDS_PER_HOUR)


__all__ = ["AbsoluteFixConfig", "AhrsConfig", "DepthConfig", "DvlConfig", "FilterConfig", "NavigationConfig",
           "RelativeFixConfig", "bias_walk_rad_per_sqrt_s", "chi2_quantile", "state_noise"]
