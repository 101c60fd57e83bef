"""The target estimator converges on camera detections and refuses bad ones; the pursuit searches, tracks, and
never takes the target's true state for control."""

import math

import numpy as np
import pytest

from fleet import resources
from vehicles.control.pursuit import SEARCH, TRACK, Pursuit, PursuitConfig, governed_gap
from vehicles.control.reference import Plan
from vehicles.control.target import EstimatorConfig, TargetEstimator
from vehicles.formation import FormationSchedule, Phase
from vehicles.sensors import Camera, CameraConfig, Detection

HEADING = math.radians(45.0)
VELOCITY = 0.5 * np.array([math.cos(HEADING), math.sin(HEADING), 0.0])
SCHEDULE = FormationSchedule((Phase(0.0, {"auv1": (-5.0, 0.0, 0.0)}),))


def target_at(t: float) -> np.ndarray:
    return np.array([8.0, 8.0, 2.33]) + t * VELOCITY


def follower_at(t: float) -> np.ndarray:
    """Keeps 9 m behind the target on its track, heading along it."""
    p = target_at(t) - 9.0 * np.array([math.cos(HEADING), math.sin(HEADING), 0.0])
    return np.array([p[0], p[1], 2.0, 0.0, 0.0, HEADING])


def test_estimate_converges_on_noisy_detections_with_dropouts():
    cam = Camera(CameraConfig(seed=11))
    est = TargetEstimator(EstimatorConfig(accel_noise_h=2e-6, depth_noise=1e-6))
    for k in range(90):
        det = cam.observe(float(k), follower_at(k), target_at(k))
        if det is not None:
            est.update(follower_at(k), det)
    est.predict(89.0)
    assert est.accepted > 70 and est.refused <= 2  # one frame in ten dropped; the gate may refuse a rare one
    assert np.linalg.norm(est.position() - target_at(89.0)) < 0.3
    assert np.linalg.norm(est.velocity() - VELOCITY) < 0.03
    assert abs(math.degrees(est.heading(0.0) - HEADING)) < 3.0


def test_bad_detections_are_refused_and_change_nothing():
    est = TargetEstimator()
    eta = follower_at(0.0)
    good = Detection(0.0, 0.0, math.atan2(0.33, 9.0), 9.0, 0.01, 0.01, 0.5)
    assert est.update(eta, good)
    x, p = est.x.copy(), est.p.copy()
    assert not est.update(eta, Detection(1.0, float("nan"), 0.0, 9.0, 0.01, 0.01, 0.5))
    assert not est.update(eta, Detection(1.0, 0.0, 0.0, -3.0, 0.01, 0.01, 0.5))  # negative range
    assert not est.update(np.full(6, np.inf), good)
    assert not est.update(eta, Detection(1.0, math.radians(30.0), 0.0, 9.0, 0.001, 0.001, 0.05))  # 4.5 m off: gated
    assert est.refused == 4 and np.array_equal(est.x, x) and np.array_equal(est.p, p)


def test_heading_comes_from_the_line_of_sight_until_the_velocity_is_known():
    est = TargetEstimator()
    est.update(follower_at(0.0), Detection(0.0, 0.0, 0.0, 9.0, 0.01, 0.01, 0.5))
    assert est.heading(1.234) == 1.234
    plan = est.plan(0.0, 40, 1.0, 1.234)
    assert np.all(np.isfinite(plan.eta)) and np.all(plan.eta[:, 5] == 1.234)


def test_governed_gap_closes_at_its_rate_and_never_beyond_the_follower():
    assert governed_gap(None, 6.0, 0.5) == 6.0
    assert governed_gap(6.0, 6.5, 0.5) == 5.5  # the follower fell back: the reference still closes
    assert governed_gap(5.5, 2.0, 0.5) == 2.0  # the follower is nearer than the governed reference
    assert governed_gap(2.0, -0.3, 0.5) == 0.0  # it passed its slot: nothing left to govern
    assert governed_gap(-1.0, -2.0, 0.25) == -0.75


def test_governed_gap_never_leads_the_follower_by_more_than_its_lead():
    # the estimate jumped 2 m farther away: the reference stays within 0.5 m of the follower instead of 2.1 m
    assert governed_gap(-9.0, -11.0, 0.1, lead=0.5) == -10.5
    assert governed_gap(-9.0, -9.2, 0.1, lead=0.5) == -8.9  # within the lead: it closes at its rate


def test_the_camera_yaw_stays_within_the_look_off_limit_of_the_line_of_sight():
    cfg = PursuitConfig(max_look_off_deg=20.0)
    est = TargetEstimator(EstimatorConfig(initial_speed_std=0.001))
    pursuit = Pursuit("auv1", est, cfg, ts=1.0, horizon=10)
    x = np.zeros(12)
    x[0:6] = [0.0, 0.0, 2.33, 0.0, 0.0, 0.0]
    # the target due north, 10 m, at the same depth; its velocity is taken as known and due east
    det = Detection(0.0, 0.0, 0.0, 10.0, 0.001, 0.001, 0.01)
    pursuit.reference(0.0, x, det, SCHEDULE)
    est.x[3:5] = [0.0, 0.5]  # heading 90 degrees, 90 degrees off the line of sight
    pursuit.reference(0.0, x, None, SCHEDULE)
    assert math.degrees(pursuit.yaw_reference) == pytest.approx(20.0, abs=0.5)
    est.x[3:5] = [0.5, 0.05]  # heading 5.7 degrees: within the limit, the target's heading itself
    pursuit.reference(0.0, x, None, SCHEDULE)
    assert math.degrees(pursuit.yaw_reference) == pytest.approx(math.degrees(math.atan2(0.05, 0.5)), abs=0.5)


def test_the_target_heading_is_its_course_through_the_water():
    est = TargetEstimator(EstimatorConfig(initial_speed_std=0.001))
    est.update(np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0]), Detection(0.0, 0.0, 0.0, 10.0, 0.001, 0.001, 0.01))
    est.x[3:5] = [0.5 * math.cos(HEADING), 0.5 * math.sin(HEADING)]
    current = np.array([0.1, -0.1, 0.0])
    est.x[3:5] += current[0:2]  # over the ground it goes with the current
    assert math.degrees(est.heading(0.0, current)) == pytest.approx(45.0)
    assert abs(math.degrees(est.heading(0.0)) - 45.0) > 5.0


def test_search_dives_then_sweeps_then_tracks_then_loses():
    cfg = PursuitConfig(search_depth_m=1.0, search_rate_deg_s=-10.0, lost_after_s=5.0)
    pursuit = Pursuit("auv1", TargetEstimator(), cfg, ts=1.0, horizon=10)
    x = np.zeros(12)
    x[0:6] = [2.0, 2.0, 0.1, 0.0, 0.0, math.radians(105.0)]
    plan = pursuit.reference(0.0, x, None, SCHEDULE)
    slot = SCHEDULE.desired_positions("auv1", plan.times, plan.eta)
    assert pursuit.mode == SEARCH and np.allclose(slot, [2.0, 2.0, 1.0])  # hold here, at the search depth
    assert np.allclose(plan.eta[:, 5], math.radians(105.0))  # heading held while diving
    x[2] = 0.95
    plan = pursuit.reference(1.0, x, None, SCHEDULE)
    assert np.allclose(np.diff(np.degrees(plan.eta[:, 5])), -10.0)  # at depth: the sweep
    det = Detection(2.0, math.radians(-30.0), 0.1, 11.0, 0.01, 0.01, 0.5)
    pursuit.reference(2.0, x, det, SCHEDULE)
    assert pursuit.mode == TRACK and pursuit.acquired_at == [2.0]
    for t in range(3, 9):
        pursuit.reference(float(t), x, None, SCHEDULE)
    assert pursuit.mode == SEARCH and pursuit.lost_at == [8.0]


def test_a_camera_follower_uses_only_the_first_sample_of_the_leader_plan():
    """The leader plan feeds only the simulated camera (its sample at t): its future, velocity and heading, which a
    camera cannot see, do not change the command."""
    from dataclasses import replace

    import msgspec

    from vehicles.agent import VehicleAgent
    from vehicles.scenario import load_scenario_file

    scenario, _ = load_scenario_file(resources.scenario("pool"))
    spec = scenario.vehicle("auv1")
    spec = replace(spec, camera=msgspec.structs.replace(spec.camera, dropout=0.0))
    x = spec.x0.copy()
    x[5] = math.radians(45.0)  # facing the target: it is in view
    times = np.arange(41.0)
    eta = np.zeros((41, 6))
    eta[:, 0:3] = [9.778, 9.778, 2.33]
    true_plan = Plan(times, eta + np.outer(times, [0.35, 0.35, 0, 0, 0, 0]) + [0, 0, 0, 0, 0, HEADING],
                     np.tile([0.5, 0, 0, 0, 0, 0], (41, 1)))
    fake_plan = Plan(times, eta + np.outer(times, [-1.0, 2.0, 0.5, 0, 0, 0.1]), np.zeros((41, 6)))
    commands = []
    for plan in (true_plan, fake_plan):
        agent = VehicleAgent(spec, scenario)
        commands.append(agent.tick(0.0, x, plan, []).command)
        assert agent.pursuit.mode == TRACK
    assert np.array_equal(commands[0], commands[1])
    blind = VehicleAgent(spec, scenario)  # no plan received (the runtime then passes None): no detection, search
    out = blind.tick(0.0, x, None, [])
    assert blind.pursuit.mode == SEARCH and np.all(np.isfinite(out.command)) and out.output.mode == "mpc/search"
