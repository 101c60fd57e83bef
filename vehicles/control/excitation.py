"""An excitation program: what a vehicle flies alone (in a pool) so that its log identifies its model
(vehicles/identification.py, ``fleet identify``).

One axis at a time (surge, sway, heave, yaw, in the order given): steps of each level of the axis's amplitude,
forward then back, each followed by as long at rest, then a sine sweep from a slow period to a fast one; the
axes' blocks flown ``rounds`` times over (more of the same data for the fit). The
other axes are held: the heading by a PD loop on the yaw moment (a BlueROV2 has no yaw-sway stability of its own:
an open-loop surge demand spins it), the depth by a PD loop on the heave force; each reference is the state when
the axis's block starts (the depth: ``depth_m`` when given, for a vehicle that starts at the surface, where its
buoyancy is not its submerged one). The log then holds commands on all four axes, open and closed loop, which the fit reads
alike.

Safe limits, stated and checked:
* force: each axis's amplitude is the least of its stated limit (``max_force_n``, ``max_moment_nm``), the model's
  reachable demand and the demand the model says holds the stated speed (``max_speed_mps``,
  ``max_yaw_rate_dps``) in steady state; the holding loops are clipped to the same amplitude;
* speed, in flight: a vehicle faster than its model (a real one) may still exceed the speed; once the excited
  axis is beyond its limit, its open-loop demand is zero for the rest of that step (or sweep), and the status
  says ``speed_limit`` while any axis is beyond its limit. The axis's amplitude then shrinks for the rest of its
  block to what quadratic drag says holds the limit (the step's demand, or the sweep's amplitude, times the
  square of the limit over the speed, and SCALE_MARGIN), so that its later steps, which carry most of what
  identifies the damping, are flown whole.

The plan it publishes is its own motion held (no follower flies after it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal

import msgspec
import numpy as np
from msgspec import Meta

from vehicles.control.mpc import ControlOutput
from vehicles.control.reference import Plan
from vehicles.frames import wrap_angle
from vehicles.models import VehicleModel
from vehicles.schema import Config, NonNegative, Positive

AXES = ("surge", "sway", "heave", "yaw")
NU_INDEX = (0, 1, 2, 5)
Axis = Literal["surge", "sway", "heave", "yaw"]
Level = Annotated[float, Meta(gt=0.0, le=1.0)]
SCALE_MARGIN = 0.9  # of the demand that would hold the speed limit, after a step passed it


class ExcitationConfig(Config):
    """A vehicle's ``[vehicles.excitation]`` table (docs/identification.md)."""

    axes: Annotated[list[Axis], Meta(min_length=1, max_length=4)] = msgspec.field(default_factory=lambda: list(AXES))
    levels: Annotated[list[Level], Meta(min_length=1, max_length=8)] = msgspec.field(  # of the amplitude
        default_factory=lambda: [0.3, 0.6, 1.0])
    step_s: Annotated[float, Meta(gt=0.0, le=120.0)] = 6.0  # s, each step, then as long at rest
    sweep_s: Annotated[float, Meta(ge=0.0, le=600.0)] = 40.0  # s of sine sweep per axis after its steps (0: none)
    rounds: Annotated[int, Meta(ge=1, le=4)] = 1  # times the axes' blocks are flown, one round after another
    sweep_slow_s: Positive = 20.0  # s, the sweep's first period ...
    sweep_fast_s: Positive = 4.0  # ... and its last
    rest_s: NonNegative = 10.0  # s at rest before each axis's block
    max_speed_mps: Annotated[float, Meta(gt=0.0, le=1.5)] = 0.5  # m/s, surge, sway and heave
    max_yaw_rate_dps: Annotated[float, Meta(gt=0.0, le=90.0)] = 30.0  # deg/s
    max_force_n: Annotated[float, Meta(gt=0.0, le=200.0)] = 40.0  # N, surge, sway and heave demand
    max_moment_nm: Annotated[float, Meta(gt=0.0, le=50.0)] = 5.0  # N m, yaw demand
    # the heading hold: at a 1 s period, the closed loop's poles at 0.76 on the nominal yaw inertia (0.59 kg m^2),
    # stable from half to twice it; 1 and 0.5 sit on the unit circle (a limit cycle)
    heading_kp: NonNegative = 0.3  # N m/rad
    heading_kd: NonNegative = 0.4  # N m s/rad
    # the depth hold: at a 1 s period, poles within 0.94 for a heave inertia of 10 to 32 kg without damping (20 and
    # 10 sit on the unit circle for a light vehicle: a limit cycle of 2 m/s at the clip)
    # m: the depth the holds keep; None: the depth at each block's start. A vehicle that starts at the surface (a
    # simulator at its home, a vehicle let go from a pier) goes down to it first, in the rest before the first block
    depth_m: Annotated[float, Meta(ge=0.0, le=300.0)] | None = None
    depth_kp: NonNegative = 4.0  # N/m
    depth_kd: NonNegative = 6.0  # N s/m

    def check(self) -> None:
        if len(set(self.axes)) != len(self.axes):
            raise ValueError(f"axes: each at most once, got {self.axes}")
        if self.sweep_s > 0 and not self.sweep_fast_s < self.sweep_slow_s:
            raise ValueError(f"sweep_fast_s: expected a period shorter than sweep_slow_s ({self.sweep_slow_s:g} s), "
                             f"got {self.sweep_fast_s:g}")


@dataclass(frozen=True)
class Block:
    axis: int  # index into AXES
    start: float  # s: its rest starts here, then its steps, then its sweep
    amplitude: float  # N or N m


@dataclass(frozen=True)
class ExcitationProgram:
    """The blocks of a config for a model, with the amplitudes the limits allow."""

    config: ExcitationConfig
    blocks: tuple[Block, ...]
    duration: float  # s, the whole program

    def block_at(self, t: float) -> Block | None:
        for block in reversed(self.blocks):
            if t >= block.start:
                return block
        return None

    def segment(self, block: Block, t: float) -> int:
        """Which step of the block time t is in (the sweep is one more; -1 at rest before the steps)."""
        s = t - block.start - self.config.rest_s
        return -1 if s < 0.0 else min(int(s // self.config.step_s), 4 * len(self.config.levels))

    def peak(self, block: Block, t: float) -> float:
        """The largest demand of the step (or sweep) time t is in: its level of the amplitude."""
        i = self.segment(block, t)
        levels = self.config.levels
        return block.amplitude * (levels[i // 4] if 0 <= i < 4 * len(levels) else 1.0)

    def signal(self, block: Block, t: float) -> float | None:
        """The open-loop demand of the block at time t (None: at rest before its steps, or after the program)."""
        c = self.config
        s = t - block.start - c.rest_s
        if s < 0.0 or t >= self.duration:
            return None
        n_steps = 4 * len(c.levels)
        if s < n_steps * c.step_s:
            i = int(s // c.step_s)
            level, phase = c.levels[i // 4], i % 4  # +level, rest, -level, rest
            return (level, 0.0, -level, 0.0)[phase] * block.amplitude
        s -= n_steps * c.step_s
        if s < c.sweep_s:  # frequency linear in time from the slow period's to the fast one's
            f0, f1 = 1.0 / c.sweep_slow_s, 1.0 / c.sweep_fast_s
            return block.amplitude * math.sin(2.0 * math.pi * (f0 * s + 0.5 * (f1 - f0) * s * s / c.sweep_s))
        return None


def steady_demand(model: VehicleModel, axis: int, speed: float) -> float:
    """The demand that holds ``speed`` on one axis in steady state by the model's damping (its linear and quadratic
    terms; the bluerov2 model's parameter layout)."""
    from vehicles.models.bluerov2 import P_DLIN, P_DQUAD

    j = NU_INDEX[axis]
    return float(model.params[P_DLIN + j] * speed + model.params[P_DQUAD + j] * speed * speed)


def build_program(config: ExcitationConfig, model: VehicleModel) -> ExcitationProgram:
    """The program for ``model``: each axis's amplitude within the limits (module docstring). A model other than
    the bluerov2 (whose four inputs are these axes' demands) is refused."""
    if model.name != "bluerov2":
        raise ValueError(f"excitation: a bluerov2's program (its inputs are surge, sway, heave and yaw demands), "
                         f"not a {model.name}'s")
    blocks, t = [], 0.0
    per_block = config.rest_s + 4 * len(config.levels) * config.step_s + config.sweep_s
    for name in config.axes * config.rounds:
        axis = AXES.index(name)
        if axis == 3:
            speed, stated = math.radians(config.max_yaw_rate_dps), config.max_moment_nm
        else:
            speed, stated = config.max_speed_mps, config.max_force_n
        reach = min(-model.input_lower[axis], model.input_upper[axis])
        amplitude = min(stated, reach, steady_demand(model, axis, speed))
        if not amplitude > 0:
            raise ValueError(f"excitation: no demand on {name} within the limits (the model's damping holds "
                             f"{speed:g} with {steady_demand(model, axis, speed):g})")
        blocks.append(Block(axis, t, amplitude))
        t += per_block
    return ExcitationProgram(config, tuple(blocks), t)


class ExcitationLeader:
    """Flies an :class:`ExcitationProgram` (module docstring): the controller of a leader with
    ``controller = "excitation"``."""

    def __init__(self, model: VehicleModel, program: ExcitationProgram, ts: float, n_p: int) -> None:
        self.model = model
        self.program = program
        self.ts = ts
        self.n_p = n_p
        self.u_prev = np.zeros(model.n_input)
        self.measurement_fresh = True
        self._block: Block | None = None
        self._cut: tuple[float, int] | None = None  # the block start and step whose demand the speed limit cut
        self._scale = np.ones(4)  # each axis's amplitude, as a fraction of the model's, after the cuts
        self._heading = 0.0
        self._depth = 0.0
        c = program.config
        self._limits = np.array([c.max_speed_mps] * 3 + [math.radians(c.max_yaw_rate_dps)])
        self._hold = np.array([c.max_force_n, c.max_force_n, c.max_force_n, c.max_moment_nm])

    def step(self, t: float, x: np.ndarray, *_: object) -> ControlOutput:
        """The demand at time t in state x: the program's on its axis, the holds on heading and depth."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.model.n_state,) or not np.all(np.isfinite(x)):
            self.u_prev = np.zeros(self.model.n_input)
            return ControlOutput(self.u_prev.copy(), "invalid_input", "fallback")
        c = self.program.config
        block = self.program.block_at(t)
        if block is not self._block or self._block is None:  # a new block: hold where the vehicle is now
            self._block, self._heading = block, float(x[5])
            self._depth = float(x[2]) if c.depth_m is None else c.depth_m
        u = np.zeros(4)
        axis = None if block is None else block.axis
        if axis != 3:
            u[3] = c.heading_kp * wrap_angle(self._heading - x[5]) - c.heading_kd * x[11]
        if axis != 2:
            u[2] = c.depth_kp * (self._depth - x[2]) - c.depth_kd * x[8]
        u = np.clip(u, -self._hold, self._hold)
        status, mode = "solved", "excitation/hold"
        value = None if block is None else self.program.signal(block, t)
        if value is not None:
            mode = f"excitation/{AXES[axis]}"
            speed = np.abs(x[[6 + j for j in NU_INDEX]])
            fast = speed > self._limits
            here = (block.start, self.program.segment(block, t))
            value *= self._scale[axis]
            if fast[axis] and self._cut != here:  # quadratic drag: the demand that holds the limit, with a margin
                self._cut = here
                peak = self.program.peak(block, t) * self._scale[axis]
                held = peak * (self._limits[axis] / speed[axis]) ** 2 * SCALE_MARGIN
                self._scale[axis] = min(self._scale[axis], held / block.amplitude)
            if self._cut != here:
                u[axis] = value
            if np.any(fast):
                status = "speed_limit"
        u = self.model.clip_input(u)
        self.u_prev = u
        return ControlOutput(u, status, mode)

    def prepare(self) -> None:
        """Nothing to prepare: the step is a few additions."""

    def plan(self, t: float, x: np.ndarray) -> Plan:
        """Its own motion held over the horizon: nobody flies after it."""
        x = np.asarray(x, dtype=float)
        return Plan.from_state(t, x[0:6], x[6:12], self.n_p * self.ts, self.ts)
