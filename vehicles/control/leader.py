"""The leader: driven, as in the paper, by piecewise-constant control inputs through its own dynamics.

It does not follow a predefined path. Because its future inputs are known, it predicts its own trajectory over the
horizon and publishes that plan for the followers. It predicts with its own estimate of the current and of a
body-fixed force (estimator.DisturbanceEstimator, as the follower MPC's): a leader whose hull or propeller differs
from its model then still tells its followers where it will turn, not where the model would.

A leader that cannot predict (a plan that comes out non-finite) publishes its own motion held instead, and flies
the safe command (mpc.safe_command) with the status ``prediction_not_finite`` until a plan can be predicted again:
a program it cannot tell its followers about is not flown. A numerical failure, there or in its estimator, gives
the safe command and a status, not an exception.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicles.arrays import all_finite
from vehicles.control.estimator import DisturbanceEstimator
from vehicles.control.mpc import ControlOutput, safe_command
from vehicles.control.reference import Plan, horizon_steps
from vehicles.models import VehicleModel, make_env
from vehicles.models.dynamics import rollout


@dataclass(frozen=True)
class LeaderProgram:
    """Segments ``(start_s, inputs)``: each input vector holds from its start until the next segment's start."""

    starts: tuple[float, ...]
    inputs: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        if not self.starts or len(self.starts) != len(self.inputs):
            raise ValueError("leader program: need one input vector per segment, and at least one segment")
        if any(not math.isfinite(s) for s in self.starts) or any(b <= a for a, b in zip(self.starts, self.starts[1:])):
            raise ValueError("leader program: segment start times must be finite and increase")
        if any(not all(math.isfinite(v) for v in u) for u in self.inputs):
            raise ValueError("leader program: inputs must be finite numbers")
        if len({len(u) for u in self.inputs}) != 1:
            raise ValueError("leader program: every segment needs the same number of inputs")

    def at(self, t: float) -> np.ndarray:
        index = 0
        for i, start in enumerate(self.starts):
            if t >= start:
                index = i
        return np.array(self.inputs[index], dtype=float)


NUMERICAL_FAILURES = (ValueError, FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError)
PLAN_STEP_S = 0.25  # s: the integration step of a leader's prediction of its plan


def programmed_input(model: VehicleModel, program: LeaderProgram, t: float) -> np.ndarray:
    """The command a program gives at time t, within the model's bounds: what the leader flies, and what its plan
    (and a follower's replica of it, vehicles/peers.py) holds."""
    return model.clip_input(program.at(t))


def observe(model: VehicleModel, estimator: DisturbanceEstimator | None, x: np.ndarray,
            fresh: bool) -> tuple[np.ndarray, str | None]:
    """A leader's look at its state: the current its estimator makes of it (zeros without one), or why it cannot
    be used (``invalid_input``: not a finite state of the model; ``error:<type>``: the estimator's one-period
    prediction failed, and it starts afresh). A stale state (not ``fresh``) teaches the estimator nothing."""
    if x.shape != (model.n_state,) or not np.all(np.isfinite(x)):
        return np.zeros(3), "invalid_input"
    if estimator is None:
        return np.zeros(3), None
    if not fresh:
        estimator.forget()
    try:
        return np.asarray(estimator.update(x)[0:3], dtype=float).copy(), None
    except NUMERICAL_FAILURES as exc:
        estimator.forget()
        return np.zeros(3), f"error:{type(exc).__name__}"


class LeaderController:
    def __init__(self, model: VehicleModel, program: LeaderProgram, ts: float = 1.0, n_p: int = 40,
                 estimate_current: bool = True, plan_step: float = PLAN_STEP_S, announce: float = 0.0) -> None:
        if len(program.inputs[0]) != model.n_input:
            raise ValueError(f"leader program: {model.name} takes {model.n_input} inputs "
                             f"({[s.name for s in model.inputs]}), the program gives {len(program.inputs[0])}")
        self.model = model
        self.program = program
        self.ts = ts
        self.n_p = n_p
        self.plan_step = plan_step
        if not (math.isfinite(announce) and announce >= 0):
            raise ValueError(f"leader: announce must be a finite number of seconds >= 0, got {announce!r}")
        self.announce = announce
        self.estimator = DisturbanceEstimator(model, ts) if estimate_current else None
        self.u_prev = programmed_input(model, program, 0.0)
        self.measurement_fresh = True  # False while the state is stale: the current estimate holds
        self.plan_finite = True  # False after a plan that could not be predicted: the next step is the safe one

    def step(self, t: float, x: np.ndarray, *_: object) -> ControlOutput:
        """The programmed command at time t (bounded); the state feeds the current estimate. The safe command
        instead after a plan that could not be predicted (``prediction_not_finite``), or when the state or the
        estimator's own prediction fails."""
        x = np.asarray(x, dtype=float)
        current, failure = observe(self.model, self.estimator, x, self.measurement_fresh)
        if failure is not None:
            return self._fallback(failure)
        status, mode = "solved", "program"
        u = programmed_input(self.model, self.program, t)
        if not self.plan_finite:
            status, mode = "prediction_not_finite", "fallback"
            u = safe_command(self.model, self.u_prev, self.ts)
        if self.estimator and not np.array_equal(u, self.u_prev):  # a new segment of the program
            self.estimator.forget_force()
        if self.estimator and self.measurement_fresh:
            self.estimator.commit(x, u)
        self.u_prev = u
        return ControlOutput(u, status, mode, current_estimate=current)

    def _fallback(self, reason: str) -> ControlOutput:
        u = safe_command(self.model, self.u_prev, self.ts)
        self.u_prev = u
        return ControlOutput(u, reason, "fallback")

    def prepare(self) -> None:
        """Between two ticks: the estimator's work for the next step (DisturbanceEstimator.prepare)."""
        if self.estimator:
            self.estimator.prepare()

    def plan(self, t: float, x: np.ndarray) -> Plan:
        """The predicted trajectory from state x at time t over the horizon, under the programmed inputs.

        Only the next ``announce`` seconds of the program are revealed; beyond them the plan holds the inputs of
        that moment. With ``announce = 0`` (the default) the plan says "if I keep doing what I do now", which is
        all a follower of a piloted leader can know, and followers do not leave their slots before the leader
        manoeuvres (docs/mpc.md, "what the leader announces"). A prediction that is not finite gives the plan of
        holding x's motion instead (Plan.from_state; x is finite, as a vehicle's state is) and makes the next step
        the safe one."""
        x = np.asarray(x, dtype=float)
        times = t + horizon_steps(self.ts, self.n_p)
        at = [min(tk, t + self.announce) for tk in times[:-1]]
        commands = {s: programmed_input(self.model, self.program, s) for s in set(at)}  # one for all of an unannounced
        inputs = np.array([commands[s] for s in at])  # plan's times (the program held at t), not one per time
        env = self.estimator.environment(x) if self.estimator else make_env(np.zeros(3))
        envs = np.tile(env, (self.n_p, 1))
        states = rollout(self.model.model_id, x, inputs, envs, self.model.params, self.ts, self.plan_step)
        self.plan_finite = all_finite(states)
        if not self.plan_finite:
            return Plan.from_state(t, x[0:6], x[6:12], self.n_p * self.ts, self.ts)
        return Plan(times, states[:, 0:6].copy(), states[:, 6:12].copy())
