"""Pulses through the ESCs' dead band: a small demand that the dead band would swallow is sent as short pulses
beyond it, so that its average over time is the demand (pure: no I/O, no pymavlink).

A Blue Robotics Basic ESC (and ArduSub's simulator) gives no thrust within 25 microseconds of 1500, about 6 % of a
thruster's range, and the linear thrust beyond it (``bridge.ardusub``, step 5). Through the Heavy's mix that is
about 8 N of surge: more than a light vehicle needs to cruise at half a metre a second against its drag. Sent as
they are, such demands move nothing, the position error grows until the controller asks beyond the band, and the
vehicle limit-cycles around its slot.

``DeadBandPulser.sticks(demand, gains, now)`` is called at every MANUAL_CONTROL sent (the bridge's command rate).
A motor group (the four horizontal thrusters: forward, lateral, yaw; the four vertical ones: throttle) whose
motors that matter (those at least ``SIGNIFICANT`` of the group's largest) are all beyond the band is sent as it
is. Otherwise the group is pulsed, one axis at a time: a pulse is one axis's stick alone, just beyond the band
(MARGIN_US), which drives every motor of the group equally (the Heavy's mix has factors of one), so no motor sits
inside the band while others push and no pulse has a moment or a force that the demand does not ask for. Each
axis is on for the fraction of the time that makes its average force the demand's (a pulse's force through the
thrusters the sticks were solved for, so that a T200's weaker reverse is counted): a first-order sigma-delta modulator
per axis on the time each send is held, the horizontal axis furthest behind pulsed at each send (their fractions
scaled down together when they add up to more than the time there is). What the vehicle receives thus averages
the demand over a few sends; the bridge's logged thrust (``MavlinkBackend.state``) is the demand itself, that
average.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge import ardusub
from bridge.ardusub import Sticks

SIGNIFICANT = 0.25  # of a group's largest motor command: a motor below it may stay inside the band in a pulse
MARGIN_US = 2.0  # a pulse's least motor this far beyond the band (PWM is whole microseconds)
MAX_HOLD_S = 1.0  # a longer gap between sends (a fault, a pause) is not owed
FORCE_ROW = {"x": 0, "y": 1, "z": 2, "r": 3}  # each stick's row of the force demand [X, Y, Z, N]


@dataclass
class _Axis:
    """One axis's modulator: the duty-seconds owed, the fraction of time it is to be on, whether the last send
    pulsed it, and the sign of its demand."""

    owed: float = 0.0
    duty: float = 0.0
    on: bool = False
    sign: int = 0

    def reset(self) -> None:
        self.owed, self.duty, self.on, self.sign = 0.0, 0.0, False, 0


class DeadBandPulser:
    """The stick pulses that carry a demand through the ESCs' dead band (the module docstring)."""

    def __init__(self, dead_band_us: float, command_rate: float, tcm: np.ndarray, f_max: float,
                 f_min: float) -> None:
        """``tcm``, ``f_max``, ``f_min``: the thrusters as the sticks were solved for (``bridge.ardusub``'s chain),
        so that each axis's time on makes its average force the demand's."""
        if not dead_band_us >= 0.0 or not command_rate > 0.0:
            raise ValueError(f"dead band pulser: expected a dead band >= 0 us and a command rate > 0 Hz, "
                             f"got {dead_band_us!r} and {command_rate!r}")
        self._thrusters = (np.asarray(tcm, dtype=float), float(f_max), float(f_min))
        self.dead_band = ardusub.dead_band_command(dead_band_us)
        self.edge = ardusub.dead_band_command(dead_band_us + MARGIN_US) if dead_band_us > 0 else 0.0
        self.hold = 1.0 / command_rate  # s each send is held until the next
        self._axes = {name: _Axis() for name in ("x", "y", "r", "z")}
        self._last: float | None = None
        self._pulse_forces: dict[tuple[str, int, float, float], float] = {}  # _pulse_force's, as the gains give them

    def reset(self) -> None:
        """Forget what is owed (neutral was sent: a fault, a new start)."""
        for axis in self._axes.values():
            axis.reset()
        self._last = None

    def sticks(self, demand: Sticks, gain: float, throttle_gain: float, now: float) -> Sticks:
        """What to send now for the demand: per group, the demand itself, one axis's pulse, or neutral."""
        if self.dead_band <= 0.0:
            return demand
        held = 0.0 if self._last is None else min(max(now - self._last, 0.0), MAX_HOLD_S)
        self._last = now
        motors = ardusub.motor_commands(ardusub.axes_from_sticks(demand, gain, throttle_gain))
        horizontal = not self._beyond(motors[ardusub.HORIZONTAL_MOTORS])
        vertical = not self._beyond(motors[ardusub.VERTICAL_MOTORS])
        force = self._force(demand, gain, throttle_gain) if horizontal or vertical else None
        x, y, r, z = demand.x, demand.y, demand.r, demand.z
        if horizontal:
            pulse = math.ceil(self.edge * 1000.0 / gain)  # one axis's stick that puts every motor beyond the band
            x, y, r = self._pulses({name: force[FORCE_ROW[name]] for name in ("x", "y", "r")}, pulse, gain,
                                   throttle_gain, held)
        else:
            for name in ("x", "y", "r"):
                self._axes[name].reset()
        if vertical:
            pulse = math.ceil(self.edge * 1000.0 / (2.0 * gain * throttle_gain))
            (dz,) = self._pulses({"z": -force[FORCE_ROW["z"]]}, pulse, gain, throttle_gain, held)  # up, as the throttle
            z = ardusub.THROTTLE_NEUTRAL + dz
        else:
            self._axes["z"].reset()
        return Sticks(x=_within(x, ardusub.STICK_MIN, ardusub.STICK_MAX),
                      y=_within(y, ardusub.STICK_MIN, ardusub.STICK_MAX),
                      z=_within(z, ardusub.THROTTLE_MIN, ardusub.THROTTLE_MAX),
                      r=_within(r, ardusub.STICK_MIN, ardusub.STICK_MAX))

    def _beyond(self, motors: np.ndarray) -> bool:
        """Whether the group goes out as it is: nothing asked, or every motor that matters beyond the band."""
        size = np.abs(motors)
        peak = float(np.max(size))
        return peak == 0.0 or float(np.min(size[size >= SIGNIFICANT * peak])) > self.edge

    def _force(self, sticks: Sticks, gain: float, throttle_gain: float) -> np.ndarray:
        """The force demand [X, Y, Z, N] the sticks give without a band."""
        return ardusub.force_demand_from_sticks(sticks, gain, throttle_gain, *self._thrusters)

    def _pulses(self, demand: dict[str, float], pulse: int, gain: float, throttle_gain: float,
                held: float) -> tuple[int, ...]:
        """One group's axes (sticks about neutral) this send, for its axes' force demands: the axis furthest
        behind at ``pulse``, the others at 0."""
        axes = [self._axes[name] for name in demand]
        signs = [int(np.sign(f)) for f in demand.values()]
        duties = [min(abs(f) / self._pulse_force(name, s * pulse, gain, throttle_gain), 1.0) if s else 0.0
                  for (name, f), s in zip(demand.items(), signs)]
        total = sum(duties)
        scale = 1.0 / total if total > 1.0 else 1.0  # more than the time there is: each gets its share
        for axis, sign, duty in zip(axes, signs, duties):
            axis.owed += (axis.duty - (1.0 if axis.on else 0.0)) * held
            if sign != axis.sign:
                axis.owed = 0.0  # the demand turned round (or stopped): what was owed the other way is not owed
            axis.sign, axis.duty = sign, duty * scale
            axis.owed = min(max(axis.owed, -2.0 * self.hold), 2.0 * self.hold)
            axis.on = False
        due = [axis.owed + axis.duty * self.hold for axis in axes]
        best = int(np.argmax(due))
        if axes[best].duty > 0.0 and due[best] > 0.5 * self.hold:
            axes[best].on = True
        return tuple(axis.sign * pulse if axis.on else 0 for axis in axes)

    def _pulse_force(self, name: str, stick: int, gain: float, throttle_gain: float) -> float:
        """The force (N, N m) along its own axis of one axis's pulse ``stick`` alone (the others neutral); the same
        for every send at the same gains, so it is worked out once for them."""
        key = (name, stick, gain, throttle_gain)
        if key not in self._pulse_forces:
            sticks = {"x": 0, "y": 0, "r": 0, "z": ardusub.THROTTLE_NEUTRAL}
            sticks[name] += stick
            force = self._force(Sticks(**sticks), gain, throttle_gain)[FORCE_ROW[name]]
            self._pulse_forces[key] = abs(float(force))
        return self._pulse_forces[key]


def _within(value: int, lower: int, upper: int) -> int:
    return int(min(max(value, lower), upper))
