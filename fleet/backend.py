"""What a vehicle node drives: a simulated vehicle, or a real one through the MAVLink bridge (bridge/mavlink.py).

The interface is small so that a bridge can implement it exactly:

* ``state()``: the vehicle's state vector now (eta, nu, actuator states; the model's layout);
* ``apply(command, env, period)``: apply the command for one control period and return the state at its end (a
  simulated vehicle integrates its dynamics with the environment the supervisor injected; a real vehicle sends the
  command, and the water supplies the environment);
* ``faults``, ``fault_ages`` and ``status_text``: what is wrong now, as stable codes (empty when nothing), the
  seconds each has stood, and in words: a bridge's watchdog sends neutral while any fault stands, and the
  controller then holds its current estimate;
* ``close()``: leave the vehicle safe (a bridge sends neutral commands first);
* ``reachable``: the commands the vehicle can give (a bridge's: its force demands at the pilot's gain), which bound
  an MPC follower's;
* ``simulated``: whether the vehicle's physics are this process's (a vehicle that fell behind in real time then
  integrates every period it missed; a real vehicle moved on by itself, and its telemetry says where to).

The vehicle node checks every command before ``apply``: finite and within the model's bounds, or it is replaced by
the controller's safe command. Nothing else reaches an actuator.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from vehicles.plant import SimulatedPlant
from vehicles.scenario import Scenario, VehicleSpec


class Backend(Protocol):
    simulated: bool

    def state(self) -> np.ndarray: ...

    def apply(self, command: np.ndarray, env: np.ndarray, period: float) -> np.ndarray: ...

    @property
    def faults(self) -> tuple[str, ...]: ...

    @property
    def fault_ages(self) -> dict[str, float]: ...

    @property
    def status_text(self) -> str: ...

    @property
    def reachable(self) -> tuple[np.ndarray, np.ndarray]: ...

    def close(self) -> None: ...


class SimBackend(SimulatedPlant):
    """The simulated vehicle: the in-process simulation's plant, unchanged, so both runs integrate the same way."""

    simulated = True
    faults: tuple[str, ...] = ()
    status_text = "ok"

    @property
    def fault_ages(self) -> dict[str, float]:
        return {}

    @property
    def reachable(self) -> tuple[np.ndarray, np.ndarray]:
        return self.model.input_lower, self.model.input_upper

    def close(self) -> None:
        pass


def sim_backend(spec: VehicleSpec, scenario: Scenario, x0: np.ndarray | None = None) -> SimBackend:
    """This vehicle simulated: its plant's model (the nominal one unless its plant table perturbs it), its start
    (``x0``: a restart's, else the scenario's), the scenario's integration step. Every simulated plant of a
    scenario's vehicle is built here."""
    return SimBackend(spec.plant_model, spec.x0 if x0 is None else x0, scenario.dt)


REALTIME_MARGIN = 0.25  # of a period: under the real-time clock a bridge returns its state this much before the tick


def make_backend(spec: VehicleSpec, scenario: Scenario, realtime: bool = False,
                 x0: np.ndarray | None = None) -> Backend:
    """The scenario's choice for this vehicle: simulated dynamics (from ``x0``: a restart's, else the scenario's
    start), or a real vehicle through the MAVLink bridge (which blocks until the vehicle is ready, or raises
    bridge.BridgeError saying what did not come; its telemetry says where it is). ``realtime``: the bridge returns
    its state REALTIME_MARGIN of a period early, so that it is in before the next tick. A piloted leader's bridge
    only observes (``drive=False``): its pilot flies it. A bridge puts its positions in the scenario's frame
    (``[frame] origin``)."""
    if spec.backend == "mavlink":
        from bridge.mavlink import MavlinkBackend

        margin = REALTIME_MARGIN * scenario.ts if realtime else 0.0
        return MavlinkBackend(spec.model, spec.connection, **dict(spec.bridge), pace_margin=margin,
                              drive=spec.controller != "piloted", origin=scenario.frame_origin)
    return sim_backend(spec, scenario, x0)
