"""Pulses through the ESCs' dead band: a small demand that the dead band would swallow is sent as short pulses
beyond it, so that its average over time is the demand (pure: no I/O, no pymavlink).

A Blue Robotics Basic ESC (and ArduSub's simulator) gives no thrust within 25 microseconds of 1500, about 6 % of a
thruster's range, and the linear thrust beyond it (``bridge.ardusub``, step 5). Through the Heavy's mix that is
about 8 N of surge: more than a light vehicle needs to cruise at half a metre a second against its drag. Sent as
they are, such demands move nothing, the position error grows until the controller asks beyond the band, and the
vehicle limit-cycles around its slot.

``DeadBandPulser.sticks(demand, gains, now)`` is called at every MANUAL_CONTROL sent (the bridge's command rate).
For each motor group (the four horizontal thrusters: forward, lateral, yaw; the four vertical ones: throttle) whose
commanded motors would sit inside the band, it sends either neutral or a pulse: the group's sticks scaled by one
factor k so that the least of its motors that matter (those at least ``SIGNIFICANT`` of the group's largest) is just
beyond the band. A pulse keeps the ratios of the motors, so its force points as the demand does, k times larger; the
pulses are on for 1/k of the time, chosen by a first-order sigma-delta modulator on the time each send is held. A
group beyond the band is sent as it is. What the vehicle receives thus averages the demand over a few sends; the
bridge's logged thrust (``MavlinkBackend.state``) is the demand itself, that average.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge import ardusub
from bridge.ardusub import Sticks

SIGNIFICANT = 0.25  # of a group's largest motor command: a motor below it may stay inside the band in a pulse
MARGIN_US = 2.0  # a pulse's least motor this far beyond the band (PWM is whole microseconds)
MAX_HOLD_S = 1.0  # a longer gap between sends (a fault, a pause) is not owed


@dataclass
class _Group:
    """One motor group's modulator: the duty-seconds owed, what the last send asked for, and its direction."""

    owed: float = 0.0
    duty: float = 0.0
    on: bool = False
    direction: np.ndarray | None = None


class DeadBandPulser:
    """The stick pulses that carry a demand through the ESCs' dead band (the module docstring)."""

    def __init__(self, dead_band_us: float, command_rate: float) -> None:
        if not dead_band_us >= 0.0 or not command_rate > 0.0:
            raise ValueError(f"dead band pulser: expected a dead band >= 0 us and a command rate > 0 Hz, "
                             f"got {dead_band_us!r} and {command_rate!r}")
        self.dead_band = ardusub.dead_band_command(dead_band_us)
        self.edge = ardusub.dead_band_command(dead_band_us + MARGIN_US) if dead_band_us > 0 else 0.0
        self.hold = 1.0 / command_rate  # s each send is held until the next
        self._groups = {"horizontal": _Group(), "vertical": _Group()}
        self._last: float | None = None

    def reset(self) -> None:
        """Forget what is owed (neutral was sent: a fault, a new start)."""
        for group in self._groups.values():
            group.owed, group.duty, group.on, group.direction = 0.0, 0.0, False, None
        self._last = None

    def sticks(self, demand: Sticks, gain: float, throttle_gain: float, now: float) -> Sticks:
        """What to send now for the demand: the demand itself, a pulse beyond the band, or neutral per group."""
        if self.dead_band <= 0.0:
            return demand
        held = 0.0 if self._last is None else min(max(now - self._last, 0.0), MAX_HOLD_S)
        self._last = now
        motors = ardusub.motor_commands(ardusub.axes_from_sticks(demand, gain, throttle_gain))
        k_horizontal = self._factor(self._groups["horizontal"], motors[ardusub.HORIZONTAL_MOTORS], held)
        k_vertical = self._factor(self._groups["vertical"], motors[ardusub.VERTICAL_MOTORS], held)
        return Sticks(x=_scaled(demand.x, k_horizontal, ardusub.STICK_MIN, ardusub.STICK_MAX),
                      y=_scaled(demand.y, k_horizontal, ardusub.STICK_MIN, ardusub.STICK_MAX),
                      z=ardusub.THROTTLE_NEUTRAL + _scaled(demand.z - ardusub.THROTTLE_NEUTRAL, k_vertical,
                                                           ardusub.THROTTLE_MIN - ardusub.THROTTLE_NEUTRAL,
                                                           ardusub.THROTTLE_MAX - ardusub.THROTTLE_NEUTRAL),
                      r=_scaled(demand.r, k_horizontal, ardusub.STICK_MIN, ardusub.STICK_MAX))

    def _factor(self, group: _Group, motors: np.ndarray, held: float) -> float:
        """The factor for the group's sticks this send: 1 (as they are), 0 (neutral) or k > 1 (a pulse)."""
        group.owed += (group.duty - (1.0 if group.on else 0.0)) * held
        size = np.abs(motors)
        peak = float(np.max(size))
        least = float(np.min(size[size >= SIGNIFICANT * peak])) if peak > 0.0 else 0.0
        if peak == 0.0 or least > self.edge:
            group.owed, group.duty, group.on, group.direction = 0.0, 0.0, False, None
            return 1.0
        direction = motors / peak
        if group.direction is not None and float(direction @ group.direction) < 0.0:
            group.owed = 0.0  # the demand turned round: what was owed the other way is not this way's
        group.direction = direction
        k = min(self.edge / least, 1.0 / peak)
        group.duty = 1.0 / k
        group.owed = min(max(group.owed, -self.hold), self.hold)
        group.on = group.owed + group.duty * self.hold > 0.5 * self.hold
        return k if group.on else 0.0


def _scaled(value: int, k: float, lower: int, upper: int) -> int:
    """A stick (about its neutral) times k, rounded away from zero so that a pulse does not fall back into the
    band, within its limits."""
    scaled = value * k
    whole = int(np.ceil(abs(scaled))) * (1 if scaled >= 0 else -1) if k > 1.0 else int(round(scaled))
    return int(min(max(whole, lower), upper))

