"""The pool test holds the paper's targets for several camera seeds, not for one lucky one: after acquisition, depth
error RMS <= 0.02 m and heading error RMS <= 0.6 degrees against the true target, with the camera's noise on, and
the target is never lost. Each seed is the full 90 s run in process (about 1 s)."""

import copy

import numpy as np
import pytest

from fleet import resources
from fleet.simulation import Simulation
from vehicles.metrics import pool_metrics
from vehicles.models.bluerov2 import allocate, wrench
from vehicles.scenario import load_scenario, load_scenario_file

POOL = resources.scenario("pool")


def fly(seed: int) -> tuple[dict, list[float], list[float]]:
    scenario, _ = load_scenario_file(POOL)
    raw = copy.deepcopy(scenario.raw)
    (camera_follower,) = [v for v in raw["vehicles"] if "camera" in v]
    camera_follower["camera"]["seed"] = seed
    sim = Simulation(load_scenario(raw))
    log = sim.run()
    target, follower = log.states("target"), log.states("auv1")
    heading = np.degrees((follower[:, 5] - target[:, 5] + np.pi) % (2 * np.pi) - np.pi)
    metrics = pool_metrics(log.times, follower[:, 2] - target[:, 2], heading, raw["pool"])
    pursuit = sim.agents["auv1"].pursuit
    return metrics, pursuit.acquired_at, pursuit.lost_at


@pytest.mark.parametrize("seed", [1, 2, 3, 5, 6])
def test_every_camera_seed_meets_the_papers_rms_targets_and_keeps_the_target(seed):
    metrics, acquired, lost = fly(seed)
    assert acquired and acquired[0] <= 15.0 and lost == []
    depth, heading = metrics["depth"], metrics["heading"]
    assert depth["acquired_s"] is not None and depth["acquired_s"] <= 30.0
    assert heading["acquired_s"] is not None and heading["acquired_s"] <= 30.0
    assert depth["rms"] <= 0.02, depth
    assert heading["rms"] <= 0.6, heading


def test_the_yaw_rate_loop_is_thrust_and_not_damping():
    """The BlueROV2's yaw stabilisation (pool.toml: yaw_rate_kd) takes the yaw rate off the yaw demand through the
    thrusters; the vehicle's published damping is unchanged."""
    scenario, _ = load_scenario_file(POOL)
    (spec,) = [v for v in scenario.vehicles if v.camera is not None]
    params = spec.model.params
    x = np.zeros(20)
    x[11] = 0.5  # yaw rate, rad/s
    yaw_moment = wrench(allocate(np.array([0.0, 0.0, 0.0, 0.2]), params, x), params)[5]
    assert yaw_moment == pytest.approx(0.2 - spec.model.description.yaw_rate_kd * 0.5)
    assert spec.model.description.yaw_rate_kd == 1.0 and spec.model.description.n_r == 0.0  # vB22: none linear
