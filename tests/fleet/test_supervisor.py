"""The supervisor's own checks on what it sends, on a real router session."""

import numpy as np
import pytest

from fleet.session import free_loopback_endpoint, open_session, router_config
from fleet.supervisor import FleetError, Supervisor
from tests.fleet.runs import CASE1
from vehicles.scenario import load_scenario


def test_an_environment_beyond_what_a_clock_may_carry_fails_the_run_naming_the_tick(tmp_path):
    import tomllib

    from dataclasses import replace

    from vehicles.environment import Current, Environment
    from vehicles.scenario import ScenarioError

    raw = tomllib.loads(CASE1.read_text())
    raw["environment"]["current"]["speed"] = 25.0  # m/s: no sea runs this fast
    with pytest.raises(ScenarioError, match="environment.current: expected a current of at most 10"):
        load_scenario(raw, "fast current")  # the reader refuses it before anything starts
    # and should such a scenario reach a supervisor (built in code, or by another build), the clock refuses it
    scenario = load_scenario(tomllib.loads(CASE1.read_text()), "case1")
    scenario = replace(scenario, environment=Environment(Current(25.0, 90.0), scenario.environment.proximity))
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session)
        try:
            supervisor.states = {v.id: {"eta": np.asarray(v.x0[0:6]), "k": 0} for v in scenario.vehicles}
            with pytest.raises(FleetError, match="tick 3: the environment cannot be sent.*beyond the physical limit"):
                supervisor._step_out(3)
        finally:
            supervisor.close()


def test_a_message_dated_absurdly_far_ahead_is_logged_when_it_came_and_the_log_stays_readable(tmp_path):
    from fleet import keys
    from fleet.messages import decode, encode
    from fleet.mcaplog import read_topic

    scenario = load_scenario(__import__("tomllib").loads(CASE1.read_text()), "case1")
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session)
        try:
            for k, t in ((5, 1e11), (6, 6.0)):  # 1e11 s is past what MCAP's nanoseconds can hold
                msg = decode(encode("cmd", id="auv1", k=k, t=t, u=[500.0, 0.0, 0.0]), "cmd")
                supervisor._account_and_log(keys.cmd(scenario.fleet, "auv1"), msg, 5.0)
        finally:
            supervisor.close()
    logged = read_topic(tmp_path / "run.mcap", keys.cmd(scenario.fleet, "auv1"))
    assert [m["k"] for m in logged] == [5, 6] and supervisor.rejects.total == 0


def test_oversized_payloads_are_refused_before_they_are_held(tmp_path):
    from fleet import keys
    from fleet.messages import MAX_PAYLOAD

    scenario = load_scenario(__import__("tomllib").loads(CASE1.read_text()), "case1")
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session)
        try:
            for _ in range(5):
                supervisor._take(keys.status(scenario.fleet, "auv1"), b"x" * (MAX_PAYLOAD + 1))
            assert not supervisor._backlog and supervisor._backlog_bytes == 0
            assert supervisor.rejects.as_dict() == {"status": {"too_large": 5}}
        finally:
            supervisor.close()
