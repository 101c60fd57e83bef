"""A follower's declared safe behaviour: hold depth and heading at a safe speed, keeping clear of the others.

The follower's own controller flies it, with its constraints and its separation from the other vehicles' plans
intact: only what it tracks changes. Its slot becomes a point that moves from where the follower was when it
turned safe, along the heading it had, at its depth, at the safe speed; the formation's geometry is kept by a
virtual leader at the follower's offset from that point (the offsets frozen at that moment), so the controller
sees a leader at the same distance as before, and keeps clear of the real leader's last plan as of a neighbour's.
In a current it crabs to stay on that line: what it holds is its track over the ground, the heading it had.
"""

from __future__ import annotations

import math

import numpy as np

from vehicles.control.reference import Plan, horizon_steps
from vehicles.formation import FormationSchedule, Phase
from vehicles.frames import offsets_to_ned

MIN_SAFE_SPEED = 0.3  # m/s: below this a finned vehicle cannot steer (a hovering one holds its heading at it)


class Hold:
    """The line held in the safe behaviour, fixed when it starts (:meth:`start`), as a virtual leader's plan."""

    def __init__(self, follower: str, ts: float, steps: int) -> None:
        self.follower = follower
        self.ts = ts
        self.steps = steps
        self.schedule: FormationSchedule | None = None  # the offsets frozen when it started
        self._start: tuple[float, np.ndarray, float, float] | None = None  # t0, position, heading, speed

    @property
    def active(self) -> bool:
        return self._start is not None

    def start(self, t: float, x: np.ndarray, schedule: FormationSchedule, speed: float | None) -> None:
        """Hold from time t the depth and heading of state x at ``speed`` (None: its present speed)."""
        x = np.asarray(x, dtype=float)
        present = math.hypot(float(x[6]), float(x[7]))
        held = max(MIN_SAFE_SPEED, present if speed is None else speed)
        offsets = {vid: tuple(float(v) for v in schedule.offset(vid, t)) for vid in schedule.followers}
        self.schedule = FormationSchedule((Phase(t, offsets),))
        self._start = (t, x[0:3].copy(), float(x[5]), held)

    def stop(self) -> None:
        self._start = None
        self.schedule = None

    def leader_plan(self, t: float) -> Plan:
        """The virtual leader's plan from time t over the horizon: the held point less the frozen offset."""
        t0, position, heading, speed = self._start
        times = t + horizon_steps(self.ts, self.steps)
        along = speed * (times - t0)
        point = np.empty((times.shape[0], 3))
        point[:, 0] = position[0] + along * math.cos(heading)
        point[:, 1] = position[1] + along * math.sin(heading)
        point[:, 2] = position[2]
        offset = np.tile(np.asarray(self.schedule.offset(self.follower, t0), dtype=float), (times.shape[0], 1))
        cos, sin = np.full(times.shape[0], math.cos(heading)), np.full(times.shape[0], math.sin(heading))
        eta = np.zeros((times.shape[0], 6))
        eta[:, 0:3] = point - (offsets_to_ned(np.zeros((times.shape[0], 6)), cos, sin, offset))
        eta[:, 5] = heading
        nu = np.zeros((times.shape[0], 6))
        nu[:, 0] = speed
        return Plan(times, eta, nu)
