"""The test vehicle's own telemetry, in process (the end-to-end tests run it as its own OS process)."""

import math

import pytest

from bridge import ardusub, testvehicle
from bridge.link import mavlink
from fleet import resources
from tests.bridge.conftest import free_udp_port
from vehicles.schema import decode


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


def _flown(track, seconds, mode="ALT_HOLD", gcs_timeout=5.0):
    """The vehicle under its scripted pilot for `seconds` of its own time, stepped as its loop steps it (without
    waiting for the wall clock); its state every second."""
    from bridge.pilot import PilotTrack

    config = testvehicle.VehicleConfig(link=f"udpout:127.0.0.1:{free_udp_port()}", gcs_timeout=gcs_timeout,
                                       pilot=decode({"segments": track}, PilotTrack), pilot_mode=mode)
    vehicle = testvehicle.TestVehicle(config)
    states = []
    try:
        for i in range(round(seconds / config.step)):
            t = i * config.step
            vehicle.fly(t)
            vehicle.failsafes(t)
            vehicle.physics(config.step)
            if i % round(1.0 / config.step) == 0:
                states.append((t, vehicle.armed, ardusub.MODE_NAMES[vehicle.mode], vehicle.x.copy()))
    finally:
        vehicle.link.close()
    return states


def test_the_scripted_pilot_arms_chooses_its_mode_and_flies_its_track_by_itself():
    """Straight north at 0.5 m/s, a swing to 45 degrees at 3 deg/s, then down a metre: with no ground station
    but the pilot's own (its sticks are its heartbeat), nothing fails safe."""
    track = [{"t": 2.0, "heading_deg": 0.0, "speed": 0.5, "depth": 2.0},
             {"t": 20.0, "heading_deg": 45.0, "speed": 0.5, "depth": 2.0, "turn_rate_deg": 3.0},
             {"t": 45.0, "heading_deg": 45.0, "speed": 0.3, "depth": 3.0}]
    states = {round(t): (armed, mode, x) for t, armed, mode, x in _flown(track, 70.0)}
    assert states[1][0:2] == (False, "MANUAL")  # the pilot has not taken it yet
    assert all(states[t][0:2] == (True, "ALT_HOLD") for t in range(3, 70))
    for t in (15, 19):
        x = states[t][2]
        assert abs(x[6] - 0.5) < 0.01 and abs(x[5]) < math.radians(1.0) and abs(x[2] - 2.0) < 0.05
    rates = [states[t][2][11] for t in range(23, 33)]
    assert all(abs(r - math.radians(3.0)) < math.radians(0.3) for r in rates)  # a steady swing
    x = states[44][2]
    assert abs(math.degrees(x[5]) - 45.0) < 1.0 and abs(x[6] - 0.5) < 0.01
    x = states[69][2]
    assert abs(x[6] - 0.3) < 0.01 and abs(x[2] - 3.0) <= 0.25  # ALT_HOLD holds once within the pilot's band


def test_outside_alt_hold_the_pilot_holds_the_depth_itself():
    track = [{"t": 0.0, "heading_deg": -30.0, "speed": 0.3, "depth": 4.0}]
    states = _flown(track, 40.0, mode="STABILIZE")
    _, armed, mode, x = states[-1]
    assert (armed, mode) == (True, "STABILIZE")
    assert abs(x[2] - 4.0) < 0.05 and abs(math.degrees(x[5]) + 30.0) < 1.0


@pytest.mark.parametrize("text, error", [
    ('[{"t": 0, "heading_deg": NaN}]', r"pilot\.segments\[0\]\.heading_deg: expected"),
    ('[{"t": 0, "heading_deg": 0, "speed": 3.0}]', r"pilot\.segments\[0\]\.speed: expected"),
    ('[{"t": 0, "heading_deg": 0, "yaw": 1}]', r"pilot\.segments\[0\]: unknown field 'yaw'"),
    ('[{"t": 5, "heading_deg": 0}, {"t": 5, "heading_deg": 10}]', r"start times must increase"),
    ('[]', r"pilot\.segments: expected length >= 1"),
    ('not json', r"not JSON"),
])
def test_a_bad_track_is_refused_by_name(tmp_path, text, error):
    from bridge.pilot import read_track

    path = tmp_path / "track.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=error):
        read_track(path)
    with pytest.raises(SystemExit):  # the command line says so and exits
        testvehicle.parse_args(["--link", "udpout:127.0.0.1:14550", "--pilot", str(path)])


def test_the_shipped_track_reads():
    from bridge.pilot import read_track

    track = read_track(resources.deploy_dir() / "scenarios" / "piloted-leader.track.json")  # piloted-leader.toml's
    assert track.start == 5.0 and track.at(100.0).heading_deg == 90.0 and track.at(1e6).speed == 0.3


def _surge_under_a_full_forward_stick(plant, seconds=30.0, plant_params=None):
    """The vehicle's surge speed after ``seconds`` of a full forward stick in MANUAL, stepped as its loop steps."""
    config = testvehicle.VehicleConfig(link=f"udpout:127.0.0.1:{free_udp_port()}", plant=plant,
                                       plant_params=plant_params or {})
    vehicle = testvehicle.TestVehicle(config)
    try:
        vehicle.armed, vehicle.mode = True, ardusub.MODES["MANUAL"]
        vehicle.sticks = ardusub.Sticks(1000, 0, ardusub.THROTTLE_NEUTRAL, 0)
        for _ in range(round(seconds / config.step)):
            vehicle.physics(config.step)
    finally:
        vehicle.link.close()
    return float(vehicle.x[6])


def test_a_test_vehicle_can_differ_from_the_model_as_a_scenario_plant_does():
    """``--plant drag=0.6``: the same stick drives it faster (quadratic drag: by about 1 / sqrt(0.6)); more thrust
    does too; a factor out of range, a fin on a finless vehicle or an unknown name is refused by name."""
    nominal = _surge_under_a_full_forward_stick(None)
    low_drag = _surge_under_a_full_forward_stick(testvehicle.parse_plant(["drag=0.6"]))
    strong = _surge_under_a_full_forward_stick(testvehicle.parse_plant(["thrust=1.5"]))
    assert nominal > 0.2 and 1.15 < low_drag / nominal < 1.45 and strong > 1.1 * nominal  # 0.63, 0.83, 0.78 m/s
    assert testvehicle.parse_plant([]) is None
    for pairs, error in ((["drag=3"], r"--plant drag: expected a factor from 0\.5 to 2"),
                         (["fin_lift=0.8"], r"--plant fin_lift: the bluerov2 has no fins"),
                         (["speed=2"], r"--plant unknown field 'speed'"), (["drag"], r"--plant drag: expected NAME")):
        with pytest.raises(ValueError, match=error):
            testvehicle.parse_plant(pairs)
    with pytest.raises(SystemExit):
        testvehicle.parse_args(["--link", "udpout:127.0.0.1:14550", "--plant", "drag=3"])


def test_a_test_vehicle_may_be_another_bluerov2_like_ardusubs_simulator():
    """``--plant-params``: the plant's own parameters. Light, no added mass and 3.1 v^2 N of drag (ArduSub's
    simulator, about): a full forward stick drives it twice as fast as the model (1.34 m/s against 0.63); a name
    the model does not know, or a value that is not a number, is refused by name."""
    light = testvehicle.parse_plant_params(["mass=10.5", "x_udot=0", "x_u=0", "x_uu=3.1"])
    assert light == {"mass": 10.5, "x_udot": 0.0, "x_u": 0.0, "x_uu": 3.1}
    assert _surge_under_a_full_forward_stick(None, plant_params=light) > 2 * _surge_under_a_full_forward_stick(None)
    for pairs, error in ((["speed=2"], r"--plant-params: unknown BlueROV2 parameter\(s\): \['speed'\]"),
                         (["mass=heavy"], r"--plant-params mass=heavy: expected NAME=NUMBER")):
        with pytest.raises(ValueError, match=error):
            testvehicle.parse_plant_params(pairs)
    assert testvehicle.parse_args(["--link", "udpout:127.0.0.1:14550", "--plant-params", "mass=10.5"]
                                  ).plant_params == {"mass": 10.5}
