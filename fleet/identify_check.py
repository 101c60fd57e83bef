"""``python -m fleet.identify_check``: how well identification finds a simulated BlueROV2 whose numbers are known.

It flies an excitation scenario in process (fleet/simulation.py), optionally on a plant off its model
(``--plant drag=0.6 thrust=1.3``), and fits (vehicles/identification.py) the true states and, for each navigation
seed, the estimate a vehicle logs: the truth through the navigation of case1-realistic.toml (DVL, AHRS; its
relative fix left out, which moves the position only). Each parameter's error is against the plant's own numbers
per unit of demand (identification.true_axes); a parameter whose true value is zero is judged by its force at
the excitation's speed limit against the axis's whole damping there. docs/identification.md.
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import msgspec
import numpy as np

from fleet import resources
from fleet.simulation import Simulation
from vehicles.identification import AXES, Fit, Series, fit, true_axes
from vehicles.models import get_model
from vehicles.models.bluerov2 import BlueROV2Params
from vehicles.navigation import NavigationConfig
from vehicles.navigation.navigator import Navigator
from vehicles.plant import plant_from_pairs
from vehicles.scenario import load_scenario
from vehicles.schema import decode

KEYS = ("inertia", "linear_damping", "quadratic_damping")


def fly(scenario_path: Path, plant: dict[str, float]) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, object]:
    """The scenario's excitation leader flown in process for its program's length: ts, times, states, commands
    (a row per state, the last zero) and the leader's model."""
    data = tomllib.loads(scenario_path.read_text())
    leader = next(v for v in data["vehicles"] if v.get("role") == "leader")
    if plant:
        leader["plant"] = plant
    scenario = load_scenario(data, str(scenario_path))
    log = Simulation(scenario).run(float(np.ceil(scenario.leader.excitation.duration)))
    vid = scenario.leader.id
    u = np.vstack([np.array(log.vehicles[vid].commands), np.zeros((1, 4))])
    return scenario.ts, log.times, log.states(vid), u, scenario.leader.model


def errors(result: Fit, truth: dict[str, float], speed: float) -> dict[str, float]:
    """Relative errors by ``<axis>.<parameter>`` (module docstring for a zero true value)."""
    out = {}
    for a in result.axes:
        total = truth[f"{a.name}.linear_damping"] * speed + truth[f"{a.name}.quadratic_damping"] * speed ** 2
        for key, power in zip(KEYS, (0, 1, 2)):
            true, got = truth[f"{a.name}.{key}"], getattr(a, key)
            out[f"{a.name}.{key}"] = (got - true) / true if true else abs(got - true) * speed ** power / total
    return out


def navigation(seed: int) -> NavigationConfig:
    table = tomllib.loads(resources.scenario("case1-realistic").read_text())["vehicles"][1]["navigation"]
    return msgspec.structs.replace(decode({**table, "seed": seed}, NavigationConfig), relative_fix=None)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fleet.identify_check", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=resources.scenario("excitation-bluerov2"))
    p.add_argument("--plant", nargs="*", default=[], metavar="NAME=FACTOR", help="the plant's factors")
    p.add_argument("--seeds", type=int, nargs="*", default=[], help="navigation seeds (none: the truth only)")
    args = p.parse_args(argv)
    try:
        table = plant_from_pairs("--plant", args.plant, get_model("bluerov2"))
    except ValueError as exc:
        p.error(str(exc))
    plant = table.given() if table is not None else {}
    ts, t, x, u, model = fly(args.scenario, plant)
    truth = true_axes(BlueROV2Params(), **plant)
    speed = 0.5
    print(f"{'fitted on':10} {'worst':>7}  " + " ".join(f"{a[:2]}.{k[:3]:>3}" for a in AXES for k in KEYS))
    sources = [("truth", x)]
    for seed in args.seeds:
        nav = Navigator(navigation(seed), model, x[0], 0.0)
        sources.append((f"nav {seed}", np.array([nav.estimate.x] + [nav.update(tk, xk).x
                                                                    for tk, xk in zip(t[1:], x[1:])])))
    for label, states in sources:
        found = errors(fit(Series(t, states[:, 0:6], states[:, 6:12], u), ts), truth, speed)
        worst = max(abs(e) for e in found.values())
        print(f"{label:10} {100 * worst:6.1f}%  " + " ".join(f"{100 * found[f'{a}.{k}']:+6.1f}" for a in AXES
                                                             for k in KEYS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
