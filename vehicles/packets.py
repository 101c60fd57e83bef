"""Compact state packets that fit an acoustic modem's payload (vehicles/link.py: tens of bytes a packet).

A packet is one vehicle's state at one tick, in fixed-point integers, little-endian:

=========  =====  =======  =====================  ==================================================
field      bytes  unit     resolution             range
=========  =====  =======  =====================  ==================================================
kind       1      -        -                      low 2 bits of the first byte: LEADER (1), STATE (2)
phase      (1)    -        -                      high 6 bits of the first byte: 0..63
formation  1      -        -                      high 4 bits: index 0..15; low 4 bits: sequence 0..15
tick       2      tick     1                      k mod 65536, unwrapped to the k nearest the receiver's
north      3      m        0.01                   +-83 886.07
east       3      m        0.01                   +-83 886.07
down       2      m        0.02                   +-655.34
roll       2      rad      pi/32768               [-pi, pi]
pitch      2      rad      pi/32768               [-pi, pi]
yaw        2      rad      pi/32768               any: wrapped to [-pi, pi)
u          2      m/s      0.001                  +-32.767
v          2      m/s      0.001                  +-32.767
w          2      m/s      0.001                  +-32.767
r          2      rad/s    0.0001                 +-3.2767
inputs     2 n    model's  (upper - lower)/65535  [lower, upper] of each of the model's n inputs
=========  =====  =======  =====================  ==================================================

26 + 2n bytes for a model of n inputs: 32 for a REMUS 100 (3 inputs), 34 for a BlueROV2 (4). The roll and pitch
rates p and q are not carried (a follower's prediction of its neighbour's path needs the heading rate, not the
others) and decode as 0.

Why these resolutions: a state predicted from a packet ``T`` seconds old is off by at most half a step in
position plus ``T`` times half a step in speed, 0.5 cm + 40 s x 0.5 mm/s = 2.5 cm at 40 s; half a step of yaw
(48 microradians) moves a 1.5 m/s vehicle's predicted position 3 mm sideways over those 40 s, half a step of
yaw rate 6 cm. The quantisation errors are uniform and independent, so a prediction is within a few centimetres,
below what an acoustic link's own age and the vehicle's manoeuvres make of it.

Encoding never wraps silently: a value outside its range (or a NaN) is a :class:`PacketError` naming the field
and its range. Decoding refuses a packet of the wrong length and a kind it does not know.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

LEADER = 1  # the leader's packet: its state, its current inputs, the formation in force
STATE = 2  # a follower's compact state, for its neighbours' separation
KINDS = (LEADER, STATE)


class PacketError(ValueError):
    """A state that a packet cannot carry, or bytes that are not a packet."""


@dataclass(frozen=True)
class CompactState:
    """What a packet carries: the state of tick ``k`` (``eta``: north, east, down m, roll, pitch, yaw rad; ``nu``:
    u, v, w m/s, p, q, r rad/s, of which p and q are not carried), the model's inputs, and which formation
    (``formation_index`` of the preloaded set, ``formation_seq`` the leader's formation sequence number modulo
    16) and schedule phase (``phase``) are in force."""

    kind: int
    k: int
    eta: np.ndarray
    nu: np.ndarray
    inputs: np.ndarray
    formation_index: int = 0  # 0..15
    formation_seq: int = 0  # 0..15
    phase: int = 0  # 0..63


POSITION_STEP = 0.01  # m
DEPTH_STEP = 0.02  # m
ANGLE_STEP = math.pi / 32768  # rad
SPEED_STEP = 0.001  # m/s
RATE_STEP = 0.0001  # rad/s
INPUT_STEPS = 65535

RESOLUTION: dict[str, float] = {
    "north": POSITION_STEP, "east": POSITION_STEP, "down": DEPTH_STEP,
    "roll": ANGLE_STEP, "pitch": ANGLE_STEP, "yaw": ANGLE_STEP,
    "u": SPEED_STEP, "v": SPEED_STEP, "w": SPEED_STEP, "r": RATE_STEP,
}

_INT24 = 2**23 - 1  # the integers of a field: symmetric, so that a field's range is +-its bound
_INT16 = 2**15 - 1
_HEAD = struct.Struct("<BBH")  # kind and phase, formation, tick
# (name, eta or nu, index, resolution, largest integer, unit) of the fixed-point fields after north and east
_BODY = (("down", "eta", 2, DEPTH_STEP, _INT16, "m"),
         ("roll", "eta", 3, ANGLE_STEP, None, "rad"), ("pitch", "eta", 4, ANGLE_STEP, None, "rad"),
         ("yaw", "eta", 5, ANGLE_STEP, None, "rad"),
         ("u", "nu", 0, SPEED_STEP, _INT16, "m/s"), ("v", "nu", 1, SPEED_STEP, _INT16, "m/s"),
         ("w", "nu", 2, SPEED_STEP, _INT16, "m/s"), ("r", "nu", 5, RATE_STEP, _INT16, "rad/s"))


def _small(value: int, name: str, top: int) -> int:
    """A small integer field (kind, index, sequence, phase) within 0..top, or a PacketError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= top:
        raise PacketError(f"{name}: expected an integer in 0..{top}, got {value!r}")
    return int(value)


def _fixed(value: float, name: str, step: float, top: int, unit: str) -> int:
    """``value`` in steps of ``step``, within +-top steps, or a PacketError naming the field and its range."""
    q = round(value / step) if math.isfinite(value) else None
    if q is None or not -top <= q <= top:
        raise PacketError(f"{name}: expected a finite value within +-{top * step:.10g} {unit}, got {value!r}")
    return q


def _angle(value: float, name: str, wrap: bool) -> int:
    """An angle in steps of pi/32768 as an int16: yaw wrapped to [-pi, pi) first, roll and pitch within
    [-pi, pi] (pi is -pi)."""
    if not math.isfinite(value) or (not wrap and abs(value) > math.pi):
        what = "a finite angle" if wrap else "a finite angle within +-pi rad"
        raise PacketError(f"{name}: expected {what}, got {value!r}")
    q = round((math.remainder(value, 2.0 * math.pi) if wrap else value) / ANGLE_STEP)
    return (q + 32768) % 65536 - 32768  # pi and -pi are one angle: -pi


def _int24(q: int) -> bytes:
    return (q & 0xFFFFFF).to_bytes(3, "little")


def _from_int24(data: bytes) -> int:
    q = int.from_bytes(data, "little")
    return q - (1 << 24) if q & 0x800000 else q


class PacketLayout:
    """The packet of a model with the input bounds ``input_lower`` .. ``input_upper`` (module docstring)."""

    def __init__(self, input_lower: Sequence[float], input_upper: Sequence[float]) -> None:
        lower = np.asarray(input_lower, dtype=float).reshape(-1)
        upper = np.asarray(input_upper, dtype=float).reshape(-1)
        if lower.shape != upper.shape:
            raise ValueError(f"input bounds: {lower.size} lower and {upper.size} upper bounds")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
            raise ValueError(f"input bounds: expected finite lower < upper, got {lower.tolist()} .. "
                             f"{upper.tolist()}")
        self.input_lower = lower
        self.input_upper = upper
        self.input_resolution = (upper - lower) / INPUT_STEPS
        self._tail = struct.Struct(f"<{len(_BODY)}h{lower.size}H")

    @property
    def n_input(self) -> int:
        return int(self.input_lower.size)

    @property
    def size(self) -> int:
        """Bytes of a packet."""
        return _HEAD.size + 6 + self._tail.size

    def encode(self, s: CompactState) -> bytes:
        """The packet of ``s``; a PacketError naming the field of any value it cannot carry."""
        if isinstance(s.kind, bool) or s.kind not in KINDS:
            raise PacketError(f"kind: expected LEADER ({LEADER}) or STATE ({STATE}), got {s.kind!r}")
        kind = int(s.kind)
        phase = _small(s.phase, "phase", 63)
        formation = _small(s.formation_index, "formation_index", 15) << 4 | _small(s.formation_seq,
                                                                                 "formation_seq", 15)
        if isinstance(s.k, bool) or not isinstance(s.k, (int, np.integer)):
            raise PacketError(f"k: expected an integer tick, got {s.k!r}")
        vectors = {"eta": np.asarray(s.eta, dtype=float).reshape(-1), "nu": np.asarray(s.nu, dtype=float).reshape(-1)}
        for name, v in vectors.items():
            if v.size != 6:
                raise PacketError(f"{name}: expected 6 values, got {v.size}")
        inputs = np.asarray(s.inputs, dtype=float).reshape(-1)
        if inputs.size != self.n_input:
            raise PacketError(f"inputs: expected {self.n_input} values, got {inputs.size}")
        eta = vectors["eta"]
        north = _fixed(float(eta[0]), "north", POSITION_STEP, _INT24, "m")
        east = _fixed(float(eta[1]), "east", POSITION_STEP, _INT24, "m")
        body = []
        for name, vector, i, step, top, unit in _BODY:
            value = float(vectors[vector][i])
            body.append(_angle(value, name, name == "yaw") if top is None else _fixed(value, name, step, top, unit))
        codes = []
        for i, (x, lo, hi) in enumerate(zip(inputs, self.input_lower, self.input_upper)):
            if not lo <= x <= hi:  # a NaN too
                raise PacketError(f"inputs[{i}]: expected a value within [{lo:g}, {hi:g}], got {float(x)!r}")
            codes.append(min(INPUT_STEPS, round((x - lo) / (hi - lo) * INPUT_STEPS)))
        return (_HEAD.pack(phase << 2 | kind, formation, int(s.k) % 65536) + _int24(north) + _int24(east)
                + self._tail.pack(*body, *codes))

    def decode(self, data: bytes, near_k: int) -> CompactState:
        """The state a packet carries, its tick unwrapped to the one nearest ``near_k`` (the receiver's own tick);
        a PacketError for bytes of the wrong length or of an unknown kind."""
        if len(data) != self.size:
            raise PacketError(f"packet: expected {self.size} bytes, got {len(data)}")
        head, formation, tick = _HEAD.unpack_from(data, 0)
        kind, phase = head & 3, head >> 2
        if kind not in KINDS:
            raise PacketError(f"kind: expected LEADER ({LEADER}) or STATE ({STATE}), got {kind}")
        k = int(near_k) + (tick - int(near_k) + 32768) % 65536 - 32768
        at = _HEAD.size
        north, east = _from_int24(data[at:at + 3]), _from_int24(data[at + 3:at + 6])
        fields = self._tail.unpack_from(data, at + 6)
        eta = np.zeros(6)
        nu = np.zeros(6)
        eta[0], eta[1] = north * POSITION_STEP, east * POSITION_STEP
        for (name, vector, i, step, top, unit), q in zip(_BODY, fields):
            (eta if vector == "eta" else nu)[i] = q * step
        codes = np.asarray(fields[len(_BODY):], dtype=float)
        inputs = np.clip(self.input_lower + codes * self.input_resolution, self.input_lower, self.input_upper)
        return CompactState(kind=kind, k=k, eta=eta, nu=nu, inputs=inputs, formation_index=formation >> 4,
                            formation_seq=formation & 15, phase=phase)


def fits(layout: PacketLayout, payload_bytes: int) -> bool:
    """Whether a packet of ``layout`` fits a modem payload of ``payload_bytes``."""
    return layout.size <= payload_bytes
