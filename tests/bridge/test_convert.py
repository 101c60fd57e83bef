"""Pure conversions: frames and units, ArduSub's MANUAL chain, the force-to-stick mapping."""

import math

import numpy as np
import pytest

from bridge import ardusub, convert
from bridge.ardusub import Axes, Sticks
from bridge.convert import StickMap, sticks_from_force
from vehicles.models import get_model
from vehicles.models.bluerov2 import BlueROV2Params

PARAMS = BlueROV2Params()
TCM = PARAMS.thruster_matrix()
F_MAX, F_MIN = PARAMS.thrust_forward, -PARAMS.thrust_reverse


def chain(sticks: Sticks, gain: float, throttle_gain: float = 1.0) -> np.ndarray:
    return ardusub.force_demand_from_sticks(sticks, gain, throttle_gain, TCM, F_MAX, F_MIN)


# --- frames and units ---------------------------------------------------------------------------------------------
def test_ned_velocity_in_the_body_frame():
    # heading east: moving east is moving forward
    np.testing.assert_allclose(convert.body_from_ned([0, 1, 0], 0, 0, math.pi / 2), [1, 0, 0], atol=1e-12)
    # pitched nose up 30 degrees, moving horizontally north: some of it is body-down (w > 0)
    v = convert.body_from_ned([1, 0, 0], 0, math.radians(30), 0)
    np.testing.assert_allclose(v, [math.cos(math.radians(30)), 0, math.sin(math.radians(30))], atol=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(20):
        vec, angles = rng.normal(size=3), rng.uniform(-1, 1, 3)
        np.testing.assert_allclose(convert.ned_from_body(convert.body_from_ned(vec, *angles), *angles), vec)


def test_geodetic_round_trip_and_scale():
    origin = (560_000_000, 100_000_000)  # 56 N, 10 E
    north, east = convert.ned_from_geodetic(origin[0] + 10_000, origin[1] + 10_000, *origin)
    assert north == pytest.approx(111.32, abs=0.01)  # 0.001 degree of latitude
    assert east == pytest.approx(111.32 * math.cos(math.radians(56)), abs=0.01)
    lat, lon = convert.geodetic_from_ned(123.4, -56.7, *origin)
    n2, e2 = convert.ned_from_geodetic(lat, lon, *origin)
    assert (n2, e2) == pytest.approx((123.4, -56.7), abs=0.01)  # 1e-7 degree is about a centimetre


WGS84_A, WGS84_F = 6378137.0, 1 / 298.257223563  # the WGS-84 ellipsoid (NIMA TR8350.2)


def _tangent_plane(lat_deg, lon_deg, lat0_deg, lon0_deg):
    """North, east (m) of a point in the WGS-84 ellipsoid's tangent plane at an origin, exactly (through ECEF)."""
    e2 = WGS84_F * (2 - WGS84_F)

    def ecef(lat, lon):
        la, lo = math.radians(lat), math.radians(lon)
        n = WGS84_A / math.sqrt(1 - e2 * math.sin(la) ** 2)
        return np.array([n * math.cos(la) * math.cos(lo), n * math.cos(la) * math.sin(lo), n * (1 - e2) * math.sin(la)])

    d = ecef(lat_deg, lon_deg) - ecef(lat0_deg, lon0_deg)
    la, lo = math.radians(lat0_deg), math.radians(lon0_deg)
    east = -math.sin(lo) * d[0] + math.cos(lo) * d[1]
    north = -math.sin(la) * math.cos(lo) * d[0] - math.sin(la) * math.sin(lo) * d[1] + math.cos(la) * d[2]
    return north, east


def test_the_flat_earth_through_two_origins_is_one_point_and_its_distance_from_the_ellipsoids_plane():
    """The fleet's frame places a vehicle by its EKF origin's offset plus its local position, or by its fix: the two
    agree to about a millimetre at hundreds of metres. Against the WGS-84 tangent plane the flat earth is 0.16 % of the
    distance off at 56 degrees north (docs/bridge.md "Frames")."""
    fleet = (560_000_000, 100_000_000)
    ekf = convert.offset_geodetic(-50.0, 200.0, *fleet)  # the vehicle's EKF origin, 206 m away
    point = convert.offset_geodetic(84.85, 84.85, *fleet)  # the vehicle, 120 m north-east of the fleet's origin
    local = convert.ned_from_geodetic(*point, *ekf)
    offset = convert.ned_from_geodetic(*ekf, *fleet)
    by_local = (offset[0] + local[0], offset[1] + local[1])
    through_origin = math.dist(by_local, convert.ned_from_geodetic(*point, *fleet))
    print(f"by the EKF origin and by the fix: {1000 * through_origin:.1f} mm apart")
    assert through_origin < 0.002  # the longitude's scale at two latitudes 50 m apart, over 115 m east
    for distance, share in ((120.0, 0.0017), (1000.0, 0.0016)):
        flat = (distance / math.sqrt(2),) * 2
        lat, lon = convert.offset_geodetic(*flat, *fleet)
        exact = _tangent_plane(lat * 1e-7, lon * 1e-7, 56.0, 10.0)
        off = math.dist(flat, exact)
        print(f"flat earth off the WGS-84 tangent plane at {distance:g} m north-east of 56 N: {off:.3f} m "
              f"({100 * off / distance:.3f} %)")
        assert 0.0015 * distance < off < share * distance


def test_depth_sources_units():
    assert convert.depth_from_relative_alt(-2500) == 2.5  # mm above the surface reference
    assert convert.depth_from_vfr_alt(-3.25) == 3.25
    # about 100 hPa per metre of fresh water
    assert convert.depth_from_pressure(1113.25, 1013.25, 1000.0) == pytest.approx(1.0197, abs=1e-4)
    assert convert.depth_from_pressure(convert.pressure_from_depth(7.5, 1000.0, 1025.0), 1000.0, 1025.0) \
        == pytest.approx(7.5)


# --- ArduSub's chain ----------------------------------------------------------------------------------------------
def test_chain_axes_follow_ardusub_scaling():
    assert ardusub.axes_from_sticks(Sticks(1000, -500, 1000, 200), 0.5) == Axes(0.5, -0.25, 0.5, 0.1)
    assert ardusub.axes_from_sticks(Sticks(0, 0, 0, 0), 1.0).throttle == -1.0
    assert ardusub.axes_from_sticks(Sticks(0, 0, 750, 0), 1.0, throttle_gain=4.0).throttle == 1.0  # clamped


def test_full_stick_forces_are_the_thrusters_through_the_mix():
    # gain 1: full forward is all four horizontal T200s, two forward and two reversed, at 45 degrees
    np.testing.assert_allclose(chain(Sticks(1000, 0, 500, 0), 1.0), [129.68, 0, 0, 0], atol=0.01)
    np.testing.assert_allclose(chain(Sticks(0, 1000, 500, 0), 1.0), [0, 129.68, 0, 0], atol=0.01)
    # throttle up (z > 500) ascends: four vertical thrusters reversed, 4 x 40.2 N upwards (negative Z)
    np.testing.assert_allclose(chain(Sticks(0, 0, 1000, 0), 1.0), [0, 0, -160.8, 0], atol=1e-9)
    np.testing.assert_allclose(chain(Sticks(0, 0, 0, 0), 1.0), [0, 0, 206.0, 0], atol=1e-9)
    # positive yaw stick turns to starboard (N > 0): arm 0.1888 m per thruster
    yaw = chain(Sticks(0, 0, 500, 1000), 1.0)
    assert yaw[3] == pytest.approx(0.1888 * 2 * (51.5 + 40.2), rel=1e-3) and abs(yaw[0]) < 1e-9


def test_chain_matches_the_model_bounds():
    model = get_model("bluerov2")
    smap = StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=1.0)
    lower, upper = smap.reachable()
    np.testing.assert_allclose(upper, model.input_upper, rtol=1e-6)
    np.testing.assert_allclose(lower, model.input_lower, rtol=1e-6)


# --- the mapping --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("gain", [0.25, 0.5, 1.0])
def test_single_axis_demands_come_back_through_the_chain(gain):
    smap = StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=gain)
    lower, upper = smap.reachable()
    for axis in range(4):
        for fraction in (-0.9, -0.3, 0.2, 0.8):
            demand = np.zeros(4)
            demand[axis] = fraction * (upper[axis] if fraction > 0 else -lower[axis])
            sticks, cut = sticks_from_force(demand, smap)
            assert not cut
            # sticks are integers: the result is within half a stick unit of the demand (z units count double)
            half_unit = 0.5e-3 * gain * np.array([smap.surge, smap.sway, 2 * smap.heave_down, smap.yaw])
            np.testing.assert_allclose(chain(sticks, gain), demand, atol=float(half_unit[axis]) + 1e-9)


def test_combined_demands_come_back_through_the_chain():
    # forward and reverse T200 thrust differ, so axes meeting in one thruster do not simply add
    smap = StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=1.0)
    rng = np.random.default_rng(5)
    lower, upper = smap.reachable()
    met = 0
    for _ in range(500):
        demand = rng.uniform(lower, upper) * rng.uniform(0, 1)
        sticks, cut = sticks_from_force(demand, smap)
        if cut:
            continue
        met += 1
        half_unit = 0.5e-3 * np.array([smap.surge, smap.sway, 2 * smap.heave_down, smap.yaw])
        np.testing.assert_allclose(chain(sticks, 1.0), demand, atol=float(np.sum(half_unit)))
    assert met > 250


def test_pilot_gain_scales_the_sticks():
    demand = np.array([30.0, 0, 0, 0])
    half, _ = sticks_from_force(demand, StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=0.5))
    full, _ = sticks_from_force(demand, StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=1.0))
    assert half.x == pytest.approx(2 * full.x, abs=1)
    assert half.x == round(30.0 / 129.6834 / 0.5 * 1000)


def test_heave_sign_and_neutral():
    smap = StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=1.0)
    assert sticks_from_force(np.zeros(4), smap) == (ardusub.NEUTRAL, False)
    down, _ = sticks_from_force(np.array([0, 0, 50.0, 0]), smap)
    up, _ = sticks_from_force(np.array([0, 0, -50.0, 0]), smap)
    assert down.z < 500 < up.z  # pushing down (Z > 0) is throttle below neutral


def test_sticks_never_leave_the_manual_control_limits():
    rng = np.random.default_rng(3)
    smap = StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=0.5)
    for _ in range(2000):
        demand = rng.normal(scale=400.0, size=4) * rng.choice([1e-3, 1, 1e3])
        sticks, _ = sticks_from_force(demand, smap)
        assert sticks.within_limits()
        assert all(isinstance(v, int) for v in sticks)
    for bad in ([np.nan, 0, 0, 0], [np.inf, 0, 0, 0], [1.0, 2.0]):
        assert sticks_from_force(np.array(bad), smap) == (ardusub.NEUTRAL, True)


def test_beyond_reach_is_cut_and_flagged():
    smap = StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=0.5)
    sticks, cut = sticks_from_force(np.array([129.0, 0, 0, 0]), smap)  # twice what gain 0.5 allows
    assert cut and sticks.x == 1000
    # surge and yaw together would saturate a horizontal motor: scaled down together, direction kept
    smap1 = StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=1.0)
    demand = np.array([100.0, 0, 0, 30.0])
    sticks, cut = sticks_from_force(demand, smap1)
    axes = convert.axes_from_force(demand, smap1)
    assert cut
    assert sticks.x / sticks.r == pytest.approx(axes.forward / axes.yaw, rel=0.01)
    motors = ardusub.motor_commands(ardusub.axes_from_sticks(sticks, 1.0))
    assert np.max(np.abs(motors)) <= 1.0 + 2e-3


def test_stick_map_rejects_bad_gains():
    with pytest.raises(ValueError, match="pilot gain"):
        StickMap.for_vehicle(TCM, F_MAX, F_MIN, gain=1.5)


def test_the_boot_gain_is_ardusubs_not_js_gain_default_alone():
    assert ardusub.boot_gain(0.5) == 0.5  # the defaults: within 0.25..1
    assert ardusub.boot_gain(0.2) == pytest.approx(0.5)  # below JS_GAIN_MIN: the step nearest the middle
    assert ardusub.boot_gain(0.245) == 0.25  # within 0.01 of the range: clamped into it
    assert ardusub.boot_gain(0.2, steps=1) == 0.25  # one step: clamped
    assert ardusub.boot_gain(1.5, 0.25, 1.0, 10) == pytest.approx(0.25 + 4 * 0.75 / 9)
    assert ardusub.boot_gain(0.05, 0.05, 0.08, 1) == 0.1  # never below 0.1
