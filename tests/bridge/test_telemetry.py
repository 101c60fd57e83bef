"""Telemetry fields: sources, priority, staleness, invalid values, the state vector."""

import math

import numpy as np
import pytest

from bridge import convert
from bridge.link import mavlink
from bridge.telemetry import InvalidMessage, Telemetry

MAV = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
ORIGIN_DEG = (56.0, 10.0)  # the fleet's frame, [frame] origin
ORIGIN = (560_000_000, 100_000_000)  # the same in 1e-7 degrees


def attitude(roll=0.0, pitch=0.0, yaw=0.0, p=0.0, q=0.0, r=0.0):
    return MAV.attitude_encode(0, roll, pitch, yaw, p, q, r)


def local(x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, boot_ms=0):
    return MAV.local_position_ned_encode(boot_ms, x, y, z, vx, vy, vz)


def global_fix(north=0.0, east=0.0, depth=0.0, v=(0.0, 0.0, 0.0), fix=True):
    lat, lon = convert.geodetic_from_ned(north, east, *ORIGIN) if fix else (0, 0)
    alt = round(-depth * 1000)
    return MAV.global_position_int_encode(0, lat, lon, alt, alt, *(round(100 * c) for c in v), 0)


def test_state_from_attitude_and_local_position():
    tel = Telemetry(stale_after=1.0)
    tel.ingest(attitude(0.1, -0.05, 1.5, 0.01, 0.02, 0.03), now=0.0)
    tel.ingest(local(3.0, -4.0, 2.5, 0.0, 1.0, 0.2), now=0.0)
    eta, nu = tel.eta_nu(0.1)
    np.testing.assert_allclose(eta, [3.0, -4.0, 2.5, 0.1, -0.05, 1.5])
    np.testing.assert_allclose(nu[0:3], convert.body_from_ned([0.0, 1.0, 0.2], 0.1, -0.05, 1.5))
    np.testing.assert_allclose(nu[3:6], [0.01, 0.02, 0.03])
    fields = tel.describe(0.5)
    assert fields["position"] == {"source": "LOCAL_POSITION_NED", "age": 0.5}
    assert fields["attitude"]["source"] == "ATTITUDE"


def test_fresh_higher_priority_source_wins_and_stale_falls_back():
    tel = Telemetry(stale_after=1.0)
    tel.ingest(MAV.vfr_hud_encode(0, 0, 0, 0, -1.0, 0), now=0.0)
    tel.ingest(local(z=1.2), now=0.0)
    assert tel.reading("depth", 0.5).source == "LOCAL_POSITION_NED"
    tel.ingest(MAV.vfr_hud_encode(0, 0, 0, 0, -1.3, 0), now=1.5)
    r = tel.reading("depth", 1.6)
    assert (r.source, r.value) == ("VFR_HUD", (1.3,))  # LOCAL is stale now
    assert tel.not_fresh(("depth", "position"), 1.6) == ["position (1.6 s old)"]
    assert tel.not_fresh(("velocity",), 5.0) == ["velocity (5.0 s old)"]
    assert Telemetry(1.0).not_fresh(("attitude",), 0.0) == ["attitude (never)"]


def test_internal_barometer_is_ignored_once_the_external_depth_sensor_reported():
    tel = Telemetry(stale_after=1.0, surface_pressure=1013.25, water_density=1000.0)
    tel.ingest(MAV.scaled_pressure_encode(0, 1013.25 + 100.0, 0, 2000), now=0.0)
    assert tel.reading("depth", 0.0).source == "SCALED_PRESSURE"
    tel.ingest(MAV.scaled_pressure2_encode(0, 1013.25 + 300.0, 0, 1500), now=0.1)
    tel.ingest(MAV.scaled_pressure_encode(0, 1013.25 + 5.0, 0, 2000), now=3.0)  # enclosure, not depth
    r = tel.reading("depth", 3.0)
    assert r.source == "SCALED_PRESSURE2" and r.value[0] == pytest.approx(3.059, abs=1e-3)


def ekf_status(position=True):
    flags = 1 | 2 | 4 | ((8 | 16 | 32) if position else 0)  # attitude, velocity; horizontal position, vertical
    return MAV.ekf_status_report_encode(flags, 0.1, 0.1, 0.1, 0.1, 0.0)


def test_global_position_only_with_a_fix_and_in_the_fleets_frame():
    tel = Telemetry(stale_after=1.0, origin=ORIGIN_DEG)
    tel.ingest(ekf_status(), now=0.0)
    tel.ingest(global_fix(depth=2.0, fix=False), now=0.0)
    assert tel.reading("position", 0.0) is None and tel.reading("depth", 0.0).value == (2.0,)
    # LOCAL without its EKF origin cannot be placed: GLOBAL places the vehicle, around the fleet's origin
    tel.ingest(local(x=15.0, y=5.0, z=2.0), now=1.0)
    tel.ingest(ekf_status(), now=1.0)
    tel.ingest(global_fix(north=5.0, east=5.0, depth=2.0, v=(0.5, 0.0, 0.0)), now=1.0)
    r = tel.reading("position", 1.0)
    assert r.source == "GLOBAL_POSITION_INT" and r.value == pytest.approx((5.0, 5.0), abs=0.02)
    assert tel.reading("velocity", 1.0).value == pytest.approx((0.0, 0.0, 0.0))  # LOCAL's, first in priority


def test_a_frozen_global_position_is_not_taken_for_a_fresh_one_once_the_ekf_has_no_position():
    tel = Telemetry(stale_after=1.0, origin=ORIGIN_DEG)
    tel.ingest(global_fix(north=5.0, east=5.0), now=0.0)  # no EKF report yet: ArduPilot may send its origin
    assert tel.reading("position", 0.0) is None
    tel.ingest(ekf_status(), now=1.0)
    tel.ingest(global_fix(north=5.0, east=5.0), now=1.0)
    # the DVL loses bottom lock: the EKF says so, GLOBAL goes on with its last fix, frozen
    for now in (1.5, 2.0, 2.5, 3.0, 3.5):
        tel.ingest(ekf_status(position=False), now=now)
        tel.ingest(global_fix(north=5.0, east=5.0), now=now)
    assert tel.not_fresh(("position",), 3.5) == ["position (2.5 s old)"]  # stale: the watchdog fires
    tel.ingest(ekf_status(), now=4.0)  # position back
    tel.ingest(global_fix(north=7.0, east=5.0), now=4.0)
    assert tel.not_fresh(("position",), 4.0) == [] and tel.reading("position", 4.0).source == "GLOBAL_POSITION_INT"
    # and an EKF report older than stale_after does not vouch for a fix
    tel.ingest(global_fix(north=8.0, east=5.0), now=5.5)
    assert tel.reading("position", 5.5).value == pytest.approx((7.0, 5.0), abs=0.02)


def test_invalid_values_are_refused_and_leave_the_old_reading():
    tel = Telemetry(stale_after=1.0)
    tel.ingest(attitude(yaw=0.5), now=0.0)
    for bad in (attitude(roll=math.nan), attitude(yaw=math.inf), attitude(pitch=50.0), attitude(r=1e6)):
        with pytest.raises(InvalidMessage):
            tel.ingest(bad, now=0.1)
    with pytest.raises(InvalidMessage):
        tel.ingest(local(x=math.nan), now=0.1)
    bad_fix = MAV.global_position_int_encode(0, 950_000_000, 0, 0, 0, 0, 0, 0, 0)
    with pytest.raises(InvalidMessage):
        tel.ingest(bad_fix, now=0.1)
    assert tel.reading("attitude", 0.2).value == (0.0, 0.0, 0.5)


def test_other_messages_are_not_telemetry():
    tel = Telemetry(stale_after=1.0)
    assert tel.ingest(MAV.heartbeat_encode(12, 3, 0, 19, 3), now=0.0) is False
    assert tel.ingest(MAV.sys_status_encode(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0), now=0.0) is False


def test_yaw_is_wrapped():
    tel = Telemetry(stale_after=1.0)
    tel.ingest(attitude(yaw=4.0), now=0.0)
    assert tel.reading("attitude", 0.0).value[2] == pytest.approx(4.0 - 2 * math.pi)
