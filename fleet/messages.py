"""Wire messages: versioned msgpack maps, checked field by field on encode and on decode.

Every message is a plain msgpack map of str keys, floats, ints, strs, bools and lists (no ext types, strings as
str, ``use_bin_type=True``), so any msgpack library can read it. The exceptions are the plan's arrays, the bulk
of the traffic (every follower hears five plans a tick), and the clock's environment rows: they travel as msgpack
bin, little-endian float64 in row-major order, which numpy reads without a Python object per number
(``numpy.frombuffer(b, "<f8")``). A
message carries ``v`` (VERSION) and ``kind``; the fields of each kind are in KINDS, and docs/messages.md lists
them with their units. A receiver accepts exactly its own VERSION: every change to any message bumps it
(receivers reject unknown fields, so even a new optional field would break older ones).

Decoding returns a dict whose vector fields are read-only numpy float arrays, so callers need not check them
again; ``to_json`` turns such a dict back into plain lists: the MCAP log's JSON, which is also the wire form of
every field but the plan's packed arrays. Everything rejected raises MessageError with a short ``reason`` (one
of REASONS) for counting and a message that names the field and what was expected.

The frequent kinds (a vehicle's state, command, status and the tick that carries them, plans, the clock) are
decoded by msgspec, in C, into structs made from the same rules (``Field.fast``), and a field msgspec cannot check
fully (a plan's packed rows) by its own check after; only a message msgspec refuses goes through the Python
checks, which then say what is wrong. A tick decodes in half the time and encodes in 60 %, a plan and the clock
decode in 85 % and 75 %; a test holds the two paths to the same verdict and the same message on good and broken
messages.
"""

from __future__ import annotations

import math
import re
import sys
import threading
from dataclasses import dataclass, replace
from typing import Annotated, Any, Callable, Literal, Mapping

import msgpack
import msgspec
import numpy as np

from fleet import keys
from vehicles.arrays import first_beyond, first_non_finite, read_only_array, strictly_increasing
from vehicles.formation import FormationSchedule, ScheduleError
from vehicles.models.base import ENV_LIMITS, ENV_SIZE, ETA, NU
from vehicles.limits import MAX_OFFSETS, MAX_PHASES, MAX_PLAN_POINTS, MAX_VEHICLES

VERSION = 5  # 2: a plan's arrays packed float64 (bin); 3: the clock carries every vehicle's environment;
# 4: a vehicle sends its command, status and state of a tick as one ``tick`` message; 5: plans are sent when they
# change, and the clock says which plan of each vehicle is the one to use (tick.plan_k, clock.plans)
MAX_PAYLOAD = 1 << 20  # bytes; larger payloads are rejected before unpacking
MAX_TEXT = 64
REASONS = ("not_bytes", "too_large", "not_msgpack", "not_map", "version", "kind", "missing_field",
           "unknown_field", "type", "non_finite", "size", "value", "key", "id_mismatch")


class MessageError(ValueError):
    """A payload or message that is not a valid fleet message; ``reason`` is one of REASONS."""

    def __init__(self, reason: str, detail: str, kind: str | None = None) -> None:
        super().__init__(detail)
        self.reason = reason
        self.kind = kind


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _wrong_type(where: str, expected: str, x: Any) -> MessageError:
    return MessageError("type", f"{where}: expected {expected}, got {type(x).__name__} {_show(x)}")


def _sized(x: Any, where: str, typ: type, noun: str, lo: int, hi: int, unit: str) -> Any:
    """x if it is exactly of type typ with lo to hi elements (items, characters, entries)."""
    if type(x) is not typ:
        raise _wrong_type(where, noun, x)
    if not lo <= len(x) <= hi:
        size = f"at most {hi}" if lo == 0 else str(lo) if lo == hi else f"{lo} to {hi}"
        raise MessageError("size", f"{where}: expected {size} {unit}, got {len(x)}")
    return x


# --- field checkers: each turns a wire value into its decoded form and knows its JSON Schema ----------------------
@dataclass(frozen=True)
class Field:
    """``check`` turns a wire value into its decoded form; ``schema`` is the JSON Schema of the logged (JSON) form;
    ``pack`` turns a value given to ``encode`` into its wire form (None: plain Python, as it is).

    ``fast``: a msgspec type for the wire value, and ``fast_out(value, where)`` what ``check`` makes of a value
    msgspec has converted to that type (None: the value as it is). Either msgspec accepts only what ``check``
    accepts, or (``fast_checks``) ``fast_out`` is ``check`` itself, for a rule msgspec cannot state (a packed
    array's rows and finiteness, distinct ids). A kind whose every field has a fast type is checked by msgspec, in
    C, first (``_FAST``); the Python checks run only when msgspec refuses, and say why."""

    check: Callable[[Any, str], Any]
    schema: Mapping[str, Any]
    required: bool = True
    pack: Callable[[Any], Any] | None = None
    fast: Any = None
    fast_out: Callable[[Any, str], Any] | None = None
    fast_checks: bool = False


_FLOAT_MAX = sys.float_info.max
_FAST_FLOAT = Annotated[float, msgspec.Meta(ge=-_FLOAT_MAX, le=_FLOAT_MAX)]  # finite (NaN fails both bounds)


def optional(field: Field) -> Field:
    return replace(field, required=False)


def _is_number(x: Any) -> bool:
    return type(x) is float or type(x) is int  # not bool, not numpy scalars (encode turns those into Python)


def _finite(x: Any, where: str) -> float:
    if type(x) is float and math.isfinite(x):  # the common case first; the rest says what is wrong
        return x
    if not _is_number(x):
        raise _wrong_type(where, "a number", x)
    try:
        value = float(x)
    except OverflowError:
        value = math.inf
    if not math.isfinite(value):
        raise MessageError("non_finite", f"{where}: expected a finite number, got {_show(x)}")
    return value


def number(minimum: float | None = None, exclusive: bool = False) -> Field:
    def check(x: Any, where: str) -> float:
        value = _finite(x, where)
        if minimum is not None and (value <= minimum if exclusive else value < minimum):
            raise MessageError("value", f"{where}: expected a number {'>' if exclusive else '>='} {minimum}, "
                                        f"got {value!r}")
        return value
    schema: dict[str, Any] = {"type": "number"}
    bounds: dict[str, float] = {"ge": -_FLOAT_MAX, "le": _FLOAT_MAX}
    if minimum is not None:
        schema["exclusiveMinimum" if exclusive else "minimum"] = minimum
        bounds.pop("ge")
        bounds["gt" if exclusive else "ge"] = minimum
    return Field(check, schema, pack=_as_float, fast=Annotated[float, msgspec.Meta(**bounds)])


def _as_float(value: Any) -> Any:
    """A number field's wire form: an integer goes as a float (anything else as it is, for the check to name)."""
    if type(value) is float:
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return float(value)
    return _plain(value)


def _as_float_list(value: Any) -> Any:
    """A vector field's wire form: an array goes as a list of floats, whatever its dtype."""
    if isinstance(value, np.ndarray):
        return (value if value.dtype == np.float64 else value.astype(float)).tolist()
    return _plain(value)


def count() -> Field:
    """An integer >= 0 (tick index, counters)."""
    def check(x: Any, where: str) -> int:
        if type(x) is not int:
            raise _wrong_type(where, "an integer", x)
        if x < 0:
            raise MessageError("value", f"{where}: expected an integer >= 0, got {x}")
        return x
    return Field(check, {"type": "integer", "minimum": 0}, fast=Annotated[int, msgspec.Meta(ge=0)])


def _string(x: Any, where: str, max_len: int) -> str:
    if type(x) is str and len(x) <= max_len:
        return x
    return _sized(x, where, str, "a string", 0, max_len, "characters")


def text(max_len: int = MAX_TEXT) -> Field:
    return Field(lambda x, where: _string(x, where, max_len), {"type": "string", "maxLength": max_len},
                 fast=Annotated[str, msgspec.Meta(max_length=max_len)])


_VALID_IDS: set[str] = set()  # ids checked once: a fleet's messages name the same few dozen ids every tick
MAX_VALID_IDS = 4096  # then forgotten and checked again (a flood of distinct valid ids cannot grow the set)


def ident() -> Field:
    """A vehicle id, valid inside a key."""
    def check(x: Any, where: str) -> str:
        if type(x) is str and x in _VALID_IDS:  # a str equals only a str: an id checked before
            return x
        _string(x, where, MAX_TEXT)
        try:
            keys.check_id(x)
        except ValueError as exc:
            raise MessageError("value", f"{where}: {exc}") from None
        if len(_VALID_IDS) >= MAX_VALID_IDS:
            _VALID_IDS.clear()
        _VALID_IDS.add(x)
        return x
    return Field(check, {"type": "string", "pattern": f"^{keys.ID_PATTERN}$"},
                 fast=Annotated[str, msgspec.Meta(pattern=rf"\A{keys.ID_PATTERN}\Z", max_length=MAX_TEXT)])


def id_list(max_items: int) -> Field:
    """Distinct vehicle ids: checked with one regular-expression match over the whole list (the clock carries
    every vehicle's id, and every vehicle reads every clock)."""
    joined = re.compile(f"{keys.ID_PATTERN}(?:,{keys.ID_PATTERN})*")
    last_valid: list[list[str]] = [[]]  # a fleet's clock names the same ids every tick: compared, not re-checked

    def check(x: Any, where: str) -> list[str]:
        items = _list(x, where, 1, max_items)
        if items == last_valid[0]:  # equal lists of the same str ids (a str never equals a non-str)
            return items
        if not all(type(v) is str for v in items) or not joined.fullmatch(",".join(items)):
            bad = next(i for i, v in enumerate(items) if type(v) is not str or not keys.valid_id(v))
            ident().check(items[bad], f"{where}[{bad}]")  # raises, naming what is wrong with it
        if len(set(items)) != len(items):
            raise MessageError("value", f"{where}: ids must be distinct")
        last_valid[0] = list(items)
        return items
    return Field(check, {**_array_schema(ident().schema, 1, max_items), "uniqueItems": True},
                 # the ids by the check itself: a clock's are the last clock's, compared at once, where msgspec
                 # would match each against the pattern (twice the clock's decoding time)
                 fast=Annotated[list[str], msgspec.Meta(min_length=1, max_length=max_items)],
                 fast_out=check, fast_checks=True)


_INT_TYPE = frozenset((int,))


def counts(max_items: int) -> Field:
    """A list of integers >= 0 (the clock's plan ticks, one per id)."""
    def check(x: Any, where: str) -> list[int]:
        items = _list(x, where, 0, max_items)
        if not _INT_TYPE.issuperset(map(type, items)):  # C-level; bools are not ints here
            i = next(i for i, v in enumerate(items) if type(v) is not int)
            raise _wrong_type(f"{where}[{i}]", "an integer", items[i])
        if items and min(items) < 0:
            i = next(i for i, v in enumerate(items) if v < 0)
            raise MessageError("value", f"{where}[{i}]: expected an integer >= 0, got {items[i]}")
        return items
    return Field(check, _array_schema({"type": "integer", "minimum": 0}, 0, max_items),
                 fast=Annotated[list[count().fast], msgspec.Meta(max_length=max_items)])


def boolean() -> Field:
    def check(x: Any, where: str) -> bool:
        if type(x) is not bool:
            raise _wrong_type(where, "true or false", x)
        return x
    return Field(check, {"type": "boolean"}, fast=bool)


def choice(*values: str) -> Field:
    def check(x: Any, where: str) -> str:
        if type(x) is not str or x not in values:
            raise MessageError("value", f"{where}: expected one of {list(values)}, got {_show(x)}")
        return x
    return Field(check, {"enum": list(values)})


def _list(x: Any, where: str, lo: int, hi: int) -> list:
    return _sized(x, where, list, "a list", lo, hi, "items")


_NUMBER_TYPES = frozenset((float, int))
_FLOAT_TYPE = frozenset((float,))


def _numbers(x: Any, where: str, lo: int, hi: int) -> list:
    items = _list(x, where, lo, hi)
    if not _NUMBER_TYPES.issuperset(map(type, items)):  # fast, C-level check; the search below names the culprit
        i = next(i for i, v in enumerate(items) if not _is_number(v))
        raise _wrong_type(f"{where}[{i}]", "a number", items[i])
    return items


def _finite_array(values: list, where: str) -> np.ndarray:
    """A read-only float array of checked numbers, refused if any is infinite or NaN."""
    try:
        array = np.array(values, dtype=float)
    except OverflowError:
        raise MessageError("non_finite", f"{where}: a number too large for a float") from None
    if not all(map(math.isfinite, values)):  # C-level for the short vectors of every tick; numpy finds which
        _refuse_non_finite(array, where)
    array.flags.writeable = False
    return array


def _refuse_non_finite(array: np.ndarray, where: str) -> None:
    """MessageError naming the first infinite or NaN element of ``array`` by its index, if there is one."""
    index = first_non_finite(array)
    if index is not None:
        raise MessageError("non_finite", f"{where}{list(index)}: expected a finite number, "
                                         f"got {float(array[index])}")


def _array_schema(items: Mapping[str, Any], lo: int, hi: int) -> dict[str, Any]:
    return {"type": "array", "items": dict(items), "minItems": lo, "maxItems": hi}


def vector(lo: int, hi: int | None = None) -> Field:
    """A list of lo (to hi) finite numbers, decoded to a read-only float array."""
    top = lo if hi is None else hi

    def check(x: Any, where: str) -> np.ndarray:
        # the common case first, in C-level passes: a list of the right length of finite floats
        if type(x) is list and lo <= len(x) <= top and _FLOAT_TYPE.issuperset(map(type, x)) \
                and all(map(math.isfinite, x)):
            return read_only_array(x)
        return _finite_array(_numbers(x, where, lo, top), where)
    return Field(check, _array_schema({"type": "number"}, lo, top), pack=_as_float_list,
                 fast=Annotated[list[_FAST_FLOAT], msgspec.Meta(min_length=lo, max_length=top)],
                 fast_out=lambda values, where: read_only_array(values))


FLOAT64 = np.dtype("<f8")


def _packer(columns: int) -> Callable[[Any], Any]:
    """Numbers of shape (n,) (one column) or (n, columns), as an array or nested lists, to the bytes of a
    little-endian float64 array. Anything else (another shape, bools, strings) is left as it is, for the check
    to refuse by name: packing must not turn a transposed matrix into rows or "1" into 1.0."""
    shape_ok = (lambda a: a.ndim == 1) if columns == 1 else (lambda a: a.ndim == 2 and a.shape[1] == columns)

    def pack(value: Any) -> Any:
        try:
            array = np.asarray(value)
        except (TypeError, ValueError, OverflowError):
            return _plain(value)
        if array.dtype.kind not in "fiu" or not shape_ok(array):
            return _plain(value)
        return np.ascontiguousarray(array, dtype=FLOAT64).tobytes()
    return pack


def packed(columns: int, lo: int, hi: int) -> Field:
    """lo to hi rows of ``columns`` finite float64 numbers, sent packed (msgpack bin), decoded to a read-only
    array: (n,) when ``columns`` is 1, else (n, columns)."""
    def check(x: Any, where: str) -> np.ndarray:
        if type(x) is not bytes:
            raise _wrong_type(where, "packed float64 bytes (msgpack bin)", x)
        row = FLOAT64.itemsize * columns
        if len(x) % row:
            raise MessageError("size", f"{where}: {len(x)} bytes is not a whole number of rows of {columns} "
                                       f"float64")
        n = len(x) // row
        if not lo <= n <= hi:
            raise MessageError("size", f"{where}: expected {lo} to {hi} {'items' if columns == 1 else 'rows'}, "
                                       f"got {n}")
        array = np.frombuffer(x, dtype=FLOAT64)  # read-only: it views the payload's bytes
        if columns > 1:
            array = array.reshape(n, columns)
        _refuse_non_finite(array, where)
        return array
    schema = _array_schema({"type": "number"}, lo, hi) if columns == 1 else \
        _array_schema(vector(columns).schema, lo, hi)
    return Field(check, schema, pack=_packer(columns), fast=bytes, fast_out=check, fast_checks=True)


def _map(x: Any, where: str, max_entries: int) -> dict:
    return _sized(x, where, dict, "a map", 0, max_entries, "entries")


def float_map(max_entries: int) -> Field:
    """A map of short names to finite numbers (e.g. slack variables by constraint)."""
    def check(x: Any, where: str) -> dict[str, float]:
        return {_string(k, f"{where} key", MAX_TEXT): _finite(v, f"{where}[{k!r}]")
                for k, v in _map(x, where, max_entries).items()}
    return Field(check, {"type": "object", "maxProperties": max_entries, "propertyNames": {"maxLength": MAX_TEXT},
                         "additionalProperties": {"type": "number"}},
                 fast=Annotated[dict[Annotated[str, msgspec.Meta(max_length=MAX_TEXT)], _FAST_FLOAT],
                                msgspec.Meta(max_length=max_entries)])


_OFFSET = vector(3)
_ID = ident()
_START = number()


def phases() -> Field:
    """The schedule's phases, structurally: ``[{"t": start_s, "offsets": {id: [surge, sway, heave]}}]``.

    They stay plain lists (the schedule's own ``from_dict`` form); ``decode_schedule`` does the semantic checks.
    """
    def check(x: Any, where: str) -> list[dict[str, Any]]:
        out = []
        for i, phase in enumerate(_list(x, where, 1, MAX_PHASES)):
            at = f"{where}[{i}]"
            phase = _map(phase, at, 2)
            if set(phase) != {"t", "offsets"}:
                raise MessageError("missing_field" if len(phase) < 2 else "unknown_field",
                                   f"{at}: expected exactly the fields ['offsets', 't'], got "
                                   f"{sorted(map(str, phase))}")
            offsets = _map(phase["offsets"], f"{at}.offsets", MAX_OFFSETS)
            out.append({"t": _START.check(phase["t"], f"{at}.t"),
                        "offsets": {_ID.check(k, f"{at}.offsets key"): _OFFSET.check(v, f"{at}.offsets[{k!r}]").tolist()
                                    for k, v in offsets.items()}})
        return out
    offsets = {"type": "object", "maxProperties": MAX_OFFSETS, "propertyNames": _ID.schema,
               "additionalProperties": _OFFSET.schema}
    item = {"type": "object", "properties": {"t": _START.schema, "offsets": offsets},
            "required": ["t", "offsets"], "additionalProperties": False}
    return Field(check, _array_schema(item, 1, MAX_PHASES))


TICK_PARTS = ("cmd", "status", "state")  # what a vehicle reports of one tick, in one sample


def tick_parts() -> Field:
    """A tick's parts: a map from part kind (TICK_PARTS) to a whole message of that kind, checked as if it had come
    on its own (its version and kind included). One sample instead of three: each message a vehicle sends costs
    it, the router and the supervisor a wake-up and a pass through the network stack (docs/messages.md)."""
    def check(x: Any, where: str) -> dict[str, dict[str, Any]]:
        out = {}
        unknown = [kind for kind in x if kind not in TICK_PARTS] if type(x) is dict else []
        if unknown:  # named before the size is checked: a fourth part is an unknown one
            raise MessageError("unknown_field", f"{where}: unknown part {_show(unknown[0])}; known: {list(TICK_PARTS)}")
        for kind, raw in _map(x, where, len(TICK_PARTS)).items():
            try:
                out[kind] = _validate(raw, kind)
            except MessageError as exc:
                raise MessageError(exc.reason, f"{where}.{kind}: {exc}") from None
        if not out:  # (also a rule of the tick's cross-check, for the fast path)
            raise MessageError("size", f"{where}: expected at least one part of {list(TICK_PARTS)}")
        return {kind: out[kind] for kind in TICK_PARTS if kind in out}  # in one order, as the fast path has them

    def pack(value: Any) -> Any:
        if not isinstance(value, dict):
            return value
        # a part that is no map, or of no part kind, is left as it is, for the check to refuse by name
        return {kind: wire_message(kind, fields) if kind in TICK_PARTS and isinstance(fields, dict) else fields
                for kind, fields in value.items()}

    schema = {"type": "object", "minProperties": 1, "additionalProperties": False,
              "properties": {kind: {"type": "object"} for kind in TICK_PARTS}}
    return Field(check, schema, pack=pack, fast=_TICK_PARTS)


_TICK_PARTS = object()  # tick_parts' msgspec type: made by _fast_kinds from the parts' own


# --- the message kinds ------------------------------------------------------------------------------------------
_VEHICLE = {"id": ident(), "k": count(), "t": number()}
_SCHEDULE = {"transition": choice("instant", "smooth"), "blend_time": number(0.0, exclusive=True),
             "phases": phases()}

KINDS: dict[str, dict[str, Field]] = {
    "state": {**_VEHICLE, "eta": vector(6), "nu": vector(6), "act": vector(0, 16)},
    "plan": {**_VEHICLE, "times": packed(1, 2, MAX_PLAN_POINTS), "eta": packed(6, 2, MAX_PLAN_POINTS),
             "nu": packed(6, 2, MAX_PLAN_POINTS)},
    "cmd": {**_VEHICLE, "u": vector(1, 16)},
    "status": {**_VEHICLE, "solve_ms": number(0.0), "cpu_ms": optional(number(0.0)), "qp_ms": number(0.0),
               "status": text(), "mode": text(),
               "iterations": count(), "slack": float_map(16), "rejected": count(),
               "deadline_misses": optional(count()), "late_inputs": optional(count())},
    "formation": {"seq": count(), **_SCHEDULE},
    "formation_request": {**_SCHEDULE, "from": optional(text())},
    "clock": {"k": count(), "t": number(), "stop": optional(boolean()),
              "ids": optional(id_list(MAX_VEHICLES)), "env": optional(packed(ENV_SIZE, 1, MAX_VEHICLES)),
              "plans": optional(counts(MAX_VEHICLES))},
    "control": {"command": choice("stop")},
    "tick": {"id": ident(), "parts": tick_parts(), "plan_k": optional(count())},
}


@dataclass(frozen=True)
class _Layout:
    """A kind's fields as ``_validate`` walks them, worked out once: every message of every tick goes through it
    (set checks in C instead of a Python loop over the fields for the unknown and the missing ones)."""

    fields: tuple[tuple[str, Field, str], ...]  # (name, field, where: "kind.name" for error messages)
    allowed: frozenset[str]
    required: frozenset[str]


_PACKERS = {kind: {name: f.pack for name, f in fields.items() if f.pack is not None} for kind, fields in KINDS.items()}
_LAYOUTS = {kind: _Layout(tuple((name, f, f"{kind}.{name}") for name, f in fields.items()),
                          frozenset(fields) | {"v", "kind"},
                          frozenset(name for name, f in fields.items() if f.required))
            for kind, fields in KINDS.items()}


@dataclass(frozen=True)
class _Fast:
    """A kind's msgspec struct, and how a converted struct becomes the message ``_validate`` would make."""

    kind: str
    struct: type
    optional: tuple[str, ...]  # fields that may be absent (UNSET in the struct, left out of the message)
    convert: tuple[tuple[str, Callable[[Any, str], Any], str], ...]  # (name, fast_out, where) where one is needed
    checks: bool  # some fast_out checks a rule msgspec cannot (Field.fast_checks)
    decoder: msgspec.msgpack.Decoder  # wire bytes straight to the struct, checked (faster than msgpack's unpackb)

    def message(self, struct: Any) -> dict[str, Any]:
        """The message from a struct msgspec accepted; MessageError from a field's own check, in field order."""
        msg = msgspec.structs.asdict(struct)  # v, kind, then the kind's fields in order, as _validate makes them
        for name in self.optional:
            if msg[name] is msgspec.UNSET:
                del msg[name]
        try:
            for name, out, where in self.convert:
                if name in msg:
                    msg[name] = out(msg[name], where)
        except MessageError as exc:
            exc.kind = self.kind
            raise
        return msg


def _fast_kinds() -> dict[str, _Fast]:
    """A msgspec struct for every kind whose fields all have a fast type: the frequent ones (a vehicle's state,
    command, status and the tick that carries them, plans, the clock). A tick's many numbers cost the Python
    checks 50 to 70 us; msgspec checks them in a few."""
    made: dict[str, _Fast] = {}

    def struct(kind: str, fast_types: dict[str, Any], outs: dict[str, Callable[[Any, str], Any] | None]) -> None:
        fields: list[tuple[Any, ...]] = [("v", Literal[VERSION]), ("kind", Literal[kind])]
        for name, f in KINDS[kind].items():
            typ = fast_types[name]
            fields.append((name, typ) if f.required else (name, typ | msgspec.UnsetType, msgspec.UNSET))
        typ = msgspec.defstruct(f"Fast_{kind}", fields, forbid_unknown_fields=True, kw_only=True)
        made[kind] = _Fast(kind, typ, tuple(name for name, f in KINDS[kind].items() if not f.required),
                           tuple((name, out, f"{kind}.{name}") for name, out in outs.items() if out is not None),
                           any(f.fast_checks for f in KINDS[kind].values()), msgspec.msgpack.Decoder(typ))

    for kind, fields in KINDS.items():
        if all(f.fast is not None and f.fast is not _TICK_PARTS for f in fields.values()):
            struct(kind, {name: f.fast for name, f in fields.items()}, {name: f.fast_out for name, f in fields.items()})
    parts = msgspec.defstruct("Fast_parts", [(kind, made[kind].struct | msgspec.UnsetType, msgspec.UNSET)
                                             for kind in TICK_PARTS], forbid_unknown_fields=True, kw_only=True)

    def parts_out(value: Any, where: str) -> dict[str, dict[str, Any]]:
        return {kind: made[kind].message(part) for kind in TICK_PARTS
                if (part := getattr(value, kind)) is not msgspec.UNSET}

    for kind, fields in KINDS.items():
        if any(f.fast is _TICK_PARTS for f in fields.values()) and all(f.fast is not None for f in fields.values()):
            struct(kind, {name: parts if f.fast is _TICK_PARTS else f.fast for name, f in fields.items()},
                   {name: parts_out if f.fast is _TICK_PARTS else f.fast_out for name, f in fields.items()})
    return made


_FAST = _fast_kinds()
_AS_BYTES = (bytes, bytearray, memoryview)  # for msgspec.convert: bytes as they are (by default it would take a
# base64 text for bytes, which the packed fields' checks refuse)


def _check_plan(msg: dict[str, Any]) -> None:
    times = msg["times"]
    n = len(times)
    if msg["eta"].shape[0] != n or msg["nu"].shape[0] != n:
        raise MessageError("size", f"plan: times has {n} entries but eta has {msg['eta'].shape[0]} rows and nu "
                                   f"{msg['nu'].shape[0]}; they must match")
    if not strictly_increasing(times):
        raise MessageError("value", "plan.times: must be strictly increasing")


def _check_tick(msg: dict[str, Any]) -> None:
    """At least one part; every part is the tick's vehicle's, and of one tick k: cmd and status of k, the state
    after it (k + 1)."""
    parts = msg["parts"]
    if not parts:
        raise MessageError("size", f"tick.parts: expected at least one part of {list(TICK_PARTS)}")
    for kind, part in parts.items():
        if part["id"] != msg["id"]:
            raise MessageError("id_mismatch", f"tick of {msg['id']!r} carries a {kind} of {part['id']!r}")
    ticks = {kind: part["k"] - (kind == "state") for kind, part in parts.items()}
    if len(set(ticks.values())) > 1:
        found = ", ".join(f"{kind} {parts[kind]['k']}" for kind in ticks)
        raise MessageError("value", f"tick: the parts are of different ticks ({found}); a tick's cmd and status "
                                    f"are of tick k and its state of k + 1")
    k = next(iter(ticks.values()))  # the tick's k, every part's
    if msg.get("plan_k", 0) > k + 1:  # plan k + 1 goes out before the tick of k
        raise MessageError("value", f"tick.plan_k: plan {msg['plan_k']} is ahead of the tick's state ({k + 1}); "
                                    f"a vehicle's plans are of ticks it has reached")


def _check_clock(msg: dict[str, Any]) -> None:
    if ("ids" in msg) != ("env" in msg):
        raise MessageError("missing_field", "clock: ids and env come together (one environment row per id)")
    if "plans" in msg and "ids" not in msg:
        raise MessageError("missing_field", "clock: plans come with ids (one plan tick per id)")
    if "ids" not in msg:
        return
    env = msg["env"]
    if len(msg["ids"]) != env.shape[0]:
        raise MessageError("size", f"clock: {len(msg['ids'])} ids but {env.shape[0]} environment rows")
    plans = msg.get("plans")
    if plans is not None:
        if len(plans) != len(msg["ids"]):
            raise MessageError("size", f"clock: {len(msg['ids'])} ids but {len(plans)} plan ticks")
        if plans and max(plans) > msg["k"]:
            raise MessageError("value", f"clock.plans: a plan of tick {max(plans)} is ahead of the clock's tick "
                                        f"{msg['k']}")
    beyond = first_beyond(env, ENV_LIMITS)
    if beyond is not None:
        row, col = beyond
        raise MessageError("value", f"clock.env[{row}, {col}]: {float(env[row, col])!r} is beyond the physical "
                                    f"limit {ENV_LIMITS[col]:g} of that column")


_CROSS_CHECKS: dict[str, Callable[[dict[str, Any]], None]] = {"plan": _check_plan, "clock": _check_clock,
                                                              "tick": _check_tick}


def _validate(raw: Any, expected_kind: str | None) -> dict[str, Any]:
    """The checked message from its unpacked wire form: by msgspec where the kind has a fast struct and it accepts
    the message, else (or to say what is wrong) by the Python checks."""
    kind = raw.get("kind") if type(raw) is dict else None
    fast = _FAST.get(kind) if type(kind) is str and (expected_kind is None or kind == expected_kind) else None
    if fast is not None:
        try:
            return _cross_checked(kind, fast.message(msgspec.convert(raw, fast.struct, builtin_types=_AS_BYTES)))
        except msgspec.ValidationError:
            pass
    return _validate_by_fields(raw, expected_kind)


def _passes_fast_check(kind: str, raw: dict[str, Any]) -> bool:
    """Whether msgspec alone accepts a wire form and the kind's cross-checks hold on it (they raise if not; they
    read only ids and ticks, the same in the wire form as in the message): the sender's check, which needs no
    decoded message. A kind with rules msgspec cannot state (a plan's arrays) goes through the Python checks,
    which cost no more there."""
    fast = _FAST.get(kind)
    if fast is None or fast.checks:
        return False
    try:
        msgspec.convert(raw, fast.struct, builtin_types=_AS_BYTES)
    except msgspec.ValidationError:
        return False
    _cross_checked(kind, raw)
    return True


def _cross_checked(kind: str, msg: dict[str, Any]) -> dict[str, Any]:
    if kind in _CROSS_CHECKS:
        try:
            _CROSS_CHECKS[kind](msg)
        except MessageError as exc:
            exc.kind = kind
            raise
    return msg


def _validate_by_fields(raw: Any, expected_kind: str | None) -> dict[str, Any]:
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
    layout = _LAYOUTS[kind]
    if not layout.allowed.issuperset(raw):
        unknown = [name for name in raw if name not in layout.allowed]
        raise MessageError("unknown_field", f"{kind}: unknown field(s) {sorted(map(str, unknown))}; known: "
                                            f"{list(KINDS[kind])}", kind)
    if not layout.required.issubset(raw):
        missing = [name for name, f in KINDS[kind].items() if f.required and name not in raw]
        raise MessageError("missing_field", f"{kind}: missing field(s) {missing}", kind)
    msg: dict[str, Any] = {"v": VERSION, "kind": kind}
    try:
        for name, f, where in layout.fields:
            if name in raw:
                msg[name] = f.check(raw[name], where)
        if kind in _CROSS_CHECKS:
            _CROSS_CHECKS[kind](msg)
    except MessageError as exc:
        exc.kind = kind
        raise
    return msg


def decode(payload: bytes, expected_kind: str | None = None) -> dict[str, Any]:
    """A checked message from wire bytes; MessageError (a ValueError) says why anything is refused."""
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise MessageError("not_bytes", f"payload must be bytes, got {type(payload).__name__}", expected_kind)
    if len(payload) > MAX_PAYLOAD:
        raise MessageError("too_large", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}", expected_kind)
    fast = _FAST.get(expected_kind) if type(expected_kind) is str else None
    if fast is not None:  # the bytes straight to the kind's struct; anything it refuses, the checks below name
        try:
            return _cross_checked(expected_kind, fast.message(fast.decoder.decode(payload)))
        except msgspec.DecodeError:  # ValidationError included
            pass
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True)
    except (ValueError, msgpack.UnpackException) as exc:
        raise MessageError("not_msgpack", f"payload is not msgpack ({exc or type(exc).__name__})",
                           expected_kind) from None
    # msgspec has refused it already (the same struct): only the Python checks are left to say why
    return _validate(raw, expected_kind) if fast is None else _validate_by_fields(raw, expected_kind)


_SCALARS = frozenset((str, int, float, bool, type(None)))


def _plain(value: Any) -> Any:
    """Numpy arrays and scalars, tuples and nested containers into plain Python for checking."""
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


def to_json(msg: Mapping[str, Any]) -> dict[str, Any]:
    """A decoded message as JSON-ready data (lists, not arrays): what the MCAP log holds."""
    return {k: _plain(v) for k, v in msg.items()}


def wire_value(kind: str, name: str, value: Any) -> Any:
    """A field's value in its wire form, by the field's own ``pack`` (packed bytes for a plan's arrays, floats
    for numbers, so that an integer array is sent as floats); plain Python for everything else."""
    return wire_message(kind, {name: value})[name]


def wire_message(kind: str, fields: Mapping[str, Any]) -> dict[str, Any]:
    """A message of ``kind`` with these fields in its wire form (``v``, ``kind``, each field's ``wire_value``),
    unchecked: what ``encode`` checks and packs, and what a tick carries as each of its parts."""
    packers = _PACKERS.get(kind, {})
    out = {"v": VERSION, "kind": kind}
    for name, value in fields.items():  # wire_value, with the kind's packers looked up once
        pack = packers.get(name)
        out[name] = pack(value) if pack is not None else _plain(value)
    return out


def encode(kind: str, **fields: Any) -> bytes:
    """Check the fields as a receiver would and pack them; garbage raises MessageError here, not at the peer."""
    raw = wire_message(kind, fields)
    if not _passes_fast_check(kind, raw):
        _validate_by_fields(raw, kind)  # raises, saying what is wrong (or accepts what msgspec could not type)
    payload = msgpack.packb(raw, use_bin_type=True)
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


def encode_tick(vid: str, *, plan_k: int | None = None, **parts: Mapping[str, Any]) -> bytes:
    """A vehicle's tick: each keyword (one of TICK_PARTS) gives a part's fields but its id, e.g.
    ``encode_tick("auv1", state={"k": 1, "t": 1.0, **state_fields(x)})``; ``plan_k``: the tick of the newest plan
    the vehicle has sent (none: it sends one every tick)."""
    extra = {} if plan_k is None else {"plan_k": plan_k}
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


def encode_clock(k: int, t: float, envs: Mapping[str, np.ndarray], plans: Mapping[str, int] | None = None) -> bytes:
    """Tick k at simulation time t, with each vehicle's environment array for the tick (layout in
    vehicles.models.base): one message for the whole fleet, not one per vehicle, because every message on the
    tick's critical path costs the supervisor, the router and each vehicle a wake-up. ``plans``: the tick of the
    plan of each vehicle (by id, for every id of ``envs``) that the others are to use at this tick."""
    rows = [np.asarray(env, dtype=float) for env in envs.values()]
    if any(row.shape != (ENV_SIZE,) for row in rows):
        shapes = sorted({row.shape for row in rows if row.shape != (ENV_SIZE,)})
        raise MessageError("size", f"clock: expected environment arrays of {ENV_SIZE} numbers, got {shapes}",
                           "clock")
    extra = {} if plans is None else {"plans": [plans[vid] for vid in envs]}
    return encode("clock", k=k, t=t, ids=list(envs), env=np.stack(rows) if rows else np.empty((0, ENV_SIZE)),
                  **extra)


def clock_env(msg: Mapping[str, Any], vid: str) -> np.ndarray | None:
    """Vehicle ``vid``'s environment array from a decoded clock message (a writable copy), or None if the clock
    carries none for it."""
    ids = msg.get("ids")
    if not ids or vid not in ids:
        return None
    return np.array(msg["env"][ids.index(vid)])


def encode_formation(schedule: FormationSchedule, seq: int) -> bytes:
    return encode("formation", seq=seq, **schedule.to_dict())


def encode_formation_request(schedule: FormationSchedule, sender: str | None = None) -> bytes:
    extra = {} if sender is None else {"from": sender}
    return encode("formation_request", **schedule.to_dict(), **extra)


def decode_schedule(msg: Mapping[str, Any]) -> FormationSchedule:
    """The schedule of a decoded formation or formation_request message, with the schedule's own semantic checks
    (ordered phases, the same followers in every phase); a bad one is a MessageError with reason "value"."""
    try:
        return FormationSchedule.from_dict(msg)
    except ScheduleError as exc:
        raise MessageError("value", str(exc), msg.get("kind")) from None
