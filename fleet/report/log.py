"""Reading a run's MCAP log into arrays: each vehicle's states, commands and status, the formation messages, the
scenario attachment and the metadata; a follower's navigation estimates and health messages as logged; an acoustic
link's messages and how many packets each vehicle sent.

The log is the only input of ``fleet report``: a file that is not MCAP, is truncated or holds messages this
runtime does not write is refused with a ``ReportError`` naming the file and what is wrong. A truncated log (one
its run did not close: killed, or still being written) is read on request (``partial``) up to its last complete
chunk, and ``log_notes`` says so, and whether the log reached its size limit, for the top of the report.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from fleet import keys

MCAP_MAGIC = b"\x89MCAP0\r\n"
_WANTED = ("state", "cmd", "status", "formation", "nav", "health", "link", "packet")
_LENIENT = ("nav", "health", "link", "packet")  # a bad message of these kinds is kept as None, skipped later with a
# warning


class ReportError(ValueError):
    """A log that cannot be reported on; the message names the file and what is wrong."""


@dataclass
class Track:
    """One vehicle's logged states, sorted by time (duplicate times keep the last message)."""

    t: np.ndarray
    eta: np.ndarray  # (n, 6)
    nu: np.ndarray  # (n, 6)
    act: np.ndarray  # (n, k): the actuators (a bridged BlueROV2's: the thrusts its sticks ask for, not measured)


@dataclass
class RunLog:
    """Everything the report reads from one log, by vehicle id."""

    path: Path
    fleet: str | None
    states: dict[str, Track]
    cmds: dict[str, tuple[np.ndarray, np.ndarray]]  # id -> (t, u (n, m))
    statuses: dict[str, list[dict[str, Any]]]
    formations: list[tuple[float, dict[str, Any]]]  # (log time s, message), in log order
    scenario_text: str | None
    metadata: dict[str, dict[str, str]]
    truncated: bool = False
    stale_states: dict[str, int] = field(default_factory=dict)  # id -> states from stale telemetry, left out
    origin_changes: dict[str, int] = field(default_factory=dict)  # id -> EKF origin changes its states report
    navs: dict[str, list[Any]] = field(default_factory=dict)  # id -> its nav messages, in log order (None: not JSON)
    healths: dict[str, list[Any]] = field(default_factory=dict)  # id -> its health messages, likewise
    last_time_s: float | None = None  # the latest log time of any message in the log (simulation s)
    links: list[Any] = field(default_factory=list)  # the acoustic link's messages, one per packet per recipient
    packets: dict[str, int] = field(default_factory=dict)  # id -> packets it sent (messages on its packet topic)


def _mcap_path(path: str | Path) -> Path:
    path = Path(path)
    if path.is_dir():
        path = path / "run.mcap"
        if not path.exists():
            raise ReportError(f"{path.parent}: no run.mcap in this directory (give a run directory written by "
                              f"'fleet run --out DIR' or an .mcap file)")
    if not path.exists():
        raise ReportError(f"{path}: no such file or directory")
    return path


def _check_framing(path: Path, partial: bool) -> bool:
    """True if the file ends without MCAP's closing magic (truncated); refuses what is not MCAP at all."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
            size = f.seek(0, 2)
            f.seek(max(size - len(MCAP_MAGIC), 0))
            tail = f.read()
    except OSError as exc:
        raise ReportError(f"{path}: cannot read the log ({exc.strerror})") from None
    if size == 0:
        raise ReportError(f"{path}: the log is empty (0 bytes)")
    if head != MCAP_MAGIC:
        raise ReportError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")
    truncated = size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC
    if truncated and not partial:
        raise ReportError(f"{path}: the log is truncated ({size} bytes, no MCAP footer: the run did not close it, "
                          f"e.g. killed, out of disk space, or still running); '--partial' reports on the chunks "
                          f"completed before, as a recovered log")
    return truncated


def _records(path: Path, truncated: bool) -> Iterable[tuple[str, Any]]:
    """('message', (topic, log_time_ns, data)), ('attachment', (name, data)), ('metadata', (name, dict))."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap.records import Attachment, Channel, Message, Metadata
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        if not truncated:
            reader = make_reader(f)
            try:
                for _, channel, message in reader.iter_messages():
                    yield "message", (channel.topic, message.log_time, message.data)
                for attachment in reader.iter_attachments():
                    yield "attachment", (attachment.name, attachment.data)
                for record in reader.iter_metadata():
                    yield "metadata", (record.name, dict(record.metadata))
            except (McapError, ValueError, EOFError) as exc:
                raise ReportError(f"{path}: unreadable MCAP log ({type(exc).__name__}: {exc})") from None
            return
        channels: dict[int, str] = {}
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message) and record.channel_id in channels:
                    yield "message", (channels[record.channel_id], record.log_time, record.data)
                elif isinstance(record, Attachment):
                    yield "attachment", (record.name, record.data)
                elif isinstance(record, Metadata):
                    yield "metadata", (record.name, dict(record.metadata))
        except (McapError, ValueError, EOFError, struct.error):  # struct.error: cut inside a record's header
            return  # the incomplete last chunk: everything before it has been read


def read_run(path: str | Path, partial: bool = False) -> RunLog:
    """The log's states, commands, status, formation messages, scenario text and metadata.

    ``path`` is a run directory (its ``run.mcap``) or an MCAP file. A truncated file (no footer) is refused unless
    ``partial``: then every completed chunk is read.
    """
    mcap = _mcap_path(path)
    truncated = _check_framing(mcap, partial)
    raw: dict[str, dict[str, list]] = {kind: {} for kind in _WANTED}
    formations: list[tuple[float, dict[str, Any]]] = []
    scenario_text = None
    metadata: dict[str, dict[str, str]] = {}
    fleets: set[str] = set()
    last_ns: int | None = None
    for what, item in _records(mcap, truncated):
        if what == "attachment":
            if item[0] == "scenario.toml":
                scenario_text = bytes(item[1]).decode("utf-8", errors="replace")
            continue
        if what == "metadata":
            metadata[item[0]] = item[1]
            continue
        topic, log_ns, data = item
        last_ns = log_ns if last_ns is None else max(last_ns, log_ns)
        try:
            fleet, kind, vid = keys.parse(topic)
        except ValueError:
            continue  # /tf, /scene
        if kind not in _WANTED:
            continue
        try:
            msg = json.loads(data)
        except ValueError:
            if kind in _LENIENT:
                raw[kind].setdefault(vid, []).append(None)
                continue
            raise ReportError(f"{mcap}: a message on {topic!r} is not JSON") from None
        if kind in _LENIENT:
            fleets.add(fleet)
            raw[kind].setdefault(vid, []).append(msg)
            continue
        if not isinstance(msg, dict):
            raise ReportError(f"{mcap}: a message on {topic!r} is not a JSON object (a log of another program?)")
        fleets.add(fleet)
        if kind == "formation":
            formations.append((log_ns / 1e9, msg))
        else:
            raw[kind].setdefault(vid, []).append(msg)
    fleet = metadata.get("run", {}).get("fleet")
    if fleet is None and len(fleets) == 1:
        fleet = next(iter(fleets))
    if len(fleets) > 1:
        raise ReportError(f"{mcap}: the log holds several fleets {sorted(fleets)}; one run has one fleet")
    stale = {vid: sum(1 for m in msgs if _stale(m)) for vid, msgs in raw["state"].items()}
    try:  # a state from stale telemetry (a bridge's fault) is not where the vehicle was: no tracking from it
        states = {vid: _track([m for m in msgs if not _stale(m)]) for vid, msgs in raw["state"].items()
                  if len(msgs) > stale[vid]}
        cmds = {vid: _series(msgs) for vid, msgs in raw["cmd"].items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise ReportError(f"{mcap}: malformed state or cmd message ({exc!r})") from None
    if not states:
        raise ReportError(f"{mcap}: no vehicle states in the log" + (" (truncated before the first complete chunk)"
                                                                      if truncated else ""))
    try:
        statuses = {vid: sorted(msgs, key=lambda m: float(m["t"])) for vid, msgs in raw["status"].items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise ReportError(f"{mcap}: malformed status message ({exc!r})") from None
    return RunLog(mcap, fleet, states, cmds, statuses, formations, scenario_text, metadata, truncated,
                  stale_states={vid: n for vid, n in stale.items() if n},
                  origin_changes={vid: n for vid, msgs in raw["state"].items() if (n := _origin_changes(msgs))},
                  navs=raw["nav"], healths=raw["health"], last_time_s=None if last_ns is None else last_ns / 1e9,
                  links=raw["link"].get(None, []), packets={vid: len(msgs) for vid, msgs in raw["packet"].items()})


def log_limit(metadata: dict[str, dict[str, str]]) -> dict[str, Any] | None:
    """What the log's size limit did (``fleet.mcaplog.McapLogger.limit_summary``): from the summary of a closed
    log, else from the ``log_limit`` record written when the limit is reached. None if not reached (or if the
    records are not this runtime's)."""
    try:
        if "log_limit" in metadata.get("summary", {}):
            limit = json.loads(metadata["summary"]["log_limit"])
        elif "log_limit" in metadata:
            limit = {k: json.loads(v) for k, v in metadata["log_limit"].items()}
        else:
            return None
        if not isinstance(limit, dict) or limit.get("reached_at_s") is None:
            return None
        limit["reached_at_s"] = float(limit["reached_at_s"])
        limit["stopped_at_s"] = None if limit.get("stopped_at_s") is None else float(limit["stopped_at_s"])
        limit["max_bytes"] = int(limit["max_bytes"])
        limit["left_out"] = {str(k): int(v) for k, v in limit.get("left_out", {}).items()}
    except (ValueError, TypeError, AttributeError):
        return None
    return limit


def _size(n: int) -> str:
    return f"{n / 2**20:.4g} MiB" if n >= 2**20 else f"{n / 1024:.4g} KiB"


def log_notes(log: RunLog) -> list[str]:
    """Sentences the report puts first: the log is recovered (its run did not close it), it reached its size
    limit. Empty for a whole log within its limit."""
    notes = []
    if log.truncated:
        held = "no messages" if log.last_time_s is None else f"messages up to t = {log.last_time_s:g} s"
        notes.append(f"**Recovered log**: its run did not close it (killed, or still being written); it holds "
                     f"{held}, its chunks completed before the end; the messages logged after the last of them "
                     f"(at most the last second of wall time) are not in it.")
    limit = log_limit(log.metadata)
    if limit is not None:
        left = ", ".join(f"{n} {kind}" for kind, n in sorted(limit["left_out"].items()))
        note = (f"**Size limit reached** at t = {limit['reached_at_s']:g} s ({_size(limit['max_bytes'])}): from "
                f"then on only states and formation schedules are logged")
        if limit["stopped_at_s"] is not None:
            note += f", and from t = {limit['stopped_at_s']:g} s nothing at all"
        notes.append(note + (f"; left out: {left}." if left else "."))
    return notes


def sorted_unique(t: np.ndarray) -> np.ndarray:
    """Indices that sort t, keeping the last of equal times."""
    order = np.argsort(t, kind="stable")
    if not len(t):
        return order
    ts = t[order]
    keep = np.append(ts[1:] != ts[:-1], True)
    return order[keep]


STALE_FAULTS = ("telemetry", "heartbeat")  # a bridge's fault codes under which its state is not fresh
ORIGIN_FAULT = "ekf_origin"  # a bridge's fault code for a change of the vehicle's EKF origin


def _stale(state: dict[str, Any]) -> bool:
    faults = state.get("faults")
    return isinstance(faults, dict) and any(code in faults for code in STALE_FAULTS)


def _origin_changes(states: list[dict[str, Any]]) -> int:
    """How many times a bridge's ``ekf_origin`` fault came in these states (log order): a state holding it after
    one that did not, or holding it for less time than the one before (a new change)."""
    count, age = 0, None
    for state in states:
        faults = state.get("faults")
        now = faults.get(ORIGIN_FAULT) if isinstance(faults, dict) else None
        if isinstance(now, (int, float)) and (age is None or now < age):
            count += 1
        age = now if isinstance(now, (int, float)) else None
    return count


def _track(msgs: list[dict[str, Any]]) -> Track:
    t = np.array([float(m["t"]) for m in msgs])
    eta = np.array([m["eta"] for m in msgs], dtype=float).reshape(len(msgs), 6)
    nu = np.array([m["nu"] for m in msgs], dtype=float).reshape(len(msgs), 6)
    widths = {len(m.get("act", ())) for m in msgs}
    width = widths.pop() if len(widths) == 1 else 0  # actuators of one width, or none kept
    act = np.array([m["act"] for m in msgs], dtype=float).reshape(len(msgs), width) if width else \
        np.zeros((len(msgs), 0))
    index = sorted_unique(t)
    return Track(t[index], eta[index], nu[index], act[index])


def _series(msgs: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([float(m["t"]) for m in msgs])
    u = np.array([m["u"] for m in msgs], dtype=float)
    index = sorted_unique(t)
    return t[index], u[index]


def eta_at(track: Track, times: np.ndarray) -> np.ndarray:
    """eta (len(times), 6) at the given times: the logged rows where a time was logged, else linear interpolation
    (angles unwrapped first); NaN outside the logged span."""
    out = np.full((len(times), 6), np.nan)
    if len(track.t) == 0:
        return out
    index = np.clip(np.searchsorted(track.t, times), 0, len(track.t) - 1)
    exact = track.t[index] == times
    out[exact] = track.eta[index[exact]]
    inside = ~exact & (times >= track.t[0]) & (times <= track.t[-1])
    if np.any(inside):
        for j in range(6):
            column = np.unwrap(track.eta[:, j]) if j >= 3 else track.eta[:, j]
            out[inside, j] = np.interp(times[inside], track.t, column)
    return out

