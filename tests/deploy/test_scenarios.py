"""Every scenario in deploy/scenarios loads and flies (a shortened run; the full runs: fleet run + fleet report)."""

from __future__ import annotations

import numpy as np
import pytest

from fleet import resources
from fleet.simulation import Simulation
from vehicles.scenario import load_scenario_file

SCENARIOS = list(resources.scenarios().values())
SHORT_S = 60.0


def test_the_paper_cases_are_all_there():
    names = {p.stem for p in SCENARIOS}
    for n in range(1, 6):
        assert {f"case{n}", f"case{n}-paper-speed"} <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_flies_within_its_actuator_limits(path):
    scenario, text = load_scenario_file(path)
    if scenario.followers:  # an excitation alone flies in a pool's still water
        assert scenario.environment.current.speed > 0, "every formation has a current on"
    log = Simulation(scenario).run(SHORT_S)
    for spec in scenario.vehicles:
        states = log.states(spec.id)
        commands = np.array(log.vehicles[spec.id].commands)
        assert np.all(np.isfinite(states))
        assert np.all(commands >= spec.model.input_lower - 1e-9) and np.all(commands <= spec.model.input_upper + 1e-9)
        start = spec.model.command_holding(spec.x0[spec.model.actuator_slice])
        steps = np.abs(np.diff(np.vstack([start, commands]), axis=0))
        assert np.all(steps <= spec.model.input_rate * scenario.ts + 1e-6)
        assert set(log.vehicles[spec.id].status) <= {"solved"}, spec.id
