"""A leader's mission table: read with every error naming its field, expanded into a path whose survey turns keep
their radius and join the lanes tangentially."""

import math
import tomllib

import numpy as np
import pytest

from fleet import resources
from vehicles.mission import Arc, Line, MissionTable, Station, SurveyItem, build_mission
from vehicles.models import get_model
from vehicles.scenario import ScenarioError, load_scenario
from vehicles.schema import decode

SURVEY = resources.scenario("survey-remus")
REMUS = get_model("remus100")


def survey(**changes):
    item = {"kind": "survey", "origin": [0.0, 0.0], "leg_m": 200.0, "spacing_m": 40.0, "lanes": 3, "depth": 20.0,
            "speed": 1.5, **changes}
    return {"items": [item], "turn_radius_m": 30.0}


def path_of(table, start=(0.0, 0.0, 20.0)):
    return build_mission(decode(table, MissionTable), REMUS, start)


def heading_in(e):
    """The direction of travel where an element starts."""
    if isinstance(e, Line):
        return e.course
    return e.start_bearing + math.copysign(math.pi / 2, e.sweep)


def heading_out(e):
    if isinstance(e, Line):
        return e.course
    return e.start_bearing + e.sweep + math.copysign(math.pi / 2, e.sweep)


def start_of(e):
    return np.array(e.start[0:2] if isinstance(e, Line) else e.point(0.0))


def end_of(e):
    return np.array(e.end[0:2] if isinstance(e, Line) else e.end)


@pytest.mark.parametrize("spacing, radius", [(40.0, 30.0), (40.0, 50.0), (80.0, 30.0), (60.0, 30.0)])
def test_the_survey_path_is_continuous_tangent_and_keeps_its_turn_radius(spacing, radius):
    mission = path_of({**survey(spacing_m=spacing), "turn_radius_m": radius})
    lanes = [e for e in mission.legs if e.kind == "leg"]
    assert len(lanes) == 3 and len(mission.turns) == 2 and mission.elements[-1].kind == "final"
    for a, b in zip(mission.elements, mission.elements[1:]):
        assert np.allclose(end_of(a), start_of(b), atol=1e-9)
        assert abs(math.remainder(heading_out(a) - heading_in(b), 2 * math.pi)) < 1e-9
    for lane, nxt in zip(lanes, lanes[1:]):
        assert lane.length == pytest.approx(200.0) and nxt.length == pytest.approx(200.0)
        assert abs(math.remainder(lane.course - nxt.course - math.pi, 2 * math.pi)) < 1e-9
        first = lanes[0].course  # each lane the spacing further to the first lane's starboard (turn = "right")
        across = np.subtract(nxt.end[0:2], lane.start[0:2]) @ [-math.sin(first), math.cos(first)]
        assert across == pytest.approx(spacing)
    arcs = [e for t in mission.turns for e in t.elements if isinstance(e, Arc)]
    assert min(a.radius for a in arcs) == pytest.approx(radius)  # no arc tighter than the turn radius
    if spacing < 2 * radius:  # the bulb runs past the leg end: by R + sqrt(4 R^2 - (d / 2 + R)^2)
        far = max(a.centre[0] + a.radius for a in arcs[:3])
        assert far - 200.0 == pytest.approx(radius + math.sqrt(4 * radius**2 - (spacing / 2 + radius) ** 2))


def test_a_left_survey_lies_to_port_and_the_legs_and_turns_are_indexed():
    mission = path_of(survey(turn="left", heading_deg=90.0), start=(-50.0, 0.0, 20.0))
    legs = mission.legs
    assert [leg.index for leg in legs] == list(range(len(legs)))
    assert [leg.kind for leg in legs] == ["transit", "leg", "leg", "leg"]  # the transit from the start
    assert legs[2].start[0] == pytest.approx(40.0)  # east-going first lane, the next 40 m to port: north
    assert [(t.after, t.before) for t in mission.turns] == [(1, 2), (2, 3)]


def test_waypoints_stations_and_final_actions():
    table = {"items": [{"kind": "waypoint", "north": 100.0, "east": 0.0, "depth": 10.0, "speed": 1.5},
                       {"kind": "station", "north": 100.0, "east": 200.0, "depth": 15.0, "speed": 1.2,
                        "duration_s": 120.0}],
             "final": "surface", "turn_radius_m": 30.0}
    mission = path_of(table, start=(0.0, 0.0, 5.0))
    kinds = [e.kind for e in mission.elements]
    assert kinds == ["transit", "transit", "station", "station"]
    station = mission.elements[2]
    assert isinstance(station, Station) and station.radius == 30.0 and station.duration == 120.0
    assert mission.elements[1].acceptance == 30.0  # the transit to a station ends on its circle
    final = mission.elements[-1]
    assert final.point[2] == 0.0 and math.isinf(final.duration)  # surface: keep circling, at depth 0
    hold = path_of({**table, "items": table["items"][:1], "final": "hold"}, start=(0.0, 0.0, 5.0)).elements[-1]
    assert isinstance(hold, Line) and hold.course == pytest.approx(0.0) and hold.start[2] == 10.0
    loiter = path_of({**table, "items": table["items"][:1], "final": "loiter"}, start=(0.0, 0.0, 5.0)).elements[-1]
    assert isinstance(loiter, Station) and loiter.point == (100.0, 0.0, 10.0) and loiter.radius == 30.0


BAD = [
    (lambda m: m["items"][0].update(speed=3.0), r"mission\.items\[0\]\.speed: expected a speed from 0\.2 to 2\.3"),
    (lambda m: m["items"][0].update(speed=float("nan")), r"mission\.items\[0\]\.speed: expected > 0\.0, got nan"),
    (lambda m: m["items"][0].update(depth=-1.0), r"mission\.items\[0\]\.depth: expected >= 0"),
    (lambda m: m["items"][0].update(depth=150.0), r"mission\.items\[0\]\.depth: expected a depth from 0 to 100 m"),
    (lambda m: m["items"][0].update(leg_m=40.0), r"mission\.items\[0\]\.leg_m: expected a leg longer than the turn"),
    (lambda m: m["items"][0].update(lanes=0), r"mission\.items\[0\]\.lanes: expected >= 1"),
    (lambda m: m["items"][0].update(turn="up"),
     r"mission\.items\[0\]\.turn: expected one of 'left', 'right', got 'up'"),
    (lambda m: m["items"][0].update(turn_speed=0.1), r"mission\.items\[0\]\.turn_speed: expected a speed from"),
    (lambda m: m["items"][0].update(colour="red"), r"mission\.items\[0\]: unknown field 'colour'; known: origin"),
    (lambda m: m["items"][0].update(kind="spiral"),
     r"mission\.items\[0\]\.kind: expected one of 'waypoint', 'survey', 'station', got 'spiral'"),
    (lambda m: m.update(turn_radius_m=10.0), r"mission\.turn_radius_m: expected at least 19\.\d m"),
    (lambda m: m.update(final="dive"), r"mission\.final: expected one of 'hold', 'loiter', 'surface'"),
    (lambda m: m.update(items=[]), r"mission\.items: expected length >= 1"),
    (lambda m: m["items"].insert(0, {"kind": "waypoint", "north": -50.0, "east": 0.0, "depth": 20.0, "speed": 1.5}),
     r"mission\.items\[0\]: expected a leg from the previous point longer than 50 m"),
    (lambda m: m["items"].append({"kind": "station", "north": 0.0, "east": 0.0, "depth": 20.0, "speed": 1.5,
                                  "duration_s": 60.0, "radius_m": 5.0}), r"mission\.items\[1\]\.radius_m: expected at"),
]


@pytest.mark.parametrize("change, message", BAD, ids=[m for _, m in BAD])
def test_a_bad_mission_is_refused_naming_its_field(change, message):
    data = tomllib.loads(SURVEY.read_text())
    change(data["vehicles"][0]["mission"])
    with pytest.raises(ScenarioError, match=r"bad\.toml: vehicles\[0\]\." + message):
        load_scenario(data, "bad.toml")


@pytest.mark.parametrize("change, message", [
    (lambda v: v.pop("mission"), r"vehicles\[0\]\.mission: missing: a mission leader flies its mission table"),
    (lambda v: v.update(program=[{"t": 0.0, "rpm": 896.0}]), r"vehicles\[0\]\.program: a mission leader flies its"),
    (lambda v: v.update(controller="program"), r"vehicles\[0\]\.mission: only on a leader with controller 'mission'"),
    (lambda v: v.update(announce_s=10.0), r"vehicles\[0\]\.announce_s: only on a program leader"),
])
def test_a_leader_flies_exactly_one_of_a_program_and_a_mission(change, message):
    data = tomllib.loads(SURVEY.read_text())
    change(data["vehicles"][0])
    with pytest.raises(ScenarioError, match=message):
        load_scenario(data, "bad.toml")


def test_the_shipped_survey_loads_with_its_path():
    scenario = load_scenario(tomllib.loads(SURVEY.read_text()), "survey-remus.toml")
    mission = scenario.leader.mission
    assert scenario.leader.controller == "mission" and scenario.leader.program is None
    lanes = [leg for leg in mission.legs if leg.kind == "leg"]
    assert len(lanes) == 6 and all(leg.length == pytest.approx(400.0) and leg.speed == 1.5 for leg in lanes)
    assert len(mission.turns) == 5 and all(e.speed == 1.2 for t in mission.turns for e in t.elements)
    assert scenario.environment.current.speed == 0.2 and len(scenario.followers) == 3


def test_a_mission_item_built_in_code_is_checked_too():
    with pytest.raises(ValueError, match="lanes: expected >= 1"):
        SurveyItem(origin=(0.0, 0.0), leg_m=100.0, spacing_m=40.0, lanes=0, depth=20.0, speed=1.5)
