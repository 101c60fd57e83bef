"""The formation schedule: phases in time, each giving every follower an offset from the leader.

Offsets are ``[surge, sway, heave]`` in metres in the leader's *level* frame: forward along the leader's heading,
starboard, and down. Using the level frame (yaw only, not roll and pitch) keeps a heave offset vertical when the
leader pitches. The paper switches phases instantly; ``transition="smooth"`` blends each offset over
``blend_time`` seconds with a quintic smooth-step (zero velocity and acceleration at both ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numba as nb
import numpy as np

from vehicles.frames import ned_to_level, offsets_to_ned

TRANSITIONS = ("instant", "smooth")


class ScheduleError(ValueError):
    """A formation schedule that cannot be used (empty, unordered, non-finite or inconsistent)."""


@dataclass(frozen=True)
class Phase:
    start: float
    offsets: Mapping[str, tuple[float, float, float]]


@nb.njit(cache=True, nogil=True)
def _offsets(starts: np.ndarray, table: np.ndarray, times: np.ndarray, smooth: bool, blend_time: float) -> np.ndarray:
    """Compiled :meth:`FormationSchedule.offsets`: the phase of each time (phase 0 before its start; a NaN time in
    the last, as numpy's searchsorted puts it), blended from the phase before when ``smooth`` by the quintic
    smooth-step, 0 -> 1 with zero first and second derivatives at both ends (tests/vehicles/test_formation.py
    holds the numpy formula it equals to the last bit)."""
    n = starts.shape[0]
    out = np.empty((times.shape[0], 3))
    for m in range(times.shape[0]):
        t = times[m]
        after = n  # the first phase that starts after t
        if t == t:
            after = 0
            while after < n and starts[after] <= t:
                after += 1
        index = max(after - 1, 0)
        if smooth and index > 0:
            s = (t - starts[index]) / blend_time
            if s < 0.0:  # np.clip: a NaN stays NaN
                s = 0.0
            elif s > 1.0:
                s = 1.0
            weight = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
            for j in range(3):
                before = table[index - 1, j]
                out[m, j] = before + weight * (table[index, j] - before)
        else:
            for j in range(3):
                out[m, j] = table[index, j]
    return out


@dataclass(frozen=True)
class FormationSchedule:
    phases: tuple[Phase, ...]
    transition: str = "instant"
    blend_time: float = 60.0

    def __post_init__(self) -> None:
        if not self.phases:
            raise ScheduleError("formation schedule: at least one phase is needed")
        if self.transition not in TRANSITIONS:
            raise ScheduleError(f"formation schedule: transition must be one of {TRANSITIONS}, "
                                f"not {self.transition!r}")
        if not (math.isfinite(self.blend_time) and self.blend_time > 0):
            raise ScheduleError("formation schedule: blend_time must be a finite number > 0")
        ids = set(self.phases[0].offsets)  # none: a vehicle alone (an excitation run, vehicles/control/excitation.py)
        previous = -math.inf
        for i, phase in enumerate(self.phases):
            if not math.isfinite(phase.start):
                raise ScheduleError(f"formation schedule: phase {i} has a non-finite start time")
            if phase.start <= previous:
                raise ScheduleError(f"formation schedule: phase {i} starts at {phase.start} s, not after "
                                    f"phase {i - 1} ({previous} s); start times must increase")
            previous = phase.start
            if set(phase.offsets) != ids:
                raise ScheduleError(f"formation schedule: phase {i} names followers {sorted(phase.offsets)}, "
                                    f"phase 0 names {sorted(ids)}; every phase must name the same followers")
            for vid, offset in phase.offsets.items():
                if len(offset) != 3 or not all(math.isfinite(float(v)) for v in offset):
                    raise ScheduleError(f"formation schedule: phase {i}, follower {vid!r}: the offset must be "
                                        f"three finite numbers [surge, sway, heave], got {offset!r}")

    @property
    def followers(self) -> list[str]:
        return sorted(self.phases[0].offsets)

    def phase_index(self, t: float) -> int:
        """Index of the phase active at time t (phase 0 before its start)."""
        index = 0
        for i, phase in enumerate(self.phases):
            if t >= phase.start:
                index = i
        return index

    def offset(self, follower: str, t: float) -> np.ndarray:
        """The commanded offset of a follower at time t, blended when the schedule is smooth."""
        return self.offsets(follower, np.array([float(t)]))[0]

    def offsets(self, follower: str, times: np.ndarray) -> np.ndarray:
        """Offsets (n, 3) at many times at once (phase 0 before its start): the MPC asks for the whole horizon,
        every step (compiled; each follower's table of phase starts and offsets is built once, so a schedule
        must not be changed in place: a new formation is a new schedule, as ``set_schedule`` takes it)."""
        tables = self.__dict__.setdefault("_tables", {})  # not a field: no part of equality or the dict form
        if follower not in tables:
            if follower not in self.phases[0].offsets:
                raise KeyError(f"follower {follower!r} is not in the formation schedule")
            tables[follower] = (np.array([p.start for p in self.phases], dtype=float),
                                np.array([p.offsets[follower] for p in self.phases], dtype=float))
        starts, table = tables[follower]
        return _offsets(starts, table, np.ascontiguousarray(times, dtype=float), self.transition == "smooth",
                        float(self.blend_time))

    def desired_positions(self, follower: str, times: np.ndarray, leader_eta: np.ndarray,
                          offset_times: np.ndarray | None = None) -> np.ndarray:
        """NED slot positions (n, 3) at the given times from the leader's eta (n, 6) at those times.

        ``offset_times`` (default: ``times``) are the times whose offsets are used: a follower that does not
        look ahead in the schedule passes the times clamped to now."""
        off = self.offsets(follower, np.asarray(times if offset_times is None else offset_times, dtype=float))
        leader_eta = np.ascontiguousarray(leader_eta, dtype=float)
        return offsets_to_ned(leader_eta, np.cos(leader_eta[:, 5]), np.sin(leader_eta[:, 5]), off)

    def desired_position(self, follower: str, t: float, leader_eta: np.ndarray) -> np.ndarray:
        """NED position of a follower's slot at time t, from the leader's eta at that time."""
        eta = np.asarray(leader_eta, dtype=float)[None, :]
        return self.desired_positions(follower, np.array([float(t)]), eta)[0]

    # --- plain-data form, as carried in messages, scenario files and logs ------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "transition": self.transition,
            "blend_time": self.blend_time,
            "phases": [{"t": p.start, "offsets": {k: [float(v) for v in o] for k, o in p.offsets.items()}}
                       for p in self.phases],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "FormationSchedule":
        try:
            raw = data["phases"]
            phases = tuple(Phase(float(p["t"]), {str(k): tuple(float(v) for v in o)
                                                 for k, o in dict(p["offsets"]).items()}) for p in raw)
        except (KeyError, TypeError, ValueError) as exc:
            raise ScheduleError(f"formation schedule: malformed phases ({exc!r}); expected "
                                f"[{{'t': start_s, 'offsets': {{id: [surge, sway, heave]}}}}, ...]") from None
        return cls(phases, str(data.get("transition", "instant")), float(data.get("blend_time", 60.0)))


def level_frame_error(position: np.ndarray, desired: np.ndarray, leader_yaw: float) -> np.ndarray:
    """Err_x, Err_y, Err_z of the paper: position minus desired, in the leader's level frame."""
    return ned_to_level(leader_yaw, np.asarray(position, dtype=float) - np.asarray(desired, dtype=float))


def same_phase(a: tuple[FormationSchedule, int] | None, b: tuple[FormationSchedule, int]) -> bool:
    """Whether two (schedule, phase index) pairs name the same slots: the same schedule object (a new formation is
    a new schedule, never one changed in place) and the same phase of it."""
    return a is not None and a[0] is b[0] and a[1] == b[1]


def neighbours(schedule: FormationSchedule, follower: str, count: int = 4) -> list[str]:
    """A bounded, fixed set of the followers whose slots come closest to this follower's in any phase.

    Each follower keeps clear of these (besides the leader); fixing the set keeps each vehicle's subscriptions,
    and so the messages per tick, linear in the fleet size.
    """
    own = [np.asarray(p.offsets[follower], dtype=float) for p in schedule.phases]
    scored = []
    for other in schedule.followers:
        if other == follower:
            continue
        dist = min(float(np.linalg.norm(own[i] - np.asarray(p.offsets[other], dtype=float)))
                   for i, p in enumerate(schedule.phases))
        scored.append((dist, other))
    return [other for _, other in sorted(scored)[:count]]
