"""The run log: an MCAP file of JSON messages that Foxglove can plot and draw, and scripts can read back.

Layout (docs/messages.md is the contract):

* one channel per Zenoh key, topic = the key, JSON encoding, schema ``auvfleet.<kind>`` registered once per kind;
* ``/tf`` (``foxglove.FrameTransform``, parent ``world``, child ``<id>``) for every state message, and ``/scene``
  (``foxglove.SceneUpdate``, one REMUS-100-shaped entity per vehicle, locked to its frame);
* attachment ``scenario.toml``; metadata ``run`` at the start and ``summary`` at close.

Time base: log_time = publish_time = simulation time since the scenario start, in integer nanoseconds (rounded),
not wall-clock time, so that a log replays the simulation's timeline and two runs line up. Per channel the
log_time never decreases: a message that arrives late is written at its channel's last time (and counted in
``reordered``); its own ``t`` field keeps the true time.

Frames for Foxglove, which is z-up: ``world`` is ENU (x east, y north, z up), each vehicle frame is FLU (x forward,
y port, z up). From eta = [north, east, down, roll, pitch, yaw] (NED, zyx Euler) the translation is
(east, north, -down) and the rotation is the zyx-Euler quaternion of (roll, -pitch, pi/2 - yaw), i.e.
R_enu_flu = T R_ned_frd F with T swapping north/east and negating down, F = diag(1, -1, -1).

The scene is throttled: it is written when a vehicle appears and then every ``scene_period_s`` of simulation time,
since its entities stay until replaced and only a seek needs a recent copy.

Size limit (``max_bytes``): from the message at which the file reaches about ``max_bytes`` on, only the states
(with their ``/tf`` and ``/scene``) and the formation schedules are written; from about ``STOP_FACTOR * max_bytes``
on, nothing more. Whatever is left out is counted by kind (``left_out``), and a ``log_limit`` metadata record is
written at each of the two steps, so that even a log never closed says so.
"""

from __future__ import annotations

import base64
import datetime
import importlib.metadata
import json
import logging
import math
import numbers
import os
import threading
import time
from pathlib import Path
from types import TracebackType
from typing import Any, Mapping

import foxglove
import orjson
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.reader import make_reader

from fleet import keys
from fleet.schemas import FRAME_TRANSFORM, SCENE_UPDATE, SCHEMAS, schema_name

TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
WORLD_FRAME = "world"
HULL_LENGTH = 1.6  # m, REMUS 100 overall length
HULL_DIAMETER = 0.19  # m
NOSE_LENGTH = 0.25  # m, drawn as a truncated cone
_ALONG_X = {"x": 0.0, "y": math.sqrt(0.5), "z": 0.0, "w": math.sqrt(0.5)}  # +90 deg about y: cylinder z -> body x
_PALETTE = ((0.95, 0.55, 0.1), (0.2, 0.6, 0.95), (0.3, 0.8, 0.4), (0.9, 0.3, 0.5), (0.7, 0.5, 0.95),
            (0.95, 0.85, 0.2), (0.4, 0.85, 0.85), (0.75, 0.75, 0.75))


def software_version() -> str:
    try:
        return importlib.metadata.version("auvfleet")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


FLUSH_EVERY_S = 1.0  # s of wall time between the writer's flushes (each ends a chunk): the writer reports a failed
# write (a full disk) only when asked, so a run learns of it within this time
MAX_LOG_TIME_S = 1e9  # s (32 years): MCAP times are unsigned 64-bit nanoseconds, which end at 1.8e10 s
KEPT_PAST_LIMIT = frozenset({"state", "formation", "event"})  # kinds still written once the log has reached
# max_bytes: the states, the schedules the report measures them against (sent only when they change: a handful per
# run) and the supervisor's events (a vehicle lost, back; rare)
STOP_FACTOR = 2  # at STOP_FACTOR * max_bytes nothing more is written, states included: no runaway fills a disk
RECORD_OVERHEAD = 47  # bytes a message adds to the file besides its JSON, at most: record header 31, index entry 16

_log = logging.getLogger("fleet.mcaplog")


def sim_ns(sim_time_s: float) -> int:
    """Simulation seconds to the log's integer nanoseconds (MCAP times are unsigned 64-bit)."""
    if not (math.isfinite(sim_time_s) and 0 <= sim_time_s <= MAX_LOG_TIME_S):
        raise ValueError(f"log time must be a finite number of seconds from 0 to {MAX_LOG_TIME_S:g}, "
                         f"got {sim_time_s!r}")
    return round(sim_time_s * 1e9)


def check_max_bytes(max_bytes: Any) -> int | None:
    """``max_bytes`` as given (None: no limit), or ValueError unless it is a whole number of bytes > 0."""
    if max_bytes is None:
        return None
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, numbers.Integral) or max_bytes <= 0:
        raise ValueError(f"max_bytes must be a whole number of bytes > 0 (or None: no limit), got {max_bytes!r}")
    return int(max_bytes)


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quaternion_zyx(roll: float, pitch: float, yaw: float) -> dict[str, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy, "w": cr * cp * cy + sr * sp * sy}


def ned_to_enu_pose(eta: Any) -> tuple[dict[str, float], dict[str, float]]:
    """Translation and rotation of a vehicle's FLU frame in the ENU world, from its NED eta (module docstring)."""
    north, east, down, roll, pitch, yaw = (float(v) for v in eta[:6])
    return {"x": east, "y": north, "z": -down}, _quaternion_zyx(roll, -pitch, math.pi / 2 - yaw)


def frame_transform(vid: str, eta: Any, ns: int) -> dict[str, Any]:
    translation, rotation = ned_to_enu_pose(eta)
    return {"timestamp": _stamp(ns), "parent_frame_id": WORLD_FRAME, "child_frame_id": vid,
            "translation": translation, "rotation": rotation}


def _cylinder(centre_x: float, length: float, top_scale: float, rgb: tuple[float, ...]) -> dict[str, Any]:
    return {"pose": {"position": {"x": centre_x, "y": 0.0, "z": 0.0}, "orientation": dict(_ALONG_X)},
            "size": {"x": HULL_DIAMETER, "y": HULL_DIAMETER, "z": length},
            "bottom_scale": 1.0, "top_scale": top_scale, "color": {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": 1.0}}


def vehicle_entity(vid: str, index: int, ns: int) -> dict[str, Any]:
    """A REMUS 100 silhouette in the vehicle's own frame: hull cylinder, nose cone forward (+x), a name label."""
    rgb = _PALETTE[index % len(_PALETTE)]
    body = HULL_LENGTH - NOSE_LENGTH
    return {"timestamp": _stamp(ns), "frame_id": vid, "id": vid, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": True,
            "cylinders": [_cylinder(-HULL_LENGTH / 2 + body / 2, body, 1.0, rgb),
                          _cylinder(HULL_LENGTH / 2 - NOSE_LENGTH / 2, NOSE_LENGTH, 0.35, rgb)],
            "texts": [{"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.6},
                                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                       "billboard": True, "font_size": 14.0, "scale_invariant": True,
                       "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": vid}]}


def _base64(value: Any) -> str:
    """A message's raw bytes (an acoustic packet's) as base64 text, as its JSON Schema says (contentEncoding)."""
    if isinstance(value, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(value)).decode("ascii")
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _dumps(data: Any) -> bytes:
    """JSON bytes; numpy arrays (as decoded messages carry them) are written as lists, by orjson, fast."""
    return orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY, default=_base64)


class McapLogger:
    """Writes one run's messages as they come (chunks go to disk as they fill; nothing is kept in memory).

    The writer is foxglove-sdk's, compiled: a record costs it about 2 us where the pure-Python ``mcap`` writer
    took 14, and the supervisor writes some 200 records a tick of a 48-follower fleet. It numbers each channel's
    messages itself (``sequence`` from 1). Reading back uses the ``mcap`` package.

    The SDK's writer does not raise when a write fails (it logs a warning per message), so the log flushes every
    ``flush_every_s`` of wall time and asks: from a failure on, ``log`` and ``close`` raise OSError. ``counts``
    may then include the messages of the last interval that did not reach the disk.

    Size: the file's size is taken (a stat) at each flush and after every ``chunk_size`` bytes of messages, and
    the messages' bytes since are added (uncompressed, so the estimate runs ahead of the file, by at most
    ``chunk_size``; it lags behind it by at most the one chunk still in memory). The limit is therefore reached
    within about ``chunk_size`` of ``max_bytes`` (module docstring for what is kept past it).

    ``log`` may be called from several Zenoh callback threads: writes are serialised by a lock.
    """

    def __init__(self, path: str | Path, fleet: str, scenario_text: str | None, scenario_name: str, *,
                 scene_period_s: float = 10.0, chunk_size: int = 256 * 1024,
                 flush_every_s: float = FLUSH_EVERY_S, max_bytes: int | None = None) -> None:
        self.fleet = keys.check_id(fleet, "fleet id")
        self.path = Path(path)
        self.scene_period_ns = sim_ns(scene_period_s)
        self.flush_every_s = flush_every_s
        self.max_bytes = check_max_bytes(max_bytes)
        self.failed: str | None = None  # why the writer failed, once it has
        self.counts: dict[str, int] = {}
        self.reordered = 0
        self.left_out: dict[str, int] = {}  # messages not written by kind, past the size limit
        self.limit_reached_at: float | None = None  # simulation time s of the first message past max_bytes
        self.stopped_at: float | None = None  # ... and of the first past STOP_FACTOR * max_bytes
        self._measure_every = chunk_size
        self._disk = 0  # the file's size at the last look
        self._since = 0  # bytes of messages logged since, uncompressed
        self._lock = threading.Lock()
        self._closed = False
        self._schemas: dict[str, foxglove.Schema] = {}
        self._channels: dict[str, foxglove.Channel] = {}  # by topic
        self._kinds: dict[str, str] = {}  # Zenoh key -> message kind, parsed once
        self._last_ns: dict[str, int] = {}  # by topic
        self._vehicles: dict[str, int] = {}  # vehicle id -> palette index, in order of appearance
        self._scene_ns: int | None = None
        self._context = foxglove.Context()  # this log's own channels, not the SDK's global ones
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=chunk_size, profile="",
                                   compression_threads=0)  # compressed on the writing thread: no extra threads
        try:  # a path that cannot be created raises its OSError (FileNotFoundError, PermissionError) as it is
            self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=self._context,
                                              writer_options=options)
        except RuntimeError as exc:  # the SDK's own error
            raise self._failure(exc) from None
        self._flushed = time.monotonic()
        created = time.time_ns()  # wall clock, for the attachment's create_time and the run record only
        utc = datetime.datetime.fromtimestamp(created / 1e9, datetime.timezone.utc)
        try:
            if scenario_text is not None:
                self._writer.attach(log_time=0, create_time=created, name="scenario.toml",
                                    media_type="application/toml", data=scenario_text.encode())
            self._writer.write_metadata("run", {"fleet": fleet, "scenario": scenario_name,
                                                "software_version": software_version(),
                                                "library": f"auvfleet/{software_version()}",
                                                "time_base": "simulation time since scenario start, ns",
                                                "created_utc": utc.isoformat(timespec="seconds")})
        except RuntimeError as exc:
            self._closed = True
            try:
                self._writer.close()
            except RuntimeError:
                pass
            raise self._failure(exc) from None
        self._measure()

    # --- writing -----------------------------------------------------------------------------------------------
    def _channel(self, topic: str, name: str) -> foxglove.Channel:
        channel = self._channels.get(topic)
        if channel is None:
            if name not in self._schemas:
                self._schemas[name] = foxglove.Schema(name=name, encoding="jsonschema", data=_dumps(SCHEMAS[name]))
            channel = self._channels[topic] = foxglove.Channel(topic, schema=self._schemas[name],
                                                               message_encoding="json", context=self._context)
        return channel

    def _write(self, topic: str, name: str, data: Any, ns: int) -> None:
        channel = self._channel(topic, name)
        last = self._last_ns.get(topic, 0)
        if ns < last:
            self.reordered += 1
            ns = last
        payload = _dumps(data)
        channel.log(payload, log_time=ns)
        self._last_ns[topic] = ns  # only once written: a message that failed leaves the channel as it was
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._since += len(payload) + RECORD_OVERHEAD
        if self._since >= self._measure_every:
            self._measure()

    def _measure(self) -> None:
        """Take the file's size; the bytes logged since count from here. A file that cannot be looked at (moved
        away) keeps the estimate growing by the bytes logged."""
        try:
            self._disk = os.stat(self.path).st_size
        except OSError:
            self._disk += self._since
        self._since = 0

    @property
    def size_estimate(self) -> int:
        """Bytes of the log on disk, estimated (class docstring): the last size taken plus the bytes logged since."""
        return self._disk + self._since

    def _leaves_out(self, kind: str, sim_time_s: float) -> bool:
        """Whether a message of this kind is past the size limit; says so (warning, metadata) at each step."""
        if self.max_bytes is None:
            return False
        size = self._disk + self._since
        if self.limit_reached_at is None and size >= self.max_bytes:
            self.limit_reached_at = sim_time_s
            self._mark(f"only states and formation schedules are logged from t = {sim_time_s:g} s")
        if self.stopped_at is None and size >= STOP_FACTOR * self.max_bytes:
            self.stopped_at = sim_time_s
            self._mark(f"nothing more is logged from t = {sim_time_s:g} s, states included")
        return self.stopped_at is not None or (self.limit_reached_at is not None and kind not in KEPT_PAST_LIMIT)

    def _mark(self, what: str) -> None:
        _log.warning("%s: the log has reached %d bytes (limit %d): %s; what is left out is counted",
                    self.path, self.size_estimate, self.max_bytes, what)
        record = {k: json.dumps(v) for k, v in self.limit_summary().items() if k != "left_out"}
        try:  # ends the chunk, so that a log that is never closed holds it too
            self._writer.write_metadata("log_limit", record)
        except RuntimeError as exc:
            raise self._failure(exc) from None

    def _failure(self, exc: Exception) -> OSError:
        if self.failed is None:
            self.failed = f"{self.path}: cannot write the log ({exc})"
        return OSError(self.failed)

    def _check_writes(self) -> None:
        """Flush when due: the writer's only way to say that a write failed, and what puts the open chunk on disk
        (a log whose writer is killed loses at most what came in since)."""
        now = time.monotonic()
        if now - self._flushed < self.flush_every_s:
            return
        self._flushed = now
        try:
            self._writer.flush()
        except RuntimeError as exc:
            raise self._failure(exc) from None
        self._measure()

    def flush_if_due(self) -> None:
        """Flush if ``flush_every_s`` has passed since the last flush: for a caller with nothing to log for a
        while (a fleet computing a slow tick), so that the last messages reach the disk all the same. OSError if
        this flush finds that the file cannot be written (``failed`` says so; later calls do nothing)."""
        with self._lock:
            if self._closed or self.failed is not None:
                return
            self._check_writes()

    def _kind_of(self, key: str) -> str:
        if key not in self._kinds:
            fleet, kind, _ = keys.parse(key)
            if fleet != self.fleet:
                raise ValueError(f"key {key!r} is not of fleet {self.fleet!r}")
            if schema_name(kind) not in SCHEMAS:
                raise ValueError(f"key {key!r} carries no messages ({kind})")
            self._kinds[key] = kind
        return self._kinds[key]

    def log(self, key: str, msg: Mapping[str, Any], sim_time_s: float) -> None:
        """Write a decoded message on its key's channel at simulation time sim_time_s (plus /tf, /scene for states).

        The message was checked on decode; only its kind is compared with the key's. ValueError for a message the
        log cannot hold (the log goes on); OSError once the file cannot be written (class docstring).
        """
        ns = sim_ns(sim_time_s)
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: the log is closed")
            if self.failed is not None:
                raise OSError(self.failed)
            kind = self._kind_of(key)
            if msg.get("kind") != kind:
                raise ValueError(f"a {msg.get('kind')!r} message cannot be logged on {key!r} (a {kind!r} key)")
            if self._leaves_out(kind, sim_time_s):
                self.left_out[kind] = self.left_out.get(kind, 0) + 1
            else:
                self._write(key, schema_name(kind), msg, ns)
                if kind == "state":
                    self._log_frames(msg, ns)
            self._check_writes()

    def _log_frames(self, msg: Mapping[str, Any], ns: int) -> None:
        vid = msg["id"]
        self._write(TF_TOPIC, FRAME_TRANSFORM, frame_transform(vid, msg["eta"], ns), ns)
        new = vid not in self._vehicles
        if new:
            self._vehicles[vid] = len(self._vehicles)
        if new or self._scene_ns is None or ns - self._scene_ns >= self.scene_period_ns:
            self._scene_ns = ns
            entities = [vehicle_entity(v, i, ns) for v, i in self._vehicles.items()]
            self._write(SCENE_TOPIC, SCENE_UPDATE, {"deletions": [], "entities": entities}, ns)

    # --- closing -----------------------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def limit_summary(self) -> dict[str, Any]:
        """The size limit and what it did, for summaries: ``max_bytes`` (None: no limit), ``reached_at_s`` and
        ``stopped_at_s`` (simulation time, None if not reached), ``left_out`` (messages by kind)."""
        return {"max_bytes": self.max_bytes, "reached_at_s": self.limit_reached_at, "stopped_at_s": self.stopped_at,
                "left_out": dict(sorted(self.left_out.items()))}

    def close(self, summary: Mapping[str, Any] | None = None) -> None:
        """Write the ``summary`` metadata (strings; other values JSON-encoded; ``logged_messages``, ``reordered``
        and ``log_limit`` added unless given) and finish the file. Idempotent; OSError if the file could not be
        written (the file is released all the same)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            record = {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in (summary or {}).items()}
            record.setdefault("logged_messages", json.dumps(self.counts, sort_keys=True))
            record.setdefault("reordered", str(self.reordered))
            record.setdefault("log_limit", json.dumps(self.limit_summary()))
            error = None
            for finish in (lambda: self._writer.write_metadata("summary", record), self._writer.close):
                try:
                    finish()
                except RuntimeError as exc:
                    error = error or exc
            if error is not None or self.failed is not None:
                raise self._failure(error) from None

    def __enter__(self) -> "McapLogger":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


# --- reading back ------------------------------------------------------------------------------------------------
def read_topic(path: str | Path, topic: str) -> list[dict[str, Any]]:
    """Every JSON message of one topic, in log order."""
    with open(path, "rb") as f:
        return [json.loads(message.data) for _, _, message in make_reader(f).iter_messages(topics=[topic])]


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The metadata records by name (``run``, ``summary``)."""
    with open(path, "rb") as f:
        return {record.name: dict(record.metadata) for record in make_reader(f).iter_metadata()}
