"""Pure conversions between MAVLink's units and frames and the runtime's (no I/O, no pymavlink).

Runtime conventions (docs/conventions.md): eta = [north, east, down, roll, pitch, yaw] (m, rad, zyx Euler),
nu = [u, v, w, p, q, r] body-frame velocity over ground (x forward, y starboard, z down).

MAVLink units handled here: LOCAL_POSITION_NED in m and m/s (NED, z down); GLOBAL_POSITION_INT lat/lon in 1e-7
degrees, relative_alt in mm (negative under water), vx/vy/vz in cm/s (NED); VFR_HUD alt in m (negative under
water); SCALED_PRESSURE(2) press_abs in hPa; ATTITUDE in rad and rad/s (body rates).

Force -> stick mapping (``StickMap``, ``sticks_from_force``): the inverse of ArduSub's MANUAL chain
(``bridge.ardusub``), with the vehicle's thruster geometry and T200 limits. At pilot gain g and throttle gain k,
full stick on an axis gives g (throttle: g k) of the axis's full force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from bridge import ardusub
from bridge.ardusub import Axes, Sticks
from vehicles.frames import rzyx

EARTH_RADIUS = 6378137.0  # m, WGS-84 equatorial (flat-earth approximation around an origin)
G0 = 9.80665  # m/s^2, standard gravity (pressure to depth)


# --- telemetry ----------------------------------------------------------------------------------------------------
def body_from_ned(v_ned: np.ndarray, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """A NED vector in the body frame: R(roll, pitch, yaw)^T v (R = Rz Ry Rx, body to NED)."""
    return rzyx(roll, pitch, yaw).T @ np.asarray(v_ned, dtype=float)


def ned_from_body(v_body: np.ndarray, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Inverse of :func:`body_from_ned`."""
    return rzyx(roll, pitch, yaw) @ np.asarray(v_body, dtype=float)


def ned_from_geodetic(lat_e7: float, lon_e7: float, origin_lat_e7: float,
                      origin_lon_e7: float) -> tuple[float, float]:
    """North and east (m) of a point from an origin, both in 1e-7 degrees: flat earth on ArduPilot's sphere
    (``EARTH_RADIUS``, the longitude scaled by the origin's latitude), the conversion ArduPilot itself makes between
    its EKF origin, LOCAL_POSITION_NED and GLOBAL_POSITION_INT (docs/references.md)."""
    lat0 = math.radians(origin_lat_e7 * 1e-7)
    north = math.radians((lat_e7 - origin_lat_e7) * 1e-7) * EARTH_RADIUS
    east = math.radians((lon_e7 - origin_lon_e7) * 1e-7) * EARTH_RADIUS * math.cos(lat0)
    return north, east


def offset_geodetic(north: float, east: float, origin_lat_e7: float, origin_lon_e7: float) -> tuple[float, float]:
    """Inverse of :func:`ned_from_geodetic`, unrounded (1e-7 degrees as floats)."""
    lat0 = math.radians(origin_lat_e7 * 1e-7)
    lat = origin_lat_e7 + math.degrees(north / EARTH_RADIUS) * 1e7
    lon = origin_lon_e7 + math.degrees(east / (EARTH_RADIUS * math.cos(lat0))) * 1e7
    return lat, lon


def geodetic_from_ned(north: float, east: float, origin_lat_e7: float, origin_lon_e7: float) -> tuple[int, int]:
    """:func:`offset_geodetic` rounded to 1e-7 degrees, as GLOBAL_POSITION_INT carries it (the test vehicle's)."""
    lat, lon = offset_geodetic(north, east, origin_lat_e7, origin_lon_e7)
    return round(lat), round(lon)


def depth_from_relative_alt(relative_alt_mm: int) -> float:
    """GLOBAL_POSITION_INT.relative_alt (mm above the surface reference) -> depth (m, down positive)."""
    return -relative_alt_mm / 1000.0


def depth_from_vfr_alt(alt_m: float) -> float:
    """VFR_HUD.alt (m, negative under water) -> depth (m)."""
    return -float(alt_m)


def depth_from_pressure(press_abs_hpa: float, surface_hpa: float, water_density: float) -> float:
    """SCALED_PRESSURE(2).press_abs (hPa) -> depth (m) below the surface pressure, hydrostatic."""
    return (float(press_abs_hpa) - surface_hpa) * 100.0 / (water_density * G0)


def pressure_from_depth(depth: float, surface_hpa: float, water_density: float) -> float:
    """Inverse of :func:`depth_from_pressure` (the test vehicle's pressure sensors)."""
    return surface_hpa + depth * water_density * G0 / 100.0


# --- commands -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StickMap:
    """What the vehicle's MANUAL chain does, for inverting it: the horizontal thrusters' geometry, the T200 limits,
    the forces at axis value 1 (gain 1), and the gains the vehicle applies.

    surge, sway: N at forward / lateral = 1; yaw: N m at yaw = 1; heave_down: N (positive Z) at throttle = -1;
    heave_up: N (magnitude, negative Z) at throttle = +1. horizontal: rows X, Y, N of the thrust configuration
    matrix for T1..T4.
    """

    surge: float
    sway: float
    heave_down: float
    heave_up: float
    yaw: float
    horizontal: tuple[tuple[float, ...], ...]
    f_max: float
    f_min: float
    gain: float = 0.5
    throttle_gain: float = 1.0

    def __post_init__(self) -> None:
        if not all(v > 0 for v in (self.surge, self.sway, self.heave_down, self.heave_up, self.yaw)):
            raise ValueError("stick map: every full-axis force must be > 0")
        if not 0.0 < self.gain <= 1.0 or not self.throttle_gain > 0.0:
            raise ValueError(f"stick map: pilot gain must be in (0, 1] and throttle gain > 0, "
                             f"not {self.gain}, {self.throttle_gain}")

    @classmethod
    def for_vehicle(cls, tcm: np.ndarray, f_max: float, f_min: float, gain: float = 0.5,
                    throttle_gain: float = 1.0) -> "StickMap":
        """The map for a vehicle's thruster matrix and T200 limits, from ArduSub's chain one axis at a time."""
        def force(axes: Axes, index: int) -> float:
            return abs(float(ardusub.force_demand_from_axes(axes, tcm, f_max, f_min)[index]))

        horizontal = tuple(tuple(float(v) for v in np.asarray(tcm)[row, ardusub.HORIZONTAL_MOTORS])
                           for row in (0, 1, 5))
        return cls(surge=force(Axes(1, 0, 0, 0), 0), sway=force(Axes(0, 1, 0, 0), 1),
                   heave_down=force(Axes(0, 0, -1, 0), 2), heave_up=force(Axes(0, 0, 1, 0), 2),
                   yaw=force(Axes(0, 0, 0, 1), 3), horizontal=horizontal, f_max=f_max, f_min=f_min, gain=gain,
                   throttle_gain=throttle_gain)

    def with_gains(self, gain: float, throttle_gain: float | None = None) -> "StickMap":
        return replace(self, gain=gain, throttle_gain=self.throttle_gain if throttle_gain is None else throttle_gain)

    @property
    def throttle_reach(self) -> float:
        """The largest |throttle| axis the z stick can give: g k, at most 1."""
        return min(1.0, self.gain * self.throttle_gain)

    def reachable(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the force demand [X, Y, Z, N] that full sticks give at these gains, one axis at a time."""
        g, t = self.gain, self.throttle_reach
        upper = np.array([g * self.surge, g * self.sway, t * self.heave_down, g * self.yaw])
        lower = -np.array([g * self.surge, g * self.sway, t * self.heave_up, g * self.yaw])
        return lower, upper


# horizontal motors' factors for the axes (forward, lateral, yaw), AP_Motors6DOF
_HORIZONTAL_MIX = ardusub.HEAVY_FACTORS[ardusub.HORIZONTAL_MOTORS][:, [4, 5, 2]]


def axes_from_force(force: np.ndarray, stick_map: StickMap) -> Axes:
    """The ArduSub axes whose chain gives the force demand [X, Y, Z, N].

    Heave is one linear map per direction (the four vertical thrusters share the sign). The horizontal axes meet
    in each thruster with the T200's different forward and reverse thrust, so the chain is piecewise linear in
    (forward, lateral, yaw): start from the one-axis-at-a-time answer, then solve the linear piece the motor signs
    select (Newton's method on a piecewise-linear map; exact once the signs settle, a few steps at most).
    """
    x, y, z, n = (float(v) for v in force)
    throttle = -z / (stick_map.heave_down if z > 0 else stick_map.heave_up)
    h = np.array(stick_map.horizontal)
    target = np.array([x, y, n])
    axes = np.array([x / stick_map.surge, y / stick_map.sway, n / stick_map.yaw])
    best, best_residual = axes, np.inf
    for _ in range(6):
        commands = _HORIZONTAL_MIX @ axes
        slope = np.where(commands >= 0.0, stick_map.f_max, -stick_map.f_min)
        residual = target - h @ (slope * commands)
        size = float(np.max(np.abs(residual)))
        if size < best_residual:
            best, best_residual = axes, size
        if size < 1e-9:
            break
        axes = axes + np.linalg.solve(h @ (slope[:, None] * _HORIZONTAL_MIX), residual)
    return Axes(float(best[0]), float(best[1]), throttle, float(best[2]))


def sticks_from_force(force: np.ndarray, stick_map: StickMap) -> tuple[Sticks, bool]:
    """MANUAL_CONTROL sticks for a force demand [X, Y, Z, N], always within MANUAL_CONTROL's limits.

    Returns the sticks and whether the demand was cut: an axis beyond what full stick gives at the pilot gain, or
    horizontal axes whose mix would saturate a motor (scaled down together, as ArduSub itself would do).
    A non-finite demand gives neutral sticks and counts as cut.
    """
    force = np.asarray(force, dtype=float)
    if force.shape != (4,) or not np.all(np.isfinite(force)):
        return ardusub.NEUTRAL, True
    axes = axes_from_force(force, stick_map)
    g, t = stick_map.gain, stick_map.throttle_reach
    forward, lateral, yaw = (min(max(a, -g), g) for a in (axes.forward, axes.lateral, axes.yaw))
    throttle = min(max(axes.throttle, -t), t)
    cut = (forward, lateral, yaw, throttle) != (axes.forward, axes.lateral, axes.yaw, axes.throttle)
    mix = _HORIZONTAL_MIX @ np.array([forward, lateral, yaw])
    peak = float(np.max(np.abs(mix)))
    if peak > 1.0:
        forward, lateral, yaw = forward / peak, lateral / peak, yaw / peak
        cut = True
    scale = 1000.0 / g
    sticks = Sticks(
        x=_clamp_int(forward * scale, ardusub.STICK_MIN, ardusub.STICK_MAX),
        y=_clamp_int(lateral * scale, ardusub.STICK_MIN, ardusub.STICK_MAX),
        z=_clamp_int(ardusub.THROTTLE_NEUTRAL + throttle * 1000.0 / (2.0 * g * stick_map.throttle_gain),
                     ardusub.THROTTLE_MIN, ardusub.THROTTLE_MAX),
        r=_clamp_int(yaw * scale, ardusub.STICK_MIN, ardusub.STICK_MAX),
    )
    return sticks, cut


def _clamp_int(value: float, lower: int, upper: int) -> int:
    return int(min(max(round(value), lower), upper))
