"""The messaging floor: what a fleet's traffic alone costs on this machine, with no controller, plant or log.

``fleet bench --floor`` runs, for each N, a router and N + 1 Python processes that exchange exactly the fleet's
messages per tick, in lockstep, with the fleet's reliable, blocking publishers, and do nothing else: each waits
for the clock, empties its plan channels (the leader's and up to four neighbours', as a follower's are) without
decoding them, and publishes a plan and a tick (command, status and state) of the real encoded sizes; the router's
process takes in everything, as the supervisor does, without decoding it either.
What the real fleet costs beyond this floor is our own work (checking, decoding, the controller, the log), not
Zenoh's. Figures: ticks per second and CPU per tick of the whole process tree. Every vehicle sends its plan every
tick by default, as with the scenarios' default plan policy. With plans sent only when they change (the scenario's
``[plans]``, which ``fleet bench`` flies with) the real fleet sends fewer: ``plans_per_tick`` sets how many the
floor sends (the leader's every tick, the followers' spread evenly over the ticks), so that the floor and a fleet
run compare at the same traffic.
"""

from __future__ import annotations

import ctypes
import math
import multiprocessing
import signal
import sys
import time
from typing import Any

import numpy as np
import psutil
import zenoh

from fleet import keys
from fleet.inbox import CHANNEL_DEPTH
from fleet.messages import encode, encode_clock, encode_tick, state_fields
from fleet.session import client_config, free_loopback_endpoint, open_session, router_config

FLEET = "floor"
KINDS = ("plan", "tick")  # in the order a vehicle publishes them; the tick, with the state, ends its tick
NEIGHBOURS = 4
PR_SET_PDEATHSIG = 1  # prctl(2)
STOP = b"stop"  # the clock's payload that ends the run (no fleet message is these four bytes)
START_TIMEOUT_S = 120.0
TICK_TIMEOUT_S = 30.0
POLL_S, MAX_POLL_S = 0.0002, 0.001


def ids(n_followers: int) -> list[str]:
    return [f"auv{i}" for i in range(n_followers + 1)]


def heard_by(index: int, n_followers: int) -> list[int]:
    """Whose plans vehicle ``index`` hears: none for the leader (0); for a follower, the leader's and those of
    up to four other followers next to it in the list."""
    if index == 0:
        return []
    others = [1 + (index - 1 + d) % n_followers for d in (-2, -1, 1, 2)]
    return [0] + sorted({o for o in others if o != index})[:NEIGHBOURS]


def sends_plan(index: int, tick: int, n_followers: int, plans_per_tick: float | None) -> bool:
    """Whether vehicle ``index`` sends its plan on its ``tick``-th tick: always with ``plans_per_tick`` None and
    for the leader (0); a follower at the rate that makes the fleet's plans a tick average ``plans_per_tick``,
    each follower starting at its own phase, so that the same number go out every tick, give or take one."""
    if plans_per_tick is None or index == 0:
        return True
    share = (plans_per_tick - 1.0) / n_followers  # of a follower's ticks
    phase = (index - 1) / n_followers
    return math.floor((tick + 1) * share + phase) > math.floor(tick * share + phase)


def check_plan_rate(n_followers: int, plans_per_tick: float | None) -> None:
    """ValueError unless ``plans_per_tick`` is None or from 1 (the leader's) to n_followers + 1 (every vehicle's)."""
    if plans_per_tick is not None and not (math.isfinite(plans_per_tick) and 1 <= plans_per_tick <= n_followers + 1):
        raise ValueError(f"messaging floor: plans a tick must be from 1 (the leader's) to {n_followers + 1} (every "
                         f"vehicle's), got {plans_per_tick!r}")


def payloads(vid: str) -> dict[str, bytes]:
    """A vehicle's two messages of a tick, encoded as the fleet encodes them (a 41-point plan)."""
    n = 41
    return {
        "plan": encode("plan", id=vid, k=1, t=1.0, times=np.arange(n, dtype=float), eta=np.ones((n, 6)),
                       nu=np.ones((n, 6))),
        "tick": encode_tick(vid, cmd={"k": 0, "t": 0.0, "u": np.array([900.0, 0.01, -0.02])},
                            status={"k": 0, "t": 0.0, "solve_ms": 1.0, "cpu_ms": 1.0, "qp_ms": 0.2,
                                    "status": "solved", "mode": "mpc", "iterations": 8,
                                    "slack": {"dynamic": 0.0, "cone": 0.0, "separation": 0.0}, "rejected": 0},
                            state={"k": 1, "t": 1.0, **state_fields(np.ones(15))}),
    }


def _vehicle(index: int, n_followers: int, endpoint: str, plans_per_tick: float | None) -> None:
    """One process: hear the clock and the plans, publish its tick (and its plan when ``sends_plan`` says so),
    until the clock says stop."""
    _die_with_parent()
    names = ids(n_followers)
    vid = names[index]
    with open_session(client_config(endpoint), f"floor {vid}") as session:
        clock = session.declare_subscriber(keys.clock(FLEET), zenoh.handlers.FifoChannel(64))
        plans = [session.declare_subscriber(keys.plan(FLEET, names[j]), zenoh.handlers.FifoChannel(CHANNEL_DEPTH))
                 for j in heard_by(index, n_followers)]
        publishers = [session.declare_publisher(keys.vehicle_key(FLEET, vid, kind),
                                                congestion_control=zenoh.CongestionControl.BLOCK,
                                                reliability=zenoh.Reliability.RELIABLE) for kind in KINDS]
        plan_publisher, tick_publisher = publishers
        messages = payloads(vid)
        token = session.liveliness().declare_token(keys.alive(FLEET, vid))
        tick = 0
        while True:
            sample = clock.handler.recv()
            if sample.payload.to_bytes() == STOP:
                break
            for plan in plans:
                while plan.handler.try_recv() is not None:
                    pass
            if sends_plan(index, tick, n_followers, plans_per_tick):
                plan_publisher.put(messages["plan"])
            tick_publisher.put(messages["tick"])
            tick += 1
        token.undeclare()


def _die_with_parent() -> None:
    """Linux: this process gets SIGKILL when the measuring process dies, killed or not (no stop would come)."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def run_floor(n_followers: int, ticks: int, plans_per_tick: float | None = None) -> dict[str, Any]:
    """Lockstep ticks of n_followers + 1 message-only vehicles, sending ``plans_per_tick`` plans a tick in all
    (None: every vehicle's); ticks per second and CPU per tick."""
    if n_followers < 1 or ticks < 1:
        raise ValueError(f"messaging floor: need at least one follower and one tick, got {n_followers} and {ticks}")
    check_plan_rate(n_followers, plans_per_tick)
    endpoint = free_loopback_endpoint()
    names = ids(n_followers)
    with open_session(router_config(endpoint), "floor router") as hub:
        everything = hub.declare_subscriber(keys.all_keys(FLEET), zenoh.handlers.FifoChannel(1 << 16))
        alive = hub.liveliness().declare_subscriber(keys.alive_pattern(FLEET), zenoh.handlers.FifoChannel(4096),
                                                    history=True)
        clock = hub.declare_publisher(keys.clock(FLEET), congestion_control=zenoh.CongestionControl.BLOCK,
                                      reliability=zenoh.Reliability.RELIABLE)
        spawn = multiprocessing.get_context("spawn")  # a fork would copy the router's running threads
        procs = [spawn.Process(target=_vehicle, args=(i, n_followers, endpoint, plans_per_tick), daemon=True)
                 for i in range(len(names))]
        for proc in procs:
            proc.start()
        try:
            _wait_for_all(alive, len(names))
            time.sleep(0.5)  # every vehicle's subscriptions reach the router
            tick = encode_clock(0, 0.0, {vid: np.zeros(12) for vid in names})
            _tick(clock, everything, tick, len(names))  # first messages on every route: not counted
            me = psutil.Process()
            cpu0, wall0 = _tree_cpu(me), time.monotonic()
            plans = sum(_tick(clock, everything, tick, len(names)) for _ in range(ticks))
            wall, cpu = time.monotonic() - wall0, _tree_cpu(me) - cpu0
        finally:
            clock.put(STOP)
            for proc in procs:
                proc.join(10)
                if proc.is_alive():
                    proc.terminate()
    return {"followers": n_followers, "processes": len(names), "ticks": ticks,
            "plans_per_tick": round(plans / ticks, 2),
            "ticks_per_s": round(ticks / wall, 1), "cpu_ms_per_tick": round(1e3 * cpu / ticks, 2),
            "cpu_ms_per_process_tick": round(1e3 * cpu / ticks / len(names), 3)}


def _wait_for_all(alive: zenoh.Subscriber, n: int) -> None:
    seen: set[str] = set()
    end = time.monotonic() + START_TIMEOUT_S
    while len(seen) < n:
        if time.monotonic() > end:
            raise RuntimeError(f"messaging floor: only {len(seen)} of {n} processes came up")
        sample = alive.handler.try_recv()
        if sample is None:
            time.sleep(0.01)
        elif sample.kind == zenoh.SampleKind.PUT:
            seen.add(str(sample.key_expr))


def _tick(clock: zenoh.Publisher, everything: zenoh.Subscriber, tick: bytes, n: int) -> int:
    """Publish the clock; take in every sample until each vehicle's tick has come (the tick's end); the plans
    heard (a vehicle sends its plan before its tick)."""
    clock.put(tick)
    done, plans, pause, end = 0, 0, POLL_S, time.monotonic() + TICK_TIMEOUT_S
    while done < n:
        sample = everything.handler.try_recv()
        if sample is None:  # polled as the supervisor does (fleet/supervisor.py)
            if time.monotonic() > end:
                raise RuntimeError(f"messaging floor: {n - done} of {n} ticks missing after {TICK_TIMEOUT_S} s")
            time.sleep(pause)
            pause = min(2 * pause, MAX_POLL_S)
        elif (key := str(sample.key_expr)).endswith("/tick"):
            done += 1
        elif key.endswith("/plan"):
            plans += 1
    return plans


def _tree_cpu(process: psutil.Process) -> float:
    total = 0.0
    for p in [process, *process.children(recursive=True)]:
        try:
            times = p.cpu_times()
            total += times.user + times.system
        except psutil.NoSuchProcess:
            pass
    return total
