import math

import pytest

from fleet.cases import case1
from vehicles.agent import VehicleAgent
from vehicles.monitor import Monitor, MonitorConfig, Observation
from vehicles.plant import SimulatedPlant
from vehicles.scenario import load_scenario


def _fly(monitor: Monitor, errors, **seen):
    """The modes and causes for one slot error a second (t = 0, 1, ...)."""
    return [monitor.observe(Observation(float(t), float(e), **seen)) for t, e in enumerate(errors)]


def test_a_follower_on_its_slot_is_nominal():
    assert {h.mode for h in _fly(Monitor(), [0.1] * 100)} == {"nominal"}


def test_a_follower_drifting_away_is_degraded_within_ten_seconds_of_passing_the_bound():
    errors = [4.0 + 0.3 * t for t in range(60)]  # passes 5 m at t = 4 s
    health = _fly(Monitor(), errors)
    first = next(t for t, h in enumerate(health) if h.mode == "degraded")
    assert 4 < first <= 14
    assert "off_slot" in health[first].causes
    assert health[-1].mode == "degraded"  # good information: it keeps flying its formation, and says so


def test_an_approach_is_not_being_off_the_slot():
    slow_start = [20.0] * 20 + [20.0 - 0.06 * t for t in range(250)]  # a slow vehicle turns, then closes
    bulge = ([20.0 - 1.5 * t for t in range(10)] + [5.5 + 0.25 * t for t in range(8)]
             + [7.5 - 0.3 * t for t in range(20)])
    for errors in (slow_start, bulge):
        assert {h.mode for h in _fly(Monitor(), errors)} == {"nominal"}


def test_a_follower_stuck_at_a_distance_is_degraded_and_recovers_once_back():
    health = _fly(Monitor(), [8.0] * 70 + [0.2] * 20)
    modes = [h.mode for h in health]
    assert modes[59] == "nominal" and modes[61] == "degraded"  # stuck_s = 60 s without closing
    assert modes[75] == "degraded" and modes[-1] == "nominal"  # clear for recover_s = 10 s


def _swinging(amplitude: float, period: int, seconds: int, centre: float = 0.0) -> list[float]:
    """A slot error that swings about ``centre`` by ``amplitude`` with ``period`` seconds (one sample a second)."""
    return [abs(centre + amplitude * math.sin(2.0 * math.pi * t / period)) for t in range(seconds)]


def test_a_follower_swinging_about_its_slot_is_degraded_from_its_third_excursion():
    errors = _swinging(9.0, 12, 200)  # beyond 5 m for 4 s of every 6: never error_s at a time
    assert {h.mode for h in _fly(Monitor(MonitorConfig(swings=0)), errors)} == {"nominal"}  # the other rules alone
    health = _fly(Monitor(), errors)
    beyond = [t for t in range(1, 200) if errors[t] > 5.0 and errors[t - 1] <= 5.0]  # each excursion's start
    first = next(t for t, h in enumerate(health) if h.mode == "degraded")
    assert first == beyond[2] and "off_slot" in health[first].causes
    assert health[-1].mode == "degraded"


def test_noise_about_the_bound_and_swings_far_apart_are_not_swinging():
    noisy = [5.0 + (0.2 if t % 2 else -0.2) for t in range(100)]  # never back within half of 5 m
    apart = ([0.1] * 66 + [6.0] * 4) * 5  # an excursion every 70 s: two at most within 120 s
    for errors in (noisy, apart):
        assert {h.mode for h in _fly(Monitor(MonitorConfig(stuck_s=1000.0)), errors)} == {"nominal"}


def test_a_planned_manoeuvre_away_from_the_slot_is_not_being_off_it():
    errors = [4.0 + 0.5 * t for t in range(40)]
    assert {h.mode for h in _fly(Monitor(), errors, manoeuvre=True)} == {"nominal"}


def test_a_silent_leader_degrades_then_makes_it_safe_and_its_return_makes_it_rejoin():
    monitor = Monitor(MonitorConfig(leader_age_s=10.0, safe_after_s=30.0, recover_s=10.0))
    modes = []
    for t in range(120):
        age = t - 5.0 if 5 <= t < 70 else 0.0  # silent from t = 5 s; heard again at t = 70 s
        modes.append(monitor.observe(Observation(float(t), 0.5, leader_age_s=age)).mode)
    assert modes[15] == "nominal" and modes[16] == "degraded"  # older than 10 s
    assert modes[45] == "degraded" and modes[46] == "safe"  # silent for 30 s more
    assert modes[79] == "safe" and modes[80] == "degraded"  # heard for 10 s: it rejoins
    assert modes[89] == "degraded" and modes[90] == "nominal"  # and holds its slot for 10 s


def test_an_estimate_it_cannot_trust_counts_and_so_does_a_figure_it_does_not_have():
    monitor = Monitor()
    assert monitor.observe(Observation(0.0, 0.1, position_sigma_m=3.0)).causes == ("uncertain",)
    assert set(monitor.observe(Observation(1.0, math.nan, position_sigma_m=math.nan,
                                           leader_age_s=math.nan)).causes) == {"uncertain", "leader_silent"}


def test_a_monitor_table_is_checked_and_allowed_only_where_it_means_something():
    base = case1(duration=10.0)
    good = {**base, "vehicles": [dict(v) for v in base["vehicles"]]}
    good["vehicles"][1]["monitor"] = {"error_m": 3.0, "safe_speed": 0.8}
    assert load_scenario(good).vehicle("auv1").monitor.error_m == 3.0
    for table, path in (({"error_m": -1.0}, "vehicles[1].monitor.error_m"),
                        ({"eror_m": 3.0}, "vehicles[1].monitor"),):
        bad = {**base, "vehicles": [dict(v) for v in base["vehicles"]]}
        bad["vehicles"][1]["monitor"] = table
        with pytest.raises(ValueError, match=path.replace("[", r"\[").replace("]", r"\]")):
            load_scenario(bad)
    on_leader = {**base, "vehicles": [dict(v) for v in base["vehicles"]]}
    on_leader["vehicles"][0]["monitor"] = {}
    with pytest.raises(ValueError, match="monitor: only on a follower"):
        load_scenario(on_leader)


def test_a_follower_without_its_leader_holds_depth_and_heading_and_rejoins_when_it_hears_it_again():
    scenario = load_scenario(case1(duration=200.0))
    leader_spec, spec = scenario.leader, scenario.vehicle("auv1")
    leader, follower = VehicleAgent(leader_spec, scenario), VehicleAgent(spec, scenario)
    plants = {v.id: SimulatedPlant(v.model, v.x0, scenario.dt) for v in (leader_spec, spec)}
    modes, held = [], None
    for k in range(160):
        t = k * scenario.ts
        x_leader, x = plants["auv0"].state(), plants["auv1"].state()
        env_leader, env = scenario.environment.envs_for([x_leader[0:6], x[0:6]])
        if k < 60 or k >= 120:  # the leader silent from 60 s to 120 s
            last_plan, heard_at = leader.plan(t, x_leader), t
        plants["auv0"].apply(leader.tick(t, x_leader, None, []).command, env_leader, scenario.ts)
        result = follower.tick(t, x, last_plan, [], leader_age=t - heard_at)
        modes.append(result.health.mode)
        if result.health.mode == "safe" and held is None:
            held = x.copy()
        if result.health.mode == "safe":  # on the line it held: its heading then, through its position then
            across = -(x[0] - held[0]) * math.sin(held[5]) + (x[1] - held[1]) * math.cos(held[5])
            assert abs(across) < 1.0 and abs(x[2] - held[2]) < 0.5
        plants["auv1"].apply(result.command, env, scenario.ts)
    assert modes[69] == "nominal" and modes[71] == "degraded"  # the plan heard last is 10 s old
    assert "safe" in modes[100:102] and held is not None  # 30 s more
    assert modes[-1] in ("degraded", "nominal") and "safe" not in modes[135:]
