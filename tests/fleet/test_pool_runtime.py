"""The pool test through the runtime: real OS processes, measured by fleet report from the MCAP log alone."""

from __future__ import annotations

import numpy as np

from fleet import resources
from fleet.report.cli import build_report
from fleet.simulation import Simulation
from tests.fleet.runs import run_fleet
from vehicles.metrics import pool_metrics
from vehicles.scenario import load_scenario_file

POOL = resources.scenario("pool")


def test_pool_run_is_measured_from_its_log_and_matches_the_in_process_run(tmp_path):
    done = run_fleet(tmp_path, scenario=POOL, timeout=120)
    assert done.returncode == 0, done.stderr
    summary = build_report(tmp_path, figures=True)
    pool = summary["pool"]
    assert pool["follower"] == "auv1" and pool["target"] == "target"
    assert "pool_auv1.png" in summary["figures"] and not summary["warnings"]

    scenario, _ = load_scenario_file(POOL)
    log = Simulation(scenario).run()
    target, follower = log.states("target"), log.states("auv1")
    heading = np.degrees((follower[:, 5] - target[:, 5] + np.pi) % (2 * np.pi) - np.pi)
    expected = pool_metrics(log.times, follower[:, 2] - target[:, 2], heading, scenario.raw["pool"])
    for quantity in ("depth", "heading"):
        for field in ("acquired_s", "rms", "max_abs"):
            assert abs(pool[quantity][field] - expected[quantity][field]) < 1e-9, (quantity, field)
    assert all(scenario.pool.contains(x[0:3]) for x in follower)  # it stayed in the pool
    # the paper's targets (section 6): 0.02 m and 0.6 degrees RMS after acquisition, against the true target
    assert pool["depth"]["rms"] <= 0.02 and pool["heading"]["rms"] <= 0.6
