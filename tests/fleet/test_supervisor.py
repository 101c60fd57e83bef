"""The supervisor's own checks on what it sends, on a real router session."""

import numpy as np
import pytest

from fleet.session import free_loopback_endpoint, open_session, router_config
from fleet.supervisor import FleetError, Supervisor
from tests.fleet.runs import CASE1
from vehicles.scenario import load_scenario


def test_an_environment_beyond_what_a_clock_may_carry_fails_the_run_naming_the_tick(tmp_path):
    import tomllib

    raw = tomllib.loads(CASE1.read_text())
    raw["environment"]["current"]["speed"] = 25.0  # m/s: no sea runs this fast
    scenario = load_scenario(raw, "fast current")
    with open_session(router_config(free_loopback_endpoint()), "router") as session:
        supervisor = Supervisor(scenario, None, tmp_path, session)
        try:
            supervisor.states = {v.id: {"eta": np.asarray(v.x0[0:6]), "k": 0} for v in scenario.vehicles}
            with pytest.raises(FleetError, match="tick 3: the environment cannot be sent.*beyond the physical limit"):
                supervisor._step_out(3)
        finally:
            supervisor.close()
