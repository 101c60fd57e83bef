"""In-process simulation: a leader, followers and the environment stepped together, deterministically.

Tests use it, the benchmark measures it, and the distributed runtime is checked against it: both drive the
same :class:`vehicles.agent.VehicleAgent` with the same timing rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from vehicles.agent import VehicleAgent
from vehicles.control.reference import Plan
from vehicles.plant import SimulatedPlant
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


@dataclass
class SimulationLog:
    scenario: Scenario
    times: np.ndarray
    vehicles: dict[str, VehicleLog]

    def states(self, vid: str) -> np.ndarray:
        return np.array(self.vehicles[vid].states)


class Simulation:
    def __init__(self, scenario: Scenario | Mapping[str, Any]) -> None:
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        sc = self.scenario
        self.agents = {v.id: VehicleAgent(v, sc) for v in sc.vehicles}
        self.plants = {v.id: SimulatedPlant(v.model, v.x0, sc.dt) for v in sc.vehicles}
        self.leader_id = sc.leader.id
        self.k = 0
        self.t = 0.0
        # the plans each vehicle last sent (the agents' plan policy says when; every vehicle sends its first)
        self.plans: dict[str, Plan] = {vid: self.agents[vid].plan_to_send(0.0, p.state())
                                       for vid, p in self.plants.items()}
        self.log = SimulationLog(sc, np.array([0.0]), {vid: VehicleLog() for vid in self.agents})
        for vid, plant in self.plants.items():
            self.log.vehicles[vid].states.append(plant.state())
            self.log.vehicles[vid].plan_ticks.append(0)

    def step(self) -> None:
        sc = self.scenario
        ids = list(self.agents)
        etas = [self.plants[vid].state()[0:6] for vid in ids]
        envs = dict(zip(ids, sc.environment.envs_for(etas)))
        results = {}
        for vid in ids:
            agent = self.agents[vid]
            neighbour_plans = [self.plans[n] for n in agent.neighbour_ids]
            results[vid] = agent.tick(self.t, self.plants[vid].state(), self.plans[self.leader_id], neighbour_plans)
        t_next = (self.k + 1) * sc.ts  # k * ts, not a running sum: the distributed runtime uses the same times
        for vid in ids:
            x_next = self.plants[vid].apply(results[vid].command, envs[vid], sc.ts)
            plan = self.agents[vid].plan_to_send(t_next, x_next)
            vlog, out = self.log.vehicles[vid], results[vid].output
            if plan is not None:
                self.plans[vid] = plan
                vlog.plan_ticks.append(self.k + 1)
            vlog.states.append(x_next)
            vlog.commands.append(results[vid].command.copy())
            vlog.status.append(out.status)
            vlog.solve_ms.append(out.solve_ms)
            vlog.qp_ms.append(out.qp_ms)
            vlog.slack.append(dict(out.slack))
            vlog.breakdown.append(dict(out.breakdown))
            vlog.current_estimate.append(np.zeros(3) if out.current_estimate is None else out.current_estimate)
            self.agents[vid].prepare()  # as a vehicle process does after sending its tick
        self.k += 1
        self.t = t_next

    def run(self, duration: float | None = None) -> SimulationLog:
        duration = self.scenario.duration if duration is None else duration
        n = int(round(duration / self.scenario.ts))
        for _ in range(n):
            self.step()
        self.log.times = self.scenario.ts * np.arange(len(next(iter(self.log.vehicles.values())).states))
        return self.log
