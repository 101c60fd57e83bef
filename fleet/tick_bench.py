"""What a follower's whole tick costs: ``python -m fleet.tick_bench SCENARIO [--checkout DIR] [--exact-navigation |
--navigation-cost] [--runs 3]``.

The MPC step is what ``fleet.step_bench`` times; around it a follower's ``VehicleNode.tick`` also runs its
navigation filter, its monitor, its plant and the encoding of its messages. This flies the scenario in process and
sums the thread CPU time of every follower's ``tick`` (ticks 50 to 450, after compilation and the start), and of
its MPC step (the controller's own ``cpu_ms``), per follower tick. ``--checkout DIR`` measures another checkout's
code the same way (its ``fleet`` and ``vehicles`` on the path, this module's measuring), so that old and new code
can be alternated in one session; the machine speed (fleet.bench) is printed beside every run.
``--exact-navigation`` flies the scenario without its navigation tables (``fleet.seeds.exact_navigation``): the
same followers reading their true states. ``--navigation-cost`` measures both back to back in one process and
prints what the navigation (sensors, filter, its message) adds to the tick: each run's node tick over its MPC step,
the steadiest figure on a host whose speed swings (both scale with it, and the step is the same computation).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

WARM_TICKS = 50  # ticks flown before the measurement: compilation, the start
MEASURED_TICKS = 400


def measure(scenario_name: str, exact_navigation: bool = False) -> dict[str, float]:
    """One in-process run of the scenario: the mean node tick and MPC step of a follower, in ms of thread CPU."""
    import fleet.nodes.vehicle as node_module
    from fleet.resources import scenario as shipped
    from fleet.simulation import Simulation
    from vehicles.scenario import load_scenario_file

    totals = {"tick": 0.0, "step": 0.0, "n": 0}
    tick = node_module.VehicleNode.tick

    def timed(self, clock):  # the node's own tick, timed
        if self.is_leader:
            return tick(self, clock)
        start = time.thread_time()
        out = tick(self, clock)
        totals["tick"] += time.thread_time() - start
        totals["step"] += self.last_result.output.cpu_ms / 1e3
        totals["n"] += 1
        return out

    node_module.VehicleNode.tick = timed
    try:
        scenario, _ = load_scenario_file(shipped(scenario_name))
        if exact_navigation:
            from fleet.seeds import exact_navigation as without_navigation

            scenario = without_navigation(scenario)
        simulation = Simulation(scenario)
        for _ in range(WARM_TICKS):
            simulation.step()
        totals.update(tick=0.0, step=0.0, n=0)
        for _ in range(MEASURED_TICKS):
            simulation.step()
    finally:
        node_module.VehicleNode.tick = tick
    n = max(totals["n"], 1)
    return {"node_tick_ms": 1e3 * totals["tick"] / n, "mpc_step_ms": 1e3 * totals["step"] / n}


def _in_checkout(checkout: Path, runs: list[tuple[str, bool]]) -> list[dict[str, float]]:
    """``measure`` of each (scenario, exact_navigation), one after the other in one process with another checkout's
    packages (its working directory first on the path)."""
    here = str(Path(__file__).resolve().parents[1])
    code = (f"import sys; sys.path[:0] = [{str(checkout)!r}]; sys.path.append({here!r}); "
            "from vehicles.process import prepare; prepare(); import json; "
            "from importlib.util import spec_from_file_location, module_from_spec; "
            f"spec = spec_from_file_location('tick_bench', {__file__!r}); m = module_from_spec(spec); "
            f"spec.loader.exec_module(m); print(json.dumps([m.measure(*run) for run in {runs!r}]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=checkout,
                          env={**os.environ, "PYTHONPATH": str(checkout)})
    if done.returncode != 0:
        raise RuntimeError(f"the checkout {checkout} could not be measured:\n{done.stderr[-1500:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fleet.tick_bench", description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help="a shipped scenario's name, or a file")
    parser.add_argument("--checkout", type=Path, help="measure this checkout's code instead")
    parser.add_argument("--exact-navigation", action="store_true",
                        help="without the scenario's navigation tables: the followers read their true states")
    parser.add_argument("--navigation-cost", action="store_true",
                        help="each run: the scenario as written, then with exact navigation, in one process; what "
                             "the navigation adds to the tick, by each run's node tick over its MPC step")
    parser.add_argument("--runs", type=int, default=1)
    args = parser.parse_args(argv)
    from vehicles.process import prepare

    prepare()
    from fleet.bench import machine_speed

    where = args.checkout or "this checkout"
    for run in range(args.runs):
        speed = machine_speed()
        runs = [(args.scenario, False), (args.scenario, True)] if args.navigation_cost \
            else [(args.scenario, args.exact_navigation)]
        results = _in_checkout(args.checkout, runs) if args.checkout else [measure(*r) for r in runs]
        for (_, exact), figures in zip(runs, results):
            label = f"{args.scenario}{', exact navigation' if exact else ''}"
            print(f"{label} ({where}), run {run + 1}: node tick {figures['node_tick_ms']:.3f} ms, MPC step "
                  f"{figures['mpc_step_ms']:.3f} ms per follower tick; machine speed {speed:.3f} ms", flush=True)
        if args.navigation_cost:
            navigating, exact = (f["node_tick_ms"] / f["mpc_step_ms"] for f in results)
            print(f"{args.scenario} ({where}), run {run + 1}: node tick over MPC step {navigating:.3f} navigating, "
                  f"{exact:.3f} exact: navigation costs {100 * (navigating / exact - 1):.1f} % of the tick",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
