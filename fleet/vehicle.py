"""One AUV's OS process: its backend (dynamics or bridge), its vehicle node, its Zenoh session.

The protocol of a tick (which clock to serve, which plans it uses, what goes out) is the vehicle node's
(fleet/nodes/vehicle.py); this module is the wiring around it:

1. wait for the supervisor's clock tick k (which carries every vehicle's environment for the tick, and names the
   plan of each vehicle to use) and, once the node has accepted it, publish the node's opening messages;
2. wait for the plans the node needs (in lockstep until they come; in real time for a bounded wait, then with the
   latest), handing each to the node as it is drained, with any formation heard;
3. publish what the node's tick gives out (its plan when due, then its ``tick`` message: the supervisor's sign
   that this tick is done), then let the node prepare the next tick (nothing is solved in a Zenoh callback).

A follower subscribes only to what it needs: the clock and control keys, the formation, the leader's plan and its
neighbours' plans (a bounded set). Malformed messages are dropped and counted (status.rejected). The clock,
control and formation come through callbacks; plans wait in channels that the loop drains (fleet/inbox.py says
why). A vehicle stops when its supervisor is lost: its liveliness token withdrawn, or its heartbeat (every 0.5 s)
silent for SUPERVISOR_LEASE_S, which is how a supervisor killed with the router it hosts shows.
"""

from __future__ import annotations

import gc
import logging
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from fleet import keys
from fleet.backend import Backend, SimBackend, make_backend
from fleet.identity import Identity, new_token
from fleet.inbox import CHANNEL, LATEST, QUEUE, Inbox
from fleet.messages import RejectCounter, decode, encode, encode_clock
from fleet.nodes.vehicle import Outgoing, Resume, VehicleNode
from vehicles.control.mpc import warm_up as mpc_warm_up
from vehicles.models import make_env
from vehicles.plan_policy import PlanPolicy
from vehicles.scenario import Scenario

log = logging.getLogger("fleet.vehicle")

CLOCKS = ("lockstep", "realtime")
SLOW_INPUT_S = 5.0  # s of waiting in lockstep for a tick's plans before the vehicle says which ones it waits for
SUPERVISOR_ID = "supervisor"
SUPERVISOR_LEASE_S = 2.5  # s without the supervisor's heartbeat (every 0.5 s) before a vehicle stops: gone in 3 s
SELF_STALL_S = 1.0  # s between two looks of the loop at its supervisor beyond which the vehicle itself was stalled
IDLE_WAIT_S = 0.5  # s at most of one wait for a clock or a plan before the loop looks at its supervisor again


@dataclass(frozen=True)
class VehicleOptions:
    clock: str = "lockstep"
    idle_timeout: float = 60.0  # s without a clock tick before the vehicle gives up on its supervisor
    input_wait: float = 0.3  # real time: fraction of a period to wait for a tick's plans
    identity: Identity | None = None  # the run's (fleet/identity.py); None: no admission (a script's fleet)
    resume: Resume | None = None  # a restart: where the lost process left its vehicle


REFUSED_EXIT = 4  # the exit code of a vehicle that cannot start, or that the supervisor refused


class VehicleProcess:
    def __init__(self, scenario: Scenario, vid: str, session: zenoh.Session,
                 options: VehicleOptions | None = None, backend: Backend | None = None) -> None:
        self.options = options or VehicleOptions()
        if self.options.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, not {self.options.clock!r}")
        self.scenario = scenario
        self.id = vid
        self.fleet = scenario.fleet
        self.session = session
        self.instance = new_token()
        resume = self.options.resume
        self.backend = backend or make_backend(scenario.vehicle(vid), scenario, self.options.clock == "realtime",
                                               None if resume is None else resume.x)
        self.rejects = RejectCounter()
        self.inbox = Inbox(self.rejects)
        self.stop_requested = threading.Event()
        self.supervisor_gone = threading.Event()
        self._ready_at = time.monotonic()  # when this vehicle said it was ready: the supervisor's tick 0 is later
        self._heard_supervisor = math.inf  # time.monotonic() of the last heartbeat (none yet: no lease runs)
        self._looked = time.monotonic()  # the loop's last look at its supervisor
        try:
            self.node = VehicleNode(scenario, vid, self.backend, realtime=self.options.clock == "realtime",
                                    rejects=self.rejects, identity=self.options.identity, instance=self.instance,
                                    resume=self.options.resume)
            self._declare()
        except BaseException:  # a bridge has armed its vehicle by now: it must not be left so, with nobody to steer
            self.backend.close()
            raise

    # --- Zenoh wiring ------------------------------------------------------------------------------------------
    def _declare(self) -> None:
        f, s, node = self.fleet, self.session, self.node
        # the fleet's own keys, made (and their fleet id checked) once, not at every look at the inbox
        self.clock_key, self.control_key = keys.clock(f), keys.control(f)
        self.formation_key, self.formation_request_key = keys.formation(f), keys.formation_request(f)
        subscriptions = [(self.clock_key, QUEUE), (self.control_key, QUEUE)]
        if node.is_leader:
            subscriptions.append((self.formation_request_key, QUEUE))
        elif node.hears_formations:  # over an acoustic link the leader's packets name the formation
            subscriptions.append((self.formation_key, LATEST))
        self._subscribers = [self.inbox.subscribe(s, k, how) for k, how in subscriptions]
        self._subscribers += [self.inbox.subscribe(s, keys.plan(f, src), CHANNEL, node.hear_plan)
                              for src in node.plan_sources]
        self._watch = s.liveliness().declare_subscriber(keys.alive(f, SUPERVISOR_ID), self._on_supervisor)
        self._heartbeat = s.declare_subscriber(keys.heartbeat(f), self._on_heartbeat)

        def publisher(key: str) -> zenoh.Publisher:
            return s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                       reliability=zenoh.Reliability.RELIABLE)

        self.pub = {kind: publisher(keys.vehicle_key(f, self.id, kind)) for kind in ("tick", "plan")}
        if node.is_leader:
            self.pub["formation"] = publisher(self.formation_key)
        self._token = s.liveliness().declare_token(keys.alive(f, self.id, self.instance))

    def _on_supervisor(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self.supervisor_gone.set()

    def _on_heartbeat(self, sample: zenoh.Sample) -> None:
        if self.rejects.decode(str(sample.key_expr), sample.payload.to_bytes()) is not None:
            self._heard_supervisor = time.monotonic()

    def supervisor_lost(self) -> str | None:
        """Why this vehicle should stop for want of its supervisor, or None: its liveliness withdrawn, or (a
        supervisor killed with its router withdraws nothing) no heartbeat for SUPERVISOR_LEASE_S once one came.
        The loop asks at every turn; a turn that comes SELF_STALL_S after the last means this vehicle itself was
        stopped or starved, which says nothing of the supervisor: its lease starts again."""
        if self.supervisor_gone.is_set():
            return "the supervisor is gone"
        now = time.monotonic()
        if now - self._looked > SELF_STALL_S and math.isfinite(self._heard_supervisor):
            self._heard_supervisor = now
        self._looked = now
        silent = now - self._heard_supervisor
        if silent > SUPERVISOR_LEASE_S:
            return f"no heartbeat from the supervisor for {silent:.1f} s"
        return None

    def _idle_wait(self) -> float:
        """How long the loop may wait for its next message before it must look at its supervisor again: at most
        IDLE_WAIT_S, and no later than the supervisor's lease runs out, so that a silent supervisor is noticed
        when its lease ends rather than up to a whole wait after."""
        left = self._heard_supervisor + SUPERVISOR_LEASE_S - time.monotonic()
        return min(IDLE_WAIT_S, max(left, 0.0) + 0.001)

    def close(self) -> None:
        for sub in self._subscribers:
            sub.undeclare()
        self._heartbeat.undeclare()
        self._watch.undeclare()
        self._token.undeclare()
        self.backend.close()

    def _publish(self, messages: list[Outgoing]) -> None:
        for message in messages:
            self.pub[message.kind].put(message.payload)

    # --- one tick ----------------------------------------------------------------------------------------------
    def serve_tick(self, clock: dict[str, Any]) -> None:
        """One period, on an accepted clock of tick k (the module docstring's steps)."""
        node = self.node
        self._publish(node.opening(clock))
        self._wait_for_plans(clock)
        if node.is_leader:  # each role hears only what it subscribed to (_declare)
            while (msg := self.inbox.next_queued_of(self.formation_request_key)) is not None:
                node.hear_formation_request(msg)
        elif node.hears_formations:
            for msg in self.inbox.take_recent(self.formation_key):
                node.hear_formation(msg)
        self._publish(node.tick(clock))
        node.prepare()  # while the fleet finishes the tick, not between the next clock and its command

    def _wait_for_plans(self, clock: dict[str, Any]) -> None:
        """Drain the plan channels into the node until it holds every plan the tick needs: in lockstep until
        they come, in real time for a bounded time (the supervisor may not have heard a late neighbour's newest
        plan: its older one is then used)."""
        node = self.node
        needed = node.plans_needed(clock)
        if self.options.clock == "realtime":
            if not self.inbox.wait_until(lambda: not node.missing_plans(needed),
                                         self.options.input_wait * self.scenario.ts):
                node.inputs_late()
            return
        waited: float | None = time.monotonic()
        while not self.inbox.wait_until(lambda: not node.missing_plans(needed), self._idle_wait()):
            if self.stop_requested.is_set():
                raise _Stop()
            if (why := self.supervisor_lost()) is not None:
                raise _SupervisorLost(why)
            if waited is not None and time.monotonic() - waited > SLOW_INPUT_S:  # once, naming what is late
                log.warning("%s: tick %d: still waiting for %s", self.id, clock["k"], ", ".join(
                    f"the plan of {src} of tick {needed[src]}" for src in node.missing_plans(needed)))
                waited = None

    # --- the loop ----------------------------------------------------------------------------------------------
    def warm_up(self) -> None:
        """One throwaway tick on a fresh copy of the node, before reporting ready: the first call of the compiled
        code loads and specialises it (about 0.6 s), which must not land in the first real period. Then
        everything loaded so far is frozen out of the garbage collector, whose full passes over it took 30 ms in
        the middle of a step."""
        warm_up_node(self.scenario, self.id)
        gc.freeze()

    def run(self) -> int:
        """Serve ticks until the supervisor says stop (0), or it is gone or silent (3: its liveliness withdrawn, its
        heartbeat stopped, or no clock tick for the idle timeout)."""
        self.warm_up()
        self._publish([self.node.ready()])
        self._ready_at = time.monotonic()
        last_tick = time.monotonic()
        try:
            while not self.stop_requested.is_set():
                if (code := self._control()) is not None:
                    return code
                if (why := self.supervisor_lost()) is not None:
                    raise _SupervisorLost(why)
                clock = self._next_clock()
                if clock is None:  # (the wait drained the plan channels: floods are counted while idle too)
                    if time.monotonic() - last_tick > self.options.idle_timeout:
                        log.error("%s: no clock tick for %.0f s; stopping", self.id, self.options.idle_timeout)
                        return 3
                    continue
                last_tick = time.monotonic()
                if clock.get("stop"):
                    return 0
                if self.node.accept_clock(clock, time.monotonic() - self._ready_at):
                    self.serve_tick(clock)
        except _Stop:
            pass
        except _SupervisorLost as lost:
            log.warning("%s: %s; stopping", self.id, lost)
            return 3
        return 0

    def _control(self) -> int | None:
        """The exit code a control message asks for: 0 for a stop, REFUSED_EXIT for this process refused (its
        reason logged); None for none, or a refusal of another process."""
        while (item := self.inbox.next_queued_of(self.control_key)) is not None:
            if item["command"] == "stop":
                return 0
            if item.get("id") == self.id and item.get("instance") == self.instance:
                log.error("%s: the supervisor refused this process: %s", self.id, item.get("reason", ""))
                print(f"fleet vehicle {self.id}: refused: {item.get('reason', '')}", file=sys.stderr, flush=True)
                return REFUSED_EXIT
        return None

    def _next_clock(self) -> dict[str, Any] | None:
        if self.options.clock == "realtime":
            newest = self.inbox.newest_queued_of(self.clock_key, self._idle_wait())
            if newest is None:
                return None
            msg, skipped = newest
            self.node.clocks_skipped(skipped)
            return msg
        return self.inbox.next_queued_of(self.clock_key, self._idle_wait())


def warm_up_node(scenario: Scenario, vid: str) -> None:
    """A throwaway tick of a fresh node of vehicle ``vid`` with a simulated plant, through the messages of a real
    tick: loads every compiled function a tick calls (the plant's integrator included), the controller's
    preparation, and the wire path of the clock and plans it hears and of what it sends."""
    spec = scenario.vehicle(vid)
    node = VehicleNode(scenario, vid, SimBackend(spec.model, spec.x0, scenario.dt))
    clock = decode(encode_clock(0, 0.0, {vid: make_env(np.zeros(3))}), "clock")
    node.accept_clock(clock)
    sent = node.opening(clock)
    here = node.agent.own_motion(0.0, spec.x0)
    for src in node.plan_sources:  # the plans a tick uses, as heard: the vehicle's own motion from each sender
        node.hear_plan(decode(encode("plan", id=src, k=0, t=0.0, times=here.times, eta=here.eta, nu=here.nu),
                              "plan"))
    sent += node.tick(clock)
    node.prepare()  # the current estimator's preparation (and its first pinv) before the first real tick
    for message in sent:
        decode(message.payload, message.kind)
    plan = node.agent.sent_plan  # the tick's own, already made
    PlanPolicy(tolerance_m=1.0).due(plan, plan, 0.0)  # whether a plan has moved: compiled, from the second tick
    if spec.controller == "mpc" and not node.is_leader:
        mpc_warm_up(spec.model)


class _Stop(Exception):
    """Internal: leave the loop (stop requested while waiting)."""


class _SupervisorLost(Exception):
    """Internal: leave the loop, the supervisor lost (its text says how)."""


def serve(scenario: Scenario, vid: str, config: zenoh.Config, options: VehicleOptions | None = None) -> int:
    """Open the session, run until stopped, close everything: the body of ``fleet vehicle``."""
    from fleet.session import open_session

    # Zenoh callbacks need the GIL briefly; hand it over sooner than the default 5 ms so that a message arriving
    # while the controller runs Python code does not stall for a whole switch interval.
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
            return REFUSED_EXIT
        for signum in (signal.SIGTERM, signal.SIGINT):
            signal.signal(signum, lambda *_: process.stop_requested.set())
        return process.run()
    finally:
        if process is not None:
            process.close()
        session.close()
