"""Mistakes at launch, made while a fleet flies: a second process with a vehicle's id, a vehicle started with
another scenario file, a second supervisor of the fleet, a second launch on the router's port. Each is refused
with a message that names it, releases nothing, and the running fleet flies exactly as a clean one. Each comes
with the credentials of the identity it claims (the run's, in OUT/credentials/): the mistakes the access control
lets through, which the admission of processes refuses."""

from __future__ import annotations

import json
import subprocess

import psutil

from tests.fleet.runs import CASE1, ENV, fleet_command, run_fleet, same_flight, start_fleet, wait_for

DURATION = "3000"  # s of lockstep flight: long enough for the four attempts, made at once, on a loaded machine


def _attempt(*args: str) -> subprocess.Popen:
    return subprocess.Popen(fleet_command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def _outcome(attempt: subprocess.Popen) -> subprocess.CompletedProcess:
    stdout, stderr = attempt.communicate(timeout=120)
    return subprocess.CompletedProcess(attempt.args, attempt.returncode, stdout, stderr)


def test_mistakes_at_launch_are_refused_and_the_fleet_flies_on(tmp_path):
    launcher, endpoint = start_fleet(tmp_path / "run", "--duration", DURATION)
    try:
        wait_for(lambda: len(psutil.Process(launcher.pid).children()) >= 3 and (tmp_path / "run" / "run.mcap").exists(),
                 60, "the fleet")
        creds = tmp_path / "run" / "credentials"
        twin = _attempt("vehicle", str(CASE1), "--id", "auv1", "--connect", endpoint,
                        "--credentials", str(creds / "vehicle-auv1.json"))
        other = tmp_path / "case1-edited.toml"
        other.write_text(CASE1.read_text().replace("duration = 800.0", "duration = 900.0"))
        foreign = _attempt("vehicle", str(other), "--id", "auv2", "--connect", endpoint,
                           "--credentials", str(creds / "vehicle-auv2.json"))
        second = _attempt("supervisor", str(CASE1), "--connect", endpoint, "--out", str(tmp_path / "second"),
                          "--credentials", str(creds / "supervisor.json"))
        busy = _attempt("run", str(CASE1), "--listen", endpoint, "--out", str(tmp_path / "busy"), "--no-progress")
        twin, foreign, second, busy = (_outcome(a) for a in (twin, foreign, second, busy))
        running = launcher.poll() is None
        _, stderr = launcher.communicate(timeout=300)
    finally:
        for child in psutil.Process().children(recursive=True):
            child.kill()
    assert running, "the fleet ended before every mistake was tried: give it a longer duration"
    assert twin.returncode == 4 and "refused: a second process for auv1" in twin.stderr, twin.stderr
    assert foreign.returncode == 4 and "started with another file" in foreign.stderr, foreign.stderr
    assert second.returncode == 2 and "another supervisor of fleet 'case1'" in second.stderr, second.stderr
    assert busy.returncode == 2 and endpoint.split("/")[-1] in busy.stderr, busy.stderr
    assert not (tmp_path / "busy" / "logs" / "auv0.log").read_text()  # its vehicles never started
    assert launcher.returncode == 0, stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [e["what"] for e in summary["events"]] == ["refused", "refused"]
    assert set(summary["rejected"]) == {"tick"} and summary["lost"] == {}
    clean = run_fleet(tmp_path / "clean", "--duration", DURATION)
    assert clean.returncode == 0, clean.stderr
    for vid in ("auv0", "auv1", "auv2"):
        assert same_flight(tmp_path / "run" / "run.mcap", tmp_path / "clean" / "run.mcap", "case1", vid), vid
