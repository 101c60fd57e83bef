"""The piloted leader: neutral commands, a plan predicted from a fit of its recent motion, and that plan's spread."""

import math
import tomllib

import numpy as np
import pytest

from fleet import resources
from vehicles.agent import VehicleAgent
from vehicles.control.piloted import PilotedConfig, PilotedLeader
from vehicles.models import get_model
from vehicles.scenario import ScenarioError, load_scenario

MODEL = get_model("bluerov2")
SCENARIO = resources.scenario("piloted-leader")
U, R = 0.5, math.radians(3.0)  # m/s, rad/s


def turning(t: float, r: float = R, start=(0.0, 0.0, 2.0), yaw0: float = 0.3, w: float = 0.0):
    """A steady turn (a straight when r = 0) through `start` at t = 0: eta and nu at t."""
    psi = yaw0 + r * t
    along = t * np.sinc(r * t / math.pi)
    across = t * (r * t / 2) * np.sinc(r * t / (2 * math.pi)) ** 2
    north = start[0] + U * (math.cos(yaw0) * along - math.sin(yaw0) * across)
    east = start[1] + U * (math.sin(yaw0) * along + math.cos(yaw0) * across)
    return np.array([north, east, start[2] + w * t, 0.0, 0.0, psi]), np.array([U, 0.0, w, 0.0, 0.0, r])


def fly(leader, times, motion=turning, noise=None, rng=None):
    plan = None
    for t in times:
        eta, nu = motion(t)
        if noise is not None:
            eta = eta + np.concatenate([rng.normal(0.0, noise, 3), [0.0, 0.0], rng.normal(0.0, noise / 10, 1)])
        x = MODEL.initial_state(eta, nu)
        out = leader.step(t, x)
        plan = leader.plan(t, x)
    return out, plan


@pytest.mark.parametrize("r, w", [(0.0, 0.0), (R, 0.0), (-2 * R, 0.05)])
def test_a_steady_straight_turn_or_climb_is_predicted_to_the_end_of_the_horizon(r, w):
    leader = PilotedLeader(MODEL, 1.0, 40)
    out, plan = fly(leader, np.arange(0.0, 12.0), lambda t: turning(t, r, w=w))
    assert out.status == "solved" and out.mode == "piloted"
    assert np.array_equal(out.u, MODEL.neutral_input)  # the pilot flies: the command is not sent
    truth = np.array([turning(t, r, w=w)[0] for t in plan.times])
    assert np.max(np.abs(plan.eta[:, 0:3] - truth[:, 0:3])) < 1e-4
    assert np.max(np.abs(plan.eta[:, 5] - truth[:, 5])) < 1e-6
    assert np.allclose(plan.nu[:, [0, 1, 2, 5]], [U, 0.0, w, r], atol=1e-5)
    assert plan.spread is not None and plan.spread[-1] < 1e-3  # exact states: nothing left over


def test_the_spread_grows_with_the_horizon_and_covers_the_prediction_error_of_noisy_states():
    """Positions 5 cm off at random: the spread is 1-sigma of the distance from the truth, so about 95 % of the
    predictions fall within twice it, at each horizon; and it grows with the horizon."""
    rng = np.random.default_rng(7)
    inside, trials = np.zeros(3), 300
    for _ in range(trials):
        leader = PilotedLeader(MODEL, 1.0, 40, PilotedConfig(window_s=10.0))
        _, plan = fly(leader, np.arange(0.0, 12.0), noise=0.05, rng=rng)
        assert np.all(np.diff(plan.spread) >= 0)
        for i, k in enumerate((0, 6, 20)):
            error = np.linalg.norm(plan.eta[k, 0:3] - turning(plan.times[k])[0][0:3])
            inside[i] += error <= 2.0 * plan.spread[k]
    share = inside / trials
    print("share within twice the spread at 0, 6, 20 s ahead:", share)
    assert np.all(share >= 0.85) and np.all(share <= 0.999), share


def test_a_change_of_manoeuvre_widens_the_spread():
    """Straight, then a turn: once the turn is in the window the fit's residuals grow, and with them the spread."""
    def straight_then_turn(t):
        return turning(t, 0.0) if t <= 10.0 else turning(t - 10.0, R, start=turning(10.0, 0.0)[0][0:3])

    steady = fly(PilotedLeader(MODEL, 1.0, 40), np.arange(0.0, 11.0), straight_then_turn)[1]
    changing = fly(PilotedLeader(MODEL, 1.0, 40), np.arange(0.0, 14.0), straight_then_turn)[1]
    assert changing.spread[20] > 100 * max(steady.spread[20], 1e-6) and changing.spread[20] > 0.1


def test_the_misses_of_recent_plans_widen_the_spread_until_they_are_forgotten():
    """Straight, a 45 degree turn, straight: on the straight after the turn the fit alone is sure again (exact
    states), but the plans made before and in the turn missed by metres 20 s ahead, and for memory_s the spread says
    so; once those misses are older than memory_s, it is the fit's again."""
    def path(t):
        if t <= 20.0:
            return turning(t, 0.0)
        if t <= 35.0:
            return turning(t - 20.0, R, start=turning(20.0, 0.0)[0][0:3])
        turned = turning(15.0, R, start=turning(20.0, 0.0)[0][0:3])[0]
        return turning(t - 35.0, 0.0, start=turned[0:3], yaw0=turned[5])

    config = PilotedConfig(window_s=4.0, memory_s=30.0)
    remembering, forgetting = PilotedLeader(MODEL, 1.0, 40, config), PilotedLeader(MODEL, 1.0, 40,
                                                                                    PilotedConfig(window_s=4.0,
                                                                                                  memory_s=0.0))
    after = fly(remembering, np.arange(0.0, 50.0), path)[1]
    plans = {t: fly(forgetting, [t], path)[1] for t in np.arange(0.0, 50.0)}
    alone = plans[49.0]
    # the plans fitted over a whole window (from 4 s) whose 20 s lead came within the last 30 s: their misses
    missed = [np.sum((plans[t].eta[20, 0:3] - path(t + 20.0)[0][0:3]) ** 2) for t in np.arange(4.0, 30.0)
              if t + 20.0 >= 49.0 - 30.0]
    assert alone.spread[20] < 0.01 and after.spread[20] >= math.sqrt(np.mean(missed)) - 1e-9 > 1.0
    assert np.allclose(after.eta, alone.eta)  # the same prediction, only less sure
    later = fly(remembering, np.arange(50.0, 115.0), path)[1]
    assert later.spread[20] < 0.01


def test_first_ticks_hold_the_state_and_stale_states_are_carried_on_not_learned():
    leader = PilotedLeader(MODEL, 1.0, 40)
    out, plan = fly(leader, [0.0])
    assert out.mode == "piloted/held" and plan.spread is None
    assert np.allclose(plan.eta[1, 0:2], turning(0.0)[0][0:2] + U * np.array([math.cos(0.3), math.sin(0.3)]))
    fly(leader, np.arange(1.0, 10.0))
    fresh = leader.plan(9.0, MODEL.initial_state(*turning(9.0)))
    leader.measurement_fresh = False  # a bridge's telemetry fault: the state it gives is the last one, frozen
    frozen = MODEL.initial_state(*turning(9.0))
    out = leader.step(12.0, frozen)
    carried = leader.plan(12.0, frozen)
    assert out.status == "stale_state"
    assert np.allclose(carried.eta[0], fresh.sample(np.array([12.0]))[0], atol=1e-6)  # where it will be by now
    assert carried.spread[0] > fresh.spread[0]


def test_a_state_that_is_not_finite_is_refused_and_the_last_plan_stands():
    leader = PilotedLeader(MODEL, 1.0, 40)
    _, plan = fly(leader, np.arange(0.0, 5.0))
    bad = MODEL.initial_state(*turning(5.0))
    bad[0] = math.nan
    assert leader.step(5.0, bad).status == "invalid_input"
    assert leader.plan(5.0, bad) is plan
    assert leader.step(6.0, np.zeros(3)).status == "invalid_input"


def _piloted(**changes):
    data = tomllib.loads(SCENARIO.read_text())
    data["vehicles"][0].update(changes)
    return data


def test_the_piloted_leader_scenario_builds_a_piloted_leader():
    scenario = load_scenario(_piloted(), "piloted.toml")
    spec = scenario.leader
    assert (spec.controller, spec.backend, spec.program, spec.piloted.window_s) == ("piloted", "mavlink", None, 4.0)
    assert isinstance(VehicleAgent(spec, scenario).controller, PilotedLeader)


@pytest.mark.parametrize("changes, error", [
    ({"backend": "sim", "connection": None, "bridge": None},
     r"vehicles\[0\]\.controller: 'piloted' needs backend 'mavlink'"),
    ({"program": [{"t": 0.0, "surge": 10.0}]}, r"vehicles\[0\]\.program: not on a piloted leader"),
    ({"announce_s": 5.0}, r"vehicles\[0\]\.announce_s: not on a piloted leader"),
    ({"piloted": {"window_s": math.nan}}, r"vehicles\[0\]\.piloted\.window_s: expected"),
    ({"piloted": {"window_s": 0.0}}, r"vehicles\[0\]\.piloted\.window_s: expected"),
    ({"piloted": {"window_s": 1.5}}, r"vehicles\[0\]\.piloted\.window_s: expected at least two control periods"),
    ({"piloted": {"window": 5.0}}, r"vehicles\[0\]\.piloted: unknown field 'window'"),
    ({"controller": "program", "program": [{"t": 0.0, "surge": 10.0}], "piloted": {}},
     r"vehicles\[0\]\.piloted: only on a piloted leader"),
])
def test_a_bad_piloted_leader_is_refused_by_name(changes, error):
    data = _piloted(**changes)
    data["vehicles"][0] = {k: v for k, v in data["vehicles"][0].items() if v is not None}
    with pytest.raises(ScenarioError, match=error):
        load_scenario(data, "piloted.toml")
