"""The messaging floor: the fleet's message pattern, run for real with no controllers."""

from fleet.floor import heard_by, payloads, run_floor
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


def test_a_small_floor_runs_and_reports_its_figures():
    result = run_floor(2, 200)  # enough ticks for the CPU clock (10 ms ticks) to see them
    assert result["processes"] == 3 and result["ticks"] == 200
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
