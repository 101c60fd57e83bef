"""A scripted pilot for the test vehicle: a manual track of (t, heading, speed, depth) flown with sticks.

A pilot of a BlueROV2 in ArduSub's STABILIZE or ALT_HOLD modes flies by eye: forward stick for the speed, the yaw
stick to swing onto the heading at a comfortable turn rate and let go, the lateral stick against sideslip, the
throttle only to change depth (ALT_HOLD holds the depth it is left at; in the other modes the pilot holds it). This
module is that pilot as a function of the vehicle's state: the force it means, turned into MANUAL_CONTROL sticks by
the vehicle's own stick chain (``bridge.convert.sticks_from_force``), so that what it flies is exactly what a ground
station's joystick would send. A force the ESCs' dead band would swallow it gives in nudges beyond the band, as a
pilot taps a stick (``bridge.deadband``). Pure: no I/O, no pymavlink.

Track file (JSON), a list of segments, each holding from its ``t`` (s from the vehicle's start) to the next one's::

    [{"t": 5, "heading_deg": 0, "speed": 0.5, "depth": 2.0},
     {"t": 40, "heading_deg": 45, "speed": 0.5, "depth": 2.0, "turn_rate_deg": 3}]

Before the first segment's ``t`` the pilot has not taken the vehicle (it stays disarmed); at it, the pilot arms and
selects its mode (the test vehicle does that, ``bridge.testvehicle``). After the last segment it holds the last one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import numpy as np
from msgspec import Meta

from bridge.ardusub import Sticks
from bridge.convert import StickMap, ned_from_body, sticks_from_force
from bridge.deadband import DeadBandPulser
from vehicles.frames import wrap_angle
from vehicles.models.bluerov2 import BlueROV2Params
from vehicles.schema import Config, Finite, decode

DEPTH_BAND_M = 0.2  # ALT_HOLD: the pilot touches the throttle only when the depth is off by more than this
SPEED_TIME_S = 0.5  # s: how fast the pilot closes a speed error (forward and lateral)
YAW_TIME_S = 0.3  # s: how fast the yaw rate follows the rate the pilot means
HEADING_GAIN = 0.5  # 1/s: turn rate meant per radian of heading error (up to the segment's turn rate)
DEPTH_GAIN = 60.0  # N/m and N s/m: the pilot's own depth hold (out of the band, or outside ALT_HOLD)
DEPTH_DAMPING = 40.0
HEAVE_MIN_N = 20.0  # N: a throttle the pilot moves is moved beyond ALT_HOLD's dead zone


class PilotSegment(Config):
    t: Finite  # s from the vehicle's start
    heading_deg: Finite  # degrees from north, clockwise
    speed: Annotated[float, Meta(ge=-1.5, le=1.5)] = 0.0  # m/s forward through the water (a BlueROV2's range)
    depth: Annotated[float, Meta(ge=0.0, le=300.0)] = 2.0  # m
    turn_rate_deg: Annotated[float, Meta(gt=0.0, le=90.0)] = 5.0  # deg/s: the pilot's swing onto a new heading


class PilotTrack(Config):
    segments: Annotated[list[PilotSegment], Meta(min_length=1)]

    def check(self) -> None:
        starts = [s.t for s in self.segments]
        if any(b <= a for a, b in zip(starts, starts[1:])):
            raise ValueError(f"segments: start times must increase, got {starts}")

    @property
    def start(self) -> float:
        return self.segments[0].t

    def at(self, t: float) -> PilotSegment:
        """The segment in force at t (the first before it starts)."""
        current = self.segments[0]
        for segment in self.segments:
            if t >= segment.t:
                current = segment
        return current


def read_track(path: str | Path) -> PilotTrack:
    """The track file's segments, checked (a NaN, a value out of range, an unknown key: ValueError naming it)."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"pilot track {path}: cannot read it ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"pilot track {path}: not JSON: {exc}") from None
    try:
        return decode({"segments": data}, PilotTrack, "pilot")
    except ValueError as exc:
        raise ValueError(f"pilot track {path}: {exc}") from None


class Pilot:
    """The sticks a pilot gives for the vehicle's state at time t. ``holds_depth``: the vehicle's mode holds the
    depth while the throttle is neutral (ALT_HOLD), so the pilot leaves it alone within DEPTH_BAND_M."""

    def __init__(self, track: PilotTrack, params: BlueROV2Params, stick_map: StickMap, holds_depth: bool,
                 nudges: DeadBandPulser | None = None) -> None:
        self.track = track
        self.nudges = nudges  # through the ESCs' dead band, at the rate ``sticks`` is called
        self.params = params
        self.stick_map = stick_map
        self.holds_depth = holds_depth
        p = params
        self._mass = np.array([p.mass + p.x_udot, p.mass + p.y_vdot, p.izz + p.n_rdot])

    def force(self, t: float, x: np.ndarray) -> np.ndarray:
        """The force demand [X, Y, Z, N] the pilot means: the drag at the segment's speed plus a speed loop, no
        sideslip, the turn rate onto the heading (its drag plus a rate loop), and a depth hold when needed."""
        seg = self.track.at(t)
        p = self.params
        u, v, r = float(x[6]), float(x[7]), float(x[11])
        drag_x = p.x_u * seg.speed + p.x_uu * seg.speed * abs(seg.speed)
        surge = drag_x + self._mass[0] * (seg.speed - u) / SPEED_TIME_S
        sway = -self._mass[1] * v / SPEED_TIME_S
        limit = math.radians(seg.turn_rate_deg)
        rate = min(max(HEADING_GAIN * wrap_angle(math.radians(seg.heading_deg) - float(x[5])), -limit), limit)
        yaw = p.n_r * rate + p.n_rr * rate * abs(rate) + self._mass[2] * (rate - r) / YAW_TIME_S
        off = seg.depth - float(x[2])
        heave = 0.0
        if not self.holds_depth or abs(off) > DEPTH_BAND_M:
            w_down = float(ned_from_body(x[6:9], *x[3:6])[2])
            heave = DEPTH_GAIN * off - DEPTH_DAMPING * w_down
            if self.holds_depth:
                heave = math.copysign(max(abs(heave), HEAVE_MIN_N), off)
        return np.array([surge, sway, heave, yaw])

    def sticks(self, t: float, x: np.ndarray) -> Sticks:
        """The MANUAL_CONTROL the pilot's joystick sends for that force (within the pilot gain's reach)."""
        sticks, _ = sticks_from_force(self.force(t, x), self.stick_map)
        if self.nudges is None:
            return sticks
        return self.nudges.sticks(sticks, self.stick_map.gain, self.stick_map.throttle_gain, t)
