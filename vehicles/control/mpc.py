"""The follower's model predictive controller: one QP per period, every constraint of the paper in it.

Data flow of one step (see docs/mpc.md):
measured state -> current estimate -> nonlinear free response and its sensitivities (linearise.py) ->
reference over the horizon from the leader's plan and the schedule (reference.py) -> QP (qp.py) -> command.

Decision variables: input increments over the control horizon (scaled by each input's range) and three slacks
(dynamic limits, sensor cone, separation). Hard: actuator bounds and rates. Soft, with an exact (linear) penalty so
they hold whenever they can: yaw-rate bound from the minimum turning radius, pitch bound, sensor cone and
separation.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Annotated, Literal, Sequence

import msgspec
import numpy as np
from msgspec import Meta

from vehicles.arrays import all_finite
from vehicles.control.dropback import Loop, LoopSettings, plan_loop
from vehicles.control.estimator import CurrentEstimator, DisturbanceEstimator, StateNoise
from vehicles.control.linearise import normalised_if_finite, predict_affine
from vehicles.control.qp import DenseQp, QpResult
from vehicles.control.reference import Plan, Reference, follower_reference, horizon_steps
from vehicles.control.rows import follower_rows, increment_box
from vehicles.control.tracking import cost_matrices
from vehicles.control.trim import SlotTrim, TrimSettings
from vehicles.formation import FormationSchedule, same_phase
from vehicles.limits import MAX_PLAN_POINTS
from vehicles.models import VehicleModel, make_env
from vehicles.schema import Config, Count, Finite, NonNegative, Positive

MAX_SUB_STEPS = 100  # RK4 sub-steps per period of the prediction
# m/s a period: the current estimate's random walk for a follower on a navigation estimate (on the exact state the
# estimator's own, 0.002). Its measurement rows are noisier, so its gain is smaller, and in a long turn of a plant
# that differs the current it holds for the plant's sway (estimator.py) lags as it turns with the hull: at 0.002
# the 30 %-less-drag turn of case1-realistic-low-drag held 0.33 m of sway in one of 40 seeds, at 0.003 at most
# 0.27 m over the four realistic scenarios (docs/performance.md, "The realistic scenarios over seeds").
NAVIGATION_CURRENT_WALK = 3e-3
# periods: a follower's plan is its prediction, one point a period and its start, and must fit a plan message
MAX_HORIZON = MAX_PLAN_POINTS - 1
Fractions = tuple[NonNegative, ...]


class Weights(Config):
    """The cost's weights: tracking errors (decaying along the horizon), increments, slack penalties."""

    increment: NonNegative = 30.0  # on increments normalised by each input's range (see docs/mpc.md)
    increment_factors: Fractions | None = None  # per-input multipliers of ``increment`` (None: all 1)
    position: tuple[NonNegative, NonNegative, NonNegative] = (1.0, 1.0, 1.0)  # per metre, north/east/down
    heading: NonNegative = 3.0  # per radian, on the course through the water
    bow_heading: NonNegative = 0.0  # per radian, on where the bow points against the slot's course (0: free)
    pitch: NonNegative = 3.0  # per radian, on the flight-path angle
    surge: NonNegative = 2.0  # per m/s
    horizon_decay: NonNegative = 10.0  # s: tracking weights decay as exp(-t/decay) along the horizon (0: uniform)
    slack_linear: NonNegative = 2e3  # exact penalty of the soft constraints' slacks
    slack_quadratic: NonNegative = 2e3


class Limits(Config):
    """Constraints: on the inputs (hard) and on the motion (soft: they hold whenever they can)."""

    min_input: tuple[Finite, ...] | None = None  # raise the inputs' lower bounds (e.g. a minimum rpm), one per input
    # largest increment per period, as a fraction of each input's range: one for all inputs, or one per input
    # (0: the actuator rate only)
    trust_region: NonNegative | Fractions = 0.065
    min_turn_radius: NonNegative = 8.0  # m, becomes |r| <= U / R_min over the horizon
    max_pitch_deg: Annotated[float, Meta(ge=0.0, le=90.0)] = 30.0
    sensor_cone_deg: Annotated[float, Meta(ge=0.0, le=180.0)] = 60.0  # half-angle the leader is kept within
    # when the cone applies: at the instants where the slot itself sees the leader inside it ("when_consistent"),
    # always, or never
    cone_mode: Literal["when_consistent", "always", "off"] = "when_consistent"
    min_separation: NonNegative = 3.0  # m, to the leader and to neighbours' predicted trajectories
    separation_horizon: NonNegative = 12.0  # m: a neighbour farther than min_separation + this is left out


class Approach(Config):
    """How a far slot is approached (reference.py): the reference closes on it instead of jumping to it."""

    speed: NonNegative = 0.0  # m/s relative to the slot (0: the slot is asked for at once)
    clearance: NonNegative = 0.0  # m: an approach that would pass closer to the leader goes round astern of it
    taper: NonNegative = 0.0  # s: time constant of the approach's exponential end (0: straight in at speed)
    catch_up_speed: NonNegative = 0.0  # m/s when the slot is far ahead (0: ``speed``)
    catch_up_distance: NonNegative = 15.0  # m the slot must be ahead of the follower for that speed


class MpcConfig(Config):
    """Tuning and constraints. Defaults are the paper's where it gives them (Ts 1 s, Np 40, Nc 2)."""

    ts: Positive = 1.0  # s, the control period (a scenario sets it from its own ts)
    n_p: Annotated[int, Meta(ge=1, le=MAX_HORIZON)] = 40  # prediction horizon, periods
    n_c: Annotated[int, Meta(ge=1, le=MAX_HORIZON)] = 2  # control horizon, periods (at most n_p)
    n_sub: Annotated[int, Meta(ge=1, le=MAX_SUB_STEPS)] = 4  # RK4 sub-steps of the prediction per period
    relinearise_every: Count = 0  # re-linearise the body dynamics on the free response every so many periods
    preview: bool = True  # the leader's plan and the schedule over the horizon (False: a fixed reference)
    schedule_preview: NonNegative = 0.0  # s of the formation schedule to look ahead (n_p * ts or more: all of it)
    estimate_current: bool = True  # estimate the current from the prediction's errors (False: still water)
    estimate_force: bool = True  # and beside it a body-fixed force (estimator.py; False: the current alone)
    weights: Weights = msgspec.field(default_factory=Weights)
    limits: Limits = msgspec.field(default_factory=Limits)
    approach: Approach = msgspec.field(default_factory=Approach)
    loop: LoopSettings = msgspec.field(default_factory=LoopSettings)  # drop-back loops (dropback.py)
    trim: TrimSettings = msgspec.field(default_factory=TrimSettings)  # integral action on the error (trim.py)

    def check(self) -> None:
        if self.n_c > self.n_p:
            raise ValueError(f"n_c {self.n_c} is longer than the prediction horizon n_p {self.n_p}")


@dataclass
class ControlOutput:
    """A command and what the controller says about it."""

    u: np.ndarray
    status: str
    mode: str
    solve_ms: float = 0.0  # wall time of the step
    cpu_ms: float = 0.0  # CPU time of the step on its thread: what it costs, whatever else shares the cores
    qp_ms: float = 0.0
    iterations: int = 0
    slack: dict[str, float] = field(default_factory=dict)
    plan: np.ndarray | None = None  # own predicted eta (n_p + 1, 6)
    breakdown: dict[str, float] = field(default_factory=dict)
    current_estimate: np.ndarray | None = None
    manoeuvre: bool = False  # flying a planned manoeuvre away from the slot (a drop-back loop, dropback.py)


@dataclass
class QpProblem:
    """One follower's QP of one step, and what is needed to turn its solution into a command."""

    p: np.ndarray
    c: np.ndarray
    rows: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    z_lo: np.ndarray
    z_hi: np.ndarray
    free: np.ndarray
    sens: np.ndarray
    dscale: np.ndarray
    current: np.ndarray
    x: np.ndarray
    start: float
    marks: dict[str, float]


def safe_command(model: VehicleModel, u_prev: np.ndarray, ts: float) -> np.ndarray:
    """Hold the inputs the model says to hold (the REMUS 100's propeller), ease the others toward neutral at
    their rate, within bounds: finite always."""
    u = np.where(np.isfinite(u_prev), u_prev, model.neutral_input)
    u = model.clip_input(u)
    step = model.input_rate * ts
    neutral = model.neutral_input
    ease = np.ones(model.n_input, dtype=bool)
    ease[list(model.held_inputs)] = False
    u[ease] = u[ease] + np.clip(neutral[ease] - u[ease], -step[ease], step[ease])
    return model.clip_input(u)


class MpcFollower:
    """Decentralised MPC of one follower: it needs only the leader's plan, the schedule and neighbours' plans."""

    def __init__(self, model: VehicleModel, follower_id: str, schedule: FormationSchedule,
                 config: MpcConfig | None = None, state_noise: StateNoise | None = None) -> None:
        """``state_noise``: how noisy the states it is given are from one period to the next (a navigation
        estimate's, vehicles.navigation); None: the plant's exact state. The disturbance estimator weighs its
        one-period prediction errors by it, so that it learns the water and the plant, not the noise, and lets its
        current walk faster (NAVIGATION_CURRENT_WALK) to keep pace with a turn all the same."""
        self.model = model
        self.id = follower_id
        self.schedule = schedule
        self.config = config or MpcConfig()
        cfg = self.config
        if follower_id not in schedule.followers:
            raise ValueError(f"mpc: follower {follower_id!r} is not in the formation schedule")
        lim, w = cfg.limits, cfg.weights
        self.lower = model.input_lower.copy()
        if lim.min_input is not None:  # the counts depend on the model: checked here, the values by MpcConfig
            if len(lim.min_input) != model.n_input:
                raise ValueError(f"mpc: limits.min_input needs {model.n_input} values")
            self.lower = np.maximum(self.lower, np.asarray(lim.min_input, dtype=float))
        self.upper = model.input_upper.copy()
        self._configured = (self.lower.copy(), self.upper.copy())  # the bounds before a vehicle's own (limit_inputs)
        if np.any(self.lower > self.upper):  # every QP would be infeasible: the follower would only ever fall back
            raise ValueError(f"mpc: limits.min_input {list(lim.min_input)} is above the inputs' upper bounds "
                             f"{self.upper.tolist()}")
        factors = np.ones(model.n_input) if w.increment_factors is None else np.asarray(w.increment_factors, float)
        if factors.shape != (model.n_input,):
            raise ValueError(f"mpc: weights.increment_factors needs {model.n_input} values")
        self._increment_diag = w.increment * np.tile(factors, cfg.n_c)
        self._w_position = np.asarray(w.position, dtype=float)
        self._decay = np.ones(cfg.n_p)
        if w.horizon_decay > 0:
            self._decay = np.exp(-cfg.ts * np.arange(cfg.n_p) / w.horizon_decay)
        self.scale = self.upper - model.input_lower
        self._dscale = np.tile(self.scale, cfg.n_c)  # per decision variable: the increments are normalised by it
        self._dscale.flags.writeable = False
        self.rate_step = model.input_rate * cfg.ts
        if np.ndim(lim.trust_region) == 1 and len(lim.trust_region) != model.n_input:
            raise ValueError(f"mpc: limits.trust_region needs one fraction or {model.n_input} of them")
        trust = np.broadcast_to(np.asarray(lim.trust_region, dtype=float), (model.n_input,))
        self.rate_step = np.where(trust > 0, np.minimum(self.rate_step, trust * (self.upper - model.input_lower)),
                                  self.rate_step)
        self.u_prev = model.clip_input(model.neutral_input.copy())
        self.estimator: DisturbanceEstimator | CurrentEstimator = (
            DisturbanceEstimator(model, cfg.ts, **({} if state_noise is None else {
                "noise": state_noise.rows(), "current_walk": NAVIGATION_CURRENT_WALK}))
            if cfg.estimate_force else CurrentEstimator(model, cfg.ts))
        self.qp = DenseQp()
        n_state = model.n_state
        self._eps_x = np.full(n_state, 1e-6)
        self._eps_x[model.actuator_slice] = 1e-4
        self._eps_u = np.maximum(np.abs(self.scale) * 1e-6, 1e-8)
        self.steps = 0
        self._cpu_start = 0.0
        self.measurement_fresh = True  # False while a bridge reports stale telemetry: the current estimate holds
        self._loop_settings = cfg.loop
        self.loop: Loop | None = None  # the drop-back loop being flown (dropback.py), if any
        self._loop_phase: tuple[FormationSchedule, int] | None = None  # the schedule and phase it was planned in
        self.trim = SlotTrim(cfg.trim, cfg.ts)  # the slot's shift against the measured error (trim.py)

    def reset(self, u0: np.ndarray | None = None) -> None:
        self.u_prev = self.model.clip_input(self.model.neutral_input.copy() if u0 is None else np.asarray(u0, float))
        self.estimator.reset()
        self.loop = None
        self.trim.reset()

    def prepare(self) -> None:
        """Between two ticks, after the command has gone out: what the next step needs from this period alone
        (the disturbance estimator's prediction of it, DisturbanceEstimator.prepare). Optional; same numbers either
        way."""
        if self.config.estimate_current:
            self.estimator.prepare()

    # ------------------------------------------------------------------------------------------------------------
    def step(self, t: float, x: np.ndarray, leader: Plan, neighbours: Sequence[Plan] = ()) -> ControlOutput:
        """One control period: the command to apply from time t, given the measured state x.

        ``neighbours``: other vehicles' plans, for separation (the leader's is always used, kept farther by its
        spread one period ahead: leader_margin). Never raises on bad numbers: a non-finite state or plan gives the
        safe command.
        """
        start = time.perf_counter()
        self._cpu_start = time.thread_time()
        x = np.asarray(x, dtype=float)
        if x.shape != (self.model.n_state,) or not all_finite(x) or not math.isfinite(t):
            return self._fallback("invalid_input", start)
        try:
            return self._solve(t, x, leader, neighbours, start)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            return self._fallback(f"error:{type(exc).__name__}", start)

    def _fallback(self, reason: str, start: float) -> ControlOutput:
        u = safe_command(self.model, self.u_prev, self.config.ts)
        self.u_prev = u
        return ControlOutput(u, reason, "fallback", solve_ms=(time.perf_counter() - start) * 1e3,
                             cpu_ms=(time.thread_time() - self._cpu_start) * 1e3)

    def _solve(self, t: float, x: np.ndarray, leader: Plan, neighbours: Sequence[Plan],
               start: float) -> ControlOutput:
        problem = self.build(t, x, leader, neighbours, start)
        if isinstance(problem, ControlOutput):
            return problem
        result = self.qp.solve(problem.p, problem.c, problem.rows, problem.lo, problem.hi, problem.z_lo,
                               problem.z_hi)
        problem.marks["qp"] = time.perf_counter()
        return self.finish(problem, result.z if result.ok else None, result)

    def limit_inputs(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Bound the commands further by what the vehicle can give (a bridge's reachable force demands at the
        pilot's gain): within the model's bounds and the configuration's, each call from those again; the last
        command is taken as what the vehicle gives of it. Bounds that would leave no command (or are not finite)
        are ignored."""
        lo = np.maximum(self._configured[0], np.asarray(lower, dtype=float))
        hi = np.minimum(self._configured[1], np.asarray(upper, dtype=float))
        if lo.shape == self.lower.shape and np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi):
            self.lower, self.upper = lo, hi
            self.u_prev = np.minimum(np.maximum(self.u_prev, lo), hi)  # what the vehicle gives of the last command

    def build(self, t: float, x: np.ndarray, leader: Plan, neighbours: Sequence[Plan],
              start: float) -> "QpProblem | ControlOutput":
        """This step's QP (or the fallback command when the prediction is unusable). Public for the centralised
        baseline (vehicles.control.centralised), which stacks every follower's problem into one QP."""
        cfg, model = self.config, self.model
        marks = {}
        if not self.measurement_fresh:
            self.estimator.forget()
        env = self._environment(x)
        current = env[0:3].copy()
        marks["estimate"] = time.perf_counter()
        free, sens = predict_affine(model.model_id, x, self.u_prev, env, model.params, cfg.ts, cfg.n_sub,
                                    cfg.n_p, cfg.n_c, self._eps_x, self._eps_u, cfg.relinearise_every)
        marks["predict"] = time.perf_counter()
        dscale = self._dscale
        finite, sens = normalised_if_finite(free, sens, dscale)  # sensitivities to normalised increments
        if not finite:
            return self._fallback("prediction_not_finite", start)
        n_p, n_dec = cfg.n_p, model.n_input * cfg.n_c

        self._update_loop(t, x, leader)
        if self.trim.on and self.loop is None and self.measurement_fresh and cfg.preview:
            self.trim.update(self.schedule, self.id, t, x[0:3], leader.at(t))
        approach = cfg.approach
        ref = follower_reference(self.schedule, self.id, leader, t, cfg.ts, n_p, current, cfg.preview,
                                 cfg.schedule_preview, x[0:3], approach.speed, approach.clearance, approach.taper,
                                 None if self.loop is None else self.loop.positions,
                                 approach.catch_up_speed, approach.catch_up_distance, self.trim.shift)
        marks["reference"] = time.perf_counter()

        p_mat, c_vec = self._cost(free, sens, ref, current, n_dec)
        z_lo, z_hi, z_reach = increment_box(self.lower, self.upper, self.u_prev, self.rate_step, self.scale, cfg.n_c)
        rows, lo, hi = self._constraints(t, free, sens, ref, neighbours, n_dec, z_reach,
                                         leader_margin(leader, t, cfg.ts))
        marks["build"] = time.perf_counter()
        return QpProblem(p_mat, c_vec, rows, lo, hi, z_lo, z_hi, free, sens, dscale, current, x, start, marks)

    def _environment(self, x: np.ndarray) -> np.ndarray:
        """The estimator's update with the measured state x: the environment to predict with (current, and
        body force when estimated), or still water."""
        if not self.config.estimate_current:
            return make_env()
        if isinstance(self.estimator, CurrentEstimator):
            return make_env(self.estimator.update(x))
        return self.estimator.update(x)

    def finish(self, problem: "QpProblem", z: np.ndarray | None, result: QpResult) -> ControlOutput:
        """The command from the QP's solution z (this follower's part of it), or the fallback if it failed."""
        if z is None:
            out = self._fallback(f"qp_{result.status}", problem.start)
            out.qp_ms = result.solve_ms
            return out
        n_u, n_dec = self.model.n_input, problem.dscale.shape[0]
        du = z[:n_dec] * problem.dscale
        u = self.u_prev + du[:n_u]
        u = np.minimum(np.maximum(u, self.lower), self.upper)  # guard against solver tolerance
        plan = (problem.free + problem.sens @ z[:n_dec])[:, 0:6]
        if self.measurement_fresh:
            self.estimator.commit(problem.x, u)
        self.u_prev = u
        self.steps += 1
        end = time.perf_counter()
        breakdown = {}
        previous = problem.start
        for name in ("estimate", "predict", "reference", "build", "qp"):
            mark = problem.marks.get(name, previous)
            breakdown[name] = (mark - previous) * 1e3
            previous = mark
        breakdown["finish"] = (end - previous) * 1e3
        mode = "mpc" if self.loop is None else "mpc-loop"
        return ControlOutput(u, "solved", mode, solve_ms=(end - problem.start) * 1e3, qp_ms=result.solve_ms,
                             cpu_ms=(time.thread_time() - self._cpu_start) * 1e3,
                             iterations=result.iterations,
                             slack={"dynamic": float(z[n_dec]), "cone": float(z[n_dec + 1]),
                                    "separation": float(z[n_dec + 2])},
                             plan=plan, breakdown=breakdown, current_estimate=problem.current,
                             manoeuvre=self.loop is not None)

    def _update_loop(self, t: float, x: np.ndarray, leader: Plan) -> None:
        """End a drop-back loop that is done, or whose slot has moved (a new phase, or a new schedule; a smooth
        blend within a phase does not count); start one when loops are on and the follower is far ahead of, or off
        the depth of, its slot (dropback.py)."""
        if self._loop_settings.radius <= 0 or not self.config.preview:
            return
        phase = (self.schedule, self.schedule.phase_index(t))
        moved = not same_phase(self._loop_phase, phase)
        if self.loop is not None and (self.loop.done(t) or moved):
            self.loop = None
        if self.loop is not None:
            return
        now = leader.sample(np.array([t, t + self.config.ts]))
        slot = self.schedule.desired_position(self.id, t, now[0])
        speed = math.hypot(now[1, 0] - now[0, 0], now[1, 1] - now[0, 1]) / self.config.ts
        self.loop = plan_loop(t, x[0:3], float(x[5]), slot, float(now[0, 5]), speed, self._loop_settings)
        self._loop_phase = phase

    # ------------------------------------------------------------------------------------------------------------
    def _cost(self, free: np.ndarray, sens: np.ndarray, ref: Reference, current: np.ndarray, n_dec: int):
        w = self.config.weights
        return cost_matrices(free, sens, ref.position, ref.heading, ref.heading_valid, ref.pitch, ref.surge,
                             np.asarray(current, dtype=float), self._w_position, w.heading, w.pitch, w.surge,
                             w.bow_heading, self._decay, self._increment_diag, w.slack_quadratic, w.slack_linear)

    def _constraints(self, t: float, free: np.ndarray, sens: np.ndarray, ref: Reference,
                     neighbours: Sequence[Plan], n_dec: int, z_reach: np.ndarray, leader_extra: float = 0.0):
        """Rows and bounds (compiled, rows.follower_rows): cumulative input bounds beyond the first increment
        (hard), yaw rate from the minimum turning radius and pitch (slack 0), sensor cone (slack 1), separation
        from the leader (``leader_extra`` metres more: leader_margin) and the neighbours, linearised about the free
        response (slack 2)."""
        cfg = self.config
        n_p = cfg.n_p
        times = t + horizon_steps(cfg.ts, n_p)
        # the leader's and each neighbour's positions over the horizon, those that are usable (finite)
        lim = cfg.limits
        others = np.empty((1 + len(neighbours), n_p + 1, 3))
        separation = np.full(1 + len(neighbours), lim.min_separation)  # and more from a lost neighbour's plan
        kept = 0
        if ref.leader_position.shape == (n_p + 1, 3):
            others[0] = ref.leader_position
            kept = int(all_finite(others[0]))  # checked where it is contiguous (a plan's sampled columns are not)
            separation[0] += leader_extra
        for plan in neighbours:
            if plan.positions_into(times, others[kept]):
                separation[kept] += plan.clearance
                kept += 1
        cone = math.radians(lim.sensor_cone_deg)
        return follower_rows(free, sens, z_reach, n_dec + 3, self.scale, self.lower - self.u_prev,
                             self.upper - self.u_prev, cfg.n_c, np.hypot(free[:, 6], free[:, 7]),
                             max(lim.min_turn_radius, 1e-3), math.radians(lim.max_pitch_deg), cone,
                             lim.cone_mode != "off", lim.cone_mode == "when_consistent", ref.leader_position,
                             ref.position, ref.heading, others[:kept], separation[:kept], lim.separation_horizon)


def leader_margin(plan: Plan, t: float, ts: float) -> float:
    """Metres beyond min_separation to keep from the leader: how far its plan says it may be off one period ahead
    (its spread, a piloted leader's; 0 without one). One period: by then the follower plans again, with the
    leader's next plan; the spread farther ahead (metres, 20 s ahead of a pilot) is its plan's business, not a
    distance to keep all along the horizon."""
    if plan.spread is None:
        return 0.0
    return float(np.interp(t + ts, plan.times, plan.spread))


def warm_up(model: VehicleModel) -> None:
    """Throwaway steps with every constraint family active (cone, separation from the leader and from a
    neighbour), the second with an estimator update, so that each compiled kernel is loaded before the first real
    step rather than in it (a kernel's first call costs about 30 ms)."""
    from vehicles.formation import Phase

    schedule = FormationSchedule((Phase(0.0, {"warm": (-6.0, 0.0, 0.0)}),))
    follower = MpcFollower(model, "warm", schedule, MpcConfig())
    speed = 1.5
    x = model.initial_state([0.0, 0.0, 20.0, 0.0, 0.0, 0.0], [speed, 0.0, 0.0, 0.0, 0.0, 0.0])
    follower.reset(model.clip_input(model.neutral_input.copy()))
    nu = np.array([speed, 0.0, 0.0, 0.0, 0.0, 0.0])
    leader = Plan.from_state(0.0, np.array([5.0, 0.0, 20.0, 0.0, 0.0, 0.0]), nu, 40.0, 1.0)
    neighbour = Plan.from_state(0.0, np.array([0.0, 3.0, 20.0, 0.0, 0.0, 0.0]), nu, 40.0, 1.0)
    follower.step(0.0, x, leader, [neighbour])
    follower.prepare()
    follower.step(0.0, x, leader, [neighbour])  # compares the state with the prediction of the first step
