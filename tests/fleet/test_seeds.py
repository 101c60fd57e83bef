import numpy as np

from fleet.cases import case1
from fleet.seeds import exact_navigation, lost_and_flagged, main, measure, parts, reseeded, settled_at
from vehicles.scenario import load_scenario

NAV = {"seed": 1, "relative_fix": {}}


def _navigating(duration: float):
    data = case1(duration=duration)
    for v in data["vehicles"][1:]:
        v["navigation"] = dict(NAV, seed=int(v["id"][-1]))
    return load_scenario(data)


def test_each_run_moves_every_navigating_vehicles_seed_on_and_measures_the_truth():
    scenario = _navigating(60.0)
    assert [v.navigation.seed for v in reseeded(scenario, 2).followers] == [1 + 2 * 1009, 2 + 2 * 1009]
    first, second = measure(reseeded(scenario, 0)), measure(reseeded(scenario, 1))
    assert set(first) == {"auv1", "auv2", "lost", "closest_m", "transitions"}
    assert len(first["auv1"]) == len(parts(scenario)) == 1 and first["transitions"]["auv1"] == []
    assert 0.0 < first["closest_m"] < 100.0
    row = first["auv1"][0]
    assert row["part"] == [0.0, 60.0] and len(row["steady"]) == len(row["rms"]) == 3 and row["not_nominal_s"] == 0
    assert 0.0 < row["nav"] < 1.0 and row["nav"] != second["auv1"][0]["nav"]  # another seed, another noise
    assert measure(reseeded(scenario, 0))["auv1"] == first["auv1"]  # the same seed, the same run


def test_with_exact_navigation_every_controller_reads_the_truth_and_no_navigation_is_measured():
    scenario = exact_navigation(_navigating(30.0))
    assert all(v.navigation is None for v in scenario.vehicles)
    row = measure(scenario)["auv1"][0]
    assert "nav" not in row and row["steady"] == measure(load_scenario(case1(duration=30.0)))["auv1"][0]["steady"]


def test_a_part_is_settled_from_the_time_its_error_stays_within_half_a_metre_to_its_end():
    times = np.arange(10.0)
    errors = np.zeros((10, 3))
    errors[:4, 1] = [3.0, 1.0, 0.6, 0.4]
    assert settled_at(times, errors, 0.0, 10.0) == 3.0
    errors[9, 2] = -0.7  # out again at the end: not settled
    assert settled_at(times, errors, 0.0, 10.0) is None
    assert settled_at(times, errors, 0.0, 9.0) == 3.0 and settled_at(times, np.zeros((10, 3)), 2.0, 6.0) == 2.0


def test_the_parts_are_cut_at_program_changes_and_phase_starts():
    scenario = load_scenario(case1())
    assert parts(scenario) == [(0.0, 300.0), (300.0, 500.0), (500.0, 800.0)]


def test_a_loss_counts_as_flagged_only_if_the_monitor_said_so_soon_after_the_follower_passed_the_bound():
    times = np.arange(30.0)
    errors = np.zeros((30, 3))
    errors[:, 1] = np.r_[np.full(10, 1.0), np.linspace(1.0, 20.0, 20)]  # passes 5 m at t = 15 s
    late = ["nominal"] * 28 + ["degraded"] * 2
    soon = ["nominal"] * 18 + ["degraded"] * 12
    assert lost_and_flagged(times, errors, soon) == {"lost": True, "passed_s": 15.0, "flagged_after_s": 3.0}
    assert lost_and_flagged(times, errors, late)["flagged_after_s"] == 13.0
    assert lost_and_flagged(times, errors, ["nominal"] * 30)["flagged_after_s"] is None
    assert lost_and_flagged(times, errors * 0.1, late) == {"lost": False}


def test_the_command_refuses_a_scenario_it_cannot_read(tmp_path, capsys):
    broken = tmp_path / "broken.toml"
    broken.write_text("duration = -1.0\n")
    assert main([str(broken), "--seeds", "1"]) == 2
    assert "duration" in capsys.readouterr().err

