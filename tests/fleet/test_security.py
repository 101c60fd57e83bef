"""The default profile: who may connect and what each identity may say, proved on real routers and a real fleet.

Attacks come with the credentials an attacker would hold (none, a vehicle's, the operator's, all from the run's
OUT/credentials/): each is refused and the fleet flies exactly as a clean one."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from fleet.messages import VERSION
from fleet.profile import client_parts, run_profile
from fleet.security import (
    OPERATOR,
    SUPERVISOR,
    SecurityError,
    acl,
    identities,
    is_loopback,
    load_credentials,
    new_credentials,
    router_usrpwd,
    vehicle_identity,
    write_credentials,
)
from fleet.session import client_config, free_loopback_endpoint, router_config
from fleet.simulation import Simulation
from tests.fleet.runs import CASE1, logged_states, start_fleet, wait_for
from vehicles.scenario import load_scenario_file

IDS = ["auv0", "auv1", "auv2"]
F = "fleet/case1"


def _quick(conf: zenoh.Config) -> zenoh.Config:
    conf.insert_json5("connect/timeout_ms", "2000")  # a refused login fails the open in 2 s, not never
    return conf


def test_loopback_is_told_from_the_rest():
    assert is_loopback("tcp/127.0.0.1:7447") and is_loopback("tls/[::1]:7447") and is_loopback("tcp/localhost:1")
    assert not is_loopback("tcp/10.0.0.1:7447") and not is_loopback("tls/0.0.0.0:7447") and not is_loopback("x")


def test_a_profile_beyond_loopback_needs_certificates_and_tls(tmp_path):
    with pytest.raises(SecurityError, match="beyond loopback needs TLS with client certificates"):
        run_profile(IDS, "auv0", "case1", ["tcp/10.0.0.1:7447"], tmp_path / "c")
    assert not (tmp_path / "c").exists()  # nothing written for a profile refused
    with pytest.raises(SecurityError, match="every endpoint is tls/"):
        run_profile(IDS, "auv0", "case1", ["tcp/10.0.0.1:7447"], tmp_path / "c", certs_dir=tmp_path)
    with pytest.raises(SecurityError, match="give one of --credentials"):
        client_parts(None, None, OPERATOR, False)
    bad = tmp_path / "bad.json"
    bad.write_text('{"user": "a:b", "password": "x"}')
    with pytest.raises(SecurityError, match="no ':' in the user"):
        load_credentials(bad)
    assert run_profile(IDS, "auv0", "case1", ["tcp/10.0.0.1:7447"], tmp_path, insecure=True).summary() == {
        "profile": "insecure", "authentication": "none", "access_control": False}


def test_the_policy_denies_by_default_and_names_every_identity():
    policy = acl("case1", IDS, "auv0")
    assert policy["default_permission"] == "deny" and policy["enabled"]
    assert sorted(s["usernames"][0] for s in policy["subjects"]) == sorted(identities(IDS))
    sends = {r["id"]: r["key_exprs"] for r in policy["rules"] if r["id"].endswith("-send")}
    assert sends["vehicle-auv0-send"] == [f"{F}/auv/auv0/*", f"{F}/formation"]  # the leader alone the formation
    assert sends["vehicle-auv1-send"] == [f"{F}/auv/auv1/*"]
    assert sends["supervisor-send"] == [f"{F}/clock", f"{F}/control", f"{F}/heartbeat"]
    assert sends["operator-send"] == [f"{F}/formation/request"]
    with pytest.raises(ValueError, match="leader"):
        acl("case1", IDS, "auv9")


class Router:
    """A router with the default profile's login and policy for case 1, and a listener on it as the supervisor."""

    def __init__(self, folder: Path) -> None:
        self.endpoint = free_loopback_endpoint()
        self.creds = new_credentials(identities(IDS))
        dictionary = write_credentials(folder, self.creds)
        extra = {**router_usrpwd(dictionary, self.creds[SUPERVISOR]), "access_control": acl("case1", IDS, "auv0")}
        self.session = zenoh.open(router_config(self.endpoint, extra))
        self.heard: list[str] = []
        self.session.declare_subscriber(f"{F}/**", lambda s: self.heard.append(str(s.key_expr)))

    def client(self, name: str | None, password: str | None = None) -> zenoh.Session:
        extra = {} if name is None else new_credentials([name])[name].client() if password == "wrong" \
            else self.creds[name].client()
        return zenoh.open(_quick(client_config(self.endpoint, extra)))


def test_no_login_or_a_wrong_password_cannot_open_a_session(tmp_path):
    router = Router(tmp_path)
    try:
        for who, password in ((None, None), (vehicle_identity("auv1"), "wrong")):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                router.client(who, password)
        router.client(OPERATOR).close()  # the right login opens
    finally:
        router.session.close()


def test_each_identity_puts_only_its_own_keys_and_hears_only_what_it_reads(tmp_path):
    router = Router(tmp_path)
    try:
        auv2, operator = router.client(vehicle_identity("auv2")), router.client(OPERATOR)
        # listeners of their own (a session hears its own puts in itself, which no router sees)
        ears = {"auv2": router.client(vehicle_identity("auv2")), "operator": router.client(OPERATOR)}
        heard_by: dict[str, list[str]] = {"auv2": [], "operator": []}
        for name, s in ears.items():
            s.declare_subscriber(f"{F}/**", lambda sample, n=name: heard_by[n].append(str(sample.key_expr)))
        ears["auv2"].declare_subscriber(f"{F}/auv/auv1/tick", lambda sample: heard_by["auv2"].append("direct"))
        ears["auv2"].declare_subscriber(f"{F}/clock", lambda sample: heard_by["auv2"].append("clock"))
        time.sleep(0.5)
        forged = ([f"{F}/auv/auv1/{k}" for k in ("state", "plan", "tick")]
                  + [f"{F}/formation", f"{F}/clock", f"{F}/control", f"{F}/heartbeat", f"{F}/formation/request"])
        for key in forged:
            auv2.put(key, b"forged")
        for key in forged[:-1] + [f"{F}/auv/auv2/tick"]:
            operator.put(key, b"forged")
        auv2.put(f"{F}/auv/auv2/tick", b"own")
        operator.put(f"{F}/formation/request", b"own")
        router.session.put(f"{F}/clock", b"clock")
        router.session.put(f"{F}/auv/auv1/tick", b"tick")  # another vehicle's tick: not for auv2 to hear
        time.sleep(0.7)
        assert sorted(router.heard) == sorted([f"{F}/auv/auv2/tick", f"{F}/formation/request", f"{F}/clock",
                                               f"{F}/auv/auv1/tick"])
        # the router sends it only what it reads (the clock, then heard by each of its subscribers that matches):
        # not another vehicle's tick
        assert sorted(heard_by["auv2"]) == ["clock", f"{F}/clock"]
        assert heard_by["operator"] == []
    finally:
        router.session.close()


def _attack(endpoint: str, creds: Path, done: threading.Event, report: dict) -> None:
    """Every forgery and replay an insider with a vehicle's or the operator's login can try, while the fleet runs."""
    auv2 = zenoh.open(_quick(client_config(endpoint, load_credentials(creds / "vehicle-auv2.json").client())))
    operator = zenoh.open(_quick(client_config(endpoint, load_credentials(creds / "operator.json").client())))
    try:
        report["no_login"] = "connected"
        try:
            zenoh.open(_quick(client_config(endpoint))).close()
        except zenoh.ZError:
            report["no_login"] = "refused"
        captured: dict[str, list[bytes]] = {"own_plan": [], "clock": []}
        auv2.declare_subscriber(f"{F}/auv/auv2/plan", lambda s: captured["own_plan"].append(s.payload.to_bytes()))
        auv2.declare_subscriber(f"{F}/clock", lambda s: captured["clock"].append(s.payload.to_bytes()))
        wait_for(lambda: len(captured["own_plan"]) >= 3 and len(captured["clock"]) >= 3, 60, "traffic to replay")
        state = {"v": VERSION, "kind": "state", "id": "auv1", "k": 5, "t": 5.0, "eta": [50.0] + [0.0] * 5,
                 "nu": [0.0] * 6, "act": [0.0] * 3}
        stop = msgpack.packb({"v": VERSION, "kind": "clock", "k": 0, "t": 0.0, "stop": True})
        control = msgpack.packb({"v": VERSION, "kind": "control", "command": "stop"})
        formation = msgpack.packb({"v": VERSION, "kind": "formation", "seq": 1, "transition": "instant",
                                   "blend_time": 1.0, "phases": [{"t": 0.0, "offsets": {"auv1": [0.0, 50.0, 0.0],
                                                                                         "auv2": [0.0, -50.0, 0.0]}}]})
        forged = {f"{F}/auv/auv1/state": msgpack.packb(state), f"{F}/auv/auv1/plan": captured["own_plan"][0],
                  f"{F}/auv/auv1/tick": msgpack.packb({"v": VERSION, "kind": "tick", "id": "auv1",
                                                       "parts": {"state": state}}),
                  f"{F}/formation": formation, f"{F}/clock": stop, f"{F}/control": control}
        rounds = 0
        while not done.is_set() and rounds < 20:
            for key, payload in forged.items():
                auv2.put(key, payload)
                operator.put(key, payload)
            for payload in captured["clock"][:3]:  # replayed clocks, with either login
                auv2.put(f"{F}/clock", payload)
                operator.put(f"{F}/clock", payload)
            for payload in captured["own_plan"][:3]:  # its own plans again: allowed on its key, refused by order
                auv2.put(f"{F}/auv/auv2/plan", payload)
            rounds += 1
            time.sleep(0.05)
        report["rounds"] = rounds
    finally:
        auv2.close()
        operator.close()


def test_forgeries_and_replays_with_stolen_logins_change_nothing(tmp_path):
    duration = 800
    proc, endpoint = start_fleet(tmp_path, "--duration", str(duration))
    report: dict = {}
    done = threading.Event()
    try:
        wait_for(lambda: (tmp_path / "credentials" / "operator.json").exists()
                 and (tmp_path / "run.mcap").exists(), 60, "the fleet")
        attacker = threading.Thread(target=_attack, args=(endpoint, tmp_path / "credentials", done, report))
        attacker.start()
        _, stderr = proc.communicate(timeout=300)
    finally:
        done.set()
        proc.kill()
    attacker.join(60)
    assert proc.returncode == 0, stderr
    assert report["no_login"] == "refused" and report["rounds"] >= 3, report
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["security"]["profile"] == "password" and summary["security"]["access_control"]
    # the replayed own plans came through the access control and were refused by their order, nothing else came
    assert set(summary["rejected"]) == {"plan"} and summary["rejected_total"] >= 3, summary["rejected"]
    assert summary["lost"] == {} and summary["events"] == []
    scenario, _ = load_scenario_file(CASE1)
    clean = Simulation(scenario).run(duration)
    for vid in IDS:
        _, logged = logged_states(tmp_path / "run.mcap", "case1", vid)
        assert np.max(np.abs(logged - clean.states(vid))) <= 1e-9, vid
