"""The pool scenario's tables are checked like every other table: errors name the file and the field."""

import tomllib

import pytest

from fleet import resources
from vehicles.scenario import ScenarioError, load_scenario

POOL = resources.scenario("pool")


def pool() -> dict:
    return tomllib.loads(POOL.read_text())


def test_pool_loads_with_its_camera_estimator_and_pursuit():
    sc = load_scenario(pool(), "pool.toml")
    spec = sc.vehicle("auv1")
    assert spec.camera.dropout == 0.1 and spec.estimator.accel_noise_h == 2e-6 and spec.pursuit.yaw_weight == 10.0
    assert sc.pool.size.tolist() == [50.0, 50.0, 5.0] and sc.vehicle("target").camera is None


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d["vehicles"][1]["camera"].update(fov=3), r"vehicles\[1\]\.camera: unknown field 'fov'; known: bearing_std_deg"),
    (lambda d: d["vehicles"][1]["camera"].update(dropout=1.5), r"vehicles\[1\]\.camera\.dropout: expected < 1\.0"),
    (lambda d: d["vehicles"][1]["camera"].update(seed=1.5), r"vehicles\[1\]\.camera\.seed: expected 'int', got 'float'"),
    (lambda d: d["vehicles"][1]["pursuit"].update(lost_after_s="long"),
     r"vehicles\[1\]\.pursuit\.lost_after_s: expected 'float', got 'str'"),
    (lambda d: d["vehicles"][1].pop("camera"), r"vehicles\[1\]\.estimator: only with a camera table"),
    (lambda d: d["vehicles"][0].update(camera={}), r"vehicles\[0\]\.camera: only on an mpc follower"),
    (lambda d: d["pool"].update(size_m=[50.0, 50.0]), r"pool\.size_m: expected length 3, got 2"),
    (lambda d: d["pool"].update(depth=5.0), r"pool: unknown field 'depth'; known: size_m, depth_tolerance_m"),
    (lambda d: d["vehicles"][1].update(eta=[-1.0, 2.0, 0.1, 0.0, 0.0, 0.0]),
     r"vehicles\[1\]\.eta: expected a start inside the pool"),
])
def test_errors_name_the_file_and_the_field(mutate, match):
    data = pool()
    mutate(data)
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(data, "pool.toml")
    assert str(info.value).startswith("pool.toml")
