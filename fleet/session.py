"""Zenoh sessions: the embedded router the supervisor hosts by default, the clients every vehicle opens, or a
user's own configuration file (for a ``zenohd`` or a router on another machine).

Facts behind the defaults (Zenoh's documentation, docs/references.md, and measurements here): client mode
through one router is the cheapest topology on a small machine; multicast scouting is off everywhere and endpoints
are explicit. The lease is Zenoh's 10 s: a 2 s lease lets a vehicle of a 48-follower fleet on 2 cores be declared
gone while it merely waits for a core (a vehicle process that exits is noticed at once anyway, by the launcher).
Shared memory is off: no message of ours is large enough to gain from it, and its two watchdog threads in every
process cost a 48-follower fleet in lockstep about a quarter of its speed (real-time factor 8.4 with it, 10.5 to
11.0 without, back to back).
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import zenoh

LEASE_MS = 10000


class SessionError(RuntimeError):
    """A Zenoh session that cannot be opened; the message says which endpoint or file and why."""


def free_loopback_endpoint() -> str:
    """A TCP endpoint on 127.0.0.1 with a port the OS just reported free."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def _base(mode: str) -> dict:
    return {"mode": mode, "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tx": {"lease": LEASE_MS}},
                          "shared_memory": {"enabled": False}}}


def merged(base: dict, extra: dict) -> dict:
    """``base`` with ``extra``'s entries laid over it, nested tables merged (credentials, TLS, access control)."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def router_config(listen: str | list[str], extra: dict | None = None, connect: list[str] = ()) -> zenoh.Config:
    """A router listening on ``listen`` (and linked to the routers at ``connect``); ``extra``: the secure
    profile's parts (fleet/security.py, fleet/certs.py)."""
    endpoints = [listen] if isinstance(listen, str) else list(listen)
    conf = _base("router")
    conf["listen"] = {"endpoints": endpoints}
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
    return _from_json(merged(conf, extra or {}), f"listen endpoint {', '.join(map(repr, endpoints))}")


def client_config(connect: str, extra: dict | None = None, wait: bool = False) -> zenoh.Config:
    """A client of the router at ``connect``; ``extra``: its login or certificate (fleet/security.py). ``wait``:
    opening waits until the router is there (a vehicle started before its router, or restarted while its router
    restarts or its link is cut) rather than failing at once."""
    conf = _base("client")
    conf["connect"] = {"endpoints": [connect], **({"timeout_ms": -1} if wait else {})}
    return _from_json(merged(conf, extra or {}), f"connect endpoint {connect!r}")


def _from_json(conf: dict, what: str) -> zenoh.Config:
    try:
        return zenoh.Config.from_json5(json.dumps(conf))
    except Exception as exc:  # zenoh raises its own ZError for an endpoint it cannot parse
        raise SessionError(f"{what}: not a Zenoh endpoint such as tcp/127.0.0.1:7447 ({exc})") from None


def file_config(path: str | Path) -> zenoh.Config:
    try:
        return zenoh.Config.from_file(str(path))
    except Exception as exc:  # zenoh raises its own ZError for unreadable or invalid files
        raise SessionError(f"{path}: not a usable Zenoh configuration ({exc})") from None


def open_session(config: zenoh.Config, what: str) -> zenoh.Session:
    """Open a session, turning Zenoh's error into one that names what we tried to reach."""
    try:
        return zenoh.open(config)
    except Exception as exc:
        raise SessionError(f"cannot open the Zenoh session for {what}: {exc}") from None
