"""``fleet router``: a router of a fleet on its own (a ship's, or one per machine), as a ``zenohd`` would be, with
the fleet's access-control policy and TLS with client certificates (fleet/profile.py). It links to the routers
given with ``--connect`` (and they to it), and runs until SIGINT or SIGTERM."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

from fleet.profile import run_profile
from fleet.security import router_identity
from fleet.session import open_session, router_config
from vehicles.scenario import load_scenario_file


def serve_router(scenario_path: Path, name: str, listen: list[str], connect: list[str], certs: Path | None,
                 insecure: bool) -> int:
    if certs is None and not insecure:
        print("fleet router: give --certs DIR (the fleet's certificates) or --insecure: a router on its own "
              "shares no run's passwords", file=sys.stderr)
        return 2
    scenario, _ = load_scenario_file(scenario_path)
    identity = router_identity(name)
    profile = run_profile([v.id for v in scenario.vehicles], scenario.leader.id, scenario.fleet,
                          [*listen, *connect], Path("."), insecure, certs, identity if certs else None)
    done = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: done.set())
    with open_session(router_config(listen, profile.router_extra, connect), f"router {identity}"):
        print(f"fleet router: {identity} ({profile.kind}) on {', '.join(listen)}"
              + (f", linked to {', '.join(connect)}" if connect else ""), file=sys.stderr, flush=True)
        while not done.wait(0.5):
            pass
    return 0
