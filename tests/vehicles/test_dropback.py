import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fleet import resources
from fleet.simulation import Simulation
from vehicles.control.dropback import LoopSettings, plan_loop
from vehicles.control.mpc import Limits, MpcConfig, MpcFollower
from vehicles.control.reference import Plan
from vehicles.formation import FormationSchedule, Phase
from vehicles.metrics import formation_errors, steady_state_error
from vehicles.models import get_model
from vehicles.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = LoopSettings(radius=15.0, trigger=14.0, depth_trigger=4.0, min_speed=0.5, max_speed=1.5,
                        descent=0.25)
LEADER_SPEED = 0.25


def _loop(lead: float, sway: float = 0.0, depth: float = 0.0, heading: float = 0.3):
    """A loop for a follower ``lead`` m ahead of its slot (leader heading north), ``sway`` m to starboard of it
    and ``depth`` m above it."""
    slot = np.array([0.0, 0.0, 20.0])
    position = slot + np.array([lead, sway, -depth])
    return plan_loop(100.0, position, heading, slot, 0.0, LEADER_SPEED, SETTINGS), position, slot


def test_a_loop_starts_where_the_follower_is_along_its_heading_and_closes_on_itself():
    loop, position, slot = _loop(lead=30.0, heading=0.3)
    times = loop.t0 + np.array([0.0, 0.01, loop.duration])
    path = loop.positions(times, np.tile(slot, (3, 1)))
    np.testing.assert_allclose(path[0], position, atol=1e-9)
    np.testing.assert_allclose(path[2, 0:2], position[0:2], atol=1e-9)  # back where it started in the water
    step = path[1, 0:2] - path[0, 0:2]
    assert math.isclose(math.atan2(step[1], step[0]), 0.3, abs_tol=1e-3)  # leaves along the heading
    radii = np.hypot(*(loop.positions(loop.t0 + np.linspace(0, loop.duration, 50), np.tile(slot, (50, 1)))[:, 0:2]
                       - loop.centre).T)
    np.testing.assert_allclose(radii, 15.0, atol=1e-9)


def test_the_loop_speed_makes_the_leaders_gain_the_followers_lead():
    loop, _, _ = _loop(lead=30.0)
    assert math.isclose(LEADER_SPEED * loop.duration, 30.0, rel_tol=1e-12)
    assert 0.5 < loop.speed < 1.5
    fast, _, _ = _loop(lead=15.0)  # would need 1.57 m/s: flown at the fastest allowed, losing a little more
    assert fast.speed == 1.5 and LEADER_SPEED * fast.duration > 15.0
    slow, _, _ = _loop(lead=200.0)
    assert slow.speed == 0.5


def test_the_loop_turns_away_from_the_slot():
    starboard, _, _ = _loop(lead=30.0, sway=5.0)
    port, _, _ = _loop(lead=30.0, sway=-5.0)
    assert starboard.direction == 1.0 and port.direction == -1.0
    assert starboard.centre[1] > 0 and port.centre[1] < 0  # heading 0.3 rad, east of north: centres either side


def test_no_loop_near_the_slot_or_behind_it():
    assert _loop(lead=10.0)[0] is None
    assert _loop(lead=-40.0)[0] is None
    assert plan_loop(0.0, np.zeros(3), 0.0, np.array([-30.0, 0, 0]), 0.0, 0.0, SETTINGS) is None  # leader stopped
    off = LoopSettings(radius=0.0, trigger=14.0, depth_trigger=4.0, min_speed=0.5, max_speed=1.5, descent=0.25)
    assert plan_loop(0.0, np.zeros(3), 0.0, np.array([-30.0, 0, 0]), 0.0, LEADER_SPEED, off) is None


def test_a_depth_loop_is_flown_fast_and_changes_depth_at_the_set_rate_then_holds():
    loop, position, slot = _loop(lead=0.0, depth=10.0)
    assert loop.speed == 1.5
    times = loop.t0 + np.array([0.0, 20.0, loop.duration])
    z = loop.positions(times, np.tile(slot, (3, 1)))[:, 2]
    np.testing.assert_allclose(z, [position[2], position[2] + 5.0, slot[2]], atol=1e-9)  # 0.25 m/s, then the slot


def test_after_the_loop_its_end_point_moves_with_the_slot():
    loop, _, slot = _loop(lead=30.0)
    end = loop.t0 + loop.duration
    times = np.array([end - 0.5, end + 10.0, end + 20.0])
    slots = slot + np.outer([0.0, 2.5, 5.0], [1.0, 0.0, 0.0])
    path = loop.positions(times, slots)
    np.testing.assert_allclose(path[2] - path[1], [2.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(path[1] - path[0], [2.5, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("field", ["radius", "trigger", "depth_trigger", "descent"])
def test_bad_loop_settings_are_refused(field):
    with pytest.raises(ValueError, match=rf"LoopSettings: {field}: expected >= 0"):
        LoopSettings(**{field: -1.0})
    with pytest.raises(ValueError, match=rf"MpcConfig: loop.{field}: expected >= 0"):
        MpcConfig(loop={field: math.nan})
    with pytest.raises(ValueError, match="need 0 < min_speed <= max_speed"):
        LoopSettings(radius=15.0, min_speed=2.0, max_speed=1.0)


def test_case4_at_paper_speed_reaches_every_depth_with_loops():
    """The paper's case 4 at 0.25 m/s: without loops the followers never reached the descent's depth (6.6 m of
    steady-state error); with them every phase holds its slot to 0.1 m."""
    path = resources.scenario("case4-paper-speed")
    scenario = load_scenario(tomllib.loads(path.read_text()), str(path))
    sim = Simulation(scenario)
    looping = {"auv1": 0, "auv2": 0}
    for _ in range(int(round(scenario.duration / scenario.ts))):
        sim.step()
        for vid in looping:
            looping[vid] += sim.agents[vid].controller.loop is not None
    log = sim.log
    log.times = scenario.ts * np.arange(len(log.vehicles["auv1"].states))
    leader = log.states(scenario.leader.id)
    starts = [p.start for p in scenario.schedule.phases] + [scenario.duration]
    for vid in looping:
        errors = formation_errors(log.times, leader, log.states(vid), scenario.schedule, vid)
        for start, end in zip(starts, starts[1:]):
            assert steady_state_error(log.times, errors, start, end).max() <= 0.1, (vid, start)
    assert all(steps > 60 for steps in looping.values()), looping  # each flew at least one loop


def _follower_ahead_of(schedule: FormationSchedule):
    """An MPC follower with loops on, 10 m east of a leader sailing north at 0.25 m/s, and the leader's plan."""
    model = get_model("remus100")
    config = MpcConfig(loop=LoopSettings(radius=15.0), limits=Limits(min_input=(100.0, -1.0, -1.0)))
    follower = MpcFollower(model, "f", schedule, config)
    x = model.initial_state([0.0, 10.0, 20.0, 0.0, 0.0, 0.0], [LEADER_SPEED, 0.0, 0.0, 0.0, 0.0, 0.0])
    follower.reset(x[model.actuator_slice])
    leader = Plan.from_state(0.0, np.array([0.0, 0.0, 20.0, 0.0, 0.0, 0.0]),
                             np.array([LEADER_SPEED, 0.0, 0.0, 0.0, 0.0, 0.0]), 60.0, 1.0)
    return follower, x, leader


def test_a_loop_is_given_up_when_the_slot_moves():
    """A new phase (or a formation change at run time) abandons the loop; the follower then heads for the new slot."""
    schedule = FormationSchedule((Phase(0.0, {"f": (-30.0, 0.0, 0.0)}), Phase(3.0, {"f": (0.0, 10.0, 0.0)})))
    follower, x, leader = _follower_ahead_of(schedule)
    out = follower.step(0.0, x, leader)
    assert out.mode == "mpc-loop" and follower.loop is not None  # 30 m ahead of its slot
    assert follower.step(1.0, x, leader).mode == "mpc-loop"  # still flying it
    out = follower.step(3.0, x, leader)  # the slot is now 10 m abeam, where the follower already is
    assert follower.loop is None and out.mode == "mpc"


def test_a_smooth_blend_within_a_phase_does_not_restart_the_loop():
    phases = (Phase(0.0, {"f": (-30.0, 0.0, 0.0)}), Phase(1.0, {"f": (-32.0, 0.0, 0.0)}))
    follower, x, leader = _follower_ahead_of(FormationSchedule(phases, transition="smooth", blend_time=30.0))
    follower.step(1.0, x, leader)  # the new phase has begun: a loop for it
    planned = follower.loop
    assert planned is not None
    for t in (2.0, 3.0, 10.0):  # the offset is still blending toward -32 m
        follower.step(t, x, leader)
        assert follower.loop is planned


def test_no_depth_loop_for_a_follower_far_behind_its_slot():
    assert _loop(lead=0.0, depth=10.0)[0] is not None
    assert _loop(lead=-40.0, depth=10.0)[0] is None  # a loop would lose more ground: it catches up first
    assert _loop(lead=-10.0, depth=10.0)[0] is not None
