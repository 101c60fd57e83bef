"""The navigation sensors: noise statistics, the heading bias's walk, the fixes' schedule, dropouts and range
band, determinism (a fixed draw count per call, one stream per sensor) and non-finite input."""

import math

import numpy as np
import pytest
from msgspec.structs import replace

from vehicles.navigation.config import AbsoluteFixConfig, AhrsConfig, DvlConfig, NavigationConfig, RelativeFixConfig
from vehicles.navigation.sensors import Ahrs, Dvl, Normals, RelativeFixSensor, SensorSuite, body_polar
from vehicles.sensors import body_polar as camera_body_polar

X = np.zeros(12)
X[0:6] = [10.0, -4.0, 6.0, math.radians(3.0), math.radians(-2.0), math.radians(40.0)]
X[6:12] = [1.5, 0.1, -0.05, 0.01, -0.02, 0.03]
LEADER = np.array([25.0, 8.0, 7.0])


def test_body_polar_is_the_cameras():
    for leader in (LEADER, np.array([-5.0, -30.0, 2.0]), np.array([10.5, -4.0, 40.0])):
        assert body_polar(X.tolist(), leader.tolist()) == pytest.approx(camera_body_polar(X[0:6], leader), abs=1e-12)


def test_normals_buffered_are_the_stream_drawn_call_by_call():
    a = Normals(np.random.default_rng(3), 4, block=7)
    ref = np.random.default_rng(3)
    for _ in range(30):
        assert a.next_row().tolist() == ref.standard_normal(4).tolist()


def test_dvl_has_its_scale_error_and_noise():
    dvl = Dvl(DvlConfig(velocity_sigma=0.02, scale_error=0.01), np.random.default_rng(1))
    samples = np.array([dvl.measure(X.tolist()) for _ in range(5000)])
    assert dvl.scale != 0.0
    assert np.allclose(samples.mean(axis=0), (1 + dvl.scale) * X[6:9], atol=4 * 0.02 / math.sqrt(5000))
    assert np.allclose(samples.std(axis=0), 0.02, rtol=0.05)
    scales = [Dvl(DvlConfig(scale_error=0.003), np.random.default_rng(s)).scale for s in range(2000)]
    assert np.std(scales) == pytest.approx(0.003, rel=0.05)


def test_ahrs_noise_and_the_bias_walks_as_configured():
    ahrs = Ahrs(AhrsConfig(heading_bias_walk_deg_per_sqrt_hour=0.0), np.random.default_rng(2))
    samples = np.array([ahrs.measure(float(k), X.tolist()) for k in range(5000)])
    err = samples - np.concatenate([X[3:6], X[9:12]])
    err[:, 2] = (err[:, 2] - ahrs.bias + math.pi) % (2 * math.pi) - math.pi
    assert np.allclose(err.std(axis=0), np.radians([0.1, 0.1, 0.5, 0.05, 0.05, 0.05]), rtol=0.05)
    assert np.allclose(err.mean(axis=0), 0.0, atol=4 * math.radians(0.5) / math.sqrt(5000))
    # the walk: over 10 minutes, 1 degree 1-sigma by the default (2.45 deg/sqrt(h)); the start, 0.5 degree
    starts, changes = [], []
    for seed in range(400):
        a = Ahrs(AhrsConfig(), np.random.default_rng(seed))
        starts.append(a.bias)
        for k in range(1, 601):
            a.measure(float(k), X.tolist())
        changes.append(a.bias - starts[-1])
    assert math.degrees(np.std(starts)) == pytest.approx(0.5, rel=0.12)
    assert math.degrees(np.std(changes)) == pytest.approx(1.0, rel=0.12)


def test_the_bias_does_not_walk_backwards_or_over_a_bad_time():
    a = Ahrs(AhrsConfig(), np.random.default_rng(0), t0=10.0)
    b0 = a.bias
    a.measure(5.0, X.tolist())
    a.measure(float("nan"), X.tolist())
    a.measure(10.0, X.tolist())
    assert a.bias == b0
    a.measure(11.0, X.tolist())
    assert a.bias != b0


def test_relative_fix_statistics_dropouts_and_range_band():
    cfg = RelativeFixConfig(period_s=1.0, dropout=0.0)
    sensor = RelativeFixSensor(cfg, np.random.default_rng(5))
    b0, e0, r0 = body_polar(X.tolist(), LEADER.tolist())
    fixes = [sensor.measure(float(k), X.tolist(), LEADER.tolist()) for k in range(1, 5001)]
    arr = np.array([[f.bearing, f.elevation, f.range] for f in fixes])
    std = np.array([math.radians(1.0), math.radians(1.0), 0.1 + 0.005 * r0])
    assert np.allclose(arr.mean(axis=0), [b0, e0, r0], atol=4 * std / math.sqrt(5000))
    assert np.allclose(arr.std(axis=0), std, rtol=0.05)
    assert fixes[0].range_std == pytest.approx(0.1 + 0.005 * fixes[0].range)
    lossy = RelativeFixSensor(RelativeFixConfig(period_s=1.0, dropout=0.25), np.random.default_rng(6))
    seen = sum(lossy.measure(float(k), X.tolist(), LEADER.tolist()) is not None for k in range(1, 8001))
    assert abs(1 - seen / 8000 - 0.25) < 0.02 and lossy.dropouts == 8000 - seen
    band = RelativeFixSensor(RelativeFixConfig(period_s=1.0, dropout=0.0, max_range_m=15.0), np.random.default_rng(7))
    assert band.measure(1.0, X.tolist(), LEADER.tolist()) is None and band.out_of_range == 1  # 18 m away
    above = [X[0] + 0.3, X[1], X[2] - 20.0]  # nearly straight above: no bearing
    assert band.measure(2.0, X.tolist(), above) is None and band.out_of_range == 2


def test_fixes_come_every_period_from_the_start():
    cfg = NavigationConfig(absolute_fix=AbsoluteFixConfig(period_s=10.0),
                           relative_fix=RelativeFixConfig(period_s=2.0, dropout=0.0), seed=1)
    suite = SensorSuite(cfg, t0=100.0)
    got = [(t, r.absolute is not None, r.relative is not None)
           for t in np.arange(100.0, 131.0) for r in [suite.measure(t, X, LEADER)]]
    assert [t for t, a, _ in got if a] == [110.0, 120.0, 130.0]
    assert [t for t, _, r in got if r] == list(np.arange(102.0, 131.0, 2.0))
    late = SensorSuite(cfg, t0=0.0)
    assert late.measure(35.0, X, LEADER).absolute is not None  # several periods passed: one fix
    assert late.measure(36.0, X, LEADER).absolute is None and late.measure(40.0, X, LEADER).absolute is not None


def stream(seed: int, config: NavigationConfig, hidden: set[int] = frozenset(), nan_at: set[int] = frozenset()):
    suite = SensorSuite(replace(config, seed=seed))
    out = []
    for k in range(40):
        x = X.copy()
        if k in nan_at:
            x[:] = np.nan
        leader = None if k in hidden else LEADER
        r = suite.measure(float(k), x, leader)
        out.append((r.dvl.tolist(), r.ahrs.tolist(), r.depth,
                    None if r.relative is None else (r.relative.range, r.relative.bearing)))
    return out


def test_same_seed_same_readings_whatever_happened_before():
    cfg = NavigationConfig(relative_fix=RelativeFixConfig(period_s=1.0))
    a, b = stream(5, cfg), stream(5, cfg)
    assert a == b
    assert stream(6, cfg) != a
    skip = {3, 4, 5, 9}
    c = stream(5, cfg, hidden=skip, nan_at={20, 21})  # no leader, or a non-finite state: the same draws
    assert [x for k, x in enumerate(c) if k not in skip | {20, 21}] == \
        [x for k, x in enumerate(a) if k not in skip | {20, 21}]
    assert all(x[3] is None for k, x in enumerate(c) if k in skip)
    # another sensor in the suite does not change the noise of the others
    with_fix = stream(5, replace(cfg, absolute_fix=AbsoluteFixConfig(period_s=3.0)))
    assert with_fix == a


def test_non_finite_state_gives_non_finite_readings_and_no_fix():
    suite = SensorSuite(NavigationConfig(relative_fix=RelativeFixConfig(period_s=1.0, dropout=0.0),
                                         absolute_fix=AbsoluteFixConfig(period_s=1.0)))
    x = X.copy()
    x[6] = np.nan
    x[2] = np.inf
    r = suite.measure(1.0, x, LEADER)
    assert np.isnan(r.dvl[0]) and np.isfinite(r.dvl[1:]).all() and not math.isfinite(r.depth)
    assert r.relative is None  # no geometry from a non-finite position
    x[2] = X[2]
    assert suite.measure(2.0, x, LEADER).relative is not None  # the velocity plays no part in it
    x[5] = np.nan
    r = suite.measure(3.0, x, LEADER)
    assert r.relative is None and np.isnan(r.ahrs[2]) and np.isfinite(r.ahrs[[0, 1, 3, 4, 5]]).all()
    assert suite.measure(4.0, X, np.array([np.nan, 0.0, 0.0])).relative is None
    assert suite.measure(float("nan"), X, LEADER).relative is None
    assert suite.measure(5.0, X, LEADER).relative is not None
    with pytest.raises(ValueError):
        suite.measure(6.0, X[0:6], LEADER)
