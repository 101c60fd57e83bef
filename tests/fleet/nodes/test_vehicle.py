"""A vehicle's protocol, through the vehicle node's public methods: no Zenoh, no processes, milliseconds."""

import logging

import numpy as np
import pytest

from fleet.backend import SimBackend
from fleet.messages import decode, encode, encode_clock, encode_formation, encode_formation_request
from fleet.nodes.vehicle import FUTURE_SLACK, VehicleNode
from tests.fleet.runs import CASE1
from vehicles.control.mpc import ControlOutput
from vehicles.control.reference import Plan
from vehicles.formation import FormationSchedule
from vehicles.scenario import load_scenario_file

SCENARIO, _ = load_scenario_file(CASE1)
STILL = {vid: np.zeros(12) for vid in ("auv0", "auv1", "auv2")}


def node_of(vid, backend=None, realtime=False):
    spec = SCENARIO.vehicle(vid)
    return VehicleNode(SCENARIO, vid, backend or SimBackend(spec.model, spec.x0, SCENARIO.dt), realtime=realtime)


def clock(k, t=None, rows=STILL, plans=None):
    return decode(encode_clock(k, float(k) if t is None else t, rows, plans), "clock")


def plan_message(vid, k):
    plan = Plan.from_state(float(k), np.array([float(k), 0.0, 20.0, 0.0, 0.0, 0.0]), np.zeros(6), 40.0, 1.0)
    return decode(encode("plan", id=vid, k=k, t=float(k), times=plan.times, eta=plan.eta, nu=plan.nu), "plan")


def sent(messages, kind):
    return [decode(m.payload, kind) for m in messages if m.kind == kind]


def test_a_tick_sends_its_plan_then_its_tick_with_the_state_of_the_next_tick():
    node = node_of("auv0")
    assert decode(node.ready().payload, "tick")["parts"]["state"]["k"] == 0
    c = clock(0)
    assert node.accept_clock(c)
    opening = node.opening(c)
    assert [m.kind for m in opening] == ["formation", "plan"]  # the leader's schedule, then its first plan
    assert node.opening(c) == []  # once
    out = node.tick(c)
    assert [m.kind for m in out] == ["plan", "tick"]
    tick = sent(out, "tick")[0]
    assert tick["plan_k"] == 1 and tick["parts"]["cmd"]["k"] == 0 and tick["parts"]["state"]["k"] == 1
    assert tick["parts"]["status"]["status"] == "solved" and node.rejects.total == 0


class Recording(SimBackend):
    """The simulated vehicle, keeping every command and environment it was given."""

    def __init__(self, vid):
        spec = SCENARIO.vehicle(vid)
        super().__init__(spec.model, spec.x0, SCENARIO.dt)
        self.applied, self.envs = [], []

    def apply(self, u, env, period):
        self.applied.append(np.array(u))
        self.envs.append(np.array(env))
        return super().apply(u, env, period)


def test_a_vehicle_takes_its_own_row_of_the_clock_and_still_water_when_the_clock_names_it_not():
    backend = Recording("auv0")
    node = node_of("auv0", backend)
    rows = {"auv0": np.arange(12.0) * 0.01, "auv1": np.full(12, 0.5), "auv2": np.zeros(12)}
    for k, c in enumerate((clock(0, rows=rows), clock(1, rows={"auv1": np.ones(12), "auv2": np.ones(12)}),
                           decode(encode("clock", k=2, t=2.0), "clock"))):
        assert node.accept_clock(c)
        node.opening(c)
        node.tick(c)
    assert np.array_equal(backend.envs[0], np.arange(12.0) * 0.01)
    assert np.array_equal(backend.envs[1], np.zeros(12)) and np.array_equal(backend.envs[2], np.zeros(12))
    assert node.rejects.as_dict() == {"clock": {"value": 2}}  # both counted: never another's row


class FailingLink:
    """A backend whose apply fails as a broken hardware link can (pymavlink raised AttributeError on a lost TCP
    socket): the vehicle must go on, with its last state, not die."""

    simulated = False
    faults = ()
    fault_ages: dict = {}
    status_text = "ok"
    reachable = (np.array([0.0, -0.5, -0.5]), np.array([600.0, 0.5, 0.5]))  # less than the REMUS 100's

    def __init__(self, x0):
        self.x0 = np.array(x0, dtype=float)
        self.calls = 0

    def state(self):
        return self.x0.copy()

    def apply(self, command, env, period):
        self.calls += 1
        raise AttributeError("'NoneType' object has no attribute 'connect'")

    def close(self):
        pass


def test_a_backend_that_raises_does_not_end_the_vehicle(caplog):
    backend = FailingLink(SCENARIO.vehicle("auv0").x0)
    node = node_of("auv0", backend)
    with caplog.at_level(logging.ERROR):
        for k in range(3):
            c = clock(k)
            assert node.accept_clock(c)
            node.opening(c)
            parts = sent(node.tick(c), "tick")[0]["parts"]
            last, status = parts["state"], parts["status"]
    assert backend.calls == 3 and "the backend failed (AttributeError" in caplog.text
    assert last["k"] == 3 and np.array_equal(last["eta"], backend.x0[0:6])  # it went on, with the state it had
    assert status["status"] == "backend_failed" and node.backend_failures == 3  # and said so


def test_a_faulted_backend_says_so_in_the_status_by_stable_codes_and_marks_its_state_stale():
    backend = FailingLink(SCENARIO.vehicle("auv1").x0)
    backend.faults, backend.status_text = ("heartbeat", "telemetry"), "no vehicle heartbeat for 2.1 s; ..."
    backend.fault_ages = {"heartbeat": 2.1, "telemetry": 0.4}
    node = node_of("auv1", backend)
    parts = sent(serve(node, 0), "tick")[0]["parts"]
    assert parts["status"]["status"] == "bridge:heartbeat,telemetry"  # the same key whatever the ages
    assert parts["state"]["faults"] == {"heartbeat": 2.1, "telemetry": 0.4}  # the state it measured, and its ages


def test_a_clock_out_of_sequence_is_refused_and_counted():
    node = node_of("auv0")
    assert node.accept_clock(clock(0))
    assert not node.accept_clock(clock(1_000_000))  # from far ahead
    assert not node.accept_clock(clock(1, 7.0))  # the right tick at the wrong time
    assert not node.accept_clock(clock(0))  # again
    assert node.accept_clock(clock(1))
    assert node.rejects.as_dict() == {"clock": {"value": 3}}


def test_in_real_time_a_later_clock_is_taken_but_not_one_from_the_future():
    node = node_of("auv0", realtime=True)
    assert node.accept_clock(clock(0), since_ready=0.0)
    assert not node.accept_clock(clock(2**40), since_ready=0.0)  # taken, it would make every true tick look old
    assert not node.accept_clock(clock(FUTURE_SLACK + 1), since_ready=0.0)  # more periods than have passed
    assert node.accept_clock(clock(FUTURE_SLACK), since_ready=0.0)  # within the slack
    assert node.accept_clock(clock(5), since_ready=6.0)  # the supervisor stalled; then a burst of clocks
    assert node.accept_clock(clock(8), since_ready=6.0)  # the newest of the burst
    assert node.accept_clock(clock(17), since_ready=16.0)  # and on: a stall never locks the vehicle out
    assert node.rejects.as_dict() == {"clock": {"value": 2}}


def all_at(offset, followers=SCENARIO.schedule.followers):
    """A one-phase schedule with offset(vid) for each of ``followers``."""
    return FormationSchedule.from_dict({**SCENARIO.schedule.to_dict(), "phases": [
        {"t": 0.0, "offsets": {vid: offset(vid) for vid in followers}}]})


def formation(schedule, seq):
    return decode(encode_formation(schedule, seq), "formation")


def serve(node, k):
    """Tick k with every plan it needs from the leader's and the neighbours' (plans of tick k)."""
    c = clock(k)
    assert node.accept_clock(c)
    out = node.opening(c)
    for src in node.plan_sources:
        node.hear_plan(plan_message(src, k))
    return out + node.tick(c)


def test_a_formation_for_other_followers_is_refused_once_and_the_follower_flies_on():
    node = node_of("auv1")
    node.hear_formation(formation(all_at(lambda vid: [0.0, 5.0, 0.0], followers=["zz"]), 1))
    out = serve(node, 0)
    assert node.agent.schedule is SCENARIO.schedule and node.formation_seq == 0
    assert node.rejects.as_dict() == {"formation": {"value": 1}}
    assert np.all(np.isfinite(sent(out, "tick")[0]["parts"]["cmd"]["u"]))  # its controller steps on
    good = all_at(lambda vid: [-5.0, 12.0, 0.0])
    node.hear_formation(formation(good, 1))  # the leader's own, with the same seq: taken
    serve(node, 1)
    assert node.formation_seq == 1 and node.agent.schedule.to_dict() == good.to_dict()


def test_the_schedule_in_force_announced_again_changes_nothing_and_a_replay_is_refused():
    node = node_of("auv1")
    node.hear_formation(formation(SCENARIO.schedule, 0))  # the leader's first announcement
    serve(node, 0)
    assert node.rejects.total == 0
    wider = all_at(lambda vid: [-5.0, 12.0, 0.0])
    node.hear_formation(formation(wider, 1))
    serve(node, 1)
    node.hear_formation(formation(SCENARIO.schedule, 0))  # an old one again
    serve(node, 2)
    assert node.formation_seq == 1 and node.agent.schedule.to_dict() == wider.to_dict()
    assert node.rejects.as_dict() == {"formation": {"value": 1}}


def test_the_leader_announces_one_schedule_a_tick_however_many_requests_came():
    node = node_of("auv0")
    requests = [all_at(lambda vid, i=i: [-5.0 - i, 12.0, 0.0]) for i in range(6)]
    for schedule in requests:  # more than a follower holds
        node.hear_formation_request(decode(encode_formation_request(schedule), "formation_request"))
    out = serve(node, 0)
    announced = sent(out, "formation")
    assert [m["seq"] for m in announced] == [0, 1]  # the first tick's announcement, then the change
    assert node.formation_seq == 1 and node.agent.schedule.to_dict() == requests[-1].to_dict()
    assert sent(serve(node, 1), "formation") == []


def test_a_replayed_formation_request_is_refused_by_its_senders_numbers():
    node = node_of("auv0")
    wider, other = all_at(lambda vid: [-5.0, 12.0, 0.0]), all_at(lambda vid: [-8.0, 15.0, 0.0])
    request = encode_formation_request(wider, "operator")
    node.hear_formation_request(decode(request, "formation_request"))
    serve(node, 0)
    assert node.formation_seq == 1
    node.hear_formation_request(decode(request, "formation_request"))  # the same bytes again
    node.hear_formation_request(decode(encode_formation_request(other, "operator", seq=5), "formation_request"))
    serve(node, 1)
    assert node.formation_seq == 1 and node.agent.schedule.to_dict() == wider.to_dict()
    assert node.rejects.as_dict() == {"formation_request": {"value": 2}}
    node.hear_formation_request(decode(encode_formation_request(other, "someone else", seq=5), "formation_request"))
    serve(node, 2)  # another sender's numbers are its own
    assert node.formation_seq == 2 and node.agent.schedule.to_dict() == other.to_dict()


def test_formations_held_are_taken_in_order():
    node = node_of("auv1")
    first, second = all_at(lambda vid: [-5.0, 12.0, 0.0]), all_at(lambda vid: [-8.0, 15.0, 0.0])
    node.hear_formation(formation(second, 2))  # both arrive before the follower looks (a slow tick)
    node.hear_formation(formation(first, 1))
    serve(node, 0)
    assert node.formation_seq == 2 and node.agent.schedule.to_dict() == second.to_dict()
    node.hear_formation(formation(all_at(lambda vid: [-9.0, 16.0, 0.0]), 3))  # and the next one after them
    serve(node, 1)
    assert node.formation_seq == 3 and node.rejects.total == 0


def test_a_formation_that_jumps_its_sequence_is_refused_and_the_leaders_next_one_taken():
    node = node_of("auv1")
    node.hear_formation(formation(all_at(lambda vid: [0.0, 40.0, 0.0]), 2**62))
    for k in range(3):
        serve(node, k)
    assert node.agent.schedule is SCENARIO.schedule and node.formation_seq == 0
    wider = all_at(lambda vid: [-5.0, 12.0 if vid == "auv1" else -12.0, 0.0])
    node.hear_formation(formation(wider, 1))  # the leader's next
    serve(node, 3)
    assert node.formation_seq == 1 and node.agent.schedule.to_dict() == wider.to_dict()
    assert node.rejects.as_dict() == {"formation": {"value": 1}}


def test_messages_a_vehicle_has_no_use_for_are_refused_and_counted():
    leader, follower = node_of("auv0"), node_of("auv1")
    leader.hear_plan(plan_message("auv1", 0))  # the leader uses no plans
    leader.hear_formation(formation(SCENARIO.schedule, 1))
    follower.hear_formation_request(decode(encode_formation_request(SCENARIO.schedule), "formation_request"))
    assert leader.rejects.as_dict() == {"plan": {"value": 1}, "formation": {"value": 1}}
    assert follower.rejects.as_dict() == {"formation_request": {"value": 1}}


def test_a_follower_uses_the_plans_the_clock_names_and_counts_one_it_cannot_have():
    node = node_of("auv1")
    assert node.plan_sources == ("auv0", "auv2")
    for k in (3, 4, 5):
        node.hear_plan(plan_message("auv0", k))
    node.hear_plan(plan_message("auv2", 1))  # auv2's plan has not changed since tick 1
    c = clock(5, plans={"auv0": 5, "auv1": 5, "auv2": 1})
    needed = node.plans_needed(c)
    assert needed == {"auv0": 5, "auv2": 1} and node.missing_plans(needed) == []
    assert node.missing_plans(node.plans_needed(clock(6, plans={"auv0": 6, "auv1": 5, "auv2": 1}))) == ["auv0"]
    node.last_k = 4  # the vehicle served tick 4
    assert node.accept_clock(c)
    node.tick(c)
    assert node.rejects.total == 0
    # a clock naming a plan of auv2 that is not held while a newer one is: it cannot come any more
    node.hear_plan(plan_message("auv2", 6))
    node.hear_plan(plan_message("auv0", 6))
    later = clock(6, plans={"auv0": 6, "auv1": 6, "auv2": 2})
    assert node.missing_plans(node.plans_needed(later)) == []
    assert node.accept_clock(later)
    node.tick(later)
    assert node.rejects.as_dict() == {"plan": {"value": 1}}
    assert "plan of tick 2 that the clock of tick 6 names is not held" in node.rejects.last


def test_a_follower_without_its_leaders_plan_holds_its_own_motion():
    """Real time, the leader's plan late: the follower's reference is its own motion, and its command is finite."""
    node = node_of("auv1", realtime=True)
    c = clock(0)
    assert node.accept_clock(c)
    node.opening(c)
    node.inputs_late()
    tick = sent(node.tick(c), "tick")[0]
    assert np.all(np.isfinite(tick["parts"]["cmd"]["u"])) and tick["parts"]["status"]["late_inputs"] == 1


@pytest.mark.parametrize("bad", [np.full(3, np.nan), np.array([1e9, 0.0, 0.0])])
def test_an_unusable_command_never_reaches_the_backend(bad, caplog):
    spec = SCENARIO.vehicle("auv0")
    backend = Recording("auv0")
    node = node_of("auv0", backend)
    node.agent.controller.step = lambda *args: ControlOutput(bad, "solved", "program")  # a controller gone wrong
    c = clock(0)
    node.accept_clock(c)
    node.opening(c)
    tick = sent(node.tick(c), "tick")[0]
    applied = backend.applied[-1]
    assert np.all(np.isfinite(applied)) and np.all(applied <= spec.model.input_upper)
    assert "unusable command" in caplog.text and node.unusable_commands == 1
    assert tick["parts"]["status"]["status"] == "unusable_command"
    assert np.array_equal(tick["parts"]["cmd"]["u"], applied)  # the command sent is the one applied


def test_the_leaders_formation_requests_are_all_taken_or_counted_however_many_came():
    node = node_of("auv0")
    good = all_at(lambda vid: [-5.0, 12.0, 0.0])
    node.hear_formation_request(decode(encode_formation_request(good), "formation_request"))
    wrong = all_at(lambda vid: [0.0, 5.0, 0.0], followers=["zz"])
    for _ in range(6):  # more than a follower holds of formations
        node.hear_formation_request(decode(encode_formation_request(wrong), "formation_request"))
    serve(node, 0)
    assert node.formation_seq == 1 and node.agent.schedule.to_dict() == good.to_dict()
    assert node.rejects.as_dict() == {"formation": {"value": 6}}


def test_a_replayed_or_copied_plan_is_refused_and_never_stands_for_a_newer_one():
    """Plans are held in the order of their ticks: an old one arriving last changes nothing the follower does."""
    def command(replays):
        node = node_of("auv1")
        for k in (4, 5):
            node.hear_plan(plan_message("auv0", k))
        node.hear_plan(plan_message("auv2", 5))
        for k in replays:
            node.hear_plan(plan_message("auv0", k))
        node.last_k = 4
        c = clock(5, plans={"auv0": 5, "auv1": 5, "auv2": 5})
        assert node.accept_clock(c)
        return sent(node.tick(c), "tick")[0]["parts"]["cmd"]["u"], node.rejects

    clean, none = command([])
    replayed, rejects = command([5, 2])  # a copy of the newest, then a replay of an older plan, arriving last
    assert none.total == 0 and rejects.as_dict() == {"plan": {"value": 2}}
    assert "plan of 'auv0' of tick 2, not newer than its plan of tick 5 already held" in rejects.last
    assert np.array_equal(replayed, clean)


def test_in_real_time_a_vehicle_that_fell_behind_integrates_every_period_it_missed():
    """A stall never makes the physics jump: each missed period is flown with the last command and sent as a tick
    whose status is ``missed``, so that the log's path has no gap."""
    node = node_of("auv0", realtime=True)
    spec = SCENARIO.vehicle("auv0")
    for k in (0, 1):
        c = clock(k)
        assert node.accept_clock(c, since_ready=k)
        node.opening(c)
        node.tick(c)
    command = node.last_command.copy()
    after_tick_1 = node.backend.state()
    late = clock(6)
    assert node.accept_clock(late, since_ready=6.0)  # ticks 2 to 5 passed over
    ticks = sent(node.tick(late), "tick")
    assert [t["parts"]["status"]["status"] for t in ticks[:4]] == ["missed"] * 4
    assert [t["parts"]["state"]["k"] for t in ticks] == [3, 4, 5, 6, 7]
    reference = SimBackend(spec.model, after_tick_1, SCENARIO.dt)
    for t in ticks[:4]:
        x = reference.apply(command, np.zeros(12), SCENARIO.ts)
        assert np.array_equal(t["parts"]["cmd"]["u"], command)
        assert np.array_equal(t["parts"]["state"]["eta"], x[0:6]) and np.array_equal(t["parts"]["state"]["nu"], x[6:12])
    assert node.missed_ticks == 4 and node.rejects.total == 0


def test_a_real_vehicle_that_fell_behind_is_not_integrated():
    backend = FailingLink(SCENARIO.vehicle("auv0").x0)
    node = node_of("auv0", backend=backend, realtime=True)
    for k in (0, 5):
        c = clock(k)
        assert node.accept_clock(c, since_ready=k)
        node.opening(c)
        node.tick(c)
    assert backend.calls == 2 and node.missed_ticks == 0


def test_a_vehicle_serves_only_clocks_of_its_run_that_name_its_own_process():
    from fleet.identity import Identity

    spec = SCENARIO.vehicle("auv1")
    node = VehicleNode(SCENARIO, "auv1", SimBackend(spec.model, spec.x0, SCENARIO.dt),
                       identity=Identity(None, "00112233445566ff"), instance="aaaaaaa1")

    def of(instance, **identity):
        return decode(encode_clock(0, 0.0, STILL, identity={"run": "0badc0de", "scenario": "00112233445566ff",
                                                            "instances": ["aaaaaaa0", instance, "aaaaaaa2"],
                                                            **identity}), "clock")

    assert not node.accept_clock(of("bbbbbbb1"))  # another process flies auv1: not this one's clock
    assert node.clocks_not_admitted == 1 and node.rejects.total == 0
    assert not node.accept_clock(of("aaaaaaa1", scenario="ffffffffffffffff"))  # another scenario's run
    assert node.rejects.as_dict() == {"clock": {"value": 1}} and "started with another file" in node.rejects.last
    assert node.accept_clock(of("aaaaaaa1"))
    assert node.identity.run == "0badc0de"  # a vehicle started by hand takes the run of its scenario's clock
    assert decode(node.ready().payload, "tick")["run"] == "0badc0de"


def test_a_restarted_vehicle_takes_over_at_the_fleets_tick_after_flying_the_periods_it_missed():
    from fleet.nodes.vehicle import Resume

    spec = SCENARIO.vehicle("auv1")
    x = spec.x0.copy()
    command = np.array([900.0, 0.0, 0.0])
    node = VehicleNode(SCENARIO, "auv1", SimBackend(spec.model, x, SCENARIO.dt),
                       resume=Resume(10, x, command, formation=decode(encode_formation(SCENARIO.schedule, 4),
                                                                      "formation")))
    assert node.formation_seq == 4  # the formation in force, with its number: the leader's next is 5
    assert decode(node.ready().payload, "tick")["parts"]["state"]["k"] == 10
    assert not node.accept_clock(clock(9))  # not before the tick it resumes at
    late = clock(13)
    assert node.accept_clock(late)  # the fleet flew on while it restarted
    node.opening(late)
    for src in node.plan_sources:
        node.hear_plan(plan_message(src, 13))
    ticks = sent(node.tick(late), "tick")
    assert [t["parts"]["status"]["status"] for t in ticks[:3]] == ["missed"] * 3
    assert [t["parts"]["state"]["k"] for t in ticks] == [11, 12, 13, 14]
    assert all(np.array_equal(t["parts"]["cmd"]["u"], command) for t in ticks[:3])
    assert node.accept_clock(clock(14)) and not node.accept_clock(clock(16))  # then in lockstep again


def test_a_real_vehicles_reachable_commands_bound_its_controller():
    backend = FailingLink(SCENARIO.vehicle("auv1").x0)
    node = node_of("auv1", backend)
    u = sent(serve(node, 0), "tick")[0]["parts"]["cmd"]["u"]
    lower, upper = backend.reachable
    assert np.all(u >= lower - 1e-9) and np.all(u <= upper + 1e-9), u
