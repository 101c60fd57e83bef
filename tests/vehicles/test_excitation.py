"""The excitation program (vehicles/control/excitation.py): its blocks, its force limits at load and its speed
limit in flight, flown in process."""

import math
import tomllib

import numpy as np
import pytest

from fleet.simulation import Simulation
from tests.vehicles.test_identification import EXCITATION, excitation_run
from vehicles.control.excitation import ExcitationConfig, build_program
from vehicles.models import get_model
from vehicles.scenario import ScenarioError, load_scenario


def test_each_axis_in_turn_within_the_stated_force_limits():
    model = get_model("bluerov2")
    program = build_program(ExcitationConfig(), model)
    assert [b.axis for b in program.blocks] == [0, 1, 2, 3]
    assert all(b.amplitude <= 40.0 for b in program.blocks[:3]) and program.blocks[3].amplitude <= 5.0
    # yaw: the moment that holds 30 deg/s by the model's damping (1.5 N m s^2/rad^2), well below the 5 N m stated
    assert program.blocks[3].amplitude == pytest.approx(1.5 * math.radians(30.0) ** 2)
    c = program.config
    block = program.blocks[0]
    assert program.signal(block, 0.0) is None  # at rest first
    assert program.signal(block, c.rest_s + 0.5) == pytest.approx(c.levels[0] * block.amplitude)
    assert program.signal(block, c.rest_s + c.step_s + 0.5) == 0.0
    assert program.signal(block, c.rest_s + 2 * c.step_s + 0.5) == pytest.approx(-c.levels[0] * block.amplitude)


def test_the_holds_keep_heading_and_depth_and_the_speeds_stay_within_the_limits():
    _, t, x, u = excitation_run(levels=[0.5, 1.0], step_s=6.0, sweep_s=20.0)
    assert np.max(np.abs(x[:, 6:9])) <= 0.5 + 1e-6 and np.max(np.abs(x[:, 11])) <= math.radians(30.0) + 1e-6
    sway_and_heave = (t >= 68) & (t < 204)  # the blocks after surge: heading held
    assert np.max(np.abs(x[sway_and_heave, 5] - x[sway_and_heave, 5][0])) < math.radians(1.0)
    assert np.ptp(x[t < 204 - 68, 2]) < 0.05  # depth held through surge and sway
    assert np.max(np.abs(u[:, 0:3])) <= 40.0 + 1e-9


def test_a_vehicle_faster_than_its_model_is_cut_at_the_speed_limit():
    """Twice the thrust: the model's amplitude drives it to 0.71 m/s within the first period of a step (its
    time constant there is 0.1 s); the demand is then zero for the rest of the step, and the status says so."""
    data = tomllib.loads(EXCITATION.read_text())
    vehicle = data["vehicles"][0]
    vehicle["excitation"].update(axes=["surge"], levels=[1.0], sweep_s=0.0, step_s=20.0)
    vehicle["plant"] = {"thrust": 2.0}
    data["duration"] = 90.0
    log = Simulation(load_scenario(data, "fast")).run()
    x, u = log.states("rov"), np.array(log.vehicles["rov"].commands)
    assert log.vehicles["rov"].status.count("speed_limit") == 2  # one period in each of the two steps
    assert np.sum(np.abs(x[:, 6]) > 0.5) == 2
    assert np.sum(np.abs(u[:, 0]) > 0) == 2  # each step's demand: its first period only


def test_bad_tables_are_refused_naming_the_field():
    data = tomllib.loads(EXCITATION.read_text())
    data["vehicles"][0]["excitation"]["levels"] = [0.5, 1.5]
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.excitation\.levels\[1\]: expected <= 1"):
        load_scenario(data, "bad")
    data = tomllib.loads(EXCITATION.read_text())
    data["duration"] = 100.0
    with pytest.raises(ScenarioError, match="duration: expected at least the excitation program of rov"):
        load_scenario(data, "short")
    data = tomllib.loads(EXCITATION.read_text())
    data["vehicles"][0]["model"] = "remus100"
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.excitation: excitation: a bluerov2's program"):
        load_scenario(data, "remus")
