"""A bridged vehicle's positions in the fleet's frame, and its EKF origin's changes (pure: no I/O, no pymavlink).

The fleet's frame is a flat-earth north-east plane around one geodetic origin: the scenario's ``[frame] origin``,
or, in a scenario without one, the vehicle's first EKF origin heard (its own frame is then the fleet's). ArduPilot
gives a position two ways (docs/references.md):

- GLOBAL_POSITION_INT, latitude and longitude: put in the fleet's frame around the fleet's origin;
- LOCAL_POSITION_NED, north and east of its EKF origin (GPS_GLOBAL_ORIGIN, set once per boot from the first fix or
  SET_GPS_GLOBAL_ORIGIN): put in the fleet's frame as the EKF origin's offset from the fleet's origin plus the
  local position. Until the EKF origin is heard a local position cannot be placed (with a fleet origin), except in a
  scenario without one, where the EKF origin will be the fleet's.

An EKF origin change is detected two ways: a GPS_GLOBAL_ORIGIN other than the one in use (the autopilot set a new
origin), and a boot time that goes back (``time_boot_ms`` of any message, by more than ``REBOOT_STEP_MS``: the
autopilot rebooted, and its next origin is unknown until it sends it). After a new origin, local positions are
re-expressed with it and stay continuous in the fleet's frame; after a reboot none is placed until the new origin
comes (the caller's field then goes stale, unless GLOBAL_POSITION_INT places the vehicle).
"""

from __future__ import annotations

from dataclasses import dataclass

from bridge import convert
from bridge.options import check_origin

REBOOT_STEP_MS = 1000  # a boot time this much earlier than the last one of the same message is a reboot


@dataclass(frozen=True)
class EkfOrigin:
    """GPS_GLOBAL_ORIGIN: latitude and longitude in 1e-7 degrees, altitude in mm."""

    lat_e7: int
    lon_e7: int
    alt_mm: int


@dataclass(frozen=True)
class OriginChange:
    """One EKF origin change: when (the caller's clock), and what, in words."""

    time: float
    text: str


class FleetFrame:
    """Places one vehicle's positions in the fleet's frame and follows its EKF origin (the module docstring)."""

    def __init__(self, origin_deg: tuple[float, float] | None = None) -> None:
        self.given = origin_deg is not None  # the scenario's [frame] origin, else the first EKF origin heard
        self.origin: tuple[float, float] | None = None  # the fleet's origin, 1e-7 degrees
        if origin_deg is not None:
            check_origin(origin_deg)  # a NaN, a pole, not two numbers: ValueError naming the origin
            self.origin = (float(origin_deg[0]) * 1e7, float(origin_deg[1]) * 1e7)
        self.ekf_origin: EkfOrigin | None = None  # the one local positions are from now; None: not known
        self.changes: list[OriginChange] = []
        self._lost = False  # rebooted: local positions are from an origin not yet heard
        self._boot_ms: dict[str, int] = {}

    # --- what the vehicle says ---------------------------------------------------------------------------------
    def set_ekf_origin(self, lat_e7: int, lon_e7: int, alt_mm: int, now: float) -> OriginChange | None:
        """A GPS_GLOBAL_ORIGIN: the change it is, if any (the first one heard, or the first after a reboot, is
        none: a reboot was counted when it was seen)."""
        new = EkfOrigin(int(lat_e7), int(lon_e7), int(alt_mm))
        if self.origin is None:
            if self._lost:  # the fleet's frame was the vehicle's first boot's origin, never heard: nothing ties
                return None  # this one to it, and its local positions stay unplaced
            self.origin = (float(new.lat_e7), float(new.lon_e7))  # no [frame] origin: the vehicle's first
        old, self.ekf_origin = self.ekf_origin, new
        if self._lost:
            self._lost = False
            return None
        if old is None or old == new:
            return None
        north, east = convert.ned_from_geodetic(new.lat_e7, new.lon_e7, old.lat_e7, old.lon_e7)
        change = OriginChange(now, f"the vehicle's EKF origin moved {north:.1f} m north, {east:.1f} m east, "
                                   f"{(new.alt_mm - old.alt_mm) / 1000.0:.1f} m up: local positions re-expressed")
        self.changes.append(change)
        return change

    def boot_time(self, message: str, time_boot_ms: int, now: float) -> OriginChange | None:
        """A message's ``time_boot_ms``: a reboot, if it went back by more than REBOOT_STEP_MS."""
        last = self._boot_ms.get(message)
        self._boot_ms[message] = int(time_boot_ms)
        if last is None or time_boot_ms >= last - REBOOT_STEP_MS:
            return None
        self._boot_ms = {message: int(time_boot_ms)}  # every message's count starts again
        self.ekf_origin = None
        self._lost = True
        change = OriginChange(now, f"the vehicle rebooted ({message} boot time {last / 1000.0:.1f} s, now "
                                   f"{time_boot_ms / 1000.0:.1f} s): its EKF origin is unknown until it sends it")
        self.changes.append(change)
        return change

    # --- positions -----------------------------------------------------------------------------------------------
    @property
    def lost(self) -> bool:
        """Whether local positions cannot be placed now: the vehicle rebooted and its new origin is not heard."""
        return self._lost

    def from_local(self, north: float, east: float) -> tuple[float, float] | None:
        """A LOCAL_POSITION_NED north, east in the fleet's frame; None if it cannot be placed (origin unknown)."""
        if self._lost:
            return None
        if self.ekf_origin is None or self.origin is None:
            # no [frame] origin and none heard: the EKF origin will be the fleet's; with one, unknown
            return None if self.given else (north, east)
        off_north, off_east = convert.ned_from_geodetic(self.ekf_origin.lat_e7, self.ekf_origin.lon_e7, *self.origin)
        return off_north + north, off_east + east

    def from_global(self, lat_e7: int, lon_e7: int) -> tuple[float, float] | None:
        """A GLOBAL_POSITION_INT fix in the fleet's frame; None while the fleet's origin is not known."""
        if self.origin is None:
            return None
        return convert.ned_from_geodetic(lat_e7, lon_e7, *self.origin)
