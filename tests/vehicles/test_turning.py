"""The turning figures behind docs/mpc.md's bound on the paper-speed line-ups: measured, and the bound's algebra."""

import math

import pytest

from vehicles.models import get_model
from vehicles.turning import Turning, analyse, move_time, sideways_time, steady_turn


def test_a_small_sideways_move_takes_what_the_small_angle_formula_says():
    # heading rising at r then falling at r: L = U r T^2 / 4 for small angles
    speed, rate, lateral = 0.25, math.radians(0.5), 0.5
    assert sideways_time(lateral, speed, rate) == pytest.approx(2 * math.sqrt(lateral / (speed * rate)), rel=1e-3)
    assert sideways_time(200.0, 0.25, math.radians(0.5)) == math.inf  # beyond 4 U / r, what a half turn reaches


def test_a_drop_back_left_after_the_turn_is_flown_at_the_slowest_speed():
    turn = Turning(168.0, 0.25, 0.25, 0.5, 28.6)
    t = sideways_time(10.0, 0.25, math.radians(0.5))
    assert move_time(10.0, 0.0, turn, 0.125) == pytest.approx(t)  # the turn alone already drops back
    extra = move_time(10.0, 20.0, turn, 0.125) - t
    advance = 0.25 * (2 / math.radians(0.5)) * math.sin(math.radians(0.5) * t / 2)
    assert extra == pytest.approx((20.0 - (0.25 * t - advance)) / 0.125)
    assert move_time(10.0, 20.0, turn, 0.25) == math.inf  # no slower than the leader: it never drops back


def test_the_remus_turns_faster_the_faster_it_goes():
    model = get_model("remus100")
    slow, cruise = steady_turn(model, 100.0), steady_turn(model, 168.0)
    assert slow.straight_speed < cruise.straight_speed
    assert slow.yaw_rate_deg_s < cruise.yaw_rate_deg_s and slow.radius_m > cruise.radius_m


def test_the_paper_speed_line_ups_cannot_be_reached_in_time_by_turning_out_and_back():
    moves = {m["move"].split(" (")[0]: m for m in analyse()["moves"]}
    line_up = moves["case 2, auv1, in line at 8 m"]
    assert line_up["fastest_s"] > line_up["available_s"] == 150.0
