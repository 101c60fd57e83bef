"""Scenarios: a TOML file (or a dict) decoded into the tables below by one path (vehicles/schema.py), then built
into the :class:`Scenario` the simulation and the fleet run.

Every error names the source, the field path and what was expected, e.g.
``case1.toml: vehicles[2].mpc.n_p: expected <= 199``. The layout is documented in docs/scenarios.md.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping

import msgspec
import numpy as np
from msgspec import Meta

from vehicles.control.excitation import ExcitationConfig, ExcitationProgram, build_program
from vehicles.control.leader import LeaderProgram
from vehicles.control.mpc import MAX_SUB_STEPS, MpcConfig, MpcFollower
from vehicles.control.pid import PidConfig, PidFollower
from vehicles.control.piloted import PilotedConfig
from vehicles.control.pursuit import PursuitConfig
from vehicles.control.target import EstimatorConfig
from vehicles.environment import Current, Environment, ProximityForce
from vehicles.formation import TRANSITIONS, FormationSchedule, Phase, ScheduleError
from vehicles.identification import identified_table, model_overrides
from vehicles.limits import MAX_OFFSETS, MAX_PHASES, MAX_VEHICLES
from vehicles.link import AcousticLink, LinkConfig
from vehicles.mission import Mission, MissionError, MissionTable, build_mission
from vehicles.metrics import POOL_DEPTH_TOLERANCE_M, POOL_HEADING_TOLERANCE_DEG
from vehicles.models import VehicleModel, get_model
from vehicles.models.base import ENV_LIMITS, PlantFactorError
from vehicles.monitor import MonitorConfig
from vehicles.navigation import NavigationConfig
from vehicles.peers import MAX_FORMATIONS, MAX_PACKET_PHASES, STATE_LAYOUT, leader_layout
from vehicles.plant import PlantTable, plant_model
from vehicles.plan_policy import PlanPolicy
from vehicles.schema import BIG, BridgeTable, Config, Finite, FrameTable, Id, NonNegative, Positive, decode
from vehicles.sensors import CameraConfig

CLOCKS = ("lockstep", "realtime")
MAX_START_SPEED = 10.0  # m/s, any axis: far beyond any AUV
MAX_START_RATE = 5.0  # rad/s, any axis
MAX_STEPS_PER_PERIOD = 10_000  # ts / dt: more would make one tick of one vehicle take minutes


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the file, the field and what was expected."""


# ---------------------------------------------------------------------------------------------------------------
# The file's tables (docs/scenarios.md)

Vector3 = tuple[Finite, Finite, Finite]
Vector6 = tuple[Finite, Finite, Finite, Finite, Finite, Finite]


class CurrentTable(Config):
    speed: NonNegative = 0.0  # m/s
    direction_deg: Finite = 0.0  # the direction it flows toward, from north, clockwise
    vertical: Finite = 0.0  # m/s, down positive
    profile: list[tuple[Finite, Finite]] = []  # [depth_m, factor] pairs: the speed's factor by depth


class ProximityTable(Config):
    max_force: NonNegative = 1.0  # N, cap of the repulsive sway force between two vehicles
    cutoff: Positive = 6.0  # m, no force beyond this distance
    saturation: Positive = 1.5  # m, the force is at its cap closer than this
    enabled: bool = True


class EnvironmentTable(Config):
    current: CurrentTable = msgspec.field(default_factory=CurrentTable)
    proximity: ProximityTable = msgspec.field(default_factory=ProximityTable)


class PhaseTable(Config):
    t: Finite  # s, when the phase starts
    offsets: Annotated[dict[Id, Vector3], Meta(max_length=MAX_OFFSETS)]  # by follower: [surge, sway, heave], m


class FormationTable(Config, kw_only=True):
    transition: Literal[TRANSITIONS] = "instant"  # type: ignore[valid-type]
    blend_time: Positive = 60.0  # s, of a smooth transition
    # at most what a formation message carries (fleet/messages.py)
    phases: Annotated[list[PhaseTable], Meta(min_length=1, max_length=MAX_PHASES)]


class PoolTable(Config):
    size_m: tuple[Positive, Positive, Positive]  # north, east, depth extents from the south-west corner, m
    depth_tolerance_m: Positive = POOL_DEPTH_TOLERANCE_M  # the report's acquisition rule
    heading_tolerance_deg: Positive = POOL_HEADING_TOLERANCE_DEG
    acquisition_s: NonNegative | None = None  # s: the report's acquisition time limit (None: none)


class VehicleTable(Config):
    id: Id
    role: Literal["leader", "follower"]
    # leader: program (default), mission, or piloted (a person flies it: backend mavlink); follower: mpc (default)
    # or pid
    controller: Literal["program", "mission", "piloted", "excitation", "mpc", "pid"] | None = None
    model: str = "remus100"
    # checked by the model; a string: an identified file (fleet identify) for the controller's model, the path
    # relative to the scenario file (the plant keeps the nominal model)
    model_params: dict[str, Any] | Annotated[str, Meta(min_length=1)] = {}
    eta: Vector6 = (0.0,) * 6  # north, east, down (m), roll, pitch, yaw (rad)
    nu: Vector6 = (0.0,) * 6  # body velocities (m/s, rad/s)
    actuators: list[Finite] | None = None  # the model's actuator states (None: zeros)
    program: Annotated[list[dict[str, Any]], Meta(min_length=1)] | None = None  # leader: {t, <input>...} segments
    announce_s: NonNegative = 0.0  # leader: seconds of its program revealed in its plan
    mission: MissionTable | None = None  # a mission leader's items and final action (vehicles/mission.py)
    mpc: MpcConfig | None = None
    pid: PidConfig | None = None
    camera: CameraConfig | None = None
    estimator: EstimatorConfig | None = None
    pursuit: PursuitConfig | None = None
    monitor: MonitorConfig | None = None  # a follower's: when it says it cannot hold its slot (vehicles/monitor.py)
    navigation: NavigationConfig | None = None  # a simulated follower's sensors and filter (vehicles/navigation)
    backend: Literal["sim", "mavlink"] = "sim"
    connection: Annotated[str, Meta(min_length=1)] | None = None  # mavlink: the pymavlink connection string
    bridge: BridgeTable | None = None  # mavlink: the bridge's options
    plant: PlantTable | None = None  # sim: how the simulated plant differs from the model (vehicles/plant.py)
    piloted: PilotedConfig | None = None  # a piloted leader's prediction (vehicles/control/piloted.py)
    excitation: ExcitationConfig | None = None  # an excitation leader's program (vehicles/control/excitation.py)

    def check(self) -> None:
        leader = self.role == "leader"
        controller = self.controller or ("program" if leader else "mpc")
        if leader != (controller in ("program", "mission", "piloted", "excitation")):
            expected = "program, mission, piloted or excitation" if leader else "mpc or pid"
            raise ValueError(f"controller: expected {expected} for a {self.role}, got {controller!r}")
        if controller == "mission":  # a leader flies exactly one of a program and a mission
            if self.mission is None:
                raise ValueError("mission: missing: a mission leader flies its mission table")
            if self.program is not None:
                raise ValueError("program: a mission leader flies its mission, not a program")
            if self.announce_s != 0.0:
                raise ValueError("announce_s: only on a program leader (a mission leader's plan is its whole "
                                 "prediction)")
        elif self.mission is not None:
            raise ValueError("mission: only on a leader with controller 'mission'")
        if controller == "piloted" and self.backend != "mavlink":
            raise ValueError("controller: 'piloted' needs backend 'mavlink' (a person flies a real vehicle)")
        if controller == "piloted" and (self.program is not None or self.announce_s != 0.0):
            raise ValueError(f"{'program' if self.program is not None else 'announce_s'}: not on a piloted leader "
                             f"(its pilot flies it)")
        if controller == "program" and self.program is None:
            raise ValueError("program: missing: a leader flies its program")
        only = {"program": ("a leader", leader), "announce_s": ("a leader", leader or self.announce_s == 0.0),
                "piloted": ("a piloted leader", controller == "piloted"),
                "excitation": ("an excitation leader", controller == "excitation"),
                "mpc": ("an mpc follower", controller == "mpc"), "pid": ("a pid follower", controller == "pid"),
                "camera": ("an mpc follower", controller == "mpc" and not leader),
                "monitor": ("a follower that tracks its leader's plan", not leader and self.camera is None),
                "navigation": ("a simulated follower that tracks its leader's plan",
                               not leader and self.camera is None and self.backend == "sim")}
        for name, (where, allowed) in only.items():
            if not allowed and getattr(self, name) not in (None, 0.0):
                raise ValueError(f"{name}: only on {where}")
        for name in ("estimator", "pursuit"):
            if self.camera is None and getattr(self, name) is not None:
                raise ValueError(f"{name}: only with a camera table (it tracks what the camera sees)")
        if self.backend == "mavlink" and self.connection is None:
            raise ValueError("connection: missing: a mavlink vehicle needs its connection string")
        if self.backend != "mavlink" and (self.connection is not None or self.bridge is not None):
            raise ValueError("backend: expected 'mavlink' when a connection or bridge options are given")
        if self.backend == "mavlink" and self.plant is not None:
            raise ValueError("plant: only with backend 'sim' (a real vehicle is its own plant)")


class ScenarioFile(Config, kw_only=True):
    name: Annotated[str, Meta(min_length=1)] = "scenario"
    description: str = ""
    fleet: Id | None = None  # the fleet's name in the Zenoh key space (None: made from the name)
    clock: Literal[CLOCKS] = "lockstep"  # type: ignore[valid-type]
    duration: Positive  # s
    ts: Positive = 1.0  # s, the control period of every vehicle
    dt: Positive = 0.05  # s, the integration step of the simulated plants
    environment: EnvironmentTable = msgspec.field(default_factory=EnvironmentTable)
    formation: FormationTable
    plans: PlanPolicy = msgspec.field(default_factory=PlanPolicy)
    link: LinkConfig = msgspec.field(default_factory=LinkConfig)  # what carries vehicle-to-vehicle messages
    formations: list[FormationTable] = []  # the preloaded set a change may choose from (after [formation])
    pool: PoolTable | None = None
    frame: FrameTable | None = None  # the fleet's frame on the earth, for real vehicles' positions
    # at most what the supervisor's clock message can name
    vehicles: Annotated[list[VehicleTable], Meta(min_length=1, max_length=MAX_VEHICLES)]

    def check(self) -> None:
        if self.dt > self.ts:
            raise ValueError(f"dt: expected an integration step <= ts ({self.ts:g}), got {self.dt:g}")
        if self.ts / self.dt > MAX_STEPS_PER_PERIOD:
            raise ValueError(f"dt: expected an integration step >= ts / {MAX_STEPS_PER_PERIOD} "
                             f"({self.ts / MAX_STEPS_PER_PERIOD:g}), got {self.dt:g}")
        if self.duration < self.ts:
            raise ValueError(f"duration: expected at least one control period (ts = {self.ts:g}), "
                             f"got {self.duration:g}")
        ids = [v.id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            raise ValueError(f"vehicles: ids must be unique, got {ids}")
        links = [v.connection for v in self.vehicles if v.connection is not None]
        shared = sorted({c for c in links if links.count(c) > 1})
        if shared:  # two bridges on one link would each take the other's vehicle for theirs
            raise ValueError(f"vehicles: each real vehicle needs its own connection; shared: {shared}")
        real = [v.id for v in self.vehicles if v.backend == "mavlink"]
        if len(real) > 1 and self.frame is None:  # each would be placed from its own EKF origin: frames apart
            raise ValueError(f"frame: missing: real vehicles {real} share the fleet's frame only through its place "
                             f"on the earth, [frame] origin = [latitude_deg, longitude_deg]")
        leaders = [v.id for v in self.vehicles if v.role == "leader"]
        if len(leaders) != 1:
            raise ValueError(f"vehicles: exactly one vehicle must have role 'leader', got {leaders}")


# ---------------------------------------------------------------------------------------------------------------
# What the rest of the code uses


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
    bridge: Mapping[str, Any] = field(default_factory=dict)  # mavlink: the MavlinkBackend options given
    camera: CameraConfig | None = None  # a camera-guided follower (the pool test): it never uses the leader's plan
    estimator: EstimatorConfig | None = None  # ... but its own estimate of the target from camera detections
    pursuit: PursuitConfig | None = None  # ... and its search until it has one
    monitor: MonitorConfig = field(default_factory=MonitorConfig)  # a follower's health rules (vehicles/monitor.py)
    navigation: NavigationConfig | None = None  # its sensors and filter; None: the controller reads the truth
    plant: VehicleModel | None = None  # the simulated plant's model, when a plant table makes it differ from model
    mission: Mission | None = None  # a mission leader's path (vehicles/mission.py)
    piloted: PilotedConfig | None = None  # a piloted leader's prediction
    excitation: ExcitationProgram | None = None  # an excitation leader's program
    model_file: str | None = None  # the identified file the controller's model comes from (None: model_params)

    @property
    def plant_model(self) -> VehicleModel:
        """The model a simulated plant of this vehicle integrates: ``model`` unless its plant table says otherwise
        (the controller always predicts with ``model``)."""
        return self.model if self.plant is None else self.plant


@dataclass(frozen=True)
class PoolSpec:
    """The pool of a pool test: a box from the surface down, its south-west corner at the origin, and the report's
    acquisition rule (vehicles.metrics.pool_metrics reads these fields, from the scenario attachment of a log)."""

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
    clock: str = "lockstep"  # how the fleet's clock runs: "lockstep" (as fast as all vehicles) or "realtime"
    fleet_id: str | None = None  # the ``fleet`` field
    description: str = ""
    link: LinkConfig = LinkConfig()  # what carries vehicle-to-vehicle messages (vehicles/link.py)
    formations: tuple[FormationSchedule, ...] = ()  # the preloaded set: the schedule first, then [[formations]]
    frame_origin: tuple[float, float] | None = None  # [frame] origin: the fleet frame's [latitude, longitude], deg

    @property
    def acoustic(self) -> bool:
        """Whether the vehicles hear each other only through an acoustic link's packets."""
        return self.link.kind == "acoustic"

    @property
    def leader(self) -> VehicleSpec:
        return next(v for v in self.vehicles if v.role == "leader")

    @property
    def followers(self) -> list[VehicleSpec]:
        return [v for v in self.vehicles if v.role == "follower"]

    @property
    def fleet(self) -> str:
        """The fleet's name in the Zenoh key space: the ``fleet`` field, or one made from the scenario's name."""
        return self.fleet_id if self.fleet_id is not None else re.sub(r"[^A-Za-z0-9_-]", "-", self.name)[:64]

    def vehicle(self, vid: str) -> VehicleSpec:
        for v in self.vehicles:
            if v.id == vid:
                return v
        raise KeyError(f"no vehicle {vid!r} in scenario {self.name!r}")


# ---------------------------------------------------------------------------------------------------------------
# Loading: decode, then the checks that need a model or the whole scenario


class _Source:
    def __init__(self, source: str) -> None:
        self.source = source
        self.identified: dict[str, Mapping[str, Any]] = {}

    def fail(self, path: str, expected: str, got: Any) -> ScenarioError:
        return ScenarioError(f"{self.source}: {path}: expected {expected}, got {got!r}")

    def error(self, path: str, exc: Exception) -> ScenarioError:
        return ScenarioError(f"{self.source}: {path}: {exc}")


def load_scenario(data: Mapping[str, Any], source: str = "<scenario>",
                  identified: Mapping[str, Mapping[str, Any]] | None = None) -> Scenario:
    """Decode and check a :class:`Scenario` from plain data (a TOML file's tables). ``identified``: the tables of
    the identified files that vehicles name as their ``model_params``, by the name given (load_scenario_file reads
    them); a vehicle naming one not given is refused."""
    r = _Source(source)
    _refuse_bridge_origins(r, data)
    r.identified = dict(identified or {})
    try:
        top = decode(data, ScenarioFile)
    except ValueError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    env = top.environment
    try:
        current = Current(env.current.speed, env.current.direction_deg, env.current.vertical,
                          tuple((float(d), float(f)) for d, f in env.current.profile))
        p = env.proximity
        proximity = ProximityForce(p.max_force, p.cutoff, p.saturation, p.enabled)
    except ValueError as exc:
        raise r.error("environment", exc) from None
    schedule = _schedule(r, top.formation, "formation")
    preloaded = [_schedule(r, table, f"formations[{i}]") for i, table in enumerate(top.formations)]
    raw_vehicles = data["vehicles"]
    vehicles = [_vehicle(r, v, raw_vehicles[i], f"vehicles[{i}]", top) for i, v in enumerate(top.vehicles)]
    followers = sorted(v.id for v in vehicles if v.role == "follower")
    if followers != schedule.followers:
        raise ScenarioError(f"{source}: formation: the schedule names followers {schedule.followers}, the vehicles "
                            f"list has followers {followers}; they must match")
    _check_environment_limits(r, current, proximity, len(vehicles))
    _check_controllers(r, vehicles, schedule)
    pool = _pool(r, top.pool, vehicles) if top.pool is not None else None
    formations = (schedule, *preloaded)
    for i, other in enumerate(preloaded):
        if other.followers != schedule.followers:
            raise ScenarioError(f"{source}: formations[{i}]: names followers {other.followers}, the fleet has "
                                f"{schedule.followers}")
    if top.link.kind == "acoustic":
        vehicles = _acoustic(r, top, vehicles, formations)
    return Scenario(top.name, top.duration, top.ts, top.dt, Environment(current, proximity), schedule,
                    tuple(vehicles), source, dict(data), pool, top.plans, top.clock, top.fleet, top.description,
                    top.link, formations, None if top.frame is None else top.frame.origin)


def _refuse_bridge_origins(r: _Source, data: Mapping[str, Any]) -> None:
    """A vehicle's ``bridge.origin`` would be a second fleet frame: the fleet has one, ``[frame] origin``, and each
    vehicle's own EKF origin is read from the vehicle."""
    vehicles = data.get("vehicles")
    for i, v in enumerate(vehicles if isinstance(vehicles, list) else []):
        bridge = v.get("bridge") if isinstance(v, Mapping) else None
        if isinstance(bridge, Mapping) and "origin" in bridge:
            raise ScenarioError(f"{r.source}: vehicles[{i}].bridge.origin: the fleet's frame has one origin, the "
                                f"scenario's [frame] origin = [latitude_deg, longitude_deg]; each vehicle's own EKF "
                                f"origin is read from the vehicle (docs/scenarios.md)")


def _schedule(r: _Source, table: FormationTable, path: str) -> FormationSchedule:
    try:
        phases = tuple(Phase(ph.t, {k: tuple(v) for k, v in ph.offsets.items()}) for ph in table.phases)
        return FormationSchedule(phases, table.transition, table.blend_time)
    except ScheduleError as exc:
        raise r.error(path, exc) from None


def _acoustic(r: _Source, top: ScenarioFile, vehicles: list[VehicleSpec],
              formations: tuple[FormationSchedule, ...]) -> list[VehicleSpec]:
    """An acoustic link's checks (its slots, packets that fit its payload, what the packets can name) and its
    rules for the followers' monitors: the leader silent for ``leader_timeout_s`` is a cause, and for
    ``leader_lost_s`` the safe behaviour."""
    link = top.link
    leader = next(v for v in vehicles if v.role == "leader")
    try:
        AcousticLink(link, top.ts, leader.id, [v.id for v in vehicles if v.role == "follower"])
    except ValueError as exc:
        raise r.error("link", exc) from None
    size = leader_layout(leader.model).size
    if size > link.payload_bytes or STATE_LAYOUT.size > link.payload_bytes:
        raise r.fail("link.payload_bytes", f"at least {max(size, STATE_LAYOUT.size)} bytes: the leader's packet "
                                           f"({leader.model.name}, {leader.model.n_input} inputs) is {size} bytes, "
                                           f"a follower's {STATE_LAYOUT.size}", link.payload_bytes)
    if len(formations) > MAX_FORMATIONS:
        raise r.fail("formations", f"at most {MAX_FORMATIONS - 1} preloaded formations beside [formation] (a "
                                   f"packet names one by 4 bits)", len(formations) - 1)
    for i, schedule in enumerate(formations):
        if len(schedule.phases) > MAX_PACKET_PHASES:
            where = "formation" if i == 0 else f"formations[{i - 1}]"
            raise r.fail(f"{where}.phases", f"at most {MAX_PACKET_PHASES} phases over an acoustic link",
                         len(schedule.phases))
    for i, v in enumerate(vehicles):
        if v.camera is not None:
            raise r.fail(f"vehicles[{i}].camera", "no camera-guided follower over an acoustic link (its camera "
                                                  "reads the leader's true position, which no packet carries)",
                         "a camera table")
    rules = {"leader_age_s": link.leader_timeout_s, "leader_lost_s": link.leader_lost_s}
    return [v if v.role == "leader" else replace(v, monitor=msgspec.structs.replace(v.monitor, **rules))
            for v in vehicles]


def _check_environment_limits(r: _Source, current: Current, proximity: ProximityForce, n_vehicles: int) -> None:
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


def _check_controllers(r: _Source, vehicles: list[VehicleSpec], schedule: FormationSchedule) -> None:
    """Build each follower's controller once: its checks against the model (input counts, min_input within the
    bounds) fail here, with the vehicle named, rather than in the vehicle's own process once the fleet runs."""
    for i, v in enumerate(vehicles):
        try:
            if v.mpc is not None:
                MpcFollower(v.model, v.id, schedule, v.mpc)
            elif v.pid is not None:
                PidFollower(v.model, v.id, schedule, v.pid)
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"{r.source}: vehicles[{i}] ({v.id}): {exc}") from None


def _pool(r: _Source, table: PoolTable, vehicles: list[VehicleSpec]) -> PoolSpec:
    """The ``[pool]`` table: the pool's size, and every vehicle must start inside it."""
    pool = PoolSpec(np.array(table.size_m, dtype=float), table.depth_tolerance_m, table.heading_tolerance_deg,
                    table.acquisition_s)
    for i, v in enumerate(vehicles):
        if not pool.contains(v.x0[0:3]):
            raise r.fail(f"vehicles[{i}].eta", f"a start inside the pool (0..{pool.size.tolist()} m north, east, "
                                               f"down)", v.x0[0:3].tolist())
    return pool


def _check_start(r: _Source, path: str, model: VehicleModel, nu: np.ndarray, actuators: np.ndarray) -> None:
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


def _controller_model(r: _Source, v: VehicleTable, path: str) -> tuple[VehicleModel, VehicleModel]:
    """The vehicle's nominal model (its model_params table's, or none with an identified file) and its
    controller's (the identified file's when model_params names one)."""
    inline = v.model_params if isinstance(v.model_params, dict) else {}
    try:
        nominal = get_model(v.model, **inline)
    except (TypeError, ValueError) as exc:
        raise r.error(f"{path}.model", exc) from None
    if isinstance(v.model_params, dict):
        return nominal, nominal
    name = v.model_params
    if name not in r.identified:
        raise r.fail(f"{path}.model_params", "an identified file read with the scenario file (load_scenario_file)",
                     name)
    try:
        table = identified_table(r.identified[name], name)
        if table.model != v.model:
            raise ValueError(f"{name}: model: identified for a {table.model}, the vehicle is a {v.model}")
        return nominal, get_model(v.model, **model_overrides(table, name))
    except ValueError as exc:
        raise r.error(f"{path}.model_params", exc) from None


def _vehicle(r: _Source, v: VehicleTable, data: Mapping[str, Any], path: str, top: ScenarioFile) -> VehicleSpec:
    nominal, model = _controller_model(r, v, path)
    n_act = model.actuator_slice.stop - model.actuator_slice.start
    if v.actuators is not None and len(v.actuators) != n_act:
        raise r.fail(f"{path}.actuators", f"{n_act} actuator states (the {model.name} model's)", v.actuators)
    eta, nu = np.array(v.eta, dtype=float), np.array(v.nu, dtype=float)
    actuators = np.array(v.actuators if v.actuators is not None else [0.0] * n_act, dtype=float)
    _check_start(r, path, model, nu, actuators)
    if v.backend == "sim" and top.dt > model.max_dt:
        raise r.fail("dt", f"an integration step <= {model.max_dt:g} s, the most the {model.name} model of {v.id} "
                           f"integrates stably", top.dt)
    if v.backend == "mavlink" and model.name != "bluerov2":
        raise r.fail(f"{path}.model", "'bluerov2' with backend 'mavlink' (the bridge drives ArduSub)", model.name)
    role = v.role
    controller = v.controller or ("program" if role == "leader" else "mpc")
    for table in ("mpc", "pid"):  # the period is the scenario's: a controller planning on another period than the
        # one it is called at predicts the wrong motion
        if isinstance(data.get(table), Mapping) and "ts" in data[table]:
            raise r.fail(f"{path}.{table}.ts", "no ts here (the scenario's ts is every controller's period)",
                         data[table]["ts"])
    mpc = _mpc(r, v, data, path, top, model) if controller == "mpc" else None
    pid = msgspec.structs.replace(v.pid or PidConfig(), ts=top.ts) if controller == "pid" else None
    program = _program(r, v.program, f"{path}.program", model) if controller == "program" else None
    if program is not None and v.backend == "sim" and model.steady_inputs is not None:
        _check_steady(r, f"{path}.program", model, program)
    excitation = None
    if controller == "excitation":
        try:
            excitation = build_program(v.excitation or ExcitationConfig(), model)
        except ValueError as exc:
            raise r.error(f"{path}.excitation", exc) from None
        if excitation.duration > top.duration:
            raise r.fail("duration", f"at least the excitation program of {v.id} ({excitation.duration:g} s)",
                         top.duration)
    mission = None
    if controller == "mission":
        try:
            mission = build_mission(v.mission, model, (float(eta[0]), float(eta[1]), float(eta[2])))
        except MissionError as exc:
            raise r.error(f"{path}.mission.{exc.field}", exc) from None
    camera = v.camera
    estimator = (v.estimator or EstimatorConfig()) if camera is not None else None
    pursuit = (v.pursuit or PursuitConfig()) if camera is not None else None
    bridge = {k: getattr(v.bridge, k) for k in data.get("bridge", {})} if v.bridge is not None else {}
    piloted = (v.piloted or PilotedConfig()) if controller == "piloted" else None
    if piloted is not None and piloted.window_s < 2 * top.ts:
        raise r.fail(f"{path}.piloted.window_s", f"at least two control periods ({2 * top.ts:g} s: the fit needs "
                                                 f"three states)", piloted.window_s)
    try:
        plant = plant_model(nominal, v.plant)
    except PlantFactorError as exc:
        raise r.error(f"{path}.plant.{exc.field}", exc) from None
    return VehicleSpec(v.id, role, controller, model, model.initial_state(eta, nu, actuators), program, mpc, pid,
                       v.announce_s, v.backend, v.connection, bridge, camera, estimator, pursuit,
                       v.monitor or MonitorConfig(), v.navigation, None if plant is model else plant, mission,
                       piloted, excitation, v.model_params if isinstance(v.model_params, str) else None)


def _mpc(r: _Source, v: VehicleTable, data: Mapping[str, Any], path: str, top: ScenarioFile,
         model: VehicleModel) -> MpcConfig:
    """The vehicle's MPC settings on the scenario's period. Its prediction step ts / n_sub must be one the model
    integrates stably (``max_dt``, as the plant's step): an n_sub not given is raised to the least that is, one
    given below it is refused."""
    mpc = msgspec.structs.replace(v.mpc or MpcConfig(), ts=top.ts)
    least = math.ceil(top.ts / model.max_dt - 1e-9)
    if least > MAX_SUB_STEPS:
        raise r.fail("ts", f"at most {MAX_SUB_STEPS * model.max_dt:g} s for the MPC of {v.id} ({MAX_SUB_STEPS} "
                           f"prediction steps of the {model.name} model's {model.max_dt:g} s a period)", top.ts)
    given = isinstance(data.get("mpc"), Mapping) and "n_sub" in data["mpc"]
    if not given:
        return msgspec.structs.replace(mpc, n_sub=max(mpc.n_sub, least))
    if mpc.n_sub < least:
        raise r.fail(f"{path}.mpc.n_sub", f"at least {least} (a prediction step ts / n_sub <= {model.max_dt:g} s, "
                                          f"the most the {model.name} model integrates stably)", mpc.n_sub)
    return mpc


def _program(r: _Source, segments: list[dict[str, Any]], path: str, model: VehicleModel) -> LeaderProgram:
    """Segments ``{t, <input>, ...}``; an input in radians may be given in degrees as ``<input>_deg``."""
    known = {"t"}
    for spec in model.inputs:
        known.add(spec.name)
        if spec.unit == "rad":
            known.add(spec.name + "_deg")
    starts, inputs = [], []
    for i, seg in enumerate(segments):
        unknown = sorted(set(seg) - known)
        if unknown:
            raise ScenarioError(f"{r.source}: {path}[{i}]: unknown field '{unknown[0]}'; known: "
                                f"{', '.join(sorted(known))}")
        if "t" not in seg:
            raise ScenarioError(f"{r.source}: {path}[{i}]: missing required field 't'")
        for key, value in seg.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not abs(value) <= BIG:
                raise r.fail(f"{path}[{i}].{key}", "a finite number", value)
        starts.append(float(seg["t"]))
        values = []
        for spec in model.inputs:
            if spec.name + "_deg" in seg:
                values.append(math.radians(seg[spec.name + "_deg"]))
            else:
                values.append(float(seg.get(spec.name, 0.0)))
        inputs.append(tuple(values))
    try:
        return LeaderProgram(tuple(starts), tuple(inputs))
    except ValueError as exc:
        raise r.error(path, exc) from None


def _check_steady(r: _Source, path: str, model: VehicleModel, program: LeaderProgram) -> None:
    """A program that holds an input the model cannot fly open loop (a BlueROV2's surge, sway or yaw: its yaw-sway
    mode spins it) is refused, pointing to a mission."""
    moving = sorted({model.inputs[j].name for u in program.inputs for j, value in enumerate(u)
                     if value != 0.0 and j not in model.steady_inputs})
    if moving:
        raise r.fail(path, f"no {', '.join(moving)} held open loop: a {model.name} is unstable under it (a constant "
                           f"surge demand spins it); give it a mission (controller = \"mission\") and its autopilot "
                           f"flies it", moving)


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
    return load_scenario(data, str(path), _identified_files(path, data)), text


def _identified_files(path: Path, data: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    """The tables of the identified files the vehicles name as their model_params, relative to the scenario."""
    out: dict[str, Mapping[str, Any]] = {}
    vehicles = data.get("vehicles")
    for i, v in enumerate(vehicles if isinstance(vehicles, list) else []):
        name = v.get("model_params") if isinstance(v, Mapping) else None
        if not isinstance(name, str) or not name or name in out:
            continue
        where = path.parent / name
        try:
            out[name] = tomllib.loads(where.read_text())
        except OSError as exc:
            raise ScenarioError(f"{path}: vehicles[{i}].model_params: cannot read the identified file {where} "
                                f"({exc.strerror})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{path}: vehicles[{i}].model_params: {where} is not valid TOML: {exc}") from None
    return out
