"""The messaging floor: the fleet's message pattern, run for real with no controllers."""

import math

import pytest

from fleet.bench import main as bench_main
from fleet.floor import heard_by, payloads, run_floor, sends_plan
from fleet.messages import decode


def test_each_follower_hears_the_leader_and_at_most_four_others_as_in_the_fleet():
    for n in (1, 2, 5, 48):
        assert heard_by(0, n) == []
        for i in range(1, n + 1):
            heard = heard_by(i, n)
            assert heard[0] == 0 and i not in heard and len(heard) == len(set(heard)) <= 5
            assert len(heard) == 1 + min(4, n - 1)


def test_the_floor_sends_real_messages_of_every_kind():
    for kind, payload in payloads("auv3").items():
        assert decode(payload, kind)["id"] == "auv3"


def test_the_floor_sends_plans_at_the_rate_asked_for_spread_over_the_ticks():
    n, ticks = 48, 400
    for plans in (1.0, 2.0, 26.45, 30.0, 49.0):
        sent = [sum(sends_plan(i, j, n, plans) for i in range(n + 1)) for j in range(ticks)]
        assert abs(sum(sent) / ticks - plans) <= 1.0 / ticks * n
        assert all(math.floor(plans) - 1 <= s <= math.ceil(plans) + 1 for s in sent)  # evenly, not in bursts
        assert all(sends_plan(0, j, n, plans) for j in range(ticks))  # the leader's: every tick
    assert all(sends_plan(i, j, n, None) for i in range(n + 1) for j in range(10))


def test_a_floor_at_a_plan_rate_runs_and_says_it_and_refuses_an_impossible_rate():
    result = run_floor(2, 200, plans_per_tick=2.0)
    assert result["plans_per_tick"] == 2.0 and result["cpu_ms_per_tick"] > 0
    for bad in (0.5, 4.0, math.nan):
        with pytest.raises(ValueError, match="plans a tick"):
            run_floor(2, 10, plans_per_tick=bad)
    for argv in (["--floor-plans", "2"], ["--floor", "--followers", "2,6", "--floor-plans", "4"]):
        with pytest.raises(SystemExit) as exc:
            bench_main(argv)
        assert exc.value.code == 2


def test_a_small_floor_runs_and_reports_its_figures():
    result = run_floor(2, 200)  # enough ticks for the CPU clock (10 ms ticks) to see them
    assert result["processes"] == 3 and result["ticks"] == 200 and result["plans_per_tick"] == 3.0
    assert result["ticks_per_s"] > 0 and result["cpu_ms_per_tick"] > 0 and result["cpu_ms_per_process_tick"] > 0


def test_the_floor_leaves_no_process_behind_when_it_is_killed():
    import subprocess
    import sys
    import time

    import psutil

    from tests.fleet.runs import ENV

    bench = subprocess.Popen([sys.executable, "-m", "fleet", "bench", "--floor", "--followers", "2",
                              "--duration", "1000000"], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 60
        while len(children := psutil.Process(bench.pid).children(recursive=True)) < 3:
            assert time.monotonic() < end, "the floor's vehicles did not start"
            time.sleep(0.2)
        time.sleep(1.0)  # ticking now
    finally:
        bench.kill()
        bench.wait()
    gone, alive = psutil.wait_procs(children, timeout=20)
    for p in alive:
        p.kill()
    assert not alive, f"left running: {[p.pid for p in alive]}"
