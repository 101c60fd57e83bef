"""The follower MPC with one more tracked output: the vehicle's yaw, against the reference course.

The MPC (``vehicles.control.mpc``) tracks the course through the water, which for a finned vehicle is its heading
up to a small sideslip. A thruster vehicle (the BlueROV2) can hold any course at any yaw by swaying, so under that
cost its yaw is free: measured behind a target at 0.5 m/s, it settled 4 to 5 degrees off the target's heading, and
from the surface with a dive it spun. A vehicle that tracks by camera must point the camera at the target, so this
controller also costs yaw against the reference course (where the slot moves too slowly to have one, against the
leader's heading: that is how a hovering search turns on the spot).

``yaw_reference`` (rad), when set, replaces the reference course as the yaw target over the whole horizon: a
camera-guided follower points its camera by it (``vehicles.control.pursuit``: the line of sight to the target
while its course is not known, and never more than a set angle off it), independently of where its slot moves.
"""

from __future__ import annotations

import math

import numpy as np

from vehicles.control.mpc import MpcConfig, MpcFollower
from vehicles.control.reference import Reference
from vehicles.formation import FormationSchedule
from vehicles.models import VehicleModel


class YawTrackingMpc(MpcFollower):
    """:class:`MpcFollower` plus ``yaw_weight`` (per radian) on yaw minus the reference course."""

    def __init__(self, model: VehicleModel, follower_id: str, schedule: FormationSchedule,
                 config: MpcConfig | None = None, yaw_weight: float = 3.0) -> None:
        if not (math.isfinite(yaw_weight) and yaw_weight >= 0):
            raise ValueError(f"mpc: yaw_weight must be a finite number >= 0, got {yaw_weight!r}")
        super().__init__(model, follower_id, schedule, config)
        self.yaw_weight = float(yaw_weight)
        self.yaw_reference: float | None = None  # rad; None: the reference course

    def _cost(self, free: np.ndarray, sens: np.ndarray, ref: Reference, current: np.ndarray, n_dec: int):
        p_mat, c_vec = super()._cost(free, sens, ref, current, n_dec)
        if self.yaw_weight > 0:
            k = np.arange(1, self.config.n_p + 1)
            target = ref.heading[k] if self.yaw_reference is None else self.yaw_reference
            error = (free[k, 5] - target + math.pi) % (2.0 * math.pi) - math.pi
            rows = sens[k, 5, :]  # d(yaw)/d(normalised increments), (n_p, n_dec)
            w2 = (self.yaw_weight * self._decay) ** 2
            p_mat[:n_dec, :n_dec] += 2.0 * (rows * w2[:, None]).T @ rows
            c_vec[:n_dec] += 2.0 * (rows * w2[:, None]).T @ error
        return p_mat, c_vec
