"""One AUV's OS process: its backend (dynamics or bridge), its controller, its Zenoh session.

Per tick k (the timing rule of vehicles/agent.py, which the in-process simulation follows too):

1. wait for the supervisor's clock tick k (which carries every vehicle's environment for the tick, and names the
   plan of each vehicle to use: the leader's of tick k, each neighbour's newest) and those plans (in lockstep
   until they come; in real time for a bounded wait, then with the latest);
2. the controller computes the command from the own state at t_k (nothing is solved in a Zenoh callback);
3. the command is checked (finite, within bounds) and applied for one period;
4. publish plan(k+1) (a follower: when the scenario's plan policy says it has changed, vehicles/plan_policy.py),
   then one ``tick`` message with cmd(k), status(k), state(k+1) and the tick of its newest plan: the supervisor's
   sign that this tick is done.

A follower subscribes only to what it needs: the clock and control keys, the formation, the leader's plan and its
neighbours' plans (a bounded set). Malformed messages are dropped and counted (status.rejected). The clock,
control and formation come through callbacks; plans wait in channels that the loop drains (fleet/inbox.py says
why).
"""

from __future__ import annotations

import gc
import logging
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from fleet import keys
from fleet.backend import Backend, make_backend
from fleet.inbox import CHANNEL, LATEST, QUEUE, Inbox
from fleet.messages import (MessageError, RejectCounter, clock_env, clock_plan_k, decode, decode_schedule, encode,
                            encode_clock, encode_formation, encode_tick, state_fields)
from vehicles.agent import VehicleAgent
from vehicles.arrays import all_finite
from vehicles.control.mpc import ControlOutput, safe_command
from vehicles.control.mpc import warm_up as mpc_warm_up
from vehicles.control.reference import Plan
from vehicles.formation import FormationSchedule
from vehicles.models import make_env
from vehicles.plan_policy import PlanPolicy
from vehicles.plant import SimulatedPlant
from vehicles.scenario import Scenario, VehicleSpec

log = logging.getLogger("fleet.vehicle")

CLOCKS = ("lockstep", "realtime")
FUTURE_SLACK = 2  # periods: real time, how far a clock may seem ahead of the wall time since this vehicle was ready
SLOW_INPUT_S = 5.0  # s of waiting in lockstep for a tick's plans before the vehicle says which ones it waits for
SUPERVISOR_ID = "supervisor"


@dataclass(frozen=True)
class VehicleOptions:
    clock: str = "lockstep"
    idle_timeout: float = 60.0  # s without a clock tick before the vehicle gives up on its supervisor
    input_wait: float = 0.3  # real time: fraction of a period to wait for a tick's plans


class VehicleProcess:
    def __init__(self, scenario: Scenario, vid: str, session: zenoh.Session,
                 options: VehicleOptions | None = None, backend: Backend | None = None) -> None:
        self.options = options or VehicleOptions()
        if self.options.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, not {self.options.clock!r}")
        self.scenario = scenario
        self.spec = scenario.vehicle(vid)
        self.id = vid
        self.fleet = scenario.fleet
        self.session = session
        self.agent = VehicleAgent(self.spec, scenario)
        self.backend = backend or make_backend(self.spec, scenario)
        self.model = self.spec.model
        self.rejects = RejectCounter()
        self.inbox = Inbox(self.rejects)
        self.stop_requested = threading.Event()
        self.supervisor_gone = threading.Event()
        self.deadline_misses = 0
        self.late_inputs = 0
        self.formation_seq = 0
        self.plan_k: int | None = None  # the tick of the newest plan sent (None: none yet)
        self._plans_built: dict[str, tuple[dict[str, Any], Plan]] = {}  # by key: the last message built, and its plan
        self._last_k = -1  # the last tick served
        self._ready_at = time.monotonic()  # when this vehicle said it was ready: the supervisor's tick 0 is later
        self._clocks_refused = 0
        self._refused_formations: list[dict[str, Any]] = []  # the held formation messages refused
        self._started = False
        try:
            self._declare()
        except BaseException:  # a bridge has armed its vehicle by now: it must not be left so, with nobody to steer
            self.backend.close()
            raise

    # --- Zenoh wiring ------------------------------------------------------------------------------------------
    def _declare(self) -> None:
        f, s = self.fleet, self.session
        # the fleet's own keys, made (and their fleet id checked) once, not at every look at the inbox
        self.clock_key, self.control_key = keys.clock(f), keys.control(f)
        self.formation_key, self.formation_request_key = keys.formation(f), keys.formation_request(f)
        self.leader_plan_key = keys.plan(f, self.scenario.leader.id)
        self.neighbour_keys = [keys.plan(f, n) for n in self.agent.neighbour_ids]
        # whose plans a tick needs (a follower's: the leader's and its neighbours'), by key
        self._plan_sources = {} if self.agent.is_leader else {
            self.leader_plan_key: self.scenario.leader.id, **dict(zip(self.neighbour_keys, self.agent.neighbour_ids))}
        subscriptions = [(self.clock_key, QUEUE), (self.control_key, QUEUE)]
        if self.agent.is_leader:
            subscriptions.append((self.formation_request_key, QUEUE))
        else:
            subscriptions += [(self.formation_key, LATEST), (self.leader_plan_key, CHANNEL)]
            subscriptions += [(k, CHANNEL) for k in self.neighbour_keys]
        self._subscribers = [self.inbox.subscribe(s, k, how) for k, how in subscriptions]
        self._watch = s.liveliness().declare_subscriber(keys.alive(f, SUPERVISOR_ID), self._on_supervisor)

        def publisher(key: str) -> zenoh.Publisher:
            return s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                       reliability=zenoh.Reliability.RELIABLE)

        self.pub = {kind: publisher(keys.vehicle_key(f, self.id, kind)) for kind in ("tick", "plan")}
        if self.agent.is_leader:
            self.pub["formation"] = publisher(self.formation_key)
        self._token = s.liveliness().declare_token(keys.alive(f, self.id))

    def _on_supervisor(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self.supervisor_gone.set()

    def close(self) -> None:
        for sub in self._subscribers:
            sub.undeclare()
        self._watch.undeclare()
        self._token.undeclare()
        self.backend.close()

    # --- publishing --------------------------------------------------------------------------------------------
    def _publish_plan(self, k: int, t: float, x: np.ndarray) -> None:
        """Plan k, if the plan policy says it is due (vehicles/plan_policy.py); else the last one sent stands."""
        plan = self.agent.plan_to_send(t, x)
        if plan is None:
            return
        self.pub["plan"].put(encode("plan", id=self.id, k=k, t=t, times=plan.times, eta=plan.eta, nu=plan.nu))
        self.plan_k = k

    def _publish_formation(self) -> None:
        self.pub["formation"].put(encode_formation(self.agent.schedule, self.formation_seq))

    def _publish_ready(self, x: np.ndarray) -> None:
        """The state of tick 0, alone: the supervisor starts the clock when every vehicle has sent it."""
        self.pub["tick"].put(encode_tick(self.id, state={"k": 0, "t": 0.0, **state_fields(x)}))

    def _publish_tick(self, k: int, t: float, command: np.ndarray, out: ControlOutput, x_next: np.ndarray) -> None:
        """cmd(k), status(k) and state(k+1) in one sample (docs/messages.md); its state is the supervisor's sign
        that this vehicle is done with tick k."""
        slack = {name: float(v) for name, v in out.slack.items()}
        extra = {"deadline_misses": self.deadline_misses, "late_inputs": self.late_inputs} \
            if self.options.clock == "realtime" else {}
        status = out.status
        faults = getattr(self.backend, "faults", None)
        if faults:  # a bridge's watchdog: the vehicle gets neutral commands until the fault clears
            status = f"bridge:{getattr(self.backend, 'status_text', 'fault')}"
        ts = self.scenario.ts
        self.pub["tick"].put(encode_tick(
            self.id, plan_k=self.plan_k, cmd={"k": k, "t": t, "u": command},
            status={"k": k, "t": t, "solve_ms": float(out.solve_ms), "cpu_ms": float(out.cpu_ms),
                    "qp_ms": float(out.qp_ms), "status": status[:64], "mode": out.mode[:64],
                    "iterations": int(out.iterations), "slack": slack, "rejected": self.rejects.total, **extra},
            state={"k": k + 1, "t": (k + 1) * ts, **state_fields(x_next)}))

    # --- one tick ----------------------------------------------------------------------------------------------
    def _inputs(self, clock: dict[str, Any]) -> None:
        """Wait for this tick's plans: the leader's of tick k (it sends one every tick), each neighbour's that the
        clock names (the newest it has sent); in lockstep until they come, in real time for a bounded time (the
        supervisor may not have heard a late neighbour's newest plan: its older one is then used)."""
        k = clock["k"]
        needed = {key: k if key == self.leader_plan_key else clock_plan_k(clock, vid)
                  for key, vid in self._plan_sources.items()}
        if self.options.clock == "realtime":
            if not self.inbox.wait_until(lambda: self.inbox.have_plans(needed),
                                         self.options.input_wait * self.scenario.ts):
                self.late_inputs += 1
        else:
            waited = time.monotonic()
            while not self.inbox.wait_until(lambda: self.inbox.have_plans(needed), 0.5):
                if self.stop_requested.is_set() or self.supervisor_gone.is_set():
                    raise _Stop()
                if waited is not None and time.monotonic() - waited > SLOW_INPUT_S:  # once, naming what is late
                    log.warning("%s: tick %d: still waiting for %s", self.id, k, ", ".join(
                        f"{key} of tick {needed[key]}" for key in self.inbox.missing(needed)))
                    waited = None
        for key in self.inbox.passed(needed):  # the newest plan up to tick k stands in for it (_plan_of)
            self.rejects.add(MessageError("value", f"{key}: the plan of tick {needed[key]} that the clock of tick {k} "
                                                   f"names is not held, a newer one is", "plan"))

    def _plan_of(self, key: str, k: int) -> Plan | None:
        """The newest plan on ``key`` of tick k or before, built once per message (a plan that is not re-sent
        stands for many ticks)."""
        msg = self.inbox.at_tick(key, k)
        if msg is None:
            return None
        built = self._plans_built.get(key)
        if built is not None and built[0] is msg:
            return built[1]
        # writable copies (the compiled code is specialised for them); checked when the message was decoded
        plan = Plan.from_checked(np.array(msg["times"]), np.array(msg["eta"]), np.array(msg["nu"]))
        self._plans_built[key] = (msg, plan)
        return plan

    def _env(self, clock: dict[str, Any]) -> np.ndarray:
        """This vehicle's environment from the tick's clock; still water if the clock carries none for it (a
        supervisor with another scenario: counted as a rejected clock)."""
        env = clock_env(clock, self.id)
        if env is None:
            self.rejects.add(MessageError("value", f"clock of tick {clock['k']} carries no environment for "
                                                   f"{self.id}", "clock"))
            return make_env(np.zeros(3))
        return env

    def _apply_formation_updates(self) -> None:
        if self.agent.is_leader:
            # every request queued, in order; the last good one is the schedule, announced once this tick (a
            # follower holds only the last few formations, so a burst of them must not push one out)
            chosen = None
            while (item := self.inbox.next_queued_of(self.formation_request_key)) is not None:
                try:
                    chosen = self._fitting(decode_schedule(item), "formation request")
                except MessageError as exc:
                    self.rejects.add(exc)
                    log.warning("%s: formation request refused: %s", self.id, exc)
            if chosen is not None:
                self.agent.set_schedule(chosen)
                self.formation_seq += 1
                self._publish_formation()
                log.info("%s: formation changed (seq %d)", self.id, self.formation_seq)
            return
        # every schedule held, in sequence: the leader announces one a tick, and this vehicle may have missed a look
        held = sorted(self.inbox.recent(self.formation_key), key=lambda m: m["seq"])
        # the messages refused, kept while held (so bounded, however long the run), each counted once
        self._refused_formations = [r for r in self._refused_formations if any(r is m for m in held)]
        for msg in held:
            if msg["seq"] > self.formation_seq and not any(msg is r for r in self._refused_formations):
                self._take_formation(msg)

    def _take_formation(self, msg: dict[str, Any]) -> None:
        """A follower takes the leader's next schedule. The leader counts its schedules one by one, and none is
        lost on a reliable link: a jump, or a schedule for other followers, is a stray or hostile message. It is
        refused and counted once, and it takes no sequence number, which would lock the leader out."""
        seq = msg["seq"]
        try:
            if seq != self.formation_seq + 1:
                raise MessageError("value", f"formation seq {seq} after {self.formation_seq}: not the next",
                                   "formation")
            schedule = self._fitting(decode_schedule(msg), "formation")
        except MessageError as exc:
            self._refused_formations.append(msg)
            self.rejects.add(exc)
            return
        self.formation_seq = seq
        self.agent.set_schedule(schedule)

    def _fitting(self, schedule: FormationSchedule, what: str) -> FormationSchedule:
        """A schedule for this fleet's followers, or MessageError: a slot for every follower, and for no other."""
        if schedule.followers != self.agent.schedule.followers:
            raise MessageError("value", f"{what} names followers {schedule.followers}, the fleet has "
                                        f"{self.agent.schedule.followers}", "formation")
        return schedule

    def _checked(self, command: np.ndarray) -> np.ndarray:
        """Only a finite command within the actuator bounds goes to the backend."""
        if command.shape == (self.model.n_input,) and all_finite(command) \
                and (command >= self.model.input_lower).all() and (command <= self.model.input_upper).all():
            return command
        log.error("%s: controller produced an unusable command %s; applying the safe command", self.id, command)
        return safe_command(self.model, self.agent.controller.u_prev, self.scenario.ts)

    def tick(self, clock: dict[str, Any]) -> None:
        """One period, on the supervisor's clock message of tick k (module docstring)."""
        k, t = int(clock["k"]), float(clock["t"])
        if not self._started:
            # The first plans go out on the first tick, not at start-up: by then every vehicle has subscribed
            # (the supervisor saw all their first states), so none of them is lost.
            self._started = True
            if self.agent.is_leader:
                self._publish_formation()
            self._publish_plan(k, t, self.backend.state())
        self._inputs(clock)
        self._apply_formation_updates()
        x = self.backend.state()
        neighbours = [p for key in self.neighbour_keys if (p := self._plan_of(key, k)) is not None]
        leader_plan = None if self.agent.is_leader else self._plan_of(self.leader_plan_key, k)
        if leader_plan is None and not self.agent.is_leader:
            leader_plan = Plan.from_state(t, x[0:6], x[6:12], 40 * self.scenario.ts, self.scenario.ts)
        if hasattr(self.agent.controller, "measurement_fresh"):
            self.agent.controller.measurement_fresh = not getattr(self.backend, "faults", ())
        result = self.agent.tick(t, x, leader_plan, neighbours)
        command = self._checked(np.asarray(result.command, dtype=float))
        try:
            x_next = self.backend.apply(command, self._env(clock), self.scenario.ts)
        except Exception as exc:  # a simulated plant that diverged keeps its state; a bridge whose link failed
            # has its own watchdog, which sends neutral: either way the vehicle goes on, logged
            log.error("%s: tick %d: the backend failed (%s: %s); keeping the last state", self.id, k,
                      type(exc).__name__, exc)
            x_next = self.backend.state()
        self._publish_plan(k + 1, (k + 1) * self.scenario.ts, x_next)  # the in-process run's times, to the bit
        self._publish_tick(k, t, command, result.output, x_next)
        self.agent.prepare()  # while the fleet finishes the tick, not between the next clock and its command

    # --- the loop ----------------------------------------------------------------------------------------------
    def warm_up(self) -> None:
        """One throwaway tick on a fresh copy of the controller, before reporting ready: the first call of the
        compiled code loads and specialises it (about 0.6 s), which must not land in the first real period.
        Then everything loaded so far is frozen out of the garbage collector, whose full passes over it took
        30 ms in the middle of a step."""
        warm_up_agent(self.spec, self.scenario)
        gc.freeze()

    def run(self) -> int:
        """Serve ticks until the supervisor says stop (0), or it is gone or silent (3)."""
        self.warm_up()
        self._publish_ready(self.backend.state())
        self._ready_at = time.monotonic()
        last_tick = time.monotonic()
        try:
            while not self.stop_requested.is_set():
                if self._control_stop():
                    return 0
                clock = self._next_clock()
                if clock is None:
                    self.inbox.drain()  # keep counting what arrives (and rejecting floods) while idle
                    if self.supervisor_gone.is_set():
                        log.warning("%s: the supervisor is gone; stopping", self.id)
                        return 3
                    if time.monotonic() - last_tick > self.options.idle_timeout:
                        log.error("%s: no clock tick for %.0f s; stopping", self.id, self.options.idle_timeout)
                        return 3
                    continue
                last_tick = time.monotonic()
                if clock.get("stop"):
                    return 0
                if self._in_sequence(clock):
                    self.tick(clock)
        except _Stop:
            pass
        return 0

    def _in_sequence(self, clock: dict[str, Any]) -> bool:
        """A clock is this vehicle's next tick: in lockstep tick k + 1 after tick k (0 first); in real time a later
        tick, but not one from the future: tick k is due k periods after tick 0, and tick 0 comes after this vehicle
        was ready, so k periods must have passed since then (FUTURE_SLACK more for clocks that run apart). A vehicle
        that fell behind, or clocks that come in a burst after the supervisor stalled, still meet that, however long
        the stall. Its time must be k * ts. Anything else (a stray or hostile clock: a tick from far ahead would have
        stepped the plant and left the vehicle waiting for plans that never come, or in real time made every true
        tick after it look old) is refused and counted."""
        k, t = clock["k"], clock["t"]
        ts = self.scenario.ts
        expected = self._last_k + 1
        if self.options.clock == "lockstep":
            ok = k == expected
        else:  # the supervisor sends tick k k periods after tick 0, which comes after this vehicle was ready
            ok = k >= expected and k * ts <= time.monotonic() - self._ready_at + FUTURE_SLACK * ts
        ok = ok and abs(t - k * ts) <= 1e-6 * max(1.0, abs(k * ts))
        if ok:
            self._last_k = k
        else:
            later = " or later, up to now" if self.options.clock != "lockstep" else ""
            self.rejects.add(MessageError("value", f"clock of tick {k} at {t!r} s is out of sequence (expected tick "
                                                   f"{expected}{later} at {expected * ts:g} s)", "clock"))
            self._clocks_refused += 1
            if self._clocks_refused <= 3:  # the first few in the log; a flood only in the count
                log.warning("%s: %s", self.id, self.rejects.last)
        return ok

    def _control_stop(self) -> bool:
        item = self.inbox.next_queued_of(self.control_key)
        return item is not None and item["command"] == "stop"

    def _next_clock(self) -> dict[str, Any] | None:
        if self.options.clock == "realtime":
            newest = self.inbox.newest_queued_of(self.clock_key, 0.5)
            if newest is None:
                return None
            msg, skipped = newest
            self.deadline_misses += skipped
            return msg
        return self.inbox.next_queued_of(self.clock_key, 0.5)


def warm_up_agent(spec: VehicleSpec, scenario: Scenario) -> None:
    """A throwaway tick of a fresh controller and plant for ``spec``: loads every compiled function a tick calls
    (the plant's integrator was the one left out: 23 ms of the first real tick of every forked vehicle)."""
    spare = VehicleAgent(spec, scenario)
    x = spec.x0.copy()
    ts = scenario.ts
    lead = None if spare.is_leader else Plan.from_state(0.0, x[0:6], x[6:12], 40 * ts, ts)
    out = spare.tick(0.0, x, lead, [lead] if lead is not None else [])
    spare.prepare()  # the current estimator's preparation (and its first pinv) before the first real tick
    x_next = SimulatedPlant(spec.model, x, scenario.dt).apply(out.command, make_env(np.zeros(3)), ts)
    plan = spare.plan(ts, x_next)
    PlanPolicy(tolerance_m=1.0).due(plan, plan, 0.0)  # whether a plan has moved: compiled, from the second tick
    if spare.spec.controller == "mpc" and not spare.is_leader:
        mpc_warm_up(spec.model)
    # the wire path of a tick: each kind a vehicle sends, encoded and decoded once
    decode(encode("plan", id=spec.id, k=1, t=ts, times=plan.times, eta=plan.eta, nu=plan.nu), "plan")
    decode(encode_tick(spec.id, cmd={"k": 0, "t": 0.0, "u": out.command},
                       state={"k": 1, "t": ts, **state_fields(x_next)}), "tick")
    clock_env(decode(encode_clock(1, ts, {spec.id: make_env(np.zeros(3))}), "clock"), spec.id)


class _Stop(Exception):
    """Internal: leave the loop (stop requested, or the supervisor gone while waiting)."""


def serve(scenario: Scenario, vid: str, config: zenoh.Config, options: VehicleOptions | None = None) -> int:
    """Open the session, run until stopped, close everything: the body of ``fleet vehicle``."""
    from fleet.session import open_session

    # Zenoh callbacks need the GIL briefly; hand it over sooner than the default 5 ms so that a message arriving
    # while the controller runs Python code does not stall for a whole switch interval (shared/notes/zenoh.md).
    sys.setswitchinterval(0.0005)
    session = open_session(config, f"vehicle {vid}")
    process = None
    try:
        try:
            process = VehicleProcess(scenario, vid, session, options)
        except (RuntimeError, ValueError) as exc:  # bridge.BridgeError (the real vehicle is not ready, and says
            # why) or a bridge option the bridge refuses
            log.error("%s: cannot start: %s", vid, exc)
            print(f"fleet vehicle {vid}: cannot start: {exc}", file=sys.stderr, flush=True)
            return 4
        for signum in (signal.SIGTERM, signal.SIGINT):
            signal.signal(signum, lambda *_: process.stop_requested.set())
        return process.run()
    finally:
        if process is not None:
            process.close()
        session.close()
