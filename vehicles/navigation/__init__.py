"""A follower's navigation: DVL, AHRS, depth sensor, optional absolute and relative fixes, and the extended Kalman
filter that fuses them into the state estimate (docs/navigation.md). Pure numerics, no I/O."""

from vehicles.navigation.config import (AbsoluteFixConfig, AhrsConfig, DepthConfig, DvlConfig, FilterConfig,
                                        NavigationConfig, RelativeFixConfig)
from vehicles.navigation.navigator import NavCounts, NavEstimate, Navigator
from vehicles.navigation.sensors import Readings, RelativeFix, SensorSuite

__all__ = ["AbsoluteFixConfig", "AhrsConfig", "DepthConfig", "DvlConfig", "FilterConfig", "NavCounts", "NavEstimate",
           "NavigationConfig", "Navigator", "Readings", "RelativeFix", "RelativeFixConfig", "SensorSuite"]
