"""``fleet seeds``: one scenario flown in process over many seeds, measured on the true states.

A realistic scenario's figures depend on its noise: one seed proves little. For each seed every vehicle's
navigation seed, and an acoustic link's, is moved on (``seed + 1009 * n``: independent streams per run and per
vehicle), the fleet is flown
in process (fleet/simulation.py: the nodes and messages of the distributed runtime), and per follower and part
(between the leader's program changes and the formation's phase starts) it measures, on the truth:

* ``steady``: the mean |error| per axis over the last quarter of the part (the paper's steady state);
* ``rms``: the RMS error per axis over the part's last half;
* ``nav``: the RMS of the navigation error (estimate less truth, horizontal) over the part, when it navigates;
* the seconds out of mode ``nominal`` (vehicles/monitor.py), and (``--json``) the follower's mode transitions;
* ``settled_s``: the time from which the error stays within ``SETTLED_M`` on every axis to the part's end (None:
  not by its end);
* the closest any two vehicles came, over the whole run;
* per follower, whether it ended more than ``LOST_M`` from its slot, and if so how long after it last passed that
  distance its monitor first said so (a loss it did not flag within ``FLAG_WITHIN_S`` is a silent loss).

The table gives, per follower and part, the worst of each over the seeds; ``--json`` every figure of every seed.
``--exact-navigation`` leaves the scenario's navigation tables out (every controller reads its vehicle's true
state): what the rest of a realistic world (plants off their models, the water) costs without the navigation's.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from typing import Any

import msgspec
import numpy as np

from fleet import resources
from fleet.simulation import Simulation, SimulationError
from vehicles.metrics import formation_errors, steady_state_error, steady_window
from vehicles.process import prepare
from vehicles.scenario import Scenario, ScenarioError, load_scenario_file

LOST_M = 5.0  # m from the slot at the end: the follower lost its formation
SETTLED_M = 0.5  # m, every axis: within this to the part's end, the follower has settled
FLAG_WITHIN_S = 10.0  # s after passing LOST_M: the latest its monitor may say so
RUN_KEYS = ("lost", "closest_m", "transitions")  # of a run's figures, those that are not a follower's parts
SEED_STRIDE = 1009  # between the seeds of two runs (prime: no run shares a stream with another vehicle's)


def reseeded(scenario: Scenario, run: int) -> Scenario:
    """The scenario with every navigating vehicle's seed, and an acoustic link's, moved on for run ``run`` (0: as
    written)."""
    vehicles = []
    for spec in scenario.vehicles:
        nav = spec.navigation
        if nav is not None:
            spec = dataclasses.replace(spec, navigation=msgspec.structs.replace(nav, seed=nav.seed + SEED_STRIDE * run))
        vehicles.append(spec)
    link = msgspec.structs.replace(scenario.link, seed=scenario.link.seed + SEED_STRIDE * run)
    return dataclasses.replace(scenario, vehicles=tuple(vehicles), link=link)


def exact_navigation(scenario: Scenario) -> Scenario:
    """The scenario with every vehicle reading its true state (no navigation table), all else as written."""
    vehicles = tuple(dataclasses.replace(spec, navigation=None) for spec in scenario.vehicles)
    return dataclasses.replace(scenario, vehicles=vehicles)


def parts(scenario: Scenario) -> list[tuple[float, float]]:
    """[start, end) of each part: between the leader's program changes and the formation's phase starts."""
    starts = {0.0}
    if scenario.leader.program is not None:
        starts.update(float(s) for s in scenario.leader.program.starts)
    starts.update(p.start for p in scenario.schedule.phases)
    edges = sorted(s for s in starts if 0.0 <= s < scenario.duration) + [scenario.duration]
    return list(zip(edges[:-1], edges[1:]))


def settled_at(times: np.ndarray, errors: np.ndarray, start: float, end: float) -> float | None:
    """The first time in [start, end) from which |error| <= SETTLED_M on every axis up to the part's end."""
    span = (times >= start) & (times < end)
    t, outside = times[span], np.any(~(np.abs(errors[span]) <= SETTLED_M), axis=1)
    if not len(t) or outside[-1]:
        return None
    late = np.flatnonzero(outside)
    return float(t[late[-1] + 1]) if late.size else float(t[0])


def lost_and_flagged(times: np.ndarray, errors: np.ndarray, health: list[str]) -> dict[str, Any]:
    """Whether the follower ended more than LOST_M from its slot and, if so, the seconds from its last passing of
    LOST_M to the first tick its monitor was not nominal (None: never after it)."""
    distance = np.linalg.norm(errors, axis=1)
    if distance[-1] <= LOST_M:
        return {"lost": False}
    inside = np.flatnonzero(distance <= LOST_M)
    passed = float(times[inside[-1] + 1]) if inside.size else float(times[0])
    flagged = [float(t) for t, mode in zip(times, health) if t >= passed and mode != "nominal"]
    return {"lost": True, "passed_s": passed, "flagged_after_s": flagged[0] - passed if flagged else None}


def measure(scenario: Scenario) -> dict[str, Any]:
    """One run in process: per follower, per part, its figures, and whether it was lost (module docstring)."""
    sim = Simulation(scenario)
    log = sim.run()
    times = log.times
    leader = log.states(scenario.leader.id)[:, 0:6]
    out: dict[str, list[dict[str, Any]]] = {}
    for spec in scenario.followers:
        vlog = log.vehicles[spec.id]
        truth = log.states(spec.id)[:, 0:6]
        errors = formation_errors(times, leader, truth, scenario.schedule, spec.id)
        rows = []
        for start, end in parts(scenario):
            late = steady_window(times, start, end, 0.5)
            row = {"part": [start, end],
                   "steady": steady_state_error(times, errors, start, end).tolist(),
                   "rms": np.sqrt(np.mean(errors[late] ** 2, axis=0)).tolist(),
                   "settled_s": settled_at(times, errors, start, end)}
            if vlog.nav:
                estimate = np.array(vlog.nav)  # estimates at t_0 .. t_N-1; the truth at the same ticks
                span = (times[:-1] >= start) & (times[:-1] < end)
                horizontal = estimate[span, 0:2] - truth[:-1][span, 0:2]
                row["nav"] = float(np.sqrt(np.mean(np.sum(horizontal ** 2, axis=1))))
            if vlog.health:
                health = np.array(vlog.health)
                span = (times[:-1] >= start) & (times[:-1] < end)
                row["not_nominal_s"] = float(np.sum(health[span] != "nominal") * scenario.ts)
            rows.append(row)
        out[spec.id] = rows
        if vlog.health:
            out.setdefault("lost", {})[spec.id] = lost_and_flagged(times, errors, vlog.health)
            out.setdefault("transitions", {})[spec.id] = sim.supervisor.vehicle_summary(spec.id, False)["transitions"]
    positions = [log.states(v.id)[:, 0:3] for v in scenario.vehicles]
    out["closest_m"] = min((float(np.min(np.linalg.norm(a - b, axis=1)))
                            for i, a in enumerate(positions) for b in positions[i + 1:]), default=math.inf)
    return out


def table(scenario: Scenario, runs: list[dict[str, list[dict[str, Any]]]]) -> str:
    """The worst over the runs of each figure, per follower and part, as Markdown."""
    lines = [f"{scenario.name}: {len(runs)} seeds, worst over them (true states; m)", "",
             "| follower | part (s) | steady x, y, z | RMS last half x, y, z | nav RMS | not nominal (s) "
             "| settled by (s) |",
             "|---|---|---|---|---|---|---|"]
    for vid in (v for v in runs[0] if v not in RUN_KEYS):
        for i, row in enumerate(runs[0][vid]):
            worst = {key: np.max([run[vid][i][key] for run in runs], axis=0) for key in ("steady", "rms")}
            nav = max((run[vid][i].get("nav", math.nan) for run in runs), default=math.nan)
            idle = max(run[vid][i].get("not_nominal_s", 0.0) for run in runs)
            start, end = row["part"]
            settled = [run[vid][i]["settled_s"] for run in runs]
            latest = "never" if any(v is None for v in settled) else f"{max(settled):g}"
            lines.append(f"| {vid} | {start:g}-{end:g} | {_three(worst['steady'])} | {_three(worst['rms'])} | "
                         f"{'-' if math.isnan(nav) else f'{nav:.3f}'} | {idle:g} | {latest} |")
    losses = [(n, vid, entry) for n, run in enumerate(runs) for vid, entry in run.get("lost", {}).items()
              if entry["lost"]]
    silent = [(n, vid) for n, vid, entry in losses
              if entry["flagged_after_s"] is None or entry["flagged_after_s"] > FLAG_WITHIN_S]
    changes: dict[str, set[float]] = {}
    for run in runs:
        for entries in run.get("transitions", {}).values():
            for c in entries:
                changes.setdefault(f"{c['from']} -> {c['to']}", set()).add(c["t"])
    settled = [row["settled_s"] for run in runs for vid in run if vid not in RUN_KEYS for row in run[vid]]
    unsettled = sum(1 for s in settled if s is None)
    lines += ["", f"closest two vehicles came (worst seed): {min(run['closest_m'] for run in runs):.2f} m",
              "", f"parts not settled within {SETTLED_M:g} m by their end: {unsettled} of {len(settled)}",
              *([""] + [f"mode changes {what}: at {', '.join(f'{t:g}' for t in sorted(ts)[:12])} s"
                        + (" ..." if len(ts) > 12 else "") for what, ts in sorted(changes.items())]
                if changes else [])]
    lines += ["", f"followers ending more than {LOST_M:g} m from their slots: {len(losses)}; of them not flagged "
                  f"within {FLAG_WITHIN_S:g} s of passing it (silent losses): {len(silent)}"
              + (" (" + ", ".join(f"seed {n} {vid}" for n, vid in silent) + ")" if silent else "")]
    return "\n".join(lines)


def _three(values: np.ndarray) -> str:
    return ", ".join(f"{v:.3f}" for v in values)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fleet seeds", description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help="a scenario file, or the name of a shipped one")
    parser.add_argument("--seeds", type=int, default=20, help="how many runs (default 20)")
    parser.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--json", metavar="FILE", help="also write every figure of every seed here")
    parser.add_argument("--exact-navigation", action="store_true",
                        help="every controller reads its vehicle's true state (the navigation tables left out)")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds: at least 1")
    prepare()
    try:
        scenario, _ = load_scenario_file(resources.scenario(args.scenario))
    except (ScenarioError, LookupError) as exc:  # a broken scenario, or none of that name
        print(f"fleet seeds: {exc}", file=sys.stderr)
        return 2
    if args.duration is not None:
        scenario = dataclasses.replace(scenario, duration=args.duration)
    if args.exact_navigation:
        scenario = exact_navigation(scenario)
    runs = []
    for run in range(args.seeds):
        try:
            runs.append(measure(reseeded(scenario, run)))
        except SimulationError as exc:
            print(f"fleet seeds: seed {run}: {exc}", file=sys.stderr)
            return 1
        print(f"seed {run + 1}/{args.seeds} done", file=sys.stderr, flush=True)
    print(table(scenario, runs))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"scenario": scenario.name, "runs": runs}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
