"""``fleet run``: the supervisor (and its embedded router) in this process, one OS process per vehicle.

Vehicle processes are forked from the launcher once it has loaded and warmed up the numerical code (imports,
compiled functions): they start in milliseconds and share those pages copy-on-write, which is what lets dozens
of them start quickly and fit in memory on a small machine. Forking happens before any Zenoh session exists in
the launcher; each child opens its own session when the router is up. ``--spawn exec`` starts each vehicle
as ``python -m fleet vehicle ...`` instead (a fresh interpreter per vehicle).

A vehicle lost (its process exited, its session ended) is restarted by the restart policy (``--restarts`` times
per vehicle, after a back-off that doubles from ``--restart-backoff``): as a fresh interpreter (no fork once a
Zenoh session exists here) that resumes where the lost one left the vehicle, from the supervisor's books (its
newest state and command, the formation in force). The fleet flies on meanwhile; the run ends only when the policy
gives up, and the outcome then names the vehicle and why.

It shows progress, stops cleanly on Ctrl-C or SIGTERM (every child ended, the MCAP file finished) and exits
non-zero with a message naming the vehicle when one fails. Exit codes: 0 completed, 1 a vehicle or the run
failed, 2 bad input (scenario, configuration, a busy port, another supervisor of the fleet on the router),
3 degraded (flown to the end, but a follower left its slot or a vehicle was lost), 130 interrupted by SIGINT,
143 by SIGTERM.

The run is secure unless ``--insecure`` is chosen (fleet/profile.py): its router admits only the run's identities
and lets each say only what its role says; the summary records the profile. Vehicles may run elsewhere: each
started through ``--vehicle-prefix`` (``ip netns exec auv-{id}``: the same interpreter and files there) and
connected to its own router (``--vehicle-connect ID=ENDPOINT``), restarts included.
"""

from __future__ import annotations

import gc
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Callable

from fleet.identity import Identity, fingerprint, new_token
from fleet.profile import Profile, run_profile
from fleet.security import SUPERVISOR, SecurityError, router_identity, vehicle_identity
from fleet.session import SessionError, client_config, file_config, free_loopback_endpoint, open_session, router_config
from fleet.supervisor import DEGRADED_EXIT, FleetError, Supervisor, SupervisorOptions
from vehicles.process import limit_threads
from vehicles.scenario import ScenarioError, load_scenario_file

STOP_GRACE_S = 5.0


@dataclass
class RunOptions:
    out_dir: Path | None = None
    clock: str | None = None  # "lockstep" or "realtime"; None: the scenario's clock
    duration: float | None = None
    zenoh_config: Path | None = None  # the supervisor's session (router or client); default: embedded router
    connect: str | None = None  # the endpoint vehicles connect to (default: the embedded router's)
    listen: str | None = None  # where the embedded router listens (default: a free loopback port)
    log_plans: bool = True
    plan_log_every: int = 1
    progress: bool | None = None  # None: when stderr is a terminal
    spawn: str = "fork"  # "fork" (from the warmed-up launcher) or "exec" (a fresh interpreter per vehicle)
    log_limit_mb: float | None = 2048.0  # MiB of log, past which only states are logged (None: no limit)
    restarts: int = 3  # restarts per vehicle before a lost vehicle fails the run (0: none)
    restart_backoff_s: float = 0.5  # s before the first restart of a vehicle, doubling with each
    insecure: bool = False  # no authentication, no access control (recorded in the summary)
    certs: Path | None = None  # the fleet's certificates (fleet certs): TLS with client certificates
    router_name: str | None = None  # with certs and the embedded router: its identity's name (router-<name>)
    vehicle_connect: dict[str, str] = field(default_factory=dict)  # by vehicle: its router, if not the supervisor's
    vehicle_prefix: list[str] = field(default_factory=list)  # a command that starts each vehicle ({id} replaced)


def _name_process(name: str) -> None:
    """Show a forked vehicle as ``fleet-<id>`` in ps and top (Linux: the first 15 bytes)."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass


class ForkedProcess:
    """A forked child with the part of the Popen interface the launcher uses."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float) -> int:
        end = time.monotonic() + timeout
        while self.poll() is None:
            if time.monotonic() > end:
                raise subprocess.TimeoutExpired(str(self.pid), timeout)
            time.sleep(0.01)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)


class Children:
    """The vehicle processes: started in their own sessions (so a terminal's Ctrl-C reaches only the launcher,
    which stops them in order), each with its output in ``DIR/logs/<id>.log``."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen | ForkedProcess] = {}
        self.ended: list[subprocess.Popen | ForkedProcess] = []  # exited before the end, and reported
        self._due: dict[str, tuple[float, list[str]]] = {}  # restarts to start: (when, arguments), by vehicle
        self._logs: dict[str, IO[bytes]] = {}
        self.stopping = False
        self.prefix: list[str] = []  # the command every vehicle is started through (RunOptions.vehicle_prefix)
        self._go_read, self._go_write = os.pipe()

    def start(self, vid: str, args: list[str], append: bool = False, prefix: list[str] = ()) -> None:
        """A fresh interpreter running ``fleet ARGS`` (through the command ``prefix``, ``{id}`` replaced by the
        vehicle's); ``append``: after a lost process's output (a restart)."""
        if vid in self._logs:
            self._logs[vid].close()
        log = open(self.log_dir / f"{vid}.log", "ab" if append else "wb")
        self._logs[vid] = log
        env = limit_threads(dict(os.environ))  # one thread per numerical library, unless the user set one
        wrap = [part.replace("{id}", vid) for part in prefix]
        self.procs[vid] = subprocess.Popen([*wrap, sys.executable, "-m", "fleet", *args], stdout=log,
                                           stderr=subprocess.STDOUT, env=env, start_new_session=True)

    def fork(self, vid: str, body: Callable[[], int]) -> None:
        """Fork a child that waits for :meth:`go`, then runs ``body`` and exits with its code."""
        log_path = self.log_dir / f"{vid}.log"
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            code = 1
            try:
                os.setsid()
                _name_process(f"fleet-{vid}")
                fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
                os.dup2(fd, 1)
                os.dup2(fd, 2)
                for sig in (signal.SIGINT, signal.SIGTERM):
                    signal.signal(sig, signal.SIG_DFL)
                os.close(self._go_write)
                if os.read(self._go_read, 1) == b"g":
                    code = body()
            except BaseException:  # report anything, then leave without running the parent's cleanup
                traceback.print_exc()
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        self.procs[vid] = ForkedProcess(pid)

    def go(self) -> None:
        """Release every forked child (the router is up)."""
        os.write(self._go_write, b"g" * sum(isinstance(p, ForkedProcess) for p in self.procs.values()))

    def abort(self) -> None:
        """End every forked child before it starts (the launch failed): none of them opens a session."""
        os.close(self._go_write)
        self._go_write = -1
        for proc in self.procs.values():
            proc.wait(timeout=10)

    def poll(self) -> tuple[str, int] | None:
        """A vehicle that has exited before being told to stop, with its exit code; it is forgotten then (a
        restart starts another). Restarts that are due start first."""
        if self.stopping:
            return None
        now = time.monotonic()
        for vid, (due, args) in list(self._due.items()):
            if now >= due:
                del self._due[vid]
                self.start(vid, args, append=True, prefix=self.prefix)
        for vid, proc in list(self.procs.items()):
            code = proc.poll()
            if code is not None:
                del self.procs[vid]
                self.ended.append(proc)
                return vid, code
        return None

    def start_later(self, vid: str, delay: float, args: list[str]) -> None:
        """Start ``fleet ARGS`` for ``vid`` in ``delay`` seconds (at a later poll)."""
        self._due[vid] = (time.monotonic() + delay, args)

    def tail(self, vid: str, lines: int = 8) -> str:
        path = self.log_dir / f"{vid}.log"
        text = path.read_text(errors="replace").strip().splitlines() if path.exists() else []
        return "\n".join("    " + line for line in text[-lines:])

    def stop(self) -> None:
        """Ask (they were also sent 'stop' on Zenoh), then SIGTERM, then SIGKILL: nothing is left behind."""
        self.stopping = True
        end = time.monotonic() + STOP_GRACE_S
        for sig in (None, signal.SIGTERM, signal.SIGKILL):
            for proc in self.procs.values():
                if sig is not None and proc.poll() is None:
                    proc.send_signal(sig)
            for proc in self.procs.values():
                try:
                    proc.wait(timeout=max(0.1, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
            if all(proc.poll() is not None for proc in self.procs.values()):
                break
            end = time.monotonic() + STOP_GRACE_S
        for log in self._logs.values():
            log.close()
        for fd in (self._go_read, self._go_write):
            if fd < 0:
                continue
            try:
                os.close(fd)
            except OSError:
                pass


def _progress_printer(enabled: bool):
    """Progress on the terminal: a rich bar when interactive, a line every 10 % otherwise."""
    if enabled:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        bar = Progress(TextColumn("[bold]sim {task.fields[t]:.0f} s"), BarColumn(),
                       TextColumn("{task.percentage:>3.0f}%  rtf {task.fields[rtf]:.1f}"), TimeElapsedColumn(),
                       transient=False)
        task = bar.add_task("run", total=1, t=0.0, rtf=0.0)
        bar.start()

        def update(k: int, n: int, t: float, wall: float) -> None:
            bar.update(task, total=n, completed=k, t=t, rtf=t / wall if wall > 0 else 0.0)
        return update, bar.stop
    marks: set[int] = set()

    def update_plain(k: int, n: int, t: float, wall: float) -> None:
        decile = (10 * k) // max(n, 1)
        if decile not in marks:
            marks.add(decile)
            print(f"  sim {t:7.0f} s  {100 * k // max(n, 1):3d}%  rtf {t / wall if wall > 0 else 0:.1f}",
                  file=sys.stderr, flush=True)
    return update_plain, lambda: None


def _warm_up(scenario) -> None:
    """Load and specialise the compiled code once, in the launcher, so that forked vehicles inherit it."""
    from fleet.vehicle import warm_up_node

    roles = {v.role: v for v in scenario.vehicles}
    for spec in roles.values():
        warm_up_node(scenario, spec.id)
    gc.freeze()  # the children's garbage collector then leaves these pages alone, and they stay shared


def _vehicle_body(scenario, vid: str, endpoint: str, clock: str, identity: Identity,
                  login: dict) -> Callable[[], int]:
    def body() -> int:
        from fleet.vehicle import VehicleOptions, serve

        return serve(scenario, vid, client_config(endpoint, login, wait=True),
                     VehicleOptions(clock=clock, identity=identity))
    return body


class RestartPolicy:
    """The supervisor's ``restart``: each lost vehicle restarted up to ``attempts`` times, after a back-off that
    doubles from ``backoff_s``, as ``fleet vehicle ... --resume FILE`` with the supervisor's record of it."""

    def __init__(self, children: Children, attempts: int, backoff_s: float, vehicle_args: Callable[[str], list[str]],
                 resume_dir: Path) -> None:
        self.children = children
        self.attempts = attempts
        self.backoff_s = backoff_s
        self.vehicle_args = vehicle_args
        self.resume_dir = resume_dir
        self.used: dict[str, int] = {}

    def __call__(self, vid: str, record: dict | None) -> str | None:
        used = self.used.get(vid, 0)
        if used >= self.attempts:
            return None
        self.used[vid] = used + 1
        args = self.vehicle_args(vid)
        if record is not None:
            path = self.resume_dir / f"{vid}.resume-{used + 1}.json"
            path.write_text(json.dumps(record))
            args += ["--resume", str(path)]
        delay = self.backoff_s * 2 ** used
        self.children.start_later(vid, delay, args)
        where = f"from tick {record['k']}" if record is not None else "from its start"
        return f"{vid} restarts in {delay:g} s {where} (restart {used + 1} of {self.attempts})"


def run_fleet(scenario_path: str | Path, options: RunOptions) -> int:
    launched = time.monotonic()
    try:
        scenario, text = load_scenario_file(scenario_path)
    except ScenarioError as exc:
        print(f"fleet run: {exc}", file=sys.stderr)
        return 2
    bridged = [v.id for v in scenario.vehicles if v.backend == "mavlink"]
    if bridged and importlib.util.find_spec("pymavlink") is None:  # before any vehicle starts
        print(f"fleet run: the MAVLink bridge ({', '.join(bridged)}) needs pymavlink: pip install 'auvfleet[bridge]' "
              "(in a clone: pip install -e '.[bridge]')", file=sys.stderr)
        return 2
    options = replace(options, clock=options.clock or scenario.clock)
    out_dir = options.out_dir or Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    if options.spawn not in ("fork", "exec"):
        print(f"fleet run: --spawn must be fork or exec, not {options.spawn!r}", file=sys.stderr)
        return 2
    unknown = sorted(set(options.vehicle_connect) - {v.id for v in scenario.vehicles})
    if unknown:
        print(f"fleet run: --vehicle-connect names {', '.join(unknown)}, not vehicles of {scenario.name}",
              file=sys.stderr)
        return 2
    try:
        config, endpoint, profile = _supervisor_session(scenario, options, Path(out_dir))
    except (SessionError, SecurityError) as exc:
        print(f"fleet run: {exc}", file=sys.stderr)
        return 2
    if options.vehicle_prefix:  # a vehicle started elsewhere is a fresh interpreter there
        options = replace(options, spawn="exec")

    if options.restarts < 0 or not options.restart_backoff_s >= 0:
        print("fleet run: --restarts and --restart-backoff must be >= 0", file=sys.stderr)
        return 2
    identity = Identity(new_token(), fingerprint(text))
    children = Children(Path(out_dir) / "logs")
    if options.spawn == "fork":  # before any Zenoh session exists in this process
        _warm_up(scenario)
        for v in scenario.vehicles:
            children.fork(v.id, _vehicle_body(scenario, v.id, options.vehicle_connect.get(v.id, endpoint),
                                              options.clock, identity, profile.client(vehicle_identity(v.id))))
    children.prefix = list(options.vehicle_prefix)

    def vehicle_args(vid: str) -> list[str]:
        return ["vehicle", str(Path(scenario_path).resolve()), "--id", vid,
                "--connect", options.vehicle_connect.get(vid, endpoint), "--clock", options.clock,
                "--run", identity.run, *profile.args(vehicle_identity(vid))]

    restart = RestartPolicy(children, options.restarts, options.restart_backoff_s, vehicle_args,
                            Path(out_dir) / "logs")
    try:
        session = open_session(config, "the supervisor")
    except SessionError as exc:
        children.abort()  # a launch that fails releases nothing
        print(f"fleet run: {exc}", file=sys.stderr)
        return 2
    received: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        received.append(signum)
        supervisor.stop_requested.set()

    try:
        supervisor = Supervisor(scenario, text, out_dir, session,
                                SupervisorOptions(clock=options.clock, log_plans=options.log_plans,
                                                  plan_log_every=options.plan_log_every,
                                                  log_limit_mb=options.log_limit_mb),
                                identity=identity, restart=restart if options.restarts else None)
    except (FleetError, ValueError) as exc:
        children.abort()
        session.close()
        print(f"fleet run: {exc}", file=sys.stderr)
        return 2
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    show = sys.stderr.isatty() if options.progress is None else options.progress
    update, finish_progress = _progress_printer(show)
    try:
        print(f"fleet run: {scenario.name} ({len(scenario.vehicles)} vehicles, {options.clock}), "
              f"router {endpoint} ({profile.kind}), log {out_dir}/run.mcap", file=sys.stderr, flush=True)
        if options.spawn == "fork":
            children.go()
        else:
            for v in scenario.vehicles:
                children.start(v.id, vehicle_args(v.id), prefix=children.prefix)
        summary = supervisor.run(options.duration, poll=children.poll, progress=update, launched=launched)
        _record_security(summary, profile, Path(out_dir))
    finally:
        finish_progress()
        children.stop()
        try:
            supervisor.close()
        finally:  # the session's threads would keep the process from exiting
            session.close()
            for s, handler in previous.items():
                signal.signal(s, handler)
    return _report(summary, children, received, Path(out_dir))


def _supervisor_session(scenario, options: RunOptions, out_dir: Path) -> tuple:
    """The supervisor's Zenoh configuration, the endpoint its vehicles connect to, and the run's profile: the
    embedded router (secured by the profile), a client of another router (``--connect``), or the user's own file
    (``--zenoh-config``, which holds its own security; the vehicles' logins come from the profile)."""
    ids, leader = [v.id for v in scenario.vehicles], scenario.leader.id
    if options.zenoh_config is not None or options.connect is not None:
        if options.connect is None:
            raise SessionError("with --zenoh-config, give --connect: the endpoint the vehicles connect to")
        if not (options.insecure or options.certs):
            raise SecurityError("a supervisor that connects to another router needs the fleet's certificates "
                                "(--certs DIR, made by `fleet certs`) or --insecure")
        endpoints = [options.connect, *options.vehicle_connect.values()]
        client_config(options.connect)  # an endpoint Zenoh cannot read is named as such
        profile = run_profile(ids, leader, scenario.fleet, endpoints, out_dir / "credentials", options.insecure,
                              options.certs)
        if options.zenoh_config is not None:
            return file_config(options.zenoh_config), options.connect, profile
        return client_config(options.connect, profile.client(SUPERVISOR)), options.connect, profile
    endpoint = options.listen or free_loopback_endpoint()
    router_config(endpoint)  # an endpoint Zenoh cannot read is named as such, before any profile is made
    if options.certs and not options.router_name and not options.insecure:
        raise SecurityError("with --certs the embedded router needs --router-name NAME (its certificate "
                            "router-NAME, made by `fleet certs --router NAME=HOST`)")
    profile = run_profile(ids, leader, scenario.fleet, [endpoint, *options.vehicle_connect.values()],
                          out_dir / "credentials", options.insecure, options.certs,
                          router_identity(options.router_name) if options.router_name else None)
    return router_config(endpoint, profile.router_extra), endpoint, profile


def _record_security(summary: dict, profile: Profile, out_dir: Path) -> None:
    """The profile in the run's summary (and in summary.json, which the supervisor has written)."""
    summary["security"] = profile.summary()
    path = out_dir / "summary.json"
    if path.exists():
        on_disk = json.loads(path.read_text())
        on_disk["security"] = summary["security"]
        path.write_text(json.dumps(on_disk, indent=2) + "\n")


def _report(summary: dict, children: Children, received: list[int], out_dir: Path) -> int:
    if summary["outcome"] == "failed":
        print(f"fleet run: FAILED: {summary['error']}", file=sys.stderr)
        for vid in children.procs:
            if vid in (summary["error"] or ""):
                print(f"  last lines of {out_dir}/logs/{vid}.log:\n{children.tail(vid)}", file=sys.stderr)
        return 1
    if summary["outcome"] == "interrupted":
        print(f"fleet run: interrupted at sim {summary['sim_time_s']:.0f} s; log finished in {out_dir}",
              file=sys.stderr)
        return 128 + (received[0] if received else signal.SIGINT)
    limit = summary["log_limit"]
    if limit["reached_at_s"] is not None:
        print(f"fleet run: the log reached its size limit at t = {limit['reached_at_s']:g} s and kept only states "
              f"from then on (left out: {limit['left_out']})", file=sys.stderr)
    rtf = summary["rtf"]
    print(f"fleet run: {summary['outcome']} {summary['sim_time_s']:.0f} s of simulation in "
          f"{summary['wall_time_s']:.1f} s (real-time factor {rtf}); {summary['rejected_total']} messages rejected; "
          f"{out_dir}/run.mcap, {out_dir}/summary.json", file=sys.stderr)
    if summary["outcome"] == "degraded":
        if summary["not_nominal"]:
            print("fleet run: DEGRADED: not every follower held its slot throughout (seconds per mode): "
                  + "; ".join(f"{vid} {summary['vehicles'][vid]['health_s']}" for vid in summary["not_nominal"]),
                  file=sys.stderr)
        if summary["faulted"]:
            print("fleet run: DEGRADED: vehicles under a bridge fault (seconds): "
                  + ", ".join(f"{vid} {summary['vehicles'][vid]['faulted_s']:g}" for vid in summary["faulted"]),
                  file=sys.stderr)
        if summary["lost"]:
            print("fleet run: DEGRADED: vehicles lost and restarted: "
                  + ", ".join(f"{vid} {n} time{'s' * (n > 1)}" for vid, n in summary["lost"].items()),
                  file=sys.stderr)
        return DEGRADED_EXIT
    return 0
