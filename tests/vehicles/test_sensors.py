"""The camera model: noise statistics, field of view and range, dropouts, determinism, bad input."""

import math

import numpy as np
import pytest

from vehicles.sensors import Camera, CameraConfig, body_polar, detection_covariance, detection_to_ned

EYE = np.array([0.0, 0.0, 1.0, 0.0, 0.0, math.radians(30.0)])  # at 1 m depth, heading 30 degrees


def ahead(distance: float, bearing_deg: float = 0.0, down: float = 0.0) -> np.ndarray:
    a = EYE[5] + math.radians(bearing_deg)
    return np.array([distance * math.cos(a), distance * math.sin(a), EYE[2] + down])


def test_noise_has_the_configured_mean_and_spread():
    cam = Camera(CameraConfig(dropout=0.0, seed=3))
    target = ahead(10.0, 12.0, 1.0)
    b0, e0, r0 = body_polar(EYE, target)
    dets = [cam.observe(float(k), EYE, target) for k in range(4000)]
    arr = np.array([[d.bearing, d.elevation, d.range] for d in dets])
    std = np.array([math.radians(0.5), math.radians(0.5), 0.05 + 0.05 * r0])
    assert np.allclose(arr.mean(axis=0), [b0, e0, r0], atol=4 * std / math.sqrt(4000) + 1e-12)
    assert np.allclose(arr.std(axis=0), std, rtol=0.06)
    assert dets[0].bearing_std == pytest.approx(std[0])
    assert dets[0].range_std == pytest.approx(0.05 + 0.05 * dets[0].range)  # from its measured range, not the truth


def test_field_of_view_and_range_limit_detections():
    cam = Camera(CameraConfig(dropout=0.0, bearing_std_deg=0.0, elevation_std_deg=0.0, range_std_m=0.0,
                              range_std_fraction=0.0))
    assert cam.observe(0.0, EYE, ahead(10.0, 39.0)) is not None
    assert cam.observe(0.0, EYE, ahead(10.0, 41.0)) is None  # outside +-40 degrees horizontally
    assert cam.observe(0.0, EYE, ahead(10.0, -170.0)) is None  # behind
    assert cam.observe(0.0, EYE, ahead(10.0, 0.0, 10.0 * math.tan(math.radians(31.0)))) is None  # below +-30
    assert cam.observe(0.0, EYE, ahead(19.9)) is not None and cam.observe(0.0, EYE, ahead(20.1)) is None
    assert cam.observe(0.0, EYE, ahead(0.2)) is None  # too close: the target fills the frame
    exact = cam.observe(0.0, EYE, ahead(10.0, 20.0, 1.0))
    assert np.allclose(detection_to_ned(EYE, exact), ahead(10.0, 20.0, 1.0), atol=1e-9)


def test_dropouts_happen_at_the_configured_rate():
    cam = Camera(CameraConfig(dropout=0.25, seed=9))
    seen = sum(cam.observe(float(k), EYE, ahead(8.0)) is not None for k in range(8000))
    assert abs(1 - seen / 8000 - 0.25) < 0.02


def test_same_seed_same_detections_whatever_happened_before():
    def stream(seed: int, hidden: set[int]) -> list:
        cam = Camera(CameraConfig(seed=seed))
        out = []
        for k in range(50):
            target = ahead(8.0, 170.0 if k in hidden else 5.0)  # out of view on some frames
            d = cam.observe(float(k), EYE, target)
            out.append(None if d is None else (d.bearing, d.elevation, d.range))
        return out

    a, b = stream(5, set()), stream(5, set())
    assert a == b
    c = stream(5, {3, 4, 5})  # frames out of view draw the same random numbers: the rest is unchanged
    assert [x for k, x in enumerate(c) if k not in {3, 4, 5}] == [x for k, x in enumerate(a) if k not in {3, 4, 5}]
    assert stream(6, set()) != a


def test_non_finite_input_gives_no_detection():
    cam = Camera(CameraConfig(dropout=0.0))
    assert cam.observe(0.0, EYE, np.array([np.nan, 0.0, 1.0])) is None
    assert cam.observe(0.0, np.array([np.inf, 0, 0, 0, 0, 0]), ahead(5.0)) is None
    assert cam.observe(float("nan"), EYE, ahead(5.0)) is None


def test_covariance_is_the_propagated_noise():
    cam = Camera(CameraConfig(dropout=0.0, seed=1))
    target = ahead(12.0, -15.0, 2.0)
    det = cam.observe(0.0, EYE, target)
    cov = detection_covariance(EYE, det)
    points = np.array([detection_to_ned(EYE, d) for d in (cam.observe(0.0, EYE, target) for _ in range(6000))])
    assert np.allclose(np.cov(points.T), cov, atol=0.1 * np.max(np.abs(cov)))


@pytest.mark.parametrize("field,value", [("dropout", 1.0), ("half_fov_h_deg", 95.0), ("bearing_std_deg", -1.0),
                                         ("max_range_m", 0.1), ("seed", -2)])
def test_bad_configuration_is_refused(field, value):
    with pytest.raises(ValueError, match=field):
        CameraConfig(**{field: value})


def test_a_burst_of_frames_averages_the_noise_and_claims_what_it_averaged():
    cam = Camera(CameraConfig(dropout=0.0, frames=10, seed=5))
    target = ahead(10.0, -8.0, 1.5)
    b0, e0, r0 = body_polar(EYE, target)
    dets = [cam.observe(float(k), EYE, target) for k in range(3000)]
    arr = np.array([[d.bearing, d.elevation, d.range] for d in dets])
    per_frame = np.array([math.radians(0.5), math.radians(0.5), 0.05 + 0.05 * r0])
    assert np.allclose(arr.mean(axis=0), [b0, e0, r0], atol=4 * per_frame / math.sqrt(30000))
    assert np.allclose(arr.std(axis=0), per_frame / math.sqrt(10), rtol=0.06)  # the real spread ...
    assert dets[0].bearing_std == pytest.approx(per_frame[0] / math.sqrt(10))  # ... is the claimed one
    assert dets[0].range_std == pytest.approx((0.05 + 0.05 * dets[0].range) / math.sqrt(10))
    assert dets[0].range_std == pytest.approx(per_frame[2] / math.sqrt(10), rel=0.05)  # near the truth's


def test_a_burst_claims_the_noise_of_the_frames_it_kept():
    cam = Camera(CameraConfig(dropout=0.5, frames=4, seed=8))
    dets = [cam.observe(float(k), EYE, ahead(8.0)) for k in range(2000)]
    assert 0.03 < sum(d is None for d in dets) / len(dets) < 0.10  # no frame of four kept: 1/16
    claimed = {round(d.bearing_std / math.radians(0.5), 6) for d in dets if d is not None}
    assert claimed == {round(1 / math.sqrt(k), 6) for k in (1, 2, 3, 4)}


def test_a_burst_draws_the_same_whatever_happened_before():
    a, b = Camera(CameraConfig(frames=10, seed=2)), Camera(CameraConfig(frames=10, seed=2))
    a.observe(0.0, EYE, ahead(50.0))  # out of range: no detection, same draws
    b.observe(0.0, EYE, ahead(8.0))
    assert a.observe(1.0, EYE, ahead(8.0)) == b.observe(1.0, EYE, ahead(8.0))


@pytest.mark.parametrize("frames", [0, 101, 2.5, True])
def test_a_bad_frame_count_is_refused(frames):
    with pytest.raises(ValueError, match="frames"):
        CameraConfig(frames=frames)
