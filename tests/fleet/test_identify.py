"""``fleet identify`` on a real MCAP log: an excitation flown in process and logged by the project's own writer
(fleet/mcaplog.py, as the supervisor logs a run), read back by the report's reader, fitted and written as the file
a scenario takes."""

import re
import tomllib

import numpy as np
import pytest

from fleet import keys
from fleet.cli import main as fleet_main
from fleet.mcaplog import McapLogger
from fleet.simulation import Simulation
from tests.vehicles.test_identification import EXCITATION, identified_scenario
from vehicles.scenario import load_scenario, load_scenario_file


def logged_excitation(out, drop_commands=(), attached=None, nav_noise=None, sent_scale=1.0):
    """A short excitation of a plant with 30 % more thrust, logged to out/run.mcap with its scenario attached
    (or the text ``attached``); the commands of the ticks in ``drop_commands`` left out of the log, the others
    logged times ``sent_scale``; with ``nav_noise`` (m/s), navigation estimates too: the truth with that white
    noise on the velocities."""
    text = EXCITATION.read_text()
    for line, short in ((re.compile(r"^duration = .*$", re.M), "duration = 312.0"),
                        (re.compile(r"^levels = .*$", re.M), "levels = [0.3, 1.0]"),
                        (re.compile(r"^step_s = .*$", re.M), "step_s = 6.0"),
                        (re.compile(r"^sweep_s = .*$", re.M), "sweep_s = 20.0"),
                        (re.compile(r"^rounds = .*$", re.M), "rounds = 1"),
                        (re.compile(r'^model = "bluerov2"$', re.M), 'model = "bluerov2"\nplant = { thrust = 1.3 }')):
        text, n = line.subn(short, text)
        assert n == 1, f"the shipped excitation scenario has no line {line.pattern}"  # else it would fly as shipped
    scenario = load_scenario(tomllib.loads(text), "excitation")
    log = Simulation(scenario).run()
    out.mkdir(parents=True, exist_ok=True)
    fleet = scenario.fleet
    with McapLogger(out / "run.mcap", fleet, attached or text, scenario.name) as mcap:
        for k, (x, u) in enumerate(zip(log.states("rov"), log.vehicles["rov"].commands + [None])):
            t = float(k * scenario.ts)
            mcap.log(keys.vehicle_key(fleet, "rov", "state"),
                     {"v": 7, "kind": "state", "id": "rov", "k": k, "t": t, "eta": x[0:6].tolist(),
                      "nu": x[6:12].tolist(), "act": x[12:].tolist()}, t)
            if nav_noise is not None:
                nu = x[6:12] + np.random.default_rng(k).normal(0.0, nav_noise, 6) * [1, 1, 1, 0.01, 0.01, 0.01]
                mcap.log(keys.vehicle_key(fleet, "rov", "nav"),
                         {"v": 7, "kind": "nav", "id": "rov", "t": t, "eta": x[0:6].tolist(), "nu": nu.tolist(),
                          "act": x[12:].tolist()}, t)
            if u is not None and k not in drop_commands:
                mcap.log(keys.vehicle_key(fleet, "rov", "cmd"),
                         {"v": 7, "kind": "cmd", "id": "rov", "k": k, "t": t, "u": (sent_scale * u).tolist()}, t)
    return out


def test_identify_writes_the_file_a_scenario_takes_and_its_figure(tmp_path, capsys):
    run = logged_excitation(tmp_path / "run", drop_commands=range(100, 105))  # a gap: those periods left out
    out = tmp_path / "scn" / "rov1-identified.toml"
    out.parent.mkdir()
    assert fleet_main(["identify", str(run), "--vehicle", "rov", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "surge" in printed and "R2 free" in printed and f"wrote {out}" in printed
    identified = tomllib.loads(out.read_text())
    assert identified["fit"]["periods"] == 312 - 5
    assert identified["surge"]["inertia"] == pytest.approx((13.5 + 6.36) / 1.3, rel=0.01)  # per unit of demand
    assert identified["yaw"]["quadratic_damping"] == pytest.approx(1.5 / 1.3, rel=0.01)
    assert all(identified["fit"][a]["r2"] > 0.999 for a in ("surge", "sway", "heave", "yaw"))
    assert out.with_suffix(".png").stat().st_size > 20_000
    # the file is what a scenario's model_params takes
    scenario, _ = load_scenario_file(identified_scenario(out.parent, out.read_text()))
    p = scenario.vehicle("rov1").model.description
    assert p.mass + p.x_udot == pytest.approx(identified["surge"]["inertia"])


def test_identify_refuses_what_it_cannot_fit(tmp_path, capsys):
    run = logged_excitation(tmp_path / "run")
    assert fleet_main(["identify", str(run), "--vehicle", "nobody", "--out", str(tmp_path / "x.toml"),
                       "--no-figure"]) == 2
    assert "no states of vehicle 'nobody'" in capsys.readouterr().err
    assert fleet_main(["identify", str(tmp_path), "--vehicle", "rov", "--out", str(tmp_path / "x.toml")]) == 2
    assert "no run.mcap in this directory" in capsys.readouterr().err
    assert fleet_main(["identify", str(run), "--vehicle", "rov", "--source", "nav", "--out",
                       str(tmp_path / "x.toml")]) == 2
    assert "no navigation estimates of 'rov'" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


def test_a_report_of_a_run_whose_scenario_names_an_identified_file_reads_it_on_the_nominal_model(tmp_path):
    """The identified file is not in the log: the report checks the vehicle on its nominal model (the same
    thrusters) and says so, instead of reading the scenario as plain TOML."""
    from fleet.report.cli import build_report

    text = EXCITATION.read_text().replace('model = "bluerov2"', 'model = "bluerov2"\nmodel_params = "rov.toml"')
    run = logged_excitation(tmp_path / "run", attached=text)
    summary = build_report(run, figures=False)
    assert summary["warnings"][0] == ("rov: its controller's model came from 'rov.toml', which the log does not "
                                      "hold; its checks use the nominal model (the same thrusters and bounds)")
    assert not any("plain TOML" in w for w in summary["warnings"])


def test_identify_fits_the_navigation_estimates_when_asked(tmp_path, capsys):
    """--source nav: the logged estimates (here the truth with 0.02 m/s of noise), not the states."""
    run = logged_excitation(tmp_path / "run", nav_noise=0.02)
    out = tmp_path / "nav.toml"
    assert fleet_main(["identify", str(run), "--vehicle", "rov", "--source", "nav", "--out", str(out),
                       "--no-figure"]) == 0
    identified = tomllib.loads(out.read_text())
    assert identified["fit"]["source"] == "nav"
    assert 0.015 < identified["fit"]["surge"]["rms"] < 0.03  # the noise's, not the truth's 1e-6
    assert identified["surge"]["inertia"] == pytest.approx((13.5 + 6.36) / 1.3, rel=0.15)


def test_a_bridged_vehicle_is_fitted_on_the_commands_its_thrusts_say_it_was_given(tmp_path):
    """A bridged vehicle's state carries the thrusts of the sticks it was given (rounded, neutral while held), and
    the fit takes its commands from them, not from those the controller sent: here the logged commands are half
    of what the plant flew, and the fit still finds its numbers; a simulated vehicle's log is fitted on them."""
    bridged = EXCITATION.read_text().replace(
        'model = "bluerov2"', 'model = "bluerov2"\nbackend = "mavlink"\nconnection = "udpin:127.0.0.1:14550"')
    run = logged_excitation(tmp_path / "bridged", attached=bridged, sent_scale=0.5)
    out = tmp_path / "bridged.toml"
    assert fleet_main(["identify", str(run), "--vehicle", "rov", "--out", str(out), "--no-figure"]) == 0
    identified = tomllib.loads(out.read_text())
    assert identified["fit"]["commands"] == "given"
    assert identified["surge"]["inertia"] == pytest.approx((13.5 + 6.36) / 1.3, rel=0.01)
    assert identified["heave"]["quadratic_damping"] == pytest.approx(190.0 / 1.3, rel=0.01)
    simulated = logged_excitation(tmp_path / "simulated", sent_scale=0.5)
    out = tmp_path / "simulated.toml"
    assert fleet_main(["identify", str(simulated), "--vehicle", "rov", "--out", str(out), "--no-figure"]) == 0
    identified = tomllib.loads(out.read_text())
    assert identified["fit"]["commands"] == "sent"
    assert identified["surge"]["inertia"] == pytest.approx((13.5 + 6.36) / 1.3 / 2.0, rel=0.01)  # half the demand


def test_a_fit_whose_own_predictions_blow_up_writes_no_file_and_says_which_axis(tmp_path, capsys, monkeypatch):
    """A log whose yaw the model's equations do not describe (an autopilot's stabilised mode steering it) can fit a
    yaw so stiff that the model's one-period predictions are not finite: a controller predicting with it would get
    no prediction. Identify says so, naming the stiffest axis, prints the table and writes no file."""
    import dataclasses

    import fleet.identify as identify_module
    from vehicles.identification import fit as real_fit

    run = logged_excitation(tmp_path / "run")
    good = {}

    def stiff_yaw_fit(*args, **kwargs):
        result = real_fit(*args, **kwargs)
        good["fit"] = result
        yaw = dataclasses.replace(result.axes[3], quadratic_damping=700.0, r2=0.08)
        one_step = result.one_step.copy()
        one_step[10:25] = np.nan
        return dataclasses.replace(result, axes=result.axes[:3] + (yaw,), one_step=one_step)

    monkeypatch.setattr(identify_module, "fit", stiff_yaw_fit)
    out = tmp_path / "rov.toml"
    assert fleet_main(["identify", str(run), "--vehicle", "rov", "--out", str(out), "--no-figure"]) == 2
    printed = capsys.readouterr()
    assert "R2 free" in printed.out  # the table, to see why
    assert re.search(r"not finite on 15 of \d+ periods: a controller predicting with it would blow up\. Its "
                     r"stiffest axis is yaw: .* free-run R2 0\.08", printed.err)
    assert not out.exists()
    assert good["fit"].unpredictable() is None  # the fit as it came is usable


def test_an_axis_the_model_explains_little_of_is_warned_of(tmp_path):
    import dataclasses

    from fleet.identify import scenario_facts, series_of, weak_axes
    from fleet.report.log import read_run
    from vehicles.identification import fit

    log = read_run(logged_excitation(tmp_path / "run"))
    ts, nominal = scenario_facts(log, "rov")
    result = fit(series_of(log, "rov"), ts, nominal)
    assert weak_axes(result) == []
    weak = dataclasses.replace(result, axes=(dataclasses.replace(result.axes[0], r2=0.3),) + result.axes[1:])
    assert weak_axes(weak) == [("surge: the model explains 30% of its velocity's variance in a free run (R2 free "
                                "0.30 < 0.5); a controller predicting with it will not hold on that axis")]
