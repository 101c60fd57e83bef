"""The follower MPC: safe on bad input, and every hard constraint holds in closed loop."""

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from fleet.cases import case1, case1_parts
from fleet.resources import scenarios
from fleet.simulation import Simulation
from vehicles.control.mpc import Limits, MpcConfig, MpcFollower, Weights, safe_command
from vehicles.control.reference import Plan
from vehicles.formation import FormationSchedule, Phase
from vehicles.metrics import formation_errors, steady_state_error
from vehicles.models import get_model
from vehicles.scenario import load_scenario


@pytest.fixture(scope="module")
def remus():
    return get_model("remus100")


def make_follower(remus):
    schedule = FormationSchedule((Phase(0.0, {"auv1": (-10.0, 10.0, 0.0)}),))
    follower = MpcFollower(remus, "auv1", schedule, MpcConfig())
    follower.reset(np.array([896.0, 0.0, 0.0]))
    leader = Plan.from_state(0.0, np.array([0, 0, 20, 0, 0, 0.0]), np.array([1.5, 0, 0, 0, 0, 0.0]), 40.0, 1.0)
    return follower, leader


def within_bounds(model, u):
    return np.all(np.isfinite(u)) and np.all(u >= model.input_lower - 1e-9) and np.all(u <= model.input_upper + 1e-9)


def test_nan_state_gives_the_safe_command(remus):
    follower, leader = make_follower(remus)
    x = remus.initial_state(eta=[-10, 10, 20, 0, 0, 0], nu=[1.5, 0, 0, 0, 0, 0], actuators=[896, 0, 0])
    x[7] = math.nan
    out = follower.step(0.0, x, leader)
    assert out.mode == "fallback" and out.status == "invalid_input"
    assert within_bounds(remus, out.u)


def test_wrong_state_size_and_infinite_time_give_the_safe_command(remus):
    follower, leader = make_follower(remus)
    assert follower.step(0.0, np.zeros(3), leader).mode == "fallback"
    x = remus.initial_state(nu=[1.5, 0, 0, 0, 0, 0])
    assert follower.step(math.inf, x, leader).mode == "fallback"


def test_non_finite_reference_is_rejected():
    with pytest.raises(ValueError, match="non-finite"):
        Plan(np.array([0.0, 1.0]), np.full((2, 6), math.nan), np.zeros((2, 6)))


def test_solved_step_reports_timing_and_stays_in_bounds(remus):
    follower, leader = make_follower(remus)
    x = remus.initial_state(eta=[0, 20, 20, 0, 0, 0], nu=[1.5, 0, 0, 0, 0, 0], actuators=[896, 0, 0])
    out = follower.step(0.0, x, leader)
    assert out.status == "solved" and out.mode == "mpc"
    assert within_bounds(remus, out.u) and out.solve_ms > 0 and out.qp_ms > 0
    assert out.plan.shape == (41, 6) and np.all(np.isfinite(out.plan))


def test_unknown_follower_is_an_error(remus):
    schedule = FormationSchedule((Phase(0.0, {"auv1": (-10.0, 10.0, 0.0)}),))
    with pytest.raises(ValueError, match="not in the formation schedule"):
        MpcFollower(remus, "auv9", schedule)


@pytest.fixture(scope="module")
def case1_run():
    sim = Simulation(case1())
    return sim, sim.run()


def test_hard_constraints_hold_at_every_step_in_closed_loop(case1_run):
    sim, log = case1_run
    for vid in ("auv1", "auv2"):
        model = sim.scenario.vehicle(vid).model
        commands = np.array(log.vehicles[vid].commands)
        assert all(within_bounds(model, u) for u in commands)
        steps = np.abs(np.diff(np.vstack([sim.scenario.vehicle(vid).x0[12:15], commands]), axis=0))
        assert np.all(steps <= model.input_rate * sim.scenario.ts + 1e-6)
        assert set(log.vehicles[vid].status) == {"solved"}
        states = log.states(vid)
        speed = np.hypot(states[:, 6], states[:, 7])
        cfg = sim.scenario.vehicle(vid).mpc
        assert np.all(np.abs(states[:, 11]) <= speed / cfg.limits.min_turn_radius + 1e-3)  # turning radius
        assert np.all(np.abs(states[:, 4]) <= math.radians(cfg.limits.max_pitch_deg))


def test_case1_steady_state_error_is_within_ten_centimetres_in_every_part(case1_run):
    sim, log = case1_run
    leader = log.states("auv0")
    for vid in ("auv1", "auv2"):
        errors = formation_errors(log.times, leader[:, 0:6], log.states(vid)[:, 0:6], sim.scenario.schedule, vid)
        for part, start, end in case1_parts():
            steady = steady_state_error(log.times, errors, start, end)
            assert np.all(steady <= 0.1), (vid, part, steady)


def test_increment_factors_of_the_wrong_size_are_an_error(remus):
    schedule = FormationSchedule((Phase(0.0, {"auv1": (-10.0, 10.0, 0.0)}),))
    with pytest.raises(ValueError, match="increment_factors needs 3"):
        MpcFollower(remus, "auv1", schedule, MpcConfig(weights=Weights(increment_factors=(1.0, 2.0))))


def test_the_safe_command_holds_only_what_the_model_says_to_hold():
    remus, rov = get_model("remus100"), get_model("bluerov2")
    u = safe_command(remus, np.array([900.0, 0.4, -0.4]), 1.0)
    assert u[0] == 900.0 and abs(u[1]) < 0.4 and abs(u[2]) < 0.4  # propeller held, fins eased toward neutral
    demand = np.array([50.0, -30.0, 40.0, 10.0])
    eased = safe_command(rov, demand, 0.01)  # a thruster vehicle eases every axis toward zero force
    assert np.all(np.abs(eased) < np.abs(demand)) and np.all(np.sign(eased) == np.sign(demand))


def test_a_controller_starts_from_the_command_that_holds_the_actuators():
    rov = get_model("bluerov2")
    from vehicles.models.bluerov2 import allocate

    demand = np.array([20.0, -10.0, 15.0, 3.0])
    thrusts = allocate(demand, rov.params)
    assert np.allclose(rov.command_holding(thrusts), demand, atol=1e-6)
    remus = get_model("remus100")
    assert np.array_equal(remus.command_holding(np.array([896.0, 0.1, 0.0])), [896.0, 0.1, 0.0])


def test_configs_take_numbers_from_code_as_well_as_from_scenarios():
    """Arrays and numpy scalars, as code passes them, are as good as a scenario's lists and floats; garbage is not."""
    from vehicles.control.pid import PidConfig

    assert MpcConfig(weights=Weights(increment_factors=np.ones(3))).weights.increment_factors == (1.0, 1.0, 1.0)
    assert PidConfig(ts=np.float32(1.0), k_speed_p=np.int64(300)).ts == 1.0
    with pytest.raises(ValueError, match=r"PidConfig: k_avoid: expected >= 0"):
        PidConfig(k_avoid=float("nan"))
    with pytest.raises(ValueError, match=r"Weights: increment_factors\[1\]: expected >= 0"):
        Weights(increment_factors=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match=r"MpcConfig: n_c 5 is longer than the prediction horizon n_p 4"):
        MpcConfig(n_p=4, n_c=5)
    with pytest.raises(ValueError, match=r"MpcConfig: n_p: expected <= 199"):
        MpcConfig(n_p=200)
    with pytest.raises(ValueError, match=r"Limits: cone_mode: expected one of"):
        Limits(cone_mode="sometimes")


def test_every_field_of_the_config_is_read_from_its_table():
    """A table with every field set (none at its default) decodes to exactly those values: no field is ignored."""
    from vehicles.schema import decode

    table = {"n_p": 30, "n_c": 3, "n_sub": 5, "relinearise_every": 4, "preview": False, "schedule_preview": 30.0,
             "estimate_current": False, "estimate_force": False,
             "weights": {"increment": 10.0, "increment_factors": [1.0, 2.0, 3.0], "position": [1.0, 2.0, 3.0],
                         "heading": 4.0, "bow_heading": 1.5, "pitch": 5.0, "surge": 6.0, "horizon_decay": 7.0,
                         "slack_linear": 8.0,
                         "slack_quadratic": 9.0},
             "limits": {"min_input": [100.0, -1.0, -1.0], "trust_region": [0.1, 0.2, 0.3], "min_turn_radius": 5.0,
                        "max_pitch_deg": 20.0, "sensor_cone_deg": 45.0, "cone_mode": "always", "min_separation": 4.0,
                        "separation_horizon": 6.0},
             "approach": {"speed": 0.1, "clearance": 5.0, "taper": 20.0, "catch_up_speed": 0.2,
                          "catch_up_distance": 10.0},
             "loop": {"radius": 15.0, "trigger": 12.0, "depth_trigger": 3.0, "min_speed": 0.6, "max_speed": 1.4,
                      "descent": 0.2},
             "trim": {"time_constant": 40.0, "gate": 1.5, "settle": 0.2, "max_offset": 0.7}}
    import msgspec

    def plain(config):
        return msgspec.json.decode(msgspec.json.encode(config))

    assert plain(decode(table, MpcConfig)) == {"ts": 1.0, **table}
    default = plain(MpcConfig())
    assert all(default[k] != v for k, v in table.items() if not isinstance(v, dict))
    assert all(default[g][k] != v for g in ("weights", "limits", "approach", "loop", "trim")
               for k, v in table[g].items())


def _abeam_step(remus, **config):
    """One step of a follower level with its leader, 10 m to starboard: the leader is 90 degrees off its bow,
    outside the 60 degree sensor cone, and so is the slot's view of it."""
    schedule = FormationSchedule((Phase(0.0, {"auv1": (0.0, 10.0, 0.0)}),))
    follower = MpcFollower(remus, "auv1", schedule, MpcConfig(**config))
    follower.reset(np.array([896.0, 0.0, 0.0]))
    leader = Plan.from_state(0.0, np.array([0, 0, 20, 0, 0, 0.0]), np.array([1.5, 0, 0, 0, 0, 0.0]), 40.0, 1.0)
    x = remus.initial_state(eta=[0, 10, 20, 0, 0, 0], nu=[1.5, 0, 0, 0, 0, 0], actuators=[896, 0, 0])
    out = follower.step(0.0, x, leader)
    assert out.status == "solved"
    return out


def test_the_cone_mode_decides_when_the_sensor_cone_binds(remus):
    always = _abeam_step(remus, limits=Limits(cone_mode="always"))
    assert always.slack["cone"] > 1e-3  # the cone cannot hold at once: its slack pays for it
    for mode in ("when_consistent", "off"):  # the slot itself does not see the leader in the cone / no cone
        assert _abeam_step(remus, limits=Limits(cone_mode=mode)).slack["cone"] <= 1e-9, mode


def test_a_free_response_turned_past_abeam_gives_no_cone_row():
    """The cone's rows come from the free response: an instant where it has turned the leader beyond abeam (the
    held inputs' tail) gets none, one inside or just outside the cone gets its bearing (headings unwrapped)."""
    from vehicles.control.rows import cone_terms

    headings = np.array([0.0, 0.2, -1.3, 2.0, 2.0 * math.pi + 0.1])  # now, then instants 1..4
    free = np.zeros((len(headings), 12))
    free[:, 5] = headings
    sens = np.ones((len(headings), 12, 2))
    leader = np.zeros((len(headings), 3))
    leader[:, 0] = 10.0  # 10 m north of the vehicle
    angles, grads = cone_terms(leader, free, sens, free[:, 0:3], np.zeros(len(headings)), math.radians(60), True)
    assert angles.shape == (3,) and np.allclose(angles, [-0.2, 1.3, -0.1]) and grads.shape == (3, 2)


def test_a_follower_astern_of_a_turning_mission_leader_settles_in_its_slot():
    """The survey cut to two lanes: the follower 10 m astern of its leader within 0.1 m of its slot on the second
    lane, at currents a hair apart. The cone rows of the free response's held-input tail, which switch sides from
    one solve to the next, made it chatter about its slot in some of them (up to 2.5 m)."""
    data = tomllib.loads(scenarios()["survey-remus"].read_text())
    data["duration"] = 660.0
    data["vehicles"][0]["mission"]["items"][0]["lanes"] = 2
    for speed in (0.1998, 0.1999, 0.2, 0.201):
        data["environment"]["current"]["speed"] = speed
        sim = Simulation(load_scenario(data))
        log = sim.run()
        errors = formation_errors(log.times, log.states("auv0")[:, 0:6], log.states("auv2")[:, 0:6],
                                  sim.scenario.schedule, "auv2")
        assert np.all(steady_state_error(log.times, errors, 580.0, 660.0) <= 0.1), speed


def test_without_current_estimation_the_controller_assumes_still_water(remus):
    assert np.array_equal(_abeam_step(remus, estimate_current=False).current_estimate, np.zeros(3))


def test_without_preview_the_reference_is_the_slot_now_and_no_loop_starts(remus):
    from vehicles.control.dropback import LoopSettings
    from vehicles.control.reference import follower_reference

    schedule = FormationSchedule((Phase(0.0, {"auv1": (-10.0, 10.0, 0.0)}),))
    leader = Plan.from_state(0.0, np.array([0, 0, 20, 0, 0, 0.0]), np.array([1.5, 0, 0, 0, 0, 0.0]), 40.0, 1.0)
    fixed = follower_reference(schedule, "auv1", leader, 0.0, 1.0, 40, np.zeros(3), preview=False)
    moving = follower_reference(schedule, "auv1", leader, 0.0, 1.0, 40, np.zeros(3), preview=True)
    assert np.allclose(fixed.position, fixed.position[0]) and np.allclose(fixed.position[0], [-10.0, 10.0, 20.0])
    assert moving.position[-1, 0] == pytest.approx(-10.0 + 1.5 * 40.0)
    follower = MpcFollower(remus, "auv1", schedule, MpcConfig(preview=False, loop=LoopSettings(radius=15.0)))
    x = remus.initial_state(eta=[40, 10, 20, 0, 0, 0], nu=[1.5, 0, 0, 0, 0, 0], actuators=[896, 0, 0])
    assert follower.step(0.0, x, leader).status == "solved" and follower.loop is None  # 50 m ahead, no loop


def test_the_schedule_preview_looks_ahead_at_the_next_phase_only_as_far_as_it_is_asked():
    from vehicles.control.reference import follower_reference

    schedule = FormationSchedule((Phase(0.0, {"auv1": (-10.0, 10.0, 0.0)}), Phase(10.0, {"auv1": (-10.0, -10.0, 0.0)})))
    leader = Plan.from_state(0.0, np.array([0, 0, 20, 0, 0, 0.0]), np.array([1.5, 0, 0, 0, 0, 0.0]), 40.0, 1.0)
    now = follower_reference(schedule, "auv1", leader, 0.0, 1.0, 20, np.zeros(3), schedule_preview=0.0)
    whole = follower_reference(schedule, "auv1", leader, 0.0, 1.0, 20, np.zeros(3), schedule_preview=None)
    part = follower_reference(schedule, "auv1", leader, 0.0, 1.0, 20, np.zeros(3), schedule_preview=5.0)
    assert np.allclose(now.position[:, 1], 10.0) and np.allclose(part.position[:, 1], 10.0)
    assert np.allclose(whole.position[:10, 1], 10.0) and np.allclose(whole.position[10:, 1], -10.0)


def test_a_plans_clearance_is_kept_beyond_the_separation(remus):
    """A lost neighbour's last plan carries a clearance (fleet/nodes/vehicle.py): the follower keeps that much more
    than its separation from it."""
    x = remus.initial_state(eta=[-10, 10, 20, 0, 0, 0], nu=[1.5, 0, 0, 0, 0, 0], actuators=[896, 0, 0])
    beside = Plan.from_state(0.0, np.array([-10, 15, 20, 0, 0, 0.0]), np.array([1.5, 0, 0, 0, 0, 0.0]), 40.0, 1.0)
    slack = {}
    for clearance in (0.0, 4.0):  # 5 m away: beyond the 3 m separation, within 3 + 4
        follower, leader = make_follower(remus)
        out = follower.step(0.0, x, leader, [replace(beside, clearance=clearance)])
        assert out.status == "solved"
        slack[clearance] = out.slack["separation"]
    assert slack[0.0] < 1e-6 < 0.1 < slack[4.0]


@pytest.mark.parametrize("spread", [0.0, 2.5])
def test_a_leader_plan_that_may_be_off_by_its_spread_is_kept_that_much_farther_away(remus, spread):
    """A slot 4 m astern of the leader, 1 m beyond the 3 m separation: held as it is when the leader's plan is sure,
    dropped back to the separation plus the plan's spread (a piloted leader's uncertainty) when it is not."""
    from vehicles.models import make_env
    from vehicles.plant import SimulatedPlant

    schedule = FormationSchedule((Phase(0.0, {"auv1": (-4.0, 0.0, 0.0)}),))
    follower = MpcFollower(remus, "auv1", schedule, MpcConfig())
    follower.reset(np.array([896.0, 0.0, 0.0]))
    plant = SimulatedPlant(remus, remus.initial_state([-4, 0, 20, 0, 0, 0], [1.5, 0, 0, 0, 0, 0], [896, 0, 0]))
    gaps = []
    for k in range(50):
        t = float(k)
        leader = Plan.from_state(t, np.array([1.5 * t, 0, 20, 0, 0, 0.0]), np.array([1.5, 0, 0, 0, 0, 0.0]), 40.0, 1.0)
        leader = replace(leader, spread=np.full(len(leader.times), spread))
        out = follower.step(t, plant.state(), leader)
        plant.apply(out.u, make_env(), 1.0)
        gaps.append(float(np.hypot(*(plant.state()[0:2] - [1.5 * (t + 1.0), 0.0]))))
    assert out.status == "solved"
    if spread == 0.0:
        assert np.allclose(gaps[-10:], 4.0, atol=0.05)
    else:
        assert min(gaps[-10:]) >= 3.0 + spread - 0.1, gaps[-10:]
