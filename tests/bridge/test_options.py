"""A bridge's options: wrong types, non-finite numbers and values out of range are refused by name, before any
link opens (a watchdog timeout of inf would switch the watchdog off; arm = "false" would arm)."""

from __future__ import annotations

import math

import pytest

from bridge.options import BRIDGE_OPTIONS, check_options, check_origin


@pytest.mark.parametrize("name, value", [
    ("arm", "false"), ("disarm_on_close", 1), ("require_position", None),
    ("command_timeout", math.inf), ("telemetry_timeout", math.inf), ("heartbeat_timeout", math.nan),
    ("command_timeout", 0.0), ("command_timeout", 11.0), ("connect_timeout", "10"),
    ("mode", "manual"), ("pilot_gain", 2.0), ("pilot_gain", 0.0), ("throttle_gain", math.nan),
    ("surface_pressure", math.nan), ("water_density", 0.0), ("telemetry_rate", 0.3), ("command_rate", math.inf),
    ("source_system", 0), ("source_system", 256), ("source_system", 1.0), ("target_system", "1"), ("drive", "false"),
    ("esc_dead_band_us", -1.0), ("thrust_reverse_ratio", 0.0), ("thrust_reverse_ratio", math.nan),
])
def test_a_bad_option_is_refused_by_name(name, value):
    with pytest.raises(ValueError, match=rf"bridge\.{name}: expected"):
        check_options({name: value})


def test_good_options_pass_as_they_are():
    options = {"arm": False, "mode": "ALT_HOLD", "command_timeout": 3, "pilot_gain": None, "target_system": 1,
               "telemetry_rate": 10.0, "telemetry_timeout": 0.5, "surface_pressure": 1013.25}
    assert check_options(options) == options


def test_unknown_options_and_too_slow_telemetry_are_refused():
    with pytest.raises(ValueError, match=r"bridge: unknown field 'speed'; known: .*command_timeout"):
        check_options({"speed": 1.0})
    with pytest.raises(ValueError, match="fewer than two readings"):
        check_options({"telemetry_rate": 1.0, "telemetry_timeout": 1.0})
    assert "pace" in BRIDGE_OPTIONS


@pytest.mark.parametrize("origin", [(1, 2, 3), (math.nan, 2), (86.0, 0), [0, -180.5], "here", (True, 0)])
def test_a_bad_origin_is_refused(origin):
    with pytest.raises(ValueError, match=r"^origin: expected \[latitude, longitude\] in degrees"):
        check_origin(origin)
    check_origin(None)
    check_origin((47.397742, 8.545594))
