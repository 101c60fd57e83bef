"""Fleets over an acoustic link (vehicles/link.py): in process and as real OS processes on a real router, the MCAP
file read back."""

from __future__ import annotations

import dataclasses
import threading
import tomllib

import msgspec
import numpy as np
import pytest
import zenoh

from fleet import keys, resources
from fleet.mcaplog import read_topic
from fleet.messages import decode, encode, encode_formation, encode_formation_request
from fleet.session import client_config
from fleet.simulation import Simulation
from tests.fleet.runs import logged_states, run_fleet, start_fleet
from vehicles.formation import FormationSchedule, Phase
from vehicles.link import AcousticLink
from vehicles.metrics import formation_errors, steady_state_error
from vehicles.scenario import load_scenario, load_scenario_file

CASE1_ACOUSTIC = resources.scenario("case1-acoustic")
SILENT = resources.scenario("case2-acoustic-silent")


def _scenario(path, duration):
    scenario, _ = load_scenario_file(path)
    return dataclasses.replace(scenario, duration=duration)


def test_an_ideal_link_table_flies_as_a_scenario_without_one():
    data = tomllib.loads(resources.scenario("case1").read_text())
    ideal = load_scenario({**data, "link": {"kind": "ideal", "latency_s": 3.0}})
    plain = load_scenario(data)
    a, b = Simulation(dataclasses.replace(ideal, duration=120)).run(), Simulation(dataclasses.replace(plain,
                                                                                                      duration=120)).run()
    for v in plain.vehicles:
        assert np.array_equal(a.states(v.id), b.states(v.id))


def test_followers_hold_their_slots_from_the_leaders_packets_alone():
    scenario = _scenario(CASE1_ACOUSTIC, 300)
    sim = Simulation(scenario)
    log = sim.run()
    assert all(not node.plan_sources and not node.hears_formations for node in sim.nodes.values())
    leader = log.states("auv0")[:, 0:6]
    for v in scenario.followers:
        errors = formation_errors(log.times, leader, log.states(v.id)[:, 0:6], scenario.schedule, v.id)
        assert steady_state_error(log.times, errors, 0.0, 300.0).max() < 0.05
    link = sim.supervisor.link_summary()
    sent = {vid: len(AcousticLink(scenario.link, 1.0, "auv0", ["auv1", "auv2"]).transmit_ticks(vid, 0, 301))
            for vid in ("auv0", "auv1", "auv2")}
    assert sent == {"auv0": 76, "auv1": 38, "auv2": 37}  # every 4 s, every 8 s from 2 s, from 6 s (tick 300 incl.)
    for src, recipients in link["packets"].items():  # each packet to each other vehicle: delivered or lost
        for outcome in recipients.values():
            assert sum(outcome.values()) <= sent[src] and sum(outcome.values()) >= sent[src] - 1
    assert 0.05 < link["lost"] / (link["lost"] + link["delivered"]) < 0.2  # 10 % near
    assert 0.5 < link["delay_s"]["p50"] < 0.52  # the modem's 0.5 s and tens of metres at 1500 m/s


def test_a_silent_leader_makes_its_followers_degraded_then_safe_and_they_rejoin():
    scenario = _scenario(SILENT, 560)
    sim = Simulation(scenario)
    log = sim.run()
    leader = log.states("auv0")[:, 0:6]
    positions = [log.states(v.id)[:, 0:3] for v in scenario.vehicles]
    closest = min(np.linalg.norm(a - b, axis=1).min() for i, a in enumerate(positions) for b in positions[i + 1:])
    assert closest > 2.0
    for v in scenario.followers:
        changes = [(c["t"], c["from"], c["to"]) for c in sim.supervisor.vehicle_summary(v.id, False)["transitions"]]
        # the leader's last packet before the silence is of 296 s: 20 s and 60 s after it, to within a period
        assert changes[:2] == [(317.0, "nominal", "degraded"), (357.0, "degraded", "safe")]
        assert changes[-1][2] == "nominal" and 420.0 < changes[-1][0] < 460.0
        error = np.linalg.norm(formation_errors(log.times, leader, log.states(v.id)[:, 0:6], scenario.schedule,
                                                v.id), axis=1)
        assert error[345:357].max() < 1.0  # degraded, on its prediction of the leader: it holds its slot
        assert error[540:].max() < 0.5  # back within 120 s of the leader heard again


def test_a_formation_change_travels_as_the_number_of_a_preloaded_formation():
    data = tomllib.loads(CASE1_ACOUSTIC.read_text())
    wide = {"phases": [{"t": 0.0, "offsets": {"auv1": [-10.0, 20.0, 0.0], "auv2": [-10.0, -20.0, 0.0]}}]}
    scenario = dataclasses.replace(load_scenario({**data, "formations": [wide]}), duration=300)
    chosen = scenario.formations[1]
    sim = Simulation(scenario)
    for _ in range(100):
        sim.step()
    leader = sim.nodes["auv0"]
    stranger = FormationSchedule((Phase(0.0, {"auv1": (0.0, 5.0, 0.0), "auv2": (0.0, -5.0, 0.0)}),))
    leader.hear_formation_request(decode(encode_formation_request(stranger), "formation_request"))
    sim.step()
    assert leader.formation_seq == 0 and "none of the scenario's 2 preloaded" in str(leader.rejects.last)
    leader.hear_formation_request(decode(encode_formation_request(chosen), "formation_request"))
    sim.step()
    assert leader.formation_seq == 1 and leader.peers.formation_index == 1
    assert all(node.agent.schedule == scenario.schedule for vid, node in sim.nodes.items() if vid != "auv0")
    for _ in range(8):  # the leader's next packet (every 4 s), a period late, or the one after it if lost
        sim.step()
    followers = [node for vid, node in sim.nodes.items() if vid != "auv0"]
    assert all(node.agent.schedule == chosen and node.formation_seq == 1 for node in followers)
    log = sim.run()
    for v in scenario.followers:
        errors = formation_errors(log.times, log.states("auv0")[:, 0:6], log.states(v.id)[:, 0:6], chosen, v.id)
        assert np.abs(errors[-20:]).max() < 0.3


@pytest.fixture(scope="module")
def acoustic_in_process():
    return Simulation(_scenario(CASE1_ACOUSTIC, 300)).run()


def _forge(endpoint: str, stop: threading.Event, sent: list[int]) -> None:
    """Publish a leader plan 50 m east of the leader and a formation with the next sequence number, again and
    again, on an open router (--insecure: no access control stops them): over an acoustic link no vehicle listens
    to either."""
    times = np.arange(0.0, 100.0, 1.0)
    eta = np.zeros((len(times), 6))
    eta[:, 0], eta[:, 1], eta[:, 2] = 1.5 * times, 50.0, 20.0
    nu = np.tile([1.5, 0, 0, 0, 0, 0], (len(times), 1))
    forged = FormationSchedule((Phase(0.0, {"auv1": (0.0, 25.0, 0.0), "auv2": (0.0, -25.0, 0.0)}),))
    for _ in range(400):  # the fleet's router comes up with its supervisor
        try:
            session = zenoh.open(client_config(endpoint))
            break
        except zenoh.ZError:
            stop.wait(0.05)
    else:
        return
    with session:
        k = 0
        while not stop.is_set():
            k += 1
            session.put(keys.plan("case1-acoustic", "auv0"),
                        encode("plan", id="auv0", k=k, t=float(k), times=times + k, eta=eta, nu=nu))
            session.put(keys.formation("case1-acoustic"), encode_formation(forged, k))
            sent[0] += 2
            stop.wait(0.01)


def test_a_lockstep_fleet_is_the_in_process_one_and_nothing_on_zenoh_bypasses_the_water(tmp_path,
                                                                                      acoustic_in_process):
    clean = tmp_path / "clean"
    assert run_fleet(clean, "--duration", "300", scenario=CASE1_ACOUSTIC).returncode == 0
    attacked = tmp_path / "attacked"
    proc, endpoint = start_fleet(attacked, "--duration", "300", "--insecure", scenario=CASE1_ACOUSTIC)
    stop, sent = threading.Event(), [0]
    forger = threading.Thread(target=_forge, args=(endpoint, stop, sent))
    forger.start()
    try:
        _, stderr = proc.communicate(timeout=240)
    finally:
        stop.set()
        forger.join(timeout=30)
    assert proc.returncode == 0, stderr
    assert sent[0] > 20
    for vid in ("auv0", "auv1", "auv2"):
        for out in (clean, attacked):
            t, states = logged_states(out / "run.mcap", "case1-acoustic", vid)
            assert len(t) == 301 and np.max(np.abs(states - acoustic_in_process.states(vid))) <= 1e-9
    links = [read_topic(out / "run.mcap", "fleet/case1-acoustic/link") for out in (clean, attacked)]
    assert links[0] == links[1] and {m["outcome"] for m in links[0]} == {"delivered", "lost"}
    packets = read_topic(clean / "run.mcap", "fleet/case1-acoustic/auv/auv0/packet")
    assert [m["k"] for m in packets] == list(range(0, 301, 4)) and all(len(m["data"]) == 44 for m in packets)


def test_a_scenario_whose_packets_the_link_cannot_carry_is_refused_naming_the_field():
    data = tomllib.loads(CASE1_ACOUSTIC.read_text())
    cases = [({"payload_bytes": 24}, "link.payload_bytes: expected at least 32 bytes"),
             ({"slot_s": 0.5}, "link: slot_s: expected at least the control period"),
             ({"order": ["auv0", "auv1"]}, "'auv2' without a slot"),
             ({"silences": [{"id": "auv9", "from_s": 1.0, "to_s": 2.0}]}, "silences: 'auv9' not a vehicle"),
             ({"leader_timeout_s": 60.0}, "leader_lost_s: expected more than leader_timeout_s")]
    for change, message in cases:
        with pytest.raises(ValueError, match=message):
            load_scenario({**data, "link": {**data["link"], **change}})
    many = [{"phases": [{"t": 0.0, "offsets": {"auv1": [0.0, float(i), 0.0], "auv2": [0.0, -1.0, 0.0]}}]}
            for i in range(16)]
    with pytest.raises(ValueError, match="formations: expected at most 15 preloaded"):
        load_scenario({**data, "formations": many})
    with pytest.raises(ValueError, match=r"formations\[0\]: names followers \['auv1'\]"):
        load_scenario({**data, "formations": [{"phases": [{"t": 0.0, "offsets": {"auv1": [0.0, 1.0, 0.0]}}]}]})
    follower = msgspec.structs.asdict(load_scenario(data).vehicle("auv1").monitor)
    assert follower["leader_age_s"] == 20.0 and follower["leader_lost_s"] == 60.0  # the link's rules
