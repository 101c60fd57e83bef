"""``fleet identify RUN_DIR --vehicle ID --out PARAMS.toml``: a BlueROV2's model fitted to its logged run.

The log is read by the report's reader (fleet/report/log.py): the vehicle's states (states from stale telemetry
are already left out) and its commands; the scenario attachment gives the control period and the nominal model
the fit starts from. The fit is vehicles/identification.py's. Outputs: the identified file (TOML, the four axes
and the buoyancy a scenario's ``model_params = "PARAMS.toml"`` takes, and the fit's figures for people), a figure
``PARAMS.png`` of measured against predicted velocities, and a table on stdout. docs/identification.md.

What is fitted (``--source``): ``state``, the log's states: a bridged vehicle's are its own navigation (what its
autopilot estimates), a simulated vehicle's the plant's truth; or ``nav``, a simulated follower's logged
navigation estimate (its sensors' noise).

Against which commands: a simulated vehicle's as the controller sent them. A bridged vehicle is given its command
as MANUAL_CONTROL sticks, whole numbers that round the force demand (a throttle step is 0.16 to 0.21 N of heave on a
BlueROV2), and neutral while the bridge holds it; its logged state carries the thrusts those sticks ask for over
the period that ends there (bridge/mavlink.py), and the fit takes each period's command from them. A light
vehicle's small heave forces are of the size of that rounding: fitted on the commands as sent, its heave damping
came out 10 % low with a dead zone of 0.05 N; on the commands as given, within 1.2 % and no dead zone
(docs/identification.md).
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from pathlib import Path

import numpy as np

from fleet.report.log import ReportError, RunLog, Track, read_run
from vehicles.identification import AXES, UNITS, Fit, IdentificationError, Series, fit
from vehicles.models.bluerov2 import BlueROV2Params

WEAK_R2 = 0.5  # an axis whose free-run R-squared is below this gets a warning


def series_of(log: RunLog, vehicle: str, source: str = "state", given: BlueROV2Params | None = None) -> Series:
    """The vehicle's states (or navigation estimates) and the command applied from each, NaN where none was
    logged at that time (the fit leaves such periods out). ``given``: a bridged vehicle's parameters, whose
    thruster geometry turns the thrusts each state carries into the command the vehicle was given
    (:func:`given_commands`) instead of the one sent."""
    require_logged(log, vehicle)
    if source == "nav":
        navs = [m for m in log.navs.get(vehicle, []) if isinstance(m, dict)]
        if not navs:
            raise ReportError(f"{log.path}: no navigation estimates of {vehicle!r} (a simulated follower with a "
                              f"[vehicles.navigation] table logs them)")
        t = np.array([float(m["t"]) for m in navs])
        eta = np.array([m["eta"] for m in navs], dtype=float)
        nu = np.array([m["nu"] for m in navs], dtype=float)
    else:
        track = log.states[vehicle]
        t, eta, nu = track.t, track.eta, track.nu
    ct, cu = log.cmds[vehicle]
    if cu.ndim != 2 or cu.shape[1] != 4:
        raise ReportError(f"{log.path}: {vehicle}'s commands have {cu.shape[-1]} inputs; a bluerov2 has 4")
    if given is not None and source == "state":
        return Series(t, eta, nu, given_commands(log.states[vehicle], given, _period(t)))
    u = np.full((len(t), 4), np.nan)
    index = np.clip(np.searchsorted(ct, t), 0, max(len(ct) - 1, 0))
    exact = np.abs(ct[index] - t) <= 1e-6 if len(ct) else np.zeros(len(t), dtype=bool)
    u[exact] = cu[index[exact]]
    return Series(t, eta, nu, u)


def require_logged(log: RunLog, vehicle: str) -> None:
    """ReportError unless the log holds the vehicle's states and commands."""
    if vehicle not in log.states:
        raise ReportError(f"{log.path}: no states of vehicle {vehicle!r} (vehicles: {sorted(log.states)})")
    if vehicle not in log.cmds:
        raise ReportError(f"{log.path}: no commands of vehicle {vehicle!r}")


def given_commands(track: Track, params: BlueROV2Params, period: float) -> np.ndarray:
    """Per state, the force demand [X, Y, Z, N] a bridged vehicle was given over the period from it: that of the
    thrusts the next state carries (the sticks sent over the period, rounded; neutral while the bridge held it).
    NaN where the next state is not one period later (a state left out) or the thrusts are not eight."""
    n = len(track.t)
    u = np.full((n, 4), np.nan)
    if track.act.shape != (n, 8):
        return u
    demand = (params.thruster_matrix() @ track.act.T).T[:, [0, 1, 2, 5]]
    follows = np.abs(np.diff(track.t) - period) <= 1e-3 * period
    u[:-1][follows] = demand[1:][follows]
    return u


def _attached(log: RunLog, vehicle: str) -> tuple[dict, dict]:
    """The scenario attachment as plain TOML and the vehicle's table in it (empty where there is none, or the
    attachment is not TOML)."""
    try:
        raw = tomllib.loads(log.scenario_text) if log.scenario_text else {}
    except tomllib.TOMLDecodeError:
        raw = {}
    spec = next((v for v in raw.get("vehicles", []) if isinstance(v, dict) and v.get("id") == vehicle), {})
    return raw, spec


def scenario_facts(log: RunLog, vehicle: str) -> tuple[float | None, BlueROV2Params]:
    """The control period and the vehicle's nominal model parameters, from the scenario attachment (None and the
    defaults where it says nothing); a vehicle whose model is not a bluerov2 is refused."""
    raw, spec = _attached(log, vehicle)
    ts = raw.get("ts", 1.0 if raw else None)
    model = spec.get("model", "bluerov2" if not raw else "remus100")
    if model != "bluerov2":
        raise ReportError(f"{log.path}: {vehicle} is a {model}; fleet identify fits the bluerov2 model")
    params = spec.get("model_params", {})
    nominal = BlueROV2Params().with_overrides(**params) if isinstance(params, dict) else BlueROV2Params()
    return (float(ts) if isinstance(ts, (int, float)) else None), nominal


def bridged(log: RunLog, vehicle: str) -> bool:
    """Whether the scenario attachment flies the vehicle through a bridge (a backend other than ``sim``)."""
    return _attached(log, vehicle)[1].get("backend", "sim") != "sim"


def _period(t: np.ndarray) -> float:
    steps = np.diff(t)
    if not len(steps):
        raise ReportError("fewer than two states: nothing to fit")
    return float(np.median(steps))


def _number(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else "nan"


def identified_toml(result: Fit, run: str, vehicle: str, source: str, ts: float, commands: str = "sent") -> str:
    """The identified file's text: what a scenario's model_params takes, and the fit's figures under [fit]
    (``commands``: ``sent``, as the controller sent them, or ``given``, as a bridge's sticks gave them)."""
    lines = [f"# fleet identify {run} --vehicle {vehicle} --source {source}: the BlueROV2 model's four axes, every",
             "# number per unit of demand (docs/identification.md). A scenario takes it as",
             '#   model_params = "THIS.toml"   (in the vehicle\'s table; the path relative to the scenario)',
             'model = "bluerov2"', f"buoyancy_n = {_number(result.buoyancy_n)}  # N, buoyancy less weight", ""]
    for a in result.axes:
        lines += [f"[{a.name}]", f"inertia = {_number(a.inertia)}", f"linear_damping = {_number(a.linear_damping)}",
                  f"quadratic_damping = {_number(a.quadratic_damping)}",
                  f"dead_zone = {_number(a.dead_zone)}  # for the record: the model has none (the bridge pulses through the ESC band)", ""]
    lines += ["[fit]", f'run = "{run}"', f'vehicle = "{vehicle}"', f'source = "{source}"',
              f'commands = "{commands}"', f"ts = {_number(ts)}",
              f"periods = {result.intervals}", f"buoyancy_n_stderr = {_number(result.buoyancy_stderr)}", ""]
    for a, ratio in zip(result.axes, result.inertia_ratio):
        se = a.stderr
        lines += [f"[fit.{a.name}]", f"rms = {_number(a.rms)}", f"r2 = {_number(a.r2)}",
                  f"r2_one_step = {_number(a.r2_one_step)}",
                  f"stderr = [{', '.join(_number(x) for x in se)}]  # inertia, linear, quadratic, dead zone",
                  f"model_inertia_ratio = {_number(ratio)}", ""]
    return "\n".join(lines)


def table(result: Fit) -> str:
    """The fit as a plain-text table: each parameter with its standard error, the residual RMS and R-squared."""
    rows = [f"{'axis':6} {'inertia':>16} {'linear damping':>18} {'quadratic damping':>20} {'dead zone':>14} "
            f"{'rms':>9} {'R2 free':>8} {'R2 1-step':>9}"]
    for a, unit in zip(result.axes, UNITS):
        se = a.stderr
        rows.append(f"{a.name:6} {a.inertia:8.4g} ±{se[0]:<7.2g} {a.linear_damping:9.4g} ±{se[1]:<8.2g} "
                    f"{a.quadratic_damping:10.4g} ±{se[2]:<9.2g} {a.dead_zone:6.3g} ±{se[3]:<7.2g} "
                    f"{a.rms:9.3g} {a.r2:8.4f} {a.r2_one_step:9.4f}  ({unit})")
    rows.append(f"buoyancy less weight {result.buoyancy_n:.4g} ± {result.buoyancy_stderr:.2g} N; "
                f"{result.intervals} periods; the model's inertia over the fitted (a thrust scale if the inertia "
                f"is the model's): {', '.join(f'{r:.3g}' for r in result.inertia_ratio)}")
    return "\n".join(rows)


def draw(result: Fit, out: Path, title: str) -> None:
    """Measured against predicted velocities, an axis a panel: the free-run simulation from the commands alone
    and each period's one-step prediction."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 9), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    t = result.t + np.diff(result.t, append=result.t[-1])  # each period's end
    for j, (ax, a, unit) in enumerate(zip(axes, result.axes, UNITS)):
        ax.plot(t, result.measured[:, j], color="black", lw=1.0, label="measured")
        ax.plot(t, result.free_run[:, j], color="C0", lw=1.0, label="predicted, free run")
        ax.plot(t, result.one_step[:, j], color="C1", lw=0.8, ls="--", label="predicted, one period")
        ax.set_ylabel(f"{a.name} ({unit})")
        ax.set_title(f"{a.name}: R² {a.r2:.4f} free run, {a.r2_one_step:.4f} one period; residual RMS "
                     f"{a.rms:.3g} {unit}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title)
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=120)


def identify(run: str | Path, vehicle: str, out: str | Path, source: str = "state", figure: bool = True) -> Fit:
    """Fit the vehicle's model to the run's log and write the identified file (and its figure beside it)."""
    log = read_run(run)
    require_logged(log, vehicle)
    ts, nominal = scenario_facts(log, vehicle)
    given = bridged(log, vehicle) and source == "state"
    series = series_of(log, vehicle, source, nominal if given else None)
    ts = ts if ts is not None else _period(series.t)
    try:
        result = fit(series, ts, nominal)
    except IdentificationError as exc:
        raise ReportError(f"{log.path}: {vehicle}: {exc}") from None
    out = Path(out)
    if figure:  # drawn also when the model is refused: it shows why
        draw(result, out.with_suffix(".png"), f"{vehicle} in {Path(run).name}: measured and predicted velocities")
    problem = result.unpredictable()
    if problem is not None:  # no file a scenario could take
        raise UnpredictableModel(f"{log.path}: {vehicle}: {problem}; {out} not written", result)
    out.write_text(identified_toml(result, str(run), vehicle, source, ts, "given" if given else "sent"))
    return result


class UnpredictableModel(ReportError):
    """The fit ran, but a controller could not predict with its model (``Fit.unpredictable``): no file."""

    def __init__(self, message: str, fit: Fit) -> None:
        super().__init__(message)
        self.fit = fit


def weak_axes(result: Fit) -> list[str]:
    """A warning for each axis whose free-run R-squared is below WEAK_R2: the model describes little of it."""
    return [f"{a.name}: the model explains {max(a.r2, 0.0):.0%} of its velocity's variance in a free run (R2 free "
            f"{a.r2:.2f} < {WEAK_R2}); a controller predicting with it will not hold on that axis"
            for a in result.axes if not a.r2 >= WEAK_R2]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="fleet identify", description="Fit a BlueROV2's model to its logged run and "
                                "write the identified file a scenario's model_params takes (docs/identification.md).")
    p.add_argument("run", help="a run directory (fleet run --out DIR) or its run.mcap")
    p.add_argument("--vehicle", required=True, help="the vehicle's id in the run")
    p.add_argument("--out", required=True, help="the identified file to write (TOML); its figure goes beside it")
    p.add_argument("--source", choices=("state", "nav"), default="state",
                   help="fit the logged states (default) or a simulated follower's navigation estimates")
    p.add_argument("--no-figure", action="store_true", help="no PNG figure (needs no matplotlib)")
    args = p.parse_args(argv)
    try:
        result = identify(args.run, args.vehicle, args.out, args.source, figure=not args.no_figure)
    except UnpredictableModel as exc:
        print(table(exc.fit))
        print(f"fleet identify: {exc}", file=sys.stderr)
        return 2
    except (ReportError, OSError) as exc:
        print(f"fleet identify: {exc}", file=sys.stderr)
        return 2
    print(table(result))
    for warning in weak_axes(result):
        print(f"fleet identify: warning: {warning}", file=sys.stderr)
    print(f"wrote {args.out}" + ("" if args.no_figure else f" and {Path(args.out).with_suffix('.png')}"))
    return 0


__all__ = ["AXES", "UnpredictableModel", "bridged", "draw", "given_commands", "identified_toml", "identify", "main",
           "require_logged", "series_of", "table", "weak_axes"]
