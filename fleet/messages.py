"""Wire messages: versioned msgpack maps, declared once as msgspec structs and checked by msgspec.

Every message is a plain msgpack map of str keys, floats, ints, strs, bools and lists (no ext types, strings as
str, bin for bytes), so any msgpack library can read it. The exceptions are the plan's arrays, the bulk of the
traffic (every follower hears five plans a tick), and the clock's environment rows: they travel as msgpack bin,
little-endian float64 in row-major order, which numpy reads without a Python object per number
(``numpy.frombuffer(b, "<f8")``). A message carries ``v`` (VERSION) and ``kind``; each kind is a struct below
(KINDS maps the kind to it), and docs/messages.md lists the fields with their units. A receiver accepts exactly
its own VERSION: every change to any message bumps it (receivers refuse unknown fields, so even a new optional
field would break older ones).

The structs say each field's type and bounds (``msgspec.Meta``); msgspec decodes the bytes straight into them and
checks those, in C. What msgspec cannot state is checked after, once per kind (``_CHECKS``): a packed array's
rows and finiteness, a plan's strictly increasing times, the fields that go together. The MCAP log's JSON
Schemas (fleet.schemas) are generated from the same structs.

Decoding returns a dict whose vector fields are read-only numpy float arrays, so callers need not check them
again; ``to_json`` turns such a dict back into plain lists: the MCAP log's JSON, which is also the wire form of
every field but the packed arrays. Everything refused raises MessageError with a short ``reason`` (one of
REASONS) for counting and a message that names the field by its path and says what was expected, e.g.
``tick.parts.status.solve_ms: expected a number >= 0.0, got -1.0``.
"""

from __future__ import annotations

import base64
import math
import re
import sys
import threading
import time
import types
from typing import Annotated, Any, Callable, Literal, Mapping, Union, get_args, get_origin

import msgpack
import msgspec
import numpy as np
from msgspec import UNSET, Meta, Struct, UnsetType, field

from fleet import keys
from vehicles.arrays import first_beyond, first_non_finite, strictly_increasing
from vehicles.formation import FormationSchedule, ScheduleError
from vehicles.limits import MAX_OFFSETS, MAX_PHASES, MAX_PLAN_POINTS, MAX_VEHICLES
from vehicles.models.base import ENV_LIMITS, ENV_SIZE, ETA, NU
from vehicles.monitor import CAUSES, Cause, Mode
from vehicles.schema import plain

VERSION = 7  # plans are sent packed, when they change, with the clock naming each vehicle's plan to use; a vehicle's
# command, status and state of a tick travel as one tick message; the clock carries every vehicle's environment; a
# plan may say how far its vehicle may be off it (spread); an acoustic link's packets go to the water in ticks and
# come out of it in clocks
MAX_PAYLOAD = 1 << 20  # bytes; larger payloads are refused before decoding
MAX_TEXT = 64
MAX_PACKET = 1024  # bytes: an acoustic packet (vehicles/link.py bounds a scenario's payload to this)
MAX_DELIVERIES = 4096  # acoustic packets one clock may deliver
REASONS = ("not_bytes", "too_large", "not_msgpack", "not_map", "version", "kind", "missing_field",
           "unknown_field", "type", "non_finite", "size", "value", "key", "id_mismatch")


class MessageError(ValueError):
    """A payload or message that is not a valid fleet message; ``reason`` is one of REASONS."""

    def __init__(self, reason: str, detail: str, kind: str | None = None) -> None:
        super().__init__(detail)
        self.reason = reason
        self.kind = kind


# --- field types ----------------------------------------------------------------------------------------------
_FLOAT_MAX = sys.float_info.max
FLOAT64 = np.dtype("<f8")

Number = Annotated[float, Meta(ge=-_FLOAT_MAX, le=_FLOAT_MAX)]  # finite: NaN fails both bounds; an int is taken
NonNegative = Annotated[float, Meta(ge=0.0, le=_FLOAT_MAX)]
Positive = Annotated[float, Meta(gt=0.0, le=_FLOAT_MAX)]
Count = Annotated[int, Meta(ge=0)]
Text = Annotated[str, Meta(max_length=MAX_TEXT)]
Id = Annotated[str, Meta(max_length=MAX_TEXT, pattern=rf"\A{keys.ID_PATTERN}\Z")]  # a vehicle id, valid inside a key
# the clock's ids: matched by _check_clock all at once (every vehicle reads every clock, and msgspec would match
# each id against the pattern on its own, more than twice the clock's decoding time), and distinct
IdText = Annotated[str, Meta(max_length=MAX_TEXT, extra_json_schema={"pattern": f"^{keys.ID_PATTERN}$"})]
# who sends (fleet/identity.py): a run's id, a scenario's fingerprint, a vehicle process's instance; "" in a clock's
# instances: a vehicle not flying now
Token = Annotated[str, Meta(pattern=r"\A[0-9a-f]{8,32}\Z")]
MaybeToken = Annotated[str, Meta(pattern=r"\A(?:[0-9a-f]{8,32})?\Z")]


def vector(lo: int, hi: int | None = None) -> Any:
    """lo (to hi) finite numbers; decoded to a read-only float array."""
    return Annotated[list[Number], Meta(min_length=lo, max_length=lo if hi is None else hi)]


def packed(columns: int, lo: int, hi: int) -> Any:
    """lo to hi rows of ``columns`` finite float64 numbers as the bytes of a little-endian float64 array (msgpack
    bin); decoded to a read-only array, (n,) when ``columns`` is 1, else (n, columns). In the log: lists."""
    return Annotated[bytes, Meta(extra={"packed": (columns, lo, hi)})]


# --- the message kinds ------------------------------------------------------------------------------------------
class _Wire(Struct, forbid_unknown_fields=True):
    """Every struct of the wire refuses unknown fields. Each says ``kw_only`` itself (msgspec does not inherit it):
    its fields, optional ones among them, then stay in the declared order, which is the order they are sent in."""


class State(_Wire, kw_only=True):
    """A vehicle's state: eta (6): north, east, down (m), roll, pitch, yaw (rad); nu (6): u, v, w (m/s), p, q, r
    (rad/s), body frame; act (0 to 16): the model's actuator states."""

    v: Literal[VERSION]
    kind: Literal["state"]
    id: Id
    k: Count
    t: Number
    eta: vector(6)
    nu: vector(6)
    act: vector(0, 16)
    faults: Annotated[dict[Text, NonNegative], Meta(max_length=16)] | UnsetType = UNSET  # a bridged vehicle's
    # faults as it was measured: by stable code, the seconds each had stood (``telemetry`` or ``heartbeat``: a
    # state from stale telemetry, which fleet report leaves out of tracking)


class Plan(_Wire, kw_only=True):
    """A vehicle's predicted trajectory: times (n, s, strictly increasing), eta and nu (n x 6) at those times;
    optional spread (n, m, >= 0): how far the vehicle may be off it at each time (a piloted leader's prediction)."""

    v: Literal[VERSION]
    kind: Literal["plan"]
    id: Id
    k: Count
    t: Number
    times: packed(1, 2, MAX_PLAN_POINTS)
    eta: packed(6, 2, MAX_PLAN_POINTS)
    nu: packed(6, 2, MAX_PLAN_POINTS)
    spread: packed(1, 2, MAX_PLAN_POINTS) | UnsetType = UNSET
    instance: Token | UnsetType = UNSET  # the sending process (a vehicle's plans count only from the one flying)


class Cmd(_Wire, kw_only=True):
    """A vehicle's command, in the model's input units."""

    v: Literal[VERSION]
    kind: Literal["cmd"]
    id: Id
    k: Count
    t: Number
    u: vector(1, 16)


class Status(_Wire, kw_only=True):
    """A vehicle's controller diagnostics of a tick (times in ms)."""

    v: Literal[VERSION]
    kind: Literal["status"]
    id: Id
    k: Count
    t: Number
    solve_ms: NonNegative
    cpu_ms: NonNegative | UnsetType = UNSET
    qp_ms: NonNegative
    status: Text
    mode: Text
    iterations: Count
    slack: Annotated[dict[Text, Number], Meta(max_length=16)]
    rejected: Count
    deadline_misses: Count | UnsetType = UNSET
    late_inputs: Count | UnsetType = UNSET


class Phase(_Wire, kw_only=True):
    """A formation phase: from time t (s), each follower's offset [surge, sway, heave] (m)."""

    t: Number
    offsets: Annotated[dict[Id, vector(3)], Meta(max_length=MAX_OFFSETS)]


Transition = Literal["instant", "smooth"]
Phases = Annotated[list[Phase], Meta(min_length=1, max_length=MAX_PHASES)]


class Formation(_Wire, kw_only=True):
    """The formation schedule in force; seq grows by one with each new schedule."""

    v: Literal[VERSION]
    kind: Literal["formation"]
    seq: Count
    transition: Transition
    blend_time: Positive
    phases: Phases
    instance: Token | UnsetType = UNSET  # the leader process that announces it (fleet/identity.py)


class FormationRequest(_Wire, kw_only=True):
    """A request to the leader for a new schedule; ``seq``: its sender's number of it, growing with each request
    (the leader refuses one not newer than the last it heard from that sender: a replay)."""

    v: Literal[VERSION]
    kind: Literal["formation_request"]
    transition: Transition
    blend_time: Positive
    phases: Phases
    seq: Count
    sender: Text | UnsetType = field(default=UNSET, name="from")


class Clock(_Wire, kw_only=True):
    """A simulation tick, with each vehicle's environment row and the tick of its plan to use."""

    v: Literal[VERSION]
    kind: Literal["clock"]
    k: Count
    t: Number
    stop: bool | UnsetType = UNSET
    ids: Annotated[list[IdText], Meta(min_length=1, max_length=MAX_VEHICLES,
                                      extra_json_schema={"uniqueItems": True})] | UnsetType = UNSET
    env: packed(ENV_SIZE, 1, MAX_VEHICLES) | UnsetType = UNSET
    plans: Annotated[list[Count], Meta(max_length=MAX_VEHICLES)] | UnsetType = UNSET
    leader: vector(3) | UnsetType = UNSET  # the leader's true NED position at t: the water between it and the
    # followers, which their simulated relative-position sensors read (vehicles/navigation)
    run: Token | UnsetType = UNSET  # the run this clock is of, and the fingerprint of its scenario
    scenario: Token | UnsetType = UNSET
    instances: Annotated[list[MaybeToken], Meta(max_length=MAX_VEHICLES)] | UnsetType = UNSET  # with ids: the
    # process flying each vehicle ("" for one not flying now)
    packets: Annotated[list[Delivered], Meta(max_length=MAX_DELIVERIES)] | UnsetType = UNSET  # with ids: the
    # acoustic packets that arrive by this tick (vehicles/link.py)


class Control(_Wire, kw_only=True):
    """A command to every vehicle (``stop``), or to one vehicle process (``refuse``: it is not admitted to the run,
    for ``reason``; with ``id`` and ``instance``)."""

    v: Literal[VERSION]
    kind: Literal["control"]
    command: Literal["stop", "refuse"]
    id: Id | UnsetType = UNSET
    instance: Token | UnsetType = UNSET
    reason: Annotated[str, Meta(max_length=256)] | UnsetType = UNSET


class Heartbeat(_Wire, kw_only=True):
    """The supervisor's sign of life, twice a second whatever the clock does: a vehicle that hears none for a few
    seconds stops (fleet/vehicle.py), since a supervisor killed with its router sends no farewell."""

    v: Literal[VERSION]
    kind: Literal["heartbeat"]
    seq: Count
    t: Number  # the simulation time of the newest clock
    run: Token | UnsetType = UNSET
    scenario: Token | UnsetType = UNSET


class Event(_Wire, kw_only=True):
    """What happened to the fleet, as the supervisor saw it: a vehicle lost, restarted, back, refused; a restart
    policy that gave up; the log's size limit reached."""

    v: Literal[VERSION]
    kind: Literal["event"]
    t: Number
    what: Literal["lost", "restarting", "rejoined", "given_up", "refused", "log_limit"]
    id: Id | UnsetType = UNSET
    detail: Annotated[str, Meta(max_length=256)]


class Health(_Wire, kw_only=True):
    """A monitored follower's own verdict of tick k (vehicles/monitor.py): its mode and the causes that stand."""

    v: Literal[VERSION]
    kind: Literal["health"]
    id: Id
    k: Count
    t: Number
    mode: Mode
    causes: Annotated[list[Cause], Meta(max_length=len(CAUSES))]


class Nav(_Wire, kw_only=True):
    """A follower's navigation estimate of tick k (vehicles/navigation), what its controller used: eta (6), nu (6);
    position_cov: the position covariance's upper triangle nn, ne, nd, ee, ed, dd (m^2); heading_bias and its 1-sigma
    (rad); counts: what the filter did so far (fixes used, rejected, dropped; inputs refused)."""

    v: Literal[VERSION]
    kind: Literal["nav"]
    id: Id
    k: Count
    t: Number
    eta: vector(6)
    nu: vector(6)
    position_cov: vector(6)
    heading_bias: Number
    heading_bias_std: NonNegative
    counts: Annotated[dict[Text, Count], Meta(max_length=16)]


class Packet(_Wire, kw_only=True):
    """A vehicle's acoustic packet of its state at tick k (vehicles/packets.py), handed to the water: the
    supervisor delivers it to the others as the link says (vehicles/link.py)."""

    v: Literal[VERSION]
    kind: Literal["packet"]
    id: Id
    k: Count
    t: Number
    data: Annotated[bytes, Meta(min_length=1, max_length=MAX_PACKET)]


class Delivered(_Wire, kw_only=True):
    """An acoustic packet the water delivers with a clock: ``to`` and ``sender`` index the clock's ids; k: the tick
    its state is of (it was sent at k * ts)."""

    to: Count
    sender: Count
    k: Count
    data: Annotated[bytes, Meta(min_length=1, max_length=MAX_PACKET)]


class Link(_Wire, kw_only=True):
    """The supervisor's record of one acoustic packet to one recipient: sent at ``sent_t`` (its state's tick k),
    delivered at ``t`` or lost in the water (``t``: when it would have arrived), after ``delay_s`` over ``range_m``."""

    v: Literal[VERSION]
    kind: Literal["link"]
    t: Number
    sender: Id
    to: Id
    k: Count
    sent_t: Number
    outcome: Literal["delivered", "lost", "silenced"]
    range_m: NonNegative
    delay_s: NonNegative
    size: Count


class TickParts(_Wire, kw_only=True):
    """A tick's parts, each a whole message of its kind (with its own v, kind and id)."""

    cmd: Cmd | UnsetType = UNSET
    status: Status | UnsetType = UNSET
    health: Health | UnsetType = UNSET
    nav: Nav | UnsetType = UNSET
    state: State | UnsetType = UNSET
    packet: Packet | UnsetType = UNSET  # of the state's tick (k + 1), in the vehicle's slot of an acoustic link


TICK_PARTS = tuple(f.name for f in msgspec.structs.fields(TickParts))  # what a vehicle reports of one tick


class Tick(_Wire, kw_only=True):
    """A vehicle's tick: its cmd and status of tick k and its state at k + 1, in one sample (one wake-up of it, the
    router and the supervisor instead of three); plan_k: the tick of the newest plan it has sent."""

    v: Literal[VERSION]
    kind: Literal["tick"]
    id: Id
    parts: TickParts
    plan_k: Count | UnsetType = UNSET
    instance: Token | UnsetType = UNSET  # the sending process, its run and scenario (fleet/identity.py)
    run: Token | UnsetType = UNSET
    scenario: Token | UnsetType = UNSET


KINDS: dict[str, type[Struct]] = {"state": State, "plan": Plan, "cmd": Cmd, "status": Status, "health": Health,
                                  "nav": Nav, "formation": Formation, "formation_request": FormationRequest,
                                  "clock": Clock, "control": Control, "heartbeat": Heartbeat, "event": Event,
                                  "tick": Tick, "packet": Packet, "link": Link}


# --- the declarations, read once ------------------------------------------------------------------------------
def _unwrap(typ: Any) -> tuple[Any, dict[str, Any]]:
    """A field type without its Annotated and UNSET wrappers, and the Meta constraints it had."""
    meta: dict[str, Any] = {}
    while True:
        if get_origin(typ) is Annotated:
            typ, *extras = get_args(typ)
            for m in extras:
                if isinstance(m, Meta):
                    meta.update({name: getattr(m, name) for name in ("ge", "gt", "le", "min_length", "max_length",
                                                                     "pattern", "extra")
                                 if getattr(m, name) is not None})
        elif get_origin(typ) in (Union, types.UnionType):
            typ = next(t for t in get_args(typ) if t is not UnsetType)
        else:
            return typ, meta


def _fields(struct: type[Struct]) -> dict[str, msgspec.structs.FieldInfo]:
    return {f.encode_name: f for f in msgspec.structs.fields(struct)}


def packed_fields(struct: type[Struct]) -> dict[str, tuple[int, int, int]]:
    """The packed fields of a struct: (columns, lo, hi) by wire name."""
    return {name: meta["extra"]["packed"] for name, f in _fields(struct).items()
            if "packed" in (meta := _unwrap(f.type)[1]).get("extra", {})}


def _vector_fields(struct: type[Struct]) -> tuple[str, ...]:
    return tuple(name for name, f in _fields(struct).items()
                 if get_origin(typ := _unwrap(f.type)[0]) is list and _unwrap(get_args(typ)[0])[0] is float)


class _Kind:
    """A kind's decoder, and how its decoded struct becomes the message dict."""

    def __init__(self, kind: str, struct: type[Struct], check: Callable[[dict[str, Any]], None] | None) -> None:
        self.kind = kind
        self.struct = struct
        self.decoder = msgspec.msgpack.Decoder(struct)
        fields = msgspec.structs.fields(struct)
        self.optional = tuple(f.name for f in fields if f.default is UNSET)
        self.renamed = tuple((f.name, f.encode_name) for f in fields if f.name != f.encode_name)
        self.vectors = _vector_fields(struct)
        self.packed = tuple((name, *spec, f"{kind}.{name}") for name, spec in packed_fields(struct).items())
        self.nested = tuple(f.name for f in fields if f.type is TickParts)
        self.check = check  # the kind's rules that msgspec cannot state (_CHECKS)

    def message(self, s: Struct, arrays: bool = True) -> dict[str, Any]:
        """The message dict of a decoded struct: absent optional fields left out, vectors as read-only arrays
        (``arrays``; else left as lists, for a sender's check), packed fields unpacked, a tick's parts as messages,
        and the kind's own checks done."""
        msg = msgspec.structs.asdict(s)
        for name in self.optional:
            if msg[name] is UNSET:
                del msg[name]
        for name, wire in self.renamed:
            if name in msg:
                msg[wire] = msg.pop(name)
        if arrays:
            for name in self.vectors:
                if name in msg:  # an optional vector may be absent
                    msg[name] = _read_only(msg[name])
        for name, columns, lo, hi, where in self.packed:
            if name in msg:
                msg[name] = _unpack(msg[name], where, columns, lo, hi)
        for name in self.nested:
            msg[name] = {kind: _SPECS[kind].message(part, arrays) for kind in TICK_PARTS
                         if (part := getattr(msg[name], kind)) is not UNSET}
        if self.check is not None:
            self.check(msg)
        return msg


def _read_only(values: list[float]) -> np.ndarray:
    """A read-only float64 array of a vector msgspec has decoded (floats only: an int is taken as a float), made
    without asking numpy to convert (twice as fast)."""
    array = np.array(values)
    array.setflags(write=False)
    return array


def _unpack(data: bytes, where: str, columns: int, lo: int, hi: int) -> np.ndarray:
    row = FLOAT64.itemsize * columns
    if len(data) % row:
        raise MessageError("size", f"{where}: {len(data)} bytes is not a whole number of rows of {columns} float64")
    n = len(data) // row
    if not lo <= n <= hi:
        raise MessageError("size", f"{where}: expected {lo} to {hi} {'items' if columns == 1 else 'rows'}, got {n}")
    array = np.frombuffer(data, dtype=FLOAT64)  # read-only: it views the payload's bytes
    if columns > 1:
        array = array.reshape(n, columns)
    index = first_non_finite(array)
    if index is not None:
        raise MessageError("non_finite", f"{where}{list(index)}: expected a finite number, got {float(array[index])}")
    return array


# --- the checks msgspec cannot state, one per kind ----------------------------------------------------------------
def _check_plan(msg: dict[str, Any]) -> None:
    n = len(msg["times"])
    if msg["eta"].shape[0] != n or msg["nu"].shape[0] != n:
        raise MessageError("size", f"plan: times has {n} entries but eta has {msg['eta'].shape[0]} rows and nu "
                                   f"{msg['nu'].shape[0]}; they must match")
    if not strictly_increasing(msg["times"]):
        raise MessageError("value", "plan.times: must be strictly increasing")
    spread = msg.get("spread")
    if spread is not None and len(spread) != n:
        raise MessageError("size", f"plan.spread: {len(spread)} entries for {n} times; they must match")
    if spread is not None and not bool(np.all(spread >= 0.0)):
        raise MessageError("value", f"plan.spread: expected numbers >= 0, got {float(np.min(spread))!r}")


_IDS = re.compile(f"{keys.ID_PATTERN}(?:,{keys.ID_PATTERN})*")
_last_ids: list[list[str]] = [[]]  # a fleet's clock names the same ids every tick: compared, not matched again


def _check_ids(ids: list[str]) -> None:
    if ids == _last_ids[0]:
        return
    if not _IDS.fullmatch(",".join(ids)):
        bad = next(i for i, v in enumerate(ids) if not keys.valid_id(v))
        raise MessageError("value", f"clock.ids[{bad}]: {_id_problem(ids[bad])}")
    if len(set(ids)) != len(ids):
        raise MessageError("value", "clock.ids: ids must be distinct")
    _last_ids[0] = list(ids)


def _check_clock(msg: dict[str, Any]) -> None:
    if ("ids" in msg) != ("env" in msg):
        raise MessageError("missing_field", "clock: ids and env come together (one environment row per id)")
    if "plans" in msg and "ids" not in msg:
        raise MessageError("missing_field", "clock: plans come with ids (one plan tick per id)")
    if "instances" in msg and "ids" not in msg:
        raise MessageError("missing_field", "clock: instances come with ids (one instance per id)")
    if "packets" in msg and "ids" not in msg:
        raise MessageError("missing_field", "clock: packets come with ids (they name vehicles by index)")
    if "ids" not in msg:
        return
    ids, env = msg["ids"], msg["env"]
    _check_ids(ids)
    if len(ids) != env.shape[0]:
        raise MessageError("size", f"clock: {len(ids)} ids but {env.shape[0]} environment rows")
    instances = msg.get("instances")
    if instances is not None and len(instances) != len(ids):
        raise MessageError("size", f"clock: {len(ids)} ids but {len(instances)} instances")
    plans = msg.get("plans")
    if plans is not None:
        if len(plans) != len(ids):
            raise MessageError("size", f"clock: {len(ids)} ids but {len(plans)} plan ticks")
        if plans and max(plans) > msg["k"]:
            raise MessageError("value", f"clock.plans: a plan of tick {max(plans)} is ahead of the clock's tick "
                                        f"{msg['k']}")
    if "packets" in msg:
        msg["packets"] = [msgspec.structs.asdict(p) for p in msg["packets"]]
        for i, p in enumerate(msg["packets"]):
            if max(p["to"], p["sender"]) >= len(ids) or p["k"] > msg["k"]:
                raise MessageError("value", f"clock.packets[{i}]: vehicles {p['sender']} -> {p['to']} of {len(ids)}, "
                                            f"tick {p['k']}: expected indices of ids and a tick not after {msg['k']}")
    beyond = first_beyond(env, ENV_LIMITS)
    if beyond is not None:
        row, col = beyond
        raise MessageError("value", f"clock.env[{row}, {col}]: {float(env[row, col])!r} is beyond the physical "
                                    f"limit {ENV_LIMITS[col]:g} of that column")


def _check_tick(msg: dict[str, Any]) -> None:
    """At least one part, each a message of its own kind; every part is the tick's vehicle's, and of one tick k:
    cmd and status of k, the state after it (k + 1); plan k + 1 at most."""
    parts = msg["parts"]
    if not parts:
        raise MessageError("size", f"tick.parts: expected at least one part of {list(TICK_PARTS)}")
    for kind, part in parts.items():
        if part["id"] != msg["id"]:
            raise MessageError("id_mismatch", f"tick of {msg['id']!r} carries a {kind} of {part['id']!r}")
    ticks = {kind: part["k"] - (kind in ("state", "packet")) for kind, part in parts.items()}
    if len(set(ticks.values())) > 1:
        found = ", ".join(f"{kind} {parts[kind]['k']}" for kind in ticks)
        raise MessageError("value", f"tick: the parts are of different ticks ({found}); a tick's cmd and status "
                                    f"are of tick k and its state of k + 1")
    k = next(iter(ticks.values()))
    if msg.get("plan_k", 0) > k + 1:  # plan k + 1 goes out before the tick of k
        raise MessageError("value", f"tick.plan_k: plan {msg['plan_k']} is ahead of the tick's state ({k + 1}); "
                                    f"a vehicle's plans are of ticks it has reached")


def _phases_as_lists(msg: dict[str, Any]) -> None:
    """A schedule's phases as plain lists and dicts, the schedule's own form (``decode_schedule`` checks their
    meaning: ordered, the same followers in each)."""
    msg["phases"] = [{"t": p.t, "offsets": p.offsets} for p in msg["phases"]]


# what each kind does after msgspec: the rules it cannot state (the packed arrays are unpacked and checked before)
_CHECKS: dict[str, Callable[[dict[str, Any]], None]] = {
    "plan": _check_plan, "clock": _check_clock, "tick": _check_tick, "formation": _phases_as_lists,
    "formation_request": _phases_as_lists}
_SPECS = {kind: _Kind(kind, struct, _CHECKS.get(kind)) for kind, struct in KINDS.items()}


def _message(spec: _Kind, s: Struct, arrays: bool = True) -> dict[str, Any]:
    try:
        return spec.message(s, arrays)
    except MessageError as exc:
        exc.kind = spec.kind
        raise


# --- what msgspec refused, said by path -------------------------------------------------------------------------
def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _id_problem(value: Any) -> str:
    try:
        keys.check_id(value)
    except ValueError as exc:
        return str(exc)
    return f"expected a vehicle id, got {_show(value)}"


_NOUNS = {"float": "a number", "int": "an integer", "str": "a string", "array": "a list", "object": "a map",
          "bool": "true or false", "bytes": "packed float64 bytes (msgpack bin)"}
_UNITS = {"array": "items", "str": "characters", "object": "entries"}
_ERROR = re.compile(r"(?P<what>.*?)(?: - at (?P<key>`key` in )?`\$(?P<path>.*)`)?", re.S)
_STEP = re.compile(r"\.([^.\[]+)|\[(\d+|\.\.\.)\]")
_NOWHERE = object()  # a value the path does not reach in the raw message


def _step(typ: Any, value: Any, name: str | None = None, index: int | None = None) -> tuple[Any, Any]:
    """The type and raw value one step down a path: a struct's field by wire name, a list's item, a map's value."""
    base, _ = _unwrap(typ)
    if name is not None:
        f = _fields(base).get(name) if isinstance(base, type) and issubclass(base, Struct) else None
        child = f.type if f is not None else Any
        return child, value.get(name, _NOWHERE) if type(value) is dict else _NOWHERE
    args = get_args(base)
    if get_origin(base) is list:
        return args[0], value[index] if type(value) is list and index < len(value) else _NOWHERE
    return (args[1] if len(args) == 2 else Any), _NOWHERE


def _fails(value: Any, typ: Any) -> bool:
    try:
        msgspec.convert(value, typ, builtin_types=_AS_BYTES)
    except msgspec.ValidationError:
        return True
    return False


def _explain(exc: msgspec.ValidationError, kind: str, raw: Any) -> MessageError:
    """A MessageError, naming the field by its path, for what msgspec refused in ``raw`` (the unpacked wire form,
    where the path finds the value to show)."""
    found = _ERROR.fullmatch(str(exc))
    what, path = found["what"], found["path"] or ""
    typ, value, where, last = KINDS[kind], raw, kind, None
    for name, index in _STEP.findall(path):
        if index == "...":  # a map's value: msgspec does not say whose, the first that fails its type does
            value_type = _step(typ, None)[0]
            key = next((k for k, v in value.items() if _fails(v, value_type)), _NOWHERE) \
                if type(value) is dict else _NOWHERE
            typ, value = value_type, value[key] if key is not _NOWHERE else _NOWHERE
            where += f"[{key!r}]" if key is not _NOWHERE else "[...]"
        elif name:
            typ, value = _step(typ, value, name=name)
            where, last = f"{where}.{name}", name
        else:
            typ, value = _step(typ, value, index=int(index))
            where += f"[{index}]"
    if found["key"]:  # a map's key
        key_type = get_args(_unwrap(typ)[0])[0] if len(get_args(_unwrap(typ)[0])) == 2 else Any
        value = next((k for k in value if _fails(k, key_type)), _NOWHERE) if type(value) is dict else _NOWHERE
        typ, where = key_type, f"{where} key"
    got = f", got {_show(value)}" if value is not _NOWHERE else ""
    base, meta = _unwrap(typ)

    if m := re.fullmatch(r"Object missing required field `(.+)`", what):
        name = m[1]
        if name == "v":
            return MessageError("version", f"{where}: unsupported message version None; this build speaks "
                                           f"v={VERSION}", kind)
        reason = "kind" if name == "kind" else "missing_field"
        return MessageError(reason, f"{where}: missing field {name!r}", kind)
    if m := re.fullmatch(r"Object contains unknown field `(.+)`", what):
        known = list(_fields(base)) if isinstance(base, type) and issubclass(base, Struct) else []
        noun = "part" if base is TickParts else "field"
        return MessageError("unknown_field", f"{where}: unknown {noun} {m[1]!r}; known: {known}", kind)
    if last == "v":  # a tick's part's (the message's own is checked first, by _check_envelope)
        return MessageError("version", f"{where}: unsupported message version {_show(value)}; this build speaks "
                                       f"v={VERSION}", kind)
    if last == "kind":
        return MessageError("kind", f"{where}: expected a {get_args(base)[0]!r} message{got}", kind)
    if what.startswith("Invalid enum value"):
        return MessageError("value", f"{where}: expected one of {list(get_args(base))}{got}", kind)
    if m := re.fullmatch(r"Expected `(\w+)`, got `(\w+)`", what):
        expected, actual = m[1], m[2]
        if expected == "object" and isinstance(base, type) and issubclass(base, (State, Cmd, Status)):
            return MessageError("not_map", f"{where}: expected a msgpack map, got {actual}", kind)
        shown = f", got {type(value).__name__} {_show(value)}" if value is not _NOWHERE else f", got {actual}"
        return MessageError("type", f"{where}: expected {_NOUNS.get(expected, expected)}{shown}", kind)
    if m := re.fullmatch(r"Expected `(\w+)` (>=|>|<=|<) (\S+)", what):
        if (type(value) is float and not math.isfinite(value)) or m[3] in (repr(_FLOAT_MAX), repr(-_FLOAT_MAX)):
            return MessageError("non_finite", f"{where}: expected a finite number{got}", kind)
        return MessageError("value", f"{where}: expected {_NOUNS.get(m[1], m[1])} {m[2]} {m[3]}{got}", kind)
    if m := re.fullmatch(r"Expected `(\w+)` of length (>=|<=) \d+", what):
        lo, hi = meta.get("min_length", 0), meta.get("max_length")
        size = f"at most {hi}" if lo == 0 else str(lo) if lo == hi else f"at least {lo}" if hi is None \
            else f"{lo} to {hi}"
        length = f", got {len(value)}" if value is not _NOWHERE and hasattr(value, "__len__") else ""
        return MessageError("size", f"{where}: expected {size} {_UNITS.get(m[1], 'items')}{length}", kind)
    if what.startswith("Expected `str` matching regex"):
        return MessageError("value", f"{where}: {_id_problem(value)}", kind)
    return MessageError("type", f"{where}: {what}", kind)


def _check_envelope(raw: Any, expected_kind: str | None) -> str:
    """The kind of an unpacked message whose map, version and kind are right; else MessageError."""
    if type(raw) is not dict:
        raise MessageError("not_map", f"expected a msgpack map, got {type(raw).__name__}", expected_kind)
    version = raw.get("v")
    if type(version) is not int or version != VERSION:
        raise MessageError("version", f"unsupported message version {_show(version)}; this build speaks "
                                      f"v={VERSION}", expected_kind)
    kind = raw.get("kind")
    if type(kind) is not str or kind not in KINDS:
        raise MessageError("kind", f"unknown message kind {_show(kind)}; known: {sorted(KINDS)}", expected_kind)
    if expected_kind is not None and kind != expected_kind:
        raise MessageError("kind", f"expected a {expected_kind!r} message, got {kind!r}", expected_kind)
    return kind


def _refusal(payload: bytes, expected_kind: str | None, exc: msgspec.DecodeError | None) -> MessageError:
    """Why msgspec refused a payload (or, with no ``exc``, why its kind cannot be told): the bytes, the map, the
    version and the kind first, then the field msgspec names."""
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True)
    except (ValueError, msgpack.UnpackException) as error:
        return MessageError("not_msgpack", f"payload is not msgpack ({error or type(error).__name__})", expected_kind)
    try:
        kind = _check_envelope(raw, expected_kind)
    except MessageError as error:
        return error
    if isinstance(exc, msgspec.ValidationError):
        return _explain(exc, kind, raw)
    return MessageError("not_msgpack", f"payload is not msgpack ({exc})", kind)


# --- decoding and encoding --------------------------------------------------------------------------------------
class _Envelope(Struct):
    kind: str


_ENVELOPE = msgspec.msgpack.Decoder(_Envelope)
_AS_BYTES = (bytes, bytearray, memoryview)  # for msgspec.convert: bytes as they are, never a base64 text


def decode(payload: bytes, expected_kind: str | None = None) -> dict[str, Any]:
    """A checked message from wire bytes; MessageError (a ValueError) says why anything is refused."""
    if not isinstance(payload, _AS_BYTES):
        raise MessageError("not_bytes", f"payload must be bytes, got {type(payload).__name__}", expected_kind)
    if len(payload) > MAX_PAYLOAD:
        raise MessageError("too_large", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}", expected_kind)
    kind = expected_kind
    if kind is None:
        try:
            kind = _ENVELOPE.decode(payload).kind
        except msgspec.DecodeError:
            kind = None
    spec = _SPECS.get(kind) if type(kind) is str else None
    if spec is None:
        raise _refusal(payload, expected_kind, None)
    try:
        s = spec.decoder.decode(payload)
    except msgspec.DecodeError as exc:  # ValidationError included
        raise _refusal(payload, expected_kind, exc) from None
    return _message(spec, s)


_SCALARS = frozenset((str, int, float, bool, type(None), bytes))


def _plain(value: Any) -> Any:
    """Numpy arrays and scalars, tuples and nested containers into plain Python."""
    if type(value) in _SCALARS:  # most fields of every message: no conversion, no isinstance chain
        return value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _json(value: Any) -> Any:
    """``_plain``, and raw bytes (an acoustic packet's) as base64 text, as the log's JSON Schema has them."""
    if isinstance(value, (bytes, bytearray)):
        return base64.b64encode(bytes(value)).decode("ascii")
    if isinstance(value, (list, tuple)):
        return [_json(v) for v in value]
    if isinstance(value, dict):
        return {k: _json(v) for k, v in value.items()}
    return _plain(value)


def to_json(msg: Mapping[str, Any]) -> dict[str, Any]:
    """A decoded message as JSON-ready data (lists, not arrays, bytes as base64 text): what the MCAP log holds."""
    return {k: _json(v) for k, v in msg.items()}


def _packer(columns: int) -> Callable[[Any], Any]:
    """Numbers of shape (n,) (one column) or (n, columns), as an array or nested lists, to the bytes of a
    little-endian float64 array. Anything else (another shape, bools, strings) is left as it is, for the check
    to refuse by name: packing must not turn a transposed matrix into rows or "1" into 1.0."""
    def pack(value: Any) -> Any:
        try:
            array = np.asarray(value)
        except (TypeError, ValueError, OverflowError):
            return _plain(value)
        if array.dtype.kind not in "fiu" or array.ndim != (1 if columns == 1 else 2) \
                or (columns > 1 and array.shape[1] != columns):
            return _plain(value)
        return np.ascontiguousarray(array, dtype=FLOAT64).tobytes()
    return pack


def _pack_parts(value: Any) -> Any:
    """A tick's parts in their wire form; a part that is no map, or of no part kind, is left as it is, for the
    check to refuse by name."""
    if not isinstance(value, dict):
        return value
    return {kind: _wire(kind, fields) if kind in TICK_PARTS and isinstance(fields, dict) else fields
            for kind, fields in value.items()}


_PACKERS: dict[str, dict[str, Callable[[Any], Any]]] = {
    kind: {name: _packer(columns) for name, (columns, _, _) in packed_fields(struct).items()}
    for kind, struct in KINDS.items()}
_PACKERS["tick"]["parts"] = _pack_parts


def _wire(kind: str, fields: Mapping[str, Any]) -> dict[str, Any]:
    """``v``, ``kind`` and the fields, the packed ones packed (numpy arrays and scalars elsewhere left as they
    are, for the encoder's hook)."""
    out = {"v": VERSION, "kind": kind, **fields}
    for name, pack in _PACKERS.get(kind, {}).items():  # the few packed fields, in place: the order stays the fields'
        if name in fields:
            out[name] = pack(fields[name])
    return out


def wire_message(kind: str, fields: Mapping[str, Any]) -> dict[str, Any]:
    """A message of ``kind`` with these fields in its wire form, unchecked, as plain Python (``v``, ``kind``,
    packed bytes for the packed fields, lists for arrays): what ``encode`` checks and sends."""
    return {name: _plain(value) for name, value in _wire(kind, fields).items()}


def wire_value(kind: str, name: str, value: Any) -> Any:
    """A field's value in its wire form: packed bytes for a packed field, plain Python for everything else."""
    return wire_message(kind, {name: value})[name]


_UNCHECKED = msgspec.msgpack.Encoder(enc_hook=plain)  # the given fields, numpy as plain numbers and lists
_ENCODER = msgspec.msgpack.Encoder()


def encode(kind: str, **fields: Any) -> bytes:
    """Check the fields as a receiver would and pack them; garbage raises MessageError here, not at the peer.

    The fields are packed as given and decoded as a receiver decodes them; what is sent is the decoded struct,
    so in the declared order, with a number field's integer as a float."""
    raw = _wire(kind, fields)
    spec = _SPECS.get(kind)
    if spec is None:
        _check_envelope(raw, kind)
    try:
        unchecked = _UNCHECKED.encode(raw)
    except (TypeError, OverflowError, msgspec.EncodeError) as exc:
        raise MessageError("type", f"{kind}: {exc}", kind) from None
    try:
        s = spec.decoder.decode(unchecked)
    except msgspec.DecodeError as exc:
        raise _refusal(unchecked, kind, exc) from None
    if spec.check is not None or spec.packed:
        _message(spec, s, arrays=False)
    payload = _ENCODER.encode(s)
    if len(payload) > MAX_PAYLOAD:
        raise MessageError("too_large", f"{kind}: encoded message of {len(payload)} bytes exceeds {MAX_PAYLOAD}",
                           kind)
    return payload


def decode_from(key: str, payload: bytes) -> dict[str, Any]:
    """Decode a sample by its key: the kind must match the key's, and a vehicle's id must match the key's id."""
    try:
        _, kind, vid = keys.parse(key)
    except ValueError as exc:
        raise MessageError("key", str(exc)) from None
    if kind not in KINDS:
        raise MessageError("key", f"key {key!r} carries no messages ({kind})", kind)
    msg = decode(payload, kind)
    if vid is not None and msg["id"] != vid:
        raise MessageError("id_mismatch", f"{kind} message with id {msg['id']!r} on the key of {vid!r}", kind)
    return msg


class RejectCounter:
    """Counts refused messages by kind and reason; safe to share between Zenoh callback threads."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[tuple[str, str], int] = {}
        self.last: str | None = None

    def add(self, error: MessageError, kind: str | None = None) -> None:
        key = (kind or error.kind or "unknown", error.reason)
        with self._lock:
            self._counts[key] = self._counts.get(key, 0) + 1
            self.last = str(error)

    def decode(self, key: str, payload: bytes) -> dict[str, Any] | None:
        """``decode_from``, counting a refusal and returning None instead of raising."""
        try:
            return decode_from(key, payload)
        except MessageError as exc:
            self.add(exc)
            return None

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())

    def as_dict(self) -> dict[str, dict[str, int]]:
        """``{kind: {reason: count}}``."""
        out: dict[str, dict[str, int]] = {}
        with self._lock:
            for (kind, reason), n in sorted(self._counts.items()):
                out.setdefault(kind, {})[reason] = n
        return out


# --- helpers for the frequent messages ----------------------------------------------------------------------------
def encode_state(vid: str, k: int, t: float, x: np.ndarray) -> bytes:
    """A state message from a model's full state vector: eta (6), nu (6), then its actuator states."""
    return encode("state", id=vid, k=k, t=t, **state_fields(x))


def state_fields(x: np.ndarray) -> dict[str, np.ndarray]:
    """A state message's vector fields from a model's full state vector: eta (6), nu (6), then its actuators."""
    x = np.asarray(x, dtype=float)
    return {"eta": x[ETA], "nu": x[NU], "act": x[NU.stop:]}


def encode_tick(vid: str, *, plan_k: int | None = None, sender: Mapping[str, str] | None = None,
                **parts: Mapping[str, Any]) -> bytes:
    """A vehicle's tick: each keyword (one of TICK_PARTS) gives a part's fields but its id, e.g.
    ``encode_tick("auv1", state={"k": 1, "t": 1.0, **state_fields(x)})``; ``plan_k``: the tick of the newest plan
    the vehicle has sent (none: it sends one every tick); ``sender``: its process's ``instance``, ``run`` and
    ``scenario`` (fleet/identity.py)."""
    extra = {} if plan_k is None else {"plan_k": plan_k}
    extra.update(sender or {})
    return encode("tick", id=vid, parts={kind: {"id": vid, **fields} if isinstance(fields, dict) else fields
                                         for kind, fields in parts.items()}, **extra)


def clock_plan_k(msg: Mapping[str, Any], vid: str) -> int:
    """The tick of vehicle ``vid``'s plan to use at the clock's tick: the clock's ``plans`` entry for it, or the
    clock's own tick when it carries none (every vehicle sends its first plan at the first tick)."""
    plans, ids = msg.get("plans"), msg.get("ids")
    if plans is None or not ids or vid not in ids:
        return msg["k"]
    return plans[ids.index(vid)]


def state_vector(msg: Mapping[str, Any]) -> np.ndarray:
    """The full state vector back from a decoded state message."""
    return np.concatenate([msg["eta"], msg["nu"], msg["act"]])


def encode_clock(k: int, t: float, envs: Mapping[str, np.ndarray], plans: Mapping[str, int] | None = None,
                 leader: np.ndarray | None = None, identity: Mapping[str, Any] | None = None,
                 packets: list[Mapping[str, Any]] | None = None) -> bytes:
    """Tick k at simulation time t, with each vehicle's environment array for the tick (layout in
    vehicles.models.base): one message for the whole fleet, not one per vehicle, because every message on the
    tick's critical path costs the supervisor, the router and each vehicle a wake-up. ``plans``: the tick of the
    plan of each vehicle (by id, for every id of ``envs``) that the others are to use at this tick; ``leader``:
    the leader's true NED position, for the followers' simulated relative fixes (none: no follower has one);
    ``identity``: the run's ``run``, ``scenario`` and the ``instances`` flying (one per id), fleet/identity.py;
    ``packets``: an acoustic link's packets that arrive by this tick (``to``, ``sender``, ``k``, ``data``)."""
    rows = [np.asarray(env, dtype=float) for env in envs.values()]
    if any(row.shape != (ENV_SIZE,) for row in rows):
        shapes = sorted({row.shape for row in rows if row.shape != (ENV_SIZE,)})
        raise MessageError("size", f"clock: expected environment arrays of {ENV_SIZE} numbers, got {shapes}",
                           "clock")
    extra = {} if plans is None else {"plans": [plans[vid] for vid in envs]}
    if leader is not None:
        extra["leader"] = leader
    if packets is not None:
        extra["packets"] = packets
    extra.update(identity or {})
    return encode("clock", k=k, t=t, ids=list(envs), env=np.stack(rows) if rows else np.empty((0, ENV_SIZE)),
                  **extra)


def clock_instances(msg: Mapping[str, Any]) -> dict[str, str] | None:
    """By vehicle id, the process a clock names as flying it ("": none now); None if the clock names none."""
    instances = msg.get("instances")
    return None if instances is None else dict(zip(msg["ids"], instances))


def clock_env(msg: Mapping[str, Any], vid: str) -> np.ndarray | None:
    """Vehicle ``vid``'s environment array from a decoded clock message (a writable copy), or None if the clock
    carries none for it."""
    ids = msg.get("ids")
    if not ids or vid not in ids:
        return None
    return np.array(msg["env"][ids.index(vid)])


def encode_formation(schedule: FormationSchedule, seq: int, instance: str | None = None) -> bytes:
    extra = {} if instance is None else {"instance": instance}
    return encode("formation", seq=seq, **schedule.to_dict(), **extra)


_last_request_seq = [0]


def encode_formation_request(schedule: FormationSchedule, sender: str | None = None, seq: int | None = None) -> bytes:
    """A formation request; ``seq`` by default the wall clock's nanoseconds, never less than one more than this
    process's last (a sender's requests number on across its processes, and a replay of one is refused)."""
    if seq is None:
        seq = max(time.time_ns(), _last_request_seq[0] + 1)
    _last_request_seq[0] = max(_last_request_seq[0], seq)
    extra = {} if sender is None else {"from": sender}
    return encode("formation_request", **schedule.to_dict(), seq=seq, **extra)


def decode_schedule(msg: Mapping[str, Any]) -> FormationSchedule:
    """The schedule of a decoded formation or formation_request message, with the schedule's own semantic checks
    (ordered phases, the same followers in every phase); a bad one is a MessageError with reason "value"."""
    try:
        return FormationSchedule.from_dict(msg)
    except ScheduleError as exc:
        raise MessageError("value", str(exc), msg.get("kind")) from None
