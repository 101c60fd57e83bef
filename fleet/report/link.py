"""An acoustic link as the log shows it: its packets by sender and recipient, their delays, and per follower the
age of the leader's information over the run and the changes of its health mode.

Read from the log's ``link`` topic (one message per packet per recipient, vehicles/link.py and the supervisor's
water), the vehicles' ``packet`` topics (the packets as sent) and the followers' ``health`` topics. A follower uses a
packet delivered at time t from its first control tick at or after t, never at the tick the packet was sent in, and
knows the leader's start state (sent at t = 0) from the scenario. docs/report.md, "Acoustic link", defines every
number.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from fleet.report.navigation import HealthData, valid_rows
from vehicles.metrics import finite_number, finite_or_none, percentiles

OUTCOMES = ("delivered", "lost", "silenced")
TIME_TOLERANCE_S = 1e-6  # a packet arriving this close after a tick is there at it (float noise of the times)
DEFAULT_TIMEOUT_S, DEFAULT_LOST_S = 20.0, 60.0  # vehicles.link.LinkConfig's leader_timeout_s, leader_lost_s


def _id(value: Any) -> str | None:
    return value if isinstance(value, str) and value else None


LINK_FIELDS = {"t": finite_number, "sender": _id, "to": _id, "sent_t": finite_number,
               "outcome": lambda v: v if v in OUTCOMES else None, "delay_s": finite_number}


@dataclass
class LinkData:
    """The link's messages that parse, as arrays in log order: one row per packet per recipient."""

    t: np.ndarray  # arrival time (or when a lost or silenced packet would have arrived), s
    sender: np.ndarray  # (n,) of str
    to: np.ndarray  # (n,) of str
    sent_t: np.ndarray  # the time of the state the packet carries, s
    outcome: np.ndarray  # (n,) of str, each one of OUTCOMES
    delay_s: np.ndarray


@dataclass
class LeaderAge:
    """A follower's ticks and the age of the leader's information at each, with the leader's packets to it that
    did not arrive (for the figure)."""

    t: np.ndarray
    age: np.ndarray
    lost_t: np.ndarray  # when each lost packet would have arrived
    silenced_t: np.ndarray  # likewise, each packet sent while the leader's modem was silenced


def link_data(msgs: Sequence[Any], topic: str, warnings: list[str]) -> LinkData:
    """The link messages whose fields are what this runtime writes; the others are counted in one warning."""
    rows = valid_rows(msgs, LINK_FIELDS, topic, warnings, "the link's counts and ages are of the rest")

    def column(name: str, dtype: Any) -> np.ndarray:
        return np.array([r[name] for r in rows], dtype=dtype)
    return LinkData(column("t", float), column("sender", object), column("to", object), column("sent_t", float),
                    column("outcome", object), column("delay_s", float))


def leader_info_age(ticks: np.ndarray, arrival_t: np.ndarray, sent_t: np.ndarray) -> np.ndarray:
    """At each tick t, t less the sent time of the newest packet usable by then (the start state, sent at 0, before
    any).

    ``arrival_t``, ``sent_t``: the delivered packets. One is usable at t when it arrived at or before t and was not
    sent at t itself (a packet is used at the first tick after the one it was sent in, even with no delay), i.e.
    from max(arrival, sent + 2 tolerance)."""
    ticks = np.asarray(ticks, dtype=float)
    sent = np.concatenate([[0.0], np.asarray(sent_t, dtype=float)])
    usable = np.concatenate([[-np.inf], np.maximum(np.asarray(arrival_t, dtype=float),
                                                   sent[1:] + 2 * TIME_TOLERANCE_S)])
    order = np.argsort(usable, kind="stable")
    newest = np.maximum.accumulate(sent[order])
    index = np.searchsorted(usable[order], ticks + TIME_TOLERANCE_S, side="right")  # >= 1: the start state
    return ticks - newest[index - 1]


def pair_counts(d: LinkData, sent: Mapping[str, int]) -> dict[str, Any]:
    """Per sender (with the packets it sent, from its packet topic), per recipient: the count of each outcome, the
    total and the delivered fraction of the total."""
    out: dict[str, Any] = {}
    for sender in sorted(set(d.sender) | set(sent)):
        mine = d.sender == sender
        by_recipient = {}
        for to in sorted(set(d.to[mine])):
            outcomes = d.outcome[mine & (d.to == to)]
            counts = {o: int(np.sum(outcomes == o)) for o in OUTCOMES}
            by_recipient[to] = {**counts, "total": len(outcomes),
                                "delivered_fraction": counts["delivered"] / len(outcomes)}
        out[sender] = {"sent": sent.get(sender), "to": by_recipient}
    return out


def age_stats(a: LeaderAge, timeout_s: float, lost_s: float, ts: float) -> dict[str, Any]:
    """The age's largest value and when, p50 and p95 over the follower's ticks, and the seconds it was above each
    threshold (each tick stands for one control period ``ts``, as the health seconds count)."""
    if not len(a.t):
        return {"samples": 0, "max_s": None, "t_max_s": None, "p50_s": None, "p95_s": None,
                "above_timeout_s": 0.0, "above_lost_s": 0.0}
    worst = int(np.argmax(a.age))
    return {"samples": len(a.t), "max_s": finite_or_none(a.age[worst]), "t_max_s": finite_or_none(a.t[worst]),
            "p50_s": finite_or_none(np.percentile(a.age, 50)), "p95_s": finite_or_none(np.percentile(a.age, 95)),
            "above_timeout_s": float(np.sum(a.age > timeout_s) * ts),
            "above_lost_s": float(np.sum(a.age > lost_s) * ts)}


def transitions(h: HealthData) -> list[dict[str, Any]]:
    """Each change of a follower's health mode, from nominal at the start: its time, the modes and the causes
    standing at the change."""
    out: list[dict[str, Any]] = []
    before = "nominal"
    for t, mode, causes in zip(h.t, h.mode, h.causes):
        if mode != before:
            out.append({"t": float(t), "from": before, "to": str(mode), "causes": list(causes)})
            before = mode
    return out


def thresholds(raw: Mapping[str, Any], warnings: list[str]) -> tuple[float, float]:
    """leader_timeout_s and leader_lost_s from the scenario's [link] table (LinkConfig's defaults for what it leaves
    out); a value that is not a positive number is named in ``warnings`` and the default used."""
    table = raw.get("link") if isinstance(raw.get("link"), Mapping) else {}
    out = []
    for name, default in (("leader_timeout_s", DEFAULT_TIMEOUT_S), ("leader_lost_s", DEFAULT_LOST_S)):
        value = finite_number(table.get(name, default))
        if value is None or value <= 0:
            warnings.append(f"the scenario's link.{name} = {table[name]!r} is not a positive number; the default "
                            f"{default:g} s is used")
            value = default
        out.append(value)
    return out[0], out[1]


def leader_age(d: LinkData, leader: str, follower: str, ticks: np.ndarray) -> LeaderAge:
    """The age of the leader's information at a follower's ticks, from the leader's packets to it."""
    mine = (d.sender == leader) & (d.to == follower)
    delivered = mine & (d.outcome == "delivered")
    return LeaderAge(np.asarray(ticks, dtype=float), leader_info_age(ticks, d.t[delivered], d.sent_t[delivered]),
                     d.t[mine & (d.outcome == "lost")], d.t[mine & (d.outcome == "silenced")])


def link_summary(d: LinkData, sent: Mapping[str, int], ages: Mapping[str, LeaderAge],
                 healths: Mapping[str, HealthData], timeout_s: float, lost_s: float, ts: float) -> dict[str, Any]:
    """The summary's ``link``: totals, per sender and recipient counts, the delivered packets' delays, and per
    follower the age of the leader's information and its mode transitions."""
    delays = percentiles(d.delay_s[d.outcome == "delivered"])
    return {"messages": len(d.t), **{o: int(np.sum(d.outcome == o)) for o in OUTCOMES},
            "leader_timeout_s": timeout_s, "leader_lost_s": lost_s,
            "packets": pair_counts(d, sent), "delay_s": delays,
            "followers": {vid: {"leader_age": age_stats(a, timeout_s, lost_s, ts),
                                "transitions": transitions(healths[vid]) if vid in healths else None}
                          for vid, a in ages.items()}}


@dataclass
class LinkFigures:
    """What the link figure needs: per follower the leader's information age, and the two thresholds."""

    ages: dict[str, LeaderAge]
    timeout_s: float
    lost_s: float


def link_section(links: Sequence[Any], sent: Mapping[str, int], ticks: Mapping[str, np.ndarray], leader: str,
                 healths: Mapping[str, HealthData], raw: Mapping[str, Any], ts: float, topic: str,
                 warnings: list[str]) -> tuple[LinkFigures | None, dict[str, Any] | None]:
    """The link's figure data and summary for a log with link messages (``ticks``: each follower's logged tick
    times; ``raw``: the scenario's TOML, for the thresholds); (None, None) for a log without any."""
    if not links:
        return None, None
    d = link_data(links, topic, warnings)
    timeout_s, lost_s = thresholds(raw, warnings)
    ages = {vid: leader_age(d, leader, vid, t) for vid, t in ticks.items()}
    return LinkFigures(ages, timeout_s, lost_s), link_summary(d, sent, ages, healths, timeout_s, lost_s, ts)
