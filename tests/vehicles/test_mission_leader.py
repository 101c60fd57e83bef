"""The mission leader alone on the REMUS 100's simulated plant: a short survey in a cross current flown on its lines,
waypoints passed within their acceptance radius, its plan the motion it then flies, and its fallbacks."""

import math
import tomllib

import numpy as np
import pytest

from fleet import resources
from vehicles.agent import VehicleAgent
from vehicles.control import mission_leader as mission_leader_module
from vehicles.control.mission_leader import MissionLeader
from vehicles.mission import Line, MissionTable, build_mission
from vehicles.models import get_model, make_env
from vehicles.plant import PlantTable, SimulatedPlant, plant_model
from vehicles.scenario import load_scenario
from vehicles.schema import decode

REMUS = get_model("remus100")
START = REMUS.initial_state([0.0, 0.0, 20.0, 0.0, 0.0, 0.0], [1.5, 0.0, 0.0, 0.0, 0.0, 0.0], [896.0, 0.0, 0.0])
ACROSS = make_env(np.array([0.0, 0.2, 0.0]))  # 0.2 m/s toward the east, across the north-south lanes
SURVEY = {"items": [{"kind": "survey", "origin": [0.0, 0.0], "leg_m": 200.0, "spacing_m": 40.0, "lanes": 3,
                     "depth": 20.0, "speed": 1.5}], "turn_radius_m": 30.0}


def leader_for(table, x0=START):
    mission = build_mission(decode(table, MissionTable), REMUS, tuple(x0[0:3]))
    return MissionLeader(REMUS, mission, 1.0, 40, u0=x0[12:15])


def fly(leader, seconds, x0=START, env=ACROSS, plan_at=(), model=REMUS):
    """The leader on its plant (of ``model``), a plan after every period as a vehicle sends it; the states at each
    second, the element flown from each, the statuses, and the plans of the ticks in ``plan_at``."""
    plant = SimulatedPlant(model, x0, 0.05)
    states, flown, statuses, plans = [plant.state()], [], [], {}
    for k in range(seconds):
        out = leader.step(float(k), plant.state())
        flown.append(leader.guidance.state.index)
        statuses.append(out.status)
        states.append(plant.apply(out.u, env, 1.0))
        plan = leader.plan(k + 1.0, plant.state())
        if k + 1 in plan_at:
            plans[k + 1] = plan
    return np.array(states), np.array(flown), statuses, plans


@pytest.fixture(scope="module")
def survey_flight():
    leader = leader_for(SURVEY)
    return leader, *fly(leader, 640, plan_at=(60, 140, 200, 300, 450))


def test_a_short_survey_in_a_cross_current_is_flown_on_its_lines(survey_flight):
    """Three lanes of 200 m, 40 m apart, at 1.5 m/s in 0.2 m/s across: on each lane, from 40 s after its start
    (the turn's exit settled), the cross-track error is at most 0.2 m RMS; the depth is held and every status is
    "solved"."""
    leader, states, flown, statuses, _ = survey_flight
    mission = leader.mission
    lanes = [leg for leg in mission.legs if leg.kind == "leg"]
    assert len(lanes) == 3
    for lane in lanes:
        ticks = np.flatnonzero(flown == mission.elements.index(lane))
        assert len(ticks) > 120  # flown over its length at about 1.5 m/s
        settled = ticks[ticks >= ticks[0] + 40]
        cross = np.array([lane.locate(*states[k, 0:2])[1] for k in settled])
        assert math.sqrt(np.mean(cross**2)) <= 0.2, lane.index
    assert np.all(np.abs(states[60:, 2] - 20.0) < 0.1)
    assert set(statuses) == {"solved"}
    assert sorted(set(flown)) == list(range(len(mission.elements)))  # every element, the final one last


def test_the_plan_is_the_motion_then_flown(survey_flight):
    """The plan sent at a tick, on a lane and in a turn, against the states the leader then reaches: within a few
    centimetres over the 40 s horizon once its estimate of the current has settled."""
    leader, states, flown, _, plans = survey_flight
    for k, plan in plans.items():
        flown_then = states[k:k + 41, 0:3]
        error = np.linalg.norm(plan.eta[: len(flown_then), 0:3] - flown_then, axis=1)
        assert error.max() < 0.05, (k, error.max())
    turning = [k for k in plans if leader.mission.elements[flown[k]].kind == "turn"]
    assert turning  # one of them previews a turn: its plan turns by tens of degrees
    k = turning[0]
    assert abs(math.remainder(plans[k].eta[-1, 5] - plans[k].eta[0, 5], 2 * math.pi)) > math.radians(30)


def test_waypoints_are_passed_within_their_acceptance_radius():
    table = {"items": [{"kind": "waypoint", "north": 150.0, "east": 0.0, "depth": 20.0, "speed": 1.5,
                        "acceptance_m": 3.0},
                       {"kind": "waypoint", "north": 150.0, "east": 150.0, "depth": 25.0, "speed": 1.5,
                        "acceptance_m": 3.0},
                       {"kind": "waypoint", "north": 0.0, "east": 150.0, "depth": 20.0, "speed": 1.2,
                        "acceptance_m": 3.0}],
             "final": "loiter", "turn_radius_m": 30.0}
    leader = leader_for(table)
    states, flown, statuses, _ = fly(leader, 560)
    waypoints = [(i["north"], i["east"]) for i in table["items"]]
    for wp in waypoints:
        assert np.min(np.hypot(states[:, 0] - wp[0], states[:, 1] - wp[1])) <= 3.0
    assert len(leader.guidance.state.passed) == 3 and max(leader.guidance.state.passed) <= 3.0
    assert leader.guidance.kind == "station" and set(statuses) == {"solved"}
    circling = states[-60:, 0:2] - np.array(waypoints[-1])
    assert np.all(np.abs(np.hypot(*circling.T) - 30.0) < 3.0)  # loitering about the last waypoint


def test_a_leader_that_cannot_predict_sends_its_own_motion_and_flies_the_safe_command(monkeypatch):
    leader = leader_for(SURVEY)
    x = START.copy()
    leader.step(0.0, x)
    real = mission_leader_module.rollout
    monkeypatch.setattr(mission_leader_module, "rollout", lambda *a: np.full_like(real(*a), np.nan))
    plan = leader.plan(1.0, x)
    assert np.allclose(plan.eta[:, 0], x[0] + 1.5 * (plan.times - 1.0))  # its own motion, held
    before = leader.u_prev.copy()
    out = leader.step(1.0, x)
    assert out.status == "prediction_not_finite" and out.mode == "fallback"
    assert out.u[0] == before[0] and abs(out.u[1]) <= abs(before[1])  # propeller held, fins eased
    monkeypatch.setattr(mission_leader_module, "rollout", real)
    assert np.all(np.isfinite(leader.plan(2.0, x).eta))
    out = leader.step(2.0, x)
    assert out.status == "solved" and out.mode == "mission/leg"


@pytest.mark.parametrize("bad", [np.full(15, np.nan), np.zeros(7)])
def test_an_invalid_state_gives_the_safe_command(bad):
    leader = leader_for(SURVEY)
    out = leader.step(0.0, bad)
    assert out.status == "invalid_input" and out.mode == "fallback" and np.all(np.isfinite(out.u))


def test_the_agent_flies_a_scenarios_mission_leader():
    path = resources.scenario("survey-remus")
    scenario = load_scenario(tomllib.loads(path.read_text()), "survey-remus.toml")
    agent = VehicleAgent(scenario.leader, scenario)
    assert isinstance(agent.controller, MissionLeader)
    result = agent.tick(0.0, scenario.leader.x0, None, [])
    assert result.output.status == "solved" and result.output.mode == "mission/transit"  # its run-in to lane 1
    assert isinstance(agent.controller.guidance.element, Line)
    assert np.all(np.abs(result.command - np.array([896.0, 0.0, 0.0])) <= REMUS.input_rate)


def test_a_plant_that_differs_from_its_model_still_flies_its_lines_and_its_plan():
    """30 % more drag, 10 % less thrust, 20 % less fin lift than the model the leader predicts with: the guidance's
    own current and the autopilot's integrators keep each lane within 0.2 m RMS, and the plan, predicted with the
    estimator's current and force, stays within 0.2 m of the motion flown over its 40 s on the lanes. Entering a
    turn it is off by up to 2 m at 40 s: the weaker fins turn the plant in more slowly than the model, and the
    estimator's yaw moment was learnt at another rudder angle (vehicles/control/estimator.py)."""
    plant = plant_model(REMUS, PlantTable(drag=1.3, thrust=0.9, fin_lift=0.8))
    leader = leader_for({**SURVEY, "items": [{**SURVEY["items"][0], "lanes": 2}]})
    states, flown, statuses, plans = fly(leader, 420, plan_at=(100, 140, 300, 380), model=plant)
    for lane in [leg for leg in leader.mission.legs if leg.kind == "leg"]:
        ticks = np.flatnonzero(flown == leader.mission.elements.index(lane))
        cross = np.array([lane.locate(*states[k, 0:2])[1] for k in ticks[ticks >= ticks[0] + 40]])
        assert math.sqrt(np.mean(cross**2)) <= 0.2
    error = {k: np.linalg.norm(plan.eta[:, 0:3] - states[k:k + 41, 0:3], axis=1).max() for k, plan in plans.items()}
    assert leader.mission.elements[flown[140]].kind == "turn"
    assert max(error[100], error[300], error[380]) < 0.2 and error[140] < 2.5, error
    assert set(statuses) == {"solved"}


def test_a_bluerov2_keeps_station_on_the_point_itself_facing_as_it_came():
    """A thruster vehicle hovers: on a station it holds the point (within 0.1 m) at the heading it arrived with,
    where a heading taken from its bearing to the point would swing round as it reached it; then it goes on."""
    rov = get_model("bluerov2")
    x0 = rov.initial_state([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])
    table = {"items": [{"kind": "station", "north": 20.0, "east": 0.0, "depth": 5.0, "speed": 0.5,
                        "duration_s": 100.0},
                       {"kind": "waypoint", "north": 20.0, "east": 40.0, "depth": 5.0, "speed": 0.5}],
             "turn_radius_m": 5.0}
    mission = build_mission(decode(table, MissionTable), rov, tuple(x0[0:3]))
    leader = MissionLeader(rov, mission, 1.0, 40)
    states, flown, statuses, _ = fly(leader, 200, x0=x0, env=make_env(np.array([0.0, 0.05, 0.0])), model=rov)
    on_station = np.flatnonzero(flown == mission.elements.index(mission.elements[1]))
    held = states[on_station[30:] + 1]  # from 30 s after it arrived
    assert held.shape[0] >= 50 and set(statuses) == {"solved"}
    assert np.max(np.hypot(held[:, 0] - 20.0, held[:, 1])) < 0.1
    assert np.ptp(np.degrees(held[:, 5])) < 1.0 and np.max(np.abs(np.degrees(held[:, 11]))) < 0.5
    assert states[-1, 1] > 20.0  # on to the waypoint after the station
