"""A leader that flies a mission: line-of-sight guidance (vehicles/control/guidance.py) and the model's autopilot
(vehicles/control/autopilot.py, make_autopilot) in closed loop, a command each period.

Its plan is the closed-loop prediction of itself: copies of its guidance and autopilot fly the model over the
horizon, one period at a time (vehicles/models/dynamics.rollout) with the current and body force its estimator
(estimator.DisturbanceEstimator, as the program leader's) has learnt, so that the followers' preview holds the
coming turns of the path, not a straight line. The guidance and the autopilot read the state alone (the guidance
learns its own current from the cross-track error), so the plan's first period flies the very command the next
step gives from the same state. Unlike the program leader it does not start its force estimate afresh at every
change of command: its rudder moves every period.

As the program leader (vehicles/control/leader.py): a plan that comes out non-finite is replaced by the leader's
own motion held, and the next steps fly the safe command (mpc.safe_command) with the status
``prediction_not_finite`` until a plan can be predicted again; an invalid state (``invalid_input``) or a numerical
failure of the estimator, the guidance or the autopilot (``error:<type>``) gives the safe command, never an
exception. After a safe command the autopilot starts again from it, so that its rate limits hold.
"""

from __future__ import annotations

import numpy as np

from vehicles.arrays import all_finite
from vehicles.control.autopilot import Autopilot, make_autopilot
from vehicles.control.estimator import DisturbanceEstimator
from vehicles.control.guidance import Guidance, GuidanceGains
from vehicles.control.leader import NUMERICAL_FAILURES, PLAN_STEP_S, observe
from vehicles.control.mpc import ControlOutput, safe_command
from vehicles.control.reference import Plan, horizon_steps
from vehicles.mission import Mission
from vehicles.models import VehicleModel, make_env
from vehicles.models.dynamics import rollout

FAILURES = NUMERICAL_FAILURES  # of the estimator, the guidance, the autopilot or the prediction


class MissionLeader:
    def __init__(self, model: VehicleModel, mission: Mission, ts: float = 1.0, n_p: int = 40,
                 estimate_current: bool = True, plan_step: float = PLAN_STEP_S, u0: np.ndarray | None = None,
                 autopilot: Autopilot | None = None, gains: GuidanceGains | None = None) -> None:
        self.model = model
        self.mission = mission
        self.ts = ts
        self.n_p = n_p
        self.plan_step = plan_step
        self.autopilot = autopilot if autopilot is not None else make_autopilot(model)
        self.guidance = Guidance(mission, ts, gains, hovers=self.autopilot.hovers)
        self.estimator = DisturbanceEstimator(model, ts) if estimate_current else None
        self.u_prev = model.clip_input(np.array(model.neutral_input if u0 is None else u0, dtype=float))
        self._restart_autopilot(self.u_prev)
        self.measurement_fresh = True  # False while the state is stale: the current estimate holds
        self.plan_finite = True  # False after a plan that could not be predicted: the next step is the safe one

    def _restart_autopilot(self, u: np.ndarray) -> None:
        """The autopilot goes on from command u (its rate limits count from the command last given)."""
        reset = getattr(self.autopilot, "reset", None)
        if callable(reset):
            reset(u)

    def _environment(self, x: np.ndarray) -> np.ndarray:
        return self.estimator.environment(x) if self.estimator else make_env(np.zeros(3))

    def step(self, t: float, x: np.ndarray, *_: object) -> ControlOutput:
        """The command from the guidance's setpoint for state x at time t, through the autopilot (bounded, rate
        limited); the safe command instead after a plan that could not be predicted, or when the state, the
        estimator, the guidance or the autopilot fails."""
        x = np.asarray(x, dtype=float)
        current, failure = observe(self.model, self.estimator, x, self.measurement_fresh)
        if failure is not None:
            return self._fallback(failure)
        if not self.plan_finite:
            u = safe_command(self.model, self.u_prev, self.ts)
            self._restart_autopilot(u)
            status, mode = "prediction_not_finite", "fallback"
        else:
            try:
                u = self.model.clip_input(self.autopilot.command(x, self.guidance.setpoint(t, x), self.ts))
            except FAILURES as exc:
                return self._fallback(f"error:{type(exc).__name__}")
            if not all_finite(u):
                return self._fallback("non_finite_command")
            status, mode = "solved", f"mission/{self.guidance.kind}"
        if self.estimator and self.measurement_fresh:
            self.estimator.commit(x, u)
        self.u_prev = u
        return ControlOutput(u, status, mode, current_estimate=current)

    def _fallback(self, reason: str) -> ControlOutput:
        u = safe_command(self.model, self.u_prev, self.ts)
        self.u_prev = u
        self._restart_autopilot(u)
        return ControlOutput(u, reason, "fallback")

    def prepare(self) -> None:
        """Between two ticks: the estimator's work for the next step (DisturbanceEstimator.prepare)."""
        if self.estimator:
            self.estimator.prepare()

    def plan(self, t: float, x: np.ndarray) -> Plan:
        """The closed-loop prediction from state x at time t over the horizon: copies of the guidance and the
        autopilot fly the model one period at a time in the estimated environment. One that is not finite (or
        whose guidance or autopilot fails) gives the plan of holding x's motion instead and makes the next step
        the safe one."""
        x = np.asarray(x, dtype=float)
        times = t + horizon_steps(self.ts, self.n_p)
        guidance, autopilot = self.guidance.copy(), self.autopilot.copy()
        states = np.full((self.n_p + 1, self.model.n_state), np.nan)
        states[0] = x
        try:
            env = self._environment(x)
            for k in range(self.n_p):
                xk = states[k]
                u = self.model.clip_input(autopilot.command(xk, guidance.setpoint(float(times[k]), xk), self.ts))
                states[k + 1] = rollout(self.model.model_id, xk, u[None, :], env[None, :], self.model.params,
                                        self.ts, self.plan_step)[1]
                if not all_finite(states[k + 1]):
                    break
                env = self._environment(states[k + 1])
            self.plan_finite = all_finite(states)
        except FAILURES:
            self.plan_finite = False
        if not self.plan_finite:
            return Plan.from_state(t, x[0:6], x[6:12], self.n_p * self.ts, self.ts)
        return Plan(times, states[:, 0:6].copy(), states[:, 6:12].copy())
