"""Scenarios as plain data (a dict, or a TOML file read into one), checked field by field.

Every error names the source, the field path and what was expected, e.g.
``case1.toml: vehicles[2].mpc.n_p: expected an integer >= 1, got 'forty'``.
The layout is documented in docs/scenarios.md.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from bridge.options import BRIDGE_OPTIONS, check_options
from vehicles.control.leader import LeaderProgram
from vehicles.control.mpc import MpcConfig, MpcFollower
from vehicles.control.pid import PidConfig, PidFollower
from vehicles.control.pursuit import PursuitConfig
from vehicles.control.target import EstimatorConfig
from vehicles.environment import Current, Environment, ProximityForce
from vehicles.formation import FormationSchedule, Phase, ScheduleError
from vehicles.limits import MAX_PHASES, MAX_PLAN_POINTS, MAX_VEHICLES
from vehicles.metrics import POOL_DEPTH_TOLERANCE_M, POOL_HEADING_TOLERANCE_DEG
from vehicles.models import VehicleModel, get_model
from vehicles.models.base import ENV_LIMITS
from vehicles.plan_policy import PlanPolicy
from vehicles.sensors import CameraConfig

ROLES = ("leader", "follower")
CONTROLLERS = {"leader": ("program",), "follower": ("mpc", "pid")}


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the file, the field and what was expected."""


@dataclass(frozen=True)
class VehicleSpec:
    id: str
    role: str
    controller: str
    model: VehicleModel
    x0: np.ndarray
    program: LeaderProgram | None = None
    mpc: MpcConfig | None = None
    pid: PidConfig | None = None
    announce: float = 0.0  # leader: seconds of its program revealed in its plan
    backend: str = "sim"  # "sim" (simulated dynamics) or "mavlink" (a real vehicle through bridge/)
    connection: str | None = None  # mavlink: the pymavlink connection string
    bridge: Mapping[str, Any] = field(default_factory=dict)  # mavlink: MavlinkBackend options
    camera: CameraConfig | None = None  # a camera-guided follower (the pool test): it never uses the leader's plan
    estimator: EstimatorConfig | None = None  # ... but its own estimate of the target from camera detections
    pursuit: PursuitConfig | None = None  # ... and its search until it has one


@dataclass(frozen=True)
class PoolSpec:
    """The pool of a pool test: a box from the surface down, its south-west corner at the origin, and the report's
    acquisition rule (fleet/report.py reads these fields from the scenario attachment)."""

    size: np.ndarray  # north, east, depth extents, m
    depth_tolerance_m: float = POOL_DEPTH_TOLERANCE_M
    heading_tolerance_deg: float = POOL_HEADING_TOLERANCE_DEG
    acquisition_s: float | None = None

    def contains(self, position: np.ndarray, margin: float = 0.0) -> bool:
        p = np.asarray(position, dtype=float)[0:3]
        return bool(np.all(p >= margin) and np.all(p <= self.size - margin))


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float
    ts: float
    dt: float
    environment: Environment
    schedule: FormationSchedule
    vehicles: tuple[VehicleSpec, ...]
    source: str = "<scenario>"
    raw: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)
    pool: PoolSpec | None = None
    plans: PlanPolicy = PlanPolicy()  # when followers send their plans (vehicles/plan_policy.py)

    @property
    def leader(self) -> VehicleSpec:
        return next(v for v in self.vehicles if v.role == "leader")

    @property
    def followers(self) -> list[VehicleSpec]:
        return [v for v in self.vehicles if v.role == "follower"]

    @property
    def fleet(self) -> str:
        """The fleet's name in the Zenoh key space: the ``fleet`` field, or one made from the scenario's name."""
        name = self.raw["fleet"] if "fleet" in self.raw else re.sub(r"[^A-Za-z0-9_-]", "-", self.name)[:64]
        return str(name)

    def vehicle(self, vid: str) -> VehicleSpec:
        for v in self.vehicles:
            if v.id == vid:
                return v
        raise KeyError(f"no vehicle {vid!r} in scenario {self.name!r}")


class _Reader:
    """Typed access to nested plain data that reports the path of anything wrong."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, expected: str, got: Any) -> ScenarioError:
        return ScenarioError(f"{self.source}: {path}: expected {expected}, got {got!r}")

    def table(self, data: Any, path: str, known: set[str] | None) -> Mapping[str, Any]:
        """``data`` if it is a table with only ``known`` fields (None: keys that are the caller's to check, such as
        offsets by follower id or model parameters by name)."""
        if not isinstance(data, Mapping):
            raise self.fail(path, "a table", data)
        unknown = set(data) - known if known is not None else set()
        if unknown:
            raise ScenarioError(f"{self.source}: {path}: unknown field(s) {sorted(unknown)}; "
                                f"known: {sorted(known)}")
        return data

    def number(self, data: Mapping[str, Any], key: str, path: str, default: Any = None, *, minimum: float | None = None,
               positive: bool = False) -> float:
        if key not in data:
            if default is None:
                raise ScenarioError(f"{self.source}: {path}.{key}: required field is missing")
            return float(default)
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(f"{path}.{key}", "a finite number", value)
        if positive and value <= 0:
            raise self.fail(f"{path}.{key}", "a number > 0", value)
        if minimum is not None and value < minimum:
            raise self.fail(f"{path}.{key}", f"a number >= {minimum}", value)
        return float(value)

    def vector(self, data: Mapping[str, Any], key: str, path: str, size: int, default: Any = None) -> np.ndarray:
        value = data.get(key, default)
        if value is None:
            raise ScenarioError(f"{self.source}: {path}.{key}: required field is missing")
        ok = isinstance(value, (list, tuple)) and len(value) == size and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        if not ok:
            raise self.fail(f"{path}.{key}", f"a list of {size} finite numbers", value)
        return np.array(value, dtype=float)

    def text(self, data: Mapping[str, Any], key: str, path: str, default: str | None = None,
             choices: tuple[str, ...] | None = None) -> str:
        value = data.get(key, default)
        if not isinstance(value, str) or not value:
            raise self.fail(f"{path}.{key}", "a non-empty string", value)
        if choices and value not in choices:
            raise self.fail(f"{path}.{key}", f"one of {list(choices)}", value)
        return value

    def boolean(self, data: Mapping[str, Any], key: str, path: str, default: bool) -> bool:
        value = data.get(key, default)
        if not isinstance(value, bool):  # "false" (a string) would read as true
            raise self.fail(f"{path}.{key}", "true or false", value)
        return value

    def _numbers(self, values: list, path: str) -> tuple[float, ...]:
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            raise self.fail(path, "a list of finite numbers", values)
        return tuple(float(v) for v in values)

    def dataclass_overrides(self, cls: type, data: Any, path: str) -> Any:
        """``cls`` with the table's values, each checked against its field's type: a list only where the field
        takes a tuple (per-input values, e.g. trust_region), a number only where it takes a float."""
        known = {f.name: f for f in fields(cls)}
        table = self.table(data, path, set(known))
        values = {}
        for key, value in table.items():
            default = getattr(cls(), key)
            annotation = str(known[key].type)
            takes_list = "tuple" in annotation
            takes_number = "float" in re.sub(r"tuple\[[^\]]*\]", "", annotation)  # a float outside any tuple[...]
            where = f"{path}.{key}"
            if isinstance(default, bool):
                if not isinstance(value, bool):
                    raise self.fail(where, "true or false", value)
            elif isinstance(default, int):
                if isinstance(value, bool) or not isinstance(value, int):
                    raise self.fail(where, "an integer", value)
            elif isinstance(default, str):
                if not isinstance(value, str):
                    raise self.fail(where, "a string", value)
            elif isinstance(value, list) and takes_list:
                value = self._numbers(value, where)
            elif takes_number and not isinstance(value, list):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    raise self.fail(where, "a finite number", value)
                value = float(value)
            else:
                expected = ("a finite number or a list of them" if takes_number and takes_list else
                            "a list of finite numbers" if takes_list else "a finite number")
                raise self.fail(where, expected, value)
            values[key] = value
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"{self.source}: {path}: {exc}") from None


BACKENDS = ("sim", "mavlink")
ID_PATTERN = r"[A-Za-z0-9_-]{1,64}"  # fleet and vehicle ids (fleet.keys: they are parts of Zenoh keys)
MAX_START_SPEED = 10.0  # m/s, any axis: far beyond any AUV
MAX_START_RATE = 5.0  # rad/s, any axis
MAX_STEPS_PER_PERIOD = 10_000  # ts / dt: more would make one tick of one vehicle take minutes
# a bridge table's options, each checked by bridge/options.py; pacing is the vehicle process's own business
SCENARIO_BRIDGE_OPTIONS = set(BRIDGE_OPTIONS) - {"pace"}

TOP_FIELDS = {"name", "description", "duration", "ts", "dt", "environment", "formation", "vehicles", "fleet",
              "clock", "supervisor", "paper", "pool", "plans"}
VEHICLE_FIELDS = {"id", "role", "controller", "model", "model_params", "eta", "nu", "actuators", "program", "mpc",
                  "pid", "backend", "connection", "bridge", "announce_s", "camera", "estimator", "pursuit"}
POOL_FIELDS = {"size_m", "depth_tolerance_m", "heading_tolerance_deg", "acquisition_s", "description"}


def load_scenario(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Build and check a :class:`Scenario` from plain data."""
    r = _Reader(source)
    top = r.table(data, "scenario", TOP_FIELDS)
    name = r.text(top, "name", "scenario", default="scenario")
    if "fleet" in top and not (isinstance(top["fleet"], str) and re.fullmatch(ID_PATTERN, top["fleet"])):
        raise r.fail("scenario.fleet", "a fleet name of 1-64 letters, digits, '_' or '-'", top["fleet"])
    duration = r.number(top, "duration", "scenario", positive=True)
    ts = r.number(top, "ts", "scenario", default=1.0, positive=True)
    dt = r.number(top, "dt", "scenario", default=0.05, positive=True)
    if dt > ts:
        raise r.fail("scenario.dt", f"an integration step <= ts ({ts})", dt)
    if ts / dt > MAX_STEPS_PER_PERIOD:
        smallest = ts / MAX_STEPS_PER_PERIOD
        raise r.fail("scenario.dt", f"an integration step >= ts / {MAX_STEPS_PER_PERIOD} ({smallest:g})", dt)
    if duration < ts:
        raise r.fail("scenario.duration", f"at least one control period (ts = {ts})", duration)

    env_data = r.table(top.get("environment", {}), "environment", {"current", "proximity"})
    try:
        cur = r.table(env_data.get("current", {}), "environment.current",
                      {"speed", "direction_deg", "vertical", "profile"})
        profile = _profile(r, cur.get("profile", []))
        current = Current(r.number(cur, "speed", "environment.current", 0.0, minimum=0.0),
                          r.number(cur, "direction_deg", "environment.current", 0.0),
                          r.number(cur, "vertical", "environment.current", 0.0), profile)
        prox = r.table(env_data.get("proximity", {}), "environment.proximity",
                       {"max_force", "cutoff", "saturation", "enabled"})
        proximity = ProximityForce(r.number(prox, "max_force", "environment.proximity", 1.0, minimum=0.0),
                                   r.number(prox, "cutoff", "environment.proximity", 6.0, positive=True),
                                   r.number(prox, "saturation", "environment.proximity", 1.5, positive=True),
                                   r.boolean(prox, "enabled", "environment.proximity", True))
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"{source}: environment: {exc}") from None

    form = r.table(top.get("formation"), "formation", {"transition", "blend_time", "phases"})
    phases_raw = form.get("phases")
    if not isinstance(phases_raw, list) or not phases_raw:
        raise r.fail("formation.phases", "a non-empty list of {t, offsets} tables", phases_raw)
    if len(phases_raw) > MAX_PHASES:  # the leader could not send the schedule (fleet/messages.py)
        raise r.fail("formation.phases", f"at most {MAX_PHASES} phases (what a formation message carries)",
                     f"{len(phases_raw)} phases")
    phases = []
    for i, ph in enumerate(phases_raw):
        path = f"formation.phases[{i}]"
        ph = r.table(ph, path, {"t", "offsets"})
        offsets_raw = r.table(ph.get("offsets"), f"{path}.offsets", None)
        offsets = {str(k): tuple(r.vector(offsets_raw, k, f"{path}.offsets", 3)) for k in offsets_raw}
        phases.append(Phase(r.number(ph, "t", path), offsets))
    try:
        schedule = FormationSchedule(tuple(phases), r.text(form, "transition", "formation", "instant"),
                                     r.number(form, "blend_time", "formation", 60.0, positive=True))
    except ScheduleError as exc:
        raise ScenarioError(f"{source}: {exc}") from None

    vehicles_raw = top.get("vehicles")
    if not isinstance(vehicles_raw, list) or not vehicles_raw:
        raise r.fail("vehicles", "a non-empty list of vehicle tables", vehicles_raw)
    if len(vehicles_raw) > MAX_VEHICLES:  # the supervisor's clock could not name them all
        raise r.fail("vehicles", f"at most {MAX_VEHICLES} vehicles (what a clock message carries)",
                     f"{len(vehicles_raw)} vehicles")
    vehicles = [_vehicle(r, v, f"vehicles[{i}]", ts) for i, v in enumerate(vehicles_raw)]
    ids = [v.id for v in vehicles]
    if len(set(ids)) != len(ids):
        raise ScenarioError(f"{source}: vehicles: ids must be unique, got {ids}")
    links = [v.connection for v in vehicles if v.connection is not None]
    shared = sorted({c for c in links if links.count(c) > 1})
    if shared:  # two bridges on one link would each take the other's vehicle for theirs
        raise ScenarioError(f"{source}: vehicles: each real vehicle needs its own connection; shared: {shared}")
    leaders = [v.id for v in vehicles if v.role == "leader"]
    if len(leaders) != 1:
        raise ScenarioError(f"{source}: vehicles: exactly one vehicle must have role 'leader', got {leaders}")
    followers = sorted(v.id for v in vehicles if v.role == "follower")
    if followers != schedule.followers:
        raise ScenarioError(f"{source}: formation: the schedule names followers {schedule.followers}, the vehicles "
                            f"list has followers {followers}; they must match")
    for i, v in enumerate(vehicles):
        if v.backend == "sim" and dt > v.model.max_dt:
            raise r.fail("scenario.dt", f"an integration step <= {v.model.max_dt:g} s, the most the {v.model.name} "
                                        f"model of {v.id} integrates stably", dt)
    _check_environment_limits(r, current, proximity, len(vehicles))
    _check_controllers(r, vehicles, schedule)
    pool = _pool(r, top.get("pool"), vehicles) if "pool" in top else None
    return Scenario(name, duration, ts, dt, Environment(current, proximity), schedule, tuple(vehicles), source,
                    dict(data), pool, _plans(r, top.get("plans", {})))


def _plans(r: _Reader, data: Any) -> PlanPolicy:
    """The ``[plans]`` table: when followers send their plans (vehicles/plan_policy.py)."""
    table = r.table(data, "plans", {"tolerance_m", "max_age_s"})
    default = PlanPolicy()
    return PlanPolicy(r.number(table, "tolerance_m", "plans", default.tolerance_m, minimum=0.0),
                      r.number(table, "max_age_s", "plans", default.max_age_s, positive=True))


def _check_environment_limits(r: _Reader, current: Current, proximity: ProximityForce, n_vehicles: int) -> None:
    """The environment a vehicle can be sent (ENV_LIMITS): a current, a shear or a force beyond them is refused
    here, not at the tick where it first occurs, hours into a run."""
    factors = [abs(f) for _, f in current.profile] or [1.0]
    beta = math.radians(current.direction_deg)  # the clock carries north and east components, each limited
    horizontal = current.speed * max(factors) * max(abs(math.cos(beta)), abs(math.sin(beta)))
    pairs = list(current.profile)
    shear = max((current.speed * abs(f2 - f1) / (d2 - d1) for (d1, f1), (d2, f2) in zip(pairs, pairs[1:])),
                default=0.0)
    force = proximity.max_force * max(n_vehicles - 1, 0) if proximity.enabled else 0.0
    checks = (("environment.current", "a current of at most", max(horizontal, abs(current.vertical)), ENV_LIMITS[0],
               "m/s north, east or down (speed times the largest profile factor, by direction; vertical)"),
              ("environment.current.profile", "a change of current with depth of at most", shear, ENV_LIMITS[3],
               "1/s"),
              ("environment.proximity.max_force", "a total proximity force of at most", force, ENV_LIMITS[6],
               f"N (max_force times the {max(n_vehicles - 1, 0)} other vehicles)"))
    for path, what, value, limit, unit in checks:
        if value > limit:
            raise r.fail(path, f"{what} {limit:g} {unit}", round(value, 6))


def _check_controllers(r: _Reader, vehicles: list[VehicleSpec], schedule: FormationSchedule) -> None:
    """Build each follower's controller once: its checks against the model (input counts, min_input within the
    bounds) fail here, with the vehicle named, rather than in the vehicle's own process once the fleet runs."""
    for i, v in enumerate(vehicles):
        if v.mpc is not None and v.mpc.n_p + 1 > MAX_PLAN_POINTS:  # its plan is its prediction: one point a period
            raise r.fail(f"vehicles[{i}].mpc.n_p", f"an integer <= {MAX_PLAN_POINTS - 1} (the follower's plan, one "
                                                   f"point a period and its start, must fit a plan message)",
                         v.mpc.n_p)
        try:
            if v.mpc is not None:
                MpcFollower(v.model, v.id, schedule, v.mpc)
            elif v.pid is not None:
                PidFollower(v.model, v.id, schedule, v.pid)
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"{r.source}: vehicles[{i}] ({v.id}): {exc}") from None


def _profile(r: _Reader, data: Any) -> tuple[tuple[float, float], ...]:
    """The current's depth profile: [depth_m, factor] pairs of finite numbers."""
    if not isinstance(data, (list, tuple)):
        raise r.fail("environment.current.profile", "a list of [depth_m, factor] pairs", data)
    pairs = []
    for i, pair in enumerate(data):
        if not (isinstance(pair, (list, tuple)) and len(pair) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pair)):
            raise r.fail(f"environment.current.profile[{i}]", "a pair [depth_m, factor] of finite numbers", pair)
        pairs.append((float(pair[0]), float(pair[1])))
    return tuple(pairs)


def _pool(r: _Reader, data: Any, vehicles: list[VehicleSpec]) -> PoolSpec:
    """The ``[pool]`` table: the pool's size, and every vehicle must start inside it."""
    table = r.table(data, "pool", POOL_FIELDS)
    size = r.vector(table, "size_m", "pool", 3)
    if np.any(size <= 0):
        raise r.fail("pool.size_m", "three extents > 0 (north, east, depth), m", table["size_m"])
    acquisition = r.number(table, "acquisition_s", "pool", minimum=0.0) if "acquisition_s" in table else None
    pool = PoolSpec(size, r.number(table, "depth_tolerance_m", "pool", POOL_DEPTH_TOLERANCE_M, positive=True),
                    r.number(table, "heading_tolerance_deg", "pool", POOL_HEADING_TOLERANCE_DEG, positive=True),
                    acquisition)
    for i, v in enumerate(vehicles):
        if not pool.contains(v.x0[0:3]):
            raise r.fail(f"vehicles[{i}].eta", f"a start inside the pool (0..{size.tolist()} m north, east, down)",
                         v.x0[0:3].tolist())
    return pool


def _check_start(r: _Reader, path: str, model: VehicleModel, nu: np.ndarray, actuators: np.ndarray) -> None:
    """A start the model can integrate: speeds within MAX_START_SPEED and MAX_START_RATE (a vehicle started at
    1e6 m/s diverges on its first tick) and, where the actuator states are the commands (rpm and fins), within the
    inputs' bounds."""
    if np.any(np.abs(nu[0:3]) > MAX_START_SPEED) or np.any(np.abs(nu[3:6]) > MAX_START_RATE):
        raise r.fail(f"{path}.nu", f"velocities within {MAX_START_SPEED:g} m/s and {MAX_START_RATE:g} rad/s",
                     nu.tolist())
    if model.command_of_actuators is not None:  # thrusters: their limits are the model's own business
        return
    slack = 1e-9 * np.maximum(1.0, np.abs(model.input_upper - model.input_lower))
    if np.any(actuators < model.input_lower - slack) or np.any(actuators > model.input_upper + slack):
        raise r.fail(f"{path}.actuators", f"actuator states within the inputs' bounds "
                                          f"{model.input_lower.tolist()} to {model.input_upper.tolist()}",
                     actuators.tolist())


def _vehicle(r: _Reader, data: Any, path: str, ts: float) -> VehicleSpec:
    v = r.table(data, path, VEHICLE_FIELDS)
    vid = r.text(v, "id", path)
    if not re.fullmatch(ID_PATTERN, vid):  # the id is part of Zenoh keys and of the log's file names
        raise r.fail(f"{path}.id", "an id of 1-64 letters, digits, '_' or '-'", vid)
    role = r.text(v, "role", path, choices=ROLES)
    controller = r.text(v, "controller", path, CONTROLLERS[role][0], choices=CONTROLLERS[role])
    params = r.table(v.get("model_params", {}), f"{path}.model_params", None)
    try:
        model = get_model(r.text(v, "model", path, "remus100"), **params)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{r.source}: {path}.model: {exc}") from None
    eta = r.vector(v, "eta", path, 6, [0.0] * 6)
    nu = r.vector(v, "nu", path, 6, [0.0] * 6)
    n_act = model.actuator_slice.stop - model.actuator_slice.start
    actuators = r.vector(v, "actuators", path, n_act, [0.0] * n_act)
    _check_start(r, path, model, nu, actuators)
    x0 = model.initial_state(eta, nu, actuators)
    program = mpc = pid = None
    announce = 0.0
    if role == "leader":
        program = _program(r, v.get("program"), f"{path}.program", model)
        announce = r.number(v, "announce_s", path, 0.0, minimum=0.0)
    elif "announce_s" in v:
        raise r.fail(f"{path}.announce_s", "no announce_s on a follower (only the leader announces its program)",
                     v["announce_s"])
    elif controller == "mpc":
        mpc = r.dataclass_overrides(MpcConfig, {"ts": ts, **_tuning(r, v, "mpc", path)}, f"{path}.mpc")
    else:
        pid = r.dataclass_overrides(PidConfig, {"ts": ts, **_tuning(r, v, "pid", path)}, f"{path}.pid")
    camera, estimator, pursuit = _camera_guidance(r, v, path, role, controller)
    backend = r.text(v, "backend", path, "sim", choices=BACKENDS)
    connection = None
    bridge: Mapping[str, Any] = {}
    if backend == "mavlink":
        connection = r.text(v, "connection", path)
        try:
            bridge = check_options(r.table(v.get("bridge", {}), f"{path}.bridge", SCENARIO_BRIDGE_OPTIONS))
        except ValueError as exc:  # names the option: "bridge.command_timeout: expected ..."
            raise ScenarioError(f"{r.source}: {path}.{exc}") from None
        if model.name != "bluerov2":
            raise r.fail(f"{path}.model", "'bluerov2' with backend 'mavlink' (the bridge drives ArduSub)", model.name)
    elif "connection" in v or "bridge" in v:
        raise r.fail(f"{path}.backend", "'mavlink' when a connection or bridge options are given", backend)
    return VehicleSpec(vid, role, controller, model, x0, program, mpc, pid, announce, backend, connection, bridge,
                       camera, estimator, pursuit)


def _tuning(r: _Reader, v: Mapping[str, Any], key: str, path: str) -> dict[str, Any]:
    """A follower's ``mpc`` or ``pid`` table. Its period is the scenario's ``ts``: a controller planning on another
    period than the one it is called at predicts the wrong motion (the MPC fell back every tick)."""
    table = r.table(v.get(key, {}), f"{path}.{key}", None)
    if "ts" in table:
        raise r.fail(f"{path}.{key}.ts", "no ts here (the scenario's ts is every controller's period)", table["ts"])
    return dict(table)


def _camera_guidance(r: _Reader, v: Mapping[str, Any], path: str, role: str, controller: str
                     ) -> tuple[CameraConfig | None, EstimatorConfig | None, PursuitConfig | None]:
    """``camera``, ``estimator`` and ``pursuit`` tables: only on an MPC follower, and the last two only with a
    camera (without one the follower flies on the leader's published plan, as every other follower does)."""
    if "camera" not in v:
        for name in ("estimator", "pursuit"):
            if name in v:
                raise r.fail(f"{path}.{name}", "a camera table as well (it tracks what the camera sees)", v[name])
        return None, None, None
    if role != "follower" or controller != "mpc":
        raise r.fail(f"{path}.camera", "a camera on an MPC follower only", v["camera"])
    return (r.dataclass_overrides(CameraConfig, v["camera"], f"{path}.camera"),
            r.dataclass_overrides(EstimatorConfig, v.get("estimator", {}), f"{path}.estimator"),
            r.dataclass_overrides(PursuitConfig, v.get("pursuit", {}), f"{path}.pursuit"))


def _program(r: _Reader, data: Any, path: str, model: VehicleModel) -> LeaderProgram:
    """Segments ``{t, <input>, ...}``; an input in radians may be given in degrees as ``<input>_deg``."""
    if not isinstance(data, list) or not data:
        raise r.fail(path, "a non-empty list of {t, inputs...} tables", data)
    known = {"t"}
    for spec in model.inputs:
        known.add(spec.name)
        if spec.unit == "rad":
            known.add(spec.name + "_deg")
    starts, inputs = [], []
    for i, seg in enumerate(data):
        seg_path = f"{path}[{i}]"
        seg = r.table(seg, seg_path, known)
        starts.append(r.number(seg, "t", seg_path))
        values = []
        for spec in model.inputs:
            if spec.name + "_deg" in seg:
                values.append(math.radians(r.number(seg, spec.name + "_deg", seg_path)))
            else:
                values.append(r.number(seg, spec.name, seg_path, 0.0))
        inputs.append(tuple(values))
    try:
        return LeaderProgram(tuple(starts), tuple(inputs))
    except ValueError as exc:
        raise ScenarioError(f"{r.source}: {path}: {exc}") from None


def load_scenario_file(path: str | Path) -> tuple[Scenario, str]:
    """Read and check a TOML scenario file; returns the scenario and the file's text (stored in the run's log)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return load_scenario(data, str(path)), text
