"""The supervisor's protocol, through the supervisor node's public methods: no Zenoh, no log, milliseconds."""

import tomllib
from dataclasses import replace

import msgpack
import numpy as np
import pytest

from fleet import keys
from fleet.messages import MAX_PAYLOAD, MessageError, decode, encode, encode_tick, state_fields
from fleet.nodes.supervisor import SupervisorNode
from tests.fleet.runs import CASE1
from vehicles.control.reference import Plan
from vehicles.environment import Current, Environment
from vehicles.scenario import ScenarioError, load_scenario

SCENARIO = load_scenario(tomllib.loads(CASE1.read_text()), "case1")
F = SCENARIO.fleet
X = SCENARIO.vehicle("auv1").x0


def ready(node):
    """Every vehicle's first state, alone in its tick (a state alone names no plan, so its own tick's, 0), and
    clock 0 made: the fleet may now reach tick 1, and no further."""
    for v in SCENARIO.vehicles:
        take(node, v.id, encode_tick(v.id, state={"k": 0, "t": 0.0, **state_fields(v.x0)}))
    return decode(node.clock(0), "clock")


def take(node, vid, payload, kind="tick"):
    """What the supervisor does with a vehicle's state-carrying message: accept it, then take its state."""
    msg = node.accept(keys.vehicle_key(F, vid, kind), payload)
    return msg is not None and node.take_state(msg)


def tick(vid, k, x, **changes):
    parts = {"cmd": {"k": k, "t": float(k), "u": [500.0, 0.0, 0.0]},
             "status": {"k": k, "t": float(k), "solve_ms": 1.0, "qp_ms": 0.5, "status": "solved", "mode": "mpc",
                        "iterations": 5, "slack": {}, "rejected": 0},
             "state": {"k": k + 1, "t": float(k + 1), **state_fields(x)}}
    return encode_tick(vid, **{**parts, **changes})


def test_a_tick_is_taken_and_a_bad_one_is_refused_whole():
    node = SupervisorNode(SCENARIO)
    ready(node)
    assert node.missing(1) == ["auv0", "auv1", "auv2"]
    assert take(node, "auv1", tick("auv1", 0, X))
    assert node.states["auv1"]["k"] == 1 and node.missing(1) == ["auv0", "auv2"] and node.rejects.total == 0
    bad_status = msgpack.unpackb(tick("auv1", 1, X))
    bad_status["parts"]["status"]["solve_ms"] = -1.0
    far_ahead = tick("auv1", 10**9, X + 1.0)  # would stand for auv1 at every barrier to come
    for payload in (msgpack.packb(bad_status), far_ahead, tick("auv7", 0, X)):
        assert not take(node, "auv1", payload)
    assert not take(node, "auv7", tick("auv7", 0, X))  # no such vehicle
    assert node.states["auv1"]["k"] == 1 and np.array_equal(node.states["auv1"]["eta"], X[0:6])
    assert node.rejects.as_dict() == {"tick": {"value": 2, "id_mismatch": 1, "unknown_vehicle": 1}}


def test_oversized_and_malformed_payloads_are_refused_and_counted():
    node = SupervisorNode(SCENARIO)
    for _ in range(5):
        assert node.accept(keys.status(F, "auv1"), b"x" * (MAX_PAYLOAD + 1)) is None
    assert node.accept(keys.clock(F), b"\x00garbage") is None
    assert node.rejects.as_dict() == {"status": {"too_large": 5}, "clock": {"not_msgpack": 1}}


def test_the_clock_names_each_vehicles_newest_plan_and_a_name_that_goes_back_is_refused():
    node = SupervisorNode(SCENARIO)
    first = ready(node)
    assert (first["k"], first["ids"], first["plans"]) == (0, ["auv0", "auv1", "auv2"], [0, 0, 0])
    take(node, "auv0", tick("auv0", 0, X))  # names none: it sends one every tick
    for vid, named in (("auv1", 1), ("auv2", 0)):  # auv2 kept its plan of tick 0
        take(node, vid, encode_tick(vid, plan_k=named, state={"k": 1, "t": 1.0, **state_fields(X)}))
    second = decode(node.clock(1), "clock")
    assert second["plans"] == [1, 1, 0]
    take(node, "auv1", encode_tick("auv1", plan_k=0, state={"k": 1, "t": 1.0, **state_fields(X)}))  # a stray copy
    assert node.plan_k == {"auv0": 1, "auv1": 1, "auv2": 0}
    assert node.rejects.as_dict() == {"tick": {"value": 1}}


def test_plans_are_thinned_out_of_the_log_by_their_count_not_their_tick():
    node = SupervisorNode(SCENARIO, plan_log_every=2)
    plan = Plan.from_state(0.0, X[0:6], X[6:12], 4.0, 1.0)
    logged = []
    for k in (1, 7, 17, 27):  # a follower's sparse plans: every second one is logged, whatever its tick
        msg = decode(encode("plan", id="auv2", k=k, t=float(k), times=plan.times + k, eta=plan.eta, nu=plan.nu))
        if node.account(msg, float(k)) is not None:
            logged.append(k)
    assert logged == [1, 17]
    assert SupervisorNode(SCENARIO, log_plans=False).account(msg, 27.0) is None


def test_an_older_state_is_refused_and_a_state_alone_does_not_rename_a_vehicles_plan():
    node = SupervisorNode(SCENARIO)
    ready(node)
    for v in SCENARIO.vehicles:  # tick 0 done by all; auv1 kept its plan of tick 0
        take(node, v.id, tick(v.id, 0, X, plan_k=0 if v.id == "auv1" else 1))
    assert node.missing(1) == [] and node.rejects.total == 0
    replayed = encode_tick("auv1", state={"k": 0, "t": 0.0, **state_fields(X + 1.0)})  # its tick-0 state
    assert not take(node, "auv1", replayed)
    assert not take(node, "auv1", encode("state", id="auv1", k=0, t=0.0, **state_fields(X)), kind="state")
    assert node.missing(1) == []  # the barrier it passed stays passed
    assert node.states["auv1"]["k"] == 1 and np.array_equal(node.states["auv1"]["eta"], X[0:6])
    assert node.rejects.as_dict() == {"tick": {"value": 1}, "state": {"value": 1}}
    # a copy of the state held is refused too: a vehicle sends each state once, and a copy would be logged twice
    assert not take(node, "auv1", tick("auv1", 0, X, plan_k=0))
    assert node.rejects.total == 3
    # a script's state of the next tick, alone, names no plan for a vehicle whose ticks name them: the plan of
    # tick 2, which auv1 never sent, would leave its neighbours waiting
    node.clock(1)
    assert take(node, "auv1", encode("state", id="auv1", k=2, t=2.0, **state_fields(X)), kind="state")
    assert node.plan_k["auv1"] == 0 and node.rejects.total == 3


def test_a_message_not_newer_than_its_senders_last_is_refused_and_not_logged():
    node = SupervisorNode(SCENARIO)
    plan = Plan.from_state(3.0, X[0:6], X[6:12], 40.0, 1.0)

    def account(kind, payload):
        msg = node.accept(keys.vehicle_key(F, "auv1", kind), payload)
        return node.account(msg, 3.0)

    def plan_of(k):
        return encode("plan", id="auv1", k=k, t=float(k), times=plan.times, eta=plan.eta, nu=plan.nu)

    assert account("plan", plan_of(3)) == 3.0
    assert account("plan", plan_of(3)) is None  # a copy
    assert account("plan", plan_of(2)) is None  # a replay of an older one
    assert account("plan", plan_of(4)) == 4.0
    cmd = encode("cmd", id="auv1", k=4, t=4.0, u=[500.0, 0.0, 0.0])
    assert account("cmd", cmd) == 4.0 and account("cmd", cmd) is None  # each kind in its own order
    assert node.rejects.as_dict() == {"plan": {"value": 2}, "cmd": {"value": 1}}
    assert "plan of 'auv1' numbered 3, not newer than its plan 4" not in node.rejects.last
    assert "cmd of 'auv1' numbered 4, not newer than its cmd 4 already taken" in node.rejects.last


def test_the_books_take_each_status_and_a_time_that_makes_no_sense_is_the_arrival():
    node = SupervisorNode(SCENARIO)
    status = decode(tick("auv1", 3, X))["parts"]["status"]
    assert node.account(status, 3.0) == 3.0
    assert node.solve_ms["auv1"] == [1.0] and node.statuses["auv1"] == {"solved": 1}
    far = decode(encode("cmd", id="auv1", k=5, t=1e11, u=[500.0, 0.0, 0.0]), "cmd")  # past MCAP's nanoseconds
    assert node.account(far, 5.0) == 5.0
    summary = node.vehicle_summary("auv1", realtime=True)
    assert summary["status"] == {"solved": 1} and summary["late_inputs"] == 0


def test_an_environment_beyond_what_a_clock_may_carry_is_refused_naming_it():
    raw = tomllib.loads(CASE1.read_text())
    raw["environment"]["current"]["speed"] = 25.0  # m/s: no sea runs this fast
    with pytest.raises(ScenarioError, match="environment.current: expected a current of at most 10"):
        load_scenario(raw, "fast current")  # the reader refuses it before anything starts
    # should such a scenario reach a supervisor (built in code), its clock refuses it
    fast = replace(SCENARIO, environment=Environment(Current(25.0, 90.0), SCENARIO.environment.proximity))
    node = SupervisorNode(fast)
    for v in fast.vehicles:
        take(node, v.id, encode_tick(v.id, state={"k": 0, "t": 0.0, **state_fields(v.x0)}))
    with pytest.raises(MessageError, match="beyond the physical limit"):
        node.clock(0)


def test_the_books_count_seconds_per_health_mode_and_name_a_follower_that_left_nominal():
    node = SupervisorNode(SCENARIO)
    for k, (vid, mode) in enumerate([("auv1", "nominal"), ("auv2", "nominal"), ("auv1", "degraded")]):
        health = {"k": k, "t": float(k), "mode": mode, "causes": [] if mode == "nominal" else ["off_slot"]}
        node.account(decode(encode_tick(vid, health=health))["parts"]["health"], float(k))
    assert node.vehicle_summary("auv1", realtime=False)["health_s"] == {"nominal": 1.0, "degraded": 1.0, "safe": 0.0}
    assert "health_s" not in node.vehicle_summary("auv0", realtime=False)  # the leader has no monitor
    assert node.unhealthy() == ["auv1"]
    for bad in ({"mode": "fine"}, {"mode": "degraded", "causes": ["tired"]}):
        with pytest.raises(MessageError, match="health"):
            encode_tick("auv1", health={"k": 0, "t": 0.0, "mode": "degraded", "causes": [], **bad})


def test_one_process_flies_each_vehicle_and_a_lost_one_is_replaced_by_a_restart():
    from fleet.identity import Identity
    from fleet.messages import clock_instances

    run = Identity("0badc0de", "00112233445566ff")
    node = SupervisorNode(SCENARIO, identity=run)

    def ready(vid, instance, k=0, **identity):
        sender = {"instance": instance, **(identity or run.fields())}
        return take(node, vid, encode_tick(vid, sender=sender, state={"k": k, "t": float(k), **state_fields(X)}))

    for vid, instance in (("auv0", "aaaaaaa0"), ("auv1", "aaaaaaa1"), ("auv2", "aaaaaaa2")):
        assert ready(vid, instance)
    assert not ready("auv1", "bbbbbbb1")  # a second process for auv1
    assert not ready("auv2", "ccccccc2", scenario="ffffffffffffffff")  # another scenario
    assert not ready("auv2", "ddddddd2", run="12345678", scenario=run.scenario)  # another run
    assert [(vid, inst) for vid, inst, _ in node.take_refusals()] == [
        ("auv1", "bbbbbbb1"), ("auv2", "ccccccc2"), ("auv2", "ddddddd2")]
    clock = decode(node.clock(0), "clock")
    assert clock["run"] == run.run and clock_instances(clock) == {
        "auv0": "aaaaaaa0", "auv1": "aaaaaaa1", "auv2": "aaaaaaa2"}
    assert node.lose("auv1", "exited") and not node.lose("auv1", "exited")
    assert node.missing(1) == ["auv0", "auv2"] and not node.flying
    assert clock_instances(decode(node.clock(0), "clock"))["auv1"] == ""  # flown by none now
    assert node.resume_record("auv1")["k"] == 0
    assert not ready("auv1", "eeeeeee1")  # its restart, resuming from the state held: admitted, not taken twice
    assert node.instances["auv1"] == "eeeeeee1" and node.take_refusals() == []
    assert node.missing(1) == ["auv0", "auv2"]  # not awaited before its first clock
    assert clock_instances(decode(node.clock(1), "clock"))["auv1"] == "eeeeeee1"
    assert "auv1" in node.missing(2)  # from then on, it is
    assert [e["what"] for e in node.take_events()] == ["refused"] * 3 + ["lost"]


def test_a_vehicle_lost_before_its_first_state_is_in_the_water_where_the_scenario_starts_it():
    node = SupervisorNode(SCENARIO)
    for vid in ("auv0", "auv2"):
        x0 = SCENARIO.vehicle(vid).x0
        assert take(node, vid, encode_tick(vid, state={"k": 0, "t": 0.0, **state_fields(x0)}))
    assert node.lose("auv1", "exited before its first state")
    assert node.missing(0) == []
    clock = decode(node.clock(0), "clock")  # the others fly on; auv1's water is the one at its start
    assert clock["ids"] == ["auv0", "auv1", "auv2"] and np.all(np.isfinite(clock["env"]))


def test_acoustic_packets_go_into_the_water_in_their_senders_slots_and_out_in_the_clocks():
    data = tomllib.loads((CASE1.parent / "case1-acoustic.toml").read_text())
    scenario = load_scenario(data, "case1-acoustic")
    node = SupervisorNode(scenario)
    for v in scenario.vehicles:
        packet = {"packet": {"k": 0, "t": 0.0, "data": bytes(32)}} if v.id == "auv0" else {}
        assert take(node, v.id, encode_tick(v.id, state={"k": 0, "t": 0.0, **state_fields(v.x0)}, **packet))
    assert "packets" not in decode(node.clock(0), "clock") or decode(node.clock(0), "clock")["packets"] == []
    k1 = {v.id: tick(v.id, 0, v.x0) for v in scenario.vehicles}
    # auv1's slot opens at tick 2: a packet of tick 1 from it is out of turn, refused and counted
    out_of_turn = tick("auv1", 0, scenario.vehicle("auv1").x0, packet={"k": 1, "t": 1.0, "data": bytes(26)})
    k1["auv1"] = out_of_turn
    for vid, payload in k1.items():
        assert take(node, vid, payload)
    clock = decode(node.clock(1), "clock")
    assert node.rejects.as_dict() == {"packet": {"value": 1}}
    delivered = [(p["sender"], p["to"], p["k"]) for p in clock.get("packets", [])]
    lost = node.link_summary()["lost"]
    assert len(delivered) + lost == 2 and all(d[0] == 0 and d[2] == 0 for d in delivered)  # auv0's, to both
