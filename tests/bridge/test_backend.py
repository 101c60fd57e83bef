"""The bridge against the test vehicle, each in its own OS process, over loopback UDP."""

import logging
import math
import signal
import socket
import threading
import time

import numpy as np
import pytest

from bridge import convert
from bridge.ardusub import NEUTRAL, Sticks
from bridge.link import Link, LinkError, mavlink
from bridge.mavlink import BridgeError, MavlinkBackend
from tests.bridge.conftest import wait_for
from vehicles.models import make_env

FAST = dict(connect_timeout=8.0, position_timeout=10.0, telemetry_timeout=0.5, heartbeat_timeout=1.5,
            command_timeout=1.0)
ENV = make_env()


def drive(bridge, demand, seconds, period=0.25):
    for _ in range(round(seconds / period)):
        x = bridge.apply(np.array(demand, float), ENV, period)
    return x


class Driver:
    """Calls apply() in the background, as a vehicle process's tick would."""

    def __init__(self, bridge, demand, period=0.2):
        self.bridge, self.demand, self.period = bridge, np.array(demand, float), period
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        try:
            while not self._stop.is_set():
                self.bridge.apply(self.demand, ENV, self.period)
        except Exception as exc:  # a vehicle process's tick would have died here
            self.error = exc

    error = None

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *_):
        self._stop.set()
        self._thread.join(timeout=2)
        assert self.error is None, f"apply raised {self.error!r}"


def sticks_of(event):
    return Sticks(event["x"], event["y"], event["z"], event["r"])


def test_connects_waits_for_the_position_arms_and_moves_the_right_way(vehicles, model, caplog):
    v = vehicles("--position-delay", "2")
    caplog.set_level(logging.INFO, logger="bridge.mavlink")
    bridge = MavlinkBackend(model, v.bridge_link, **FAST)
    try:
        assert "waiting for a position estimate" in caplog.text
        assert v.first("arm")["t"] >= v.first("position")["t"] >= 2.0  # armed only once the estimate came
        status = bridge.status()
        assert (status["state"], status["armed"], status["mode"]) == ("active", True, "MANUAL")
        # the preferred source once both have come (the first fix may come by GLOBAL_POSITION_INT, 0.1 s before)
        assert wait_for(lambda: bridge.status()["fields"]["position"]["source"] == "LOCAL_POSITION_NED", 1.0)
        x0 = bridge.state()
        assert x0.shape == (model.n_state,)

        x = drive(bridge, [40.0, 0, 0, 0], 1.5)  # forward, heading north
        assert x[0] - x0[0] > 0.2 and abs(x[1] - x0[1]) < 0.05 and x[6] > 0.2
        assert np.all(x[12:16] != 0)  # the thrust the command asks for
        x1 = drive(bridge, [0, 0, 0, 1.0], 1.0)  # yaw to starboard
        assert 0.2 < x1[5] - x[5] < math.pi and x1[11] > 0
        x2 = drive(bridge, [0, 0, 60.0, 0], 1.0)  # heave down
        assert x2[2] - x1[2] > 0.1
        eta, _ = v.truth()
        assert np.linalg.norm(bridge.state()[0:3] - eta[0:3]) < 0.3  # telemetry follows the vehicle
        assert bridge.counters.get("cut_commands", 0) == 0
    finally:
        bridge.close()
    manual = v.events("manual_control")
    assert manual and all(e["accepted"] and e["sysid"] == 255 for e in manual)
    assert all(sticks_of(e).within_limits() for e in manual)
    assert any(e["x"] > 0 for e in manual) and any(e["r"] > 0 for e in manual) and any(e["z"] < 500 for e in manual)
    disarm = v.first("disarm", timeout=1.0)
    assert disarm["reason"] == "commanded"
    before = [e for e in manual if e["t"] <= disarm["t"]]
    assert sticks_of(before[-1]) == NEUTRAL  # neutral first, then disarm


def test_telemetry_cut_gives_neutral_and_resumes_when_fresh(vehicles, model):
    v = vehicles("--position-delay", "0")
    bridge = MavlinkBackend(model, v.bridge_link, **FAST)
    try:
        with Driver(bridge, [30.0, 0, 0, 0]):
            assert wait_for(lambda: bridge.last_sent.x > 0, 2.0)
            for stop, resume in ((signal.SIGUSR1, signal.SIGUSR1), (signal.SIGSTOP, signal.SIGCONT)):
                cut = time.monotonic()
                v.signal(stop)
                assert wait_for(lambda: "telemetry stale" in bridge.status_text, 2.0), bridge.status_text
                detected = time.monotonic() - cut
                assert detected < 2.0
                assert bridge.status()["state"] == "fault"
                time.sleep(1.2)
                assert bridge.last_sent == NEUTRAL
                v.signal(resume)
                assert wait_for(lambda: not bridge.faults, 3.0), bridge.status_text
                assert bridge.telemetry.not_fresh(bridge.required, time.monotonic()) == []
                assert wait_for(lambda: bridge.last_sent.x > 0, 1.0)
    finally:
        bridge.close()
    # while muted the vehicle still heard the bridge: neutral sticks from 1 s after the cut until it ended
    mute, unmute = [e["t"] for e in v.events("mute")]
    during = [sticks_of(e) for e in v.events("manual_control") if mute + 1.0 <= e["t"] <= unmute - 0.05]
    assert during and all(s == NEUTRAL for s in during)
    after = [e for e in v.events("manual_control") if unmute + 1.5 <= e["t"]]
    assert any(e["x"] > 0 for e in after)
    assert not [e for e in v.events("disarm") if e["reason"] != "commanded"]  # no failsafe tripped


def test_no_command_from_the_controller_gives_neutral(vehicles, model):
    v = vehicles("--position-delay", "0")
    bridge = MavlinkBackend(model, v.bridge_link, **FAST)
    try:
        drive(bridge, [30.0, 0, 0, 0], 1.0, period=0.25)
        assert bridge.last_sent.x > 0
        quiet = time.monotonic() - 0.25  # the last apply() began a period before it returned
        assert wait_for(lambda: "no command from the controller" in bridge.status_text, 2.5)
        assert 1.0 <= time.monotonic() - quiet < 2.0
        time.sleep(0.3)
        assert bridge.last_sent == NEUTRAL
        assert v.first("manual_control") and sticks_of(v.events("manual_control")[-1]) == NEUTRAL
        bridge.apply(np.array([30.0, 0, 0, 0]), ENV, 0.1)  # the controller is back
        assert bridge.faults == () and bridge.last_sent.x > 0
    finally:
        bridge.close()


def test_malformed_and_foreign_traffic_is_counted_and_ignored(vehicles, model):
    v = vehicles("--position-delay", "0")
    bridge = MavlinkBackend(model, v.bridge_link, **{**FAST, "command_timeout": 10.0})
    try:
        rng = np.random.default_rng(0)
        stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
        spoof = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # the vehicle's ids
        unknown = bytearray(stranger.heartbeat_encode(6, 8, 0, 0, 4).pack(stranger))
        unknown[7:10] = (60000).to_bytes(3, "little")  # a message id nobody knows (CRC then fails: bad data)
        datagrams = [rng.bytes(int(n)) for n in rng.integers(1, 300, 200)]
        datagrams += [bytes(unknown), stranger.heartbeat_encode(6, 8, 0, 0, 4).pack(stranger),
                      stranger.attitude_encode(0, math.nan, 0, 0, 0, 0, 0).pack(stranger),
                      spoof.heartbeat_encode(12, 3, 0, 19, 3).pack(spoof)[:-3]]  # truncated
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            for d in datagrams:
                s.sendto(d, ("127.0.0.1", v.port))
            x = drive(bridge, [30.0, 0, 0, 0], 1.0)
            with pytest.raises(BlockingIOError):
                s.recv(4096)  # the bridge answers its vehicle only
        counters = bridge.counters
        assert counters["bad_data"] >= 150 and counters["foreign"] >= 2
        assert bridge.status()["state"] == "active" and bridge.faults == ()
        assert np.all(np.isfinite(x)) and x[6] > 0.1
        assert v.events("manual_control")[-1]["x"] > 0
    finally:
        bridge.close()


def test_refuses_to_start_without_a_position_estimate(vehicles, model):
    v = vehicles("--position-delay", "1000", listen=True)  # the other direction: the vehicle listens
    start = time.monotonic()
    with pytest.raises(BridgeError, match=r"a position estimate did not come within 2 s: missing position \(never\)"):
        MavlinkBackend(model, v.bridge_link, **{**FAST, "position_timeout": 2.0})
    assert 2.0 <= time.monotonic() - start < 6.0
    assert v.events("manual_control")  # it was connected, only the estimate was missing
    assert not v.events("arm")


def test_refuses_a_vehicle_that_takes_sticks_from_another_ground_station(vehicles, model):
    v = vehicles("--gcs-sysid", "200", "--position-delay", "0")
    with pytest.raises(BridgeError, match="only from system id 200"):
        MavlinkBackend(model, v.bridge_link, **FAST)
    # the rule itself: MANUAL_CONTROL from any other system id is ignored
    for sysid in (254, 200):
        gcs = ground_station(v, sysid)
        try:
            gcs.send(gcs.mav.manual_control_encode(1, 100, 0, 500, 0, 0))
            assert wait_for(lambda: [e for e in v.events("manual_control") if e["sysid"] == sysid], 2.0)
        finally:
            gcs.close()
    verdicts = {e["sysid"]: e["accepted"] for e in v.events("manual_control")}
    assert verdicts == {255: False, 254: False, 200: True}


def ground_station(v, sysid):
    """A bare MAVLink ground station on the port the vehicle sends to, once it has heard the vehicle."""
    gcs = Link.open(f"udpin:127.0.0.1:{v.port}", sysid, 190)
    assert wait_for(lambda: gcs.receive(0.1), 3.0), "the vehicle is not sending"
    return gcs


def test_vehicle_failsafes_disarm_without_a_ground_station(vehicles, model):
    v = vehicles("--position-delay", "0", "--gcs-timeout", "1.0", "--pilot-timeout", "1.5")
    bridge = MavlinkBackend(model, v.bridge_link, **{**FAST, "disarm_on_close": False, "require_position": False})
    assert bridge.status()["armed"]
    bridge.close()  # neutral sticks, no disarm: then silence
    closed = v.events("state")[-1]["t"]
    disarm = v.first("disarm", timeout=3.0)
    assert disarm is not None and disarm["reason"] == "gcs failsafe"
    assert 0.8 <= disarm["t"] - closed <= 2.0
    # a ground station that sends heartbeats but no sticks: the pilot-input failsafe disarms
    gcs = ground_station(v, 255)
    try:
        gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))
        gcs.send(gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        assert wait_for(lambda: len(v.events("arm")) == 2, 2.0)
        armed = v.events("arm")[-1]["t"]
        for _ in range(20):
            gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))
            time.sleep(0.1)
        pilot = wait_for(lambda: [e for e in v.events("disarm") if e["reason"] == "pilot input failsafe"], 1.0)
        assert pilot and pilot[0]["t"] - armed < 2.5
    finally:
        gcs.close()


def test_alt_hold_over_legacy_data_streams(vehicles, model, caplog):
    # water flowing down at 0.1 m/s: in MANUAL the vehicle would sink with it, 0.2 m in the 2 s below
    v = vehicles("--position-delay", "0", "--no-message-interval", "--start", "0", "0", "3", "0",
                 "--current", "0", "0", "0.1")
    caplog.set_level(logging.INFO, logger="bridge.mavlink")
    bridge = MavlinkBackend(model, v.bridge_link, **{**FAST, "mode": "ALT_HOLD"})
    try:
        assert "asking with REQUEST_DATA_STREAM" in caplog.text
        assert bridge.status()["mode"] == "ALT_HOLD" and bridge.faults == ()
        depth = bridge.state()[2]
        x = drive(bridge, [50.0, 0, 0, 0], 2.0)  # no heave demand: the vehicle holds its depth
        assert x[0] > 0.3 and abs(x[2] - depth) < 0.08
    finally:
        bridge.close()
    assert [e["mode"] for e in v.events("mode")] == ["ALT_HOLD"]


def test_a_lost_tcp_link_sends_neutral_reconnects_and_closes(vehicles, model):
    v = vehicles("--position-delay", "0", tcp=True)
    bridge = MavlinkBackend(model, v.bridge_link, **{**FAST, "require_position": False})
    try:
        drive(bridge, [30.0, 0, 0, 0], 1.0)
        assert bridge.faults == () and bridge.last_sent.x > 0
        with Driver(bridge, [30.0, 0, 0, 0]):  # the controller goes on calling apply, which never raises
            v.ended = True
            v.close()  # the vehicle's end of the link is gone
            assert wait_for(lambda: "no vehicle heartbeat" in bridge.status_text, 5.0), bridge.status_text
            assert wait_for(lambda: bridge.last_sent == NEUTRAL, 1.0)  # at the next send (50 Hz)
            vehicles("--position-delay", "0", tcp=True, port=v.port)  # back, on the same port
            assert wait_for(lambda: bridge.link.reconnects >= 1, 10.0)
            assert wait_for(lambda: not any(f.startswith(("no vehicle heartbeat", "telemetry"))
                                            for f in bridge.faults), 10.0), bridge.status_text
            # the vehicle came back disarmed: the bridge does not re-arm it, it stays on neutral
            assert "the vehicle is disarmed" in bridge.status_text
            assert wait_for(lambda: bridge.last_sent == NEUTRAL, 1.0)
    finally:
        started = time.monotonic()
        bridge.close()
    assert time.monotonic() - started < 10.0 and not bridge._thread.is_alive()


def test_a_second_vehicle_with_the_same_ids_is_a_fault_not_a_takeover(vehicles, model):
    v = vehicles("--position-delay", "0")
    bridge = MavlinkBackend(model, v.bridge_link, **FAST)
    twin = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # the test vehicle's ids, from another socket
    try:
        drive(bridge, [30.0, 0, 0, 0], 0.5)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s, Driver(bridge, [30.0, 0, 0, 0]):
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            for _ in range(15):  # its heartbeats and a position far away, for 1.5 s (a twin is told from a copy
                # of the vehicle's own stream after 1 s)
                s.sendto(twin.heartbeat_encode(12, 3, 0, 19, 3).pack(twin), ("127.0.0.1", v.port))
                s.sendto(twin.local_position_ned_encode(0, 50.0, 60.0, 1.0, 0, 0, 0).pack(twin),
                         ("127.0.0.1", v.port))
                time.sleep(0.1)
            assert "another system with the vehicle's ids" in bridge.status_text
            assert wait_for(lambda: bridge.last_sent == NEUTRAL, 1.0)  # at the next send (50 Hz)
            assert np.linalg.norm(bridge.state()[0:2] - (50.0, 60.0)) > 10.0  # its position is not taken
            with pytest.raises(BlockingIOError):
                s.recv(4096)  # and it is sent nothing
            assert wait_for(lambda: bridge.faults == (), 3.0), bridge.status_text  # silent 1.5 s: cleared
            assert wait_for(lambda: bridge.last_sent.x > 0, 1.0)
        assert bridge.counters["twin"] >= 20
    finally:
        bridge.close()


def test_a_second_bridge_on_the_same_udp_port_is_refused():
    first = Link.open("udpin:127.0.0.1:0", 255, 190)
    try:
        port = first.local_address[1]
        with pytest.raises(LinkError, match=f"port {port} is in use"):
            Link.open(f"udpin:127.0.0.1:{port}", 255, 190)
    finally:
        first.close()


def test_a_non_finite_parameter_is_dropped_and_counted():
    """As if the vehicle had not reported it (the bridge then assumes ArduSub's default), never a crash on
    int(nan) at start-up."""
    class Stub:
        def __init__(self):
            self._lock, self._params, self.counted = threading.RLock(), {}, []

        def _count(self, what):
            self.counted.append(what)

    stub = Stub()
    for name, value in (("SYSID_MYGCS", math.nan), ("JS_GAIN_DEFAULT", math.inf), ("FRAME_CONFIG", 2.0)):
        MavlinkBackend._on_param_value(stub, mavlink.MAVLink_param_value_message(name.encode(), value, 9, 4, 0),
                                       0.0)
    assert stub._params == {"FRAME_CONFIG": 2.0} and stub.counted == ["invalid", "invalid"]


def test_a_vehicle_that_does_not_report_its_frame_is_refused():
    """The force-to-stick mapping is the Heavy's; a vehicle of another frame (ArduSub's default is not the Heavy)
    would mix the forces wrongly, so an unknown frame is refused rather than assumed."""
    from bridge.mavlink import BridgeError

    class Stub:
        _vehicle, source_system = (1, 1), 255
        _params = {"SYSID_MYGCS": 255.0, "JS_GAIN_DEFAULT": 0.5, "JS_THR_GAIN": 1.0}
        link = type("L", (), {"mav": mavlink.MAVLink(None, 255, 190), "send": lambda self, m: None})()

    with pytest.raises(BridgeError, match="did not report FRAME_CONFIG"):
        MavlinkBackend._read_parameters(Stub())


@pytest.mark.parametrize("listen", [False, True], ids=["vehicle-sends", "vehicle-listens"])
def test_observing_only_it_reads_a_piloted_vehicle_and_sends_nothing_that_drives_it(vehicles, model, tmp_path,
                                                                                    listen):
    """drive=False (a piloted leader): no sticks, no heartbeat, no arming, no mode, whatever apply() is given and
    whatever the watchdog finds; the telemetry, its faults and the pacing are as when driving. A vehicle that
    listens is reached all the same (a parameter read opens the route)."""
    track = tmp_path / "track.json"
    track.write_text('[{"t": 0.5, "heading_deg": 0.0, "speed": 0.4, "depth": 2.0}]')
    v = vehicles("--position-delay", "0", "--pilot", str(track), listen=listen)
    bridge = MavlinkBackend(model, v.bridge_link, drive=False, **FAST)
    try:
        assert wait_for(lambda: bridge.status()["armed"], 3.0)  # by the pilot, at its track's start
        status = bridge.status()
        assert (status["state"], status["drive"], status["mode"]) == ("active", False, "ALT_HOLD")
        x0 = bridge.state()
        start = time.monotonic()
        x = drive(bridge, [-60.0, 30.0, 50.0, 10.0], 2.0)  # a demand it does not send
        assert 1.9 <= time.monotonic() - start < 2.4  # paced all the same
        assert x[0] - x0[0] > 0.5 and x[6] > 0.3  # the pilot's 0.4 m/s north, not the demand's astern
        assert np.allclose(x[12:20], 0.0, atol=1e-9)  # thrust not known: nothing is sent
        truth, _ = v.truth()
        assert abs(truth[0] - x[0]) < 0.1
        v.signal(signal.SIGUSR1)  # a telemetry cut: a fault, but nothing to neutralise
        assert wait_for(lambda: "telemetry" in bridge.faults, 2.0), bridge.status_text
        time.sleep(1.0)
        v.signal(signal.SIGUSR1)
        assert wait_for(lambda: not bridge.faults, 3.0), bridge.status_text
        bridge.apply(np.zeros(4), ENV, 0.1)
    finally:
        bridge.close()
    time.sleep(0.3)
    assert v.events("manual_control") == [] and v.events("set_mode") == []
    assert not [e for e in v.events("heartbeat") if e["sysid"] == 255]
    asked = {e["name"] for e in v.events("command")}  # telemetry and the EKF origin: requests only
    assert "MAV_CMD_SET_MESSAGE_INTERVAL" in asked
    assert asked <= {"MAV_CMD_SET_MESSAGE_INTERVAL", "MAV_CMD_REQUEST_MESSAGE"}
    assert v.events("disarm") == [] and v.events("failsafe") == [] and v.events("state")[-1]["armed"]


FLEET = (56.0, 10.0)  # a scenario's [frame] origin, degrees
FLEET_E7 = (FLEET[0] * 1e7, FLEET[1] * 1e7)


def degrees_at(north, east):
    """The point north, east (m) of the fleet's origin, as ``LAT LON`` arguments of the test vehicle."""
    return [f"{v * 1e-7:.9f}" for v in convert.offset_geodetic(north, east, *FLEET_E7)]


def true_position(v, at):
    """The test vehicle's true north, east in the fleet's frame at time.monotonic() ``at``, interpolated."""
    zero = v.first("start")["monotonic"]
    states = v.events("state")
    t = np.array([e["t"] + zero for e in states])
    fleet = np.array([convert.ned_from_geodetic(*e["geo_e7"], *FLEET_E7) for e in states])
    return np.array([np.interp(at, t, fleet[:, 0]), np.interp(at, t, fleet[:, 1])])


def test_a_vehicle_away_from_the_fleets_origin_is_placed_in_its_frame_through_an_ekf_origin_change(vehicles, model):
    """The vehicle starts 120 m north-east of the fleet's origin, its own EKF origin 206 m from it: its positions
    in the fleet's frame match the truth; a new EKF origin mid-run (SIGUSR2) is a fault for ORIGIN_FAULT_S, and
    the position, re-expressed, does not jump."""
    from bridge.mavlink import ORIGIN_FAULT_S

    v = vehicles("--position-delay", "0.3", "--home", *degrees_at(84.85, 84.85), "--origin", *degrees_at(-50, 200),
                 "--start", "0", "0", "2", "0")
    bridge = MavlinkBackend(model, v.bridge_link, origin=FLEET, **FAST)
    samples = []  # (receive time, position in the fleet's frame) of the position used, once per period
    try:
        for k in range(12):
            bridge.apply(np.array([40.0, 0.0, 0.0, 0.0]), ENV, 0.25)
            reading = bridge.telemetry.reading("position", time.monotonic())
            samples.append((reading.time, np.array(reading.value), bridge.faults))
            if k == 5:
                v.signal(signal.SIGUSR2)  # the autopilot sets a new EKF origin where the vehicle is
    finally:
        bridge.close()
    errors = [float(np.linalg.norm(p - true_position(v, t))) for t, p, _ in samples]
    steps = [float(np.linalg.norm(b[1] - a[1])) for a, b in zip(samples, samples[1:])]
    print(f"position off the truth in the fleet's frame: max {max(errors[:6]):.4f} m before the origin change, "
          f"{max(errors[6:]):.4f} m after; steps of a period {min(steps):.3f} to {max(steps):.3f} m, "
          f"{steps[5]:.3f} and {steps[6]:.3f} m across the change")
    assert max(errors) < 0.01  # the flat-earth conversions around three origins agree to the millimetre
    assert samples[0][1] == pytest.approx([84.85, 84.85], abs=0.1)  # where it started, not at the fleet's origin
    assert max(steps) < 0.5  # a quarter second at most 1 m/s: no jump at the origin change
    faulted = [k for k, (_, _, faults) in enumerate(samples) if "ekf_origin" in faults]
    assert faulted and faulted[0] in (6, 7) and len(faulted) <= ORIGIN_FAULT_S / 0.25 + 1
    assert len(v.events("ekf_origin")) == 2 and len(bridge.telemetry.origin_changes) == 1
    assert "moved" in bridge.telemetry.origin_changes[0].text


def test_a_vehicle_far_from_the_fleets_origin_is_refused_before_it_is_armed(vehicles, model):
    """A [frame] origin 111 km off (another site's): the bridge refuses to start, naming it, and arms nothing."""
    v = vehicles("--position-delay", "0")
    with pytest.raises(BridgeError, match=r"111\.\d km from the fleet's origin \[57\.0000000, 10\.0000000\].*"
                                          r"check the scenario's \[frame\] origin"):
        MavlinkBackend(model, v.bridge_link, origin=(57.0, 10.0), **FAST)
    assert v.events("arm") == [] and v.events("set_mode") == []
    assert not {e["name"] for e in v.events("command")} & {"MAV_CMD_COMPONENT_ARM_DISARM", "MAV_CMD_DO_SET_MODE"}


LIGHT = ("mass=10.5", "x_udot=0", "y_vdot=0", "z_wdot=0", "x_u=0", "z_w=0", "x_uu=3.1", "y_vv=3.1", "z_ww=3.1")


@pytest.mark.parametrize("band_us", [0.0, 25.0])
def test_a_demand_inside_the_escs_dead_band_moves_the_vehicle_only_pulsed_through_it(vehicles, model, band_us):
    """A light vehicle like ArduSub's simulator, whose ESCs give nothing within 25 us of 1500, under 1.5 N of surge
    (a fifth of the band): sent as it is (``esc_dead_band_us = 0``: the bridge assumes ESCs without a band) it does
    not move; pulsed through the band it cruises at about the speed its drag says, sqrt(1.5 / 3.1) = 0.70 m/s."""
    v = vehicles("--position-delay", "1", "--plant-params", *LIGHT)
    bridge = MavlinkBackend(model, v.bridge_link, **FAST, esc_dead_band_us=band_us)
    try:
        x = drive(bridge, [1.5, 0, 0, 0], 10.0)
        _, nu = v.truth()
    finally:
        bridge.close()
    if band_us == 0.0:
        assert abs(nu[0]) < 0.01 and abs(x[6]) < 0.02
    else:
        assert 0.6 < nu[0] < 0.75
        sent = {sticks_of(e) for e in v.events("manual_control") if e["accepted"]}
        assert NEUTRAL in sent and any(s.x > 0 for s in sent)  # pulses beyond the band, neutral between


@pytest.mark.parametrize("ratio", [None, 1.0])
def test_sticks_solved_for_the_vehicles_own_thrusters_do_not_turn_a_vehicle_whose_reverse_thrust_is_its_forward(
        vehicles, model, ratio):
    """A light vehicle whose thrusters push as hard in reverse as forward (ArduSub's simulator's), under 3 N ahead
    and 3 N to starboard. Solved for the T200's weaker reverse (the model's, ``thrust_reverse_ratio`` None), the
    sticks add a yaw that the vehicle does not need, 0.12 N m, and it turns; solved for its own thrusters (1) it
    keeps its heading."""
    v = vehicles("--position-delay", "1", "--plant-params", *LIGHT, "thrust_reverse=51.5")
    bridge = MavlinkBackend(model, v.bridge_link, **FAST, thrust_reverse_ratio=ratio)
    try:
        start, _ = v.truth()
        drive(bridge, [3.0, 3.0, 0, 0], 10.0)
        eta, nu = v.truth()
    finally:
        bridge.close()
    turned = abs(math.degrees(math.remainder(eta[5] - start[5], math.tau)))
    assert nu[0] > 0.5 and nu[1] > 0.5  # it moves on both axes either way
    if ratio is None:
        assert turned > 20.0
    else:
        assert turned < 2.0 and abs(nu[5]) < 0.01
