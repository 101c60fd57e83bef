"""In-process simulation: the fleet's nodes, stepped together in one process, deterministically.

It drives the very objects the distributed runtime drives (fleet/nodes/vehicle.py, fleet/nodes/supervisor.py), and
passes between them the very bytes the runtime sends over Zenoh, delivered at once and in order: a lockstep run
of the distributed fleet therefore computes what this one computes, and the tests check that end to end. Tests
use it for the controllers in closed loop, and the benchmark measures it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from fleet import keys
from fleet.backend import sim_backend
from fleet.messages import decode, decode_from
from fleet.nodes.supervisor import SupervisorNode
from fleet.nodes.vehicle import Outgoing, VehicleNode
from vehicles.scenario import Scenario, load_scenario


@dataclass
class VehicleLog:
    states: list[np.ndarray] = field(default_factory=list)  # at t_0 .. t_N
    commands: list[np.ndarray] = field(default_factory=list)  # applied over [t_k, t_k+1)
    status: list[str] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    qp_ms: list[float] = field(default_factory=list)
    slack: list[dict[str, float]] = field(default_factory=list)
    breakdown: list[dict[str, float]] = field(default_factory=list)
    current_estimate: list[np.ndarray] = field(default_factory=list)
    plan_ticks: list[int] = field(default_factory=list)  # the ticks of the plans it sent (the plan policy's choice)
    health: list[str] = field(default_factory=list)  # a monitored follower's mode per tick (vehicles/monitor.py)
    nav: list[np.ndarray] = field(default_factory=list)  # a navigating vehicle's estimate per tick (model layout)


@dataclass
class SimulationLog:
    scenario: Scenario
    times: np.ndarray
    vehicles: dict[str, VehicleLog]

    def states(self, vid: str) -> np.ndarray:
        return np.array(self.vehicles[vid].states)


class SimulationError(RuntimeError):
    """The in-process fleet cannot go on (a node refused what the protocol gives it): a bug, never bad input."""


class Simulation:
    def __init__(self, scenario: Scenario | Mapping[str, Any]) -> None:
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        sc = self.scenario
        self.supervisor = SupervisorNode(sc)
        self.nodes = {v.id: VehicleNode(sc, v.id, sim_backend(v, sc)) for v in sc.vehicles}
        self.leader_id = sc.leader.id
        # who hears a vehicle's plans (the senders each node uses), and the formation (every follower)
        self._plan_listeners: dict[str, list[VehicleNode]] = {vid: [] for vid in self.nodes}
        for node in self.nodes.values():
            for src in node.plan_sources:
                self._plan_listeners[src].append(node)
        f = sc.fleet  # the keys each vehicle's messages travel on, made once
        self._keys = {(vid, kind): keys.vehicle_key(f, vid, kind) for vid in self.nodes for kind in ("tick", "plan")}
        self._formation_key = keys.formation(f)
        self.k = 0
        self.t = 0.0
        self.log = SimulationLog(sc, np.array([0.0]), {vid: VehicleLog() for vid in self.nodes})
        for vid, node in self.nodes.items():
            self._deliver(vid, [node.ready()])
            self.log.vehicles[vid].states.append(node.backend.state())
            self.log.vehicles[vid].plan_ticks.append(0)  # every vehicle sends its first plan at the first tick

    @property
    def agents(self) -> dict[str, Any]:
        """Each vehicle's agent (its controller inside), by id."""
        return {vid: node.agent for vid, node in self.nodes.items()}

    def _deliver(self, vid: str, messages: list[Outgoing]) -> None:
        """What a vehicle sends, to the supervisor and to every node that subscribes to it, as the router would."""
        for message in messages:
            key = self._formation_key if message.kind == "formation" else self._keys[vid, message.kind]
            msg = decode_from(key, message.payload)
            if message.kind == "tick":
                if not self.supervisor.take_state(msg):
                    raise SimulationError(f"the supervisor refused {vid}'s tick: {self.supervisor.rejects.last}")
                for part in msg["parts"].values():
                    self.supervisor.account(part, self.t)
            elif message.kind == "plan":
                self.supervisor.account(msg, self.t)
                for listener in self._plan_listeners[vid]:
                    listener.hear_plan(msg)
            else:
                for node in self.nodes.values():
                    if node.hears_formations:
                        node.hear_formation(msg)

    def step(self) -> None:
        clock = decode(self.supervisor.clock(self.k), "clock")
        nodes = self.nodes
        for vid, node in nodes.items():
            if not node.accept_clock(clock):
                raise SimulationError(f"{vid} refused clock {self.k}: {node.rejects.last}")
            self._deliver(vid, node.opening(clock))
        for vid, node in nodes.items():
            missing = node.missing_plans(node.plans_needed(clock))
            if missing:
                raise SimulationError(f"{vid} lacks the plans of {missing} at tick {self.k}")
        for vid, node in nodes.items():
            failures = node.backend_failures
            sent = node.tick(clock)
            if node.backend_failures > failures:  # the distributed fleet flies on (and says so in the status);
                # in process a plant that could not step is a result no test or benchmark may read as one
                raise SimulationError(f"{vid}: tick {self.k}: its plant could not step (the integration diverged)")
            self._deliver(vid, sent)
            node.prepare()  # as a vehicle process does after sending its tick
            self._record(vid, node, any(m.kind == "plan" for m in sent))
        self.k += 1
        self.t = self.k * self.scenario.ts  # k * ts, not a running sum: the distributed runtime's times

    def _record(self, vid: str, node: VehicleNode, sent_plan: bool) -> None:
        vlog, out = self.log.vehicles[vid], node.last_result.output
        if sent_plan:
            vlog.plan_ticks.append(self.k + 1)
        vlog.states.append(node.backend.state())
        vlog.commands.append(node.last_command.copy())
        vlog.status.append(out.status)
        vlog.solve_ms.append(out.solve_ms)
        vlog.qp_ms.append(out.qp_ms)
        vlog.slack.append(dict(out.slack))
        vlog.breakdown.append(dict(out.breakdown))
        vlog.current_estimate.append(np.zeros(3) if out.current_estimate is None else out.current_estimate)
        if node.last_result.health is not None:
            vlog.health.append(node.last_result.health.mode)
        if node.last_nav is not None:
            vlog.nav.append(node.last_nav.x.copy())

    def run(self, duration: float | None = None) -> SimulationLog:
        duration = self.scenario.duration if duration is None else duration
        n = int(round(duration / self.scenario.ts))
        for _ in range(n):
            self.step()
        self.log.times = self.scenario.ts * np.arange(len(next(iter(self.log.vehicles.values())).states))
        return self.log
