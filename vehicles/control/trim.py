"""Integral action on the formation error: the slot asked for moves against the error the follower measures.

The disturbance estimator (estimator.py) makes a follower offset-free when it reads its true state: every
one-period prediction error teaches it the water and the plant. A follower that flies on a navigation estimate
weighs those errors by the estimate's noise, so it learns slowly, and a disturbance that turns with the vehicle
(a plant with more drag or weaker fins in a long turn, a heading bias) leaves a steady error of tenths of a metre
that the estimator never catches up with. The trim integrates the error it measures in the leader's level frame
(surge, sway, heave) and shifts the slot the MPC tracks by minus that integral, slowly (a time constant of tens of
seconds, far slower than the closed loop and than the navigation's noise): what remains of the error on average
goes, whatever its source. Errors larger than ``gate`` on any axis (an approach, a formation change, a drop-back
loop) teach it nothing, and the shift is bounded per axis by ``max_offset``: a trim is a correction, never a way to
leave the slot. A new slot (the formation's next phase, a new formation) starts without one, since part of what
the shift learnt belongs to the slot it was learnt in (the proximity forces of the vehicles beside it), and learns
only once the follower has first come within ``settle`` of it on every axis: the approach to a slot is a transient
to wait out, not an offset to learn (learnt, it winds the shift up and takes minutes to unwind).
"""

from __future__ import annotations

import math

import numpy as np

from vehicles.formation import FormationSchedule, same_phase
from vehicles.schema import Config, NonNegative, Positive


class TrimSettings(Config):
    """A follower's integral action on its formation error (its MPC's ``trim`` table)."""

    time_constant: NonNegative = 0.0  # s: the shift moves by ts / time_constant of the error a period (0: off)
    gate: Positive = 2.0  # m: a larger error on any axis moves nothing
    settle: Positive = 0.3  # m on every axis: a new slot's shift learns once the follower has first come this near
    max_offset: NonNegative = 0.5  # m per axis, the largest shift


class SlotTrim:
    """The shift (surge, sway, heave in the leader's level frame, m) a follower adds to its slot."""

    def __init__(self, settings: TrimSettings, ts: float) -> None:
        self.settings = settings
        self.gain = ts / settings.time_constant if settings.time_constant > 0 else 0.0
        self.shift = np.zeros(3)
        self._slot: tuple[FormationSchedule, int] | None = None  # the schedule and phase the shift was learnt in
        self._settled = False  # the follower has come within ``settle`` of this slot

    @property
    def on(self) -> bool:
        return self.gain > 0

    def reset(self) -> None:
        self.shift = np.zeros(3)
        self._slot = None
        self._settled = False

    def update(self, schedule: FormationSchedule, follower: str, t: float, position: np.ndarray,
               leader_eta: np.ndarray) -> None:
        """Move the shift by this period's error of ``position`` (the follower's, NED) against its untrimmed slot
        at time t, the leader at ``leader_eta``; nothing before the follower has first come within ``settle`` of
        this slot, nor when the error is beyond the gate or not finite."""
        if not self.on:
            return
        slot_now = (schedule, schedule.phase_index(t))
        if not same_phase(self._slot, slot_now):
            self.reset()
            self._slot = slot_now
        # the level-frame error written out (a tenth of the array calls' cost, every step)
        c, s = math.cos(leader_eta[5]), math.sin(leader_eta[5])
        north, east, down = (np.asarray(position[0:3]) - leader_eta[0:3]).tolist()
        slot = schedule.offset(follower, t).tolist()
        error = (c * north + s * east - slot[0], -s * north + c * east - slot[1], down - slot[2])
        largest = max(abs(err) for err in error) if all(math.isfinite(err) for err in error) else math.inf
        self._settled = self._settled or largest <= self.settings.settle
        if not (self._settled and largest <= self.settings.gate):
            return
        most = self.settings.max_offset
        for i, err in enumerate(error):
            self.shift[i] = min(max(self.shift[i] - self.gain * err, -most), most)
