"""A bridged vehicle's positions in the fleet's frame: its EKF origin away from the fleet's origin, a new origin
and a reboot, from real pymavlink messages through the telemetry (bridge/telemetry.py, bridge/fleetframe.py)."""

import math

import pytest

from bridge import convert
from bridge.link import mavlink
from bridge.telemetry import InvalidMessage, Telemetry

MAV = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
FLEET = (56.0, 10.0)  # the scenario's [frame] origin, degrees
FLEET_E7 = (560_000_000, 100_000_000)
HOME = convert.geodetic_from_ned(84.85, 84.85, *FLEET_E7)  # the vehicle's EKF origin: 120 m north-east


def origin(lat_e7, lon_e7, alt_mm=0):
    return MAV.gps_global_origin_encode(lat_e7, lon_e7, alt_mm)


def local(north, east, boot_ms):
    return MAV.local_position_ned_encode(boot_ms, north, east, 2.0, 0.5, 0.0, 0.0)


def attitude(boot_ms):
    return MAV.attitude_encode(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def ekf_status():
    return MAV.ekf_status_report_encode(1 | 2 | 4 | 8 | 16 | 32, 0.1, 0.1, 0.1, 0.1, 0.0)


def fix(lat_e7, lon_e7, boot_ms):
    return MAV.global_position_int_encode(boot_ms, lat_e7, lon_e7, -2000, -2000, 50, 0, 0, 0)


def position(tel, now):
    r = tel.reading("position", now)
    return r.source, r.value


def test_local_positions_are_placed_by_the_ekf_origins_offset_from_the_fleets_origin():
    tel = Telemetry(stale_after=1.0, origin=FLEET)
    tel.ingest(local(10.0, -5.0, boot_ms=1000), now=0.0)
    assert tel.reading("position", 0.0) is None  # from an origin not yet heard: not placed
    tel.ingest(origin(*HOME), now=0.1)
    tel.ingest(local(10.0, -5.0, boot_ms=1100), now=0.1)
    source, (north, east) = position(tel, 0.1)
    assert source == "LOCAL_POSITION_NED"
    assert (north, east) == pytest.approx((94.85, 79.85), abs=0.01)  # the origin's 1e-7 degrees: 1.1 cm
    # the same point by GLOBAL_POSITION_INT agrees with it to the fix's rounding
    lat, lon = convert.geodetic_from_ned(10.0, -5.0, *HOME)
    tel.ingest(ekf_status(), now=0.2)
    tel.ingest(fix(lat, lon, boot_ms=1200), now=0.2)
    by_global = tel.reading("position", 3.0)  # both stale now: the newest, GLOBAL's
    assert by_global.source == "GLOBAL_POSITION_INT"
    assert math.dist(by_global.value, (north, east)) < 0.02
    assert tel.origin_changes == []  # the first origin is no change


def test_a_new_ekf_origin_is_detected_and_the_position_stays_continuous():
    tel = Telemetry(stale_after=1.0, origin=FLEET)
    tel.ingest(origin(*HOME), now=0.0)
    tel.ingest(local(10.0, -5.0, boot_ms=5000), now=0.0)
    before = position(tel, 0.0)[1]
    moved = convert.geodetic_from_ned(-30.0, 20.0, *HOME)  # the autopilot sets its origin 30 m S, 20 m E
    tel.ingest(origin(*moved, alt_mm=-500), now=0.1)
    tel.ingest(local(40.0, -25.0, boot_ms=5100), now=0.1)  # the same place, from the new origin
    after = position(tel, 0.1)[1]
    assert math.dist(before, after) < 0.02
    [change] = tel.origin_changes
    assert change.time == 0.1 and "moved -30.0 m north, 20.0 m east, -0.5 m up" in change.text


def test_after_a_reboot_local_positions_wait_for_the_new_origin_and_the_fix_places_the_vehicle():
    tel = Telemetry(stale_after=1.0, origin=FLEET)
    tel.ingest(origin(*HOME), now=0.0)
    tel.ingest(ekf_status(), now=0.0)
    tel.ingest(attitude(boot_ms=600_000), now=0.0)
    tel.ingest(local(10.0, -5.0, boot_ms=600_000), now=0.0)
    tel.ingest(attitude(boot_ms=900), now=1.5)  # boot time back: a reboot
    [change] = tel.origin_changes
    assert "rebooted" in change.text and tel.frame.lost
    assert tel.not_fresh(("position",), 1.5)  # the last local position is no longer taken for fresh
    tel.ingest(local(0.0, 0.0, boot_ms=1000), now=1.6)  # from the new origin, not yet heard
    assert tel.not_fresh(("position",), 1.6)
    lat, lon = convert.geodetic_from_ned(10.0, -5.0, *HOME)
    tel.ingest(ekf_status(), now=1.7)
    tel.ingest(fix(lat, lon, boot_ms=1100), now=1.7)  # the fix places it meanwhile
    assert position(tel, 1.7)[0] == "GLOBAL_POSITION_INT"
    new_home = convert.geodetic_from_ned(10.0, -5.0, *HOME)  # its new origin: where it booted
    tel.ingest(origin(*new_home), now=2.0)
    tel.ingest(local(0.0, 0.0, boot_ms=1400), now=2.0)
    source, value = position(tel, 2.0)
    assert source == "LOCAL_POSITION_NED" and value == pytest.approx((94.85, 79.85), abs=0.02)
    assert not tel.frame.lost and len(tel.origin_changes) == 1  # the reboot, counted once


def test_without_a_fleet_origin_the_vehicles_first_ekf_origin_is_the_fleets():
    tel = Telemetry(stale_after=1.0)
    tel.ingest(local(10.0, -5.0, boot_ms=100), now=0.0)
    assert position(tel, 0.0)[1] == (10.0, -5.0)  # its local frame, whose origin will be the fleet's
    tel.ingest(origin(*HOME), now=0.1)
    tel.ingest(local(10.0, -5.0, boot_ms=200), now=0.1)
    assert position(tel, 0.1)[1] == pytest.approx((10.0, -5.0))
    tel.ingest(origin(*convert.geodetic_from_ned(-30.0, 0.0, *HOME)), now=0.2)
    tel.ingest(local(40.0, -5.0, boot_ms=300), now=0.2)
    assert position(tel, 0.2)[1] == pytest.approx((10.0, -5.0), abs=0.02)  # re-expressed in the first's frame


def test_a_vehicle_that_never_sent_its_origin_is_not_placed_after_a_reboot():
    tel = Telemetry(stale_after=1.0)
    tel.ingest(local(10.0, -5.0, boot_ms=600_000), now=0.0)
    tel.ingest(local(0.0, 0.0, boot_ms=1000), now=0.1)  # rebooted: nothing ties its new frame to the old one
    tel.ingest(origin(*HOME), now=0.2)
    tel.ingest(local(0.0, 0.0, boot_ms=1200), now=0.3)
    assert tel.frame.lost and tel.not_fresh(("position",), 0.3)  # stale: the watchdog holds neutral


@pytest.mark.parametrize("lat, lon", [(0, 0), (900_000_000, 0), (0, -1_800_000_001)])
def test_an_impossible_ekf_origin_is_refused(lat, lon):
    tel = Telemetry(stale_after=1.0, origin=FLEET)
    with pytest.raises(InvalidMessage, match="GPS_GLOBAL_ORIGIN"):
        tel.ingest(MAV.gps_global_origin_encode(lat, lon, 0), now=0.0)
    assert tel.frame.ekf_origin is None


@pytest.mark.parametrize("bad", [(math.nan, 10.0), (56.0, math.inf), (89.0, 0.0), (56.0,), "here"])
def test_a_bad_fleet_origin_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="origin"):
        Telemetry(stale_after=1.0, origin=bad)
