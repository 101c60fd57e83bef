"""The test vehicle's own telemetry, in process (the end-to-end tests run it as its own OS process)."""

import math

from bridge.link import mavlink
from bridge import testvehicle
from tests.bridge.conftest import free_udp_port


def test_attitude_reports_yaw_within_a_turn_however_many_turns_the_vehicle_made():
    """ArduSub's ATTITUDE yaw is within [-pi, pi]: a vehicle that had turned past 2 pi (a follower circling after a
    telemetry cut) sent its unwrapped yaw, which the bridge refuses, and stayed 'telemetry stale' for good."""
    cases = ((7.0, 7.0 - 2 * math.pi), (-9.5, -9.5 + 4 * math.pi), (1.0, 1.0), (3 * math.pi / 2, -math.pi / 2))
    for yaw, expected in cases:
        config = testvehicle.VehicleConfig(link=f"udpout:127.0.0.1:{free_udp_port()}", start=(0.0, 0.0, 2.0, yaw))
        vehicle = testvehicle.TestVehicle(config)
        try:
            message = vehicle.encode(mavlink.MAVLINK_MSG_ID_ATTITUDE)
        finally:
            vehicle.link.close()
        assert -math.pi <= message.yaw <= math.pi and math.isclose(message.yaw, expected, abs_tol=1e-6), yaw
