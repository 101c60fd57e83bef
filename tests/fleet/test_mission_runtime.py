"""Leaders that fly missions, in their fleets' processes, measured by ``fleet report`` from the log: a REMUS 100
leading a lawn-mower survey, and a BlueROV2 leading over waypoints (the shipped scenario)."""

from __future__ import annotations

import numpy as np

from fleet import resources
from fleet.report.cli import build_report
from tests.fleet.runs import logged_states, run_fleet


def test_a_remus_leader_flies_a_survey_its_followers_hold_their_slots_and_the_swath_covers_it(tmp_path):
    """The shipped survey cut to two lanes and a turn: the leader within 0.2 m RMS of its lanes, the followers
    within 0.1 m steady on them, no two vehicles within 3 m in the turn, and a 50 m swath covering the lanes'
    area with no gap, where a 10 m one leaves strips unseen."""
    text = resources.scenario("survey-remus").read_text()
    text = text.replace("duration = 3040.0", "duration = 660.0").replace("lanes = 6", "lanes = 2")
    scenario = tmp_path / "survey.toml"
    scenario.write_text(text)
    done = run_fleet(tmp_path / "run", scenario=scenario)
    assert done.returncode == 0, done.stderr
    mission = build_report(tmp_path / "run", figures=False)["mission"]
    lanes = [leg for leg in mission["legs"] if leg["kind"] == "leg"]
    assert len(lanes) == 2 and all(leg["start_s"] is not None for leg in lanes)
    for leg in lanes:
        assert leg["leader_cross_track"]["rms"] <= 0.2, leg
        assert sorted(leg["followers"]) == ["auv1", "auv2", "auv3"]
        assert all(max(f["steady_m"]) <= 0.1 for f in leg["followers"].values()), leg
    [turn] = mission["turns"]
    assert turn["closest"]["distance_m"] >= 3.0, turn
    assert all(0.0 < error < 10.0 for error in turn["largest_error_m"].values()), turn  # reported, and bounded
    assert mission["survey"]["full"] and mission["survey"]["covered_fraction"] == 1.0
    narrow = build_report(tmp_path / "run", tmp_path / "narrow", figures=False, swath=10.0)["mission"]["survey"]
    assert not narrow["full"] and narrow["widest_gap_m"] > 5.0


def test_a_bluerov2_leads_over_waypoints_holding_its_heading_and_its_followers_hold_their_slots(tmp_path):
    """deploy/scenarios/waypoints-bluerov2.toml over its first four waypoints: each passed within its acceptance
    radius, the leader within 0.2 m RMS of each leg, its heading steady over the first leg's 300 s (no spin, as
    an open-loop BlueROV2's), the followers within 0.3 m steady on every leg."""
    scenario = tmp_path / "waypoints.toml"
    scenario.write_text(resources.scenario("waypoints-bluerov2").read_text().replace("duration = 1100.0",
                                                                                    "duration = 640.0"))
    done = run_fleet(tmp_path / "run", scenario=scenario)
    assert done.returncode == 0, done.stderr
    mission = build_report(tmp_path / "run", figures=False)["mission"]
    legs = [leg for leg in mission["legs"] if leg["end_s"] is not None and leg["end_s"] < 630.0]  # flown to its end
    assert len(legs) == 4
    for leg in legs:
        assert leg["end_miss_m"] <= 8.0, leg  # the scenario's acceptance radius
        assert leg["leader_cross_track"]["rms"] <= 0.2, leg
        assert all(max(f["steady_m"]) <= 0.3 for f in leg["followers"].values()), leg
    first = legs[0]
    assert first["end_s"] - first["start_s"] >= 250.0
    times, leader = logged_states(tmp_path / "run" / "run.mcap", "waypoints-bluerov2", "rov0")
    straight = (times >= first["start_s"] + 30.0) & (times <= first["end_s"] - 30.0)
    heading = np.degrees(np.unwrap(leader[straight, 5]))
    # it crabs into the current (about 6 degrees), its crab settling as it learns the water; never a turn
    assert np.ptp(heading) < 3.0 and np.max(np.abs(np.degrees(leader[straight, 11]))) < 0.2  # deg, deg/s
    turned = np.degrees(np.unwrap(leader[:, 5]))
    assert np.ptp(turned) < 250.0  # the path's own turning (180 degrees by the fourth waypoint), not a spin
