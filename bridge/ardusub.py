"""What ArduSub does with MANUAL_CONTROL on a BlueROV2 Heavy, as pure functions (no I/O, no pymavlink).

Source: ArduSub's code (joystick.cpp, mode_manual.cpp, AP_Motors6DOF.cpp) and its documentation of MAVLink and
parameters (docs/references.md). The chain, in MANUAL mode:

1. sticks x (forward), y (lateral), r (yaw) in -1000..1000 and z (throttle) in 0..1000, 500 neutral;
2. with the pilot gain g (at boot JS_GAIN_DEFAULT, 0.5 by default, as ``boot_gain`` takes it within JS_GAIN_MIN and
   JS_GAIN_MAX) and the throttle gain k (JS_THR_GAIN, 1.0):
   forward = g x / 1000, lateral = g y / 1000, yaw = g r / 1000, throttle = 2 g k (z - 500) / 1000 (positive up),
   each clamped to [-1, 1];
3. the Vectored_6DOF mix: each motor's command is the sum of the axes times its factors; the horizontal and the
   vertical sums are each divided by max(1, largest |sum|), then clamped to [-1, 1];
4. motor command c in [-1, 1] -> PWM 1500 + 400 c. Thrust is taken linear in c, with the T200's asymmetric
   maxima (forward f_max, reverse f_min): the documented approximation of this project (docs/bridge.md);
5. the ESC's dead band: a PWM within ``ESC_DEAD_BAND_US`` of 1500 gives no thrust at all (Blue Robotics' Basic ESC
   and ArduSub's own simulator, whose thrusters jump from nothing to the linear thrust at its edge).

The bridge inverts this chain (``bridge.convert``); the test vehicle runs it forward.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# flight modes (HEARTBEAT custom_mode, MAV_CMD_DO_SET_MODE param 2)
MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "CIRCLE": 7, "SURFACE": 9,
         "POSHOLD": 16, "MANUAL": 19}
MODE_NAMES = {number: name for name, number in MODES.items()}
FRAME_VECTORED_6DOF = 2  # FRAME_CONFIG of the Heavy

STICK_MIN, STICK_MAX = -1000, 1000
THROTTLE_MIN, THROTTLE_NEUTRAL, THROTTLE_MAX = 0, 500, 1000

# AP_Motors6DOF, Vectored_6DOF: factors (roll, pitch, yaw, throttle, forward, lateral) of motors 1..8
HEAVY_FACTORS = np.array([
    [0, 0, 1, 0, -1, 1],
    [0, 0, -1, 0, -1, -1],
    [0, 0, -1, 0, 1, 1],
    [0, 0, 1, 0, 1, -1],
    [1, -1, 0, -1, 0, 0],
    [-1, -1, 0, -1, 0, 0],
    [1, 1, 0, -1, 0, 0],
    [-1, 1, 0, -1, 0, 0],
], dtype=float)
HORIZONTAL_MOTORS = slice(0, 4)
VERTICAL_MOTORS = slice(4, 8)
ESC_DEAD_BAND_US = 25  # microseconds either side of 1500 that a Basic ESC (and ArduSub's simulator) gives no thrust
PWM_PER_COMMAND = 400.0  # microseconds of PWM per unit of motor command


def dead_band_command(dead_band_us: float) -> float:
    """An ESC dead band in microseconds of PWM as a motor command (the largest |c| that gives no thrust)."""
    return float(dead_band_us) / PWM_PER_COMMAND


class Sticks(NamedTuple):
    """One MANUAL_CONTROL: x forward, y lateral (starboard), r yaw (clockwise) in -1000..1000; z throttle 0..1000."""

    x: int
    y: int
    z: int
    r: int

    def within_limits(self) -> bool:
        return (STICK_MIN <= self.x <= STICK_MAX and STICK_MIN <= self.y <= STICK_MAX
                and STICK_MIN <= self.r <= STICK_MAX and THROTTLE_MIN <= self.z <= THROTTLE_MAX)


NEUTRAL = Sticks(0, 0, THROTTLE_NEUTRAL, 0)


class Axes(NamedTuple):
    """ArduSub's normalised pilot axes, each in [-1, 1]; throttle positive is up (ascend)."""

    forward: float
    lateral: float
    throttle: float
    yaw: float


def axes_from_sticks(sticks: Sticks, gain: float, throttle_gain: float = 1.0) -> Axes:
    """Step 2 of the chain (see the module docstring)."""
    def clamp(v: float) -> float:
        return min(max(v, -1.0), 1.0)

    return Axes(clamp(gain * sticks.x / 1000.0), clamp(gain * sticks.y / 1000.0),
                clamp(2.0 * gain * throttle_gain * (sticks.z - THROTTLE_NEUTRAL) / 1000.0),
                clamp(gain * sticks.r / 1000.0))


def motor_commands(axes: Axes, roll: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """Step 3: the eight motor commands in [-1, 1] (roll and pitch are zero in MANUAL)."""
    demand = np.array([roll, pitch, axes.yaw, axes.throttle, axes.forward, axes.lateral])
    sums = HEAVY_FACTORS @ demand
    out = np.empty(8)
    for group in (HORIZONTAL_MOTORS, VERTICAL_MOTORS):
        part = sums[group]
        out[group] = part / max(1.0, float(np.max(np.abs(part))))
    return np.clip(out, -1.0, 1.0)


def thrust_from_commands(commands: np.ndarray, f_max: float, f_min: float, dead_band: float = 0.0) -> np.ndarray:
    """Steps 4 and 5: thrust (N, along each thruster's positive-command direction) linear in the command,
    asymmetric, and none from a command within ``dead_band`` (a motor command, ``dead_band_command``)."""
    c = np.asarray(commands, dtype=float)
    thrust = np.where(c >= 0.0, c * f_max, -c * f_min)
    return np.where(np.abs(c) <= dead_band, 0.0, thrust) if dead_band > 0.0 else thrust


def pwm_from_commands(commands: np.ndarray) -> np.ndarray:
    """Motor PWM (microseconds) as ArduSub writes it (MOT_n_DIRECTION = 1)."""
    return np.rint(1500.0 + PWM_PER_COMMAND * np.clip(commands, -1.0, 1.0)).astype(int)


def force_demand_from_axes(axes: Axes, tcm: np.ndarray, f_max: float, f_min: float,
                           dead_band: float = 0.0) -> np.ndarray:
    """The generalised force [X, Y, Z, N] that the axes produce through the mix and the thrusters.

    ``tcm`` is the 6 x 8 thrust configuration matrix of the vehicle (T1..T8 as ArduSub numbers its motors).
    The roll and pitch moments of the mix are not returned: the vehicle's levelling takes them (docs/bluerov2.md).
    """
    w = np.asarray(tcm) @ thrust_from_commands(motor_commands(axes), f_max, f_min, dead_band)
    return np.array([w[0], w[1], w[2], w[5]])


GAIN_MIN, GAIN_MAX, GAIN_STEPS = 0.25, 1.0, 4  # JS_GAIN_MIN, JS_GAIN_MAX, JS_GAIN_STEPS: ArduSub's defaults


def boot_gain(default: float, minimum: float = GAIN_MIN, maximum: float = GAIN_MAX, steps: int = GAIN_STEPS) -> float:
    """The pilot gain ArduSub starts with (joystick.cpp, init_joystick): JS_GAIN_DEFAULT clamped to JS_GAIN_MIN..MAX
    when it lies within them (0.01 either side) or there is one step; otherwise the step nearest the middle of the
    range; then clamped to 0.1..1. A JS_GAIN_DEFAULT of 0.2 below a JS_GAIN_MIN of 0.25 starts at 0.5, not 0.2."""
    steps = max(int(steps), 1)
    if steps == 1 or minimum - 0.01 < default < maximum + 0.01:
        gain = min(max(default, minimum), maximum)
    else:
        gain = minimum + (steps // 2 - 1) * (maximum - minimum) / (steps - 1)
    return min(max(gain, 0.1), 1.0)


def force_demand_from_sticks(sticks: Sticks, gain: float, throttle_gain: float, tcm: np.ndarray,
                             f_max: float, f_min: float, dead_band: float = 0.0) -> np.ndarray:
    """The whole MANUAL chain: a MANUAL_CONTROL to the force demand [X, Y, Z, N] it produces (``dead_band``: the
    ESCs', as a motor command; zero for ideal ones)."""
    return force_demand_from_axes(axes_from_sticks(sticks, gain, throttle_gain), tcm, f_max, f_min, dead_band)
