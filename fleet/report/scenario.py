"""What a run's scenario attachment says: leader, followers, vehicle models, each follower's limits and the
leader's program.

A scenario that ``vehicles.scenario.load_scenario`` refuses (a table newer than this build knows, a hand-edited
value) is read as plain TOML for the same few fields, with a warning: the report is still written.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from typing import Any, Mapping

import msgspec

from fleet.report.log import ReportError, RunLog
from fleet.report.timeline import schedules_in_force
from vehicles.formation import FormationSchedule, ScheduleError
from vehicles.metrics import Limits, finite_number


@dataclass
class Context:
    """The run's vehicles and limits, and the warnings collected while reading them."""

    leader: str
    followers: list[str]
    models: dict[str, Any]  # id -> VehicleModel
    limits: dict[str, Limits]
    program_starts: list[float] = field(default_factory=list)
    program_inputs: list[list[float]] = field(default_factory=list)
    input_names: list[str] = field(default_factory=list)
    schedule: FormationSchedule | None = None  # the scenario's own, when the log holds no formation message
    raw: Mapping[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    ts: float = 1.0  # s, the control period: what one health message stands for
    mission: Any = None  # the leader's mission (vehicles.mission.Mission), when it flew one


def default_limits(overrides: Mapping[str, Any] | None = None, warnings: list[str] | None = None,
                   who: str = "") -> Limits:
    """The limits of a follower: ``overrides`` (its mpc table's limits) where they are finite numbers, MpcConfig's
    defaults elsewhere. A value that is not one (text, NaN in a hand-edited scenario) is named in ``warnings``: a NaN
    limit would pass every check and make summary.json invalid JSON."""
    from vehicles.control.mpc import MpcConfig

    base = MpcConfig().limits
    o = overrides or {}

    def pick(name: str) -> float:
        default = float(getattr(base, name))
        value = finite_number(o.get(name, default))
        if value is None:
            if warnings is not None:
                warnings.append(f"{who}: mpc.{name} = {o[name]!r} is not a finite number; the default {default:g} "
                                f"is used")
            return default
        return value
    return Limits(pick("min_turn_radius"), pick("max_pitch_deg"), pick("sensor_cone_deg"), pick("min_separation"))


def _of_type(value: Any, kind: type | tuple[type, ...], what: str, expected: str, warnings: list[str]) -> Any:
    """``value`` if it is absent or a ``kind``, else None with a warning: a wrong-typed table of a scenario this
    build cannot load (``mpc = "abc"``) means the defaults, not a crash."""
    if value is None or isinstance(value, kind):
        return value
    warnings.append(f"the scenario's {what} is a {type(value).__name__}, not {expected}: ignored (defaults used)")
    return None


def _limits_table(mpc: Mapping[str, Any] | None) -> Mapping[str, Any] | None:
    """An mpc table's limits: its ``limits`` table, or the table itself in a scenario whose limits are not nested."""
    if mpc is None:
        return None
    limits = mpc.get("limits")
    return limits if isinstance(limits, Mapping) else mpc


def _model(name: Any, params: Any = None) -> Any:
    from vehicles.models import get_model

    return get_model(str(name or "remus100"), **dict(params or {}))


def _nominal_models(raw: dict[str, Any], warnings: list[str]) -> dict[str, Any]:
    """The scenario with each vehicle that names an identified file (model_params = "FILE.toml", not in the log)
    on its nominal model, with a warning: the same thrusters, so the same actuator bounds for the checks."""
    vehicles = raw.get("vehicles")
    if not isinstance(vehicles, list) or not any(isinstance(v, Mapping) and isinstance(v.get("model_params"), str)
                                                 for v in vehicles):
        return raw
    out = []
    for v in vehicles:
        if isinstance(v, Mapping) and isinstance(v.get("model_params"), str):
            warnings.append(f"{v.get('id')}: its controller's model came from {v['model_params']!r}, which the log "
                            f"does not hold; its checks use the nominal model (the same thrusters and bounds)")
            v = {k: value for k, value in v.items() if k != "model_params"}
        out.append(v)
    return {**raw, "vehicles": out}


def scenario_context(log: RunLog) -> Context:
    """Leader, followers, models, limits and the leader's program, from the scenario attachment when there is one.

    A scenario that ``vehicles.scenario.load_scenario`` refuses (e.g. a table newer than this build knows) is read
    as plain TOML for the same few fields, with a warning.
    """
    from vehicles.scenario import ScenarioError, load_scenario

    warnings: list[str] = []
    raw: dict[str, Any] = {}
    if log.scenario_text is None:
        warnings.append("no scenario.toml attachment: REMUS 100 bounds and MpcConfig default limits assumed")
    else:
        try:
            raw = tomllib.loads(log.scenario_text)
        except tomllib.TOMLDecodeError as exc:
            warnings.append(f"the scenario attachment is not valid TOML ({exc}); defaults assumed")
    scenario = None
    if raw:
        raw = _nominal_models(raw, warnings)
        try:
            scenario = load_scenario(raw, f"{log.path.name}:scenario.toml")
        except (ScenarioError, ValueError, TypeError) as exc:
            warnings.append(f"the scenario attachment does not load in this build ({exc}); read as plain TOML")
    if scenario is not None:
        program = scenario.leader.program
        return Context(scenario.leader.id, sorted(v.id for v in scenario.followers),
                       {v.id: v.model for v in scenario.vehicles},
                       {v.id: default_limits(msgspec.structs.asdict(v.mpc.limits) if v.mpc else None, warnings, v.id)
                        for v in scenario.followers},
                       list(program.starts) if program else [], [list(u) for u in program.inputs] if program else [],
                       [s.name for s in scenario.leader.model.inputs], scenario.schedule, raw, warnings,
                       scenario.ts, scenario.leader.mission)
    return _raw_context(log, raw, warnings)


def _raw_context(log: RunLog, raw: Mapping[str, Any], warnings: list[str]) -> Context:
    vehicles = [v for v in _of_type(raw.get("vehicles"), list, "vehicles", "an array of tables", warnings) or []
                if isinstance(v, Mapping) and isinstance(v.get("id"), str)]
    by_id = {v["id"]: v for v in vehicles}
    schedule = None
    if isinstance(raw.get("formation"), Mapping):
        try:
            schedule = FormationSchedule.from_dict(raw["formation"])
        except ScheduleError:
            schedule = None
    leaders = [v["id"] for v in vehicles if v.get("role") in ("leader", "target")]
    followers = sorted(v["id"] for v in vehicles if v.get("role") == "follower")
    logged_schedule = schedules_in_force(log.formations)[0][1] if log.formations else schedule
    if logged_schedule is not None:
        followers = logged_schedule.followers
    if len(leaders) != 1:
        leaders = [vid for vid in log.states if vid not in followers]
    if len(leaders) != 1:
        raise ReportError(f"{log.path}: cannot tell the leader: vehicles {sorted(log.states)}, followers "
                          f"{followers}")
    models = {}
    for vid in log.states:
        spec = by_id.get(vid, {})
        try:
            models[vid] = _model(spec.get("model"), spec.get("model_params"))
        except (TypeError, ValueError) as exc:
            warnings.append(f"{vid}: model unknown to this build ({exc}); no actuator checks")
    limits = {vid: default_limits(_limits_table(_of_type(by_id.get(vid, {}).get("mpc"), Mapping, f"{vid}.mpc",
                                                         "a table", warnings)), warnings, vid) for vid in followers}
    program = _of_type(by_id.get(leaders[0], {}).get("program"), list, f"{leaders[0]}.program",
                       "an array of tables", warnings) or []
    starts = [t for t in (finite_number(seg.get("t")) for seg in program if isinstance(seg, Mapping)) if t is not None]
    ts = finite_number(raw.get("ts"))
    return Context(leaders[0], list(followers), models, limits, starts, [], [], schedule, raw, warnings,
                   ts if ts is not None and ts > 0 else 1.0)
