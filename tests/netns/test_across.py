"""A fleet across network stacks (tests/netns/topology.py): the supervisor's embedded router on ship1, a router of
its own on ship2, every vehicle in a namespace of its own; TLS with client certificates from the fleet's CA and the
access-control policy everywhere (the default profile beyond loopback). Skipped, saying why, where network
namespaces cannot be made."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fleet.certs import make_certs
from fleet.mcaplog import read_topic
from fleet.security import identities
from tests.fleet.runs import CASE1, ENV, logged_states, run_fleet
from tests.netns.topology import HOSTS, PORT, SHIP_OF, Topology, available
from vehicles.metrics import formation_errors
from vehicles.scenario import load_scenario_file

WHY_NOT = available()
pytestmark = pytest.mark.skipif(WHY_NOT is not None, reason=f"network namespaces: {WHY_NOT}")
IDS = ("auv0", "auv1", "auv2")
CUT_S = 10.0
REJOIN_WITHIN_S = 60.0  # s from the link back to within 0.5 m of its slot
SLOT_M = 0.5


@pytest.fixture
def topology():
    topo = Topology()
    yield topo
    topo.remove()


def _router_args(certs: Path) -> list[str]:
    return [sys.executable, "-m", "fleet", "router", str(CASE1), "--name", "ship2", "--listen", f"tls/0.0.0.0:{PORT}",
            "--connect", f"tls/10.77.0.1:{PORT}", "--certs", str(certs)]


def _fly(topo: Topology, tmp: Path, scenario: Path, *args: str) -> tuple[subprocess.Popen, subprocess.Popen]:
    """ship2's router, then ``fleet run`` on ship1 with each vehicle started in its namespace; returns both."""
    certs = tmp / "certs"
    make_certs(certs, identities(list(IDS)), HOSTS)
    router = topo.start("ship2", _router_args(certs), tmp / "ship2.log", ENV)
    cmd = [sys.executable, "-m", "fleet", "run", str(scenario), "--out", str(tmp / "run"),
           "--listen", f"tls/0.0.0.0:{PORT}", "--certs", str(certs), "--router-name", "ship1",
           "--vehicle-prefix", topo.prefix(), *args]
    for vid, (_, ip) in SHIP_OF.items():
        cmd += ["--vehicle-connect", f"{vid}=tls/{ip}:{PORT}"]
    return topo.start("ship1", cmd, tmp / "run.log", ENV), router


def _wait_progress(log: Path, percent: int, launcher: subprocess.Popen) -> None:
    while not any(int(p) >= percent for p in re.findall(r"(\d+)%", log.read_text())):
        assert launcher.poll() is None, log.read_text()
        time.sleep(0.05)


def _summary(tmp: Path) -> dict:
    return json.loads((tmp / "run" / "summary.json").read_text())


def _slot_errors(mcap: Path, scenario, vid: str) -> tuple[np.ndarray, np.ndarray]:
    """A follower's distance from its slot at the ticks whose leader state is logged too."""
    t, x = logged_states(mcap, scenario.fleet, vid)
    tl, xl = logged_states(mcap, scenario.fleet, "auv0")
    both = np.isin(t, tl)
    leader = xl[np.searchsorted(tl, t[both]), 0:6]
    return t[both], np.linalg.norm(formation_errors(t[both], leader, x[both, 0:6], scenario.schedule, vid), axis=1)


def test_case1_across_namespaces_flies_as_on_one_host(topology, tmp_path):
    duration = "300"
    launcher, _ = _fly(topology, tmp_path, CASE1, "--duration", duration, "--no-progress")
    assert launcher.wait(timeout=240) == 0, (tmp_path / "run.log").read_text()
    summary = _summary(tmp_path)
    assert summary["security"]["profile"] == "tls" and summary["rejected_total"] == 0
    here = run_fleet(tmp_path / "one-host", "--duration", duration)
    assert here.returncode == 0, here.stderr
    for vid in IDS:
        _, across = logged_states(tmp_path / "run" / "run.mcap", "case1", vid)
        _, local = logged_states(tmp_path / "one-host" / "run.mcap", "case1", vid)
        assert across.shape == local.shape and np.max(np.abs(across - local)) <= 1e-9, vid
    # every vehicle's traffic went through its own ship's router: auv1 and auv2 through ship2 and the ship link
    assert len(read_topic(tmp_path / "run" / "run.mcap", "fleet/case1/auv/auv2/plan")) >= int(duration)


def _on_slot(tmp: Path) -> Path:
    """Case 1 with the followers starting on their slots: a slot held is then held from the first tick."""
    text = CASE1.read_text().replace("eta = [0.0, 20.0, 20.0,", "eta = [-10.0, 10.0, 20.0,")
    path = tmp / "case1-on-slot.toml"
    path.write_text(text.replace("eta = [0.0, -20.0, 20.0,", "eta = [-10.0, -10.0, 20.0,"))
    return path


def test_a_followers_link_cut_for_10_s_it_rejoins_its_slot_and_the_others_hold_theirs(topology, tmp_path):
    scenario_path = _on_slot(tmp_path)
    scenario, _ = load_scenario_file(scenario_path)
    launcher, _ = _fly(topology, tmp_path, scenario_path, "--clock", "realtime", "--duration", "50")
    _wait_progress(tmp_path / "run.log", 10, launcher)
    cut_wall = time.monotonic()
    topology.set_link("auv1", False)
    time.sleep(CUT_S)
    topology.set_link("auv1", True)
    back_wall = time.monotonic()
    assert launcher.wait(timeout=180) == 3, (tmp_path / "run.log").read_text()  # degraded: a vehicle was lost
    summary = _summary(tmp_path)
    events = {e["what"]: e["t"] for e in summary["events"] if e.get("id") == "auv1"}
    assert summary["lost"] == {"auv1": 1} and {"lost", "restarting", "rejoined"} <= set(events), summary["events"]
    mcap = tmp_path / "run" / "run.mcap"
    t_end = summary["sim_time_s"]
    back_t = t_end - (time.monotonic() - back_wall)  # when the link came back, in simulated time (paced 1:1)
    assert events["rejoined"] <= back_t + REJOIN_WITHIN_S
    t, error = _slot_errors(mcap, scenario, "auv1")
    off = t[error > SLOT_M]  # back within 0.5 m for good: from the tick after the last one further off
    settled = off[-1] + scenario.ts if off.size else t[0]
    assert settled - back_t <= REJOIN_WITHIN_S and settled + 5 <= t[-1], error.round(2).tolist()
    t2, error2 = _slot_errors(mcap, scenario, "auv2")
    assert t2.size >= t_end - 2 and np.all(error2 <= SLOT_M), error2.round(2).tolist()  # held its slot throughout
    print(f"\nauv1: cut at {t_end - (time.monotonic() - cut_wall):.0f} s, link back at {back_t:.0f} s, lost at "
          f"{events['lost']:g} s, rejoined at {events['rejoined']:g} s, within {SLOT_M} m for good from "
          f"{settled:g} s ({settled - back_t:.0f} s after its link came back; largest error after "
          f"{error[t >= back_t].max():.2f} m); auv2's largest slot error {error2.max():.2f} m")


def test_a_ships_router_restarted_its_clients_reconnect_and_the_run_completes(topology, tmp_path):
    launcher, router = _fly(topology, tmp_path, CASE1, "--clock", "realtime", "--duration", "18")
    _wait_progress(tmp_path / "run.log", 10, launcher)
    router.kill()
    router.wait(timeout=10)
    time.sleep(3.0)
    topology.start("ship2", _router_args(tmp_path / "certs"), tmp_path / "ship2-again.log", ENV)
    assert launcher.wait(timeout=120) == 3, (tmp_path / "run.log").read_text()  # degraded: vehicles were lost
    summary = _summary(tmp_path)
    assert summary["outcome"] == "degraded" and summary["sim_time_s"] == 18
    assert summary["lost"] == {"auv1": 1, "auv2": 1}  # the two behind ship2, and they alone
    rejoined = {e["id"] for e in summary["events"] if e["what"] == "rejoined"}
    assert rejoined == {"auv1", "auv2"}, summary["events"]
    for vid in IDS:  # a state at every tick, the leader's through the outage
        times = logged_states(tmp_path / "run" / "run.mcap", "case1", vid)[0]
        assert np.array_equal(times, np.arange(len(times), dtype=float)) and len(times) >= 18, vid
