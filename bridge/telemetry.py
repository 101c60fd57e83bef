"""Telemetry fields, where each came from and how old it is, and the runtime state built from them.

Pure: messages are read by their type name and attributes (a pymavlink message, or anything shaped like one), and
the caller passes the time. A field has one reading per source; the field's value is the freshest-by-priority:
the first source in its list whose reading is fresh (no older than ``stale_after``), else the newest reading of
any source (then the field is stale).

| field | sources, in priority order |
|---|---|
| attitude (roll, pitch, yaw) and rates (p, q, r) | ATTITUDE |
| position (north, east; fleet frame) | LOCAL_POSITION_NED (its EKF origin known), GLOBAL_POSITION_INT (a fix, below) |
| velocity (NED, over ground) | LOCAL_POSITION_NED, GLOBAL_POSITION_INT (with a fix) |
| depth | LOCAL_POSITION_NED.z, GLOBAL_POSITION_INT.relative_alt, VFR_HUD.alt, SCALED_PRESSURE2, SCALED_PRESSURE |

SCALED_PRESSURE is used for depth only on a link that never sent SCALED_PRESSURE2: on a real BlueROV2 the first
is the barometer inside the electronics enclosure and the second the external depth sensor (Bar30).
Positions are in the fleet's frame (``bridge.fleetframe``): GLOBAL_POSITION_INT around the fleet's origin,
LOCAL_POSITION_NED from the vehicle's EKF origin (GPS_GLOBAL_ORIGIN), whose changes (a new origin, a reboot seen in
the boot times) are followed there and listed in ``frame.changes``.
A GLOBAL_POSITION_INT fix counts only while a fresh EKF_STATUS_REPORT says the EKF has a horizontal position (and
lat, lon are not both 0): ArduPilot sends GLOBAL_POSITION_INT whether or not it has a position, its last one
frozen once the EKF has lost it (a DVL without bottom lock, a GPS under water), while LOCAL_POSITION_NED stops.
Without the report's word, a frozen position would pass for a fresh one and no watchdog would fire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bridge import convert
from bridge.fleetframe import FleetFrame, OriginChange
from vehicles.frames import wrap_angle

SOURCES = {
    "attitude": ("ATTITUDE",),
    "rates": ("ATTITUDE",),
    "position": ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
    "velocity": ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
    "depth": ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "VFR_HUD", "SCALED_PRESSURE2", "SCALED_PRESSURE"),
}
MAX_DISTANCE = 1.0e6  # m: a local coordinate beyond this is not a vehicle's
EKF_HORIZONTAL_POSITION = 8 | 16  # EKF_STATUS_REPORT.flags: EKF_POS_HORIZ_REL | EKF_POS_HORIZ_ABS


class InvalidMessage(ValueError):
    """A telemetry message whose values cannot be a vehicle's (non-finite, out of range)."""


@dataclass(frozen=True)
class Reading:
    value: tuple[float, ...]
    source: str
    time: float


def _finite(msg: Any, *names: str, limit: float = math.inf) -> tuple[float, ...]:
    values = tuple(float(getattr(msg, n)) for n in names)
    if not all(math.isfinite(v) and abs(v) <= limit for v in values):
        raise InvalidMessage(f"{msg.get_type()}: {dict(zip(names, values))} is not a vehicle's")
    return values


class Telemetry:
    """The latest readings of a vehicle's telemetry (see the module docstring)."""

    def __init__(self, stale_after: float, surface_pressure: float = 1013.25, water_density: float = 1000.0,
                 origin: tuple[float, float] | None = None) -> None:
        if not stale_after > 0:
            raise ValueError("telemetry: stale_after must be > 0")
        self.stale_after = stale_after
        self.surface_pressure = surface_pressure
        self.water_density = water_density
        self.frame = FleetFrame(origin)  # origin: the fleet's [latitude, longitude] in degrees (None: the EKF's)
        self._readings: dict[str, dict[str, Reading]] = {name: {} for name in SOURCES}
        self._pressure2_seen = False
        self._ekf_position_at: float | None = None  # when an EKF_STATUS_REPORT last said it has a horizontal position

    # --- ingestion --------------------------------------------------------------------------------------------
    def ingest(self, msg: Any, now: float) -> bool:
        """Take one message; False if it is not telemetry this class reads, InvalidMessage if its values are bad."""
        handler = self._HANDLERS.get(msg.get_type())
        if handler is None:
            return False
        handler(self, msg, now)
        return True

    def _put(self, name: str, source: str, value: tuple[float, ...], now: float) -> None:
        self._readings[name][source] = Reading(value, source, now)

    def _attitude(self, msg: Any, now: float) -> None:
        roll, pitch, yaw = _finite(msg, "roll", "pitch", "yaw", limit=2.0 * math.pi)
        rates = _finite(msg, "rollspeed", "pitchspeed", "yawspeed", limit=100.0)
        self._boot_time(msg, now)
        self._put("attitude", "ATTITUDE", (roll, pitch, wrap_angle(yaw)), now)
        self._put("rates", "ATTITUDE", rates, now)

    def _boot_time(self, msg: Any, now: float) -> None:
        if self.frame.boot_time(msg.get_type(), int(msg.time_boot_ms), now) is not None:
            self._unplace_local(now)

    def _unplace_local(self, now: float) -> None:
        """The vehicle's local frame moved under its last local position: let another source take over at once."""
        r = self._readings["position"].get("LOCAL_POSITION_NED")
        if r is not None:
            self._readings["position"]["LOCAL_POSITION_NED"] = Reading(r.value, r.source,
                                                                       min(r.time, now - self.stale_after - 1e-6))

    def _local_position_ned(self, msg: Any, now: float) -> None:
        x, y, z = _finite(msg, "x", "y", "z", limit=MAX_DISTANCE)
        velocity = _finite(msg, "vx", "vy", "vz", limit=100.0)
        self._boot_time(msg, now)
        placed = self.frame.from_local(x, y)
        if placed is not None:
            self._put("position", "LOCAL_POSITION_NED", placed, now)
        self._put("velocity", "LOCAL_POSITION_NED", velocity, now)
        self._put("depth", "LOCAL_POSITION_NED", (z,), now)

    def _global_position_int(self, msg: Any, now: float) -> None:
        lat, lon = int(msg.lat), int(msg.lon)
        if abs(lat) > 900_000_000 or abs(lon) > 1_800_000_000:
            raise InvalidMessage(f"GLOBAL_POSITION_INT: lat {lat}, lon {lon} out of range")
        (relative_alt,) = _finite(msg, "relative_alt", limit=MAX_DISTANCE * 1000.0)
        self._boot_time(msg, now)
        self._put("depth", "GLOBAL_POSITION_INT", (convert.depth_from_relative_alt(int(relative_alt)),), now)
        if (lat == 0 and lon == 0) or not self.ekf_has_position(now):
            return  # no horizontal fix (or the last one, frozen: the module docstring)
        vx, vy, vz = _finite(msg, "vx", "vy", "vz", limit=10_000.0)
        placed = self.frame.from_global(lat, lon)
        if placed is not None:
            self._put("position", "GLOBAL_POSITION_INT", placed, now)
        self._put("velocity", "GLOBAL_POSITION_INT", (vx / 100.0, vy / 100.0, vz / 100.0), now)

    def _gps_global_origin(self, msg: Any, now: float) -> None:
        lat, lon, alt = int(msg.latitude), int(msg.longitude), int(msg.altitude)
        if abs(lat) > 850_000_000 or abs(lon) > 1_800_000_000 or (lat == 0 and lon == 0):
            raise InvalidMessage(f"GPS_GLOBAL_ORIGIN: lat {lat}, lon {lon} is not an origin")
        self.frame.set_ekf_origin(lat, lon, alt, now)  # the local positions from now on are from this one

    @property
    def origin_changes(self) -> list[OriginChange]:
        """The EKF origin changes seen (a new origin, a reboot), oldest first."""
        return self.frame.changes

    def _ekf_status_report(self, msg: Any, now: float) -> None:
        has_position = bool(int(msg.flags) & EKF_HORIZONTAL_POSITION)
        self._ekf_position_at = now if has_position else None

    def ekf_has_position(self, now: float) -> bool:
        """Whether the newest EKF_STATUS_REPORT, no older than ``stale_after``, says the EKF has a horizontal
        position."""
        return self._ekf_position_at is not None and now - self._ekf_position_at <= self.stale_after

    def _vfr_hud(self, msg: Any, now: float) -> None:
        (alt,) = _finite(msg, "alt", limit=MAX_DISTANCE)
        self._put("depth", "VFR_HUD", (convert.depth_from_vfr_alt(alt),), now)

    def _pressure(self, msg: Any, now: float, source: str) -> None:
        (press,) = _finite(msg, "press_abs", limit=1.0e6)
        depth = convert.depth_from_pressure(press, self.surface_pressure, self.water_density)
        self._put("depth", source, (depth,), now)

    def _scaled_pressure2(self, msg: Any, now: float) -> None:
        self._pressure2_seen = True
        self._readings["depth"].pop("SCALED_PRESSURE", None)
        self._pressure(msg, now, "SCALED_PRESSURE2")

    def _scaled_pressure(self, msg: Any, now: float) -> None:
        if not self._pressure2_seen:
            self._pressure(msg, now, "SCALED_PRESSURE")

    _HANDLERS = {"ATTITUDE": _attitude, "LOCAL_POSITION_NED": _local_position_ned,
                 "GLOBAL_POSITION_INT": _global_position_int, "EKF_STATUS_REPORT": _ekf_status_report,
                 "GPS_GLOBAL_ORIGIN": _gps_global_origin,
                 "VFR_HUD": _vfr_hud,
                 "SCALED_PRESSURE2": _scaled_pressure2, "SCALED_PRESSURE": _scaled_pressure}

    # --- queries ----------------------------------------------------------------------------------------------
    def reading(self, name: str, now: float) -> Reading | None:
        """The field's value: the first fresh source in priority order, else the newest (stale) reading."""
        readings = self._readings[name]
        for source in SOURCES[name]:
            r = readings.get(source)
            if r is not None and now - r.time <= self.stale_after:
                return r
        return max(readings.values(), key=lambda r: r.time, default=None)

    def fresh(self, name: str, now: float) -> bool:
        r = self.reading(name, now)
        return r is not None and now - r.time <= self.stale_after

    def not_fresh(self, names: tuple[str, ...], now: float) -> list[str]:
        """Of ``names``, those without a fresh reading, each as 'name (never)' or 'name (2.3 s old)'."""
        out = []
        for name in names:
            r = self.reading(name, now)
            if r is None:
                out.append(f"{name} (never)")
            elif now - r.time > self.stale_after:
                out.append(f"{name} ({now - r.time:.1f} s old)")
        return out

    def describe(self, now: float) -> dict[str, dict[str, Any]]:
        """Per field: its source and age in seconds (None when never received)."""
        out = {}
        for name in SOURCES:
            r = self.reading(name, now)
            out[name] = {"source": None if r is None else r.source,
                         "age": None if r is None else round(now - r.time, 3)}
        return out

    def eta_nu(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """eta = [north, east, down, roll, pitch, yaw] and nu = [u, v, w, p, q, r] (zeros for missing fields)."""
        def value(name: str, size: int) -> tuple[float, ...]:
            r = self.reading(name, now)
            return (0.0,) * size if r is None else r.value

        attitude = value("attitude", 3)
        eta = np.array([*value("position", 2), *value("depth", 1), *attitude])
        nu = np.concatenate([convert.body_from_ned(np.array(value("velocity", 3)), *attitude),
                             np.array(value("rates", 3))])
        return eta, nu
