"""The MPC's approach reference (its approach table: speed, taper, clearance) and the paper-speed closed loop
it makes possible: followers that start 10 m off their slots at 0.25 m/s settle to within 0.1 m."""

import tomllib

import numpy as np
import pytest

from fleet import resources
from fleet.simulation import Simulation
from vehicles.control.mpc import Approach, MpcConfig
from vehicles.control.reference import Plan, follower_reference
from vehicles.formation import FormationSchedule, Phase
from vehicles.metrics import formation_errors, steady_state_error
from vehicles.scenario import load_scenario


def leader_plan(speed=0.25):
    return Plan.from_state(0.0, np.array([0, 0, 20, 0, 0, 0.0]), np.array([speed, 0, 0, 0, 0, 0.0]), 40.0, 1.0)


def reference(position_now, offset, **approach):
    schedule = FormationSchedule((Phase(0.0, {"f": offset}),))
    return follower_reference(schedule, "f", leader_plan(), 0.0, 1.0, 40, np.zeros(3), True, 0.0,
                              np.asarray(position_now, float), **approach)


def test_approach_closes_on_the_slot_at_its_speed():
    # the follower is 10 m east of a slot 10 m abeam: the reference starts at it and closes at 0.1 m/s
    ref = reference([0.0, 20.0, 20.0], (0.0, 10.0, 0.0), approach_speed=0.1)
    slot = reference([0.0, 20.0, 20.0], (0.0, 10.0, 0.0))  # off: the slot itself
    gap = np.linalg.norm(ref.position - slot.position, axis=1)
    assert gap[0] == pytest.approx(10.0)
    assert np.allclose(np.diff(gap), -0.1)
    # the course asked for points toward the slot (west of north), the speed exceeds the slot's own
    assert np.all(ref.heading[1:-1] < -0.1) and np.allclose(slot.heading, 0.0)
    assert np.all(ref.surge[1:-1] > slot.surge[1:-1])


def test_a_slot_far_ahead_is_caught_up_at_the_catch_up_speed_and_others_at_the_approach_speed():
    catch_up = dict(approach_speed=0.1, approach_catch_up_speed=0.3, approach_catch_up_distance=15.0)
    for start, offset, closing in [
        ([-20.0, 0.0, 20.0], (0.0, 0.0, 0.0), 0.3),  # 20 m astern of its slot: catching up
        ([-10.0, 0.0, 20.0], (0.0, 0.0, 0.0), 0.1),  # 10 m astern: within the distance
        ([20.0, 0.0, 20.0], (0.0, 0.0, 0.0), 0.1),  # 20 m ahead: dropping back stays slow
        ([0.0, 20.0, 20.0], (0.0, 0.0, 0.0), 0.1),  # 20 m abeam
    ]:
        ref = reference(start, offset, **catch_up)
        slot = reference(start, offset)
        gap = np.linalg.norm(ref.position - slot.position, axis=1)
        assert -np.diff(gap)[:5] == pytest.approx([closing] * 5), (start, closing)
    plain = reference([-20.0, 0.0, 20.0], (0.0, 0.0, 0.0), approach_speed=0.1)  # no catch-up: one speed
    gap = np.linalg.norm(plain.position - reference([-20.0, 0.0, 20.0], (0.0, 0.0, 0.0)).position, axis=1)
    assert -np.diff(gap)[:5] == pytest.approx([0.1] * 5)


def test_approach_near_the_slot_is_the_slot():
    near = reference([0.0, 10.05, 20.0], (0.0, 10.0, 0.0), approach_speed=0.12, approach_taper=0.0)
    slot = reference([0.0, 10.05, 20.0], (0.0, 10.0, 0.0))
    assert np.allclose(near.position[1:], slot.position[1:])


def test_taper_eases_off_before_the_slot():
    ref = reference([0.0, 20.0, 20.0], (0.0, 10.0, 0.0), approach_speed=0.5, approach_taper=10.0)
    slot = reference([0.0, 20.0, 20.0], (0.0, 10.0, 0.0))
    gap = np.linalg.norm(ref.position - slot.position, axis=1)
    closing = -np.diff(gap)
    assert closing[0] == pytest.approx(0.5)  # linear at first: 10 m - 5 m of tail
    assert np.all(closing[-10:] < 0.1) and np.all(closing > 0)  # then exponential, slower and slower


def test_clearance_goes_round_astern_of_the_leader():
    # an exchange of sides: the straight line passes through the leader (at the origin of its frame)
    straight = reference([0.0, 10.0, 20.0], (0.0, -10.0, 0.0), approach_speed=0.5)
    round_ = reference([0.0, 10.0, 20.0], (0.0, -10.0, 0.0), approach_speed=0.5, approach_clearance=6.0)
    leader = leader_plan().sample(np.arange(41.0))[:, 0:3]
    assert np.min(np.linalg.norm((straight.position - leader)[:, 0:2], axis=1)) < 1.0
    rel = round_.position - leader
    assert np.min(np.linalg.norm(rel[:, 0:2], axis=1)) >= 6.0 * np.sqrt(0.5) - 1e-9  # chords of the detour
    k = int(np.argmin(np.abs(rel[:, 1])))
    assert rel[k, 0] == pytest.approx(-6.0, abs=0.3)  # it crosses the leader's track 6 m astern


def test_config_rejects_a_negative_approach():
    with pytest.raises(ValueError, match=r"Approach: speed: expected >= 0"):
        Approach(speed=-0.1)
    with pytest.raises(ValueError, match=r"MpcConfig: approach.speed: expected >= 0"):
        MpcConfig(approach={"speed": -0.1})


def _paper_speed_case2(approach: bool) -> dict:
    data = tomllib.loads(resources.scenario("case2-paper-speed").read_text())
    data["duration"] = 300.0  # the first phase: start 20 m out, hold 10 m abeam; no exchange
    for v in data["vehicles"]:
        if v["role"] == "follower" and not approach:
            for key in ("speed", "taper", "clearance"):
                v["mpc"]["approach"].pop(key, None)
    return data


@pytest.mark.parametrize("approach", [True, False])
def test_paper_speed_first_phase_settles_with_the_approach(approach):
    sc = load_scenario(_paper_speed_case2(approach))
    log = Simulation(sc).run()
    leader = log.states("auv0")
    worst = 0.0
    for follower in ("auv1", "auv2"):
        errors = formation_errors(log.times, leader, log.states(follower), sc.schedule, follower)
        worst = max(worst, float(np.max(steady_state_error(log.times, errors, 0.0, 300.0))))
    if approach:
        assert worst <= 0.1
    else:  # the slot asked for at once: the follower overshoots and does not recover (measured: metres)
        assert worst > 1.0


def _paper_speed_case1(relinearise_every: int) -> dict:
    data = tomllib.loads(resources.scenario("case1-paper-speed").read_text())
    data["duration"] = 300.0  # the straight part: start 20 m out, hold 10 m astern and abeam
    for v in data["vehicles"]:
        if v["role"] == "follower":
            v["mpc"]["relinearise_every"] = relinearise_every
            # the current estimate alone, so that this measures the linearisation: with the body-fixed force
            # estimate as well, auv2 settles without re-linearisation too (measured: 0.091 m)
            v["mpc"]["estimate_force"] = False
    return data


@pytest.mark.parametrize("relinearise_every", [5, 0])
def test_paper_speed_case1_auv2_turns_back_when_relinearised(relinearise_every):
    # auv2 (slot astern on the port side) overshoots at about 35 degrees when the body dynamics are linearised
    # only at the current state: the MPC overrates the rudder of a vehicle slowing at minimum rpm
    sc = load_scenario(_paper_speed_case1(relinearise_every))
    log = Simulation(sc).run()
    errors = formation_errors(log.times, log.states("auv0"), log.states("auv2"), sc.schedule, "auv2")
    worst = float(np.max(steady_state_error(log.times, errors, 0.0, 300.0)))
    if relinearise_every:
        assert worst <= 0.1
    else:  # measured: 12.5 m
        assert worst > 5.0
