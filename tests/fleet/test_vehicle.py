"""The vehicle process's own handling of what the supervisor sends, on a real session through a loopback router."""

import contextlib
import time

import numpy as np
import pytest

from fleet.messages import decode, encode, encode_clock
from fleet.session import client_config, free_loopback_endpoint, open_session, router_config
from fleet.vehicle import VehicleProcess
from tests.fleet.runs import CASE1
from vehicles.scenario import load_scenario_file


@contextlib.contextmanager
def case1_vehicle(vid, backend=None, options=None):
    """Case 1's vehicle ``vid`` on a real session through a loopback router: (process, session, scenario)."""
    scenario, _ = load_scenario_file(CASE1)
    endpoint = free_loopback_endpoint()
    with open_session(router_config(endpoint), "router"), open_session(client_config(endpoint), vid) as session:
        process = VehicleProcess(scenario, vid, session, options, backend=backend)
        try:
            yield process, session, scenario
        finally:
            process.close()


def test_a_vehicle_takes_its_own_row_of_the_clock_and_still_water_when_the_clock_names_it_not():
    with case1_vehicle("auv1") as (process, _, _):
        rows = {"auv0": np.full(12, 0.5), "auv1": np.arange(12.0), "auv2": np.zeros(12)}
        assert np.array_equal(process._env(decode(encode_clock(3, 3.0, rows), "clock")), np.arange(12.0))
        assert process.rejects.total == 0
        others = decode(encode_clock(4, 4.0, {"auv0": np.ones(12), "auv2": np.ones(12)}), "clock")
        assert np.array_equal(process._env(others), np.zeros(12))  # still water, never another's row
        bare = decode(encode("clock", k=5, t=5.0), "clock")
        assert np.array_equal(process._env(bare), np.zeros(12))
        assert process.rejects.as_dict() == {"clock": {"value": 2}}  # both counted


class _FailingLink:
    """A backend whose apply fails as a broken hardware link can (pymavlink raised AttributeError on a lost TCP
    socket): the vehicle must go on, with its last state, not die."""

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
    backend = _FailingLink(load_scenario_file(CASE1)[0].vehicle("auv0").x0)
    with case1_vehicle("auv0", backend) as (process, session, scenario):
        states = []
        sub = session.declare_subscriber(f"fleet/{scenario.fleet}/auv/auv0/tick",
                                         lambda s: states.append(s.payload.to_bytes()))
        try:
            for k in range(3):
                process.tick(decode(encode_clock(k, float(k), {"auv0": np.zeros(12)}), "clock"))
            assert backend.calls == 3
            assert "the backend failed (AttributeError" in caplog.text
            end = time.monotonic() + 5.0
            while len(states) < 3 and time.monotonic() < end:
                time.sleep(0.01)
            last = decode(states[-1], "tick")["parts"]["state"]  # it went on publishing, with the state it had
            assert last["k"] == 3 and np.array_equal(last["eta"], backend.x0[0:6])
        finally:
            sub.undeclare()


def test_a_backend_is_closed_when_the_vehicle_cannot_start():
    class _Armed(_FailingLink):
        closed = False

        def close(self):  # a bridge: neutral, then disarm
            self.closed = True

    scenario, _ = load_scenario_file(CASE1)
    backend = _Armed(scenario.vehicle("auv1").x0)
    endpoint = free_loopback_endpoint()
    with open_session(router_config(endpoint), "router"):
        session = open_session(client_config(endpoint), "auv1")
        session.close()  # every declaration now fails
        with pytest.raises(Exception):
            VehicleProcess(scenario, "auv1", session, backend=backend)
    assert backend.closed


def test_a_clock_out_of_sequence_is_refused_and_counted():
    def clock(k, t):
        return decode(encode_clock(k, t, {"auv0": np.zeros(12)}), "clock")

    with case1_vehicle("auv0") as (process, _, _):
        assert process._in_sequence(clock(0, 0.0))
        assert not process._in_sequence(clock(1_000_000, 1e6))  # from far ahead
        assert not process._in_sequence(clock(1, 7.0))  # the right tick at the wrong time
        assert not process._in_sequence(clock(0, 0.0))  # again
        assert process._in_sequence(clock(1, 1.0))
        assert process.rejects.as_dict() == {"clock": {"value": 3}}


def test_in_real_time_a_later_clock_is_taken_but_not_one_from_the_future():
    from fleet.vehicle import FUTURE_SLACK, VehicleOptions

    def clock(k):
        return decode(encode_clock(k, float(k), {"auv0": np.zeros(12)}), "clock")

    with case1_vehicle("auv0", options=VehicleOptions(clock="realtime")) as (process, _, _):
        assert process._in_sequence(clock(0))
        assert not process._in_sequence(clock(2**40))  # taken, it would have made every true tick look old
        assert not process._in_sequence(clock(FUTURE_SLACK + 1))  # more periods than have passed since it was ready
        assert process._in_sequence(clock(FUTURE_SLACK))  # within the slack
        process._ready_at -= 6.0  # six periods (ts = 1 s) later, the supervisor stalls; then a burst of clocks
        assert process._in_sequence(clock(5))
        assert process._in_sequence(clock(8))  # the newest of the burst, taken a moment after the first
        process._ready_at -= 10.0
        assert process._in_sequence(clock(17))  # and on: a stall never locks the vehicle out
        assert process.rejects.as_dict() == {"clock": {"value": 2}}


def _formations(process, scenario):
    """(offer, all_at): offer(schedule, seq) puts a formation in the follower's inbox and lets it look;
    all_at(offset) is a one-phase schedule with offset(vid) for each of the scenario's followers."""
    from fleet import keys
    from fleet.messages import encode_formation
    from vehicles.formation import FormationSchedule

    def offer(schedule, seq, looks=1):
        process.inbox.put(keys.formation(scenario.fleet), decode(encode_formation(schedule, seq), "formation"))
        for _ in range(looks):  # one look a tick
            process._apply_formation_updates()

    def all_at(offset, followers=scenario.schedule.followers):
        return FormationSchedule.from_dict({**scenario.schedule.to_dict(), "phases": [
            {"t": 0.0, "offsets": {vid: offset(vid) for vid in followers}}]})
    return offer, all_at


def test_a_formation_for_other_followers_is_refused_once_and_the_follower_flies_on():
    with case1_vehicle("auv1") as (process, _, scenario):
        offer, all_at = _formations(process, scenario)
        offer(all_at(lambda vid: [0.0, 5.0, 0.0], followers=["zz"]), 1, looks=3)  # would have crashed its step
        assert process.agent.schedule is scenario.schedule and process.formation_seq == 0
        assert process.rejects.as_dict() == {"formation": {"value": 1}}
        from vehicles.control.reference import Plan
        x = scenario.vehicle("auv1").x0
        lead = Plan.from_state(0.0, scenario.leader.x0[0:6], scenario.leader.x0[6:12], 40.0, 1.0)
        assert np.all(np.isfinite(process.agent.tick(0.0, x, lead, []).command))  # its controller steps on
        good = all_at(lambda vid: [-5.0, 12.0, 0.0])
        offer(good, 1)  # the leader's own, with the same seq: taken
        assert process.formation_seq == 1 and process.agent.schedule.to_dict() == good.to_dict()


def test_the_leader_announces_one_schedule_a_tick_however_many_requests_came():
    from fleet import keys
    from fleet.messages import encode_formation_request

    with case1_vehicle("auv0") as (process, session, scenario):
        _, all_at = _formations(process, scenario)
        heard = []
        sub = session.declare_subscriber(keys.formation(scenario.fleet), lambda s: heard.append(
            decode(s.payload.to_bytes(), "formation")))
        try:
            requests = [all_at(lambda vid, i=i: [-5.0 - i, 12.0, 0.0]) for i in range(6)]
            for schedule in requests:  # more than a follower holds
                process.inbox.put(keys.formation_request(scenario.fleet),
                                  decode(encode_formation_request(schedule), "formation_request"), ordered=True)
            process._apply_formation_updates()
            assert process.formation_seq == 1 and process.agent.schedule.to_dict() == requests[-1].to_dict()
            end = time.monotonic() + 5.0
            while not heard and time.monotonic() < end:
                time.sleep(0.01)
            time.sleep(0.2)
            assert [m["seq"] for m in heard] == [1]
        finally:
            sub.undeclare()


def test_formations_held_are_taken_in_order():
    with case1_vehicle("auv1") as (process, _, scenario):
        offer, all_at = _formations(process, scenario)
        first, second = all_at(lambda vid: [-5.0, 12.0, 0.0]), all_at(lambda vid: [-8.0, 15.0, 0.0])
        offer(first, 1, looks=0)  # both arrive before the follower looks (a slow tick)
        offer(second, 2, looks=0)
        process._apply_formation_updates()
        assert process.formation_seq == 2 and process.agent.schedule.to_dict() == second.to_dict()
        assert process.rejects.total == 0
        offer(all_at(lambda vid: [-9.0, 16.0, 0.0]), 3)  # and the next one after them
        assert process.formation_seq == 3


def test_a_formation_that_jumps_its_sequence_is_refused_and_the_leaders_next_one_taken():
    with case1_vehicle("auv1") as (process, _, scenario):
        offer, all_at = _formations(process, scenario)
        offer(all_at(lambda vid: [0.0, 40.0, 0.0]), 2**62, looks=3)  # seen on every tick while held: counted once
        assert process.agent.schedule is scenario.schedule and process.formation_seq == 0
        wider = all_at(lambda vid: [-5.0, 12.0 if vid == "auv1" else -12.0, 0.0])
        offer(wider, 1)  # the leader's next
        assert process.formation_seq == 1 and process.agent.schedule.to_dict() == wider.to_dict()
        assert process.rejects.as_dict() == {"formation": {"value": 1}}


def test_a_plan_built_from_a_decoded_message_is_the_checked_plan():
    """A follower builds the plans it hears without checking them again: the decoder has checked the same."""
    from vehicles.control.reference import Plan

    times = np.linspace(3.0, 43.0, 41)
    eta = np.column_stack([np.linspace(0, 60, 41), np.zeros(41), np.full(41, 20.0), np.zeros((41, 2)),
                           np.linspace(0, 7, 41)])  # the heading winds past pi: sampling unwraps it
    nu = np.tile([1.5, 0, 0, 0, 0, 0.17], (41, 1))
    msg = decode(encode("plan", id="auv0", k=3, t=3.0, times=times, eta=eta, nu=nu), "plan")
    fast = Plan.from_checked(np.array(msg["times"]), np.array(msg["eta"]), np.array(msg["nu"]))
    checked = Plan(np.array(msg["times"]), np.array(msg["eta"]), np.array(msg["nu"]))
    at = np.linspace(2.0, 45.0, 30)
    assert np.array_equal(fast.sample(at), checked.sample(at)) and np.array_equal(fast.nu, checked.nu)


WARM_UP_CHECK = r'''
import sys, dataclasses
import numba
from vehicles.plan_policy import PlanPolicy
from vehicles.scenario import load_scenario_file
from vehicles.sim import Simulation
from fleet.vehicle import warm_up_agent

def overloads():
    found = {}
    for name, module in list(sys.modules.items()):
        if name.startswith(("vehicles", "fleet")):
            for attr, value in vars(module).items():
                if isinstance(value, numba.core.registry.CPUDispatcher):
                    found[f"{name}.{attr}"] = len(value.overloads)
    return found

scenario, _ = load_scenario_file(sys.argv[1])
scenario = dataclasses.replace(scenario, plans=PlanPolicy(0.05))
for spec in (scenario.leader, scenario.followers[0]):  # what the launcher does before it forks the vehicles
    warm_up_agent(spec, scenario)
before = overloads()
Simulation(scenario).run(30.0)
after = overloads()
print(sorted(name for name, n in after.items() if n > before.get(name, 0)))
'''


def test_the_warm_up_loads_every_compiled_function_a_tick_calls():
    """Each forked vehicle would otherwise load a function the warm-up left out at its first call: tens of ms in
    a real tick, and a few MiB of compiled code in every one of the fleet's processes."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", WARM_UP_CHECK, str(CASE1)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]", done.stdout


def _plan_message(vid, k):
    from vehicles.control.reference import Plan

    plan = Plan.from_state(float(k), np.array([float(k), 0.0, 20.0, 0.0, 0.0, 0.0]), np.zeros(6), 4.0, 1.0)
    return decode(encode("plan", id=vid, k=k, t=float(k), times=plan.times, eta=plan.eta, nu=plan.nu), "plan")


def test_a_follower_uses_the_plans_the_clock_names_and_counts_one_it_cannot_have():
    from fleet import keys

    with case1_vehicle("auv1") as (process, _, scenario):
        f = scenario.fleet
        leader, neighbour = keys.plan(f, "auv0"), keys.plan(f, "auv2")
        for k in (3, 4, 5):
            process.inbox.put(leader, _plan_message("auv0", k))
        process.inbox.put(neighbour, _plan_message("auv2", 1))  # auv2's plan has not changed since tick 1
        rows = {vid: np.zeros(12) for vid in ("auv0", "auv1", "auv2")}
        clock = decode(encode_clock(5, 5.0, rows, {"auv0": 5, "auv1": 5, "auv2": 1}), "clock")
        started = time.monotonic()
        process._inputs(clock)  # in lockstep: returns at once, with everything the clock names at hand
        assert time.monotonic() - started < 0.4 and process.rejects.total == 0
        assert process._plan_of(neighbour, 5).times[0] == 1.0 and process._plan_of(leader, 5).times[0] == 5.0
        assert process._plan_of(neighbour, 5) is process._plan_of(neighbour, 5)  # built once per message
        # a clock naming a plan of auv2 that is not held while a newer one is: it cannot come any more
        process.inbox.put(neighbour, _plan_message("auv2", 6))
        process.inbox.put(leader, _plan_message("auv0", 6))
        later = decode(encode_clock(6, 6.0, rows, {"auv0": 6, "auv1": 6, "auv2": 2}), "clock")
        process._inputs(later)
        assert process.rejects.as_dict() == {"plan": {"value": 1}}
        assert "plan of tick 2 that the clock of tick 6 names is not held" in process.rejects.last
