"""``fleet bench``: real fleets of N followers on this machine, measured; and the centralised baseline.

For each N: a scenario is written (a leader sailing north, N MPC followers in rows behind it, one formation change
half-way), ``fleet run`` starts the router, the supervisor with MCAP logging and N + 1 vehicle processes, and the
bench samples CPU and memory (PSS) of the whole process tree while it runs. Figures come from the run's
``summary.json`` and from the sampling; nothing is estimated.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from fleet.session import free_loopback_endpoint

COLUMNS = 6  # followers per row behind the leader
PLAN_TOLERANCE_M = 0.05  # a follower sends its plan when it has moved by more than this (vehicles/plan_policy.py)
LEADER_ID = "auv0"


def follower_offsets(n: int, spacing: float) -> dict[str, list[float]]:
    """Rows of up to six, 10 m apart astern of the leader, ``spacing`` m apart abeam."""
    out = {}
    for i in range(n):
        row, col = divmod(i, COLUMNS)
        width = min(COLUMNS, n - row * COLUMNS)
        out[f"auv{i + 1}"] = [-10.0 * (row + 1), spacing * (col - (width - 1) / 2), 0.0]
    return out


def scenario_text(n: int, duration: float, controller: str = "mpc", plan_tolerance: float = PLAN_TOLERANCE_M) -> str:
    """A formation of n followers that widens from 8 m to 10 m spacing half-way: every follower moves."""
    first, second = follower_offsets(n, 8.0), follower_offsets(n, 10.0)
    lines = [f'name = "bench-{n}"', f'fleet = "bench{n}"', f"duration = {duration}", "ts = 1.0", "",
             "[environment.current]", "speed = 0.1", "direction_deg = 90.0", "",
             "[plans]", f"tolerance_m = {float(plan_tolerance)}", "", "[formation]",
             'transition = "smooth"', "blend_time = 30.0"]
    for t, offsets in ((0.0, first), (duration / 2, second)):
        lines += ["[[formation.phases]]", f"t = {t}",
                  "offsets = { " + ", ".join(f"{k} = {v}" for k, v in offsets.items()) + " }"]
    lines += ["", "[[vehicles]]", f'id = "{LEADER_ID}"', 'role = "leader"', "eta = [0.0, 0.0, 20.0, 0.0, 0.0, 0.0]",
              "nu = [1.5, 0.0, 0.0, 0.0, 0.0, 0.0]", "actuators = [896.0, 0.0, 0.0]",
              "program = [{ t = 0.0, rpm = 896.0, rudder_deg = 0.0 }]"]
    for vid, (surge, sway, _) in first.items():
        lines += ["", "[[vehicles]]", f'id = "{vid}"', 'role = "follower"', f'controller = "{controller}"',
                  f"eta = [{surge}, {sway}, 20.0, 0.0, 0.0, 0.0]", "nu = [1.5, 0.0, 0.0, 0.0, 0.0, 0.0]",
                  "actuators = [896.0, 0.0, 0.0]"]
        if controller == "mpc":
            lines.append("mpc = { limits = { min_input = [100.0, -1.0, -1.0] } }")
    return "\n".join(lines) + "\n"


class TreeSampler:
    """Peak memory (PSS, or RSS where PSS is unavailable) and CPU time of a process and all its children.

    CPU times are read every ``period`` s (cheap: a few ms for 50 processes). PSS is costly: the kernel walks
    every page table, about 130 ms of CPU for a 48-follower fleet, and read every 0.5 s that took a quarter of a
    core from the fleet being measured. It is read whenever the tree changes (start-up), then at gaps of 1, 2,
    4, ... s, up to every ``memory_period`` s: the forked vehicles' memory grows as they touch their pages after
    start-up (copy on write), then stays flat."""

    def __init__(self, pid: int, period: float = 0.5, memory_period: float = 8.0) -> None:
        self.root = psutil.Process(pid)
        self.period = period
        self.memory_period = memory_period
        self.peak_memory = 0
        self.memory_kind = "pss"
        self.cpu_seconds: dict[int, float] = {}
        self.names: dict[int, str] = {}
        self._last_pids: frozenset[int] = frozenset()
        self._memory_gap = 1.0  # s until the next look at the memory, doubling once the tree is stable
        self._memory_due = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "TreeSampler":
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join()

    def cpu_by_role(self, leader: str) -> dict[str, float]:
        """CPU seconds of the launcher (the supervisor and the embedded router), the leader, the followers
        (forked vehicles are named ``fleet-<id>``) and anything else in the tree."""
        roles = {"supervisor_router": 0.0, "leader": 0.0, "followers": 0.0, "other": 0.0}
        for pid, seconds in self.cpu_seconds.items():
            name = self.names.get(pid, "")
            role = ("supervisor_router" if pid == self.root.pid else "leader" if name == f"fleet-{leader}"[:15]
                    else "followers" if name.startswith("fleet-") else "other")
            roles[role] += seconds
        return roles

    def _memory(self, proc: psutil.Process) -> int:
        try:
            return proc.memory_full_info().pss
        except (psutil.AccessDenied, AttributeError):
            self.memory_kind = "rss"
            return proc.memory_info().rss

    def _sweep(self) -> bool:
        """One look at the tree, with its memory when due (see the class); False once the root is gone."""
        try:
            procs = [self.root, *self.root.children(recursive=True)]
        except psutil.NoSuchProcess:
            return False
        now = time.monotonic()
        pids = frozenset(p.pid for p in procs)
        if pids != self._last_pids:
            self._last_pids, self._memory_gap, with_memory = pids, 1.0, True
        else:
            with_memory = now >= self._memory_due
            if with_memory:
                self._memory_gap = min(2 * self._memory_gap, self.memory_period)
        if with_memory:
            self._memory_due = now + self._memory_gap
        total = 0
        for proc in procs:
            try:
                times = proc.cpu_times()
                self.cpu_seconds[proc.pid] = times.user + times.system
                if not self.names.get(proc.pid, "").startswith("fleet-"):  # a forked vehicle names itself
                    self.names[proc.pid] = proc.name()  # after the fork: look again until it has
                if with_memory:
                    total += self._memory(proc)
            except psutil.NoSuchProcess:
                continue
        if with_memory:
            self.peak_memory = max(self.peak_memory, total)
        return True

    def _run(self) -> None:
        while not self._stop.is_set() and self._sweep():
            self._stop.wait(self.period)


def fleet_env(checkout: Path | None) -> dict[str, str]:
    """The fleet processes' environment: this one, or one whose ``fleet`` package is another checkout's (which
    they also run in: the working directory comes before PYTHONPATH)."""
    env = dict(os.environ)
    if checkout is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(checkout), *filter(None, [env.get("PYTHONPATH")])])
    return env


def scenario_of(checkout: Path | None, n: int, duration: float, controller: str, plan_tolerance: float) -> str:
    """The bench's scenario as the fleet that flies it writes it: another checkout may read another layout."""
    if checkout is None:
        return scenario_text(n, duration, controller, plan_tolerance)
    code = ("import sys; from fleet.bench import scenario_text; "
            f"sys.stdout.write(scenario_text({n}, {duration!r}, {controller!r}, {plan_tolerance!r}))")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env=fleet_env(checkout), cwd=checkout).stdout


def run_one(n: int, duration: float, clock: str, workdir: Path, plan_every: int,
            controller: str = "mpc", plan_tolerance: float = PLAN_TOLERANCE_M,
            checkout: Path | None = None, security: str = "secure") -> dict[str, Any]:
    """One fleet of n followers for ``duration`` simulated seconds (``checkout``: another checkout's; ``security``:
    the default profile, or --insecure), measured."""
    path = workdir / f"bench-{n}.toml"
    path.write_text(scenario_of(checkout, n, duration, controller, plan_tolerance))
    out = workdir / f"run-{n}-{clock}-{duration:g}"
    cmd = [sys.executable, "-m", "fleet", "run", str(path), "--out", str(out), "--clock", clock,
           "--listen", free_loopback_endpoint(), "--no-progress", "--plan-every", str(plan_every)]
    if security == "insecure":
        cmd.append("--insecure")
    started = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=fleet_env(checkout),
                            cwd=checkout)  # the working directory comes first on sys.path: this one's code else
    with TreeSampler(proc.pid) as sampler:
        _, stderr = proc.communicate()
    wall = time.monotonic() - started
    if proc.returncode != 0:
        raise RuntimeError(f"fleet run of {n} followers failed ({proc.returncode}):\n{stderr[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    cpu = sum(sampler.cpu_seconds.values())
    ticks = summary["ticks"]
    by_role = {role: round(1e3 * seconds / ticks, 2) if ticks else None
               for role, seconds in sampler.cpu_by_role(LEADER_ID).items()}
    return {
        "followers": n, "clock": clock, "controller": controller, "plan_tolerance_m": plan_tolerance,
        "security": (summary.get("security") or {}).get("profile", security),
        "ticks": summary["ticks"], "rtf": summary["rtf"],
        "step_ms_p50": summary["step_ms"]["p50"], "step_ms_p99": summary["step_ms"]["p99"],
        "step_cpu_ms_p50": summary["step_cpu_ms"]["p50"], "step_cpu_ms_p99": summary["step_cpu_ms"]["p99"],
        "step_cpu_ms_mean": summary["step_cpu_ms"]["mean"],
        "tick_ms_p50": summary["tick_ms"]["p50"] if summary["tick_ms"] else None,
        "tick_ms_p99": summary["tick_ms"]["p99"] if summary["tick_ms"] else None,
        "startup_s": summary["startup_s"], "memory_mb": round(sampler.peak_memory / 2**20, 1),
        "memory_kind": sampler.memory_kind, "cpu_percent": round(100 * cpu / wall, 1),
        "cpu_ms_per_tick": round(1e3 * cpu / summary["ticks"], 1) if summary["ticks"] else None,
        "cpu_ms_per_tick_by_role": by_role,
        "cpu_ms_per_follower_tick": round(by_role["followers"] / n, 3) if ticks and n else None,
        "msgs_per_tick": summary["msgs_per_tick"],
        "plans_per_tick": summary["plans_per_tick"],
        "dropped": summary["rejected_total"], "deadline_misses": summary["deadline_misses_total"],
        "deadline_misses_first": summary.get("deadline_misses_first", []),
        "mcap_mb": round((out / "run.mcap").stat().st_size / 2**20, 1),
    }


def machine_speed(duration: float = 100.0) -> float:
    """This machine's speed now: one follower's whole MPC step, p50 in ms, in a single process (case 1 at 1.5 m/s,
    ``fleet.step_bench``). A virtual machine's speed drifts by tens of percent within an hour; the fleet figures
    scale with this one, so a bench prints it before and after its fleets and they can be compared."""
    from fleet.step_bench import run

    return round(run(1.5, duration)["mpc_step_ms"]["p50"], 3)


def measure_centralised(n: int, duration: float) -> dict[str, Any]:
    """The same scenario with one centralised QP for all n followers (the paper's approach), in one process:
    the whole step (every follower's prediction and build, the joint solve) and the joint PIQP solve alone."""
    import tomllib

    from fleet.backend import sim_backend
    from vehicles.agent import VehicleAgent
    from vehicles.control.centralised import CentralisedMpc
    from vehicles.control.mpc import MpcFollower
    from vehicles.metrics import percentiles
    from vehicles.scenario import load_scenario

    sc = load_scenario(tomllib.loads(scenario_text(n, duration)), f"bench-{n}")
    plants = {v.id: sim_backend(v, sc) for v in sc.vehicles}
    leader = VehicleAgent(sc.leader, sc)
    followers = {}
    for f in sc.followers:
        followers[f.id] = MpcFollower(f.model, f.id, sc.schedule, f.mpc)
        followers[f.id].reset(f.x0[f.model.actuator_slice])
    central = CentralisedMpc(followers)
    plan = leader.plan(0.0, plants[sc.leader.id].state())
    ids = [v.id for v in sc.vehicles]
    step_ms, qp_ms = [], []
    for k in range(int(round(duration / sc.ts))):
        t = k * sc.ts
        envs = dict(zip(ids, sc.environment.envs_for([plants[v].state()[0:6] for v in ids])))
        commands = {sc.leader.id: leader.tick(t, plants[sc.leader.id].state(), None, []).command}
        started = time.perf_counter()
        outputs = central.step(t, {f: plants[f].state() for f in followers}, plan)
        step_ms.append((time.perf_counter() - started) * 1e3)
        qp_ms.append(central.last_qp_ms)
        commands.update({f: out.u for f, out in outputs.items()})
        for vid in ids:
            plants[vid].apply(commands[vid], envs[vid], sc.ts)
        plan = leader.plan(t + sc.ts, plants[sc.leader.id].state())
    steps, solves = percentiles(step_ms[1:]), percentiles(qp_ms[1:])  # the first step compiles
    return {"followers": n, "step_ms_p50": steps["p50"], "step_ms_p99": steps["p99"], "qp_ms_p50": solves["p50"],
            "qp_ms_p99": solves["p99"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fleet bench", description=__doc__.splitlines()[0])
    parser.add_argument("--followers", default="2,6,12,24,48", help="comma-separated fleet sizes")
    parser.add_argument("--duration", type=float, default=120.0, help="simulated seconds per run")
    parser.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--plan-every", type=int, default=1, help="log every N-th plan of each vehicle")
    parser.add_argument("--controller", choices=("mpc", "pid"), default="mpc",
                        help="the followers' controller: pid, whose step costs microseconds, shows what the runtime "
                             "around the controller costs")
    parser.add_argument("--plan-tolerance", type=float, default=PLAN_TOLERANCE_M, metavar="M",
                        help="a follower sends its plan when it has moved by more than this (m; 0: every tick; "
                             "vehicles/plan_policy.py)")
    parser.add_argument("--centralised", default="2,6,12,24", help="sizes for the centralised baseline ('' none)")
    parser.add_argument("--floor", action="store_true",
                        help="only the messaging floor: the fleet's messages without controllers (fleet/floor.py); "
                             "--duration ticks, --clock and --plan-every do not apply")
    parser.add_argument("--floor-plans", type=float, metavar="P",
                        help="with --floor: plans a tick in all, the leader's included, as a fleet run reports them "
                             "(default: every vehicle's, N + 1)")
    parser.add_argument("--checkout", type=Path, metavar="DIR",
                        help="fly the fleets of another checkout of this project (its fleet package first on "
                             "PYTHONPATH), e.g. an older commit's, to compare codes in one session")
    parser.add_argument("--security", choices=("secure", "insecure", "alternate"), default="secure",
                        help="the fleets' profile: the default (password and access control on loopback), "
                             "--insecure, or alternate: --insecure then secure, --repeat times, each run with the "
                             "machine's speed measured just before it")
    parser.add_argument("--repeat", type=int, default=1, metavar="R", help="runs of each size (and profile)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    sizes = [int(v) for v in args.followers.split(",") if v]
    if not (math.isfinite(args.plan_tolerance) and args.plan_tolerance >= 0):
        parser.error("--plan-tolerance must be a finite number >= 0")
    if args.floor:  # one tick a simulated second, as in the bench's fleets (ts = 1 s)
        if args.duration < 1:
            parser.error("--floor needs --duration of at least 1 (one tick a second)")
        from fleet.floor import check_plan_rate

        try:  # before any floor runs: the smallest fleet bounds the rate
            check_plan_rate(min(sizes, default=0), args.floor_plans)
        except ValueError as exc:
            parser.error(f"--floor-plans: {exc}")
        return _floor(sizes, int(round(args.duration)), args.json, args.floor_plans)
    if args.floor_plans is not None:
        parser.error("--floor-plans needs --floor")
    if args.checkout is not None:
        args.checkout = args.checkout.resolve()
        if not (args.checkout / "fleet" / "__init__.py").is_file():
            parser.error(f"--checkout {args.checkout}: no fleet package there")
    runs = []
    speed_before = machine_speed()
    print(f"machine speed before: one follower's MPC step p50 {speed_before:.3f} ms in a single process", flush=True)
    with tempfile.TemporaryDirectory(prefix="fleet-bench-") as tmp:
        profiles = ("insecure", "secure") if args.security == "alternate" else (args.security,)
        for n in sizes:
            for _ in range(max(1, args.repeat)):
                for profile in profiles:
                    speed = machine_speed() if args.security == "alternate" else None
                    result = run_one(n, args.duration, args.clock, Path(tmp), args.plan_every, args.controller,
                                     args.plan_tolerance, args.checkout, profile)
                    result["machine_mpc_step_ms_p50"] = speed
                    runs.append(result)
                    print(_row(result) + ("" if speed is None else f", machine speed {speed:.3f} ms"), flush=True)
            if args.security == "alternate":
                print(_security_cost(n, [r for r in runs if r["followers"] == n]), flush=True)
    baseline = []
    if args.centralised:
        for n in [int(v) for v in args.centralised.split(",") if v]:
            base = measure_centralised(n, min(args.duration, 60.0))
            decentral = next((r for r in runs if r["followers"] == n and r["controller"] == "mpc"), None)
            if decentral is not None:
                base["ratio_to_decentralised_p50"] = round(base["step_ms_p50"] / decentral["step_ms_p50"], 1)
            baseline.append(base)
            print(f"centralised N={n}: step p50 {base['step_ms_p50']:.1f} ms, p99 {base['step_ms_p99']:.1f} ms"
                  + (f", {base['ratio_to_decentralised_p50']}x a decentralised follower's step"
                     if "ratio_to_decentralised_p50" in base else ""), flush=True)
    speed_after = machine_speed()
    print(f"machine speed after: one follower's MPC step p50 {speed_after:.3f} ms in a single process", flush=True)
    result = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "processor": platform.processor() or platform.machine(),
                          "mpc_step_ms_p50_before": speed_before, "mpc_step_ms_p50_after": speed_after},
              "runs": runs, "centralised": baseline}
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


def _floor(sizes: list[int], ticks: int, json_path: Path | None, plans_per_tick: float | None) -> int:
    from fleet.floor import run_floor

    rows = []
    for n in sizes:
        r = run_floor(n, ticks, plans_per_tick)
        rows.append(r)
        print(f"floor N={n:3d}: {r['ticks_per_s']} ticks/s, CPU {r['cpu_ms_per_tick']} ms a tick "
              f"({r['cpu_ms_per_process_tick']} ms per process), {r['processes']} processes, {ticks} ticks, "
              f"{r['plans_per_tick']} plans a tick", flush=True)
    if json_path:
        json_path.write_text(json.dumps({"floor": rows}, indent=2) + "\n")
    return 0


def _security_cost(n: int, runs: list[dict[str, Any]]) -> str:
    """The secure profile's real-time factor against --insecure's, from runs alternated in one session."""
    rtf = {p: [r["rtf"] for r in runs if r["security"] == ("password" if p == "secure" else p)]
           for p in ("secure", "insecure")}
    med = {p: float(np.median(v)) for p, v in rtf.items() if v}
    if len(med) < 2:
        return f"N={n}: too few runs to compare the profiles ({rtf})"
    return (f"N={n}: real-time factor secure {rtf['secure']} (median {med['secure']:.2f}), insecure "
            f"{rtf['insecure']} (median {med['insecure']:.2f}): secure at "
            f"{100 * med['secure'] / med['insecure']:.1f} % of insecure's")


def _row(r: dict[str, Any]) -> str:
    tick = f"tick p50 {r['tick_ms_p50']:.1f} p99 {r['tick_ms_p99']:.1f} ms" if r["tick_ms_p50"] is not None else ""
    controller = " pid" if r.get("controller") == "pid" else ""
    controller += f", plans sent beyond {r['plan_tolerance_m']} m" if r.get("plan_tolerance_m") else ", every plan"
    return (f"N={r['followers']:3d} {r['clock']}{controller}, {r.get('security', 'secure')}: rtf {r['rtf']}, "
            f"step cpu p50 {r['step_cpu_ms_p50']:.2f} "
            f"p99 {r['step_cpu_ms_p99']:.2f} ms (wall p50 {r['step_ms_p50']:.2f} p99 {r['step_ms_p99']:.2f}), {tick}, "
            f"startup {r['startup_s']} s, {r['memory_kind']} "
            f"{r['memory_mb']} MB, cpu {r['cpu_percent']} % ({r['cpu_ms_per_tick']} ms a tick, start-up included), "
            f"of which supervisor and router {r['cpu_ms_per_tick_by_role']['supervisor_router']}, leader "
            f"{r['cpu_ms_per_tick_by_role']['leader']}, followers {r['cpu_ms_per_tick_by_role']['followers']} "
            f"({r['cpu_ms_per_follower_tick']} each), {r['msgs_per_tick']} msgs/tick ({r['plans_per_tick']} plans), "
            f"dropped {r['dropped']}, misses {r['deadline_misses']}")


if __name__ == "__main__":  # python -m fleet.bench: set up as the fleet command is (its compiled cache, one thread)
    from vehicles.process import prepare

    prepare()
    sys.exit(main())
