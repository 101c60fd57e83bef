"""The Zenoh key space of a fleet, in one place so that no process spells a key by hand.

    fleet/<fleet>/auv/<id>/{tick,plan}                  what a vehicle publishes each tick
    fleet/<fleet>/auv/<id>/{state,cmd,status}          the parts of a tick, each logged on its own topic (and
                                                       accepted by the supervisor when sent on their own)
    fleet/<fleet>/auv/<id>/{health,nav}                a monitored or navigating follower's parts of a tick,
                                                       logged on their own topics
    fleet/<fleet>/formation                            the schedule in force (published by the leader)
    fleet/<fleet>/formation/request                    a user asks the leader to change the schedule
    fleet/<fleet>/clock                                simulation ticks, with every vehicle's environment
    fleet/<fleet>/control                              supervisor -> vehicles ("stop")
    fleet/<fleet>/alive/<id>                           liveliness tokens (no payload)

Fleet and vehicle ids are 1-64 characters of ``[A-Za-z0-9_-]``: Zenoh gives ``* $ / ? #`` meaning inside a key,
so an id holding one would silently widen or break a subscription.
"""

from __future__ import annotations

import functools
import re
from typing import Callable

from vehicles.schema import ID_PATTERN  # the one id rule: a scenario's ids are checked by it at load

ROOT = "fleet"
VEHICLE_KINDS = ("state", "plan", "cmd", "status", "health", "nav", "tick", "packet")
FLEET_KINDS = {"formation": ("formation",), "formation_request": ("formation", "request"),
               "clock": ("clock",), "control": ("control",), "heartbeat": ("heartbeat",),
               "event": ("event",), "link": ("link",)}
_ID = re.compile(ID_PATTERN)


def valid_id(value: object) -> bool:
    """Whether ``value`` is a valid fleet or vehicle id (``check_id`` says what is wrong with one that is not)."""
    return isinstance(value, str) and _ID.fullmatch(value) is not None


def check_id(value: object, what: str = "vehicle id") -> str:
    """Return a valid fleet or vehicle id, or raise ValueError saying what is wrong with it."""
    if not isinstance(value, str):
        raise ValueError(f"{what} must be a string, got {type(value).__name__} {value!r}")
    if valid_id(value):
        return value
    if not value:
        raise ValueError(f"{what} must not be empty")
    if len(value) > 64:
        raise ValueError(f"{what} {value[:20]!r}...: at most 64 characters, got {len(value)}")
    bad = sorted({c for c in value if not re.fullmatch("[A-Za-z0-9_-]", c)})
    raise ValueError(f"{what} {value!r}: only letters, digits, '_' and '-' are allowed, not {''.join(bad)!r}")


def _fleet(fleet: str) -> str:
    return f"{ROOT}/{check_id(fleet, 'fleet id')}"


def vehicle_key(fleet: str, vid: str, kind: str) -> str:
    """``fleet/<fleet>/auv/<id>/<kind>`` for one of VEHICLE_KINDS."""
    if kind not in VEHICLE_KINDS:
        raise ValueError(f"unknown per-vehicle kind {kind!r}; known: {VEHICLE_KINDS}")
    return f"{_fleet(fleet)}/auv/{check_id(vid)}/{kind}"


def _per_vehicle(kind: str) -> Callable[[str, str], str]:
    def key(fleet: str, vid: str) -> str:
        return vehicle_key(fleet, vid, kind)
    key.__name__ = key.__qualname__ = kind
    key.__doc__ = f"``fleet/<fleet>/auv/<id>/{kind}``"
    return key


state = _per_vehicle("state")
plan = _per_vehicle("plan")
cmd = _per_vehicle("cmd")
status = _per_vehicle("status")
health = _per_vehicle("health")
nav = _per_vehicle("nav")
tick = _per_vehicle("tick")
packet = _per_vehicle("packet")  # in the log only: an acoustic packet travels to the water inside its tick


def any_vehicle(fleet: str, kind: str) -> str:
    """``fleet/<fleet>/auv/*/<kind>``: one subscription for a kind from every vehicle (logger, supervisor)."""
    if kind not in VEHICLE_KINDS:
        raise ValueError(f"unknown per-vehicle kind {kind!r}; known: {VEHICLE_KINDS}")
    return f"{_fleet(fleet)}/auv/*/{kind}"


def formation(fleet: str) -> str:
    return f"{_fleet(fleet)}/formation"


def formation_request(fleet: str) -> str:
    return f"{_fleet(fleet)}/formation/request"


def clock(fleet: str) -> str:
    return f"{_fleet(fleet)}/clock"


def control(fleet: str) -> str:
    return f"{_fleet(fleet)}/control"


def heartbeat(fleet: str) -> str:
    return f"{_fleet(fleet)}/heartbeat"


def event(fleet: str) -> str:
    return f"{_fleet(fleet)}/event"


def link(fleet: str) -> str:
    """In the log only: the supervisor's record of each acoustic packet to each recipient (vehicles/link.py)."""
    return f"{_fleet(fleet)}/link"


def alive(fleet: str, vid: str, instance: str | None = None) -> str:
    """``fleet/<fleet>/alive/<id>``, or with a vehicle process's instance (fleet/identity.py) ``.../<id>/<instance>``:
    then a second process with the same id, leaving, withdraws its own token and not the flying one's."""
    key = f"{_fleet(fleet)}/alive/{check_id(vid)}"
    return key if instance is None else f"{key}/{check_id(instance, 'instance')}"


def alive_pattern(fleet: str) -> str:
    """``fleet/<fleet>/alive/**``: what a liveliness monitor subscribes to."""
    return f"{_fleet(fleet)}/alive/**"


def alive_of(key: str) -> tuple[str, str | None]:
    """(vehicle id, instance or None) of a liveliness token's key."""
    parts = key.split("/")
    return (parts[3], parts[4] if len(parts) > 4 else None) if len(parts) > 3 else ("", None)


def all_keys(fleet: str) -> str:
    return f"{_fleet(fleet)}/**"


@functools.lru_cache(maxsize=4096)  # a fleet has a bounded set of keys, and every received sample is parsed
def parse(key: str) -> tuple[str, str, str | None]:
    """Map a concrete key back to ``(fleet, kind, vehicle id or None)``; ValueError for keys outside the space.

    ``kind`` is a message kind (``state`` ... ``control``, ``formation_request``) or ``alive``.
    """
    if not isinstance(key, str):
        raise ValueError(f"key must be a string, got {type(key).__name__}")
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"key {key!r} is outside the fleet key space (expected 'fleet/<fleet>/...')")
    fleet, rest = parts[1], tuple(parts[2:])
    try:
        check_id(fleet, "fleet id")
        if len(rest) == 3 and rest[0] == "auv" and rest[2] in VEHICLE_KINDS:
            return fleet, rest[2], check_id(rest[1])
        if len(rest) in (2, 3) and rest[0] == "alive":
            return fleet, "alive", check_id(rest[1])
    except ValueError as exc:
        raise ValueError(f"key {key!r}: {exc}") from None
    for kind, tail in FLEET_KINDS.items():
        if rest == tail:
            return fleet, kind, None
    raise ValueError(f"key {key!r} is not a fleet message key; expected fleet/<fleet>/ followed by "
                     f"auv/<id>/{{{','.join(VEHICLE_KINDS)}}}, alive/<id>, "
                     + ", ".join("/".join(t) for t in FLEET_KINDS.values()))
