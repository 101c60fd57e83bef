"""The schema layer: every table of a scenario is a msgspec Struct whose field types carry their ranges, decoded by
one path (:func:`decode`, ``msgspec.convert`` with unknown fields refused).

Rules that one field's type cannot say (a minimum below a maximum, counts that depend on the vehicle's model) are a
Struct's :meth:`Config.check`, run on every decode; errors name the path either way::

    case1.toml: vehicles[2].mpc.n_p: expected <= 199

A :class:`Config` built in code (``MpcConfig(n_p=50)``) is checked by the same rules: its ``__post_init__`` decodes
its own fields once. The scenario layout is documented in docs/scenarios.md.
"""

from __future__ import annotations

import math
import re
import threading
import types
import typing
from typing import Annotated, Any, Literal, TypeVar

import msgspec
import numpy as np
from msgspec import Meta

BIG = 1e9  # bound of every "finite" number: TOML reads inf and nan, which no field of a scenario means
Finite = Annotated[float, Meta(ge=-BIG, le=BIG)]
NonNegative = Annotated[float, Meta(ge=0.0, le=BIG)]
EscDeadBandUs = Annotated[float, Meta(ge=0.0, le=100.0)]  # PWM microseconds about 1500 without thrust
Positive = Annotated[float, Meta(gt=0.0, le=BIG)]
Count = Annotated[int, Meta(ge=0, le=2**31 - 1)]

# Fleet and vehicle ids: parts of Zenoh keys and of a log's file names (fleet/keys.py builds the keys from them)
ID_PATTERN = "[A-Za-z0-9_-]{1,64}"
Id = Annotated[str, Meta(pattern=f"\\A{ID_PATTERN}\\Z")]  # the whole text: "$" would let a final newline by

T = TypeVar("T")
_decoding = threading.local()


def plain(value: Any) -> Any:
    """numpy scalars and arrays as Python numbers and lists: msgspec's hook for what it cannot encode itself (a
    Config built in code with numpy values, a message's fields); anything else is a TypeError naming it."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} {value!r:.60} is not a plain value")


class Config(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A checked table: field types with their ranges, plus :meth:`check` for rules across fields."""

    def check(self) -> None:
        """Rules across fields: raise ValueError naming them."""

    def __post_init__(self) -> None:
        if getattr(_decoding, "on", False):  # being decoded: the field types are already checked
            self.check()
            return
        try:  # built in code: decode its own fields, so that the same rules hold, and keep the decoded values
            checked = decode(msgspec.to_builtins(self, enc_hook=plain), type(self))
        except TypeError as exc:
            raise ValueError(f"{type(self).__name__}: {exc}") from None
        except ValueError as exc:
            raise ValueError(f"{type(self).__name__}: {exc}") from None
        for name in self.__struct_fields__:
            msgspec.structs.force_setattr(self, name, getattr(checked, name))


_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)
_AT_KEY = re.compile(r"^(?P<what>.*?) - at `key` in `\$(?P<path>[^`]*)`$", re.S)
_EXPECTED = re.compile(r"^Expected `[^`]*` (?P<bound>(?:[<>]=?|matching|of length).*)$", re.S)


def _variant(info: Any, node: Any) -> Any:
    """Of a union of tagged Structs (a mission's items), the one ``node``'s tag names; None if none."""
    structs = [t for t in info.types if isinstance(t, msgspec.inspect.StructType) and t.tag_field]
    if not structs or not isinstance(node, dict):
        return None
    return next((t for t in structs if node.get(t.tag_field) == t.tag), None)


def _type_at(cls: Any, path: str, data: Any = None) -> Any:
    """The msgspec type information of what is at ``path`` (``vehicles[2].mpc``) in ``cls``, or None; ``data``,
    the data decoded, picks a tagged union's variant by its tag (for the tag itself: the union)."""
    info = msgspec.inspect.type_info(cls)
    node = data
    for name, index in re.findall(r"([A-Za-z_]\w*)|\[(\d+)\]", path):
        while True:
            if isinstance(info, msgspec.inspect.Metadata):
                info = info.type
            elif isinstance(info, msgspec.inspect.UnionType):
                inner = [t for t in info.types if not isinstance(t, msgspec.inspect.NoneType)]
                if len(inner) != 1:
                    variant = _variant(info, node)
                    if variant is None:
                        return info if name and any(getattr(t, "tag_field", None) == name for t in inner) else None
                    inner = [variant]
                info = inner[0]
            else:
                break
        if name and isinstance(info, msgspec.inspect.StructType):
            info = next((f.type for f in info.fields if f.name == name), None)
            node = node.get(name) if isinstance(node, dict) else None
        elif name and isinstance(info, msgspec.inspect.DictType):
            info = info.value_type
            node = node.get(name) if isinstance(node, dict) else None
        elif index and isinstance(info, (msgspec.inspect.ListType, msgspec.inspect.VarTupleType)):
            info = info.item_type
            node = node[int(index)] if isinstance(node, list) and int(index) < len(node) else None
        else:
            return None
    while isinstance(info, (msgspec.inspect.Metadata, msgspec.inspect.UnionType)):
        if isinstance(info, msgspec.inspect.Metadata):
            info = info.type
        else:
            inner = [t for t in info.types if not isinstance(t, msgspec.inspect.NoneType)]
            if len(inner) != 1:
                variant = _variant(info, node)
                if variant is None:
                    return info
                inner = [variant]
            info = inner[0]
    return info


def _value_at(data: Any, path: str) -> Any:
    """What ``data`` holds at ``path`` (None where it holds nothing)."""
    node = data
    for name, index in re.findall(r"([A-Za-z_]\w*)|\[(\d+)\]", path):
        if name and isinstance(node, dict):
            node = node.get(name)
        elif index and isinstance(node, list) and int(index) < len(node):
            node = node[int(index)]
        else:
            return None
    return node


def _bare(annotation: Any) -> Any:
    """An annotation without its Annotated constraints and without None in a union."""
    while True:
        if typing.get_origin(annotation) is Annotated:
            annotation = typing.get_args(annotation)[0]
            continue
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if typing.get_origin(annotation) in (typing.Union, types.UnionType) and len(args) == 1:
            annotation = args[0]
            continue
        return annotation


def _name_the_key(text: str, data: Any, cls: Any) -> str:
    """msgspec names a table's key as ``[...]`` (``offsets[...]``) or ``key`` in the table: the key's name instead,
    found by decoding the table's entries one by one."""
    m = _AT_KEY.match(text) or _AT.match(text)
    path = m.group("path") or ""
    if "[...]" not in path and not _AT_KEY.match(text):
        return text
    head = path.split("[...]", 1)[0]
    node, annotation = data, cls
    for name, index in re.findall(r"([A-Za-z_]\w*)|\[(\d+)\]", head):
        annotation = _bare(annotation)
        if name and isinstance(node, dict) and isinstance(annotation, type) and issubclass(annotation, msgspec.Struct):
            node = node.get(name)
            annotation = next(f.type for f in msgspec.structs.fields(annotation) if f.name == name)
        elif index and isinstance(node, list) and int(index) < len(node):
            node, annotation = node[int(index)], typing.get_args(_bare(annotation))[0]
        else:
            return text
    args = typing.get_args(_bare(annotation))
    if not isinstance(node, dict) or len(args) != 2:
        return text
    for key, value in node.items():
        for item, kind in ((key, args[0]), (value, args[1])):
            try:
                msgspec.convert(item, kind)
            except msgspec.ValidationError as exc:
                inner = _AT.match(str(exc))
                return f"{inner.group('what')} - at `${head}.{key}{inner.group('path') or ''}`"
    return text


def describe(exc: msgspec.ValidationError | str, prefix: str = "", cls: Any = None, data: Any = None) -> str:
    """msgspec's ``Expected `int` <= 199 - at `$.vehicles[2].mpc.n_p``` as ``vehicles[2].mpc.n_p: expected <= 199``
    (``prefix`` before the path: a table decoded on its own; ``cls``, the type decoded, for the known fields of a
    table and the values a choice allows)."""
    m = _AT.match(str(exc))
    what, path = m.group("what"), (m.group("path") or "").lstrip(".")
    info = _type_at(cls, path, data) if cls is not None else None
    if what.startswith("Object contains unknown field") and isinstance(info, msgspec.inspect.StructType):
        what += f"; known: {', '.join(f.name for f in info.fields)}"
    if what.startswith("Invalid value") and isinstance(info, msgspec.inspect.UnionType):  # a tag none of them has
        tags = [t.tag for t in info.types if isinstance(t, msgspec.inspect.StructType) and t.tag_field]
        what = f"expected one of {', '.join(repr(t) for t in tags)}, got {what[len('Invalid value '):]}"
    if what.startswith("Invalid enum value") and isinstance(info, msgspec.inspect.LiteralType):
        what = f"expected one of {', '.join(repr(v) for v in info.values)}, got {what[len('Invalid enum value '):]}"
    bound = _EXPECTED.match(what)
    value = _value_at(data, path) if data is not None else None
    if bound:
        what = "expected " + bound.group("bound").removeprefix("of ")
        if what in (f"expected >= {-BIG}", f"expected <= {BIG}"):  # the bounds of "finite": nan, inf or beyond
            what = "expected a finite number"
        if isinstance(value, float) and not math.isfinite(value):  # a nan fails every bound: say it is one
            what += f", got {value!r}"
    elif what.startswith("Expected"):
        what = "expected" + what[len("Expected"):]
    elif what.startswith("Object contains unknown field"):
        what = "unknown field" + what[len("Object contains unknown field"):]
    elif what.startswith("Object missing required field"):
        what = "missing required field" + what[len("Object missing required field"):]
    elif what.startswith("Invalid enum value"):
        what = "invalid value" + what[len("Invalid enum value"):]
    else:
        field_ = re.match(r"^([a-z_][a-z0-9_]*): (.*)$", what, re.S)  # a check() naming its field: fold it in
        if field_:
            path, what = ".".join(p for p in (path, field_.group(1)) if p), field_.group(2)
    what = what.replace("`", "'")
    where = ".".join(p for p in (prefix, path) if p).replace(".[", "[")
    return f"{where}: {what}" if where else what


def decode(data: Any, cls: type[T], prefix: str = "") -> T:
    """``data`` (plain data: a TOML table) as a ``cls``, every field and rule checked; ValueError naming the path
    of what is wrong."""
    was = getattr(_decoding, "on", False)
    _decoding.on = True
    try:
        return msgspec.convert(data, cls)
    except msgspec.ValidationError as exc:
        raise ValueError(describe(_name_the_key(str(exc), data, cls), prefix, cls, data)) from None
    finally:
        _decoding.on = was


class BridgeTable(Config):
    """A real vehicle's ``bridge`` table: the MAVLink bridge's options (bridge/mavlink.py, MavlinkBackend). Declared
    here, with the scenario, so that a bad table is refused at load without the core importing the bridge; the
    bridge checks its own arguments by the same Struct (bridge/options.py). Defaults are the bridge's.

    Why the ranges matter on a real vehicle: a watchdog timeout of ``inf`` would switch the watchdog off, and the
    bridge would repeat the last thrust for ever (ArduSub's pilot-input failsafe never fires while MANUAL_CONTROL
    keeps arriving); ``arm = "false"`` is a non-empty string, which Python takes for true."""

    source_system: Annotated[int, Meta(ge=1, le=255)] = 255
    source_component: Annotated[int, Meta(ge=0, le=255)] = 190
    target_system: Annotated[int, Meta(ge=1, le=255)] | None = None  # None: the first vehicle heard
    mode: Literal["MANUAL", "STABILIZE", "ALT_HOLD"] = "MANUAL"
    arm: bool = True
    disarm_on_close: bool = True
    require_position: bool = True
    connect_timeout: Annotated[float, Meta(gt=0.0, le=600.0)] = 10.0  # s
    position_timeout: Annotated[float, Meta(gt=0.0, le=600.0)] = 60.0  # s
    # the watchdog's: beyond 10 s a vehicle whose controller or link is gone keeps its last thrust too long
    telemetry_timeout: Annotated[float, Meta(gt=0.0, le=10.0)] = 1.0  # s
    heartbeat_timeout: Annotated[float, Meta(ge=1.5, le=10.0)] = 3.0  # s: ArduSub's heartbeat comes once a second
    command_timeout: Annotated[float, Meta(gt=0.0, le=10.0)] = 3.0  # s
    pilot_gain: Annotated[float, Meta(gt=0.0, le=1.0)] | None = None  # ArduSub's JS_GAIN_DEFAULT (None: its own)
    throttle_gain: Annotated[float, Meta(gt=0.0, le=4.0)] | None = None  # JS_THR_GAIN (None: its own)
    # Hz: at least one a second (ArduSub's stream rates are whole Hz; it disarms after 3 s without pilot input),
    # at most what a serial tether carries
    telemetry_rate: Annotated[float, Meta(ge=1.0, le=100.0)] = 10.0
    # MANUAL_CONTROL: 50 Hz makes the pulses through the ESCs' dead band fine (bridge/deadband.py)
    command_rate: Annotated[float, Meta(ge=1.0, le=100.0)] = 50.0
    heartbeat_rate: Annotated[float, Meta(ge=1.0, le=50.0)] = 2.0
    # microseconds of PWM either side of 1500 in which the ESCs give no thrust (a Basic ESC's, ArduSub's
    # simulator's): smaller demands go out as pulses beyond it (bridge/deadband.py); 0 for ESCs without one
    esc_dead_band_us: EscDeadBandUs = 25.0
    # the thrusters' full reverse thrust over their full forward thrust, which the sticks are solved for (a T200's
    # 0.78 in the model; ArduSub's simulator's thrusters are symmetric, 1). None: the model's
    thrust_reverse_ratio: Annotated[float, Meta(ge=0.5, le=1.5)] | None = None
    surface_pressure: Annotated[float, Meta(ge=300.0, le=1100.0)] = 1013.25  # hPa: Everest's summit to a deep low
    water_density: Annotated[float, Meta(ge=950.0, le=1100.0)] = 1000.0  # kg/m3: fresh 997, sea about 1025

    def check(self) -> None:
        if self.telemetry_rate * self.telemetry_timeout < 2.0:
            raise ValueError(f"telemetry_rate {self.telemetry_rate:g} Hz brings fewer than two readings per "
                             f"telemetry_timeout of {self.telemetry_timeout:g} s: the watchdog would report stale "
                             f"telemetry between readings")


# The fleet's frame on the earth. Latitudes within +-85 degrees: the flat-earth frame's east scale, cos(latitude),
# vanishes at the poles.
Latitude = Annotated[float, Meta(ge=-85.0, le=85.0)]
Longitude = Annotated[float, Meta(ge=-180.0, le=180.0)]


class FrameTable(Config):
    """The scenario's ``[frame]``: where the fleet's north-east frame lies on the earth, so that a real vehicle's
    geodetic and local positions can be put in it (bridge/fleetframe.py). Simulated vehicles live in the frame and
    need none."""

    origin: tuple[Latitude, Longitude]  # [latitude, longitude] in degrees (WGS-84) of the frame's north = east = 0
