"""The MAVLink bridge: a vehicle process owns a real ArduSub BlueROV2 Heavy through it (docs/bridge.md).

Modules: ``mavlink`` (``MavlinkBackend``, the Backend for the vehicle process), ``link`` (the only module that opens
pymavlink connections), ``telemetry`` (fields, sources, ages, the state vector), ``convert`` (pure unit, frame and
force-to-stick conversions), ``ardusub`` (what ArduSub does with MANUAL_CONTROL), ``testvehicle`` (a MAVLink test
vehicle under the BlueROV2 model: ``python -m bridge.testvehicle --help``), ``options`` (every option's type and
range, checked by the backend and by the scenario reader).
"""

from __future__ import annotations

from typing import Any

__all__ = ["BridgeError", "MavlinkBackend"]


def __getattr__(name: str) -> Any:
    # pymavlink is imported only when the backend is used, not by the pure modules of this package
    if name in __all__:
        from bridge import mavlink

        return getattr(mavlink, name)
    raise AttributeError(name)
