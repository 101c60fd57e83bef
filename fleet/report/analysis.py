"""The analysis of a run read from its log: per follower its errors against the commanded slots, then the
summary ``fleet report`` writes (tracking per part, constraints, separation, solve times, pool tracking), with
every metric computed by ``vehicles.metrics``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from fleet import keys
from fleet.report.link import LinkFigures, link_section
from fleet.report.log import ReportError, RunLog, Track, eta_at
from fleet.report.navigation import (HealthData, NavData, health_data, health_part, nav_data, nav_part,
                                     slot_horizontal_rms)
from fleet.report.scenario import Context, default_limits, scenario_context
from fleet.report.mission import DEFAULT_SWATH_M, SurveyData, mission_figures
from fleet.report.timeline import (PART_MODES, Interval, Schedules, formation_phases, part_label, phase_begins_at,
                                   schedules_in_force, split_parts)
from vehicles.agent import PLAN_HORIZON
from vehicles.metrics import (STEADY_FRACTION, TOLERANCE_M, actuator_checks, finite_number, finite_or_none,
                              formation_errors, percentiles, pool_metrics, separation, state_checks,
                              tracking_metrics, wrap_angle)

REPORT_VERSION = 1


def timing_stats(values: Iterable[float]) -> dict[str, Any]:
    """``vehicles.metrics.percentiles`` of some timings, count first; every value None when there are none."""
    stats = percentiles(list(values))
    if stats is None:
        return {"n": 0, "p50": None, "p99": None, "max": None, "mean": None}
    return {"n": stats["n"], **stats}


def _numbers(values: Iterable[Any], name: str, skipped: dict[str, int]) -> list[float]:
    """The values that are finite numbers; the others (null, text, NaN: not what this runtime writes) are left out
    and counted in ``skipped[name]``."""
    out = []
    for value in values:
        number = finite_number(value)
        if number is None:
            skipped[name] = skipped.get(name, 0) + 1
        else:
            out.append(number)
    return out


def solve_times(statuses: Mapping[str, list[dict[str, Any]]], followers: list[str],
                warnings: list[str] | None = None, topic: Callable[[str], str] = str) -> dict[str, Any]:
    """solve_ms (whole controller step) and qp_ms percentiles per follower and pooled, with the first step apart
    (it includes start-up work such as JIT compilation), status and mode counts, the largest slack per name.

    A value that is not a finite number is skipped and counted: one warning per follower names its status topic
    (``topic(vid)``) and the fields, rather than a TypeError that says neither."""
    out: dict[str, Any] = {}
    pooled: dict[str, list[float]] = {"solve_ms": [], "qp_ms": []}
    for vid in followers:
        msgs = statuses.get(vid, [])
        entry: dict[str, Any] = {}
        skipped: dict[str, int] = {}
        for name in ("solve_ms", "qp_ms"):
            values = np.array(_numbers((m.get(name, 0.0) for m in msgs), name, skipped))
            entry[name] = timing_stats(values)
            entry[name]["first"] = finite_or_none(values[0]) if len(values) else None
            entry[name]["max_after_first"] = finite_or_none(values[1:].max()) if len(values) > 1 else None
            pooled[name] += values.tolist()
        entry["status"] = _counts(m.get("status") for m in msgs)
        entry["mode"] = _counts(m.get("mode") for m in msgs)
        slack: dict[str, float] = {}
        for m in msgs:
            slacks = m.get("slack") or {}
            if not isinstance(slacks, Mapping):
                skipped["slack"] = skipped.get("slack", 0) + 1
                continue
            for name, value in slacks.items():
                for number in _numbers([value], f"slack.{name}", skipped):
                    slack[name] = max(slack.get(name, -math.inf), number)
        entry["slack_max"] = slack
        misses = _numbers((m["deadline_misses"] for m in msgs if "deadline_misses" in m), "deadline_misses", skipped)
        entry["deadline_misses"] = int(max(misses)) if misses else None
        if skipped and warnings is not None:
            warnings.append(f"{topic(vid)}: values that are not finite numbers skipped: "
                            + ", ".join(f"{name} in {n} message(s)" for name, n in skipped.items()))
        out[vid] = entry
    out["overall"] = {name: timing_stats(values) for name, values in pooled.items()}
    return out


def _counts(values: Iterable[Any]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[str(v)] = out.get(str(v), 0) + 1
    return dict(sorted(out.items()))


def is_pool(ctx: Context) -> bool:
    """A ``[pool]`` table in the scenario, or a single follower whose leader is a target (role, model or id)."""
    if isinstance(ctx.raw.get("pool"), Mapping):
        return True
    vehicles = ctx.raw.get("vehicles") if isinstance(ctx.raw.get("vehicles"), list) else []
    leader = next((v for v in vehicles if isinstance(v, Mapping) and v.get("id") == ctx.leader), {})
    target = "target" in (str(leader.get("role", "")), str(leader.get("model", ""))) or "target" in ctx.leader.lower()
    return target and len(ctx.followers) == 1


@dataclass
class FollowerData:
    """One follower's states with the leader's at the same times, its commanded slots and its errors."""

    t: np.ndarray
    eta: np.ndarray
    nu: np.ndarray
    leader_eta: np.ndarray
    slots: np.ndarray  # commanded slot positions (NED)
    errors: np.ndarray  # (n, 3) Err_x, Err_y, Err_z


@dataclass
class Analysis:
    """What the figures need besides the summary: the aligned arrays."""

    log: RunLog
    ctx: Context
    phases: list[Interval]
    parts: list[Interval]
    followers: dict[str, FollowerData]
    tolerance: float = TOLERANCE_M
    pool: dict[str, np.ndarray] | None = None
    navigation: dict[str, NavData] = field(default_factory=dict)  # the followers with a nav topic
    health: dict[str, HealthData] = field(default_factory=dict)  # the followers with a health topic
    survey: SurveyData | None = None  # a mission's survey lines and their coverage, when the leader flew any
    link: LinkFigures | None = None  # an acoustic link's leader information ages, when the log has link messages


def follower_data(log: RunLog, ctx: Context, schedules: Schedules, vid: str) -> FollowerData:
    """A follower's states with the leader's at the same times, its commanded slots and errors (the schedule in
    force at each time: the last formation logged at or before it, the first one before any)."""
    track, leader = log.states[vid], log.states[ctx.leader]
    leader_eta = eta_at(leader, track.t)
    keep = np.all(np.isfinite(leader_eta), axis=1)
    t, eta, nu, leader_eta = track.t[keep], track.eta[keep], track.nu[keep], leader_eta[keep]
    slots, errors = np.empty((len(t), 3)), np.empty((len(t), 3))
    starts = np.array([s[0] for s in schedules])
    which = np.maximum(np.searchsorted(starts, t, side="right") - 1, 0)
    for i, (_, schedule, _) in enumerate(schedules):
        m = which == i
        if np.any(m):
            slots[m] = schedule.desired_positions(vid, t[m], leader_eta[m])
            errors[m] = formation_errors(t[m], leader_eta[m], eta[m], schedule, vid)
    return FollowerData(t, eta, nu, leader_eta, slots, errors)


def _sample_warnings(log: RunLog, ctx: Context, data: Mapping[str, FollowerData]) -> list[str]:
    """What makes a follower's figures say less than they seem to: null/NaN states (this runtime refuses to send
    them, so a hand-edited log or another program's; they are outside the settling band and skipped by maxima,
    means and constraint checks) and fewer than two samples (no part, or a part of one sample)."""
    out = []
    for vid in [ctx.leader, *data]:
        track = log.states[vid]
        bad = int(np.sum(~(np.all(np.isfinite(track.eta), axis=1) & np.all(np.isfinite(track.nu), axis=1))))
        if bad:
            effect = ("the followers' samples where its position is unknown are left out" if vid == ctx.leader else
                      "they count as outside the settling band and are skipped by means, maxima and constraint "
                      "checks")
            out.append(f"{vid}: {bad} of {len(track.t)} logged states hold non-finite values (null/NaN); {effect}")
    for vid, d in data.items():
        if len(d.t) < 2:
            out.append(f"{vid}: {len(d.t)} state sample(s) at times the leader's state is known: too few for "
                       f"tracking metrics (at least 2 needed)")
    return out


def _separation(log: RunLog, threshold: float) -> dict[str, Any]:
    """``vehicles.metrics.separation`` on the union of all logged state times, each vehicle's position
    interpolated where it has no sample of its own."""
    grid = np.unique(np.concatenate([tr.t for tr in log.states.values()]))
    return separation(grid, {vid: eta_at(tr, grid)[:, 0:3] for vid, tr in sorted(log.states.items())}, threshold)


def _topic(fleet: str | None, vid: str, kind: str = "status") -> str:
    """The topic of ``vid``'s ``kind`` messages, for warnings (a fleet id this build would refuse still gets a
    name)."""
    try:
        return keys.vehicle_key(str(fleet), vid, kind)
    except ValueError:
        return f"the {kind} of {vid}"


def _fleet_topic(fleet: str | None, kind: str) -> str:
    """The topic of the fleet's ``kind`` messages (``link``), for warnings."""
    try:
        return getattr(keys, kind)(str(fleet))
    except ValueError:
        return f"the {kind} messages"


def _navigation(analysis: Analysis, summary: dict[str, Any]) -> None:
    """Per follower with a nav topic, its navigation error per part beside its true slot error; per follower with
    a health topic, its seconds per mode per part (docs/report.md, "Navigation and health")."""
    log, ctx = analysis.log, analysis.ctx
    for vid in analysis.followers:
        if vid in log.navs:
            analysis.navigation[vid] = nav_data(log.navs[vid], log.states[vid], _topic(log.fleet, vid, "nav"),
                                                ctx.warnings)
        if vid in log.healths:
            analysis.health[vid] = health_data(log.healths[vid], _topic(log.fleet, vid, "health"), ctx.warnings)
    summary["navigation"] = {
        vid: [{"part": p.index, "start_s": p.start, "end_s": p.end,
               "slot_horizontal_rms_m": slot_horizontal_rms(analysis.followers[vid].t, analysis.followers[vid].errors,
                                                            p.start, p.end, p.closed),
               **nav_part(nav, p.start, p.end, p.closed)} for p in analysis.parts]
        for vid, nav in analysis.navigation.items()}
    summary["health"] = {vid: [{"part": p.index, "start_s": p.start, "end_s": p.end,
                                **health_part(h, p.start, p.end, p.closed, ctx.ts)} for p in analysis.parts]
                         for vid, h in analysis.health.items()}


def analyse(log: RunLog, parts: str = "program", tolerance: float = TOLERANCE_M,
            swath: float = DEFAULT_SWATH_M) -> tuple[Analysis, dict[str, Any]]:
    """The summary dict and the arrays behind it. ``parts``: "program" splits each formation phase where the
    leader's program (from the scenario attachment) changes; "phases" keeps whole phases. ``tolerance``: the
    settling band (m, every axis). ``swath``: a side-scan sonar's swath (m) for a survey's coverage."""
    if parts not in PART_MODES:
        raise ReportError(f"parts must be one of {list(PART_MODES)}, not {parts!r}")
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ReportError(f"the settling tolerance must be a number of metres > 0, not {tolerance!r}")
    if not (math.isfinite(swath) and swath > 0):
        raise ReportError(f"the sonar swath must be a width in metres > 0, not {swath!r}")
    ctx = scenario_context(log)
    schedules = schedules_in_force(log.formations)
    if not schedules:
        if ctx.schedule is None:
            raise ReportError(f"{log.path}: no formation message in the log and no formation in the scenario")
        schedules = [(0.0, ctx.schedule, 0)]
        ctx.warnings.append("no formation message logged: the scenario's schedule is assumed")
    if ctx.leader not in log.states:
        raise ReportError(f"{log.path}: no states of the leader {ctx.leader!r} in the log")
    missing = [vid for vid in schedules[0][1].followers if vid not in log.states]
    if missing:
        ctx.warnings.append(f"followers without logged states: {missing}")
    followers = [vid for vid in schedules[0][1].followers if vid in log.states]
    data = {vid: follower_data(log, ctx, schedules, vid) for vid in followers}
    leader = log.states[ctx.leader]
    t0 = min(float(tr.t[0]) for tr in log.states.values())
    t_end = max(float(tr.t[-1]) for tr in log.states.values())
    ctx.warnings += _sample_warnings(log, ctx, data)
    ctx.warnings += [f"{vid}: {n} states from stale telemetry (a bridge's fault) left out of tracking"
                     for vid, n in sorted(log.stale_states.items())]
    ctx.warnings += [f"{vid}: its EKF origin changed {n} time{'s' if n > 1 else ''} (a bridge's fault, ekf_origin: a "
                     f"new origin or a reboot); its positions are in the fleet's frame where the new origin placed "
                     f"them, and stale otherwise" for vid, n in sorted(log.origin_changes.items())]
    phases = formation_phases(schedules, t0, t_end)
    part_list = _parts(phases, schedules, ctx, leader, t0, t_end, ctx.program_starts if parts == "program" else [])
    summary: dict[str, Any] = {
        "report_version": REPORT_VERSION,
        "source": {"mcap": str(log.path), "fleet": log.fleet, "scenario": log.metadata.get("run", {}).get("scenario"),
                   "truncated": log.truncated, "scenario_attached": log.scenario_text is not None,
                   "run": log.metadata.get("run", {}), "outcome": log.metadata.get("summary", {}).get("outcome")},
        "settings": {"tolerance_m": tolerance, "steady_fraction": STEADY_FRACTION, "parts": parts,
                     "program_changes_s": list(ctx.program_starts)},
        "vehicles": {"leader": ctx.leader, "followers": followers, "all": sorted(log.states),
                     "stale_states": dict(sorted(log.stale_states.items())),
                     "origin_changes": dict(sorted(log.origin_changes.items()))},
        "time_s": [t0, t_end],
        "phases": [{"index": p.index, "seq": p.seq, "phase": p.phase, "start_s": p.start, "end_s": p.end,
                    "offsets": {k: list(v) for k, v in p.schedule.phases[p.phase].offsets.items()}} for p in phases],
        "parts": [_part_entry(p, ctx) for p in part_list],
        "tracking": {vid: [{"part": p.index, "start_s": p.start, "end_s": p.end, "label": p.label,
                            **tracking_metrics(d.t, d.errors, p.start, p.end, tolerance, closed=p.closed)}
                           for p in part_list]
                     for vid, d in data.items()},
    }
    summary["constraints"] = _constraints(log, ctx, data)
    summary["limits"] = {vid: vars(ctx.limits.get(vid, default_limits())) for vid in followers}
    threshold = min((ctx.limits.get(v, default_limits()).min_separation_m for v in followers),
                    default=default_limits().min_separation_m)
    summary["separation"] = _separation(log, threshold)
    summary["solve"] = solve_times(log.statuses, followers, ctx.warnings, lambda vid: _topic(log.fleet, vid))
    analysis = Analysis(log, ctx, phases, part_list, data, tolerance)
    _navigation(analysis, summary)
    analysis.link, summary["link"] = link_section(
        log.links, log.packets, {vid: log.states[vid].t for vid in followers}, ctx.leader, analysis.health, ctx.raw,
        ctx.ts, _fleet_topic(log.fleet, "link"), ctx.warnings)
    analysis.survey, summary["mission"] = mission_figures(log.states, ctx.leader, data, ctx.mission, swath,
                                                          PLAN_HORIZON * ctx.ts)
    summary["pool"] = None
    if is_pool(ctx):
        if len(followers) == 1:
            summary["pool"] = _pool(analysis)
        else:
            ctx.warnings.append(f"a pool scenario with {len(followers)} followers: no pool metrics (one expected)")
    summary["warnings"] = ctx.warnings
    return analysis, summary


def _parts(phases: list[Interval], schedules: Schedules, ctx: Context, leader: Track, t0: float, t_end: float,
           cuts: list[float]) -> list[Interval]:
    """The phases split at ``cuts``, labelled; the part holding the run's final sample is closed, unless a phase
    begins at that sample (then it is left out, with a warning)."""
    begins_at_end = phase_begins_at(schedules, t0, t_end)
    if begins_at_end:
        ctx.warnings.append(f"a formation phase begins at the run's last sample ({t_end:g} s): that sample, the "
                            f"only one of its phase, is left out of every part")
    out = []
    for p in split_parts(phases, cuts):
        closed = p.end >= t_end and not begins_at_end
        out.append(replace(p, label=part_label(leader, p.start, p.end, closed), closed=closed))
    return out


def _constraints(log: RunLog, ctx: Context, data: Mapping[str, FollowerData]) -> dict[str, Any]:
    """Per vehicle: actuator checks from its commands (when its model is known), state checks for followers."""
    out: dict[str, Any] = {}
    for vid in sorted(log.states):
        entry: dict[str, Any] = {}
        if vid in log.cmds and vid in ctx.models:
            entry["actuators"] = actuator_checks(*log.cmds[vid], ctx.models[vid])
        if vid in data:
            d = data[vid]
            entry.update(state_checks(d.t, d.eta, d.nu, d.leader_eta, d.slots, ctx.limits.get(vid, default_limits())))
        out[vid] = entry
    return out


def _part_entry(p: Interval, ctx: Context) -> dict[str, Any]:
    entry: dict[str, Any] = {"index": p.index, "phase": p.phase_index, "start_s": p.start, "end_s": p.end,
                             "label": p.label}
    if ctx.program_inputs:
        k = max([i for i, s in enumerate(ctx.program_starts) if s <= p.start] or [0])
        entry["leader_program"] = dict(zip(ctx.input_names, ctx.program_inputs[k]))
    return entry


def _pool(analysis: Analysis) -> dict[str, Any]:
    vid, d = next(iter(analysis.followers.items()))
    heading = np.degrees(wrap_angle(d.eta[:, 5] - d.leader_eta[:, 5]))
    pool = analysis.ctx.raw.get("pool") if isinstance(analysis.ctx.raw.get("pool"), Mapping) else {}
    metrics = pool_metrics(d.t, d.errors[:, 2], heading, pool)
    analysis.pool = {"t": d.t, "depth": d.errors[:, 2], "heading_deg": heading,
                     "acquired_s": {"depth": metrics["depth"]["acquired_s"],
                                    "heading_deg": metrics["heading"]["acquired_s"]}}
    return {"follower": vid, "target": analysis.ctx.leader,
            "definition": "depth error = Err_z (depth minus commanded depth); heading error = own yaw minus the "
                          "target's",
            **metrics}
