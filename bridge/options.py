"""The MAVLink bridge's options: the scenario's bridge table (``vehicles.schema.BridgeTable``, where the types and
ranges are declared) plus ``pace``, ``pace_margin`` and ``drive``, which are the vehicle process's own business and
not a scenario's (``drive`` false, observe only, for a piloted leader: its controller says so, not a table).

``MavlinkBackend`` refuses bad arguments by these rules before it opens a link, as the scenario reader refuses a bad
table before any process starts. Pure Python (no pymavlink), so that checking options does not load the link code.
"""

from __future__ import annotations

from typing import Annotated, Any, Mapping

from msgspec import Meta

from vehicles.schema import BridgeTable, Latitude, Longitude, decode


class BridgeOptions(BridgeTable):
    """Every MavlinkBackend option: the scenario's bridge table, how to pace the link's reads (the vehicle
    process's choice: ``pace_margin`` under the real-time clock), and whether to drive the vehicle or only observe
    it (a pilot flies it)."""

    pace: bool = True
    pace_margin: Annotated[float, Meta(ge=0.0, le=10.0)] = 0.0
    drive: bool = True


BRIDGE_OPTIONS = frozenset(BridgeOptions.__struct_fields__)

def check_origin(origin: Any) -> None:
    """None, or the fleet frame's [latitude, longitude] in degrees (a scenario's ``[frame] origin``, checked by the
    same type); ValueError naming ``origin`` otherwise."""
    if origin is None:
        return
    try:
        decode(origin, tuple[Latitude, Longitude])
    except ValueError:
        raise ValueError(f"origin: expected [latitude, longitude] in degrees (finite, within +-85 and +-180), "
                         f"got {origin!r}") from None


def check_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The options as given, checked: an unknown name, a wrong type, a value out of range or a combination that
    cannot work (telemetry slower than twice per telemetry timeout) raises ValueError naming the option."""
    options = dict(options)
    decode(options, BridgeOptions, "bridge")
    return options
