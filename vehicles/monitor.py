"""A follower's own judgement of whether it holds its slot, and when to stop trying.

A QP that solves is not a follower that holds its slot: the solver reports ``solved`` while a follower with a
drifting navigation solution or a silent leader flies away from where the formation needs it. The monitor looks,
once a tick, at what the follower itself knows (:class:`Observation`):

* ``uncertain``: the navigation estimate's horizontal position uncertainty (1 sigma, the larger axis of its
  covariance) is beyond ``position_sigma_m``: the follower no longer knows where it is well enough;
* ``off_slot``: its estimated distance from its slot has been beyond ``error_m`` for ``error_s`` seconds, and it
  has grown by ``grow_m`` from its least in that time (the follower drifts away or falls behind) or has not
  shrunk at ``closing_mps`` over the last ``stuck_s`` seconds (it is stuck at a distance). An approach is neither:
  at the start of a run or after a formation change the distance stays put while a slow vehicle turns toward its
  slot, then shrinks, and bulges by two metres at most when the path goes round astern of the leader; a
  planned manoeuvre away from the slot (a drop-back loop, vehicles/control/dropback.py) is not being off it.
  A follower drifting off at 0.25 m/s or faster is off its slot within 10 s of passing ``error_m``; a slower
  drift shows as not closing, within ``stuck_s``. A follower that swings about its slot is off it too: the
  excursion beyond ``error_m`` that is the ``swings``-th to begin within ``swing_window_s`` seconds is
  ``off_slot`` from its start, however short each one is (an oscillating loop that passes the bound and comes
  back every few seconds never stands beyond it for ``error_s``). An excursion counts once the follower has come
  back within half of ``error_m`` since the last (noise about the bound is not a swing); an approach is one;
* ``leader_silent``: the newest information from the leader is older than ``leader_age_s``.

Any of these puts the follower in mode ``degraded``: it goes on flying its formation, and says so. A follower
that cannot trust what it flies by (``uncertain`` or ``leader_silent`` for ``safe_after_s`` seconds) turns to its
declared safe behaviour, mode ``safe`` (``vehicles/control/hold.py``: hold depth and heading, loiter, or surface,
as the scenario chooses, keeping clear of the others). With ``leader_lost_s`` set (an acoustic link's rule,
vehicles/link.py), a silent leader counts only by its age: safe once nothing has come from it for that long, and
safe while nothing comes. Off its slot with good information it stays ``degraded`` and keeps closing: holding a
course would only take it farther from a formation it can still rejoin. With every cause clear for ``recover_s``
seconds the follower is ``nominal`` again; in ``safe`` it drifts from its slot by design, so only the other causes
hold it there: with those clear for ``recover_s`` it rejoins, ``degraded`` until it holds its slot again.
Pure state machine: the agent feeds it and acts on its mode.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal, get_args

from vehicles.schema import Config, Count, NonNegative, Positive

Mode = Literal["nominal", "degraded", "safe"]
Cause = Literal["uncertain", "off_slot", "leader_silent"]
MODES: tuple[str, ...] = get_args(Mode)
CAUSES: tuple[str, ...] = get_args(Cause)


class MonitorConfig(Config):
    """A follower's ``[vehicles.monitor]`` table: when it says it cannot hold its slot, and what it does then."""

    position_sigma_m: Positive = 2.0  # horizontal 1-sigma of the position estimate beyond this: uncertain
    error_m: Positive = 5.0  # estimated distance from the slot beyond this for error_s, and ...
    error_s: Positive = 8.0
    grow_m: Positive = 2.5  # ... grown by this from its least since, or ...
    closing_mps: NonNegative = 0.02  # ... shrinking slower than this ...
    stuck_s: Positive = 60.0  # ... over this long: off_slot
    # the excursions beyond error_m, each after a return within half of it, begun within swing_window_s that make
    # the last one off_slot (0: no such rule)
    swings: Count = 3
    swing_window_s: Positive = 120.0
    leader_age_s: Positive = 10.0  # the leader's newest information older than this: leader_silent
    safe_after_s: NonNegative = 30.0  # uncertain or leader_silent this long: the safe behaviour
    leader_lost_s: Positive | None = None  # the leader's newest information older than this: the safe behaviour
    # (leader_silent then no longer counts toward safe_after_s)
    recover_s: NonNegative = 10.0  # every cause clear this long: nominal again
    safe_speed: Positive | None = None  # m/s through the water in the safe behaviour (None: the speed it has then)
    safe_behaviour: Literal["hold", "loiter", "surface"] = "hold"  # vehicles/control/hold.py
    loiter_radius_m: Positive = 30.0  # loiter: the radius flown at the safe speed (every follower turns as fast)
    ascent_mps: Positive = 0.25  # surface: the rate of rise
    surface_depth_m: NonNegative = 0.5  # surface: the depth it rises to

    def check(self) -> None:
        if self.leader_lost_s is not None and self.leader_lost_s <= self.leader_age_s:
            raise ValueError(f"leader_lost_s: expected more than leader_age_s ({self.leader_age_s:g} s), got "
                             f"{self.leader_lost_s:g}")


@dataclass(frozen=True)
class Observation:
    """What a follower knows at time ``t``, as the monitor reads it; a non-finite figure counts as the worst."""

    t: float
    slot_error_m: float  # its estimated distance from its slot
    position_sigma_m: float = 0.0  # the horizontal 1-sigma of its position estimate (0: the truth)
    leader_age_s: float = 0.0  # seconds since the leader's newest information
    manoeuvre: bool = False  # its controller flies a planned manoeuvre away from the slot


@dataclass(frozen=True)
class Health:
    """The monitor's verdict for one tick: the mode, and the causes that stand now (empty when none)."""

    mode: Mode
    causes: tuple[Cause, ...] = ()


class Monitor:
    """The state machine of the module docstring, fed once a tick by :meth:`observe`."""

    def __init__(self, config: MonitorConfig | None = None) -> None:
        self.config = config or MonitorConfig()
        self.mode: Mode = "nominal"
        self._clear_since: float | None = None  # when every cause last became clear (in degraded or safe)
        self._blind_since: float | None = None  # since when uncertain or leader_silent has stood
        self._far_since: float | None = None  # since when the slot error has been beyond error_m
        self._far: deque[tuple[float, float]] = deque()  # (t, error) beyond error_m, over stuck_s at most
        self._least = math.inf  # the least error since it went beyond error_m
        self._swings: deque[float] = deque()  # when each excursion beyond error_m began, over swing_window_s
        self._returned = True  # whether the error has been within half of error_m since the last excursion began

    def observe(self, seen: Observation) -> Health:
        """The health at ``seen.t`` (module docstring)."""
        c = self.config
        causes: list[Cause] = []
        if not seen.position_sigma_m <= c.position_sigma_m:  # NaN: not known, so not within the bound
            causes.append("uncertain")
        if self._off_slot(seen):
            causes.append("off_slot")
        if not seen.leader_age_s <= c.leader_age_s:
            causes.append("leader_silent")
        lost = c.leader_lost_s is not None and not seen.leader_age_s <= c.leader_lost_s
        self._advance(seen.t, causes, lost)
        return Health(self.mode, tuple(causes))

    def _off_slot(self, seen: Observation) -> bool:
        c, t = self.config, seen.t
        error = seen.slot_error_m if math.isfinite(seen.slot_error_m) else math.inf
        if error <= 0.5 * c.error_m:
            self._returned = True
        if error <= c.error_m or seen.manoeuvre:
            self._far_since = None
            self._far.clear()
            return False
        swings = self._swings
        if self._far_since is None:
            self._far_since = t
            if self._returned:
                swings.append(t)
                self._returned = False
        while swings and swings[0] < t - c.swing_window_s:
            swings.popleft()
        swinging = 0 < c.swings <= len(swings)
        far = self._far
        far.append((t, error))
        while len(far) > 1 and far[1][0] <= t - c.stuck_s:  # keep one sample at or before the window's start
            far.popleft()
        self._least = min(self._least, error) if self._far_since != t else error
        if swinging:
            return True
        if t - self._far_since < c.error_s:
            return False
        if error - self._least >= c.grow_m:
            return True
        t0, e0 = far[0]
        return t - t0 >= c.stuck_s and e0 - error < c.closing_mps * (t - t0)

    def _advance(self, t: float, causes: list[Cause], lost: bool = False) -> None:
        c = self.config
        counted = ("off_slot",) if c.leader_lost_s is None else ("off_slot", "leader_silent")
        blind = any(cause not in counted for cause in causes)
        if not blind:
            self._blind_since = None
        elif self._blind_since is None:
            self._blind_since = t
        if lost:
            self.mode = "safe"
        if self.mode == "safe":  # holding its course, it drifts from its slot: only the other causes keep it here
            if blind or (c.leader_lost_s is not None and "leader_silent" in causes):
                self._clear_since = None
                return
            if self._clear_since is None:
                self._clear_since = t
            if t - self._clear_since >= c.recover_s:  # rejoin: degraded, the slot error judged afresh
                self.mode, self._clear_since = "degraded", t  # clear now: nominal after recover_s more
                self._far_since = None
                self._far.clear()
                self._swings.clear()
            return
        if causes:
            self._clear_since = None
            if self.mode == "nominal":
                self.mode = "degraded"
            if blind and t - self._blind_since >= c.safe_after_s:
                self.mode = "safe"
            return
        if self.mode == "nominal":
            return
        if self._clear_since is None:
            self._clear_since = t
        if t - self._clear_since >= c.recover_s:
            self.mode, self._clear_since = "nominal", None
