"""The ``fleet`` command: run a fleet, run its parts one by one, or change a running fleet's formation."""

from __future__ import annotations

import argparse
import importlib.util
import logging
import math
import shlex
import sys
import tomllib
from pathlib import Path

from fleet import resources

CLOCK_HELP = ("lockstep (deterministic, as fast as the machine allows) or realtime (ticks on the wall clock); "
              "default: the scenario's clock, lockstep when it names none")


def _duration(text: str) -> float:
    """--duration: a finite number of simulated seconds > 0 (argparse says what is wrong otherwise)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text!r}")
    return value


def _scenario(text: str) -> Path:
    """A scenario argument: a TOML file, or the name of a shipped one (``case1``, ``pool``: fleet/resources.py)."""
    try:
        return resources.scenario(text)
    except LookupError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _zenoh_config(text: str) -> Path:
    """--zenoh-config: a JSON5 file, or the name of a shipped one (``router``, ``client``)."""
    try:
        return resources.zenoh_config(text)
    except LookupError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _fleet_name(text: str) -> str:
    """--fleet: a name that can stand in a Zenoh key (as a scenario's fleet)."""
    from fleet import keys

    try:
        return keys.check_id(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _session_args(p: argparse.ArgumentParser, listen: bool = False, login: bool = True) -> None:
    p.add_argument("--connect", metavar="ENDPOINT", help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-config", type=_zenoh_config, metavar="FILE",
                   help="a Zenoh JSON5 configuration file, or a shipped one: " + ", ".join(resources.zenoh_configs()))
    p.add_argument("--certs", type=Path, metavar="DIR",
                   help="the fleet's certificates (fleet certs): TLS with client certificates, needed beyond loopback")
    p.add_argument("--insecure", action="store_true",
                   help="no authentication and no access control (a run records the choice in its summary)")
    if login:
        p.add_argument("--credentials", type=Path, metavar="FILE",
                       help="this identity's login, from a run's OUT/credentials/ (loopback)")
    if listen:
        p.add_argument("--listen", metavar="ENDPOINT", help="host the router here (default: a free loopback port)")
        p.add_argument("--router-name", type=_fleet_name, metavar="NAME",
                       help="with --certs: the hosted router's identity (its certificate router-NAME)")


def _vehicle_endpoint(text: str) -> tuple[str, str]:
    """--vehicle-connect ID=ENDPOINT."""
    vid, sep, endpoint = text.partition("=")
    if not sep or not vid or not endpoint:
        raise argparse.ArgumentTypeError(f"expected ID=ENDPOINT, got {text!r}")
    return vid, endpoint


def _router_hosts(text: str) -> tuple[str, list[str]]:
    """--router NAME=HOST[,HOST...]."""
    name, sep, hosts = text.partition("=")
    if not sep or not hosts:
        raise argparse.ArgumentTypeError(f"expected NAME=HOST[,HOST...], got {text!r}")
    return _fleet_name(name), [h for h in hosts.split(",") if h]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fleet", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario: the supervisor and one OS process per vehicle")
    run.add_argument("scenario", type=_scenario,
                     help="a TOML file, or a shipped scenario: " + ", ".join(resources.scenarios()))
    demo = sub.add_parser("demo", help=f"run the paper's case 1 (the shipped {resources.DEMO}.toml) with the "
                                       "embedded router")
    for p in (run, demo):
        p.add_argument("--out", type=Path, help="output directory (default runs/<scenario>-<time>)")
        p.add_argument("--clock", choices=("lockstep", "realtime"), default=None, help=CLOCK_HELP)
        p.add_argument("--duration", type=_duration, help="simulated seconds (default: the scenario's)")
        p.add_argument("--no-plans", action="store_true", help="do not log plans (smaller logs)")
        p.add_argument("--plan-every", type=int, default=1, metavar="N", help="log every N-th plan of each vehicle")
        p.add_argument("--spawn", choices=("fork", "exec"), default="fork",
                       help="fork vehicles from the warmed-up launcher (default) or start fresh interpreters")
        p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None)
        p.add_argument("--log-limit-mb", type=float, default=2048.0, metavar="MIB",
                       help="MiB of log past which only states are logged (default 2048)")
        p.add_argument("--restarts", type=int, default=3, metavar="N",
                       help="restarts of a lost vehicle before it fails the run (default 3; 0: none)")
        p.add_argument("--restart-backoff", type=float, default=0.5, metavar="S",
                       help="s before a vehicle's first restart, doubling with each (default 0.5)")
        p.add_argument("--vehicle-connect", type=_vehicle_endpoint, action="append", default=[],
                       metavar="ID=ENDPOINT", help="the router vehicle ID connects to (default: the supervisor's)")
        p.add_argument("--vehicle-prefix", metavar="COMMAND",
                       help="start each vehicle through COMMAND, {id} replaced (e.g. 'ip netns exec auv-{id}')")
        _session_args(p, listen=True, login=False)

    veh = sub.add_parser("vehicle", help="one vehicle's process (the launcher starts these)")
    veh.add_argument("scenario", type=_scenario)
    veh.add_argument("--id", required=True)
    veh.add_argument("--clock", choices=("lockstep", "realtime"), default=None, help=CLOCK_HELP)
    veh.add_argument("--run", help="the run's id (the launcher's; default: the first of this scenario heard)")
    veh.add_argument("--resume", type=Path, metavar="FILE",
                     help="take over the vehicle where a lost process left it (the launcher's restart record)")
    _session_args(veh)

    sup = sub.add_parser("supervisor", help="the supervisor alone (vehicles started elsewhere)")
    sup.add_argument("scenario", type=_scenario)
    sup.add_argument("--out", type=Path, default=Path("."))
    sup.add_argument("--clock", choices=("lockstep", "realtime"), default=None, help=CLOCK_HELP)
    sup.add_argument("--duration", type=_duration)
    _session_args(sup, listen=True)

    certs = sub.add_parser("certs", help="make a fleet's CA and its certificates (TLS beyond loopback)")
    certs.add_argument("folder", type=Path, help="where to write them (a CA already there is kept)")
    certs.add_argument("scenario", type=_scenario, help="the scenario whose vehicles get one each")
    certs.add_argument("--router", type=_router_hosts, action="append", default=[], metavar="NAME=HOST[,HOST]",
                       help="a router's certificate, for the addresses it is reached at")
    certs.add_argument("--days", type=int, default=365, help="validity in days (default 365)")

    router = sub.add_parser("router", help="a router of a fleet (a ship's), with the fleet's access-control policy")
    router.add_argument("scenario", type=_scenario)
    router.add_argument("--name", required=True, type=_fleet_name, help="its identity: router-NAME")
    router.add_argument("--listen", action="append", required=True, metavar="ENDPOINT")
    router.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="another router")
    router.add_argument("--certs", type=Path, metavar="DIR", help="the fleet's certificates (fleet certs)")
    router.add_argument("--insecure", action="store_true", help="no authentication and no access control")

    sub.add_parser("report", help="measure a run from its log: errors, constraints, separation, solve times, figures",
                   add_help=False)
    sub.add_parser("bench", help="scale benchmark: real fleets of N followers, and the centralised baseline",
                   add_help=False)
    sub.add_parser("identify", help="fit a BlueROV2's model to its logged run (an excitation run): the file a "
                   "scenario's model_params takes", add_help=False)
    sub.add_parser("seeds", help="a scenario flown in process over many seeds, measured on the true states",
                   add_help=False)

    form = sub.add_parser("formation", help="change a running fleet's formation (the leader checks it)")
    form.add_argument("file", type=Path, help="a TOML file with a [formation] table, as in a scenario")
    form.add_argument("--fleet", required=True, type=_fleet_name)
    _session_args(form)  # as the operator: --credentials OUT/credentials/operator.json, or --certs DIR
    return parser


def _config(args: argparse.Namespace, what: str, identity: str, wait: bool = False):
    """A client's configuration from its options: the user's file, or ``--connect`` with the login of ``identity``
    (fleet/profile.py: --credentials, --certs or --insecure); ``wait``: for the router to be there."""
    from fleet.profile import client_parts
    from fleet.session import client_config, file_config

    if args.zenoh_config is not None:
        return file_config(args.zenoh_config)
    if args.connect:
        return client_config(args.connect, client_parts(getattr(args, "credentials", None), args.certs, identity,
                                                        args.insecure), wait=wait)
    raise SystemExit(f"fleet {what}: give --connect ENDPOINT or --zenoh-config FILE")


def _vehicle(args: argparse.Namespace) -> int:
    import json
    import re

    from fleet.identity import Identity, fingerprint
    from fleet.nodes.vehicle import Resume
    from fleet.vehicle import VehicleOptions, serve
    from vehicles.scenario import load_scenario_file

    scenario, text = load_scenario_file(args.scenario)
    scenario.vehicle(args.id)  # a clear KeyError message if the id is not in the scenario
    resume = None
    if args.resume is not None:
        try:
            resume = Resume.from_record(json.loads(args.resume.read_text()))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"fleet vehicle: --resume {args.resume}: not a restart record ({exc})", file=sys.stderr)
            return 2
    if args.run is not None and not re.fullmatch(r"[0-9a-f]{8,32}", args.run):
        print(f"fleet vehicle: --run {args.run!r}: expected 8 to 32 hexadecimal digits", file=sys.stderr)
        return 2
    options = VehicleOptions(clock=args.clock or scenario.clock, identity=Identity(args.run, fingerprint(text)),
                             resume=resume)
    from fleet.security import vehicle_identity

    return serve(scenario, args.id, _config(args, "vehicle", vehicle_identity(args.id), wait=True), options)


def _supervisor(args: argparse.Namespace) -> int:
    import signal

    from fleet.profile import run_profile
    from fleet.security import SUPERVISOR, router_identity
    from fleet.session import free_loopback_endpoint, open_session, router_config
    from fleet.supervisor import DEGRADED_EXIT, FleetError, Supervisor, SupervisorOptions
    from vehicles.scenario import load_scenario_file

    scenario, text = load_scenario_file(args.scenario)
    if not (args.zenoh_config or args.connect or args.listen):
        args.listen = free_loopback_endpoint()
    if args.listen:  # hosting the router: the run's profile (fresh credentials in OUT/credentials on loopback)
        profile = run_profile([v.id for v in scenario.vehicles], scenario.leader.id, scenario.fleet, [args.listen],
                              args.out / "credentials", args.insecure, args.certs,
                              router_identity(args.router_name) if args.router_name else None)
        config = router_config(args.listen, profile.router_extra)
        kind = profile.kind
    else:
        config, kind = _config(args, "supervisor", SUPERVISOR), "client"
    print(f"fleet supervisor: {scenario.name}, fleet {scenario.fleet}"
          + (f", router on {args.listen} ({kind})" if args.listen else ""), file=sys.stderr, flush=True)
    session = open_session(config, "the supervisor")
    try:
        supervisor = Supervisor(scenario, text, args.out, session,
                                SupervisorOptions(clock=args.clock or scenario.clock))
    except FleetError as exc:
        session.close()
        print(f"fleet supervisor: {exc}", file=sys.stderr)
        return 2
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: supervisor.stop_requested.set())
    try:
        summary = supervisor.run(args.duration)
    finally:
        supervisor.close()
        session.close()
    print(f"fleet supervisor: {summary['outcome']}" + (f": {summary['error']}" if summary["error"] else ""),
          file=sys.stderr)
    return {"completed": 0, "interrupted": 130, "degraded": DEGRADED_EXIT}.get(summary["outcome"], 1)


def _formation(args: argparse.Namespace) -> int:
    from fleet import keys
    from fleet.messages import MessageError, encode_formation_request
    from fleet.session import open_session
    from vehicles.formation import FormationSchedule, ScheduleError

    try:
        data = tomllib.loads(args.file.read_text())
        schedule = FormationSchedule.from_dict(data["formation"])
        request = encode_formation_request(schedule, "cli")  # the message's own checks (ids that fit in a key)
    except (OSError, tomllib.TOMLDecodeError, KeyError, ScheduleError, MessageError) as exc:
        print(f"fleet formation: {args.file}: expected a [formation] table with phases: {exc}", file=sys.stderr)
        return 2
    from fleet.security import OPERATOR

    session = open_session(_config(args, "formation", OPERATOR), "the formation request")
    try:
        session.put(keys.formation_request(args.fleet), request)
    finally:
        session.close()
    print(f"fleet formation: sent to fleet {args.fleet}; the leader checks it and republishes the schedule",
          file=sys.stderr)
    return 0


def _certs(args: argparse.Namespace) -> int:
    from fleet.certs import make_certs
    from fleet.security import identities
    from vehicles.scenario import load_scenario_file

    scenario, _ = load_scenario_file(args.scenario)
    written = make_certs(args.folder, identities([v.id for v in scenario.vehicles]), dict(args.router),
                         days=args.days)
    print(f"fleet certs: {len(written)} certificates and the CA in {args.folder} (keep ca.key with whoever makes "
          "certificates; give each process its own .pem and .key with ca.pem)", file=sys.stderr)
    return 0


def _missing(extra: str, modules: tuple[str, ...], what: str) -> bool:
    """Say which extra to install when a command needs packages that are not installed (before any work)."""
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        print(f"fleet {what} needs {', '.join(missing)}: pip install 'auvfleet[{extra}]' "
              f"(in a clone: pip install -e '.[{extra}]')", file=sys.stderr)
    return bool(missing)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    from vehicles.process import prepare

    prepare()  # before numpy and numba load: every fleet process, and the vehicles it starts, is set up here
    if argv[:1] == ["report"]:  # the report has its own options (fleet report --help)
        if not {"--no-figures", "-h", "--help"} & set(argv) and _missing("report", ("matplotlib",), "report"):
            return 2
        from fleet.report.cli import main as report_main

        return report_main(argv[1:])
    if argv[:1] == ["bench"]:  # so has the scale benchmark (fleet bench --help)
        if _missing("bench", ("psutil", "threadpoolctl"), "bench"):
            return 2
        from fleet.bench import main as bench_main

        return bench_main(argv[1:])
    if argv[:1] == ["identify"]:  # and the identification (fleet identify --help)
        needs = ("scipy",) if "--no-figure" in argv else ("scipy", "matplotlib")
        if not {"-h", "--help"} & set(argv) and _missing("identify", needs, "identify"):
            return 2
        from fleet.identify import main as identify_main

        return identify_main(argv[1:])
    if argv[:1] == ["seeds"]:  # and the seeds table (fleet seeds --help)
        from fleet.seeds import main as seeds_main

        return seeds_main(argv[1:])
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from fleet.security import SecurityError
    from fleet.session import SessionError
    from vehicles.scenario import ScenarioError

    try:
        if args.command in ("run", "demo"):
            from fleet.launcher import RunOptions, run_fleet

            scenario = resources.scenario(resources.DEMO) if args.command == "demo" else args.scenario
            return run_fleet(scenario, RunOptions(out_dir=args.out, clock=args.clock, duration=args.duration,
                                                  zenoh_config=args.zenoh_config, connect=args.connect,
                                                  listen=args.listen,
                                                  log_plans=not args.no_plans, plan_log_every=args.plan_every,
                                                  spawn=args.spawn, progress=args.progress,
                                                  restarts=args.restarts, restart_backoff_s=args.restart_backoff,
                                                  log_limit_mb=args.log_limit_mb, insecure=args.insecure,
                                                  certs=args.certs, router_name=args.router_name,
                                                  vehicle_connect=dict(args.vehicle_connect),
                                                  vehicle_prefix=shlex.split(args.vehicle_prefix or "")))
        if args.command == "vehicle":
            return _vehicle(args)
        if args.command == "supervisor":
            return _supervisor(args)
        if args.command == "certs":
            return _certs(args)
        if args.command == "router":
            from fleet.router import serve_router

            return serve_router(args.scenario, args.name, args.listen, args.connect, args.certs, args.insecure)
        return _formation(args)
    except (ScenarioError, SessionError, SecurityError, KeyError) as exc:
        print(f"fleet {args.command}: {exc}", file=sys.stderr)
        return 2
