"""The supervisor process: hosts the router (by default), drives the clock, injects the environment, logs everything.

Its protocol (the clock, the environment, the books, what it refuses) is fleet/nodes/supervisor.py; this module is
the wiring around it: the Zenoh session, the log, the timing of the ticks and the watch over the vehicles.

Per tick k in lockstep (the default): with every vehicle's state of tick k in hand, compute each vehicle's current
and the proximity forces from all states (vehicles.environment, the in-process simulation's code), publish clock(k)
with every vehicle's environment in it, and wait until every vehicle has published its state of tick k+1. A run is
then as fast as the machine allows and deterministic. In real time the clock ticks on the wall clock and a vehicle
whose state of tick k+1 has not come when tick k+1 is due has missed a deadline (counted, per vehicle).

Every sample under ``fleet/<fleet>/**`` is decoded (malformed ones are dropped and counted), logged to MCAP with
Foxglove topics, and the run ends with ``summary.json`` beside ``run.mcap``. A vehicle's ``tick`` message is logged
as its parts, each on its own kind's topic (``auv/<id>/state``, ``cmd``, ``status``), as if sent on its own.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import statistics
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import zenoh

from fleet import keys
from fleet.identity import Identity, fingerprint, new_token
from fleet.mcaplog import McapLogger
from fleet.messages import MAX_PAYLOAD, TICK_PARTS, MessageError, RejectCounter, decode, encode
from fleet.nodes.supervisor import SupervisorNode
from fleet.vehicle import CLOCKS, SUPERVISOR_ID
from vehicles.metrics import percentiles
from vehicles.scenario import Scenario

log = logging.getLogger("fleet.supervisor")

DEGRADED_EXIT = 3  # the exit code of a run flown to the end in which a follower said it could not hold its slot


class FleetError(RuntimeError):
    """The run cannot go on; the message names the vehicle and what happened."""


class Interrupted(Exception):
    """A stop was requested (Ctrl-C, SIGTERM): the run ends cleanly, the log is finished."""


@dataclass(frozen=True)
class SupervisorOptions:
    clock: str = "lockstep"
    startup_timeout: float = 120.0  # s for every vehicle to publish its first state
    tick_timeout: float = 30.0  # lockstep: s for every vehicle to finish a tick
    log_plans: bool = True  # plans are the bulk of a log (41 points per vehicle per tick)
    plan_log_every: int = 1  # log every n-th plan of each vehicle (large fleets: the other messages are all logged)
    log_limit_mb: float | None = 2048.0  # MiB: past it the log keeps only the states (fleet/mcaplog.py); None: none


SAMPLE_QUEUE = 1 << 16  # samples buffered between the network and the main thread (a full queue pushes back)
POLL_S = 0.0002  # s before the second look at an empty queue
MAX_POLL_S = 0.001  # s between looks at most in lockstep: the last state of a tick is seen at most this late
# In real time nothing waits on the supervisor between ticks: it looks less often while the fleet is quiet (most of
# each period), and never sleeps past a tick that is due (docs/performance.md has the figures at 48 followers).
MAX_POLL_REALTIME_S = 0.005
MAX_TAKE = 1024  # samples taken in at most per look: whatever arrives, the loop's checks run between looks
MAX_BACKLOG = 4096  # samples waiting to be decoded and logged (about 20 ticks of a 48-follower fleet)
MAX_BACKLOG_BYTES = 64 << 20  # and their payloads' bytes (a 48-follower fleet's 20 ticks are about 5 MB)
HEARTBEAT_S = 0.5  # s of wall time between the supervisor's heartbeats (vehicle.SUPERVISOR_LEASE_S: when they stop)
CHILD_POLL_S = 0.05  # s between checks that every vehicle process is still running

ChildPoll = Callable[[], "tuple[str, int] | None"]
# (vehicle, where to resume it or None) -> what a restart under way will do, or None: no restart (the run fails)
Restart = Callable[[str, "dict[str, Any] | None"], "str | None"]
Progress = Callable[[int, int, float, float], None]  # (tick, ticks, sim time, wall time)


class Supervisor:
    def __init__(self, scenario: Scenario, scenario_text: str | None, out_dir: str | Path, session: zenoh.Session,
                 options: SupervisorOptions | None = None, *, identity: Identity | None = None,
                 restart: Restart | None = None) -> None:
        """``identity``: the run's (default: a new run id and the fingerprint of ``scenario_text``; none without
        a text); ``restart``: asked to restart a lost vehicle (none: a lost vehicle fails the run). FleetError if
        another supervisor of the fleet is on the router."""
        self.options = options or SupervisorOptions()
        if self.options.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, not {self.options.clock!r}")
        self.scenario = scenario
        self.fleet = scenario.fleet
        if any(True for _ in session.liveliness().get(keys.alive(self.fleet, SUPERVISOR_ID), timeout=2.0)):
            raise FleetError(f"another supervisor of fleet {self.fleet!r} is running on this router: one fleet has "
                             f"one supervisor (give this run another fleet id, or another router)")
        if identity is None and scenario_text is not None:
            identity = Identity(new_token(), fingerprint(scenario_text))
        self.identity = identity
        self.restart = restart
        self.ids = [v.id for v in scenario.vehicles]
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.session = session
        self.rejects = RejectCounter()
        self.node = SupervisorNode(scenario, log_plans=self.options.log_plans,
                                   plan_log_every=self.options.plan_log_every, rejects=self.rejects,
                                   identity=identity)
        self.stop_requested = threading.Event()
        self.deadline_misses: dict[str, int] = {vid: 0 for vid in self.ids}
        self.miss_ticks: list[tuple[int, str]] = []
        self.slack_ms: dict[str, list[float]] = {vid: [] for vid in self.ids}  # real time: due - arrival, per state
        self._run_start: float | None = None  # real time: when tick 0 was due (tick k is due k periods later)
        self.alive: set[str] = set()
        self.lost: list[str] = []  # vehicles whose flying process's liveliness was withdrawn (presence callback)
        self.received = 0  # every sample seen under fleet/<fleet>/**, the supervisor's own included (_send)
        self.plans_received = 0  # of which plans (sent when they change: vehicles/plan_policy.py)
        self.tick_ms: list[float] = []  # lockstep: clock published -> last vehicle done
        self._tick_sent = 0.0
        self._clock_wall = -math.inf  # time.monotonic() of the last clock sent
        self._last_poll = 0.0
        # (key, payload, decoded message or None, simulation time at arrival): see _drain
        self._backlog: collections.deque[tuple[str, bytes, dict[str, Any] | None, float]] = collections.deque()
        self._backlog_bytes = 0
        limit = self.options.log_limit_mb
        if limit is not None and not (isinstance(limit, (int, float)) and math.isfinite(limit) and limit > 0):
            raise ValueError(f"log_limit_mb must be a number of MiB > 0 (or None: no limit), not {limit!r}")
        self.logger = McapLogger(self.out_dir / "run.mcap", self.fleet, scenario_text, scenario.name,
                                 max_bytes=None if limit is None else max(1, round(limit * 2**20)))
        self._limit_noted = False
        f = self.fleet
        self._part_keys = {(vid, kind): keys.vehicle_key(f, vid, kind) for vid in self.ids for kind in TICK_PARTS}
        # A Rust-side FIFO, read by the main thread: no Python callback thread competes for the GIL with the
        # decoding and logging of a few hundred samples per tick. Remote samples only: a put of the supervisor's
        # own into a FIFO that a flood has filled would wait for the thread that put it, for ever (its own
        # messages go to the log from _send).
        self._sub = session.declare_subscriber(keys.all_keys(f), zenoh.handlers.FifoChannel(SAMPLE_QUEUE),
                                               allowed_origin=zenoh.Locality.REMOTE)
        self._presence = session.liveliness().declare_subscriber(keys.alive_pattern(f), self._on_presence,
                                                                 history=True)

        def publisher(key: str) -> zenoh.Publisher:
            return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                             reliability=zenoh.Reliability.RELIABLE)

        self._clock_pub = publisher(keys.clock(f))
        self._control_pub = publisher(keys.control(f))
        self._heartbeat_pub = publisher(keys.heartbeat(f))
        self._heartbeats = 0
        self._beaten = -math.inf  # time.monotonic() of the last heartbeat
        self._token = session.liveliness().declare_token(keys.alive(f, SUPERVISOR_ID))

    # --- callbacks: only hand over ----------------------------------------------------------------------------
    def _on_presence(self, sample: zenoh.Sample) -> None:
        vid, instance = keys.alive_of(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(vid)
        elif instance is None or instance == self.node.instances.get(vid):  # not a refused process leaving
            self.alive.discard(vid)
            self.lost.append(vid)

    # --- the main thread's work -------------------------------------------------------------------------------
    def _drain(self, timeout: float) -> None:
        """Take in what has arrived (at most MAX_TAKE samples), waiting up to ``timeout`` for the first. States, and
        the ticks that
        carry them, are decoded at once (the tick's barrier and the env wait for them); everything else, and the
        logging, waits in the backlog, which is worked off whenever nothing new has come: while the fleet
        computes, not between its ticks."""
        end = time.monotonic() + timeout
        handler = self._sub.handler
        pause = POLL_S
        longest = MAX_POLL_REALTIME_S if self.options.clock == "realtime" else MAX_POLL_S
        while (sample := handler.try_recv()) is None:
            now = time.monotonic()
            if now >= end:
                return  # a deadline (real time: the next tick is due) comes before the backlog
            if self._backlog:
                self._work_off(*self._backlog.popleft())
                continue
            try:
                self.logger.flush_if_due()  # a slow tick's last messages reach the disk all the same
            except OSError as exc:
                raise FleetError(f"the log cannot be written: {exc}") from None
            time.sleep(min(pause, end - now))
            pause = min(2 * pause, longest)  # a quiet spell (the fleet computing) costs few looks
        taken = 0
        while sample is not None:
            self._take(str(sample.key_expr), sample.payload.to_bytes())
            taken += 1
            if taken == MAX_TAKE:  # a flood: the caller's checks (signals, liveliness, deadlines) come first
                return
            sample = handler.try_recv()

    def _send(self, publisher: zenoh.Publisher, payload: bytes) -> None:
        """Publish one of the supervisor's own messages, and take it in as if heard (its books, its log)."""
        publisher.put(payload)
        self._take(str(publisher.key_expr), payload)

    def _take(self, key: str, payload: bytes) -> None:
        self.received += 1
        if key.endswith("/plan"):
            self.plans_received += 1
        if key.endswith("/tick") or key.endswith("/state"):  # decoded at once: the tick's barrier and the
            # environment wait for the states; a vehicle sends its state inside its tick, a script may send it alone
            msg = self.node.accept(key, payload)
            if msg is not None and self.node.take_state(msg):
                self._note_slack(msg)
                for part_key, part in self._logged_parts(key, msg):
                    self._backlog.append((part_key, b"", part, self.node.t))
        elif len(payload) > MAX_PAYLOAD:  # refused now, not held: a flood of these would fill the memory (the
            # decoder refuses it by its size, before unpacking, and counts it under its key's kind)
            self.node.accept(key, payload)
        else:
            self._backlog.append((key, payload, None, self.node.t))
            self._backlog_bytes += len(payload)
        # falling behind: keep up now rather than hold ever more in memory
        while len(self._backlog) > MAX_BACKLOG or self._backlog_bytes > MAX_BACKLOG_BYTES:
            self._work_off(*self._backlog.popleft())

    def _logged_parts(self, key: str, msg: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        """(key, message) pairs to log: a tick's parts, each on its own kind's key; any other message as it came."""
        if msg["kind"] != "tick":
            return [(key, msg)]
        return [(self._part_keys[msg["id"], kind], part) for kind, part in msg["parts"].items()]

    def _work_off_backlog(self) -> None:
        while self._backlog:
            self._work_off(*self._backlog.popleft())

    def _work_off(self, key: str, payload: bytes, msg: dict[str, Any] | None, arrived_t: float) -> None:
        self._backlog_bytes -= len(payload)
        if msg is None:
            msg = self.node.accept(key, payload)
            if msg is None:
                return
        self._account_and_log(key, msg, arrived_t)

    def _account_and_log(self, key: str, msg: dict[str, Any], arrived_t: float) -> None:
        """The books (the node's), then the log at the time the node gives, if any."""
        t = self.node.account(msg, arrived_t)
        if t is None:
            return
        if self.logger.failed is not None:  # the run is ending (below); what still arrives is not written
            return
        try:
            self.logger.log(key, msg, t)
        except ValueError as exc:  # a message the log cannot hold is refused and counted; the log goes on
            self.rejects.add(MessageError("value", f"not logged: {exc}", msg["kind"]))
        except OSError as exc:  # the file cannot be written (a full disk): a run without its log is failed
            raise FleetError(f"the log cannot be written: {exc}") from None

    def _check(self, poll: ChildPoll | None) -> None:
        """Between looks at what has arrived: a stop requested, the heartbeat when due, a vehicle lost."""
        if self.stop_requested.is_set():
            raise Interrupted()
        now = time.monotonic()
        if now - self._beaten >= HEARTBEAT_S:
            self._beaten = now
            identity = {} if self.identity is None else self.identity.fields()
            self._send(self._heartbeat_pub, encode("heartbeat", seq=self._heartbeats, t=self.node.t, **identity))
            self._heartbeats += 1
        dead = None
        if poll is not None and now - self._last_poll > CHILD_POLL_S:
            self._last_poll = now
            dead = poll()
        if dead is not None:
            vid, code = dead
            self._lose(vid, f"exited with code {code}")
        while self.lost:
            vid = self.lost.pop(0)
            if vid in self.ids:
                self._lose(vid, "disappeared from the fleet (its Zenoh session ended or hung)")
        if self.logger.limit_reached_at is not None and not self._limit_noted:
            self._limit_noted = True
            self.node.note("log_limit", None, f"the log reached its limit of {self.options.log_limit_mb:g} MiB at "
                                              f"t = {self.logger.limit_reached_at:g} s: only states are logged now")
        for vid, instance, why in self.node.take_refusals():
            log.warning("refused a process of %s (instance %s): %s", vid, instance, why)
            self._send(self._control_pub, encode("control", command="refuse", id=vid, instance=instance,
                                                 reason=why[:256]))
        self._log_events()

    def _lose(self, vid: str, why: str) -> None:
        """A vehicle lost: out of the barrier (the node's books), then restarted if the restart policy allows; if
        it does not, the run fails naming the vehicle and why."""
        if not self.node.lose(vid, why):
            return
        detail = None if self.restart is None else self.restart(vid, self.node.resume_record(vid))
        if detail is None:
            policy = "" if self.restart is None else "; no restart left"
            self.node.note("given_up", vid, f"{vid} {why}{policy}")
            self._log_events()
            raise FleetError(f"vehicle {vid} {why}{policy}")
        self.node.note("restarting", vid, detail)

    def _log_events(self) -> None:
        for event in self.node.take_events():
            log.warning("%s: %s", event["what"], event["detail"])
            self._account_and_log(keys.event(self.fleet), decode(encode("event", **event), "event"), event["t"])

    def _wait_for_tick(self, k: int, timeout: float, poll: ChildPoll | None, what: str) -> None:
        end = time.monotonic() + timeout
        while missing := self.node.missing(k):
            self._check(poll)
            if time.monotonic() > end:
                raise FleetError(f"vehicle {missing[0]} did not {what} within {timeout:.0f} s "
                                 f"(waiting for {', '.join(missing)})")
            self._drain(0.05)
        if k > 0 and self._tick_sent:
            self.tick_ms.append((time.perf_counter() - self._tick_sent) * 1e3)

    def _step_out(self, k: int) -> None:
        """Publish the clock of tick k (SupervisorNode.clock)."""
        try:
            clock = self.node.clock(k)
        except MessageError as exc:  # e.g. a scenario whose current is beyond what any vehicle can be sent
            raise FleetError(f"tick {k}: the environment cannot be sent: {exc}") from None
        self._tick_sent = time.perf_counter()
        self._clock_wall = time.monotonic()
        self._send(self._clock_pub, clock)
        if self.node.water is not None:
            self._log_link()

    def _log_link(self) -> None:
        """An acoustic link's records of the packets that went into the water for this clock: each on the log's
        ``link`` channel at the time it arrived (or would have)."""
        key = keys.link(self.fleet)
        for record in self.node.water.take_records():
            self._backlog.append((key, b"", decode(encode("link", **record), "link"), record["t"]))

    def _pace(self, poll: ChildPoll | None) -> None:
        """Lockstep while a vehicle is out or on its way back: no faster than the wall clock, so that the minutes
        a restart takes cost the fleet the same simulated time as in the water, not hundreds of periods."""
        due = self._clock_wall + self.scenario.ts
        while (now := time.monotonic()) < due:
            self._check(poll)
            self._drain(min(0.01, due - now))

    # --- a run --------------------------------------------------------------------------------------------------
    def run(self, duration: float | None = None, poll: ChildPoll | None = None,
            progress: Progress | None = None, launched: float | None = None) -> dict[str, Any]:
        """Run the scenario; ``launched`` (time.monotonic) is when the launcher started, for the start-up time."""
        duration = self.scenario.duration if duration is None else duration
        ticks = int(round(duration / self.scenario.ts))
        started = time.monotonic()
        outcome, error, done, startup = "completed", None, 0, float("nan")
        run_start = None
        try:
            self._wait_for_tick(0, self.options.startup_timeout, poll, "come up")
            startup = time.monotonic() - (started if launched is None else launched)
            run_start = time.monotonic()
            first = 0
            if self.options.clock == "realtime" and ticks:
                # The first tick runs in lockstep, then the wall clock starts: the first messages on every
                # route (and the vehicles' first real step) cost far more than later ones, and that start-up
                # is not a deadline the fleet can miss in flight.
                self._step_out(0)
                self._wait_for_tick(1, self.options.tick_timeout, poll, "finish tick 0")
                run_start, first, done = time.monotonic() - self.scenario.ts, 1, 1
                self._run_start = run_start
            for k in range(first, ticks):
                if self.options.clock == "realtime":
                    self._realtime_tick(k, run_start, poll)
                else:
                    if not self.node.flying:
                        self._pace(poll)
                    self._step_out(k)
                    self._wait_for_tick(k + 1, self.options.tick_timeout, poll, f"finish tick {k}")
                done = k + 1
                if progress is not None:
                    progress(done, ticks, done * self.scenario.ts, time.monotonic() - run_start)
            if self.options.clock == "realtime" and ticks > first:
                self._await_last(ticks, run_start, poll)
        except Interrupted:
            outcome = "interrupted"
        except FleetError as exc:
            outcome, error = "failed", str(exc)
        wall = time.monotonic() - started
        run_wall = time.monotonic() - run_start if run_start is not None else 0.0
        self._finish()
        if outcome == "completed" and (self.node.unhealthy() or self.node.lost or self.node.faulted()):  # flown to
            outcome = "degraded"  # the end, but not all of it in formation, or not every vehicle all the way
        summary = self._summary(outcome, error, done, wall, startup, run_wall)
        try:
            self.logger.close(summary)
        except OSError as exc:  # the summary still goes out, saying so
            summary.update(outcome="failed", error=summary["error"] or f"the log cannot be written: {exc}")
        (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        return summary

    def _await_last(self, k: int, run_start: float, poll: ChildPoll | None) -> None:
        """Real time, after the last clock: its states, until the next tick would be due (one not in by then is a
        missed deadline, as at every tick before), so that the log ends with them."""
        due = run_start + k * self.scenario.ts
        while self.node.missing(k) and time.monotonic() < due:
            self._check(poll)
            self._drain(min(0.01, max(0.0, due - time.monotonic())))
        self._drain(0.0)
        for vid in self.node.missing(k):
            self.deadline_misses[vid] += 1
            self.miss_ticks.append((k, vid))

    def _note_slack(self, msg: dict[str, Any]) -> None:
        """Real time: how long before its tick was due a vehicle's state came (negative: late, a missed deadline)."""
        state = msg if msg["kind"] == "state" else msg["parts"].get("state")
        if self._run_start is not None and state is not None and state["k"] > 1:
            due = self._run_start + state["k"] * self.scenario.ts
            self.slack_ms[state["id"]].append(1000.0 * (due - time.monotonic()))

    def _realtime_tick(self, k: int, run_start: float, poll: ChildPoll | None) -> None:
        ts = self.scenario.ts
        while time.monotonic() < run_start + k * ts:
            self._check(poll)
            self._drain(min(0.01, max(0.0, run_start + k * ts - time.monotonic())))
        self._drain(0.0)  # everything that arrived in time is counted, however busy the log writing was
        if k > 0:
            for vid in self.node.missing(k):
                self.deadline_misses[vid] += 1
                self.miss_ticks.append((k, vid))
        self._step_out(k)
        self._drain(0.0)

    def _finish(self) -> None:
        """Tell every vehicle to stop and take in what is still on its way."""
        try:
            self._send(self._clock_pub, self.node.stop())
            self._send(self._control_pub, encode("control", command="stop"))
        except Exception as exc:  # the session may already be closing on Ctrl-C
            log.warning("could not publish the stop: %s", exc)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            self._drain(0.05)
        self._log_events()
        self._work_off_backlog()

    def _summary(self, outcome: str, error: str | None, ticks: int, wall: float, startup: float,
                 run_wall: float) -> dict[str, Any]:
        sim_time = ticks * self.scenario.ts
        realtime = self.options.clock == "realtime"
        vehicles = {vid: self.node.vehicle_summary(vid, realtime) for vid in self.ids}
        if realtime:
            for vid in self.ids:
                vehicles[vid]["deadline_misses"] = self.deadline_misses[vid]
                slack = self.slack_ms[vid]  # the low end matters: how close to a miss the states came
                vehicles[vid]["deadline_slack_ms"] = {"min": round(min(slack), 1),
                                                      "p50": round(statistics.median(slack), 1),
                                                      "n": len(slack)} if slack else None
        followers = [v.id for v in self.scenario.followers]
        steps = [ms for vid in followers for ms in self.node.solve_ms[vid]]
        cpu = [ms for vid in followers for ms in self.node.cpu_ms[vid]]
        return {
            "scenario": self.scenario.name, "fleet": self.fleet, "clock": self.options.clock,
            "outcome": outcome, "error": error, "ticks": ticks, "sim_time_s": sim_time,
            "wall_time_s": round(wall, 3), "startup_s": round(startup, 3) if math.isfinite(startup) else None,
            "run_time_s": round(run_wall, 3),
            "rtf": round(sim_time / run_wall, 2) if run_wall > 0 and ticks else None,
            "vehicles": vehicles, "not_nominal": self.node.unhealthy(), "faulted": self.node.faulted(),
            **({} if (link := self.node.link_summary()) is None else {"link": link}),
            "run": None if self.identity is None else self.identity.run,
            "lost": dict(self.node.lost), "events": self.node.events,
            "rejected": self.rejects.as_dict(), "rejected_total": self.rejects.total,
            "deadline_misses_total": sum(self.deadline_misses.values()),
            "late_inputs_total": sum(self.node.late_inputs.values()),
            "deadline_misses_first": [f"{vid}@{k}" for k, vid in self.miss_ticks[:20]],
            "step_ms": percentiles(steps), "step_cpu_ms": percentiles(cpu), "tick_ms": percentiles(self.tick_ms),
            "messages_received": self.received,
            "msgs_per_tick": round(self.received / ticks, 2) if ticks else None,
            "plans_per_tick": round(self.plans_received / ticks, 2) if ticks else None,
            "logged_messages": dict(sorted(self.logger.counts.items())),
            "log_limit": self.logger.limit_summary(),
            "files": {"mcap": "run.mcap", "summary": "summary.json"},
        }

    def close(self) -> None:
        """Close the log (with whatever is still in the backlog, if ``run`` did not end normally) and the
        subscriptions, these even if the log fails (its error is raised after)."""
        try:
            if not self.logger.closed:
                self._work_off_backlog()
        finally:
            try:
                self.logger.close()
            finally:
                for entity in (self._sub, self._presence, self._token, self._heartbeat_pub):
                    entity.undeclare()
