from fleet.tick_bench import measure


def test_the_tick_bench_measures_a_followers_whole_tick_and_its_step_inside_it():
    figures = measure("case1")
    assert 0.0 < figures["mpc_step_ms"] < figures["node_tick_ms"] < 50.0
