"""The navigator: determinism, the filter's consistency (NEES over seeds) on a straight and a turning track, the
relative fix bounding the relative error while dead reckoning drifts, a leader believed 5 m off, non-finite input
refused and counted, outliers gated, the log's plain numbers, and the package's imports."""

import math
import re
from dataclasses import replace as dc_replace
from pathlib import Path

import msgspec
import numpy as np
import pytest
from msgspec.structs import replace
from scipy.stats import chi2

from vehicles.models import get_model
from vehicles.navigation import (AbsoluteFixConfig, FilterConfig, NavCounts, NavigationConfig, Navigator, RelativeFix,
                                 RelativeFixConfig)
from vehicles.navigation.track import S_TURNS, fly, formation_truth

MODEL = get_model("remus100")
STRAIGHT = ((0.0, 0.0),)
TARGET = NavigationConfig(relative_fix=RelativeFixConfig())  # the target setting: every default, a relative fix
DR_ONLY = NavigationConfig()
SEEDS = 20


@pytest.fixture(scope="module")
def tracks():
    return {name: formation_truth(600.0, (-15.0, 10.0, 0.0), turns)
            for name, turns in (("straight", STRAIGHT), ("turning", S_TURNS))}


def test_same_seed_same_estimates_other_seed_other_ones(tracks):
    leader, follower = tracks["turning"]
    a, b = fly(TARGET, MODEL, leader[:120], follower[:120]), fly(TARGET, MODEL, leader[:120], follower[:120])
    assert np.array_equal(a.estimate, b.estimate) and np.array_equal(a.covariance, b.covariance)
    assert a.counts == b.counts
    c = fly(replace(TARGET, seed=1), MODEL, leader[:120], follower[:120])
    assert not np.allclose(a.estimate[:, 0:3], c.estimate[:, 0:3])


def average_nees(config, leader, follower, tamper=None):
    """The position NEES at each tick averaged over SEEDS runs (a leader believed where it is)."""
    out = []
    for seed in range(SEEDS):
        cfg = replace(config, seed=seed)
        if tamper is None:
            out.append(fly(cfg, MODEL, leader, follower).nees())
            continue
        nav = Navigator(cfg, MODEL, np.concatenate([follower[0], np.zeros(MODEL.n_state - 12)]))
        tamper(nav)
        err = []
        for k in range(follower.shape[0]):
            x = np.concatenate([follower[k], np.zeros(MODEL.n_state - 12)])
            e = nav.update(float(k), x, leader[k, 0:3], leader[k, 0:3])
            d = e.position - x[0:3]
            err.append(d @ np.linalg.solve(e.position_covariance, d))
        out.append(np.array(err))
    return np.mean(out, axis=0)


def consistent(nees: np.ndarray) -> tuple[bool, str]:
    """Within the chi-square band: at >= 90 % of the ticks the average over SEEDS runs inside the two-sided 99 %
    band of chi2(3 SEEDS) / SEEDS, and its mean over the run within 20 % of 3."""
    lo, hi = chi2.ppf([0.005, 0.995], 3 * SEEDS) / SEEDS
    inside = float(np.mean((nees >= lo) & (nees <= hi)))
    return inside >= 0.9 and 2.4 <= nees.mean() <= 3.6, f"inside {inside:.2f}, mean {nees.mean():.2f}"


@pytest.mark.parametrize("track", ["straight", "turning"])
@pytest.mark.parametrize("config", [TARGET, DR_ONLY], ids=["relative-fix", "dead-reckoning"])
def test_the_position_covariance_is_consistent(tracks, track, config):
    leader, follower = tracks[track]
    ok, what = consistent(average_nees(config, leader, follower))
    assert ok, what


def test_the_consistency_test_catches_an_overconfident_filter(tracks):
    leader, follower = tracks["turning"]

    def overconfident(nav):  # the filter believes its DVL and heading ten times better than they are
        nav._noise[0:3] /= 100.0
        nav._var_att /= 100.0

    ok, what = consistent(average_nees(TARGET, leader, follower, overconfident))
    assert not ok, what


def test_the_heading_bias_is_estimated_with_its_variance(tracks):
    leader, follower = tracks["turning"]
    flights = [fly(replace(TARGET, seed=s), MODEL, leader, follower) for s in range(SEEDS)]
    err = np.array([f.state[:, 3] - f.true_bias for f in flights])
    var = np.array([f.covariance[:, 3, 3] for f in flights])
    nees = np.mean(err**2 / var, axis=0)[60:]
    assert 0.6 <= nees.mean() <= 1.4
    # observable through the relative fix: after the first minute it is known far better than its 0.5 deg prior
    assert math.degrees(math.sqrt(np.mean(err[:, 60:] ** 2))) < 0.25


def test_the_relative_fix_bounds_the_relative_error_while_dead_reckoning_drifts(tracks):
    leader, follower = tracks["turning"]
    with_fix = [fly(replace(TARGET, seed=s), MODEL, leader, follower) for s in range(10)]
    alone = [fly(replace(DR_ONLY, seed=s), MODEL, leader, follower) for s in range(10)]
    rel = np.array([np.linalg.norm(f.relative_error(), axis=1) for f in with_fix])
    drift = np.array([np.linalg.norm(f.relative_error(), axis=1) for f in alone])
    assert math.sqrt(np.mean(rel[:, 60:] ** 2)) < 0.2  # the target setting: 0.1 to 0.2 m
    assert rel[:, 60:].max() < 0.8
    assert np.mean(drift[:, -1]) > 2.0 and np.mean(drift[:, -1]) > 3 * np.mean(drift[:, 60])  # it grows
    assert all(f.counts.relative_used > 250 and f.counts.relative_dropped > 10 for f in with_fix)  # 10 % lost


def test_a_leader_believed_5_m_off_moves_the_estimate_so_the_geometry_is_right(tracks):
    leader, follower = tracks["turning"]
    off = np.array([3.0, 4.0, 0.0])
    sure = replace(TARGET, filter=FilterConfig(initial_position_sigma_m=0.3))  # 5 m is far outside its start
    for seed in range(5):
        f = fly(replace(sure, seed=seed), MODEL, leader, follower, leader_offset=off)
        late = slice(120, None)
        assert np.sqrt(np.mean(np.sum(f.relative_error()[late] ** 2, axis=1))) < 0.25
        assert np.allclose(f.position_error()[late].mean(axis=0), off, atol=0.25)  # it sits in the leader's frame
        assert f.counts.reacquisitions >= 1 and f.counts.relative_rejected >= 4  # the first fixes are gated
        assert np.linalg.norm(f.relative_error()[30]) < 0.5  # and the geometry right within half a minute
    # without reacquisition the gate holds the 5 m off until dead reckoning's uncertainty has grown to admit it
    slow = fly(replace(sure, filter=FilterConfig(initial_position_sigma_m=0.3, reacquire_after=0)), MODEL, leader,
               follower, leader_offset=off)
    assert slow.counts.reacquisitions == 0 and slow.counts.relative_rejected > 20
    assert np.linalg.norm(slow.relative_error()[30]) > 2.0


def test_absolute_fixes_bound_the_position(tracks):
    _, follower = tracks["turning"]
    cfg = NavigationConfig(absolute_fix=AbsoluteFixConfig(period_s=30.0, sigma_m=1.0), seed=3)
    f = fly(cfg, MODEL, None, follower)
    assert f.counts.absolute_used == 20 and f.counts.absolute_rejected == 0
    assert np.linalg.norm(f.position_error()[-1, 0:2]) < 2.0


X0 = np.concatenate([[0.0, 0.0, 5.0, 0.0, 0.0, 0.3], [1.5, 0.0, 0.0, 0.0, 0.0, 0.0], np.zeros(MODEL.n_state - 12)])


def state_at(t: float) -> np.ndarray:
    x = X0.copy()
    x[0] += 1.5 * math.cos(0.3) * t
    x[1] += 1.5 * math.sin(0.3) * t
    return x


LEADER = np.array([20.0, 10.0, 5.0])


def leader_at(t: float) -> np.ndarray:
    return LEADER + state_at(t)[0:3] - X0[0:3]


def test_non_finite_input_is_refused_counted_and_never_reaches_the_estimate():
    nav = Navigator(replace(TARGET, relative_fix=RelativeFixConfig(period_s=1.0, dropout=0.0)), MODEL, X0)
    estimates = [nav.update(0.0, X0, LEADER, LEADER)]
    bad = {
        3: ("velocity", 1), 4: ("attitude", 1), 5: ("all", 4), 6: ("leader_true", 1), 7: ("leader_believed", 1),
        8: ("actuators", 1), 9: ("position_inf", 1), 10: ("time_nan", 1), 11: ("time_back", 1),
    }
    expected = 0
    for k in range(1, 30):
        t, x, lt, lb = float(k), state_at(k), leader_at(k), leader_at(k)
        what, count = bad.get(k, (None, 0))
        if what == "velocity":
            x[6] = np.nan
        elif what == "attitude":
            x[5] = np.inf
        elif what == "all":
            x[:] = np.nan
        elif what == "leader_true":
            lt = np.array([np.nan, 0.0, 0.0])
        elif what == "leader_believed":
            lb = np.array([0.0, np.inf, 0.0])
        elif what == "actuators":
            x[12] = np.nan
        elif what == "position_inf":
            x[2] = -np.inf  # the depth reading; the relative fix is not measured either
        elif what == "time_nan":
            t = float("nan")
        elif what == "time_back":
            t = 2.0
        expected += count
        e = nav.update(t, x, lt, lb)
        estimates.append(e)
        assert e.counts.refused == expected, (k, what)
        assert np.isfinite(e.x).all() and np.isfinite(e.covariance).all(), (k, what)
    final = estimates[-1]
    assert np.linalg.norm(final.position - state_at(29)[0:3]) < 1.0  # it carried on
    assert final.counts.ticks == 30 and final.counts.relative_used >= 20
    assert np.array_equal(final.x[12:], X0[12:])  # the last good actuator states
    with pytest.raises(ValueError):
        nav.update(30.0, X0[0:12])


def test_non_finite_readings_given_to_fuse_are_refused():
    nav = Navigator(TARGET, MODEL, X0)
    r = nav.sensors.measure(0.0, X0, LEADER)
    bad = dc_replace(r, dvl=np.array([np.nan, 0, 0]), ahrs=np.array([0.0] * 5 + [np.inf]), depth=float("nan"),
                     absolute=np.array([1.0, np.nan]),
                     relative=RelativeFix(float("nan"), 0.0, 0.0, 0.1, 0.01, 0.01))
    e = nav.fuse(bad, LEADER, [0.0, 0.0, np.nan])
    assert e.counts.refused == 5  # dvl, ahrs, depth, relative fix, actuators (no absolute fix configured: not read)
    assert np.isfinite(e.x).all() and np.isfinite(e.covariance).all()


def test_readings_that_are_no_numbers_or_of_the_wrong_shape_are_refused_not_raised():
    nav = Navigator(TARGET, MODEL, X0)
    r = nav.sensors.measure(0.0, X0, LEADER)
    e = nav.fuse(dc_replace(r, dvl="fast", ahrs=np.zeros(5)), LEADER, None)
    assert e.counts.refused == 2 and np.isfinite(e.x).all()  # the DVL and the AHRS; dead reckoning goes on
    good = nav.fuse(nav.sensors.measure(1.0, X0, LEADER), LEADER, None)
    assert good.counts.refused == 2 and good.counts.depth_used == 2


def test_outliers_are_gated_and_counted_and_do_not_move_the_estimate():
    cfg = replace(TARGET, relative_fix=RelativeFixConfig(period_s=1.0, dropout=0.0),
                  absolute_fix=AbsoluteFixConfig(period_s=10.0, sigma_m=1.0))
    nav = Navigator(cfg, MODEL, X0)
    twin = Navigator(cfg, MODEL, X0)  # the same readings without the outliers
    for k in range(120):
        r = nav.sensors.measure(float(k), state_at(k), leader_at(k))
        twin.sensors.measure(float(k), state_at(k), leader_at(k))
        clean = r
        if k % 15 == 7 and r.relative is not None:  # a multipath range 12 m long
            r = dc_replace(r, relative=dc_replace(r.relative, range=r.relative.range + 12.0))
        if k in (30, 70):  # a GNSS fix 40 m off
            r = dc_replace(r, absolute=r.absolute + 40.0)
        e = nav.fuse(r, leader_at(k), None)
        twin.fuse(dc_replace(clean, relative=clean.relative if r.relative is clean.relative else None,
                             absolute=clean.absolute if r.absolute is clean.absolute else None), leader_at(k), None)
    assert e.counts.relative_rejected == 8 and e.counts.absolute_rejected == 2 and e.counts.reacquisitions == 0
    assert np.allclose(e.x, twin.estimate.x) and np.allclose(e.covariance, twin.estimate.covariance)


def test_a_persistent_disagreement_is_reacquired_after_the_configured_count():
    cfg = replace(TARGET, relative_fix=RelativeFixConfig(period_s=1.0, dropout=0.0),
                  filter=FilterConfig(initial_position_sigma_m=0.0, reacquire_after=4))
    nav = Navigator(cfg, MODEL, X0)
    shifted = lambda t: leader_at(t) + np.array([6.0, -3.0, 0.0])  # the leader's plan 6.7 m off
    counts = [nav.update(float(k), state_at(k), leader_at(k), shifted(k)).counts for k in range(12)]
    assert [c.relative_rejected for c in counts[1:6]] == [1, 2, 3, 3, 3]  # the 4th is used, by reacquisition
    assert counts[-1].reacquisitions == 1
    rel = (nav.estimate.position - shifted(11)) - (state_at(11)[0:3] - leader_at(11))
    assert np.linalg.norm(rel) < 0.5


def test_plain_is_plain_numbers_for_a_log():
    nav = Navigator(TARGET, MODEL, X0)
    for k in range(5):
        e = nav.update(float(k), state_at(k), leader_at(k), leader_at(k))
    out = e.plain()
    assert msgspec.json.decode(msgspec.json.encode(out)) == out
    assert set(out) >= {"t", "eta", "nu", "act", "position_cov", "heading_bias", "heading_bias_std", "dvl_scale",
                        "attitude_std", "refused", "relative_used", "relative_rejected", "relative_dropped"}
    assert out["position_cov"] == [e.covariance[0, 0], e.covariance[0, 1], e.covariance[0, 2], e.covariance[1, 1],
                                   e.covariance[1, 2], e.covariance[2, 2]]
    assert len(out["eta"]) == 6 and len(out["act"]) == MODEL.n_state - 12
    assert all(type(v) in (float, int) for v in out.values() if not isinstance(v, list))
    assert all(type(v) is float and math.isfinite(v) for lst in out.values() if isinstance(lst, list) for v in lst)


def test_the_estimate_is_the_models_state_layout():
    nav = Navigator(TARGET, MODEL, X0)
    e = nav.update(0.0, X0, LEADER, LEADER)
    assert e.x.shape == (MODEL.n_state,) and e.covariance.shape == (7, 7) and e.state.shape == (7,)
    assert np.array_equal(e.position_covariance, e.covariance[0:3, 0:3])
    assert abs(e.x[5] - (nav.sensors.ahrs.measure(0.0, X0)[2] - e.heading_bias)) < 0.1
    bluerov = get_model("bluerov2")
    x0 = bluerov.initial_state(eta=[0, 0, 2, 0, 0, 0])
    assert Navigator(NavigationConfig(), bluerov, x0).update(0.0, x0).x.shape == (bluerov.n_state,)


def test_the_package_imports_nothing_of_fleet_or_bridge():
    root = Path(__file__).resolve().parents[3] / "vehicles" / "navigation"
    for path in root.glob("*.py"):
        text = path.read_text()
        assert not re.search(r"^\s*(from|import)\s+(fleet|bridge)\b", text, re.MULTILINE), path


def test_a_fix_the_filter_cannot_predict_is_counted_not_used():
    cfg = replace(TARGET, relative_fix=RelativeFixConfig(period_s=1.0, dropout=0.0),
                  filter=FilterConfig(initial_position_sigma_m=0.0))
    nav = Navigator(cfg, MODEL, X0)
    nav.update(0.0, X0, LEADER, LEADER)
    overhead = state_at(1)[0:3] + np.array([0.1, 0.0, -8.0])  # believed right above the follower: no bearing
    e = nav.update(1.0, state_at(1), leader_at(1), overhead)
    assert e.counts.relative_out_of_range == 1 and e.counts.relative_used == 0
    e = nav.update(2.0, state_at(2), leader_at(2), leader_at(2))
    assert e.counts.relative_out_of_range == 1 and e.counts.relative_used == 1  # the count stays
    r = nav.sensors.measure(3.0, state_at(3), leader_at(3))
    e = nav.fuse(dc_replace(r, ahrs=np.full(6, np.nan)), leader_at(3))  # a fix without this tick's attitude
    assert e.counts.refused == 2 and e.counts.relative_used == 1


def test_a_leader_believed_sliding_steadily_is_followed_by_the_frame_drift_states(tracks):
    leader, follower = tracks["turning"]
    slide = np.array([0.016, -0.016, 0.0])  # 0.023 m/s: a current the leader's navigation does not know
    believed = leader[:, 0:3] + np.outer(np.arange(leader.shape[0]), slide)
    drift_on = replace(TARGET, filter=FilterConfig(leader_drift_sigma_m_s=0.03, leader_drift_walk_m_s_per_sqrt_s=1e-3))

    def rms(config):
        flights = [fly(replace(config, seed=s), MODEL, leader, follower, leader_believed=believed) for s in range(5)]
        return math.sqrt(np.mean([np.sum(f.relative_error()[60:] ** 2, axis=1) for f in flights])), flights

    off, _ = rms(TARGET)
    on, flights = rms(drift_on)
    assert on < 0.3 and on < 0.6 * off, (on, off)
    assert all(np.linalg.norm(f.state[-1, 5:7] - slide[0:2]) < 0.01 for f in flights)
    assert np.array_equal(fly(TARGET, MODEL, leader[:50], follower[:50]).covariance[:, 5:7, :], np.zeros((50, 2, 7)))


def test_the_attitude_the_controller_gets_is_smoother_than_the_ahrs_reads_it(tracks):
    """The body rates average the reading's white noise out: roll, pitch and the heading (less its bias) reach the
    controller with well under the AHRS's own 1-sigma, in turns too, and with the 1-sigma the estimate claims."""
    leader, follower = tracks["turning"]
    flight = fly(TARGET, MODEL, leader, follower)
    late = slice(60, None)
    heading = np.remainder(flight.estimate[late, 5] - flight.truth[late, 5] + math.pi, 2 * math.pi) - math.pi
    heading -= np.mean(heading)  # what is left of the bias is the filter's other part
    error = np.column_stack([flight.estimate[late, 3:5] - flight.truth[late, 3:5], heading])
    read = np.radians([TARGET.ahrs.roll_pitch_sigma_deg, TARGET.ahrs.roll_pitch_sigma_deg,
                       TARGET.ahrs.heading_sigma_deg])
    assert np.all(np.std(error, axis=0) < 0.7 * read)  # the reading alone: 1.0
    claimed = np.array(Navigator(TARGET, MODEL, flight.truth[0]).update(1.0, flight.truth[1]).attitude_std)
    assert np.all(claimed[0:2] <= read[0:2])


def test_message_fields_are_the_nav_messages_part_of_the_plain_form():
    nav = Navigator(TARGET, MODEL, X0)
    for k in range(5):
        e = nav.update(float(k), state_at(k), leader_at(k), leader_at(k))
    plain, fields = e.plain(), e.message_fields()
    assert set(fields) == {"eta", "nu", "position_cov", "heading_bias", "heading_bias_std", "counts"}
    assert all(fields[name] == plain[name] for name in fields if name != "counts")
    assert fields["counts"] == {name: plain[name] for name in NavCounts._fields} == e.counts._asdict()


@pytest.mark.parametrize("config", [TARGET, NavigationConfig(absolute_fix=AbsoluteFixConfig(period_s=5.0))],
                         ids=["relative-fix", "absolute-fix"])
def test_a_simulated_tick_is_what_its_readings_fused_give(tracks, config):
    """update's one compiled call (the own readings straight into the filter) gives, to the bit, what the readings
    of SensorSuite.measure fused by Navigator.fuse give, fixes and counts included; a refused tick time too."""
    leader, follower = tracks["turning"]
    pad = np.zeros(MODEL.n_state - 12)
    x0 = np.concatenate([follower[0], pad])
    one_call, two_steps = Navigator(config, MODEL, x0), Navigator(config, MODEL, x0)
    believed = leader[:, 0:3] + [0.3, -0.2, 0.0]  # a plan a little off, so that the fixes pull
    for k in range(200):
        t = float(k) if k != 50 else 48.0  # one tick back in time: refused by both
        x = np.concatenate([follower[k], pad])
        a = one_call.update(t, x, leader[k, 0:3], believed[k])
        b = two_steps.fuse(two_steps.sensors.measure(t, x, leader[k, 0:3]), believed[k], x[12:])
        assert np.array_equal(a.x, b.x) and np.array_equal(a.covariance, b.covariance), k
        assert a.counts == b.counts and a.attitude_std == b.attitude_std, k
    assert a.counts.fixes_used > 10 and a.counts.refused == 1
