"""The MAVLink backend: a vehicle process owns a real ArduSub BlueROV2 Heavy (or the test vehicle) through it.

Contract (the Backend interface of ``fleet/backend.py``)::

    backend = MavlinkBackend(model, "udpin:0.0.0.0:14550")  # blocks until the vehicle is ready, or raises
    x = backend.state()                     # the model's state layout, from telemetry
    x = backend.apply(u, env, period)       # u: force demand [X, Y, Z, N] within the model's bounds
    backend.faults, backend.status_text     # what is wrong now (empty / "ok" when nothing); backend.status()
    backend.close()                         # neutral commands first, then disarm (disarm_on_close)

``model`` must be the BlueROV2 model (``get_model("bluerov2")``): its inputs are the force demand the bridge turns
into MANUAL_CONTROL sticks, its state layout is what ``state()`` returns.

Construction, in order, each step logged, each with a timeout and a clear ``BridgeError`` when it fails:

1. open the link (any pymavlink connection string) as a ground station (``source_system``, 255 by default) and
   send HEARTBEAT at ``heartbeat_rate`` (>= 1 Hz) from a background thread, until ``close()``;
2. wait for the vehicle's heartbeat (MAV_TYPE_SUBMARINE; ``target_system`` or the first one heard);
3. read SYSID_MYGCS (refuse if it is not our system id: ArduSub would ignore our MANUAL_CONTROL), FRAME_CONFIG
   (refuse unless the Heavy's Vectored_6DOF), JS_GAIN_DEFAULT and JS_THR_GAIN (the pilot gains; a live
   NAMED_VALUE_FLOAT "PilotGain" overrides them at any time);
4. request telemetry at ``telemetry_rate`` with MAV_CMD_SET_MESSAGE_INTERVAL (REQUEST_DATA_STREAM if none is
   accepted) and the EKF origin (MAV_CMD_REQUEST_MESSAGE GPS_GLOBAL_ORIGIN, again every 2 s while it is unknown),
   and wait for attitude and depth;
5. wait up to ``position_timeout`` for a position estimate in the fleet's frame and velocity (``require_position``;
   ``origin``, the fleet frame's [latitude, longitude] in degrees, places it: ``bridge/fleetframe.py``);
6. set the flight mode (MANUAL, STABILIZE or ALT_HOLD) and arm (``arm``), confirmed by the vehicle's heartbeat.

From step 2 on, MANUAL_CONTROL goes out at ``command_rate`` (neutral until the vehicle is ready): ArduSub disarms
after FS_PILOT_TIMEOUT (3 s) without pilot input.

``apply`` clips the demand to the model's bounds, maps it to sticks (``bridge.convert.sticks_from_force``: pilot
gain accounted for, every stick within MANUAL_CONTROL's range; a demand inside the ESCs' dead band,
``esc_dead_band_us``, goes out as pulses beyond it: ``bridge/deadband.py``), sends it and, with ``pace``, returns at the end of
the control period (deadlines advance by ``period``, so the loop does not drift). The background thread repeats the
last command until the next ``apply``.

Watchdog (background thread): telemetry older than ``telemetry_timeout`` (the fields the controller needs), no
vehicle heartbeat for ``heartbeat_timeout``, no ``apply`` for ``command_timeout``, the vehicle disarmed or in
another mode, the vehicle's ids heard from a second address (another vehicle with the same system id, whose
messages are dropped), its EKF origin changed (for ``ORIGIN_FAULT_S``, or longer while a reboot left it unknown):
the bridge sends neutral sticks and lists the fault in ``faults``. It does not re-arm,
change mode or disarm: the vehicle's own failsafes decide. Each fault clears by itself when its cause does:
telemetry only once every needed field is fresh again, the command fault at the next ``apply``.

Observe only (``drive=False``: a piloted leader, whose pilot flies the vehicle through its own ground station): the
bridge reads the vehicle's telemetry and keeps the same watchdog over it (``telemetry``, ``heartbeat`` and ``twin``
faults), and paces ``apply`` as above, but sends no MANUAL_CONTROL and no HEARTBEAT, reads no parameters, and does
not arm, disarm or change the mode; ``apply`` ignores its command. All it sends are the telemetry requests of step
4 (again while the vehicle's telemetry is stale) and, until the vehicle is heard, a parameter read that opens the
route to a vehicle that listens. Without a HEARTBEAT of ours the vehicle's GCS failsafe sees only the pilot's ground
station, whatever ``source_system`` is.

Traffic that is not the vehicle's or not understood (bad bytes, other systems, unknown or invalid messages) is
ignored and counted in ``counters``; nothing on the link can raise in the background thread. Options are checked
by ``bridge/options.py`` (types and ranges: a watchdog timeout of inf would switch the watchdog off).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from typing import Any, Callable

import numpy as np

from bridge import ardusub
from bridge.ardusub import NEUTRAL, Sticks
from bridge.convert import StickMap, sticks_from_force
from bridge.deadband import DeadBandPulser
from bridge.link import CONNECT_TIMEOUT_S, Address, Link, LinkError, mavlink
from bridge.options import check_options, check_origin
from bridge.sources import OWN, VehicleSources
from bridge.telemetry import InvalidMessage, Telemetry
from vehicles.frames import moved_on
from vehicles.models import VehicleModel
from vehicles.models.bluerov2 import BlueROV2Params, allocate

log = logging.getLogger("bridge.mavlink")

TELEMETRY_MESSAGES = ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "EKF_STATUS_REPORT", "VFR_HUD",
                      "SCALED_PRESSURE", "SCALED_PRESSURE2")
PARAMETERS = ("SYSID_MYGCS", "FRAME_CONFIG", "JS_GAIN_DEFAULT", "JS_GAIN_MIN", "JS_GAIN_MAX", "JS_GAIN_STEPS",
              "JS_THR_GAIN")
DEFAULT_PILOT_GAIN = 0.5  # JS_GAIN_DEFAULT's default
GCS_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER
TELEMETRY_RENEW_S = 2.0  # s between renewed requests for telemetry while the vehicle is heard but streams nothing
MAX_FRAME_DISTANCE = 10_000.0  # m from the fleet's origin: farther, the [frame] origin is another site's
ORIGIN_FAULT_S = 2.0  # s (at least two control periods) that an EKF origin change stands as a fault: a tick sees it


class BridgeError(RuntimeError):
    """The bridge cannot start: what did not come, and what to check."""


def carried_on(x: np.ndarray, dt: float) -> np.ndarray:
    """State x with its position and heading moved on by its own body velocity and yaw rate over dt seconds."""
    ahead = moved_on(x, dt)
    ahead[5] += dt * ahead[11]
    return ahead


class MavlinkBackend:
    """A BlueROV2 Heavy under ArduSub over MAVLink, behind the vehicle process's Backend interface."""

    simulated = False  # the water moves it, not this process

    def __init__(self, model: VehicleModel, connection: str, *, source_system: int = 255,
                 source_component: int = GCS_COMPONENT, target_system: int | None = None, mode: str = "MANUAL",
                 arm: bool = True, disarm_on_close: bool = True, require_position: bool = True,
                 connect_timeout: float = 10.0, position_timeout: float = 60.0, telemetry_timeout: float = 1.0,
                 heartbeat_timeout: float = 3.0, command_timeout: float = 3.0, pilot_gain: float | None = None,
                 throttle_gain: float | None = None, telemetry_rate: float = 10.0, command_rate: float = 50.0,
                 heartbeat_rate: float = 2.0, esc_dead_band_us: float = 25.0,
                 thrust_reverse_ratio: float | None = None, pace: bool = True, pace_margin: float = 0.0,
                 surface_pressure: float = 1013.25, water_density: float = 1000.0,
                 origin: tuple[float, float] | None = None, drive: bool = True) -> None:
        if model.name != "bluerov2" or not isinstance(model.description, BlueROV2Params):
            raise ValueError(f"MAVLink bridge: drives the BlueROV2 model (force demand [X, Y, Z, N]), "
                             f"not {model.name!r}")
        if not isinstance(connection, str) or not connection:
            raise ValueError(f"MAVLink bridge: the connection must be a non-empty string, not {connection!r}")
        try:  # the same rules as a scenario's bridge table (bridge/options.py)
            check_options(dict(
                source_system=source_system, source_component=source_component, target_system=target_system,
                mode=mode, arm=arm, disarm_on_close=disarm_on_close, require_position=require_position, pace=pace,
                pace_margin=pace_margin, drive=drive,
                connect_timeout=connect_timeout, position_timeout=position_timeout,
                telemetry_timeout=telemetry_timeout, heartbeat_timeout=heartbeat_timeout,
                command_timeout=command_timeout, pilot_gain=pilot_gain, throttle_gain=throttle_gain,
                telemetry_rate=telemetry_rate, command_rate=command_rate, heartbeat_rate=heartbeat_rate,
                esc_dead_band_us=esc_dead_band_us, thrust_reverse_ratio=thrust_reverse_ratio,
                surface_pressure=surface_pressure, water_density=water_density))
            check_origin(origin)
        except ValueError as exc:
            raise ValueError(f"MAVLink bridge on {connection!r}: {exc}") from None
        rates = {"telemetry_rate": telemetry_rate, "command_rate": command_rate, "heartbeat_rate": heartbeat_rate}
        timeouts = {"connect_timeout": connect_timeout, "position_timeout": position_timeout,
                    "telemetry_timeout": telemetry_timeout, "heartbeat_timeout": heartbeat_timeout,
                    "command_timeout": command_timeout}
        self.model = model
        self.connection = connection
        self.source_system = source_system
        self.target_system = target_system
        self.mode = mode
        self.arm = arm
        self.disarm_on_close = disarm_on_close
        self.required = ("attitude", "rates", "depth") + (("position", "velocity") if require_position else ())
        self.timeouts = timeouts
        self.rates = rates
        self.pace = pace
        self.pace_margin = pace_margin
        self.drive = drive  # False: observe only (the module docstring)
        params = model.description
        self._tcm = params.thruster_matrix()
        self._f_max = params.thrust_forward  # the thrusters' as the sticks are solved for (forward, reverse)
        self._f_min = -params.thrust_reverse if thrust_reverse_ratio is None else -thrust_reverse_ratio * self._f_max
        self._requested_gains = (pilot_gain, throttle_gain)
        self._stick_map = StickMap.for_vehicle(self._tcm, self._f_max, self._f_min,
                                               pilot_gain or DEFAULT_PILOT_GAIN, throttle_gain or 1.0)
        self.telemetry = Telemetry(telemetry_timeout, surface_pressure, water_density, origin)
        self._pulser = DeadBandPulser(esc_dead_band_us, command_rate, self._tcm, self._f_max, self._f_min)

        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._vehicle: tuple[int, int] | None = None
        self._heard: dict[int, str] = {}  # other systems' heartbeats, for the error message
        self._armed: bool | None = None
        self._mode_now: int | None = None
        self._vehicle_heartbeat = -np.inf
        self._acks: dict[int, int] = {}
        self._params: dict[str, float] = {}
        self._live_gain: float | None = None
        self._gains_noted: tuple[float, float] | None = None
        self._texts: deque[str] = deque(maxlen=10)
        self._counters: Counter[str] = Counter()
        self._sticks = NEUTRAL
        self._sent = NEUTRAL
        self._last_apply: float | None = None
        self._active = False
        self._we_armed = False
        self._faults: dict[str, str] = {}  # by fault code: its text
        self._raised_at: dict[str, float] = {}  # by fault code: when it was raised (time.monotonic)
        self._deadline: float | None = None
        self._closed = False
        self._next_renew = 0.0
        self._streams_requested = False  # telemetry asked for with REQUEST_DATA_STREAM (no message interval)
        self._sources = VehicleSources()  # which address is the vehicle's
        self._origin_wanted = False  # ask for GPS_GLOBAL_ORIGIN while it is unknown (from start-up step 4)
        self._next_origin_request = 0.0
        self._origin_hold = ORIGIN_FAULT_S
        self._changes_logged = 0

        try:
            self.link = Link.open(connection, source_system, source_component, connect_timeout)
        except LinkError as exc:
            raise BridgeError(str(exc)) from exc
        self._thread = threading.Thread(target=self._io_loop, name=f"mavlink {connection}", daemon=True)
        self._thread.start()
        try:
            self._start()
        except BaseException:
            self._shutdown()
            raise

    # --- the Backend interface ---------------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """eta and nu from telemetry (the newest readings, stale or not: see ``faults``); the thruster states are
        the thrust the command being sent asks for (not measured)."""
        with self._lock:
            eta, nu = self.telemetry.eta_nu(time.monotonic())
            sticks = NEUTRAL if self._faults or not self._active else self._sticks
        demand = ardusub.force_demand_from_sticks(sticks, self._stick_map.gain, self._stick_map.throttle_gain,
                                                  self._tcm, self._f_max, self._f_min)
        x = self.model.initial_state(eta=eta, nu=nu)
        x[self.model.actuator_slice] = allocate(demand, self.model.params, x)
        return x

    def apply(self, command: np.ndarray, env: np.ndarray, period: float) -> np.ndarray:
        """Send the force demand (held until the next call); with ``pace``, return at the end of the period, or
        ``pace_margin`` seconds before it with the state then carried on to the period's end by the vehicle's own
        velocity (real time: the state reaches the supervisor before the next tick is due). Observing only, the
        command is ignored: nothing is sent."""
        if not self.drive:
            self._watchdog(time.monotonic())
            return self._paced(period)
        u = np.asarray(command, dtype=float)
        if u.shape != (self.model.n_input,) or not np.all(np.isfinite(u)):
            log.error("bridge: unusable command %r; sending neutral", command)
            self._count("rejected_commands")
            u = self.model.neutral_input.copy()
        sticks, cut = sticks_from_force(self.model.clip_input(u), self._stick_map)
        if cut:
            self._count("cut_commands")
        with self._lock:
            self._sticks = sticks
            self._last_apply = time.monotonic()
        self._watchdog(time.monotonic())
        self._send_command()
        return self._paced(period)

    def _paced(self, period: float) -> np.ndarray:
        """The state at the end of the period (``pace``), or at once."""
        if not self.pace:
            return self.state()
        margin = min(self.pace_margin, 0.5 * period)
        self._origin_hold = max(ORIGIN_FAULT_S, 2.0 * period)
        self._wait_period(period, margin)
        return self.state() if margin == 0 else carried_on(self.state(), margin)

    def close(self) -> None:
        """Neutral commands first, then disarm if ``disarm_on_close`` and the bridge armed the vehicle (observing
        only: nothing sent, the link closed)."""
        if self._closed:
            return
        log.info("bridge: closing%s", ": neutral commands" + (", then disarm" if self.disarm_on_close else "")
                 if self.drive else " (observing only: nothing to send)")
        self._shutdown()

    def __enter__(self) -> "MavlinkBackend":
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    # --- status ------------------------------------------------------------------------------------------------
    @property
    def faults(self) -> tuple[str, ...]:
        """The faults standing, as stable codes (``telemetry``, ``heartbeat``, ``command``, ``twin``,
        ``disarmed``, ``mode``, ``ekf_origin``); ``status_text`` says each in words."""
        with self._lock:
            return tuple(self._faults)

    @property
    def fault_ages(self) -> dict[str, float]:
        """By fault code, the seconds it has stood."""
        now = time.monotonic()
        with self._lock:
            return {code: now - self._raised_at.get(code, now) for code in self._faults}

    @property
    def status_text(self) -> str:
        with self._lock:
            texts = list(self._faults.values())
        return "ok" if not texts else "; ".join(texts)

    @property
    def counters(self) -> dict[str, int]:
        with self._lock:
            out = dict(self._counters)
            sources = {"copy": self._sources.copies, "twin": self._sources.twin_messages}
        return {**out, **{k: v for k, v in sources.items() if v}}

    @property
    def last_sent(self) -> Sticks:
        """The last MANUAL_CONTROL sticks sent."""
        with self._lock:
            return self._sent

    @property
    def stick_map(self) -> StickMap:
        return self._stick_map

    @property
    def reachable(self) -> tuple[np.ndarray, np.ndarray]:
        """Force-demand bounds the sticks can give at the vehicle's pilot gain, within the model's bounds."""
        lower, upper = self._stick_map.reachable()
        return np.maximum(lower, self.model.input_lower), np.minimum(upper, self.model.input_upper)

    @property
    def local_address(self) -> Address | None:
        return self.link.local_address

    def status(self) -> dict[str, Any]:
        """Everything the vehicle process may publish: state, faults, vehicle mode, field sources and ages."""
        now = time.monotonic()
        with self._lock:
            state = "closed" if self._closed else ("starting" if not self._active else
                                                   ("fault" if self._faults else "active"))
            return {
                "state": state, "faults": list(self._faults.values()), "vehicle": self._vehicle,
                "drive": self.drive, "armed": self._armed,
                "mode": ardusub.MODE_NAMES.get(self._mode_now, self._mode_now),
                "pilot_gain": self._stick_map.gain, "sticks": tuple(self._sent),
                "fields": self.telemetry.describe(now), "counters": self.counters, "frame": self._frame_status(),
                "link_errors": self.link.errors, "messages": list(self._texts),
            }

    def _frame_status(self) -> dict[str, Any]:
        frame = self.telemetry.frame
        ekf = frame.ekf_origin
        return {"origin_e7": None if frame.origin is None else [round(v) for v in frame.origin],
                "given": frame.given, "ekf_origin": None if ekf is None else [ekf.lat_e7, ekf.lon_e7, ekf.alt_mm],
                "origin_changes": [change.text for change in frame.changes]}

    # --- start-up ----------------------------------------------------------------------------------------------
    def _start(self) -> None:
        t = self.timeouts
        log.info("bridge: %s as system %d", self.connection, self.source_system)
        self._wait(lambda: self._vehicle is not None, t["connect_timeout"], "an ArduSub heartbeat",
                   self._heartbeat_hint)
        log.info("bridge: vehicle system %d component %d", *self._vehicle)
        if self.drive:
            self._read_parameters()
        self._request_telemetry()
        with self._lock:
            self._origin_wanted = True
        self._request_origin(time.monotonic())
        basic = ("attitude", "rates", "depth")
        self._wait(lambda: not self._not_fresh(basic), t["connect_timeout"],
                   "attitude and depth telemetry", lambda: self._missing(basic))
        if "position" in self.required:
            self._wait(lambda: not self._not_fresh(("position", "velocity")),
                       t["position_timeout"], "a position estimate", lambda: self._missing(("position", "velocity"))
                       + self._origin_hint()
                       + "; ArduSub sends LOCAL_POSITION_NED only once its EKF has a position (about 40 s after "
                         "boot in simulation), and a BlueROV2 without a DVL or GPS never has one")
            self._check_distance()
        if self.drive:
            self._set_mode()
            if self.arm:
                self._arm()
        with self._lock:
            self._last_apply = time.monotonic()  # the controller has command_timeout for its first command
            self._active = True
        if not self.drive:
            log.info("bridge: ready, observing only: the vehicle is %s in %s (its pilot's)",
                     "armed" if self._armed else "disarmed", ardusub.MODE_NAMES.get(self._mode_now, self._mode_now))
            return
        log.info("bridge: ready: %s, %s, pilot gain %.2f", self.mode, "armed" if self._armed else "disarmed",
                 self._stick_map.gain)

    def _wait(self, done: Callable[[], bool], timeout: float, what: str, detail: Callable[[], str]) -> None:
        start = time.monotonic()
        next_note = start + 5.0
        if not done():
            log.info("bridge: waiting for %s (up to %.0f s)", what, timeout)
        while not done():
            now = time.monotonic()
            if now - start > timeout:
                raise BridgeError(f"MAVLink bridge on {self.connection!r}: {what} did not come within "
                                  f"{timeout:.0f} s: {detail()}")
            if now >= next_note:
                log.info("bridge: waiting for %s (%.0f of %.0f s): %s", what, now - start, timeout, detail())
                next_note += 5.0
            time.sleep(0.02)

    def _heartbeat_hint(self) -> str:
        heard = ", ".join(f"system {s} ({kind})" for s, kind in sorted(self._heard.items())) or "nothing"
        return (f"heard {heard}; is the vehicle's MAVLink endpoint sending to this address (BlueOS: a UDP client "
                f"endpoint to this computer; see docs/bridge.md)?")

    def _not_fresh(self, names: tuple[str, ...]) -> list[str]:
        with self._lock:
            return self.telemetry.not_fresh(names, time.monotonic())

    def _missing(self, names: tuple[str, ...]) -> str:
        missing = self._not_fresh(names)
        return "missing " + ", ".join(missing) if missing else "all there"

    def _check_distance(self) -> None:
        """Refuse a vehicle placed farther than MAX_FRAME_DISTANCE from the fleet's origin: the wrong [frame] origin
        (another site's), whose flat earth would not hold either; before any mode or arming."""
        with self._lock:
            reading = self.telemetry.reading("position", time.monotonic())
            frame = self.telemetry.frame
        distance = float(np.hypot(*reading.value))
        if distance > MAX_FRAME_DISTANCE:
            where = (f"the fleet's origin [{frame.origin[0] * 1e-7:.7f}, {frame.origin[1] * 1e-7:.7f}]"
                     if frame.origin is not None else "its own origin")
            raise BridgeError(f"MAVLink bridge on {self.connection!r}: the vehicle is {distance / 1000.0:.1f} km from "
                              f"{where} ({reading.source}); the fleet's frame holds {MAX_FRAME_DISTANCE / 1000:g} km "
                              f"around it: check the scenario's [frame] origin")

    def _origin_hint(self) -> str:
        with self._lock:
            frame = self.telemetry.frame
            if frame.given and frame.ekf_origin is None:
                return ("; the vehicle's EKF origin (GPS_GLOBAL_ORIGIN) has not come, so its local position cannot "
                        "be put in the fleet's frame")
        return ""

    def _command_long(self, command: int, *params: float, timeout: float = 1.0, attempts: int = 3) -> int | None:
        """Send COMMAND_LONG until acknowledged; the MAV_RESULT, or None when no ACK came."""
        target = self._vehicle
        args = (list(params) + [0.0] * 7)[:7]
        for attempt in range(attempts):
            with self._lock:
                self._acks.pop(command, None)
            self.link.send(self.link.mav.command_long_encode(target[0], target[1], command, attempt, *args))
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                with self._lock:
                    if command in self._acks:
                        return self._acks[command]
                time.sleep(0.01)
        return None

    def _read_parameters(self) -> None:
        target = self._vehicle
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not all(p in self._params for p in PARAMETERS):
            for name in PARAMETERS:
                if name not in self._params:
                    self.link.send(self.link.mav.param_request_read_encode(target[0], target[1],
                                                                           name.encode(), -1))
            time.sleep(0.5)
        params = dict(self._params)
        missing = [p for p in PARAMETERS if p not in params and p != "FRAME_CONFIG"]  # that one is refused below
        if missing:
            log.warning("bridge: the vehicle did not report %s; assuming ArduSub's defaults", ", ".join(missing))
        gcs = params.get("SYSID_MYGCS")
        if gcs is not None and not (1 <= gcs <= 255 and gcs == int(gcs)):
            raise BridgeError(f"the vehicle reports SYSID_MYGCS {gcs!r}, not a system id (1 to 255)")
        if gcs is not None and int(gcs) != self.source_system:
            raise BridgeError(f"the vehicle accepts MANUAL_CONTROL only from system id {int(gcs)} (SYSID_MYGCS); "
                              f"this bridge is system {self.source_system}: set source_system={int(gcs)} or change "
                              f"SYSID_MYGCS")
        frame = params.get("FRAME_CONFIG")
        if frame is None:  # the force-to-stick mapping is the Heavy's: another frame would mix the forces wrongly
            raise BridgeError(f"the vehicle did not report FRAME_CONFIG within 3 s; the force-to-stick mapping is "
                              f"for the BlueROV2 Heavy (FRAME_CONFIG {ardusub.FRAME_VECTORED_6DOF}), and ArduSub's "
                              f"default frame is another")
        if int(frame) != ardusub.FRAME_VECTORED_6DOF:
            raise BridgeError(f"the vehicle's FRAME_CONFIG is {int(frame)}; the force-to-stick mapping is for the "
                              f"BlueROV2 Heavy (Vectored_6DOF, FRAME_CONFIG {ardusub.FRAME_VECTORED_6DOF})")
        throttle = params.get("JS_THR_GAIN")
        if throttle is not None and not throttle > 0:
            log.warning("bridge: the vehicle reports JS_THR_GAIN %r; ignoring it", throttle)
            throttle = None
        default = params.get("JS_GAIN_DEFAULT")
        gain = None if default is None else ardusub.boot_gain(  # what ArduSub made of it at boot
            default, params.get("JS_GAIN_MIN", ardusub.GAIN_MIN), params.get("JS_GAIN_MAX", ardusub.GAIN_MAX),
            params.get("JS_GAIN_STEPS", ardusub.GAIN_STEPS))
        self._set_gains(gain, throttle, "parameters")

    def _set_gains(self, gain: float | None, throttle_gain: float | None, source: str) -> None:
        asked_gain, asked_throttle = self._requested_gains
        old = self._stick_map
        gain = self._live_gain or gain
        if gain is None:
            gain = asked_gain or DEFAULT_PILOT_GAIN
            log.warning("bridge: pilot gain unknown; assuming %.2f", gain)
        elif asked_gain is not None and abs(asked_gain - gain) > 1e-6:
            log.warning("bridge: pilot_gain=%.2f asked, the vehicle uses %.2f (%s): using the vehicle's",
                        asked_gain, gain, source)
        throttle_gain = throttle_gain or asked_throttle or old.throttle_gain
        self._stick_map = old.with_gains(min(max(float(gain), 0.01), 1.0), float(throttle_gain))
        if (self._stick_map.gain, self._stick_map.throttle_gain) == self._gains_noted:
            return
        self._gains_noted = (self._stick_map.gain, self._stick_map.throttle_gain)
        lower, upper = self._stick_map.reachable()
        share = float(np.min(np.minimum(upper / self.model.input_upper, lower / self.model.input_lower)))
        if share < 1.0 - 1e-9:
            log.warning("bridge: at pilot gain %.2f full stick gives %.0f %% of the force the model allows; demands "
                        "beyond are cut (JS_GAIN_DEFAULT 1.0 and a reboot give all of it)",
                        self._stick_map.gain, 100 * share)

    def _renew_telemetry(self, now: float) -> None:
        """Ask again for the telemetry streams, without waiting for answers, while the vehicle's heartbeat is
        fresh but its telemetry is not: a vehicle that rebooted, or came back on a new TCP connection, streams
        nothing until asked (background thread; at most every TELEMETRY_RENEW_S)."""
        with self._lock:
            if not self._active or now < self._next_renew:
                return
            heartbeat_fresh = now - self._vehicle_heartbeat <= self.timeouts["heartbeat_timeout"]
            if not heartbeat_fresh or not self.telemetry.not_fresh(self.required, now):
                return
            self._next_renew = now + TELEMETRY_RENEW_S
            self._counters["telemetry_renewed"] += 1
            target = self._vehicle
        interval_us = 1e6 / self.rates["telemetry_rate"]
        for name in TELEMETRY_MESSAGES:
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            self.link.send(self.link.mav.command_long_encode(target[0], target[1],
                                                             mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                                             interval_us, 0, 0, 0, 0, 0))
        if self._streams_requested:  # start-up fell back to it: SET_MESSAGE_INTERVAL was not accepted
            self.link.send(self.link.mav.request_data_stream_encode(target[0], target[1],
                                                                    mavlink.MAV_DATA_STREAM_ALL,
                                                                    round(self.rates["telemetry_rate"]), 1))

    def _request_origin(self, now: float) -> None:
        """Ask for GPS_GLOBAL_ORIGIN (MAV_CMD_REQUEST_MESSAGE), without waiting for the answer, while the EKF origin
        is unknown (at start, after a reboot); at most every TELEMETRY_RENEW_S."""
        with self._lock:
            if (not self._origin_wanted or self._vehicle is None or now < self._next_origin_request
                    or self.telemetry.frame.ekf_origin is not None):
                return
            self._next_origin_request = now + TELEMETRY_RENEW_S
            self._counters["origin_requested"] += 1
            target = self._vehicle
        self.link.send(self.link.mav.command_long_encode(target[0], target[1], mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                         mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))

    def _request_telemetry(self) -> None:
        interval_us = 1e6 / self.rates["telemetry_rate"]
        accepted = []
        for name in TELEMETRY_MESSAGES:
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            result = self._command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, attempts=2)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                accepted.append(name)
            else:
                log.info("bridge: SET_MESSAGE_INTERVAL %s: %s", name, _result_name(result))
        if not accepted:
            self._streams_requested = True
            log.warning("bridge: no SET_MESSAGE_INTERVAL accepted; asking with REQUEST_DATA_STREAM")
            target = self._vehicle
            self.link.send(self.link.mav.request_data_stream_encode(target[0], target[1],
                                                                    mavlink.MAV_DATA_STREAM_ALL,
                                                                    round(self.rates["telemetry_rate"]), 1))
        else:
            log.info("bridge: telemetry at %.0f Hz: %s", self.rates["telemetry_rate"], ", ".join(accepted))

    def _set_mode(self) -> None:
        number = ardusub.MODES[self.mode]
        end = time.monotonic() + 5.0
        while self._mode_now != number:
            if time.monotonic() > end:
                raise BridgeError(f"the vehicle did not enter {self.mode} (it reports "
                                  f"{ardusub.MODE_NAMES.get(self._mode_now, self._mode_now)}); {self._last_texts()}")
            result = self._command_long(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                        number)
            if result not in (None, mavlink.MAV_RESULT_ACCEPTED):
                raise BridgeError(f"the vehicle refused mode {self.mode}: {_result_name(result)}; "
                                  f"{self._last_texts()}")
            self._wait_heartbeat_change(lambda: self._mode_now == number, 1.5)
        log.info("bridge: mode %s", self.mode)

    def _arm(self) -> None:
        if self._armed:
            log.info("bridge: the vehicle is already armed")
            return
        result = self._command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise BridgeError(f"the vehicle refused to arm: {_result_name(result)}; {self._last_texts()}")
        if not self._wait_heartbeat_change(lambda: bool(self._armed), 3.0):
            raise BridgeError(f"the vehicle acknowledged arming but does not report armed; {self._last_texts()}")
        self._we_armed = True
        log.info("bridge: armed")

    def _wait_heartbeat_change(self, done: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if done():
                return True
            time.sleep(0.02)
        return done()

    def _last_texts(self) -> str:
        with self._lock:
            texts = list(self._texts)[-3:]
        return "vehicle says: " + " | ".join(texts) if texts else "no STATUSTEXT from the vehicle"

    # --- background thread -------------------------------------------------------------------------------------
    def _io_loop(self) -> None:
        next_heartbeat = next_command = 0.0
        while not self._stop.is_set():
            try:
                now = time.monotonic()
                if now >= next_heartbeat:
                    self._announce()
                    next_heartbeat = now + 1.0 / self.rates["heartbeat_rate"]
                wait = 0.01  # s: at most this long between looks at the watchdog and the sends
                if self.drive and self._vehicle is not None:
                    wait = min(wait, max(0.0, next_command - now))
                for msg, address in self.link.receive(wait):
                    self._handle(msg, address, time.monotonic())
                now = time.monotonic()
                self._watchdog(now)
                self._renew_telemetry(now)
                self._request_origin(now)
                if self.drive and self._vehicle is not None and now >= next_command:
                    self._send_command()
                    next_command = now + 1.0 / self.rates["command_rate"]
            except Exception:  # the link must outlive any single bad message or bug in a handler
                self._count("internal_errors")
                log.exception("bridge: error in the MAVLink thread (counted, carrying on)")
                time.sleep(0.01)

    def _announce(self) -> None:
        """Our HEARTBEAT; observing only, none (the vehicle's GCS failsafe is the pilot's station's business), and
        until the vehicle is heard a parameter read to any system, which opens the route to a vehicle that listens
        (a UDP server endpoint answers whoever has sent to it)."""
        if self.drive:
            self.link.send(self.link.mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))
        elif self._vehicle is None:
            self.link.send(self.link.mav.param_request_read_encode(self.target_system or 0, 0, b"SYSID_THISMAV", -1))

    def _count(self, what: str) -> None:
        with self._lock:
            self._counters[what] += 1

    def _handle(self, msg: Any, address: Address | None, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._count("bad_data")
            return
        if kind.startswith("UNKNOWN"):
            self._count("unknown")
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._vehicle is None and kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_SUBMARINE and self.target_system in (None, source[0]):
                with self._lock:
                    self._vehicle = source
            else:
                self._heard[source[0]] = f"type {msg.type}"
        if source != self._vehicle:
            self._count("foreign")
            return
        with self._lock:  # the vehicle's own, a copy on a second route, or a second vehicle's (bridge/sources.py)
            key = (msg.get_seq(), msg.get_msgId(), msg.get_crc())  # a copy's are the original's, to the payload
            origin = self._sources.classify(address, key, now, kind == "HEARTBEAT", now - self._vehicle_heartbeat,
                                            self.timeouts["heartbeat_timeout"])
            vehicle_address = self._sources.address
        if origin != OWN:
            return
        self.link.pin(vehicle_address)  # answer the vehicle's address only (listening UDP links)
        handler = self._HANDLERS.get(kind)
        if handler is not None:
            handler(self, msg, now)
            return
        try:
            with self._lock:
                used = self.telemetry.ingest(msg, now)
        except InvalidMessage as exc:
            self._count("invalid")
            log.debug("bridge: %s", exc)
            return
        if not used:
            self._count("unhandled")

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        with self._lock:
            self._armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self._mode_now = int(msg.custom_mode)
            self._vehicle_heartbeat = now

    def _on_command_ack(self, msg: Any, now: float) -> None:
        with self._lock:
            self._acks[int(msg.command)] = int(msg.result)

    def _on_param_value(self, msg: Any, now: float) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        value = float(msg.param_value)
        if not np.isfinite(value):  # a parameter read that went wrong: as if it had not come, and counted
            self._count("invalid")
            return
        with self._lock:
            self._params[name] = value

    def _on_named_value_float(self, msg: Any, now: float) -> None:
        if not self.drive:  # the gain maps our sticks, and observing we send none
            return
        name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
        if name.rstrip("\x00") == "PilotGain" and np.isfinite(msg.value) and 0.0 < msg.value <= 1.0:
            if self._live_gain is None or abs(self._live_gain - msg.value) > 1e-4:
                log.info("bridge: the vehicle's pilot gain is %.2f", msg.value)
                self._live_gain = float(msg.value)
                self._set_gains(self._live_gain, None, "PilotGain")

    def _on_statustext(self, msg: Any, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        text = text.rstrip("\x00")
        with self._lock:
            self._texts.append(text)
        log.info("bridge: vehicle: %s", text)

    _HANDLERS = {"HEARTBEAT": _on_heartbeat, "COMMAND_ACK": _on_command_ack, "PARAM_VALUE": _on_param_value,
                 "NAMED_VALUE_FLOAT": _on_named_value_float, "STATUSTEXT": _on_statustext}

    def _watchdog(self, now: float) -> None:
        with self._lock:
            if not self._active:
                return
            faults: dict[str, str] = {}
            missing = self.telemetry.not_fresh(self.required, now)
            if missing:
                faults["telemetry"] = "telemetry stale: " + ", ".join(missing)
            silent = now - self._vehicle_heartbeat
            if silent > self.timeouts["heartbeat_timeout"]:
                faults["heartbeat"] = f"no vehicle heartbeat for {silent:.1f} s"
            idle = now - (self._last_apply or now)
            if self.drive and idle > self.timeouts["command_timeout"]:
                faults["command"] = f"no command from the controller for {idle:.1f} s"
            twin = self._sources.twin_now(now, self.timeouts["heartbeat_timeout"])
            if twin is not None:
                faults["twin"] = (f"another system with the vehicle's ids {self._vehicle} at {twin[0]}: give every "
                                  f"vehicle its own SYSID_THISMAV")
            if self.drive and self.arm and self._armed is False:  # observing, arming and mode are the pilot's
                faults["disarmed"] = "the vehicle is disarmed"
            if self.drive and self._mode_now != ardusub.MODES[self.mode]:
                faults["mode"] = (f"the vehicle is in {ardusub.MODE_NAMES.get(self._mode_now, self._mode_now)}, "
                                  f"not {self.mode}")
            origin = self._origin_fault(now)
            if origin is not None:
                faults["ekf_origin"] = origin
            changes = self.telemetry.origin_changes[self._changes_logged:]
            self._changes_logged += len(changes)
            raised = set(faults) - set(self._faults)
            cleared = set(self._faults) - set(faults)
            self._faults = faults
            for name in raised:
                self._raised_at[name] = now
            for name in cleared:
                self._raised_at.pop(name, None)
        for change in changes:
            log.warning("bridge: %s", change.text)
        for name in sorted(raised):
            log.warning("bridge: fault: %s%s", faults[name], "; sending neutral" if self.drive else "")
        for name in sorted(cleared):
            log.info("bridge: cleared: %s", name)

    def _origin_fault(self, now: float) -> str | None:
        """The ``ekf_origin`` fault's text: while a reboot left the EKF origin unknown, and for ``_origin_hold``
        seconds after any change (so that the tick after it says so); None otherwise."""
        frame = self.telemetry.frame
        if frame.lost:
            return ("the vehicle rebooted: its EKF origin is unknown until it sends GPS_GLOBAL_ORIGIN, and its local "
                    "positions are not used")
        if frame.changes and now - frame.changes[-1].time <= self._origin_hold:
            return frame.changes[-1].text
        return None

    def _send_command(self) -> None:
        with self._lock:
            if self._vehicle is None or self._closed or not self.drive:
                return
            if self._active and not self._faults and self._sticks != NEUTRAL:
                sticks = self._pulser.sticks(self._sticks, self._stick_map.gain, self._stick_map.throttle_gain,
                                             time.monotonic())
            else:
                sticks = NEUTRAL
                self._pulser.reset()
            if not sticks.within_limits():  # sticks_from_force never produces these; a last guard
                self._counters["out_of_limits"] += 1
                sticks = NEUTRAL
            self._sent = sticks
            target = self._vehicle[0]
        self.link.send(self.link.mav.manual_control_encode(target, sticks.x, sticks.y, sticks.z, sticks.r, 0))

    def _wait_period(self, period: float, margin: float = 0.0) -> None:
        """Until the end of the period, or ``margin`` before it.

        Without a margin the bridge paces a lockstep fleet: deadlines advance by ``period`` (no drift). With one,
        a real-time clock paces the fleet and each period runs from this call (the tick's arrival): a deadline
        phase of the bridge's own would lock onto the clock's and leave no margin at all."""
        now = time.monotonic()
        if margin > 0 or self._deadline is None or now - self._deadline > period:
            self._deadline = now + period
        else:
            self._deadline += period
        time.sleep(max(0.0, self._deadline - margin - time.monotonic()))

    # --- shutdown ----------------------------------------------------------------------------------------------
    def _shutdown(self) -> None:
        """Neutral, then disarm (if we armed it); whatever goes wrong on the way, the MAVLink thread stops and the
        link closes."""
        with self._lock:
            self._active = False
            self._sticks = NEUTRAL
        try:
            if self._vehicle is not None and self.drive:
                for _ in range(3):
                    self._send_command()
                    time.sleep(0.05)
                if self.disarm_on_close and self._we_armed and self._armed:
                    result = self._command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, attempts=2)
                    if self._wait_heartbeat_change(lambda: self._armed is False, 2.0):
                        log.info("bridge: disarmed")
                    else:
                        log.warning("bridge: disarm not confirmed (%s)", _result_name(result))
        finally:
            with self._lock:
                self._closed = True
            self._stop.set()
            if self._thread.is_alive() and threading.current_thread() is not self._thread:
                self._thread.join(timeout=2.0 + CONNECT_TIMEOUT_S)  # it may be in one reconnection attempt
            self.link.close()


def _result_name(result: int | None) -> str:
    if result is None:
        return "no COMMAND_ACK"
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"
