"""What a vehicle knows of the others from their acoustic packets (vehicles/peers.py)."""

import numpy as np
import pytest

from vehicles.control.leader import LeaderController, LeaderProgram
from vehicles.control.reference import Plan
from vehicles.formation import FormationSchedule, Phase
from vehicles.link import AcousticLink, LinkConfig
from vehicles.models import get_model, make_env
from vehicles.models.dynamics import rollout
from vehicles.packets import LEADER, STATE, CompactState, PacketError
from vehicles.peers import STATE_LAYOUT, LeaderReplica, Peers, leader_layout, start_packet

REMUS = get_model("remus100")
TS = 1.0
PROGRAM = LeaderProgram((0.0, 100.0), ((896.0, 0.0, 0.0), (896.0, np.radians(4.0), 0.0)))
SCHEDULE = FormationSchedule((Phase(0.0, {"auv1": (-10.0, 10.0, 0.0), "auv2": (-10.0, -10.0, 0.0)}),
                              Phase(60.0, {"auv1": (-10.0, -10.0, 0.0), "auv2": (-10.0, 10.0, 0.0)})))
OTHER = FormationSchedule((Phase(0.0, {"auv1": (0.0, 20.0, 0.0), "auv2": (0.0, -20.0, 0.0)}),))


def _peers(vid="auv1", schedules=(SCHEDULE, OTHER), config=LinkConfig(kind="acoustic")):
    link = AcousticLink(config, TS, "auv0", ["auv1", "auv2"])
    replica = LeaderReplica(REMUS, TS, 40, PROGRAM)
    neighbours = ["auv1"] if vid == "auv2" else ["auv2"]
    return Peers(vid, link, config, TS, "auv0", leader_layout(REMUS), replica, neighbours, schedules)


def _leader_states(current, seconds=40, yaw_moment=0.0, program=PROGRAM):
    """A leader's true states each second: its model under its program, in a uniform current, with a body-fixed
    yaw moment its model does not have (a hull or fins that differ from it)."""
    x0 = REMUS.initial_state([0, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0.0, 0.0])
    inputs = np.array([program.at(float(k)) for k in range(seconds)])
    envs = np.tile(make_env(current, tau_ext=(0, 0, 0, 0, 0, yaw_moment)), (seconds, 1))
    return rollout(REMUS.model_id, x0, inputs, envs, REMUS.params, TS, 0.25)


def _packet(peers, k, x):
    return peers.own_packet(LEADER, k, x, np.array(PROGRAM.at(float(k))), 0)


def test_a_packet_rebuilds_the_leaders_own_plan_to_within_centimetres_over_the_horizon():
    x = _leader_states(np.zeros(3), 11)[10]
    leader = LeaderController(REMUS, PROGRAM, TS, 40, estimate_current=False)
    own = leader.plan(10.0, x)
    peers = _peers()
    peers.hear("auv0", 10, _packet(peers, 10, x))
    rebuilt = peers.leader_plan(10.0)
    assert rebuilt.times[0] == 10.0 and rebuilt.times[-1] >= 50.0
    gap = np.linalg.norm(rebuilt.sample(own.times)[:, 0:3] - own.eta[:, 0:3], axis=1)
    assert gap.max() < 0.05  # the packet's resolution (cm, mm/s; p and q not carried), over 40 s
    assert rebuilt.spread[0] == 0.0 and rebuilt.spread[-1] == pytest.approx(0.05 * (rebuilt.times[-1] - 10.0))


def test_the_current_the_leader_is_predicted_in_is_learnt_from_its_packets():
    current = np.array([0.05, 0.1, 0.0])
    states = _leader_states(current)
    peers = _peers()
    for k in range(0, 40, 4):
        peers.hear("auv0", k, _packet(peers, k, states[k]))
    # to within what centimetre positions 4 s apart can tell: a current's error shows in a miss only as the model
    # forgets the velocity the packet gave it
    assert np.abs(peers.leader_current[0:2] - current[0:2]).max() < 0.015
    plan = peers.leader_plan(36.0)
    assert np.linalg.norm(plan.sample(np.array([39.0]))[0, 0:3] - states[39][0:3]) < 0.02


def test_a_leader_that_turns_otherwise_than_its_model_is_predicted_by_the_moment_learnt_from_its_packets():
    turning = LeaderProgram((0.0,), ((896.0, np.radians(4.0), 0.0),))
    states = _leader_states(np.array([0.0, 0.1, 0.0]), 90, yaw_moment=-3.0, program=turning)  # turns less
    link = AcousticLink(LinkConfig(kind="acoustic"), TS, "auv0", ["auv1", "auv2"])
    peers = Peers("auv1", link, LinkConfig(kind="acoustic"), TS, "auv0", leader_layout(REMUS),
                  LeaderReplica(REMUS, TS, 40, turning), ["auv2"], (SCHEDULE,))
    for k in range(0, 80, 4):
        peers.hear("auv0", k, peers.own_packet(LEADER, k, states[k], np.array(turning.at(float(k))), 0))
    assert peers.leader_moment == pytest.approx(-3.0, abs=0.3)
    plan = peers.leader_plan(76.0)
    miss = [np.linalg.norm(plan.sample(np.array([float(t)]))[0, 0:3] - states[t][0:3]) for t in (80, 89)]
    assert max(miss) < 0.1  # 4 and 13 s ahead in the turn
    blind = Peers("auv1", link, LinkConfig(kind="acoustic"), TS, "auv0", leader_layout(REMUS),
                  LeaderReplica(REMUS, TS, 40, turning), ["auv2"], (SCHEDULE,))
    blind.hear("auv0", 76, blind.own_packet(LEADER, 76, states[76], np.array(turning.at(76.0)), 0))
    off = np.linalg.norm(blind.leader_plan(76.0).sample(np.array([89.0]))[0, 0:3] - states[89][0:3])
    assert off > 5 * max(miss)  # without it, the model's tighter turn


def test_a_change_of_inputs_teaches_nothing_of_the_current():
    states = _leader_states(np.zeros(3), 110)
    peers = _peers()
    peers.hear("auv0", 96, _packet(peers, 96, states[96]))
    peers.hear("auv0", 100, _packet(peers, 100, states[100]))  # the rudder changes at 100 s
    assert np.array_equal(peers.leader_current, np.zeros(3))


def test_packets_older_than_the_one_held_change_nothing_and_a_wrong_tick_is_refused():
    states = _leader_states(np.zeros(3))
    peers = _peers()
    peers.hear("auv0", 8, _packet(peers, 8, states[8]))
    assert peers.hear("auv0", 4, _packet(peers, 4, states[4])) is None
    assert peers.heard["auv0"].state.k == 8 and peers.age("auv0", 10.0) == 2.0
    with pytest.raises(PacketError, match="says tick 12, sent at tick 16"):
        peers.hear("auv0", 16, _packet(peers, 12, states[12]))
    with pytest.raises(PacketError, match="26 bytes"):  # a leader's packet in a follower's name
        peers.hear("auv2", 16, peers.own_packet(LEADER, 16, states[16], np.array(PROGRAM.at(16.0)), 0))
    with pytest.raises(PacketError, match="kind 2, expected 1"):  # and a follower's in the leader's
        peers.hear("auv0", 16, STATE_LAYOUT.encode(CompactState(STATE, 16, states[16][0:6], states[16][6:12],
                                                                np.zeros(0))) + bytes(6))


def test_a_newer_formation_named_by_the_leader_is_taken_and_an_older_or_unknown_one_refused():
    states = _leader_states(np.zeros(3))
    leader, follower = _peers("auv0"), _peers()
    leader.formation_index, leader.formation_seq = 1, 1
    follower.hear("auv0", 4, _packet(leader, 4, states[4]))
    assert follower.formation_news() == (1, 1)
    assert follower.take_formation(1, 1) is OTHER and follower.formation_seq == 1
    assert follower.formation_news() is None  # heard again: nothing new
    leader.formation_seq = 0 + 16  # 16 back on the wire as 0: behind the 1 held
    follower.hear("auv0", 8, _packet(leader, 8, states[8]))
    with pytest.raises(PacketError, match="behind"):
        follower.formation_news()
    leader.formation_index, leader.formation_seq = 1, 2
    lonely = _peers(schedules=(SCHEDULE,))
    lonely.hear("auv0", 12, _packet(leader, 12, states[12]))
    with pytest.raises(PacketError, match="preloaded set has 1"):
        lonely.formation_news()


def test_a_neighbour_is_predicted_closing_on_its_slot_over_tens_of_seconds_after_a_phase_change():
    x0 = REMUS.initial_state([0, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0.0, 0.0])
    leader = Plan.from_state(50.0, x0[0:6] + [75.0, 0, 0, 0, 0, 0], x0[6:12], 200.0, TS)
    slot_before = SCHEDULE.desired_position("auv1", 56.0, leader.sample(np.array([56.0]))[0])
    neighbour = REMUS.initial_state([*slot_before, 0, 0, 0], [1.5, 0, 0, 0, 0, 0])  # in its slot, as the leader
    peers = _peers("auv2")
    peers.hear("auv1", 56, peers.own_packet(STATE, 56, neighbour, np.zeros(0), 0))
    (plan,) = peers.neighbour_plans(60.0, 40, leader, SCHEDULE)
    east = plan.sample(np.array([60.0, 80.0, 100.0]))[:, 1]
    moved = [20.0 * (1 - np.exp(-s / 12.0)) for s in (1.0, 21.0)]  # the sides swap at 60 s: a second of it by
    assert east[0] == pytest.approx(10.0 - moved[0], abs=0.05)  # the first sample, 83 % of the way 20 s on
    assert east[1] == pytest.approx(10.0 - moved[1], abs=0.05)
    assert plan.clearance == pytest.approx(0.8 * 4.0)  # the packet is 4 s old, the neighbour has the right of way
    mine = _peers("auv1")
    mine.hear("auv2", 56, mine.own_packet(STATE, 56, REMUS.initial_state(
        [*SCHEDULE.desired_position("auv2", 56.0, leader.sample(np.array([56.0]))[0]), 0, 0, 0],
        [1.5, 0, 0, 0, 0, 0]), np.zeros(0), 0))
    (given_way,) = mine.neighbour_plans(60.0, 40, leader, SCHEDULE)
    assert given_way.clearance == 0.0  # auv1 has the right of way: auv2 keeps clear of it, not it of auv2
    settled = _peers("auv2")
    settled.hear("auv1", 36, settled.own_packet(STATE, 36, REMUS.initial_state(
        [*SCHEDULE.desired_position("auv1", 36.0, leader.sample(np.array([36.0]))[0]), 0, 0, 0],
        [1.5, 0, 0, 0, 0, 0]), np.zeros(0), 0))
    (calm,) = settled.neighbour_plans(40.0, 15, leader, SCHEDULE)  # in its slot, no change of phase ahead: no
    assert calm.clearance < 0.01  # room kept beyond the separation, however old its packet
    (held,) = peers.neighbour_plans(60.0, 40, None, SCHEDULE)  # no leader known: its motion held
    assert held.sample(np.array([64.0]))[0, 0] == pytest.approx(slot_before[0] + 1.5 * 8.0, abs=0.01)


def test_a_neighbour_keeps_for_a_while_the_manoeuvre_its_packet_shows():
    x0 = REMUS.initial_state([0, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896.0, 0.0, 0.0])
    leader = Plan.from_state(0.0, x0[0:6], x0[6:12], 200.0, TS)
    slot = SCHEDULE.desired_position("auv1", 10.0, leader.sample(np.array([10.0]))[0])
    pitch = -0.3  # nose down: diving at 1.5 sin(0.3) = 0.44 m/s, which the schedule does not ask
    diving = REMUS.initial_state([*slot, 0, pitch, 0], [1.5, 0, 0, 0, 0, 0])
    peers = _peers("auv2")
    peers.hear("auv1", 10, peers.own_packet(STATE, 10, diving, np.zeros(0), 0))
    (plan,) = peers.neighbour_plans(10.0, 40, leader, SCHEDULE)
    down = plan.sample(np.array([10.0, 15.0, 50.0]))[:, 2] - 20.0
    rate = 1.5 * np.sin(0.3)
    assert down[0] == pytest.approx(0.0, abs=0.03)
    assert rate * 5.0 * (1 - np.exp(-1.0)) * 0.7 < down[1] < rate * 5.0  # the dive goes on, fading over 5 s
    assert 0.0 < down[2] < 0.5 * down[1]  # and its slot brings it back


def test_before_any_packet_a_vehicle_knows_the_others_where_the_scenario_starts_them():
    x0 = REMUS.initial_state([5, 6, 20, 0, 0, 0.5], [1.5, 0, 0, 0.1, 0.1, 0.01], [896.0, 0.0, 0.0])
    s = start_packet(LEADER, 0, x0, np.array([896.0, 0.0, 0.0]))
    assert np.array_equal(s.eta, x0[0:6]) and s.nu[3] == s.nu[4] == 0.0 and s.nu[5] == 0.01
    peers = _peers()
    peers.know("auv0", s)
    assert peers.age("auv0", 7.0) == 7.0 and peers.leader_plan(0.0).times[0] == 0.0
    assert _peers().leader_plan(0.0) is None and _peers().age("auv0", 3.0) == np.inf


def test_a_state_beyond_what_a_packet_carries_is_refused_not_wrapped():
    x = REMUS.initial_state([90_000.0, 0, 20, 0, 0, 0])
    with pytest.raises(PacketError, match="north"):
        _peers("auv0").own_packet(LEADER, 1, x, np.array(PROGRAM.at(1.0)), 0)
    assert isinstance(CompactState(STATE, 0, np.zeros(6), np.zeros(6), np.zeros(0)), CompactState)
