"""The MAVLink bridge's options (a vehicle's ``bridge`` table in a scenario): each one's type and range, checked.

One place for the rules, used twice: the scenario reader refuses a bad table before any process starts, and
``MavlinkBackend`` refuses bad arguments before it opens a link. Pure Python (no pymavlink), so that reading a
scenario does not load the link code.

Why the ranges matter on a real vehicle: a watchdog timeout of ``inf`` (TOML allows it) switches the watchdog
off, and the bridge would repeat the last thrust for ever, while ArduSub's own pilot-input failsafe never fires
because MANUAL_CONTROL keeps arriving; ``arm = "false"`` is a non-empty string, which Python takes for true.
So booleans must be booleans, numbers finite and within what the hardware and ArduSub make sensible.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Mapping

COMMAND_MODES = ("MANUAL", "STABILIZE", "ALT_HOLD")


@dataclass(frozen=True)
class _Rule:
    kind: str  # "bool", "int", "number", "choice"
    low: float = -math.inf
    high: float = math.inf
    optional: bool = False  # None allowed (the bridge then uses the vehicle's own value)
    low_open: bool = False  # low itself is excluded

    def check(self, name: str, value: Any) -> Any:
        if value is None and self.optional:
            return None
        if self.kind == "bool":
            if type(value) is not bool:
                raise ValueError(f"bridge.{name}: expected true or false, got {value!r}")
            return value
        if self.kind == "choice":
            if value not in COMMAND_MODES:
                raise ValueError(f"bridge.{name}: expected one of {list(COMMAND_MODES)}, got {value!r}")
            return value
        if isinstance(value, bool) or not isinstance(value, numbers.Integral if self.kind == "int" else numbers.Real):
            raise ValueError(f"bridge.{name}: expected {'an integer' if self.kind == 'int' else 'a finite number'}, "
                             f"got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"bridge.{name}: expected a finite number, got {value!r}")
        below = value <= self.low if self.low_open else value < self.low
        if below or value > self.high:
            bracket = "(" if self.low_open else "["
            raise ValueError(f"bridge.{name}: expected a value in {bracket}{self.low:g}, {self.high:g}], "
                             f"got {value!r}")
        return value


_SECONDS = dict(kind="number", low=0.0, low_open=True)
RULES: dict[str, _Rule] = {
    "source_system": _Rule("int", 1, 255),
    "source_component": _Rule("int", 0, 255),
    "target_system": _Rule("int", 1, 255, optional=True),
    "mode": _Rule("choice"),
    "arm": _Rule("bool"),
    "disarm_on_close": _Rule("bool"),
    "require_position": _Rule("bool"),
    "pace": _Rule("bool"),
    "connect_timeout": _Rule(**_SECONDS, high=600.0),
    "position_timeout": _Rule(**_SECONDS, high=600.0),
    # the watchdog's: beyond 10 s a vehicle whose controller or link is gone keeps its last thrust too long
    "telemetry_timeout": _Rule(**_SECONDS, high=10.0),
    "heartbeat_timeout": _Rule("number", 1.5, 10.0),  # ArduSub's heartbeat comes once a second
    "command_timeout": _Rule(**_SECONDS, high=10.0),
    "pilot_gain": _Rule("number", 0.0, 1.0, optional=True, low_open=True),  # ArduSub's JS_GAIN_DEFAULT
    "throttle_gain": _Rule("number", 0.0, 4.0, optional=True, low_open=True),  # JS_THR_GAIN
    # Hz: at least one a second (ArduSub's telemetry stream rates are whole Hz; it disarms after 3 s without
    # pilot input), at most what a serial tether carries
    "telemetry_rate": _Rule("number", 1.0, 100.0),
    "command_rate": _Rule("number", 1.0, 100.0),
    "heartbeat_rate": _Rule("number", 1.0, 50.0),
    "surface_pressure": _Rule("number", 300.0, 1100.0),  # hPa: from Everest's summit to a deep low's sea level
    "water_density": _Rule("number", 950.0, 1100.0),  # kg/m3: fresh water 997, sea water about 1025
}
BRIDGE_OPTIONS = frozenset(RULES)


def check_origin(origin: Any) -> None:
    """None, or the [latitude, longitude] (degrees times 1e7, as GLOBAL_POSITION_INT gives them) that positions
    are measured from; ValueError otherwise."""
    if origin is None:
        return
    if (not isinstance(origin, (tuple, list)) or len(origin) != 2 or any(type(v) is not int for v in origin)
            or not abs(origin[0]) <= 900_000_000 or not abs(origin[1]) <= 1_800_000_000):
        raise ValueError(f"bridge.origin: expected [latitude, longitude] in degrees times 1e7 (integers within "
                         f"+-90 and +-180 degrees), got {origin!r}")


def check_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The options, checked: an unknown name, a wrong type or a value out of range raises ValueError naming the
    option. Combinations are checked too: telemetry must come at least twice per telemetry timeout."""
    unknown = sorted(set(options) - BRIDGE_OPTIONS)
    if unknown:
        raise ValueError(f"bridge: unknown option(s) {unknown}; known: {sorted(BRIDGE_OPTIONS)}")
    out = {name: RULES[name].check(name, value) for name, value in options.items()}
    rate, timeout = out.get("telemetry_rate", 10.0), out.get("telemetry_timeout", 1.0)
    if rate * timeout < 2.0:
        raise ValueError(f"bridge: telemetry_rate {rate:g} Hz brings fewer than two readings per telemetry_timeout "
                         f"of {timeout:g} s: the watchdog would report stale telemetry between readings")
    return out
