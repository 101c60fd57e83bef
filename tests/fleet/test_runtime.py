"""The paper's case 1 end to end: real OS processes, a real router on loopback, the MCAP file read back."""

from __future__ import annotations

import json
import math

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from fleet.mcaplog import read_topic
from tests.fleet.runs import CASE1, logged_states, run_fleet
from fleet.cases import case1_parts
from vehicles.formation import FormationSchedule
from vehicles.metrics import formation_errors, steady_state_error
from vehicles.scenario import load_scenario_file
from fleet.simulation import Simulation


@pytest.fixture(scope="module")
def case1_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("case1")
    done = run_fleet(out)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def in_process():
    scenario, _ = load_scenario_file(CASE1)
    return Simulation(scenario).run()


def test_followers_track_case1_within_ten_centimetres_from_the_log(case1_run):
    mcap = case1_run / "run.mcap"
    formation = read_topic(mcap, "fleet/case1/formation")
    assert formation and formation[0]["phases"][0]["offsets"]["auv1"] == [-10.0, 10.0, 0.0]
    schedule = FormationSchedule.from_dict(formation[-1])
    times, leader = logged_states(mcap, "case1", "auv0")
    assert times[-1] == 800.0
    for vid in ("auv1", "auv2"):
        _, follower = logged_states(mcap, "case1", vid)
        errors = formation_errors(times, leader[:, 0:6], follower[:, 0:6], schedule, vid)
        for part, start, end in case1_parts():
            assert np.all(steady_state_error(times, errors, start, end) <= 0.1), (vid, part)


def test_lockstep_run_equals_the_in_process_simulation(case1_run, in_process):
    for vid in ("auv0", "auv1", "auv2"):
        _, states = logged_states(case1_run / "run.mcap", "case1", vid)
        expected = in_process.states(vid)
        assert states.shape == expected.shape
        assert np.max(np.abs(states - expected)) <= 1e-9


def test_every_json_message_validates_against_its_channel_schema(case1_run):
    validators: dict[int, jsonschema.protocols.Validator] = {}
    topics: set[str] = set()
    with open(case1_run / "run.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            if schema.id not in validators:
                body = json.loads(schema.data)
                validators[schema.id] = jsonschema.Draft202012Validator(body)
            validators[schema.id].validate(json.loads(message.data))
            topics.add(channel.topic)
    expected = {"/tf", "/scene", "fleet/case1/formation", "fleet/case1/clock"}
    for vid in ("auv0", "auv1", "auv2"):
        expected |= {f"fleet/case1/auv/{vid}/{kind}" for kind in ("state", "plan", "cmd", "status")}
    assert expected <= topics


def test_the_log_holds_the_scenario_and_the_summary(case1_run):
    with open(case1_run / "run.mcap", "rb") as f:
        reader = make_reader(f)
        attachments = list(reader.iter_attachments())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert attachments[0].name == "scenario.toml" and attachments[0].data == CASE1.read_bytes()
    assert metadata["summary"]["outcome"] == "completed"
    summary = json.loads((case1_run / "summary.json").read_text())
    assert summary["outcome"] == "completed" and summary["ticks"] == 800 and summary["rejected_total"] == 0
    status = read_topic(case1_run / "run.mcap", "fleet/case1/auv/auv1/status")
    assert len(status) == 800 and all(math.isfinite(s["solve_ms"]) and s["solve_ms"] > 0 for s in status)
    assert summary["vehicles"]["auv1"]["status"] == {"solved": 800}


def test_vehicles_started_as_fresh_interpreters_fly_the_same(tmp_path, in_process):
    done = run_fleet(tmp_path, "--spawn", "exec", "--duration", "40")
    assert done.returncode == 0, done.stderr
    for vid in ("auv0", "auv1", "auv2"):
        _, states = logged_states(tmp_path / "run.mcap", "case1", vid)
        assert np.max(np.abs(states - in_process.states(vid)[: len(states)])) <= 1e-9


def test_plans_sent_only_when_they_change_give_the_in_process_run(tmp_path):
    """Followers that send their plans only when they have moved (vehicles/plan_policy.py): every vehicle still
    uses the plan the in-process run uses, because the clock names it (clock.plans), so the two runs agree."""
    text = CASE1.read_text().replace("duration = 800.0", "duration = 150.0") + "\n[plans]\ntolerance_m = 0.05\n"
    scenario_file = tmp_path / "sparse.toml"
    scenario_file.write_text(text)
    done = run_fleet(tmp_path / "run", scenario=scenario_file)
    assert done.returncode == 0, done.stderr
    mcap = tmp_path / "run" / "run.mcap"
    scenario, _ = load_scenario_file(scenario_file)
    expected = Simulation(scenario).run()
    for vid in ("auv0", "auv1", "auv2"):
        _, states = logged_states(mcap, "case1", vid)
        assert np.max(np.abs(states - expected.states(vid))) <= 1e-9
        sent = [msg["k"] for msg in read_topic(mcap, f"fleet/case1/auv/{vid}/plan")]
        assert sent == expected.vehicles[vid].plan_ticks
    assert len(sent) < 100  # most of the followers' plans stayed home
    clocks = [clock for clock in read_topic(mcap, "fleet/case1/clock") if not clock.get("stop")]
    assert [clock["k"] for clock in clocks] == list(range(150))
    ids = clocks[0]["ids"]
    for clock in clocks:  # the plan each vehicle is to use: the newest it had sent by then
        for vid, k in zip(ids, clock["plans"]):
            ticks = expected.vehicles[vid].plan_ticks
            assert k == max(p for p in ticks if p <= clock["k"]), (clock["k"], vid)


def test_a_scenario_that_names_its_clock_runs_on_it_unless_the_command_line_says_otherwise(tmp_path):
    text = 'clock = "realtime"\n' + CASE1.read_text()  # a top-level key: before the first table
    scenario_file = tmp_path / "realtime.toml"
    scenario_file.write_text(text.replace("duration = 800.0", "duration = 3.0"))
    for args, clock in (((), "realtime"), (("--clock", "lockstep"), "lockstep")):
        done = run_fleet(tmp_path / clock, *args, scenario=scenario_file)
        assert done.returncode == 0, done.stderr
        assert json.loads((tmp_path / clock / "summary.json").read_text())["clock"] == clock


def test_a_plant_that_cannot_step_stops_the_in_process_run_naming_it():
    from fleet.simulation import SimulationError
    from tests.fleet.nodes.test_vehicle import FailingLink

    scenario, _ = load_scenario_file(CASE1)
    sim = Simulation(scenario)
    sim.nodes["auv2"].backend = FailingLink(scenario.vehicle("auv2").x0)
    with pytest.raises(SimulationError, match="auv2: tick 0: its plant could not step"):
        sim.step()


def test_a_run_in_which_a_follower_could_not_hold_its_slot_says_degraded(tmp_path):
    strict = "[vehicles.monitor]\nerror_m = 0.5\nerror_s = 1.0\nstuck_s = 1.0\nclosing_mps = 100.0\n"
    text = CASE1.read_text().replace("duration = 800.0", "duration = 20.0")
    text = text.replace('actuators = [896.0, 0.0, 0.0]\n[vehicles.mpc.limits]',
                        'actuators = [896.0, 0.0, 0.0]\n' + strict + '[vehicles.mpc.limits]')  # auv2: from 20 m
    scenario_file = tmp_path / "strict.toml"
    scenario_file.write_text(text)
    done = run_fleet(tmp_path / "run", scenario=scenario_file)
    assert done.returncode == 3, done.stderr
    assert "DEGRADED" in done.stderr and "auv2" in done.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["outcome"] == "degraded" and summary["not_nominal"] == ["auv2"]
    health = summary["vehicles"]["auv2"]["health_s"]
    assert health["degraded"] > 10 and sum(health.values()) == 20.0
    assert summary["vehicles"]["auv1"]["health_s"] == {"nominal": 20.0, "degraded": 0.0, "safe": 0.0}
    logged = read_topic(tmp_path / "run" / "run.mcap", f"fleet/{load_scenario_file(scenario_file)[0].fleet}"
                                                       "/auv/auv2/health")
    assert {m["mode"] for m in logged} == {"nominal", "degraded"} and ["off_slot"] in [m["causes"] for m in logged]
