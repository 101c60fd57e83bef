"""What a follower should do over its horizon: its slot, the heading and speed that hold it, from the leader's plan.

The leader publishes its predicted trajectory (a :class:`LeaderPlan`); the formation schedule is known ahead, so the
follower's slot is previewed over the whole horizon, coming phase changes included.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numba as nb
import numpy as np

from vehicles.arrays import all_finite, read_only_array, strictly_increasing
from vehicles.formation import FormationSchedule
from vehicles.frames import ned_to_level, offsets_to_ned


@functools.lru_cache(maxsize=64)
def horizon_steps(ts: float, n: int) -> np.ndarray:
    """``ts * np.arange(n + 1)``, read-only, made once per (ts, n): every step adds its own start time to it (the
    same numbers as computing it each time)."""
    return read_only_array(ts * np.arange(n + 1))


@nb.njit(cache=True, nogil=True)
def sample_eta(src_t: np.ndarray, src_eta: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Compiled :meth:`Plan.sample` (called for the leader and every neighbour at every step)."""
    n = src_t.shape[0]
    eta = src_eta.copy()
    for i in range(3, 6):  # unwrap the angles
        shift = 0.0
        for j in range(1, n):
            step = src_eta[j, i] - src_eta[j - 1, i]
            if step > math.pi:
                shift -= 2.0 * math.pi * math.floor((step + math.pi) / (2.0 * math.pi))
            elif step < -math.pi:
                shift += 2.0 * math.pi * math.floor((-step + math.pi) / (2.0 * math.pi))
            eta[j, i] = src_eta[j, i] + shift
    out = np.empty((times.shape[0], 6))
    j = 0
    for m in range(times.shape[0]):
        t = times[m]
        if t <= src_t[0]:
            lo = 0
        elif t >= src_t[n - 1]:
            lo = n - 2
        else:
            while j > 0 and src_t[j] > t:
                j -= 1
            while j < n - 2 and src_t[j + 1] <= t:
                j += 1
            lo = j
        w = (t - src_t[lo]) / (src_t[lo + 1] - src_t[lo])
        if t < src_t[0] or t > src_t[n - 1]:  # extrapolate at the end segment's rate
            anchor = 0 if t < src_t[0] else n - 1
            for i in range(6):
                rate = (eta[lo + 1, i] - eta[lo, i]) / (src_t[lo + 1] - src_t[lo])
                out[m, i] = eta[anchor, i] + rate * (t - src_t[anchor])
        else:
            for i in range(6):
                out[m, i] = eta[lo, i] + w * (eta[lo + 1, i] - eta[lo, i])
    return out


@nb.njit(cache=True, nogil=True)
def _positions_into(src_t: np.ndarray, src_eta: np.ndarray, times: np.ndarray, out: np.ndarray) -> bool:
    eta = sample_eta(src_t, src_eta, times)
    ok = True
    for m in range(times.shape[0]):
        for i in range(3):
            out[m, i] = eta[m, i]
            ok &= abs(eta[m, i]) < math.inf
    return ok


@dataclass(frozen=True)
class Plan:
    """A vehicle's predicted trajectory: times (n,), eta (n, 6) and nu (n, 6) at those times.

    The leader publishes one for its followers; each follower publishes its own for its neighbours. ``clearance``:
    metres to keep from it beyond the separation a controller keeps anyway (a lost vehicle's last plan, whose
    vehicle is ever less likely to be where it says: fleet/nodes/vehicle.py). ``spread``: None, or (n,) metres by
    which the vehicle may be off the plan at each time (a piloted leader's prediction, vehicles/control/piloted.py,
    from its fit's residuals)."""

    times: np.ndarray
    eta: np.ndarray
    nu: np.ndarray
    clearance: float = 0.0
    spread: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.times)
        if n < 2 or np.ndim(self.times) != 1 or self.eta.shape != (n, 6) or self.nu.shape != (n, 6):
            raise ValueError(f"plan: need n >= 2 times with (n, 6) eta and nu, got {len(self.times)}, "
                             f"{self.eta.shape}, {self.nu.shape}")
        if not (all_finite(self.times) and all_finite(self.eta) and all_finite(self.nu)):
            raise ValueError("plan: non-finite values")
        if not strictly_increasing(self.times):
            raise ValueError("plan: times must increase")
        if self.spread is not None and (np.shape(self.spread) != (n,) or not all_finite(self.spread)
                                        or np.any(np.asarray(self.spread) < 0)):
            raise ValueError(f"plan: spread must be None or {n} finite numbers >= 0, got {np.shape(self.spread)}")

    @classmethod
    def from_checked(cls, times: np.ndarray, eta: np.ndarray, nu: np.ndarray,
                     spread: np.ndarray | None = None) -> "Plan":
        """A plan from arrays known to pass ``__post_init__``'s checks (n >= 2 rows, (n, 6) eta and nu, all
        finite, times strictly increasing), which are not made again: those of a plan message, which its decoder
        checked (fleet.messages; a follower builds five plans a tick from its messages), and a follower's own
        prediction, which its agent checked (vehicles.agent)."""
        plan = object.__new__(cls)
        for name, value in (("times", times), ("eta", eta), ("nu", nu), ("clearance", 0.0), ("spread", spread)):
            object.__setattr__(plan, name, value)
        return plan

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Eta at the given times: linear interpolation (angles unwrapped), constant-rate extrapolation."""
        return sample_eta(np.ascontiguousarray(self.times, dtype=np.float64),
                          np.ascontiguousarray(self.eta, dtype=np.float64),
                          np.ascontiguousarray(times, dtype=np.float64))

    def at(self, t: float) -> np.ndarray:
        """Eta at the one time t, read-only: :meth:`sample`'s row, kept for the next call at the same time (a
        follower's navigation, its monitor and its slot trim each ask for the leader's at the tick)."""
        kept = self.__dict__.get("_at")  # not a field: no part of the dataclass
        if kept is not None and kept[0] == t:
            return kept[1]
        row = self.sample(np.array([t], dtype=np.float64))[0]
        row.flags.writeable = False
        self.__dict__["_at"] = (t, row)
        return row

    def positions_into(self, times: np.ndarray, out: np.ndarray) -> bool:
        """The positions of :meth:`sample` at ``times`` written into ``out`` (len(times), 3); whether they are all
        finite (a follower stacks its neighbours' this way, one compiled call each)."""
        return _positions_into(np.ascontiguousarray(self.times, dtype=np.float64),
                               np.ascontiguousarray(self.eta, dtype=np.float64), times, out)

    @classmethod
    def from_state(cls, t: float, eta: np.ndarray, nu: np.ndarray, horizon: float, ts: float) -> "Plan":
        """A constant-velocity, constant-turn-rate extrapolation, used when no plan has been received."""
        times = t + np.arange(0.0, horizon + ts / 2, ts)
        rot_vel = np.array([math.cos(eta[5]) * nu[0] - math.sin(eta[5]) * nu[1],
                            math.sin(eta[5]) * nu[0] + math.cos(eta[5]) * nu[1]])
        etas = np.zeros((len(times), 6))
        psi, pos = float(eta[5]), np.array(eta[0:3], dtype=float)
        for k, _ in enumerate(times):
            etas[k, 0:3] = pos
            etas[k, 3:6] = [eta[3], eta[4], psi]
            speed = math.hypot(*rot_vel)
            course = psi + math.atan2(nu[1], nu[0])
            pos = pos + ts * np.array([speed * math.cos(course), speed * math.sin(course), 0.0])
            psi += ts * float(nu[5])
        return cls(times, etas, np.tile(np.asarray(nu, dtype=float), (len(times), 1)))


def _approach(slot: np.ndarray, position_now: np.ndarray, leader: np.ndarray, ts: float, speed: float,
              clearance: float = 0.0, taper: float = 0.0, catch_up_speed: float = 0.0,
              catch_up_distance: float = 0.0) -> np.ndarray:
    """Slot positions (n, 3) offset by the follower's present error, which shrinks at ``speed`` (m/s) along the
    horizon, in the leader's level frame (so it turns with the leader).

    The error shrinks along the straight line to the slot, or, when that line passes within ``clearance`` (m,
    horizontally) of the leader, through a waypoint ``clearance`` from the leader, astern of it (the side a slow
    vehicle can always reach: it slows down). With ``taper`` > 0 (s) the last ``speed * taper`` metres close
    exponentially with that time constant, so the approach velocity asked for eases off before the slot.

    With ``catch_up_speed`` > 0 the error shrinks at that speed instead while the slot is more than
    ``catch_up_distance`` (m) ahead of the follower: catching up means speeding up, where a finned vehicle's fins
    work better, not slowing down, where they fail; the speed falls back to ``speed`` inside that distance."""
    here = ned_to_level(leader[0, 5], position_now - leader[0, 0:3])  # the follower, relative to the leader
    goal = ned_to_level(leader[0, 5], slot[0] - leader[0, 0:3])  # its slot
    if catch_up_speed > 0 and goal[0] - here[0] > catch_up_distance:
        speed = catch_up_speed
    points = [here]
    if clearance > 0:
        seg = goal[0:2] - here[0:2]
        length2 = float(seg @ seg)
        a = 0.0 if length2 <= 0 else min(max(-float(here[0:2] @ seg) / length2, 0.0), 1.0)
        closest = here[0:2] + a * seg
        if 0.0 < a < 1.0 and float(np.hypot(*closest)) < clearance:
            normal = np.array([-seg[1], seg[0]]) / math.sqrt(length2)
            if normal[0] > 0:  # astern
                normal = -normal
            way = np.empty(3)
            way[0:2] = normal * clearance
            way[2] = here[2] + a * (goal[2] - here[2])
            points.append(way)
    points.append(goal)
    legs = [float(np.linalg.norm(b - a)) for a, b in zip(points, points[1:])]
    total = sum(legs)
    if total <= 0.0:
        return slot
    tau = ts * np.arange(slot.shape[0])
    if taper > 0:
        linear_for = max(total - speed * taper, 0.0) / speed
        tail = min(total, speed * taper)
        remaining = np.where(tau < linear_for, total - speed * tau,
                             tail * np.exp(-(tau - linear_for) / taper))
        arc = total - remaining
    else:
        arc = np.minimum(speed * tau, total)
    along = np.empty((slot.shape[0], 3))
    done = 0.0
    for (a, b), leg in zip(zip(points, points[1:]), legs):
        on = (arc >= done) & (arc <= done + leg)
        if leg > 0:
            along[on] = a + np.outer((arc[on] - done) / leg, b - a)
        done += leg
    left = along - goal  # what is left of the error at each instant, leader's level frame
    return offsets_to_ned(slot, np.cos(leader[:, 5]), np.sin(leader[:, 5]), left)


@dataclass(frozen=True)
class Reference:
    """Per sampling instant k = 0..Np: slot position (NED) and the water-relative course (``heading``),
    flight-path angle (``pitch``) and horizontal speed (``surge``) that hold it."""

    position: np.ndarray
    heading: np.ndarray
    pitch: np.ndarray
    surge: np.ndarray
    heading_valid: np.ndarray
    leader_position: np.ndarray


def follower_reference(schedule: FormationSchedule, follower: str, plan: Plan, t0: float, ts: float,
                       n_p: int, current: np.ndarray, preview: bool = True,
                       schedule_preview: float | None = None, position_now: np.ndarray | None = None,
                       approach_speed: float = 0.0, approach_clearance: float = 0.0,
                       approach_taper: float = 0.0,
                       position_path: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                       approach_catch_up_speed: float = 0.0, approach_catch_up_distance: float = 0.0,
                       trim: np.ndarray | None = None) -> Reference:
    """The reference over the horizon: the slot's position and, from the slot's velocity less the current, the
    course, speed and flight-path angle through the water that hold it (``heading``, ``surge``, ``pitch``).

    ``schedule_preview``: how many seconds of the formation schedule to look ahead (None: the whole horizon).
    ``approach_speed`` > 0 (m/s, with ``position_now``, the follower's measured NED position): the position
    reference starts at the follower and closes on the slot along a straight line in the leader's level frame at
    that speed relative to the slot, reaching it after |error| / approach_speed seconds; the course, speed and
    flight-path references then include that approach velocity. A far slot is then asked for at a pace the
    vehicle can fly rather than at once. Near the slot (|error| < approach_speed * ts) it is the slot itself.
    ``approach_clearance`` (m): a path that would pass closer than this to the leader goes round astern of it;
    ``approach_taper`` (s): the approach eases off exponentially with this time constant near the slot;
    ``approach_catch_up_speed`` and ``approach_catch_up_distance``: a faster approach while the slot is far ahead
    (``_approach``).
    ``position_path(times, slot)``: NED positions that replace the position reference (a drop-back loop,
    dropback.py). ``trim``: a shift of the slot in the leader's level frame (surge, sway, heave; trim.py)."""
    times = t0 + horizon_steps(ts, n_p)
    leader = plan.sample(times)
    if not preview:
        leader = np.tile(plan.sample(np.array([t0]))[0], (n_p + 1, 1))
        times = np.full(n_p + 1, t0)
    offset_times = times if schedule_preview is None else np.minimum(times, t0 + schedule_preview)
    position = schedule.desired_positions(follower, times, leader, offset_times)
    if trim is not None and np.any(trim):
        position = offsets_to_ned(position, np.cos(leader[:, 5]), np.sin(leader[:, 5]),
                                  np.tile(np.asarray(trim, dtype=float), (len(times), 1)))
    if approach_speed > 0 and position_now is not None and preview:
        position = _approach(position, np.asarray(position_now, dtype=float), leader, ts, approach_speed,
                             approach_clearance, approach_taper, approach_catch_up_speed,
                             approach_catch_up_distance)
    if position_path is not None and preview:
        position = position_path(times, position)
    water = _water(position, ts, np.asarray(current, dtype=float), preview)
    horizontal = np.hypot(water[:, 0], water[:, 1])
    course, path, valid, unwrapped = _course_path(horizontal, np.arctan2(water[:, 1], water[:, 0]),
                                                  np.arctan2(water[:, 2], np.maximum(horizontal, 1e-6)), leader)
    if not unwrapped:  # a jump of pi or more: np.unwrap's own correction
        course = np.unwrap(course)
    return Reference(position, course, path, horizontal, valid, leader[:, 0:3])


@nb.njit(cache=True, nogil=True)
def _water(position: np.ndarray, ts: float, current: np.ndarray, preview: bool) -> np.ndarray:
    """The slot's velocity (central differences inside, one-sided at the ends; zero without preview) less the
    current."""
    n = position.shape[0]
    out = np.empty((n, 3))
    two = 2.0 * ts
    for i in range(3):
        for k in range(n):
            if not preview:
                v = 0.0
            elif k == 0:
                v = (position[1, i] - position[0, i]) / ts
            elif k == n - 1:
                v = (position[n - 1, i] - position[n - 2, i]) / ts
            else:
                v = (position[k + 1, i] - position[k - 1, i]) / two
            out[k, i] = v - current[i]
    return out


@nb.njit(cache=True, nogil=True)
def _course_path(horizontal: np.ndarray, course_angle: np.ndarray, path_angle: np.ndarray, leader: np.ndarray):
    """Course (np.unwrap's, when no step reaches pi), flight-path angle and where the course is defined."""
    n = horizontal.shape[0]
    course = np.empty(n)
    path = np.empty(n)
    valid = horizontal > 0.1
    for k in range(n):
        course[k] = course_angle[k] if valid[k] else leader[k, 5]
        path[k] = -path_angle[k] if valid[k] else 0.0
    unwrapped = True
    for k in range(1, n):
        if not abs(course[k] - course[k - 1]) < math.pi:
            unwrapped = False
    if unwrapped:  # np.unwrap: no correction, p[1:] + 0.0
        for k in range(n - 1, 0, -1):
            course[k] = course[k] + 0.0
    return course, path, valid, unwrapped
