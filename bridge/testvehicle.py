"""A MAVLink test vehicle: a BlueROV2 Heavy under the project's model that speaks ArduSub's messages by its rules.

    python -m bridge.testvehicle --link udpout:127.0.0.1:14550 [--position-delay 40] [--events FILE]
                                 [--pilot TRACK.json [--pilot-mode ALT_HOLD]]

``--link`` is any pymavlink connection string. ``udpout:HOST:PORT`` sends to a ground station listening there (as
BlueOS's default endpoint sends to a topside computer; the bridge then uses ``udpin:HOST:PORT``); ``udpin:HOST:PORT``
listens and answers whoever sends to it (the bridge then uses ``udpout:HOST:PORT``).

ArduSub's rules it keeps (ArduSub's documentation and Parameters.cpp, docs/references.md):

* MANUAL_CONTROL is obeyed only from system id SYSID_MYGCS (``--gcs-sysid``, 255) with target = its own id
  (``--sysid``, 1); any other is ignored (and logged as an event). z is neutral at 500.
* Without a GCS heartbeat (HEARTBEAT or MANUAL_CONTROL from SYSID_MYGCS) for ``--gcs-timeout`` s while armed, the
  GCS failsafe acts (FS_GCS_ENABLE 2: disarm). Without MANUAL_CONTROL for FS_PILOT_TIMEOUT (3 s), the pilot-input
  failsafe sets neutral and disarms (FS_PILOT_INPUT 2).
* LOCAL_POSITION_NED and a GLOBAL_POSITION_INT fix only after ``--position-delay`` s (the EKF's position
  estimate, which EKF_STATUS_REPORT's flags then say); before that GLOBAL_POSITION_INT has lat = lon = 0 and only
  the depth. GUIDED is refused (UNSUPPORTED) until then.
* Only HEARTBEAT (1 Hz) and NAMED_VALUE_FLOAT "PilotGain" are sent unasked; other telemetry after
  MAV_CMD_SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM (``--no-message-interval``: the latter only).
* Arming, disarming (MAV_CMD_COMPONENT_ARM_DISARM) and modes MANUAL, STABILIZE, ALT_HOLD (holds depth while the
  throttle is neutral), GUIDED (neutral thrust: no guidance here) by MAV_CMD_DO_SET_MODE or SET_MODE. Parameters
  SYSID_MYGCS, SYSID_THISMAV, FRAME_CONFIG, JS_GAIN_DEFAULT, JS_GAIN_MIN, JS_GAIN_MAX, JS_GAIN_STEPS, JS_THR_GAIN,
  FS_GCS_ENABLE, FS_PILOT_INPUT, FS_PILOT_TIMEOUT answer PARAM_REQUEST_READ; its pilot gain is ArduSub's at boot
  (``ardusub.boot_gain``).

Sticks become a force demand through ArduSub's MANUAL chain (``bridge.ardusub``) and its ESCs, which give no thrust
within ``--esc-dead-band-us`` (25, a Basic ESC's and ArduSub's simulator's) of 1500; that demand drives the BlueROV2
model (``vehicles.models.dynamics.advance``, model id 1) in real time.

A pilot (``--pilot TRACK.json``, ``bridge.pilot``): a scripted pilot flies the vehicle by itself, as a pilot with
a joystick on the vehicle's own ground station would. At the track's first segment it arms the vehicle and selects
``--pilot-mode`` (ALT_HOLD by default; STABILIZE or MANUAL), then gives sticks every step for the segment's heading,
speed and depth; its ground station's sticks count as the GCS heartbeat and pilot input of the failsafes. A
MANUAL_CONTROL that arrives meanwhile is obeyed by the rules above until the pilot's next step replaces it (two
stick sources fight, as on a real vehicle); the events record it either way.

Its EKF origin (``--origin LAT LON``, the zero of LOCAL_POSITION_NED) is set, and sent as GPS_GLOBAL_ORIGIN, with
its first position; GPS_GLOBAL_ORIGIN again on MAV_CMD_REQUEST_MESSAGE. ``--home LAT LON`` is where ``--start``'s
north and east are from (the origin by default): a vehicle that starts away from its own origin and the fleet's.

Test hooks: SIGUSR1 toggles all outgoing traffic off and on (a telemetry cut while the vehicle keeps listening);
SIGUSR2 sets a new EKF origin where the vehicle is (``--usr2 origin``, the default) or reboots it (``--usr2
reboot``: disarmed, boot time from 0, no streams until asked again, no position for ``--position-delay`` s, then a
new origin where it is);
``--events FILE`` writes one JSON object per line: its start (``start``: ``monotonic``, the time.monotonic() its
``t`` counts from), every MANUAL_CONTROL (accepted or not), every COMMAND_LONG and SET_MODE addressed to it
(``command``, ``set_mode``), every HEARTBEAT heard (``heartbeat``), arming, modes, failsafes, the pilot's actions
(``pilot``), its EKF origins (``ekf_origin``), reboots, and the true state at 10 Hz (``state``: ``geo_e7``, its
latitude and longitude in 1e-7 degrees, beside ``eta`` in its physics plane around its boot origin).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Sequence, TextIO

if __name__ == "__main__":  # a process of its own: set up before numpy and numba load (vehicles.process)
    from vehicles.process import prepare

    prepare()

import numpy as np  # noqa: E402

from bridge import ardusub, convert  # noqa: E402
from bridge.deadband import DeadBandPulser  # noqa: E402
from bridge.pilot import Pilot, PilotTrack, read_track  # noqa: E402
from bridge.ardusub import NEUTRAL, Sticks  # noqa: E402
from bridge.link import Address, Link, mavlink  # noqa: E402
from vehicles.frames import wrap_angle  # noqa: E402
from vehicles.models import get_model, make_env  # noqa: E402
from vehicles.models.dynamics import advance  # noqa: E402
from vehicles.plant import PlantTable, named_numbers, plant_from_pairs, plant_model  # noqa: E402
from vehicles.schema import EscDeadBandUs, decode  # noqa: E402

log = logging.getLogger("bridge.testvehicle")

STREAMED = {mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
            mavlink.MAVLINK_MSG_ID_VFR_HUD,
            mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE2,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW}
ACCEPTED_MODES = {"MANUAL", "STABILIZE", "ALT_HOLD", "GUIDED"}
PILOT_MODES = ("ALT_HOLD", "STABILIZE", "MANUAL")
THROTTLE_DEADZONE = 50  # z units around 500 treated as neutral in ALT_HOLD


@dataclass
class VehicleConfig:
    link: str
    sysid: int = 1
    gcs_sysid: int = 255  # SYSID_MYGCS
    position_delay: float = 40.0  # s after start until the EKF has a position
    gcs_timeout: float = 5.0  # s without a GCS heartbeat before the GCS failsafe
    fs_gcs: int = 2  # FS_GCS_ENABLE: 0 off, 1 warn, 2 disarm
    pilot_timeout: float = 3.0  # FS_PILOT_TIMEOUT
    fs_pilot: int = 2  # FS_PILOT_INPUT: 0 off, 1 warn, 2 disarm
    gain: float = 0.5  # JS_GAIN_DEFAULT
    throttle_gain: float = 1.0  # JS_THR_GAIN
    frame: int = ardusub.FRAME_VECTORED_6DOF
    step: float = 0.02  # s, physics step and loop period
    start: tuple[float, float, float, float] = (0.0, 0.0, 2.0, 0.0)  # north, east, depth (m), yaw (rad)
    current: tuple[float, float, float] = (0.0, 0.0, 0.0)  # NED, m/s
    origin: tuple[float, float] = (56.0, 10.0)  # degrees: its EKF origin at boot, LOCAL_POSITION_NED's zero
    home: tuple[float, float] | None = None  # degrees: where ``start``'s north, east are from (None: the origin)
    usr2: str = "origin"  # SIGUSR2: "origin" (a new EKF origin where it is) or "reboot" (the autopilot reboots)
    surface_pressure: float = 1013.25  # hPa
    message_interval: bool = True  # False: refuse SET_MESSAGE_INTERVAL (older firmware), REQUEST_DATA_STREAM only
    events: str | None = None
    pilot: PilotTrack | None = None  # a scripted pilot flies the vehicle (bridge.pilot)
    pilot_mode: str = "ALT_HOLD"  # the mode it selects
    extra_params: dict[str, float] = field(default_factory=dict)
    plant: PlantTable | None = None  # how the vehicle differs from the project's BlueROV2 model (vehicles/plant.py)
    # the plant's own BlueROV2Params before those factors (a vehicle further off the model than factors make it,
    # e.g. ArduSub's simulator: light, no added mass, little drag); empty: the model's
    plant_params: dict[str, float] = field(default_factory=dict)
    esc_dead_band_us: float = float(ardusub.ESC_DEAD_BAND_US)  # PWM microseconds around 1500 without thrust


class TestVehicle:
    """The vehicle: its state, its rules, its link. ``run()`` until SIGTERM or SIGINT."""

    def __init__(self, config: VehicleConfig) -> None:
        self.config = config
        self.model = plant_model(get_model("bluerov2", **config.plant_params), config.plant)  # its physics
        p = self.model.description
        self.tcm, self.f_max, self.f_min = p.thruster_matrix(), p.thrust_forward, -p.thrust_reverse
        self.dead_band = ardusub.dead_band_command(config.esc_dead_band_us)  # as a motor command
        self.water_density = p.rho
        # its physics run in the flat-earth plane around its boot origin; its EKF origin may move away from it later
        self.plane_e7 = (config.origin[0] * 1e7, config.origin[1] * 1e7)
        home = self.plane_e7 if config.home is None else (config.home[0] * 1e7, config.home[1] * 1e7)
        home_north, home_east = convert.ned_from_geodetic(*home, *self.plane_e7)
        north, east, depth, yaw = config.start
        self.x = self.model.initial_state(eta=[home_north + north, home_east + east, depth, 0.0, 0.0, yaw])
        self.env = make_env(config.current)
        self.link = Link.open(config.link, config.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.ekf_origin: tuple[int, int] | None = None  # GPS_GLOBAL_ORIGIN (1e-7 degrees), set with the position
        self.boot_origin: tuple[int, int] | None = (round(self.plane_e7[0]), round(self.plane_e7[1]))
        self.params = {"SYSID_MYGCS": config.gcs_sysid, "SYSID_THISMAV": config.sysid, "FRAME_CONFIG": config.frame,
                       "JS_GAIN_DEFAULT": config.gain, "JS_GAIN_MIN": ardusub.GAIN_MIN,
                       "JS_GAIN_MAX": ardusub.GAIN_MAX, "JS_GAIN_STEPS": ardusub.GAIN_STEPS,
                       "JS_THR_GAIN": config.throttle_gain,
                       "FS_GCS_ENABLE": config.fs_gcs, "FS_PILOT_INPUT": config.fs_pilot,
                       "FS_PILOT_TIMEOUT": config.pilot_timeout, **config.extra_params}
        self.pilot_gain = ardusub.boot_gain(self.params["JS_GAIN_DEFAULT"], self.params["JS_GAIN_MIN"],
                                            self.params["JS_GAIN_MAX"], self.params["JS_GAIN_STEPS"])
        self.t0 = time.monotonic()
        self.boot_t0 = self.t0  # its boot: time_boot_ms counts from here
        self.position_at = config.position_delay  # s from its start until the EKF has a position
        self._usr2_requests = 0  # SIGUSR2s not yet applied by the loop
        self.armed = False
        self.mode = ardusub.MODES["MANUAL"]
        self.sticks = NEUTRAL
        self.last_gcs = -math.inf  # time of the last GCS heartbeat (or MANUAL_CONTROL from the GCS)
        self.last_input = -math.inf  # time of the last accepted MANUAL_CONTROL
        self.intervals: dict[int, float] = {}
        self.next_send: dict[int, float] = {}
        self.muted = False
        self._mute_requests = 0  # SIGUSR1s not yet applied by the loop
        self.hold_depth: float | None = None
        self.position_ready = False
        self.running = True
        self.pilot: Pilot | None = None
        if config.pilot is not None:
            if config.pilot_mode not in PILOT_MODES:
                raise ValueError(f"pilot_mode: expected one of {', '.join(PILOT_MODES)}, got {config.pilot_mode!r}")
            stick_map = convert.StickMap.for_vehicle(self.tcm, self.f_max, self.f_min, self.pilot_gain,
                                                     self.params["JS_THR_GAIN"])
            self.pilot = Pilot(config.pilot, p, stick_map, holds_depth=config.pilot_mode == "ALT_HOLD",
                               nudges=DeadBandPulser(config.esc_dead_band_us, 1.0 / config.step, self.tcm,
                                                     self.f_max, self.f_min))
        self.piloting = False  # the pilot has taken the vehicle
        self._events: TextIO | None = open(config.events, "a", buffering=1) if config.events else None
        self._next_state_event = 0.0
        self.event("start", monotonic=self.t0)  # its clock's zero: CLOCK_MONOTONIC, the same in every process

    # --- time and events ---------------------------------------------------------------------------------------
    def now(self) -> float:
        return time.monotonic() - self.t0

    def event(self, kind: str, **data: Any) -> None:
        if self._events is not None:
            self._events.write(json.dumps({"t": round(self.now(), 4), "event": kind, **data}) + "\n")

    def text(self, message: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        log.info("testvehicle: %s", message)
        self.send(self.link.mav.statustext_encode(severity, message[:50].encode()))

    def send(self, message: Any) -> None:
        if not self.muted:
            self.link.send(message)

    # --- the loop ----------------------------------------------------------------------------------------------
    def run(self) -> None:
        step = self.config.step
        next_step = time.monotonic()
        next_heartbeat = 0.0
        log.info("testvehicle: system %d on %s; position estimate after %.0f s", self.config.sysid,
                 self.config.link, self.config.position_delay)
        while self.running:
            while self._mute_requests:
                self._mute_requests -= 1
                self.toggle_mute()
            while self._usr2_requests:
                self._usr2_requests -= 1
                if self.config.usr2 == "reboot":
                    self.reboot()
                else:
                    self.move_origin()
            timeout = max(0.0, next_step - time.monotonic())
            for msg, address in self.link.receive(timeout):
                self.handle(msg, address)
            if time.monotonic() < next_step:
                continue
            next_step += step
            if time.monotonic() - next_step > 1.0:  # stopped (SIGSTOP) or starved: do not replay the gap
                next_step = time.monotonic() + step
            t = self.now()
            self.fly(t)
            self.failsafes(t)
            self.physics(step)
            if t >= next_heartbeat:
                self.heartbeat()
                next_heartbeat = t + 1.0
            self.telemetry(t)
        self.link.close()

    def fly(self, t: float) -> None:
        """The scripted pilot, if any: from its track's start it arms, selects its mode and gives the sticks, which
        its ground station sends (its heartbeat and pilot input, for the failsafes)."""
        if self.pilot is None or t < self.pilot.track.start:
            return
        if not self.piloting:
            self.piloting = True
            self.armed = True
            self.mode = ardusub.MODES[self.config.pilot_mode]
            self.hold_depth = None
            self.text(f"Pilot: arming, {self.config.pilot_mode}")
            self.event("pilot", action="arm", mode=self.config.pilot_mode)
        self.pilot.holds_depth = self.mode == ardusub.MODES["ALT_HOLD"]
        self.sticks = self.pilot.sticks(t, self.x)
        self.last_gcs = self.last_input = t

    def physics(self, step: float) -> None:
        demand = np.zeros(4)
        if self.armed and self.mode != ardusub.MODES["GUIDED"]:
            demand = ardusub.force_demand_from_sticks(self.sticks, self.pilot_gain, self.params["JS_THR_GAIN"],
                                                      self.tcm, self.f_max, self.f_min, self.dead_band)
            if self.mode == ardusub.MODES["ALT_HOLD"]:
                demand[2] = self.depth_hold(demand[2])
        self.x = advance(self.model.model_id, self.x, demand, self.env, self.model.params, step, step)

    def depth_hold(self, heave_demand: float) -> float:
        """ALT_HOLD: the pilot's heave while the throttle is off neutral, else a PD hold of the depth it left."""
        if abs(self.sticks.z - ardusub.THROTTLE_NEUTRAL) > THROTTLE_DEADZONE:
            self.hold_depth = None
            return heave_demand
        if self.hold_depth is None:
            self.hold_depth = float(self.x[2])
        w_down = float(convert.ned_from_body(self.x[6:9], *self.x[3:6])[2])
        return 150.0 * (self.hold_depth - float(self.x[2])) - 120.0 * w_down

    def failsafes(self, t: float) -> None:
        if not self.position_ready and t >= self.position_at:
            self.position_ready = True
            self.text("EKF3 IMU0 is using external position")  # ArduPilot reports the new position source
            self.event("position")
            # ArduPilot sets its EKF origin once a boot: the configured one at the first, after a reboot where it is
            self.set_origin(self.boot_origin or self.here())
        if not self.armed:
            return
        if t - self.last_gcs > self.config.gcs_timeout and self.config.fs_gcs:
            self.text("GCS heartbeat lost", mavlink.MAV_SEVERITY_CRITICAL)
            self.event("failsafe", cause="gcs")
            if self.config.fs_gcs == 2:
                self.disarm("gcs failsafe")
            self.last_gcs = t  # warn once per timeout
        if t - self.last_input > self.config.pilot_timeout and self.config.fs_pilot:
            self.text("Lost manual control", mavlink.MAV_SEVERITY_CRITICAL)
            self.event("failsafe", cause="pilot")
            self.sticks = NEUTRAL
            if self.config.fs_pilot == 2:
                self.disarm("pilot input failsafe")
            self.last_input = t

    def disarm(self, reason: str) -> None:
        if self.armed:
            self.armed = False
            self.sticks = NEUTRAL
            self.text(f"Disarming motors ({reason})")
            self.event("disarm", reason=reason)

    # --- incoming ----------------------------------------------------------------------------------------------
    def handle(self, msg: Any, address: Address | None) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
            return
        sysid, t = msg.get_srcSystem(), self.now()
        if kind == "HEARTBEAT":
            self.event("heartbeat", sysid=sysid, type=int(msg.type))
            if sysid == self.config.gcs_sysid:
                self.last_gcs = t
        elif kind == "MANUAL_CONTROL":
            self.manual_control(msg, sysid, t)
        elif kind == "COMMAND_LONG" and msg.target_system == self.config.sysid:
            entry = mavlink.enums["MAV_CMD"].get(int(msg.command))
            self.event("command", sysid=sysid, command=int(msg.command), name=entry.name if entry else None)
            self.command(msg)
        elif kind == "SET_MODE" and msg.target_system == self.config.sysid:
            self.event("set_mode", sysid=sysid, custom_mode=int(msg.custom_mode))
            self.set_mode(int(msg.custom_mode), mavlink.MAV_CMD_DO_SET_MODE)
        elif kind == "PARAM_REQUEST_READ" and msg.target_system == self.config.sysid:
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = name.rstrip("\x00")
            if name in self.params:
                self.send(self.link.mav.param_value_encode(name.encode(), float(self.params[name]),
                                                           mavlink.MAV_PARAM_TYPE_REAL32, len(self.params),
                                                           list(self.params).index(name)))
        elif kind == "REQUEST_DATA_STREAM" and msg.target_system == self.config.sysid:
            interval = 1.0 / msg.req_message_rate if msg.start_stop and msg.req_message_rate > 0 else None
            for msg_id in STREAMED:
                self.set_interval(msg_id, interval)

    def manual_control(self, msg: Any, sysid: int, t: float) -> None:
        sticks = Sticks(int(msg.x), int(msg.y), int(msg.z), int(msg.r))
        accepted = sysid == self.config.gcs_sysid and msg.target == self.config.sysid
        self.event("manual_control", accepted=accepted, sysid=sysid, target=int(msg.target), x=sticks.x,
                   y=sticks.y, z=sticks.z, r=sticks.r)
        if not accepted:
            return
        self.last_gcs = self.last_input = t  # MANUAL_CONTROL counts as a GCS heartbeat
        # ArduSub clamps what it reads; the event above records what arrived
        self.sticks = Sticks(min(max(sticks.x, -1000), 1000), min(max(sticks.y, -1000), 1000),
                             min(max(sticks.z, 0), 1000), min(max(sticks.r, -1000), 1000))

    def command(self, msg: Any) -> None:
        cmd = int(msg.command)
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1.0:
                if not self.armed:
                    self.armed = True
                    self.sticks = NEUTRAL
                    self.text("Arming motors")
                    self.event("arm")
                self.ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
            else:
                self.disarm("commanded")
                self.ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            self.set_mode(int(msg.param2), cmd)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            self.ack(cmd, mavlink.MAV_RESULT_ACCEPTED if self.ekf_origin is not None else mavlink.MAV_RESULT_FAILED)
            self.send_origin()
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(msg.param1), msg.param2
            if msg_id not in STREAMED or not self.config.message_interval:
                self.ack(cmd, mavlink.MAV_RESULT_UNSUPPORTED)
                return
            self.set_interval(msg_id, None if interval_us < 0 else (interval_us or 250_000) / 1e6)
            self.ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
        else:
            self.ack(cmd, mavlink.MAV_RESULT_UNSUPPORTED)

    def set_mode(self, number: int, cmd: int) -> None:
        name = ardusub.MODE_NAMES.get(number)
        if name not in ACCEPTED_MODES or (name == "GUIDED" and not self.position_ready):
            self.ack(cmd, mavlink.MAV_RESULT_UNSUPPORTED)
            return
        if number != self.mode:
            self.mode = number
            self.hold_depth = None
            self.text(f"Mode {name}")
            self.event("mode", mode=name)
        self.ack(cmd, mavlink.MAV_RESULT_ACCEPTED)

    def set_interval(self, msg_id: int, interval: float | None) -> None:
        if interval is None:
            self.intervals.pop(msg_id, None)
        else:
            self.intervals[msg_id] = max(interval, 0.01)
        self.event("interval", msg_id=msg_id, interval=interval)

    def ack(self, command: int, result: int) -> None:
        self.send(self.link.mav.command_ack_encode(command, result))

    # --- outgoing ----------------------------------------------------------------------------------------------
    def heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.send(self.link.mav.heartbeat_encode(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                 base, self.mode, status))
        self.send(self.link.mav.named_value_float_encode(self.boot_ms(), b"PilotGain", float(self.pilot_gain)))

    def boot_ms(self) -> int:
        return int((time.monotonic() - self.boot_t0) * 1000) & 0xFFFFFFFF

    # --- its EKF origin ----------------------------------------------------------------------------------------
    def set_origin(self, origin_e7: tuple[int, int]) -> None:
        """A new EKF origin: announced at once (GPS_GLOBAL_ORIGIN), LOCAL_POSITION_NED from it from now on."""
        self.ekf_origin = origin_e7
        self.event("ekf_origin", lat_e7=origin_e7[0], lon_e7=origin_e7[1])
        self.send_origin()

    def send_origin(self) -> None:
        if self.ekf_origin is not None:
            self.send(self.link.mav.gps_global_origin_encode(*self.ekf_origin, 0, int(self.boot_ms() * 1000)))

    def move_origin(self) -> None:
        """SIGUSR2 (``usr2 = "origin"``): the autopilot sets a new EKF origin, where the vehicle is now."""
        self.text("EKF3 origin set")
        self.set_origin(self.here())

    def here(self) -> tuple[int, int]:
        """Where it is, in 1e-7 degrees."""
        return convert.geodetic_from_ned(float(self.x[0]), float(self.x[1]), *self.plane_e7)

    def reboot(self) -> None:
        """SIGUSR2 (``usr2 = "reboot"``): the autopilot reboots: disarmed, its boot time from 0, its streams off,
        no position for ``position_delay`` s, then a new EKF origin where it is then."""
        self.event("reboot")
        self.disarm("reboot")
        self.mode = ardusub.MODES["MANUAL"]
        self.boot_t0 = time.monotonic()
        self.intervals.clear()
        self.position_ready = False
        self.ekf_origin = self.boot_origin = None
        self.position_at = self.now() + self.config.position_delay

    def request_usr2(self) -> None:
        """For the SIGUSR2 handler: only count the request (as ``request_mute_toggle``)."""
        self._usr2_requests += 1

    def local_position(self) -> tuple[float, float]:
        """North, east from its EKF origin (its physics plane's, until the origin moves)."""
        north, east = float(self.x[0]), float(self.x[1])
        if self.ekf_origin is None or self.ekf_origin == (round(self.plane_e7[0]), round(self.plane_e7[1])):
            return north, east
        return convert.ned_from_geodetic(*convert.offset_geodetic(north, east, *self.plane_e7), *self.ekf_origin)

    def telemetry(self, t: float) -> None:
        if t >= self._next_state_event:
            self._next_state_event = t + 0.1
            lat, lon = convert.offset_geodetic(float(self.x[0]), float(self.x[1]), *self.plane_e7)
            self.event("state", eta=[round(v, 5) for v in self.x[0:6]], nu=[round(v, 5) for v in self.x[6:12]],
                       geo_e7=[round(lat, 3), round(lon, 3)], armed=self.armed, mode=ardusub.MODE_NAMES.get(self.mode))
        for msg_id, interval in list(self.intervals.items()):
            if t >= self.next_send.get(msg_id, 0.0):
                self.next_send[msg_id] = t + interval
                message = self.encode(msg_id)
                if message is not None:
                    self.send(message)

    def encode(self, msg_id: int) -> Any:
        mav, x, ms = self.link.mav, self.x, self.boot_ms()
        roll, pitch, yaw = (float(v) for v in x[3:6])
        v_ned = convert.ned_from_body(x[6:9], roll, pitch, yaw)
        depth = float(x[2])
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            # ArduSub reports yaw in [-pi, pi]; the simulated one grows with every turn (a bridge refuses beyond 2 pi)
            return mav.attitude_encode(ms, roll, pitch, wrap_angle(yaw), *(float(v) for v in x[9:12]))
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            if not self.position_ready:
                return None
            return mav.local_position_ned_encode(ms, *self.local_position(), depth, *(float(v) for v in v_ned))
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, vx, vy, vz = 0, 0, 0, 0, 0
            if self.position_ready:
                lat, lon = convert.geodetic_from_ned(float(x[0]), float(x[1]), *self.plane_e7)
                vx, vy, vz = (int(round(100.0 * v)) for v in v_ned)
            heading = int(round(math.degrees(yaw) % 360.0 * 100.0)) % 36000
            return mav.global_position_int_encode(ms, lat, lon, int(round(-depth * 1000.0)),
                                                  int(round(-depth * 1000.0)), vx, vy, vz, heading)
        if msg_id == mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT:  # attitude and velocity always; position when ready
            flags = mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT
            if self.position_ready:
                flags |= mavlink.EKF_POS_HORIZ_REL | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS
            return mav.ekf_status_report_encode(flags, 0.1, 0.1, 0.1, 0.1, 0.0)
        if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            speed = float(np.hypot(v_ned[0], v_ned[1]))
            return mav.vfr_hud_encode(speed, speed, int(math.degrees(yaw) % 360.0),
                                      int(abs(self.sticks.z - 500) / 5), -depth, -float(v_ned[2]))
        if msg_id in (mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE2):
            press = convert.pressure_from_depth(depth, self.config.surface_pressure, self.water_density)
            encode = mav.scaled_pressure_encode if msg_id == mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE \
                else mav.scaled_pressure2_encode
            return encode(ms, press, 0.0, 1500)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            return mav.sys_status_encode(0, 0, 0, 100, 16000, -1, -1, 0, 0, 0, 0, 0, 0)
        if msg_id == mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            commands = np.where(x[12:20] >= 0.0, x[12:20] / self.f_max, -x[12:20] / self.f_min)
            pwm = [int(v) for v in ardusub.pwm_from_commands(commands)]
            return mav.servo_output_raw_encode(ms * 1000 & 0xFFFFFFFF, 0, *pwm)
        return None

    def request_mute_toggle(self) -> None:
        """For the SIGUSR1 handler: only count the request. The loop applies it (``toggle_mute``); a handler that
        wrote the event itself could land inside the loop's own write to the same file and crash the vehicle."""
        self._mute_requests += 1

    def toggle_mute(self) -> None:
        self.muted = not self.muted
        self.event("mute", muted=self.muted)
        log.info("testvehicle: outgoing traffic %s", "off" if self.muted else "on")


def parse_args(argv: list[str] | None = None) -> VehicleConfig:
    ap = argparse.ArgumentParser(prog="python -m bridge.testvehicle", description=__doc__.split("\n\n")[0])
    ap.add_argument("--link", required=True, help="pymavlink connection string, e.g. udpout:127.0.0.1:14550")
    ap.add_argument("--sysid", type=int, default=1)
    ap.add_argument("--gcs-sysid", type=int, default=255, help="SYSID_MYGCS")
    ap.add_argument("--position-delay", type=float, default=40.0, help="s until the position estimate")
    ap.add_argument("--gcs-timeout", type=float, default=5.0, help="s without a GCS heartbeat -> failsafe")
    ap.add_argument("--fs-gcs", type=int, default=2, choices=(0, 1, 2), help="FS_GCS_ENABLE")
    ap.add_argument("--pilot-timeout", type=float, default=3.0, help="FS_PILOT_TIMEOUT, s")
    ap.add_argument("--fs-pilot", type=int, default=2, choices=(0, 1, 2), help="FS_PILOT_INPUT")
    ap.add_argument("--gain", type=float, default=0.5, help="JS_GAIN_DEFAULT")
    ap.add_argument("--frame", type=int, default=ardusub.FRAME_VECTORED_6DOF, help="FRAME_CONFIG")
    ap.add_argument("--start", type=float, nargs=4, default=(0.0, 0.0, 2.0, 0.0),
                    metavar=("NORTH", "EAST", "DEPTH", "YAW"))
    ap.add_argument("--current", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("N", "E", "D"))
    ap.add_argument("--origin", type=float, nargs=2, default=(56.0, 10.0), metavar=("LAT", "LON"),
                    help="its EKF origin at boot, degrees (LOCAL_POSITION_NED's zero)")
    ap.add_argument("--home", type=float, nargs=2, metavar=("LAT", "LON"),
                    help="where --start's north and east are from, degrees (default: the origin)")
    ap.add_argument("--usr2", choices=("origin", "reboot"), default="origin",
                    help="what SIGUSR2 does: a new EKF origin where it is, or a reboot")
    ap.add_argument("--no-message-interval", action="store_true",
                    help="refuse SET_MESSAGE_INTERVAL: telemetry only by REQUEST_DATA_STREAM")
    ap.add_argument("--events", help="write JSON-lines events here")
    ap.add_argument("--pilot", metavar="TRACK", help="a scripted pilot flies this track (JSON, bridge.pilot)")
    ap.add_argument("--pilot-mode", default="ALT_HOLD", choices=PILOT_MODES, help="the mode the pilot selects")
    ap.add_argument("--plant", metavar="NAME=FACTOR", nargs="+", default=(),
                    help="a vehicle that differs from the model: mass, added_mass, drag, thrust (factors 0.5 to 2), "
                         "buoyancy_n (N), e.g. --plant drag=0.6 thrust=1.3")
    ap.add_argument("--plant-params", metavar="NAME=VALUE", nargs="+", default=(),
                    help="the plant's own BlueROV2 parameters (vehicles/models/bluerov2.py, BlueROV2Params) before "
                         "--plant's factors, e.g. a vehicle like ArduSub's simulator: --plant-params mass=10.5 "
                         "x_udot=0 y_vdot=0 z_wdot=0 x_u=0 z_w=0 x_uu=3.1 y_vv=3.1 z_ww=3.1")
    ap.add_argument("--esc-dead-band-us", type=float, default=float(ardusub.ESC_DEAD_BAND_US),
                    help="PWM microseconds either side of 1500 in which the ESCs give no thrust (0: ideal ESCs)")
    a = ap.parse_args(argv)
    try:
        decode(a.esc_dead_band_us, EscDeadBandUs, "--esc-dead-band-us")  # the bridge option's rule
        track = read_track(a.pilot) if a.pilot else None
        plant = parse_plant(a.plant)
        for name, place in (("--origin", a.origin), ("--home", a.home)):
            if place is not None and not (all(math.isfinite(v) for v in place) and abs(place[0]) <= 85.0
                                          and abs(place[1]) <= 180.0):
                raise ValueError(f"{name}: expected LAT LON in degrees within +-85 and +-180, got {place}")
        plant_params = parse_plant_params(a.plant_params)
    except ValueError as exc:
        ap.error(str(exc))
    return VehicleConfig(link=a.link, sysid=a.sysid, gcs_sysid=a.gcs_sysid, position_delay=a.position_delay,
                         gcs_timeout=a.gcs_timeout, fs_gcs=a.fs_gcs, pilot_timeout=a.pilot_timeout,
                         fs_pilot=a.fs_pilot, gain=a.gain, frame=a.frame, start=tuple(a.start),
                         current=tuple(a.current), message_interval=not a.no_message_interval, events=a.events,
                         pilot=track, pilot_mode=a.pilot_mode, plant=plant, plant_params=plant_params,
                         origin=tuple(a.origin), home=None if a.home is None else tuple(a.home), usr2=a.usr2,
                         esc_dead_band_us=a.esc_dead_band_us)


def parse_plant_params(pairs: Sequence[str]) -> dict[str, float]:
    """``--plant-params`` pairs (``mass=10.5``) as BlueROV2Params overrides, checked by the model (an unknown name
    or a value that is not a finite number is a ValueError naming it)."""
    values = named_numbers("--plant-params", pairs)
    try:
        get_model("bluerov2", **values)
    except ValueError as exc:
        raise ValueError(f"--plant-params: {exc}") from None
    return values


def parse_plant(pairs: Sequence[str]) -> PlantTable | None:
    """``--plant`` pairs (``drag=0.6``) as a BlueROV2 plant's table (vehicles.plant.plant_from_pairs)."""
    return plant_from_pairs("--plant", pairs, get_model("bluerov2"))


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s", stream=sys.stderr)
    vehicle = TestVehicle(parse_args(argv))

    def stop(*_: object) -> None:
        vehicle.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGUSR1, lambda *_: vehicle.request_mute_toggle())
    signal.signal(signal.SIGUSR2, lambda *_: vehicle.request_usr2())
    vehicle.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
