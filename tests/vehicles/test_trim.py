"""The slot trim: integral action on the formation error that a follower measures (vehicles/control/trim.py)."""

from __future__ import annotations

import dataclasses
import math

import msgspec
import numpy as np
import pytest

from fleet import resources
from fleet.simulation import Simulation
from vehicles.control.reference import Plan, follower_reference
from vehicles.control.trim import SlotTrim, TrimSettings
from vehicles.formation import FormationSchedule, Phase
from vehicles.metrics import formation_errors
from vehicles.scenario import load_scenario_file

SCHEDULE = FormationSchedule((Phase(0.0, {"f": (-10.0, 5.0, 0.0)}),))
LEADER_EAST = np.array([0.0, 0.0, 20.0, 0.0, 0.0, math.pi / 2])  # heading east: surge is east, sway is south


def test_off_by_default_it_never_moves():
    trim = SlotTrim(TrimSettings(), ts=1.0)
    trim.update(SCHEDULE, "f", 0.0, np.array([1.0, 1.0, 21.0]), LEADER_EAST)
    assert not trim.on and np.all(trim.shift == 0.0)


def settled(settings: TrimSettings, ts: float = 1.0) -> SlotTrim:
    """A trim whose follower has come onto its slot of SCHEDULE (where it learns nothing: no error)."""
    trim = SlotTrim(settings, ts)
    trim.update(SCHEDULE, "f", 0.0, SCHEDULE.desired_position("f", 0.0, LEADER_EAST), LEADER_EAST)
    assert np.all(trim.shift == 0.0)
    return trim


def test_it_moves_against_the_error_in_the_leaders_frame_by_ts_over_its_time_constant():
    trim = settled(TrimSettings(time_constant=20.0), ts=2.0)
    slot = SCHEDULE.desired_position("f", 0.0, LEADER_EAST)  # 10 m west of the leader, 5 m south
    ahead_and_port = slot + np.array([0.5, 1.0, -0.2])  # north: port of an eastbound leader; east: ahead; up
    trim.update(SCHEDULE, "f", 0.0, ahead_and_port, LEADER_EAST)
    np.testing.assert_allclose(trim.shift, -0.1 * np.array([1.0, -0.5, -0.2]), atol=1e-12)


def test_a_new_slot_learns_only_once_the_follower_has_first_come_within_settle_of_it():
    trim = SlotTrim(TrimSettings(time_constant=10.0, settle=0.3), ts=1.0)
    slot = SCHEDULE.desired_position("f", 0.0, LEADER_EAST)
    for error in (1.5, 0.8, 0.4):  # the approach: a transient, learnt from nothing
        trim.update(SCHEDULE, "f", 0.0, slot + [0.0, 0.0, error], LEADER_EAST)
    assert np.all(trim.shift == 0.0)
    trim.update(SCHEDULE, "f", 0.0, slot + [0.0, 0.0, 0.2], LEADER_EAST)  # there: it learns from now on
    trim.update(SCHEDULE, "f", 0.0, slot + [0.0, 0.0, 1.0], LEADER_EAST)
    np.testing.assert_allclose(trim.shift, [0.0, 0.0, -0.12], atol=1e-12)


@pytest.mark.parametrize("error", [np.array([2.5, 0.0, 0.0]), np.array([0.0, 0.0, -3.0]), np.array([np.nan, 0, 0])])
def test_an_error_beyond_the_gate_or_not_finite_teaches_nothing(error):
    trim = settled(TrimSettings(time_constant=10.0, gate=2.0))
    trim.update(SCHEDULE, "f", 0.0, SCHEDULE.desired_position("f", 0.0, LEADER_EAST) + error, LEADER_EAST)
    assert np.all(trim.shift == 0.0)


def test_the_shift_is_bounded_per_axis_and_reset_clears_it():
    trim = settled(TrimSettings(time_constant=1.0, max_offset=0.3))
    for _ in range(5):
        trim.update(SCHEDULE, "f", 0.0, SCHEDULE.desired_position("f", 0.0, LEADER_EAST) + [0.0, 1.5, 0.0],
                    LEADER_EAST)
    np.testing.assert_allclose(trim.shift, [-0.3, 0.0, 0.0], atol=1e-12)  # east: ahead of an eastbound leader
    trim.reset()
    assert np.all(trim.shift == 0.0)


def test_settings_out_of_range_are_refused_by_name():
    with pytest.raises(ValueError, match="time_constant: expected >= 0"):
        TrimSettings(time_constant=-1.0)
    with pytest.raises(ValueError, match="gate: expected > 0"):
        TrimSettings(gate=0.0)


def test_the_reference_is_the_slot_shifted_in_the_leaders_level_frame():
    plan = Plan.from_state(0.0, LEADER_EAST, np.array([1.5, 0, 0, 0, 0, 0]), 10.0, 1.0)
    plain = follower_reference(SCHEDULE, "f", plan, 0.0, 1.0, 10, np.zeros(3))
    shifted = follower_reference(SCHEDULE, "f", plan, 0.0, 1.0, 10, np.zeros(3), trim=np.array([0.4, 0.2, -0.1]))
    np.testing.assert_allclose(shifted.position - plain.position, np.tile([-0.2, 0.4, -0.1], (11, 1)), atol=1e-12)


def _turn_sway_error(time_constant: float) -> float:
    """case1-realistic's auv1, mean sway error over the last 50 s of its first turn (true states)."""
    scenario, _ = load_scenario_file(resources.scenario("case1-realistic"))
    vehicles = []
    for spec in scenario.vehicles:
        if spec.id == "auv1":
            mpc = msgspec.structs.replace(spec.mpc, trim=TrimSettings(time_constant=time_constant))
            spec = dataclasses.replace(spec, mpc=mpc)
        vehicles.append(spec)
    scenario = dataclasses.replace(scenario, vehicles=tuple(vehicles), duration=500.0)
    log = Simulation(scenario).run()
    errors = formation_errors(log.times, log.states("auv0")[:, 0:6], log.states("auv1")[:, 0:6], scenario.schedule,
                              "auv1")
    return float(np.mean(errors[log.times >= 450.0, 1]))


def test_in_a_realistic_turn_it_takes_out_what_the_estimator_leaves():
    without, with_trim = _turn_sway_error(0.0), _turn_sway_error(30.0)
    assert abs(without) > 0.2  # a follower on its navigation estimate, its plant off its model, holds off its slot
    assert abs(with_trim) < 0.5 * abs(without) and abs(with_trim) < 0.15


def test_each_phase_of_the_formation_starts_without_a_shift():
    schedule = FormationSchedule((Phase(0.0, {"f": (-10.0, 5.0, 0.0)}), Phase(100.0, {"f": (-10.0, -5.0, 0.0)})))
    trim = SlotTrim(TrimSettings(time_constant=10.0), ts=1.0)
    off_slot = schedule.desired_position("f", 50.0, LEADER_EAST) + [0.0, 0.0, 0.25]  # 0.25 m deep
    trim.update(schedule, "f", 50.0, off_slot, LEADER_EAST)
    trim.update(schedule, "f", 51.0, off_slot, LEADER_EAST)
    np.testing.assert_allclose(trim.shift, [0.0, 0.0, -0.05], atol=1e-12)
    near_new_slot = schedule.desired_position("f", 100.0, LEADER_EAST) + [0.0, 0.0, 0.5]
    trim.update(schedule, "f", 100.0, near_new_slot, LEADER_EAST)  # not settled there yet: nothing learnt
    np.testing.assert_allclose(trim.shift, 0.0, atol=1e-12)
