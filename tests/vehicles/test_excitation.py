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


def test_rounds_fly_the_axes_blocks_over_again():
    model = get_model("bluerov2")
    once = build_program(ExcitationConfig(levels=[0.5, 1.0]), model)
    twice = build_program(ExcitationConfig(levels=[0.5, 1.0], rounds=2), model)
    assert [b.axis for b in twice.blocks] == [0, 1, 2, 3, 0, 1, 2, 3]
    assert twice.duration == pytest.approx(2 * once.duration)
    first, again = twice.blocks[0], twice.blocks[4]
    assert again.start == pytest.approx(once.duration) and again.amplitude == first.amplitude
    for s in np.arange(0.0, once.blocks[1].start, 0.5):
        assert twice.signal(again, again.start + s) == twice.signal(first, first.start + s)


def test_the_holds_keep_heading_and_depth_and_the_speeds_stay_within_the_limits():
    _, t, x, u = excitation_run(levels=[0.5, 1.0], step_s=6.0, sweep_s=20.0, rounds=1)
    assert np.max(np.abs(x[:, 6:9])) <= 0.5 + 1e-6 and np.max(np.abs(x[:, 11])) <= math.radians(30.0) + 1e-6
    sway_and_heave = (t >= 68) & (t < 204)  # the blocks after surge: heading held
    assert np.max(np.abs(x[sway_and_heave, 5] - x[sway_and_heave, 5][0])) < math.radians(1.0)
    assert np.ptp(x[t < 204 - 68, 2]) < 0.05  # depth held through surge and sway
    assert np.max(np.abs(u[:, 0:3])) <= 40.0 + 1e-9


def test_a_vehicle_that_starts_at_the_surface_goes_down_to_the_stated_depth_and_is_held_there():
    data = tomllib.loads(EXCITATION.read_text())
    vehicle = data["vehicles"][0]
    vehicle["eta"][2] = 0.0
    vehicle["excitation"].update(axes=["surge", "sway"], levels=[1.0], sweep_s=0.0, rounds=1, depth_m=2.0,
                                 rest_s=40.0)
    data["duration"] = 150.0
    log = Simulation(load_scenario(data, "surface")).run()
    depth = log.states("rov")[:, 2]
    assert depth[0] == 0.0 and abs(depth[40] - 2.0) < 0.1  # down in the rest before surge
    assert np.max(np.abs(depth[40:] - 2.0)) < 0.1


def test_a_vehicle_faster_than_its_model_is_cut_at_the_speed_limit():
    """Twice the thrust: the model's amplitude drives it to 0.71 m/s within the first period of the first step
    (its time constant there is 0.1 s); the demand is then zero for the rest of the step, the status says so, and
    the next step is flown whole at the demand quadratic drag says holds the limit, less a margin."""
    data = tomllib.loads(EXCITATION.read_text())
    vehicle = data["vehicles"][0]
    vehicle["excitation"].update(axes=["surge"], levels=[1.0], sweep_s=0.0, step_s=20.0, rounds=1)
    vehicle["plant"] = {"thrust": 2.0}
    data["duration"] = 90.0
    log = Simulation(load_scenario(data, "fast")).run()
    x, u = log.states("rov"), np.array(log.vehicles["rov"].commands)
    assert log.vehicles["rov"].status.count("speed_limit") == 1
    assert np.sum(np.abs(x[:, 6]) > 0.5) == 1
    forward, backward = u[10:30, 0], u[50:70, 0]  # after 10 s at rest: 20 s forward, 20 at rest, 20 back
    assert forward[0] == 40.0 and np.all(forward[1:] == 0.0)
    assert np.all(backward == pytest.approx(-40.0 * (0.5 / np.max(np.abs(x[:, 6]))) ** 2 * 0.9))
    assert 0.45 < np.max(np.abs(x[50:72, 6])) < 0.5


def test_bad_tables_are_refused_naming_the_field():
    data = tomllib.loads(EXCITATION.read_text())
    data["vehicles"][0]["excitation"]["levels"] = [0.5, 1.5]
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.excitation\.levels\[1\]: expected <= 1"):
        load_scenario(data, "bad")
    data = tomllib.loads(EXCITATION.read_text())
    data["vehicles"][0]["excitation"]["rounds"] = 5
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.excitation\.rounds: expected <= 4"):
        load_scenario(data, "bad")
    data = tomllib.loads(EXCITATION.read_text())
    data["duration"] = 100.0
    with pytest.raises(ScenarioError, match="duration: expected at least the excitation program of rov"):
        load_scenario(data, "short")
    data = tomllib.loads(EXCITATION.read_text())
    data["vehicles"][0]["model"] = "remus100"
    with pytest.raises(ScenarioError, match=r"vehicles\[0\]\.excitation: excitation: a bluerov2's program"):
        load_scenario(data, "remus")
