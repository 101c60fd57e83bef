"""Helpers for tests that run real fleets: real OS processes, a real router on loopback."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from fleet import resources
from fleet.mcaplog import read_topic
from fleet.session import free_loopback_endpoint
from vehicles.process import THREAD_ENV

ROOT = Path(__file__).resolve().parents[2]
CASE1 = resources.scenario("case1")
ENV = {**os.environ, **THREAD_ENV}


def fleet_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "fleet", *args]


def start_fleet(out: Path, *args: str, scenario: Path = CASE1) -> tuple[subprocess.Popen, str]:
    """``fleet run`` in the background; returns the launcher process and its router endpoint."""
    endpoint = free_loopback_endpoint()
    proc = subprocess.Popen(fleet_command("run", str(scenario), "--out", str(out), "--listen", endpoint,
                                          "--no-progress", *args),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, text=True)
    return proc, endpoint


def run_fleet(out: Path, *args: str, scenario: Path = CASE1, timeout: float = 300) -> subprocess.CompletedProcess:
    proc, _ = start_fleet(out, *args, scenario=scenario)
    stdout, stderr = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def logged_states(mcap: Path, fleet: str, vid: str) -> tuple[np.ndarray, np.ndarray]:
    """Times and full state vectors [eta, nu, act] of one vehicle from the log."""
    msgs = read_topic(mcap, f"fleet/{fleet}/auv/{vid}/state")
    return np.array([m["t"] for m in msgs]), np.array([m["eta"] + m["nu"] + m["act"] for m in msgs])


def same_flight(mcap_a: Path, mcap_b: Path, fleet: str, vid: str) -> bool:
    """Whether one vehicle's logged states in two lockstep runs are the same, tick for tick, to the bit. A lockstep
    fleet is deterministic (each tick uses the plans its clock names, whatever the load); anything that changed what
    it does (a clock or a plan taken twice, a plan pushed out, a state lost) shows here."""
    (t_a, x_a), (t_b, x_b) = logged_states(mcap_a, fleet, vid), logged_states(mcap_b, fleet, vid)
    return np.array_equal(t_a, t_b) and np.array_equal(x_a, x_b)


def wait_for(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)
