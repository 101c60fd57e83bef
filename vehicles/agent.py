"""One vehicle's work in one tick, the same in the in-process simulation and in a vehicle's own OS process.

Timing rule (what makes a distributed lockstep run equal to the in-process one): at tick k every vehicle uses
its own state at t_k and the plans the others published after tick k-1; it computes its command, the plant
advances to t_{k+1}, and it publishes its new state and plan.

A camera-guided follower (a ``camera`` table in its scenario entry: the paper's pool test) does not track the
leader's plan. The leader's plan is only the simulated camera's truth: its first sample is the target's position at
t_k, from which the camera makes a detection (or none); the follower's own estimate of the target, or its search
pattern, is what its MPC tracks (``vehicles.control.pursuit``). This is the same in the in-process simulation and in
a vehicle's own process, which both pass the leader's plan of tick k here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from vehicles.arrays import all_finite
from vehicles.control.controller import Controller
from vehicles.control.excitation import ExcitationLeader
from vehicles.control.hold import Hold
from vehicles.control.leader import LeaderController
from vehicles.control.mission_leader import MissionLeader
from vehicles.control.mpc import ControlOutput, MpcFollower
from vehicles.control.pid import PidFollower
from vehicles.control.piloted import PilotedLeader
from vehicles.control.pursuit import Pursuit
from vehicles.control.reference import Plan, horizon_steps
from vehicles.control.target import TargetEstimator
from vehicles.control.yaw_mpc import YawTrackingMpc
from vehicles.formation import FormationSchedule, neighbours
from vehicles.frames import level_to_ned
from vehicles.monitor import Health, Monitor, MonitorConfig, Observation
from vehicles.navigation.config import state_noise
from vehicles.plan_policy import PlanPolicy
from vehicles.scenario import Scenario, VehicleSpec
from vehicles.sensors import Camera

PLAN_HORIZON = 40


@dataclass
class TickResult:
    command: np.ndarray
    output: ControlOutput
    health: Health | None = None  # a monitored follower's (vehicles/monitor.py); None for the others


class VehicleAgent:
    def __init__(self, spec: VehicleSpec, scenario: Scenario) -> None:
        self.spec = spec
        self.id = spec.id
        self.ts = scenario.ts
        self.schedule = scenario.schedule
        self.neighbour_ids: list[str] = [] if spec.role == "leader" else neighbours(scenario.schedule, spec.id)
        x0_act = spec.model.command_holding(spec.x0[spec.model.actuator_slice])
        self.camera: Camera | None = None
        self.pursuit: Pursuit | None = None
        self.controller: Controller
        if spec.camera is not None:  # the scenario reader allows a camera on an MPC follower only
            self.camera = Camera(spec.camera)
            self.pursuit = Pursuit(spec.id, TargetEstimator(spec.estimator), spec.pursuit, scenario.ts, PLAN_HORIZON)
            self.controller = YawTrackingMpc(spec.model, spec.id, scenario.schedule, spec.mpc,
                                             self.pursuit.config.yaw_weight)
            self.controller.reset(x0_act)
        elif spec.controller == "mission":
            self.controller = MissionLeader(spec.model, spec.mission, scenario.ts, PLAN_HORIZON, u0=x0_act)
        elif spec.controller == "excitation":
            self.controller = ExcitationLeader(spec.model, spec.excitation, scenario.ts, PLAN_HORIZON)
        elif spec.controller == "piloted":
            self.controller = PilotedLeader(spec.model, scenario.ts, PLAN_HORIZON, spec.piloted)
        elif spec.role == "leader":
            self.controller = LeaderController(spec.model, spec.program, scenario.ts, PLAN_HORIZON,
                                               announce=spec.announce)
        elif spec.controller == "mpc":
            noise = None if spec.navigation is None else state_noise(spec.navigation, scenario.ts)
            self.controller = MpcFollower(spec.model, spec.id, scenario.schedule, spec.mpc, noise)
            self.controller.reset(x0_act)
        else:
            self.controller = PidFollower(spec.model, spec.id, scenario.schedule, spec.pid)
            self.controller.reset(x0_act)
        # every follower that tracks its leader's plan judges whether it holds its slot (a camera-guided one has
        # its own search mode instead, vehicles.control.pursuit)
        self.monitor = Monitor(spec.monitor) if spec.role != "leader" and self.pursuit is None else None
        rules = spec.monitor or MonitorConfig()
        self.hold = Hold(spec.id, scenario.ts, PLAN_HORIZON, rules.safe_behaviour, rules.loiter_radius_m,
                         rules.ascent_mps, rules.surface_depth_m)  # the safe behaviour, while the monitor says so
        self._last_output: ControlOutput | None = None
        self.plan_policy: PlanPolicy = scenario.plans
        self.sent_plan: Plan | None = None  # the last plan sent (plan_to_send), and when
        self.sent_at = 0.0

    @property
    def is_leader(self) -> bool:
        return self.spec.role == "leader"

    def limit_inputs(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """What the vehicle can give (a bridge's reachable commands): the bounds of an MPC follower's commands."""
        if isinstance(self.controller, MpcFollower):
            self.controller.limit_inputs(lower, upper)

    def set_schedule(self, schedule: FormationSchedule) -> None:
        """A new formation schedule (validated by its constructor) takes effect from the next tick."""
        self.schedule = schedule
        if not self.is_leader and not self.hold.active:  # holding, it takes the new one when it rejoins
            self.controller.schedule = schedule

    def tick(self, t: float, x: np.ndarray, leader_plan: Plan | None, neighbour_plans: Sequence[Plan],
             measurement_fresh: bool = True, leader_age: float = 0.0, position_sigma: float = 0.0) -> TickResult:
        """The command for state ``x`` at time ``t``. ``measurement_fresh`` False (a bridge reports stale
        telemetry): an MPC's current estimate holds instead of learning from a state that did not move.
        ``leader_age``: seconds since the leader's newest information; ``position_sigma``: the horizontal 1-sigma
        of the navigation estimate x (0: the truth); both for the monitor."""
        self.controller.measurement_fresh = measurement_fresh
        health = None
        if self.is_leader:
            out = self.controller.step(t, x)
        elif self.pursuit is not None:
            pursued = self._pursued(t, x, leader_plan)
            self.controller.yaw_reference = self.pursuit.yaw_reference
            out = self.controller.step(t, x, pursued, neighbour_plans)
            out.mode = f"{out.mode}/{self.pursuit.mode}"
        else:  # flown by the monitor's mode of the last tick; judged again on this tick's state and step
            plan, neighbour_plans = self._guided(t, x, leader_plan, neighbour_plans)
            out = self.controller.step(t, x, plan, neighbour_plans)
            health = self.monitor.observe(Observation(t, self._slot_error(t, x, leader_plan), position_sigma,
                                                      leader_age, out.manoeuvre))
        self._last_output = out
        return TickResult(out.u, out, health)

    def _slot_error(self, t: float, x: np.ndarray, leader_plan: Plan | None) -> float:
        """The distance from the slot as this follower knows it (its state estimate, its leader's plan)."""
        if leader_plan is None:
            return math.inf
        leader = leader_plan.at(t)  # the slot as FormationSchedule.desired_position puts it, in scalar arithmetic
        slot = leader[0:3] + level_to_ned(float(leader[5]), self.schedule.offset(self.id, t))
        return math.dist((float(x[0]), float(x[1]), float(x[2])), slot.tolist())

    def _guided(self, t: float, x: np.ndarray, leader_plan: Plan | None,
                neighbour_plans: Sequence[Plan]) -> tuple[Plan | None, Sequence[Plan]]:
        """What the controller tracks: the leader's plan, or in mode ``safe`` the held line's virtual leader
        (vehicles/control/hold.py), with the real leader's plan kept clear of as a neighbour's."""
        if self.monitor.mode != "safe":
            if self.hold.active:
                self.hold.stop()
                self.controller.schedule = self.schedule
            return leader_plan, neighbour_plans
        if not self.hold.active:
            centre = None if leader_plan is None else leader_plan.at(t)[0:3]
            self.hold.start(t, x, self.schedule, self.monitor.config.safe_speed, centre)
            self.controller.schedule = self.hold.schedule
        others = list(neighbour_plans) if leader_plan is None else [*neighbour_plans, leader_plan]
        return self.hold.leader_plan(t), others

    def _pursued(self, t: float, x: np.ndarray, leader_plan: Plan | None) -> Plan:
        """What a camera-guided follower tracks: its camera looks at the target (the leader plan's sample at t,
        the simulation's truth), and the pursuit turns the detection, if any, into the plan for its MPC."""
        truth = np.full(3, np.nan) if leader_plan is None else leader_plan.at(t)[0:3]
        x = np.asarray(x, dtype=float)
        detection = self.camera.observe(t, x[0:6], truth)
        last = self._last_output
        if last is not None and last.current_estimate is not None:
            self.pursuit.current = np.asarray(last.current_estimate, dtype=float)
        return self.pursuit.reference(t, x, detection, self.schedule)

    def prepare(self) -> None:
        """After the tick's command and messages are out: the controller's preparation for the next tick, if it
        has any (an MPC's or the leader's current estimator). The numbers do not depend on it, only the time
        between a measurement and its command."""
        self.controller.prepare()

    def plan_to_send(self, t: float, x: np.ndarray) -> Plan | None:
        """The plan for time t and state x if it is to be sent now, else None (the last one sent stands): the
        leader's always, a follower's by the scenario's plan policy (vehicles/plan_policy.py)."""
        plan = self.plan(t, x)
        if not self.is_leader and not self.plan_policy.due(self.sent_plan, plan, t - self.sent_at):
            return None
        self.sent_plan, self.sent_at = plan, t
        return plan

    def plan(self, t: float, x: np.ndarray) -> Plan:
        """The plan to publish for time t and state x (after the plant has advanced to t)."""
        if self.is_leader:
            return self.controller.plan(t, x)
        out = self._last_output
        x = np.asarray(x, dtype=float)
        if out is not None and out.plan is not None and math.isfinite(t) and all_finite(out.plan) \
                and all_finite(x[6:12]):
            n = out.plan.shape[0]
            times = (t - self.ts) + horizon_steps(self.ts, n - 1)  # increasing: ts > 0 (the scenario's check)
            return Plan.from_checked(times, out.plan.copy(), np.repeat(x[None, 6:12], n, axis=0))
        return self.own_motion(t, x)

    def own_motion(self, t: float, x: np.ndarray) -> Plan:
        """The plan of holding state ``x``'s motion from time t over the horizon: what a follower publishes when
        its controller gave no prediction, and what it tracks when its leader's plan is late."""
        x = np.asarray(x, dtype=float)
        return Plan.from_state(t, x[0:6], x[6:12], PLAN_HORIZON * self.ts, self.ts)
