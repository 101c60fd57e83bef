"""Identification (vehicles/identification.py) on logs of the excitation program (vehicles/control/excitation.py)
flown in process: the fit finds the plant's own parameters, from its truth and from a navigation estimate."""

import tomllib

import msgspec
import numpy as np
import pytest

from fleet import resources
from fleet.simulation import Simulation
from vehicles.identification import AXES, IdentificationError, Series, fit, true_axes
from vehicles.models.bluerov2 import BlueROV2Params
from vehicles.navigation import NavigationConfig
from vehicles.navigation.navigator import Navigator
from vehicles.scenario import load_scenario
from vehicles.schema import decode

EXCITATION = resources.scenario("excitation-bluerov2")
REALISTIC = resources.scenario("case1-realistic")
SPEED = 0.5  # m/s (yaw: rad/s): the excitation's limit, where a damping term's share is judged


def excitation_run(plant=None, **excitation):
    """The shipped excitation scenario flown in process (its program changed by ``excitation``): the scenario
    and its log's times, full states and commands (one row per state, the last one zero)."""
    data = tomllib.loads(EXCITATION.read_text())
    vehicle = data["vehicles"][0]
    vehicle["excitation"].update(excitation)
    if plant:
        vehicle["plant"] = plant
    data["duration"] = 1e4
    length = load_scenario(data, "excitation").vehicles[0].excitation.duration
    data["duration"] = float(np.ceil(length))
    scenario = load_scenario(data, "excitation")
    log = Simulation(scenario).run()
    u = np.vstack([np.array(log.vehicles["rov"].commands), np.zeros((1, 4))])
    return scenario, log.times, log.states("rov"), u


def errors(result, truth):
    """Each parameter's relative error; a parameter whose true value is zero by its force at SPEED against the
    axis's whole damping there."""
    out = {}
    for a in result.axes:
        total = truth[f"{a.name}.linear_damping"] * SPEED + truth[f"{a.name}.quadratic_damping"] * SPEED ** 2
        for key, power in (("inertia", 0), ("linear_damping", 1), ("quadratic_damping", 2)):
            true, got = truth[f"{a.name}.{key}"], getattr(a, key)
            out[f"{a.name}.{key}"] = abs(got - true) / true if true else abs(got - true) * SPEED ** power / total
    return out


def test_a_mismatched_plant_is_found_within_5_percent_from_its_truth():
    """A plant off its model in every factor (less drag, more thrust, lighter, less added mass): the fit on its
    true states finds its own numbers per unit of demand, and R-squared near one on every axis."""
    factors = {"drag": 0.6, "thrust": 1.3, "mass": 0.8, "added_mass": 0.5}
    scenario, t, x, u = excitation_run(factors, levels=[0.2, 0.5, 1.0], step_s=6.0, sweep_s=20.0, rounds=1)
    result = fit(Series(t, x[:, 0:6], x[:, 6:12], u), scenario.ts)
    truth = true_axes(BlueROV2Params(), **factors)
    worst = errors(result, truth)
    assert max(worst.values()) < 0.05, worst
    assert abs(result.buoyancy_n) < 0.05
    assert all(a.r2 > 0.999 and a.dead_zone < 0.05 for a in result.axes)
    nominal = true_axes(BlueROV2Params())
    assert result.inertia_ratio == pytest.approx([nominal[f"{a}.inertia"] / truth[f"{a}.inertia"] for a in AXES],
                                                 rel=0.05)


def test_the_shipped_program_gives_every_parameter_within_15_percent_through_navigation_noise():
    """The shipped program (two rounds, 2608 s) on the nominal plant, fitted on what a real vehicle logs: the
    estimate of case1-realistic's navigation (DVL 0.02 m/s and a 0.3 % scale error, AHRS rates 0.05 deg/s; no
    fixes, which change the position only). Seed 20 gives 13.5 %, seeds 1 to 20 2.4 to 13.5 %
    (docs/identification.md)."""
    scenario, t, x, u = excitation_run()
    table = tomllib.loads(REALISTIC.read_text())["vehicles"][1]["navigation"]
    config = msgspec.structs.replace(decode({**table, "seed": 20}, NavigationConfig), relative_fix=None)
    nav = Navigator(config, scenario.vehicles[0].model, x[0], 0.0)
    estimate = np.array([nav.estimate.x] + [nav.update(tk, xk).x for tk, xk in zip(t[1:], x[1:])])
    assert np.std(estimate[:, 6] - x[:, 6]) > 0.015  # the noise is there
    result = fit(Series(t, estimate[:, 0:6], estimate[:, 6:12], u), scenario.ts)
    worst = errors(result, true_axes(BlueROV2Params()))
    assert max(worst.values()) < 0.15, worst
    for a in result.axes:  # the residual is the noise's, and the standard errors say how far to trust each number
        assert a.rms < (0.03 if a.name != "yaw" else 0.003)
        assert all(np.isfinite(a.stderr)) and a.stderr[0] < 0.1 * a.inertia


def test_a_log_too_short_or_not_finite_is_refused():
    t = np.arange(10.0)
    with pytest.raises(IdentificationError, match="at least 20"):
        fit(Series(t, np.zeros((10, 6)), np.zeros((10, 6)), np.zeros((10, 4))), 1.0)
    with pytest.raises(IdentificationError, match="expected t"):
        fit(Series(t, np.zeros((10, 6)), np.zeros((10, 6)), np.zeros((10, 3))), 1.0)
    nu = np.zeros((40, 6))
    nu[::2] = np.nan  # no two finite states in a row
    with pytest.raises(IdentificationError, match="0 periods"):
        fit(Series(np.arange(40.0), np.zeros((40, 6)), nu, np.zeros((40, 4))), 1.0)


def test_an_axis_the_excitation_did_not_move_is_refused_naming_it():
    """A log that leaves yaw still (a moment inside a real vehicle's thruster dead band looks like this) cannot
    identify yaw: a clear error naming the axis, not a diverging fit."""
    scenario, t, x, u = excitation_run(axes=["surge", "sway", "heave"], levels=[0.3, 1.0], step_s=6.0,
                                       sweep_s=20.0, rounds=1)
    with pytest.raises(IdentificationError, match=r"does not move the vehicle on yaw \("):
        fit(Series(t, x[:, 0:6], x[:, 6:12], u), scenario.ts)


def test_axes_are_the_models_four_inputs():
    assert AXES == ("surge", "sway", "heave", "yaw")


# --- a scenario's vehicle takes an identified file for its controller's model ----------------------------------

IDENTIFIED = """model = "bluerov2"
buoyancy_n = 0.5
[surge]
inertia = 15.0
linear_damping = 6.0
quadratic_damping = 65.0
[sway]
inertia = 16.0
linear_damping = 0.0
quadratic_damping = 100.0
[heave]
inertia = 25.0
linear_damping = 15.0
quadratic_damping = 88.0
[yaw]
inertia = 0.45
linear_damping = 0.0
quadratic_damping = 0.7
[fit]
periods = 1000
"""


def identified_scenario(tmp_path, text=IDENTIFIED):
    """The shipped BlueROV2 waypoints scenario with follower rov1 naming an identified file, its plant off the
    nominal model by drag and thrust factors."""
    scenario = resources.scenario("waypoints-bluerov2").read_text()
    marker = 'id = "rov1"\nrole = "follower"\n'
    assert marker in scenario
    scenario = scenario.replace(marker, marker + 'model_params = "rov1-identified.toml"\n'
                                                 'plant = { drag = 0.6, thrust = 1.3 }\n', 1)
    path = tmp_path / "scenario.toml"
    path.write_text(scenario)
    (tmp_path / "rov1-identified.toml").write_text(text)
    return path


def test_the_identified_file_is_the_controllers_model_and_the_plant_keeps_its_own(tmp_path):
    from vehicles.scenario import load_scenario_file

    scenario, _ = load_scenario_file(identified_scenario(tmp_path))
    spec = scenario.vehicle("rov1")
    p = spec.model.description
    assert (p.mass + p.x_udot, p.x_u, p.x_uu, p.mass + p.z_wdot, p.izz + p.n_rdot, p.n_rr, p.buoyancy_excess) == \
        pytest.approx((15.0, 6.0, 65.0, 25.0, 0.45, 0.7, 0.5))
    nominal = BlueROV2Params()
    assert np.array_equal(spec.plant_model.params, nominal.plant_array(drag=0.6, thrust=1.3))
    assert spec.model.input_upper.tolist() == scenario.vehicle("rov2").model.input_upper.tolist()  # thrusters kept
    controller = Simulation(scenario).agents["rov1"].controller  # the MPC predicts with it, and so does its estimator
    assert controller.model is spec.model and controller.estimator.model is spec.model


@pytest.mark.parametrize("change, message", [
    (("inertia = 15.0", "inertia = -1.0"), r"rov1-identified.toml: surge.inertia: expected > 0"),
    (("quadratic_damping = 100.0", "quadratic_damping = -3.0"), r"rov1-identified.toml: sway.quadratic_damping: "
                                                                r"expected >= 0"),
    (("buoyancy_n = 0.5", "buoyancy_n = 50.0"), r"rov1-identified.toml: buoyancy_n: expected at most 6.63 N"),
    (('model = "bluerov2"', 'model = "remus100"'), r"rov1-identified.toml: model: expected one of 'bluerov2', "
                                                   r"got 'remus100'"),
    (("[yaw]", "[roll]"), r"rov1-identified.toml: unknown field 'roll'"),
    (("inertia = 0.45", "inertia = 0.45\nlinear_damping = 1.0"), r"not valid TOML"),
])
def test_a_bad_identified_file_is_refused_naming_the_field(tmp_path, change, message):
    from vehicles.scenario import ScenarioError, load_scenario_file

    path = identified_scenario(tmp_path, IDENTIFIED.replace(*change, 1))
    with pytest.raises(ScenarioError, match=r"vehicles\[1\]\.model_params: .*" + message):
        load_scenario_file(path)


def test_a_missing_identified_file_is_refused(tmp_path):
    from vehicles.scenario import ScenarioError, load_scenario_file

    path = identified_scenario(tmp_path)
    (tmp_path / "rov1-identified.toml").unlink()
    with pytest.raises(ScenarioError, match=r"vehicles\[1\]\.model_params: cannot read the identified file"):
        load_scenario_file(path)
