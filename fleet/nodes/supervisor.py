"""The supervisor's protocol as a plain object: payloads and decoded messages in, clocks and accounts out; no Zenoh,
no wall clock, no files.

It plays the water and keeps the fleet's books: from every vehicle's state of tick k it computes each vehicle's
current and proximity forces (vehicles.environment) and makes clock(k), which carries them all and names the plan of
each vehicle that the others are to use. It refuses and counts what cannot be: a malformed payload, a message from a
vehicle not in the scenario, a state of a tick no vehicle can have reached yet or older than the one held, a plan
name that goes back. The in-process simulation (fleet/simulation.py) and the supervisor process
(fleet/supervisor.py, which adds Zenoh, the log and the timing) both drive this object.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from fleet.identity import Identity
from fleet.messages import MessageError, RejectCounter, encode, encode_clock, state_vector
from vehicles.link import AcousticLink, Delivery
from vehicles.metrics import percentiles
from vehicles.monitor import MODES
from vehicles.scenario import Scenario

UNORDERED = ("state", "formation_request", "control", "link")  # kinds that account() takes without a sender's order
MAX_TRANSITIONS = 200  # mode changes kept per follower for the summary (the log has every health message)
MAX_FAULT_CODES = 16  # distinct bridge fault codes counted per vehicle (the bridge has seven)
LOG_LEAD_S = 3600.0  # s: a message dated further ahead of the tick it arrived in is logged at that tick


class SupervisorNode:
    """The fleet's clock and books for one scenario (module docstring)."""

    def __init__(self, scenario: Scenario, *, log_plans: bool = True, plan_log_every: int = 1,
                 rejects: RejectCounter | None = None, identity: Identity | None = None) -> None:
        self.scenario = scenario
        self.identity = identity  # None: no admission (the in-process simulation, scripts)
        self.instances: dict[str, str] = {}  # by vehicle: the process admitted to fly it (fleet/identity.py)
        self.out: set[str] = set()  # vehicles lost and not back: out of the barrier, their last state stands
        self._joining: dict[str, int | None] = {}  # by vehicle admitted in place of a lost one: the first tick the
        # barrier waits for it (None: its first clock is still to come)
        self.lost: dict[str, int] = {}  # by vehicle: how many times it was lost
        self._refusals: list[tuple[str, str, str]] = []  # (vehicle, instance, why): processes to tell
        self._refused: set[str] = set()  # instances refused (each told once)
        self.events: list[dict[str, Any]] = []  # every event of the run
        self._events_taken = 0  # of which the process has taken so far (take_events)
        self.last_cmd: dict[str, Any] = {}  # by vehicle: its newest command (a restart resumes with it)
        self.last_formation: Mapping[str, Any] | None = None
        self.ids = [v.id for v in scenario.vehicles]
        self.rejects = rejects if rejects is not None else RejectCounter()
        self.log_plans = log_plans
        self.plan_log_every = max(1, plan_log_every)
        self.states: dict[str, Mapping[str, Any]] = {}  # by vehicle: its newest state
        self.plan_k: dict[str, int] = {}  # by vehicle: the tick of the plan the others are to use (clock.plans)
        self._naming: set[str] = set()  # the vehicles whose ticks name their plans (tick.plan_k)
        self._last_order: dict[tuple[str, str | None], int] = {}  # by (kind, sender): its newest message's number
        self._plans_taken: dict[str, int] = {}  # by vehicle: plans taken in so far (for the log's thinning)
        self.awaited = 0  # the latest tick whose states may have come: the first states before any clock
        self.t = 0.0  # the simulation time of the newest clock
        self.solve_ms: dict[str, list[float]] = {vid: [] for vid in self.ids}
        self.cpu_ms: dict[str, list[float]] = {vid: [] for vid in self.ids}
        self.statuses: dict[str, dict[str, int]] = {vid: {} for vid in self.ids}
        self.vehicle_rejects: dict[str, int] = {vid: 0 for vid in self.ids}
        self.late_inputs: dict[str, int] = {vid: 0 for vid in self.ids}  # real time: each vehicle's own count
        self.faulted_ticks: dict[str, int] = {vid: 0 for vid in self.ids}  # a bridged vehicle's ticks under a fault
        self.faults_raised: dict[str, dict[str, int]] = {vid: {} for vid in self.ids}  # by code: times it came
        self._fault_codes: dict[str, set[str]] = {vid: set() for vid in self.ids}  # the codes of its last status
        self.health_ticks: dict[str, dict[str, int]] = {}  # by monitored follower: ticks per mode
        self.transitions: dict[str, list[dict[str, Any]]] = {}  # by monitored follower: each change of its mode
        # the water's geometry for simulated relative fixes: the clock carries the leader's position if any uses it
        self._leader_for_fixes = any(v.navigation is not None and v.navigation.relative_fix is not None
                                     for v in scenario.followers)
        self.water = AcousticWater(scenario) if scenario.acoustic else None  # carries the vehicles' packets

    # --- what comes in ------------------------------------------------------------------------------------------
    def accept(self, key: str, payload: bytes) -> dict[str, Any] | None:
        """The decoded message, or None when it is refused (and counted): malformed, or from no vehicle of the
        scenario."""
        msg = self.rejects.decode(key, payload)
        if msg is None:
            return None
        kind, vid = msg["kind"], msg.get("id")
        if vid is not None and vid not in self.solve_ms:
            self.rejects.add(MessageError("unknown_vehicle", f"{kind} from {vid!r}, not in the scenario", kind))
            return None
        return msg

    def take_state(self, msg: Mapping[str, Any]) -> bool:
        """A decoded tick (or a state alone, as a script may send): its state becomes the vehicle's, and its plan
        name the vehicle's plan to use next, unless the state is out of time (refused and counted: False)."""
        state = msg if msg["kind"] == "state" else msg["parts"].get("state")
        if state is None:
            return True
        admitted = self._admitted(msg, state)
        if admitted == "restart" and state["id"] in self.states and state["k"] == self.states[state["id"]]["k"]:
            return False  # a restart's first state: the one held, where the lost process left the vehicle
        if not admitted or self._out_of_time(msg, state):
            return False
        vid = state["id"]
        self.states[vid] = state
        self._name_plan(msg, state)
        packet = None if msg["kind"] == "state" else msg["parts"].get("packet")
        if packet is not None:  # into the water at once: the next clock delivers what has arrived by then (its
            # tick is its state's, which was just taken in order)
            self._take_packet(packet)
        joins = self._joining.get(vid)
        if joins is not None and state["k"] >= joins:
            del self._joining[vid]
            self._event("rejoined", vid, f"{vid} is back in the barrier from tick {joins}")
        return True

    def _take_packet(self, packet: Mapping[str, Any]) -> None:
        """A vehicle's acoustic packet, into the water; refused and counted without an acoustic link, or out of
        its sender's slots (a modem that talks out of turn is heard by no one)."""
        if self.water is not None and self.water.send(packet):
            return
        self.rejects.add(MessageError("value", f"packet of {packet['id']!r} of tick {packet['k']}: "
                                      + ("no acoustic link in the scenario" if self.water is None
                                         else "not in one of its slots of the link"), "packet"))

    # --- who flies: admission, losses (fleet/identity.py) --------------------------------------------------------
    def _admitted(self, msg: Mapping[str, Any], state: Mapping[str, Any]) -> str:
        """Whether the tick's process may fly its vehicle ("" if not; "restart" for a new process of a lost
        vehicle). The first process of a vehicle, of this run's scenario and run, is admitted, and so is a new one
        once the vehicle was lost (a restart); any other (a second process with the id, another scenario, another
        run) is refused, counted and told why."""
        instance = msg.get("instance")
        if self.identity is None or instance is None and msg["kind"] == "state":  # no admission; a script's state
            return "yes"
        vid = state["id"]
        held = self.instances.get(vid)
        if instance is not None and instance == held:
            return "yes"
        why = self.identity.mismatch(msg) if "scenario" in msg else "its ticks carry no scenario fingerprint"
        if instance is None:
            why = "its ticks carry no instance"
        elif why is None and held is not None and vid not in self.out:
            why = f"a second process for {vid} (instance {instance}) while instance {held} flies it"
        if why is not None:
            self.rejects.add(MessageError("value", f"{msg['kind']} of {vid!r} refused: {why}", msg["kind"]))
            if instance is not None and instance not in self._refused:
                self._refused.add(instance)
                self._refusals.append((vid, instance, why))
                self._event("refused", vid, why)
            return ""
        self.instances[vid] = instance
        if vid not in self.out:
            return "yes"
        # a restart: its own order of messages begins, and the barrier waits for it from its first clock on
        self.out.discard(vid)
        self._joining[vid] = None
        self._last_order = {sender: n for sender, n in self._last_order.items() if sender[1] != vid}
        held = self.states.get(vid)
        if held is not None and state["k"] < held["k"]:
            self.states.pop(vid)  # it resumes from further back than the newest state heard (taken below)
        return "restart"

    def lose(self, vid: str, why: str) -> bool:
        """Vehicle ``vid`` is lost (its process exited, its session ended): out of the barrier from now, its last
        state and plan standing for it, until a new process is admitted. False if it already was."""
        if vid in self.out or vid not in self.solve_ms:
            return False
        self.out.add(vid)
        self._joining.pop(vid, None)
        self.lost[vid] = self.lost.get(vid, 0) + 1
        self._event("lost", vid, f"{vid} {why}")
        return True

    def resume_record(self, vid: str) -> dict[str, Any] | None:
        """What a restarted process of ``vid`` resumes from: its newest state (tick and vector), its newest command
        and the formation in force; None if no state of it is held."""
        state = self.states.get(vid)
        if state is None:
            return None
        cmd = self.last_cmd.get(vid)
        return {"k": int(state["k"]), "x": [float(v) for v in state_vector(state)],
                "command": None if cmd is None else [float(v) for v in cmd],
                "formation": None if self.last_formation is None else dict(self.last_formation)}

    def take_refusals(self) -> list[tuple[str, str, str]]:
        """The processes refused since the last call, to tell: (vehicle, instance, why)."""
        out, self._refusals = self._refusals, []
        return out

    def take_events(self) -> list[dict[str, Any]]:
        """The events since the last call, as event message fields (the process logs them)."""
        out = self.events[self._events_taken:]
        self._events_taken = len(self.events)
        return out

    def note(self, what: str, vid: str | None, detail: str) -> None:
        """An event of the process's own (a restart under way, a policy that gave up)."""
        self._event(what, vid, detail)

    def _event(self, what: str, vid: str | None, detail: str) -> None:
        self.events.append({"t": self.t, "what": what, **({} if vid is None else {"id": vid}),
                            "detail": detail[:256]})

    def account(self, msg: Mapping[str, Any], arrived_t: float) -> float | None:
        """Take a message into the books; the simulation time to log it at, or None if it is not to be logged (a
        plan thinned out of the log, or a message not newer than its sender's last: refused and counted). A message
        without a valid time of its own is logged when it arrived."""
        kind, vid = msg["kind"], msg.get("id")
        if not self._in_order(msg):
            return None
        if kind == "plan":
            # every n-th plan of each vehicle: a follower sends its plan when it has changed, so thinning by its
            # tick would keep all or none of a follower that sends one every max_age_s ticks
            seen = self._plans_taken.get(vid, 0)
            self._plans_taken[vid] = seen + 1
            if not self.log_plans or seen % self.plan_log_every:
                return None
        elif kind == "health":
            modes = self.health_ticks.setdefault(vid, dict.fromkeys(MODES, 0))
            modes[msg["mode"]] += 1
            changes = self.transitions.setdefault(vid, [])
            before = changes[-1]["to"] if changes else "nominal"
            if msg["mode"] != before and len(changes) < MAX_TRANSITIONS:
                changes.append({"t": msg["t"], "from": before, "to": msg["mode"], "causes": list(msg["causes"])})
        elif kind == "cmd":
            self.last_cmd[vid] = msg["u"]
        elif kind == "formation":
            self.last_formation = msg
        elif kind == "packet" and not (self.water is not None and self.water.in_slot(msg)):
            return None  # refused and counted when its tick was taken (take_state)
        elif kind == "status":
            self.solve_ms[vid].append(msg["solve_ms"])
            if "cpu_ms" in msg:
                self.cpu_ms[vid].append(msg["cpu_ms"])
            self.statuses[vid][msg["status"]] = self.statuses[vid].get(msg["status"], 0) + 1
            if msg["status"].startswith("bridge:"):  # the vehicle node's sign of a bridge's fault
                self.faulted_ticks[vid] += 1
            self._count_faults(vid, msg["status"])
            self.vehicle_rejects[vid] = msg["rejected"]
            if "late_inputs" in msg:
                self.late_inputs[vid] = msg["late_inputs"]
        t = msg.get("t", arrived_t)
        if not (math.isfinite(t) and 0 <= t <= arrived_t + LOG_LEAD_S):  # a time of its own that makes no sense
            t = arrived_t
        return t

    # --- what goes out ------------------------------------------------------------------------------------------
    def missing(self, k: int) -> list[str]:
        """The vehicles whose state of tick k has not come, of those the barrier waits for: not one that is lost,
        nor one admitted in place of a lost one before its first clock."""
        return [vid for vid in self.ids if self._awaited(vid, k)
                and (vid not in self.states or self.states[vid]["k"] < k)]

    def _awaited(self, vid: str, k: int) -> bool:
        if vid in self.out:
            return False
        joins = self._joining.get(vid, 0)
        return joins is not None and k >= joins

    @property
    def flying(self) -> bool:
        """Whether every vehicle is in the barrier (none lost or on its way back)."""
        return not self.out and not self._joining

    def clock(self, k: int) -> bytes:
        """Clock k, with every vehicle's environment for the tick (from all states of tick k, which must be held),
        each vehicle's plan to use, and the leader's position when a follower's simulated relative fix reads it;
        from now on the states of tick k + 1 may come. MessageError if the environment cannot be sent (a current
        beyond what a clock may carry)."""
        t = k * self.scenario.ts
        etas = [self._eta(vid) for vid in self.ids]
        leader = self._eta(self.scenario.leader.id)[0:3] if self._leader_for_fixes else None
        identity = None
        if self.identity is not None:
            identity = {**self.identity.fields(), "instances": [
                "" if vid in self.out else self.instances.get(vid, "") for vid in self.ids]}
        packets = None if self.water is None else self.water.deliveries(k, self._positions())
        clock = encode_clock(k, t, dict(zip(self.ids, self.scenario.environment.envs_for(etas))),
                             {vid: min(self.plan_k.get(vid, 0), k) for vid in self.ids}, leader, identity, packets)
        for vid, joins in self._joining.items():
            if joins is None:  # named in this clock: it serves it, and the barrier waits for its next state
                self._joining[vid] = k + 1
        self.t = t
        self.awaited = k + 1
        return clock

    def stop(self) -> bytes:
        """The clock that tells every vehicle to stop."""
        return encode("clock", k=0, t=self.t, stop=True)

    def vehicle_summary(self, vid: str, realtime: bool) -> dict[str, Any]:
        out = {"solve_ms": percentiles(self.solve_ms[vid] or [0.0]), "status": self.statuses[vid],
               "rejected_by_vehicle": self.vehicle_rejects[vid]}
        if realtime:
            out["late_inputs"] = self.late_inputs[vid]
        if vid in self.health_ticks:
            out["health_s"] = {mode: n * self.scenario.ts for mode, n in self.health_ticks[vid].items()}
            out["transitions"] = self.transitions.get(vid, [])
        out["faulted_s"] = self.faulted_ticks[vid] * self.scenario.ts
        if self.faults_raised[vid]:
            out["faults_raised"] = dict(sorted(self.faults_raised[vid].items()))
        return out

    def _count_faults(self, vid: str, status: str) -> None:
        """Each bridge fault code that a status names and the vehicle's previous one did not: one more time raised
        (an EKF origin change stands for a tick or two; the seconds under faults are ``faulted_ticks``)."""
        codes = set(status.removeprefix("bridge:").split(",")) if status.startswith("bridge:") else set()
        raised = self.faults_raised[vid]
        for code in sorted(codes - self._fault_codes[vid]):
            if code in raised or len(raised) < MAX_FAULT_CODES:  # a vehicle's own words: a bounded table
                raised[code] = raised.get(code, 0) + 1
        self._fault_codes[vid] = codes

    def faulted(self) -> list[str]:
        """The vehicles that spent any tick under a bridge's fault (neutral commands, stale telemetry)."""
        return [vid for vid, n in self.faulted_ticks.items() if n]

    def unhealthy(self) -> list[str]:
        """The followers that spent any tick out of mode ``nominal`` (vehicles/monitor.py): a run with one did
        not hold its formation throughout, whatever its solver said."""
        return [vid for vid, modes in self.health_ticks.items() if modes["degraded"] or modes["safe"]]

    def link_summary(self) -> dict[str, Any] | None:
        """An acoustic link's packets (vehicles/link.py), for the run's summary; None without one."""
        return None if self.water is None else self.water.summary()

    # --- inside ------------------------------------------------------------------------------------------------
    def _eta(self, vid: str) -> np.ndarray:
        """A vehicle's newest eta, or where the scenario starts it when none is held (a vehicle lost before its
        first state is out of the barrier, but the water still has it where it was put)."""
        state = self.states.get(vid)
        return np.asarray(state["eta"]) if state is not None else self.scenario.vehicle(vid).x0[0:6]

    def _positions(self) -> dict[str, np.ndarray]:
        """Each vehicle's newest NED position, as the water between them sees it."""
        return {vid: np.asarray(self.states[vid]["eta"])[0:3] for vid in self.ids if vid in self.states}

    def _out_of_time(self, msg: Mapping[str, Any], state: Mapping[str, Any]) -> bool:
        """A state (alone or in a tick) that its vehicle cannot be at is refused and counted: one of a tick no
        vehicle can have reached yet would stand for that vehicle at every barrier and deadline to come, whatever
        the vehicle really did; one older than the state held (a replay or a stray) would put the vehicle back
        behind a barrier it has passed, and a vehicle sends each state once (a copy would be logged twice)."""
        held = self.states.get(state["id"])
        if state["k"] > self.awaited:
            why = f"ahead of tick {self.awaited}: the latest the fleet can be at"
        elif held is not None and state["k"] <= held["k"]:
            why = f"not newer than its state of tick {held['k']} already held"
        else:
            return False
        self.rejects.add(MessageError("value", f"{msg['kind']} of {msg['id']!r} with a state of tick {state['k']}, "
                                               f"{why}", msg["kind"]))
        return True

    def _in_order(self, msg: Mapping[str, Any]) -> bool:
        """Whether a message is newer than the last one of its kind from its sender (refused and counted if not).
        Each sender numbers what it sends: a vehicle its plans, commands, statuses and estimates by their tick, the
        leader its formations by their sequence, the supervisor its clocks; one not newer is a replay or a copy,
        and is neither logged twice nor taken into the books. States are ordered when taken (take_state); a stop
        clock and the requests and controls of operators carry no order."""
        kind = msg["kind"]
        order = msg.get("seq") if kind == "formation" else msg.get("k")
        if kind in UNORDERED or order is None or msg.get("stop"):
            return True
        sender = (kind, msg.get("id"))
        last = self._last_order.get(sender)
        if last is not None and order <= last:
            self.rejects.add(MessageError("value", f"{kind} of {msg.get('id') or 'the fleet'!r} numbered {order}, "
                                                   f"not newer than its {kind} {last} already taken", kind))
            return False
        self._last_order[sender] = order
        return True

    def _name_plan(self, msg: Mapping[str, Any], state: Mapping[str, Any]) -> None:
        """The plan of this vehicle that the others are to use next: the one its tick names, else (a vehicle that
        names none sends one every tick) the plan of the state's tick. A vehicle's newest plan only ever gets
        newer: a name that goes back (a replayed or stray tick) is refused and counted, and the last one stands,
        since a plan long gone would leave every vehicle that uses it waiting."""
        vid, named = state["id"], msg.get("plan_k", state["k"])
        if "plan_k" in msg:
            self._naming.add(vid)
        elif vid in self._naming:  # a state alone (a script's) does not speak for a vehicle whose ticks name its
            return  # plans: it would name a plan the vehicle may never have sent, and its neighbours wait for it
        if named < self.plan_k.get(vid, 0):
            self.rejects.add(MessageError("value", f"{msg['kind']} of {vid!r} names plan {named}, older than its plan "
                                                   f"{self.plan_k[vid]} already named", msg["kind"]))
            return
        self.plan_k[vid] = named


class AcousticWater:
    """The water between the vehicles as an acoustic link carries it (vehicles/link.py): each packet a vehicle
    hands over in its slot goes to every other vehicle after the sound's travel and the modem's latency, or is lost
    with the link's probability at that range, or goes nowhere while the link silences its sender. Every outcome is
    a record (``take_records``: the log's ``link`` messages) and counted (``summary``)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ids = [v.id for v in scenario.vehicles]
        self.index = {vid: i for i, vid in enumerate(self.ids)}
        self.link = AcousticLink(scenario.link, scenario.ts, scenario.leader.id, [v.id for v in scenario.followers])
        self._sent: list[Mapping[str, Any]] = []  # packets handed over, not yet in the water
        self._numbers: dict[str, int] = {}  # by sender: packets sent so far (each packet's own draw of the loss)
        self._due: dict[int, list[dict[str, Any]]] = {}  # by delivery tick: the packets that arrive by then
        self.records: list[dict[str, Any]] = []
        self._taken = 0
        self.counts: dict[str, dict[str, dict[str, int]]] = {}  # sender -> recipient -> outcome -> n
        self.delays: list[float] = []

    def in_slot(self, msg: Mapping[str, Any]) -> bool:
        """Whether a packet's tick opens one of its sender's slots."""
        return self.link.sends(msg["id"], msg["k"])

    def send(self, msg: Mapping[str, Any]) -> bool:
        """A vehicle's packet, handed over; False (refused) unless its tick opens one of its sender's slots."""
        if not self.in_slot(msg):
            return False
        self._sent.append(msg)
        return True

    def deliveries(self, k: int, positions: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
        """The packets that arrive by tick k, for clock k (indices into the clock's ids). The packets handed over
        since the last clock go into the water first, each at its sender's and its recipients' newest positions
        (those of its own tick: the clock of a tick comes when every state of that tick is in)."""
        ts, sent, self._sent = self.scenario.ts, self._sent, []
        for msg in sorted(sent, key=lambda m: (m["k"], self.index[m["id"]])):
            src = msg["id"]
            if src not in positions:
                continue
            number = self._numbers.get(src, 0)
            self._numbers[src] = number + 1
            ranges = {vid: float(np.linalg.norm(positions[vid] - positions[src]))
                      for vid in self.ids if vid != src and vid in positions}
            silenced = self.link.silenced(src, msg["k"] * ts)
            for d in self.link.propagate(src, msg["k"] * ts, number, ranges):
                outcome = "silenced" if silenced else "lost" if d.lost else "delivered"
                self._record(d, msg, outcome)
                if outcome == "delivered":
                    self._due.setdefault(max(self.link.delivery_tick(d.arrival_t), k + 1), []).append(
                        {"to": self.index[d.recipient], "sender": self.index[src], "k": msg["k"],
                         "data": msg["data"]})
        return self._due.pop(k, [])

    def _record(self, d: Delivery, msg: Mapping[str, Any], outcome: str) -> None:
        self.records.append({"t": d.arrival_t, "sender": d.sender, "to": d.recipient, "k": msg["k"],
                             "sent_t": d.sent_t, "outcome": outcome, "range_m": d.range_m, "delay_s": d.delay_s,
                             "size": len(msg["data"])})
        by_outcome = self.counts.setdefault(d.sender, {}).setdefault(d.recipient, {})
        by_outcome[outcome] = by_outcome.get(outcome, 0) + 1
        if outcome == "delivered":
            self.delays.append(d.delay_s)

    def take_records(self) -> list[dict[str, Any]]:
        """The records since the last call (the process logs them as ``link`` messages)."""
        out = self.records[self._taken:]
        self._taken = len(self.records)
        return out

    def summary(self) -> dict[str, Any]:
        totals = {"delivered": 0, "lost": 0, "silenced": 0}
        for by_recipient in self.counts.values():
            for by_outcome in by_recipient.values():
                for outcome, n in by_outcome.items():
                    totals[outcome] += n
        return {"kind": "acoustic", **totals, "delay_s": percentiles(self.delays or [0.0]),
                "packets": self.counts}
