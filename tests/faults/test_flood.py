"""A flood of replayed and copied genuine messages (10,000 a second from a process of its own, tests/faults/
flooder.py): refused by their order per sender and counted, never logged twice, never changing what the fleet
does, and never keeping the supervisor from a signal. The fleets run --insecure, so that every copy reaches the
checks of order (the access control of the default profile would refuse most of them before: tests/fleet/
test_security.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.fleet.runs import ENV, ROOT, same_flight, start_fleet, wait_for

RATE = 10_000  # messages a second
IDS = ("auv0", "auv1", "auv2")
# Busy loops beside the flooded fleet (0 in the suite: they would starve the other worker's real-time tests). Two
# hold both cores of a 2-core machine: the load under which a vehicle drains its plan channels least often.
BUSY_LOOPS = int(os.environ.get("FLOOD_BUSY_LOOPS", "0"))


def _flood(endpoint: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tests.faults.flooder", endpoint, "case1", "--rate", str(RATE),
                             "--duration", "120"], stdout=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)


def _sent(flooder: subprocess.Popen) -> int:
    flooder.terminate()
    out, _ = flooder.communicate(timeout=30)
    return json.loads(out)["sent"]


def _fly(out: Path, flooded: bool, *args: str) -> tuple[subprocess.Popen, int]:
    launcher, endpoint = start_fleet(out, "--insecure", *args)
    flooder, busy = None, []
    try:
        if flooded:
            wait_for(lambda: (out / "run.mcap").exists(), 60, "the fleet")
            flooder = _flood(endpoint)
            busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(BUSY_LOOPS)]
        launcher.communicate(timeout=300 + 300 * BUSY_LOOPS)
    finally:
        for loop in busy:
            loop.kill()
            loop.wait()
        sent = _sent(flooder) if flooder is not None else 0
    return launcher, sent


def test_a_flooded_fleet_flies_as_a_clean_one_and_logs_nothing_twice(tmp_path):
    flooded, sent = _fly(tmp_path / "flooded", True, "--duration", "1200")
    clean, _ = _fly(tmp_path / "clean", False, "--duration", "1200")
    assert flooded.returncode == clean.returncode == 0
    dirty = json.loads((tmp_path / "flooded" / "summary.json").read_text())
    tidy = json.loads((tmp_path / "clean" / "summary.json").read_text())
    assert sent >= 30_000, f"the flood did not happen ({sent} sent)"
    assert dirty["security"] == {"profile": "insecure", "authentication": "none", "access_control": False}
    assert dirty["rejected_total"] >= sent // 2 and tidy["rejected_total"] == 0
    assert set(dirty["rejected"]) == {"plan", "tick"}
    def logged(summary):  # the heartbeats go by the wall clock
        return {topic: n for topic, n in summary["logged_messages"].items() if not topic.endswith("/heartbeat")}

    assert logged(dirty) == logged(tidy)
    for vid in IDS:
        assert same_flight(tmp_path / "flooded" / "run.mcap", tmp_path / "clean" / "run.mcap", "case1", vid), vid


def test_a_flooded_supervisor_honours_sigterm_within_a_second(tmp_path):
    launcher, endpoint = start_fleet(tmp_path, "--insecure", "--duration", "100000")
    flooder = None
    try:
        wait_for(lambda: (tmp_path / "run.mcap").exists(), 60, "the fleet")
        flooder = _flood(endpoint)
        time.sleep(5.0)
        asked = time.monotonic()
        launcher.send_signal(signal.SIGTERM)
        launcher.communicate(timeout=60)
        took = time.monotonic() - asked
    finally:
        sent = _sent(flooder) if flooder is not None else 0
        launcher.kill()
    assert sent >= 10_000, f"the flood did not happen ({sent} sent)"
    assert launcher.returncode == 128 + signal.SIGTERM
    assert json.loads((tmp_path / "summary.json").read_text())["outcome"] == "interrupted"
    assert took <= 1.0, f"the run ended {took:.2f} s after SIGTERM"
