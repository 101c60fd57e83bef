"""The paper's case 1 as plain data, for tests and the benchmark (the TOML scenarios live in deploy/scenarios)."""

from __future__ import annotations

import math
from typing import Any

# rpm giving each speed in steady straight running (REMUS 100, F-py; shared/notes/control.md)
RPM_FOR_SPEED = {0.25: 168.0, 1.5: 896.0}


def case1(speed: float = 1.5, current: float = 0.1, duration: float = 800.0,
          rudder_deg: float = 4.0) -> dict[str, Any]:
    """Leader straight (0-300 s), turning right (300-500 s), turning left (500-800 s); two followers behind on
    either side at 10 m sway (and 10 m astern, which keeps the leader inside their +-60 degree sensor cone).
    Followers start 20 m east and west of the leader, as in the paper. A cross current flows east."""
    rpm = RPM_FOR_SPEED[speed]
    nu0 = [speed, 0.0, 0.0, 0.0, 0.0, 0.0]
    return {
        "name": f"case1-{speed}",
        "duration": duration,
        "environment": {"current": {"speed": current, "direction_deg": 90.0}},
        "formation": {"phases": [{"t": 0.0, "offsets": {"auv1": [-10.0, 10.0, 0.0], "auv2": [-10.0, -10.0, 0.0]}}]},
        "vehicles": [
            {"id": "auv0", "role": "leader", "eta": [0.0, 0.0, 20.0, 0.0, 0.0, 0.0], "nu": nu0,
             "actuators": [rpm, 0.0, 0.0],
             "program": [{"t": 0.0, "rpm": rpm, "rudder_deg": 0.0},
                         {"t": 300.0, "rpm": rpm, "rudder_deg": rudder_deg},
                         {"t": 500.0, "rpm": rpm, "rudder_deg": -rudder_deg}]},
            {"id": "auv1", "role": "follower", "controller": "mpc", "eta": [0.0, 20.0, 20.0, 0.0, 0.0, 0.0],
             "nu": nu0, "actuators": [rpm, 0.0, 0.0], "mpc": {"min_input": [100.0, -math.pi, -math.pi]}},
            {"id": "auv2", "role": "follower", "controller": "mpc", "eta": [0.0, -20.0, 20.0, 0.0, 0.0, 0.0],
             "nu": nu0, "actuators": [rpm, 0.0, 0.0], "mpc": {"min_input": [100.0, -math.pi, -math.pi]}},
        ],
    }


CASE1_PARTS = (("straight", 0.0, 300.0), ("right", 300.0, 500.0), ("left", 500.0, 800.0))
