"""The supervisor's own checks on what it sends, on a real router session."""

import contextlib
import tomllib

import numpy as np
import pytest

from fleet import keys
from fleet.messages import encode_tick, state_fields
from fleet.session import free_loopback_endpoint, open_session, router_config
from fleet.supervisor import FleetError, Supervisor
from tests.fleet.runs import CASE1
from vehicles.scenario import load_scenario


@contextlib.contextmanager
def case1_supervisor(tmp_path, options=None):
    """Case 1's supervisor on a loopback router session, logging to tmp_path: (supervisor, session, scenario)."""
    scenario = load_scenario(tomllib.loads(CASE1.read_text()), "case1")
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session, options)
        try:
            yield supervisor, session, scenario
        finally:
            supervisor.close()


def all_ready(supervisor, scenario):
    """Every vehicle's first state, alone in its tick (ready; a state alone names no plan, so its own tick's, 0),
    and the clock of tick 0 out: the fleet may now reach tick 1, and no further."""
    for v in scenario.vehicles:
        supervisor._take(keys.tick(scenario.fleet, v.id), encode_tick(v.id, state={"k": 0, "t": 0.0,
                                                                                   **state_fields(v.x0)}))
    supervisor._step_out(0)


def test_an_environment_beyond_what_a_clock_may_carry_fails_the_run_naming_the_tick(tmp_path):
    import tomllib

    from dataclasses import replace

    from vehicles.environment import Current, Environment
    from vehicles.scenario import ScenarioError

    raw = tomllib.loads(CASE1.read_text())
    raw["environment"]["current"]["speed"] = 25.0  # m/s: no sea runs this fast
    with pytest.raises(ScenarioError, match="environment.current: expected a current of at most 10"):
        load_scenario(raw, "fast current")  # the reader refuses it before anything starts
    # and should such a scenario reach a supervisor (built in code, or by another build), the clock refuses it
    scenario = load_scenario(tomllib.loads(CASE1.read_text()), "case1")
    scenario = replace(scenario, environment=Environment(Current(25.0, 90.0), scenario.environment.proximity))
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session)
        try:
            supervisor.states = {v.id: {"eta": np.asarray(v.x0[0:6]), "k": 0} for v in scenario.vehicles}
            with pytest.raises(FleetError, match="tick 3: the environment cannot be sent.*beyond the physical limit"):
                supervisor._step_out(3)
        finally:
            supervisor.close()


def test_a_message_dated_absurdly_far_ahead_is_logged_when_it_came_and_the_log_stays_readable(tmp_path):
    from fleet import keys
    from fleet.messages import decode, encode
    from fleet.mcaplog import read_topic

    scenario = load_scenario(__import__("tomllib").loads(CASE1.read_text()), "case1")
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session)
        try:
            for k, t in ((5, 1e11), (6, 6.0)):  # 1e11 s is past what MCAP's nanoseconds can hold
                msg = decode(encode("cmd", id="auv1", k=k, t=t, u=[500.0, 0.0, 0.0]), "cmd")
                supervisor._account_and_log(keys.cmd(scenario.fleet, "auv1"), msg, 5.0)
        finally:
            supervisor.close()
    logged = read_topic(tmp_path / "run.mcap", keys.cmd(scenario.fleet, "auv1"))
    assert [m["k"] for m in logged] == [5, 6] and supervisor.rejects.total == 0


def test_a_log_that_cannot_be_written_fails_the_run_once_and_is_not_written_to_again(tmp_path):
    from fleet import keys
    from fleet.messages import decode, encode

    scenario = load_scenario(__import__("tomllib").loads(CASE1.read_text()), "case1")
    key = keys.cmd(scenario.fleet, "auv1")
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session)
        supervisor.logger.flush_every_s = 0.0  # ask the writer at every message
        supervisor.logger._writer.close()  # the SDK's writer now fails every write, as on a full disk
        msg = decode(encode("cmd", id="auv1", k=1, t=1.0, u=[500.0, 0.0, 0.0]), "cmd")
        with pytest.raises(FleetError, match="the log cannot be written.*cannot write the log"):
            supervisor._account_and_log(key, msg, 1.0)
        supervisor._account_and_log(key, msg, 2.0)  # the run is failing: nothing more is tried, nothing raised
        assert supervisor.rejects.total == 0
        with pytest.raises(OSError, match="cannot write the log"):
            supervisor.close()
        assert supervisor.logger.closed


def test_oversized_payloads_are_refused_before_they_are_held(tmp_path):
    from fleet import keys
    from fleet.messages import MAX_PAYLOAD

    scenario = load_scenario(__import__("tomllib").loads(CASE1.read_text()), "case1")
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session)
        try:
            for _ in range(5):
                supervisor._take(keys.status(scenario.fleet, "auv1"), b"x" * (MAX_PAYLOAD + 1))
            assert not supervisor._backlog and supervisor._backlog_bytes == 0
            assert supervisor.rejects.as_dict() == {"status": {"too_large": 5}}
        finally:
            supervisor.close()


def _tick(vid, k, x, **changes):
    from fleet.messages import encode_tick, state_fields

    parts = {"cmd": {"k": k, "t": float(k), "u": [500.0, 0.0, 0.0]},
             "status": {"k": k, "t": float(k), "solve_ms": 1.0, "qp_ms": 0.5, "status": "solved", "mode": "mpc",
                        "iterations": 5, "slack": {}, "rejected": 0},
             "state": {"k": k + 1, "t": float(k + 1), **state_fields(x)}}
    return encode_tick(vid, **{**parts, **changes})


def test_a_tick_is_taken_as_its_parts_and_a_bad_one_is_refused_whole(tmp_path):
    import msgpack

    with case1_supervisor(tmp_path) as (supervisor, _, scenario):
        f, x = scenario.fleet, scenario.vehicle("auv1").x0
        all_ready(supervisor, scenario)
        supervisor._take(keys.tick(f, "auv1"), _tick("auv1", 0, x))
        assert supervisor.states["auv1"]["k"] == 1 and supervisor.rejects.total == 0
        assert [key.rsplit("/", 1)[1] for key, *_ in list(supervisor._backlog)[-3:]] == ["cmd", "status", "state"]
        bad_status = msgpack.unpackb(_tick("auv1", 1, x))
        bad_status["parts"]["status"]["solve_ms"] = -1.0
        far_ahead = _tick("auv1", 10**9, x + 1.0)  # would stand for auv1 at every barrier to come
        for payload in (msgpack.packb(bad_status), far_ahead, _tick("auv7", 0, x)):
            supervisor._take(keys.tick(f, "auv1"), payload)
        supervisor._take(keys.tick(f, "auv7"), _tick("auv7", 0, x))  # no such vehicle
        assert supervisor.states["auv1"]["k"] == 1 and np.array_equal(supervisor.states["auv1"]["eta"], x[0:6])
        assert supervisor.rejects.as_dict() == {"tick": {"value": 2, "id_mismatch": 1, "unknown_vehicle": 1}}
    from fleet.mcaplog import read_topic

    for kind in ("cmd", "status", "state"):  # each part on its own kind's topic, and no tick topic
        assert [msg["k"] for msg in read_topic(tmp_path / "run.mcap", keys.vehicle_key(f, "auv1", kind))] == \
            ([0, 1] if kind == "state" else [0])
    assert read_topic(tmp_path / "run.mcap", keys.tick(f, "auv1")) == []


def test_the_clock_names_each_vehicles_newest_plan_and_a_name_that_goes_back_is_refused(tmp_path):
    import time

    from fleet.mcaplog import read_topic
    from fleet.messages import decode, encode
    from fleet.supervisor import SupervisorOptions
    from vehicles.control.reference import Plan

    clocks = []
    with case1_supervisor(tmp_path, SupervisorOptions(plan_log_every=2)) as (supervisor, session, scenario):
        f, x = scenario.fleet, scenario.vehicle("auv1").x0
        sub = session.declare_subscriber(keys.clock(f), lambda s: clocks.append(decode(s.payload.to_bytes())))
        try:
            all_ready(supervisor, scenario)
            supervisor._take(keys.tick(f, "auv0"), _tick("auv0", 0, x))  # names none: it sends one every tick
            for vid, named in (("auv1", 1), ("auv2", 0)):  # auv2 kept its plan of tick 0
                supervisor._take(keys.tick(f, vid), encode_tick(vid, plan_k=named, state={"k": 1, "t": 1.0,
                                                                                           **state_fields(x)}))
            supervisor._step_out(1)
            replayed = encode_tick("auv1", plan_k=0, state={"k": 1, "t": 1.0, **state_fields(x)})
            supervisor._take(keys.tick(f, "auv1"), replayed)  # a stray copy naming an older plan
            assert supervisor.plan_k == {"auv0": 1, "auv1": 1, "auv2": 0}
            assert supervisor.rejects.as_dict() == {"tick": {"value": 1}}
            plan = Plan.from_state(0.0, x[0:6], x[6:12], 4.0, 1.0)
            for k in (1, 7, 17, 27):  # a follower's sparse plans: every second one is logged, whatever its tick
                supervisor._take(keys.plan(f, "auv2"), encode("plan", id="auv2", k=k, t=float(k),
                                                              times=plan.times + k, eta=plan.eta, nu=plan.nu))
            supervisor._work_off_backlog()
            end = time.monotonic() + 5.0
            while len(clocks) < 2 and time.monotonic() < end:
                time.sleep(0.01)
            assert [(c["k"], c["ids"], c["plans"]) for c in clocks] == [
                (0, ["auv0", "auv1", "auv2"], [0, 0, 0]), (1, ["auv0", "auv1", "auv2"], [1, 1, 0])]
        finally:
            sub.undeclare()
    assert [msg["k"] for msg in read_topic(tmp_path / "run.mcap", keys.plan(f, "auv2"))] == [1, 17]


def test_an_older_state_is_refused_and_a_state_alone_does_not_rename_a_vehicles_plan(tmp_path):
    from fleet.messages import encode

    with case1_supervisor(tmp_path) as (supervisor, _, scenario):
        f, x = scenario.fleet, scenario.vehicle("auv1").x0
        all_ready(supervisor, scenario)
        for v in scenario.vehicles:  # tick 0 done by all; auv1 kept its plan of tick 0
            supervisor._take(keys.tick(f, v.id), _tick(v.id, 0, x, plan_k=0 if v.id == "auv1" else 1))
        assert supervisor._missing(1) == [] and supervisor.rejects.total == 0
        replayed = encode_tick("auv1", state={"k": 0, "t": 0.0, **state_fields(x + 1.0)})  # its tick-0 state
        supervisor._take(keys.tick(f, "auv1"), replayed)
        supervisor._take(keys.state(f, "auv1"), encode("state", id="auv1", k=0, t=0.0, **state_fields(x)))
        assert supervisor._missing(1) == []  # the barrier it passed stays passed
        assert supervisor.states["auv1"]["k"] == 1 and np.array_equal(supervisor.states["auv1"]["eta"], x[0:6])
        assert supervisor.rejects.as_dict() == {"tick": {"value": 1}, "state": {"value": 1}}
        # a script's state of the same tick, alone, names no plan for a vehicle whose ticks name them: the
        # plan of tick 1, which auv1 never sent, would leave its neighbours waiting
        supervisor._take(keys.state(f, "auv1"), encode("state", id="auv1", k=1, t=1.0, **state_fields(x)))
        assert supervisor.plan_k["auv1"] == 0 and supervisor.rejects.total == 2
