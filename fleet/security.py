"""Who may say what on a fleet's router: the identities of a run, their credentials, and the access-control policy.

Every process of a fleet connects as one identity: ``supervisor``, ``vehicle-<id>`` for each vehicle, ``operator``
for a person's commands (``fleet formation``) and ``router-<name>`` for a router linked to others. The router (the
supervisor's embedded one, or any router of the fleet) lets each identity publish only what its role publishes and
subscribe only to what its role reads; everything else is denied. Each may learn of the subscriptions under
``fleet/<f>/**`` (their key expressions, no data): a Zenoh publisher sends only towards a subscriber it knows of,
and the supervisor's one subscription ``fleet/<f>/**`` is what every vehicle sends to.

    vehicle-<id>   puts  fleet/<f>/auv/<id>/*, the leader also fleet/<f>/formation; its token fleet/<f>/alive/<id>/*
                   reads the clock, control, heartbeat, plans (auv/*/plan), the formation (followers) or formation
                   requests (the leader), and the supervisor's liveliness
    supervisor     puts  clock, control, heartbeat; its token alive/supervisor; reads fleet/<f>/** and every token
    operator       puts  fleet/<f>/formation/request, nothing else; reads nothing
    router-<name>  everything under fleet/<f>/** (routers forward for each other; each enforces its own clients)

On loopback the identities authenticate with a user name and password made for the run (``new_credentials``); beyond
loopback with TLS client certificates signed by the fleet's CA (fleet/certs.py), the certificate's common name
being the identity. Zenoh applies the policy to the faces of remote sessions: the supervisor's own session, when it
is the router, is not filtered (and needs no rule).
"""

from __future__ import annotations

import ipaddress
import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from fleet import keys

SUPERVISOR = "supervisor"
OPERATOR = "operator"
ROUTER_PREFIX = "router-"
VEHICLE_PREFIX = "vehicle-"
DICTIONARY = "passwords.txt"  # the router's user:password lines, in a run's credentials folder
Subject = Literal["usernames", "cert_common_names"]
_SEND = ["put", "delete"]
_LIVELINESS_READ = ["declare_liveliness_subscriber", "liveliness_query"]


class SecurityError(ValueError):
    """Credentials or certificates that cannot be used; the message says which file and why."""


def vehicle_identity(vid: str) -> str:
    return VEHICLE_PREFIX + keys.check_id(vid)


def router_identity(name: str) -> str:
    return ROUTER_PREFIX + keys.check_id(name, "router name")


def identities(vehicle_ids: list[str]) -> list[str]:
    """Every identity of a fleet with these vehicles (routers aside)."""
    return [SUPERVISOR, OPERATOR, *(vehicle_identity(v) for v in vehicle_ids)]


def is_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (``tcp/127.0.0.1:7447``, ``tls/[::1]:7447``) is on this host's loopback only."""
    try:
        address = endpoint.split("/", 1)[1].split("#", 1)[0]
        host = address.rsplit(":", 1)[0].strip("[]")
    except IndexError:
        return False
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _rule(rid: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict:
    return {"id": rid, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": key_exprs}


def acl(fleet: str, vehicle_ids: list[str], leader: str, routers: list[str] = (),
        subject: Subject = "usernames") -> dict:
    """Zenoh's ``access_control`` section for a fleet: default deny, one policy per identity (module docstring).
    ``subject``: how the router knows an identity, by its user name or its certificate's common name."""
    f = f"{keys.ROOT}/{keys.check_id(fleet, 'fleet id')}"
    if leader not in vehicle_ids:
        raise ValueError(f"leader {leader!r} is not one of the vehicles {vehicle_ids}")
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []

    def grant(name: str, own: list[dict]) -> None:
        if not name.startswith(ROUTER_PREFIX):  # a publisher sends only where it knows of a subscriber (below)
            own = [*own, _rule(f"{name}-matching", ["declare_subscriber"], "egress", [f"{f}/**"])]
        rules.extend(own)
        subjects.append({"id": name, subject: [name]})
        policies.append({"id": name, "subjects": [name], "rules": [r["id"] for r in own]})

    fleet_reads = [f"{f}/clock", f"{f}/control", f"{f}/heartbeat", f"{f}/auv/*/plan"]
    for vid in vehicle_ids:
        name = vehicle_identity(vid)
        leads = vid == leader
        sends = [f"{f}/auv/{vid}/*"] + ([f"{f}/formation"] if leads else [])
        reads = fleet_reads + [f"{f}/formation/request" if leads else f"{f}/formation"]
        tokens = [f"{f}/alive/{vid}", f"{f}/alive/{vid}/*"]
        grant(name, [_rule(f"{name}-send", _SEND, "ingress", sends),
                     _rule(f"{name}-token", ["liveliness_token"], "ingress", tokens),
                     _rule(f"{name}-subscribe", ["declare_subscriber"], "ingress", reads),
                     _rule(f"{name}-receive", _SEND, "egress", reads),
                     _rule(f"{name}-watch", _LIVELINESS_READ, "ingress", [f"{f}/alive/{SUPERVISOR}"]),
                     _rule(f"{name}-watched", ["liveliness_token"], "egress", [f"{f}/alive/{SUPERVISOR}"])])
    grant(SUPERVISOR, [_rule("supervisor-send", _SEND, "ingress", [f"{f}/clock", f"{f}/control", f"{f}/heartbeat"]),
                       _rule("supervisor-token", ["liveliness_token"], "ingress", [f"{f}/alive/{SUPERVISOR}"]),
                       _rule("supervisor-subscribe", ["declare_subscriber"], "ingress", [f"{f}/**"]),
                       _rule("supervisor-receive", _SEND, "egress", [f"{f}/**"]),
                       _rule("supervisor-watch", _LIVELINESS_READ, "ingress", [f"{f}/alive/**"]),
                       _rule("supervisor-watched", ["liveliness_token", "reply"], "egress", [f"{f}/alive/**"])])
    grant(OPERATOR, [_rule("operator-send", ["put"], "ingress", [f"{f}/formation/request"])])
    every = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
             "liveliness_query", "declare_liveliness_subscriber"]
    for name in routers:
        grant(name, [_rule(f"{name}-in", every, "ingress", [f"{f}/**"]),
                     _rule(f"{name}-out", every, "egress", [f"{f}/**"])])
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


# --- loopback: user names and passwords made for the run -----------------------------------------------------------
@dataclass(frozen=True)
class Credentials:
    user: str
    password: str

    def client(self) -> dict:
        """The part of a client's Zenoh configuration that logs it in."""
        return {"transport": {"auth": {"usrpwd": {"user": self.user, "password": self.password}}}}


def new_credentials(names: list[str]) -> dict[str, Credentials]:
    """A fresh random password (128 bits) for each identity."""
    return {name: Credentials(name, secrets.token_hex(16)) for name in names}


def write_credentials(folder: Path, creds: dict[str, Credentials]) -> Path:
    """Each identity's ``<name>.json`` and the router's dictionary in ``folder`` (readable by the owner alone);
    returns the dictionary's path."""
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    for name, c in creds.items():
        _private_write(folder / f"{name}.json", json.dumps({"user": c.user, "password": c.password}) + "\n")
    dictionary = folder / DICTIONARY
    _private_write(dictionary, "".join(f"{c.user}:{c.password}\n" for c in creds.values()))
    return dictionary


def _private_write(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def load_credentials(path: str | Path) -> Credentials:
    """An identity's credentials file (``{"user": ..., "password": ...}``, as ``fleet run`` writes them)."""
    try:
        data = json.loads(Path(path).read_text())
        user, password = data["user"], data["password"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SecurityError(f"{path}: not a credentials file with a user and a password ({exc})") from None
    if not (isinstance(user, str) and isinstance(password, str) and user and password
            and ":" not in user and "\n" not in user + password):
        raise SecurityError(f"{path}: the user and password must be non-empty strings (no ':' in the user)")
    return Credentials(user, password)


def router_usrpwd(dictionary: Path, own: Credentials) -> dict:
    """The part of a router's configuration that requires every client to log in (``own``: its login to other
    routers)."""
    return {"transport": {"auth": {"usrpwd": {"user": own.user, "password": own.password,
                                              "dictionary_file": str(dictionary)}}}}
