"""A vehicle's protocol as a plain object: decoded messages in, encoded messages out; no Zenoh, no wall clock, no
files.

The in-process simulation (fleet/simulation.py), a vehicle's own OS process (fleet/vehicle.py, which only wires
Zenoh to it), its warm-up and the tests all drive this one object, so they all run one tick path.

Per tick k (the timing rule of vehicles/agent.py):

1. ``accept_clock(clock)``: the supervisor's clock of tick k, if it is this vehicle's next tick;
2. ``opening(clock)``: at the first tick, the vehicle's first plan (and the leader's formation): every vehicle has
   subscribed by then, so none of them is lost;
3. the plans the clock names arrive (``hear_plan``; ``missing_plans`` says which are still awaited) with any
   formation (``hear_formation``) or formation request (``hear_formation_request``); over an acoustic link no plan
   comes (docs/link.md): the clock delivers the others' packets, from which the vehicle's ``peers`` make the
   leader's plan and the neighbours' predictions, and the leader's packets name the formation in force;
4. ``tick(clock)``: the command from the own state at t_k (a navigating follower's: its navigation estimate,
   vehicles/navigation), checked (finite, within bounds) and applied for one period by the backend; out go
   plan(k+1) when it is due and one ``tick`` message with cmd(k), status(k), a follower's health(k) and nav(k),
   state(k+1) (the truth, for a simulated vehicle), its acoustic packet of k+1 when tick k+1 opens one of its
   slots, and the tick of the newest plan sent;
5. ``prepare()``: the controller's preparation for the next tick, once the tick's messages are out.

Everything refused (a clock out of sequence, a plan the clock names that cannot come any more, a formation that is
not the leader's next) is counted in ``rejects`` and changes nothing.
"""

from __future__ import annotations

import collections
import logging
from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np

from fleet.backend import Backend
from fleet.identity import Identity
from fleet.messages import (MessageError, RejectCounter, clock_env, clock_instances, clock_plan_k, decode_schedule,
                            encode, encode_formation, encode_tick, state_fields)
from vehicles.agent import PLAN_HORIZON, TickResult, VehicleAgent
from vehicles.arrays import all_finite
from vehicles.control.mpc import safe_command
from vehicles.control.reference import Plan
from vehicles.formation import FormationSchedule
from vehicles.frames import moved_on
from vehicles.models import make_env
from vehicles.control.leader import LeaderController, programmed_input
from vehicles.link import AcousticLink
from vehicles.navigation import NavEstimate, Navigator
from vehicles.packets import LEADER, STATE, PacketError
from vehicles.peers import LeaderReplica, Peers, leader_layout, start_packet
from vehicles.scenario import Scenario

log = logging.getLogger("fleet.vehicle")

PLAN_HISTORY = 4  # plans kept per sender: a fast neighbour may already have sent tick k+1's when tick k is served
FORMATION_HISTORY = 4  # formations held between two ticks
FUTURE_SLACK = 2  # periods: real time, how far a clock may seem ahead of the time since this vehicle was ready
LOGGED_REFUSALS = 3  # clocks refused that are also logged; a flood shows only in the count
LEARN_SIGMA_M = 0.5  # m: a navigation estimate less certain than this (horizontal 1-sigma) teaches no disturbance
LOST_CLEARANCE_MPS = 0.1  # m/s: how fast the clearance kept from a lost neighbour's last plan grows
MAX_LOST_CLEARANCE_M = 20.0  # m: and at most


@dataclass(frozen=True)
class Resume:
    """Where a restarted vehicle takes over from the process it replaces (the supervisor's books): the tick of its
    newest state and that state, the command it had, and the formation in force (a formation message, or None)."""

    k: int
    x: np.ndarray
    command: np.ndarray | None = None
    formation: Mapping[str, Any] | None = None

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> "Resume":
        """From ``SupervisorNode.resume_record``'s plain form (JSON)."""
        command = record.get("command")
        return cls(int(record["k"]), np.asarray(record["x"], dtype=float),
                   None if command is None else np.asarray(command, dtype=float), record.get("formation"))


@dataclass(frozen=True)
class Outgoing:
    """One message to publish: its kind ("plan", "tick" or "formation", the vehicle's publishers) and bytes."""

    kind: str
    payload: bytes


class VehicleNode:
    """One vehicle's side of the fleet protocol (module docstring); ``realtime`` selects the real-time clock rule."""

    def __init__(self, scenario: Scenario, vid: str, backend: Backend, *, realtime: bool = False,
                 rejects: RejectCounter | None = None, identity: Identity | None = None,
                 instance: str | None = None, resume: Resume | None = None) -> None:
        self.scenario = scenario
        self.id = vid
        self.spec = scenario.vehicle(vid)
        self.model = self.spec.model
        self.backend = backend
        self.realtime = realtime
        self.rejects = rejects if rejects is not None else RejectCounter()
        self.agent = VehicleAgent(self.spec, scenario)
        self.leader_id = scenario.leader.id
        self.peers = self._peers() if scenario.acoustic else None  # an acoustic link: the others from their packets
        # whose plans a tick needs: a follower's leader and neighbours; the leader needs none, and over an acoustic
        # link no vehicle hears another's plans (only its packets, which the clocks deliver)
        self.plan_sources: tuple[str, ...] = () if self.is_leader or self.peers is not None \
            else (self.leader_id, *self.agent.neighbour_ids)
        self._plans = {src: collections.deque(maxlen=PLAN_HISTORY) for src in self.plan_sources}
        self._built: dict[str, tuple[Mapping[str, Any], Plan]] = {}  # by sender: the last message built, its plan
        self._formations: collections.deque[Mapping[str, Any]] = collections.deque(maxlen=FORMATION_HISTORY)
        self._request_seq: dict[str, int] = {}  # by sender: the number of the newest formation request heard
        self._requests: collections.deque[Mapping[str, Any]] = collections.deque()  # emptied every tick: each
        # request heard is taken or refused and counted, however many came
        self.formation_seq = 0
        self.plan_k: int | None = None  # the tick of the newest plan sent (None: none yet)
        self.last_k = -1  # the last tick served
        self.deadline_misses = 0  # real time: clocks skipped because the vehicle was late
        self.late_inputs = 0  # real time: ticks served without every plan the clock named
        self.clocks_refused = 0
        self.backend_failures = 0  # ticks whose command the backend could not apply (the last state stands)
        self.unusable_commands = 0  # ticks whose controller's command was replaced by the safe command
        self.navigator = None if self.spec.navigation is None else Navigator(self.spec.navigation, self.model,
                                                                              self.spec.x0)
        self.last_nav: NavEstimate | None = None  # the navigation estimate of the last tick, if it navigates
        self.last_result: TickResult | None = None  # the last tick's controller result and applied command
        self.last_command: np.ndarray | None = None
        self._started = False
        self.identity = identity  # the run's, as this process knows it (None: no admission, fleet/identity.py)
        self.instance = instance
        self._flying: dict[str, str] = {}  # by vehicle: the process the newest clock names as flying it
        self._lost_since: dict[str, float] = {}  # by neighbour the clock names as flown by none: since when
        self.clocks_not_admitted = 0  # clocks that did not name this process (not, or not yet, admitted)
        self.resumed = resume is not None  # a restart, taking over from a lost process
        self._resuming = self.resumed  # its first clock may be any tick from the resumed one on
        self._clock_offset = 0.0  # real time: s of the fleet's time at this vehicle's ready (a restart's: its first
        # clock's)
        if resume is not None:
            self._resume(resume)
        self._missed = range(0)  # real time: the ticks passed over before the accepted clock's (tick())
        self.missed_ticks = 0  # real time: periods integrated with the last command, the vehicle being late

    @property
    def is_leader(self) -> bool:
        return self.agent.is_leader

    @property
    def hears_formations(self) -> bool:
        """Whether formation announcements reach this vehicle over Zenoh: a follower's, unless the link is acoustic
        (the leader's packets then say which formation of the preloaded set is in force)."""
        return not self.is_leader and self.peers is None

    def _peers(self) -> Peers:
        """What this vehicle knows of the others through an acoustic link: at first, where the scenario starts
        them (vehicles/peers.py)."""
        sc, leader = self.scenario, self.scenario.leader
        link = AcousticLink(sc.link, sc.ts, leader.id, [v.id for v in sc.followers])
        program = leader.program  # a program leader's (None for a mission or a pilot)
        replica = LeaderReplica(leader.model, sc.ts, PLAN_HORIZON, program, leader.announce)
        peers = Peers(self.id, link, sc.link, sc.ts, leader.id, leader_layout(leader.model), replica,
                      self.agent.neighbour_ids, sc.formations)
        if not self.is_leader:
            start_inputs = leader.model.command_holding(leader.x0[leader.model.actuator_slice])
            if program is not None:
                start_inputs = programmed_input(leader.model, program, 0.0)
            peers.know(leader.id, start_packet(LEADER, 0, leader.x0, start_inputs))
            for src in self.agent.neighbour_ids:
                peers.know(src, start_packet(STATE, 0, sc.vehicle(src).x0, np.zeros(0)))
        return peers

    def _resume(self, resume: Resume) -> None:
        """Take over at tick ``resume.k``: the command it had (for the periods missed before its first clock) and
        the formation in force, with its sequence number (the leader counts on from it)."""
        self.last_k = resume.k - 1
        self.last_command = resume.command
        if resume.formation is not None:
            try:
                schedule = self._fitting(decode_schedule(resume.formation), "formation")
            except MessageError as exc:
                self.rejects.add(exc)
                return
            self.agent.set_schedule(schedule)
            self.formation_seq = int(resume.formation["seq"])
            if self.peers is not None:
                self.peers.formation_index = self.scenario.formations.index(schedule)
                self.peers.formation_seq = self.formation_seq

    def sender(self) -> dict[str, str]:
        """What this process's ticks say of it: its instance and the run's identity (fleet/identity.py)."""
        if self.identity is None or self.instance is None:
            return {}
        return {"instance": self.instance, **self.identity.fields()}

    def _instance_field(self) -> dict[str, str]:
        """What its plans and formations say of it: its instance, when it has a run identity."""
        return {"instance": self.instance} if self.sender() else {}

    # --- what comes in ------------------------------------------------------------------------------------------
    def hear_plan(self, msg: Mapping[str, Any]) -> None:
        """A decoded plan; kept (the last few per sender, in the order of their ticks) if this vehicle uses its
        sender's plans and it is newer than the newest held. A sender sends each plan once, in order, so one of a
        tick already held or older is a replay or a copy: refused and counted, it never stands for a newer one."""
        held = self._plans.get(msg["id"])
        if held is None:
            self.rejects.add(MessageError("value", f"plan of {msg['id']!r}, whose plans {self.id} does not use",
                                          "plan"))
            return
        if held and msg["k"] <= held[-1]["k"]:
            self.rejects.add(MessageError("value", f"plan of {msg['id']!r} of tick {msg['k']}, not newer than its "
                                                   f"plan of tick {held[-1]['k']} already held", "plan"))
            return
        held.append(msg)

    def hear_formation(self, msg: Mapping[str, Any]) -> None:
        """A decoded formation announcement (a follower takes it at its next tick, if it is the leader's next)."""
        if self.is_leader:
            self.rejects.add(MessageError("value", "a formation announcement heard by the leader", "formation"))
            return
        self._formations.append(msg)

    def hear_formation_request(self, msg: Mapping[str, Any]) -> None:
        """A decoded formation request (the leader takes the last good one at its next tick). Each sender numbers
        its requests: one not newer than the last heard from its sender is a replay, refused and counted."""
        if not self.is_leader:
            self.rejects.add(MessageError("value", f"a formation request heard by follower {self.id}",
                                          "formation_request"))
            return
        sender, seq = msg.get("from", ""), msg["seq"]
        last = self._request_seq.get(sender)
        if last is not None and seq <= last:
            self.rejects.add(MessageError("value", f"formation request of {sender or 'no sender'!r} numbered {seq}, "
                                                   f"not newer than its request {last} already heard",
                                          "formation_request"))
            return
        self._request_seq[sender] = seq
        self._requests.append(msg)

    def accept_clock(self, clock: Mapping[str, Any], since_ready: float = 0.0) -> bool:
        """Whether ``clock`` is this vehicle's next tick; refused and counted if not.

        In lockstep the next tick is k + 1 after tick k (0 first). In real time it is any later tick, but not one
        from the future: tick k is due k periods after tick 0, which comes after this vehicle was ready, so at most
        ``since_ready`` (s since this vehicle said it was ready) plus FUTURE_SLACK periods. A vehicle that fell
        behind, or clocks that come in a burst after the supervisor stalled, meet that however long the stall.
        Its time must be k * ts. A stray or hostile clock from far ahead would otherwise step the plant and leave
        the vehicle waiting for plans that never come (in real time: make every true tick after it look old)."""
        k, t = clock["k"], clock["t"]
        if not self._admits(clock):
            return False
        ts = self.scenario.ts
        expected = self.last_k + 1
        if self.realtime:  # a restart takes over at whatever tick the fleet is at, and is bounded from there on
            ok = k >= expected and (self._resuming or k * ts <= since_ready + self._clock_offset + FUTURE_SLACK * ts)
            if ok and self._resuming:
                self._clock_offset = k * ts - since_ready
        else:
            ok = k >= expected if self._resuming else k == expected  # a restart takes over at the fleet's tick
        ok = ok and abs(t - k * ts) <= 1e-6 * max(1.0, abs(k * ts))
        if ok:
            self._missed = range(expected, k) if self._started or self._resuming else range(0)
            self._resuming = False
            self.last_k = k
            flying = clock_instances(clock)
            if flying is not None:
                self._flying = flying
            if self.peers is not None:
                self._hear_packets(clock)
            return True
        later = " or later, up to now" if self.realtime else ""
        self.rejects.add(MessageError("value", f"clock of tick {k} at {t!r} s is out of sequence (expected tick "
                                               f"{expected}{later} at {expected * ts:g} s)", "clock"))
        self.clocks_refused += 1
        if self.clocks_refused <= LOGGED_REFUSALS:
            log.warning("%s: %s", self.id, self.rejects.last)
        return False

    def _admits(self, clock: Mapping[str, Any]) -> bool:
        """Whether a clock is of this run and names this process as flying its vehicle. One of another scenario or
        run is refused and counted; one that names another process (this one not, or not yet, admitted) is only
        counted. A vehicle started by hand learns the run's id from the first clock of its scenario."""
        if self.identity is None:
            return True
        why = self.identity.mismatch(clock)
        if why is not None:
            self.rejects.add(MessageError("value", f"clock of tick {clock['k']} refused: {why}", "clock"))
            return False
        if self.identity.run is None and "run" in clock:
            self.identity = Identity(clock["run"], self.identity.scenario)
        flying = clock_instances(clock)
        if flying is not None and flying.get(self.id) != self.instance:
            self.clocks_not_admitted += 1
            return False
        return True

    def clocks_skipped(self, n: int) -> None:
        """Real time: ``n`` clocks were passed over for a newer one (this vehicle was late for them)."""
        self.deadline_misses += n

    def inputs_late(self) -> None:
        """Real time: the tick is served without every plan it names (the wait for them ran out)."""
        self.late_inputs += 1

    # --- what a tick needs --------------------------------------------------------------------------------------
    def plans_needed(self, clock: Mapping[str, Any]) -> dict[str, int]:
        """By sender, the tick of the plan this tick uses: the leader's of tick k (it sends one every tick) while it
        flies, each neighbour's, and a lost leader's, that the clock names (the newest the supervisor has heard
        of)."""
        k = clock["k"]
        leader_flies = (clock_instances(clock) or {}).get(self.leader_id) != ""
        return {src: k if src == self.leader_id and leader_flies else clock_plan_k(clock, src)
                for src in self.plan_sources}

    def missing_plans(self, needed: Mapping[str, int]) -> list[str]:
        """The senders whose plan of the needed tick has not come, and no newer one either (one sender's plans
        come in order: after a newer one, the named one cannot come any more)."""
        return [src for src, k in needed.items() if not any(m["k"] >= k and self._from_flying(src, m)
                                                            for m in self._plans[src])]

    def _from_flying(self, src: str, msg: Mapping[str, Any]) -> bool:
        """Whether a plan is from the process the newest clock names as flying its sender (any, if the clock
        names none, or none now: a lost vehicle's last plan stands for it)."""
        flying = self._flying.get(src)
        return not flying or msg.get("instance", flying) == flying

    # --- what goes out ------------------------------------------------------------------------------------------
    def ready(self) -> Outgoing:
        """The state of tick 0, alone in a tick message (with its acoustic packet, if tick 0 opens one of its
        slots): the supervisor starts the clock when every vehicle has sent it."""
        k = self.last_k + 1  # 0, or the tick a restart takes over at
        x = self.backend.state()
        packet = self._packet(k, x, self.last_command)  # an acoustic link's, when tick k opens a slot of its
        return Outgoing("tick", encode_tick(self.id, sender=self.sender(),
                                            state={"k": k, "t": k * self.scenario.ts, **state_fields(x)},
                                            **({} if packet is None else {"packet": packet})))

    def opening(self, clock: Mapping[str, Any]) -> list[Outgoing]:
        """At the first tick served: the leader's formation and the vehicle's first plan; later, nothing."""
        if self._started:
            return []
        self._started = True
        out = [self._formation_message()] if self.is_leader and not self.resumed else []  # a restart's is heard
        plan = self._plan_message(clock["k"], clock["t"], self.backend.state())
        return out + ([plan] if plan is not None else [])

    def tick(self, clock: Mapping[str, Any]) -> list[Outgoing]:
        """Serve tick k of an accepted clock (module docstring): the messages to publish, in order."""
        k, t = int(clock["k"]), float(clock["t"])
        ts = self.scenario.ts
        needed = self.plans_needed(clock)
        self._count_passed(needed, k)
        if not self.backend.simulated:  # a real vehicle's reachable commands (its pilot gain may change in flight)
            self.agent.limit_inputs(*self.backend.reachable)
        caught_up = bool(self._missed)
        out = self._catch_up(clock) + self._take_formations()
        x_true = self.backend.state()
        leader_plan, leader_age = None, 0.0
        if self.peers is not None:
            if not self.is_leader:
                leader_plan = self.peers.leader_plan(t)
                leader_age = self.peers.age(self.leader_id, t)
            neighbours = self.peers.neighbour_plans(t, PLAN_HORIZON, leader_plan, self.agent.schedule)
        else:
            neighbours = [self._as_obstacle(src, p, t) for src in self.agent.neighbour_ids
                          if (p := self._plan_of(src, k)) is not None]
            if not self.is_leader:
                leader_plan = self._plan_of(self.leader_id, k)
                leader_age = self._age_of(self.leader_id, k, t)
        x, sigma = self._navigate(t, clock, x_true, leader_plan)
        if not self.is_leader and leader_plan is None:  # real time, the leader's plan late: hold the own motion
            leader_plan = self.agent.own_motion(t, x)
        # the controller learns the water from a state it can trust: not a bridge's stale one, nor a navigation
        # estimate still converging (a fix then moves it by metres, which is no current), nor one after missed
        # periods (the change over several periods is not one period's)
        fresh = not self.backend.faults and sigma <= LEARN_SIGMA_M and not caught_up
        result = self.agent.tick(t, x, leader_plan, neighbours, measurement_fresh=fresh, leader_age=leader_age,
                                 position_sigma=sigma)
        status = result.output.status
        command = np.asarray(result.command, dtype=float)
        if not self._usable(command):
            log.error("%s: controller produced an unusable command %s; applying the safe command", self.id, command)
            command = safe_command(self.model, self.agent.controller.u_prev, ts)
            self.unusable_commands += 1
            status = "unusable_command"
        try:
            x_next = self.backend.apply(command, self._env(clock), ts)
        except Exception as exc:  # a simulated plant that diverged keeps its state; a bridge whose link failed
            # has its own watchdog, which sends neutral: either way the vehicle goes on, logged and in its status
            log.error("%s: tick %d: the backend failed (%s: %s); keeping the last state", self.id, k,
                      type(exc).__name__, exc)
            x_next = self.backend.state()
            self.backend_failures += 1
            status = "backend_failed"
        self.last_result, self.last_command = result, command
        # what the vehicle knows of tick k + 1: a navigating one, its estimate moved on by its velocity
        own = x_next if self.navigator is None else moved_on(x, ts)
        plan = self._plan_message(k + 1, (k + 1) * ts, own)  # k * ts, not a running sum: the same times in
        # every run, to the bit
        if plan is not None:
            out.append(plan)
        out.append(self._tick_message(k, t, command, result, status, x_next, self._packet(k + 1, own, command)))
        return out

    def prepare(self) -> None:
        """The controller's preparation for the next tick, once this tick's messages are out."""
        self.agent.prepare()

    # --- inside a tick ------------------------------------------------------------------------------------------
    def _catch_up(self, clock: Mapping[str, Any]) -> list[Outgoing]:
        """Real time, the ticks this vehicle missed (it fell behind: stopped, starved of a core): a simulated
        vehicle integrates each missed period with the command it had (in this clock's water, the newest known),
        so that its path never jumps, and sends each as a tick whose status is ``missed``. A real vehicle moved on
        by itself: its telemetry says where, and the misses are counted in its status."""
        missed, self._missed = self._missed, range(0)
        if not missed or not self.backend.simulated or self.last_command is None:
            return []
        ts, env, command = self.scenario.ts, self._env(clock), self.last_command
        out = []
        for j in missed:
            x_next = self.backend.apply(command, env, ts)
            self.missed_ticks += 1
            out.append(Outgoing("tick", encode_tick(  # naming no plan: the plans named stand
                self.id, sender=self.sender(), cmd={"k": j, "t": j * ts, "u": command},
                status={"k": j, "t": j * ts, "solve_ms": 0.0, "qp_ms": 0.0, "status": "missed", "mode": "missed",
                        "iterations": 0, "slack": {}, "rejected": self.rejects.total,
                        "deadline_misses": self.deadline_misses, "late_inputs": self.late_inputs},
                state={"k": j + 1, "t": (j + 1) * ts, **state_fields(x_next)})))
        return out

    def _plan_of(self, src: str, k: int) -> Plan | None:
        """The newest plan of ``src`` of tick k or before, built once per message (a plan that is not re-sent
        stands for many ticks)."""
        msg = self._newest(src, k)
        if msg is None:
            return None
        built = self._built.get(src)
        if built is not None and built[0] is msg:
            return built[1]
        # writable copies (the compiled code is specialised for them); checked when the message was decoded
        spread = msg.get("spread")
        plan = Plan.from_checked(np.array(msg["times"]), np.array(msg["eta"]), np.array(msg["nu"]),
                                 None if spread is None else np.array(spread))
        self._built[src] = (msg, plan)
        return plan

    def _as_obstacle(self, src: str, plan: Plan, t: float) -> Plan:
        """A neighbour's plan as the controller keeps clear of it: as it is while its vehicle flies; while the
        clock says no process flies it (lost), with a clearance growing at LOST_CLEARANCE_MPS since then, since
        its vehicle flies on without it, ever less likely to be where the plan says."""
        if self._flying.get(src) != "":
            self._lost_since.pop(src, None)
            return plan
        since = self._lost_since.setdefault(src, t)
        return replace(plan, clearance=min(LOST_CLEARANCE_MPS * (t - since), MAX_LOST_CLEARANCE_M))

    def _navigate(self, t: float, clock: Mapping[str, Any], x_true: np.ndarray,
                  leader_plan: Plan | None) -> tuple[np.ndarray, float]:
        """The state the controller gets, and its horizontal 1-sigma: the truth (0) without navigation; else the
        navigation estimate from the simulated sensors, whose relative fix reads the leader's true position (the
        clock's) and is fused against where the leader's plan puts it."""
        if self.navigator is None:
            return x_true, 0.0
        believed = None if leader_plan is None else leader_plan.at(t)[0:3]
        self.last_nav = self.navigator.update(t, x_true, clock.get("leader"), believed)
        return self.last_nav.x.copy(), self.last_nav.horizontal_sigma

    def _age_of(self, src: str, k: int, t: float) -> float:
        """Seconds since the newest plan of ``src`` of tick k or before was sent (infinite: none held)."""
        msg = self._newest(src, k)
        return float("inf") if msg is None else max(0.0, t - float(msg["t"]))

    def _newest(self, src: str, k: int) -> Mapping[str, Any] | None:
        """The newest plan message of ``src`` held of tick k or before (they are held in the order of their ticks)."""
        return next((m for m in reversed(self._plans[src]) if m["k"] <= k and self._from_flying(src, m)), None)

    def _count_passed(self, needed: Mapping[str, int], k: int) -> None:
        """Each plan the tick needs that is not held while a newer one is (pushed out by a flood, or never sent)
        is counted; the newest plan up to the tick stands in for it."""
        for src, named in needed.items():
            ticks = [m["k"] for m in self._plans[src]]
            if named not in ticks and ticks and max(ticks) > named:
                self.rejects.add(MessageError("value", f"{src}: the plan of tick {named} that the clock of tick {k} "
                                                       f"names is not held, a newer one is", "plan"))

    def _hear_packets(self, clock: Mapping[str, Any]) -> None:
        """The acoustic packets this clock delivers to this vehicle, from its leader and neighbours (the water
        delivers every vehicle's to every other; the rest are not its business). One it cannot read is refused and
        counted."""
        ids = clock.get("ids")
        packets = clock.get("packets")
        if self.is_leader or not ids or not packets or self.id not in ids:  # the leader flies by no one's
            return
        me = ids.index(self.id)
        for p in packets:
            if p["to"] != me:
                continue
            src = ids[p["sender"]]
            if src != self.leader_id and src not in self.peers.neighbour_ids:
                continue
            try:
                self.peers.hear(src, p["k"], p["data"])
            except PacketError as exc:
                self.rejects.add(MessageError("value", f"packet of {src}: {exc}", "packet"))

    def _packet(self, k: int, x: np.ndarray, command: np.ndarray | None) -> dict[str, Any] | None:
        """This vehicle's acoustic packet of its state of tick k, when tick k opens one of its slots of the link
        (vehicles/link.py); else None. The leader's carries the input its plan holds from t_k (its program's, or
        the command it flies) and the formation in force; a follower's its state alone. A state the packet cannot
        carry (vehicles/packets.py: a position beyond its range) is counted and nothing is sent."""
        peers = self.peers
        if peers is None or not peers.link.sends(self.id, k):
            return None
        t = k * self.scenario.ts
        kind, inputs = STATE, np.zeros(0)
        if self.is_leader:
            kind = LEADER
            controller = self.agent.controller
            if isinstance(controller, LeaderController):
                inputs = programmed_input(self.model, controller.program, t)
            elif command is not None:
                inputs = np.asarray(command, dtype=float)
            else:
                inputs = self.model.command_holding(np.asarray(x, dtype=float)[self.model.actuator_slice])
        try:  # the phase fits: over an acoustic link every formation has at most MAX_PACKET_PHASES (the scenario's)
            data = peers.own_packet(kind, k, x, inputs, self.agent.schedule.phase_index(t))
        except PacketError as exc:
            self.rejects.add(MessageError("value", f"own packet of tick {k} not sent: {exc}", "packet"))
            return None
        return {"k": k, "t": t, "data": data}

    def _env(self, clock: Mapping[str, Any]) -> np.ndarray:
        """This vehicle's environment from the tick's clock; still water if the clock carries none for it (a
        supervisor with another scenario: counted as a rejected clock)."""
        env = clock_env(clock, self.id)
        if env is None:
            self.rejects.add(MessageError("value", f"clock of tick {clock['k']} carries no environment for "
                                                   f"{self.id}", "clock"))
            return make_env(np.zeros(3))
        return env

    def _usable(self, command: np.ndarray) -> bool:
        """Only a finite command within the actuator bounds goes to the backend."""
        model = self.model
        return command.shape == (model.n_input,) and all_finite(command) \
            and bool((command >= model.input_lower).all()) and bool((command <= model.input_upper).all())

    def _take_formations(self) -> list[Outgoing]:
        """The leader: of the requests heard since the last tick, in order, the last good one becomes the schedule,
        announced once. A follower: every formation heard, in sequence order, that is the leader's next."""
        if self.is_leader:
            chosen = None
            while self._requests:
                try:
                    chosen = self._fitting(decode_schedule(self._requests.popleft()), "formation request")
                except MessageError as exc:
                    self.rejects.add(exc)
                    log.warning("%s: formation request refused: %s", self.id, exc)
            if chosen is None:
                return []
            self.agent.set_schedule(chosen)
            self.formation_seq += 1
            if self.peers is not None:
                self.peers.formation_index = self.scenario.formations.index(chosen)
                self.peers.formation_seq = self.formation_seq
            log.info("%s: formation changed (seq %d)", self.id, self.formation_seq)
            return [self._formation_message()]
        if self.peers is not None:
            self._take_formation_heard()
            return []
        heard = sorted(self._formations, key=lambda m: m["seq"])
        self._formations.clear()
        for msg in heard:
            self._take_formation(msg)
        return []

    def _take_formation(self, msg: Mapping[str, Any]) -> None:
        """A follower takes the leader's next schedule. The leader counts its schedules one by one, and none is
        lost on a reliable link: a jump, a replay, or a schedule for other followers is a stray or hostile
        message. It is refused and counted, and takes no sequence number, which would lock the leader out. The
        schedule in force announced again (its own sequence number) changes nothing."""
        seq = msg["seq"]
        if seq == self.formation_seq:  # the schedule in force, announced again (the leader's first announcement)
            return
        try:
            if not self._from_flying(self.leader_id, msg):
                raise MessageError("value", f"formation seq {seq} from process {msg['instance']}, not the leader's "
                                            f"flying one", "formation")
            if seq != self.formation_seq + 1:
                raise MessageError("value", f"formation seq {seq} after {self.formation_seq}: not the next",
                                   "formation")
            schedule = self._fitting(decode_schedule(msg), "formation")
        except MessageError as exc:
            self.rejects.add(exc)
            return
        self.formation_seq = seq
        self.agent.set_schedule(schedule)

    def _take_formation_heard(self) -> None:
        """Over an acoustic link, a follower takes the formation the leader's newest packet names, when it is newer
        than the one it holds (vehicles/peers.py); one it cannot take is refused and counted."""
        try:
            news = self.peers.formation_news()
        except PacketError as exc:
            self.rejects.add(MessageError("value", str(exc), "packet"))
            return
        if news is None:
            return
        self.agent.set_schedule(self.peers.take_formation(*news))
        self.formation_seq = self.peers.formation_seq
        log.info("%s: formation %d of the preloaded set heard (seq %d)", self.id, news[0], self.formation_seq)

    def _fitting(self, schedule: FormationSchedule, what: str) -> FormationSchedule:
        """A schedule for this fleet's followers, or MessageError: a slot for every follower, and for no other.
        Over an acoustic link, also one of the preloaded set: a packet carries only its number."""
        if schedule.followers != self.agent.schedule.followers:
            raise MessageError("value", f"{what} names followers {schedule.followers}, the fleet has "
                                        f"{self.agent.schedule.followers}", "formation")
        if self.peers is not None and schedule not in self.scenario.formations:
            raise MessageError("value", f"{what} is none of the scenario's {len(self.scenario.formations)} preloaded "
                                        f"formations ([formation], [[formations]]): an acoustic link carries only a "
                                        f"preloaded formation's number", "formation")
        return schedule

    # --- messages -----------------------------------------------------------------------------------------------
    def _plan_message(self, k: int, t: float, x: np.ndarray) -> Outgoing | None:
        """Plan k, if the plan policy says it is due (vehicles/plan_policy.py); else None: the last one stands."""
        plan = self.agent.plan_to_send(t, x)
        if plan is None:
            return None
        self.plan_k = k
        spread = {} if plan.spread is None else {"spread": plan.spread}
        return Outgoing("plan", encode("plan", id=self.id, k=k, t=t, times=plan.times, eta=plan.eta, nu=plan.nu,
                                       **spread, **self._instance_field()))

    def _formation_message(self) -> Outgoing:
        return Outgoing("formation", encode_formation(self.agent.schedule, self.formation_seq,
                                                      self._instance_field().get("instance")))

    def _tick_message(self, k: int, t: float, command: np.ndarray, result: TickResult, status: str,
                      x_next: np.ndarray, packet: Mapping[str, Any] | None = None) -> Outgoing:
        """cmd(k), status(k), a follower's health(k) and nav(k), and state(k+1) in one message (docs/messages.md);
        its state is the supervisor's sign that this vehicle is done with tick k. ``status``: the controller's, or
        what went wrong with its command (``unusable_command``, ``backend_failed``); a bridge's fault comes first."""
        out = result.output
        extra = {"deadline_misses": self.deadline_misses, "late_inputs": self.late_inputs} if self.realtime else {}
        faulted = bool(self.backend.faults)
        if faulted:  # a bridge's watchdog: the vehicle gets neutral commands until the fault clears; the status
            # says which faults by their codes (a key that stays the same), their ages beside it
            status = "bridge:" + ",".join(self.backend.faults)
        faults = {"faults": {code: round(float(age), 3) for code, age in self.backend.fault_ages.items()}} \
            if faulted else {}
        ts = self.scenario.ts
        extra_parts: dict[str, Any] = {}
        if result.health is not None:
            extra_parts["health"] = {"k": k, "t": t, "mode": result.health.mode, "causes": list(result.health.causes)}
        if self.last_nav is not None:
            extra_parts["nav"] = {"k": k, "t": t, **self.last_nav.message_fields()}
        if packet is not None:
            extra_parts["packet"] = packet
        return Outgoing("tick", encode_tick(
            self.id, plan_k=self.plan_k, sender=self.sender(), cmd={"k": k, "t": t, "u": command},
            status={"k": k, "t": t, "solve_ms": float(out.solve_ms), "cpu_ms": float(out.cpu_ms),
                    "qp_ms": float(out.qp_ms), "status": status[:64], "mode": out.mode[:64],
                    "iterations": int(out.iterations), "slack": {n: float(v) for n, v in out.slack.items()},
                    "rejected": self.rejects.total, **extra},
            state={"k": k + 1, "t": (k + 1) * ts, **state_fields(x_next), **faults},
            **extra_parts))
