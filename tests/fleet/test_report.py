"""fleet report: on a real case 1 log (real OS processes) and on small synthetic logs whose answers are known."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fleet import keys, resources
from fleet import messages as m
from fleet.mcaplog import McapLogger
from fleet.report.cli import build_report, main
from fleet.report.log import MCAP_MAGIC, ReportError, read_run
from vehicles.process import THREAD_ENV

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, **THREAD_ENV}
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """``fleet demo`` for 120 s of case 1: the supervisor, a router and one process per vehicle."""
    out = tmp_path_factory.mktemp("demo")
    done = subprocess.run([sys.executable, "-m", "fleet", "demo", "--out", str(out), "--duration", "120",
                           "--no-progress"], capture_output=True, text=True, env=ENV, timeout=180, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def demo_report(demo):
    return build_report(demo)


def test_case1_report_has_sane_tracking_and_no_hard_violations(demo, demo_report):
    s = demo_report
    assert set(s) >= {"source", "settings", "vehicles", "phases", "parts", "tracking", "constraints", "separation",
                      "solve", "pool", "figures", "warnings"}
    assert s["vehicles"] == {"leader": "auv0", "followers": ["auv1", "auv2"], "all": ["auv0", "auv1", "auv2"],
                            "stale_states": {}, "origin_changes": {}}
    assert s["time_s"] == [0.0, 120.0] and s["pool"] is None and not s["source"]["truncated"]
    assert len(s["phases"]) == 1 and s["phases"][0]["offsets"]["auv1"] == [-10.0, 10.0, 0.0]
    # the leader's program changes at 300 and 500 s, after this short run: one part, flown straight
    assert [(p["start_s"], p["end_s"], p["label"]) for p in s["parts"]] == [(0.0, 120.0, "straight")]
    assert s["parts"][0]["leader_program"] == {"rpm": 896.0, "rudder": 0.0, "stern": 0.0}
    for vid in ("auv1", "auv2"):
        (part,) = s["tracking"][vid]
        assert part["samples"] == 121  # the run's last part holds its final state, at 120 s
        assert part["max_abs_m"][1] >= 9.9  # starts 20 m abeam of its slot's 10 m: a 10 m sway error
        assert part["settling_time_s"] is not None and 10 < part["settling_time_s"] < 100
        assert max(part["steady_state_m"]) < 0.1  # the last quarter, well after settling
        c = s["constraints"][vid]
        for name, checks in c["actuators"].items():
            assert checks["bounds"]["count"] == 0 and checks["rate"]["count"] == 0, (vid, name)
        assert c["pitch"]["count"] == 0 and c["turn_radius"]["count"] == 0
        # every state counts: 10 m astern as well as abeam, the slot sees the leader at 45 degrees, inside the cone
        assert c["sensor_cone"]["slot_inside"]["samples"] == 121
        solve = s["solve"][vid]["solve_ms"]
        assert solve["n"] == 120 and 0 < solve["p50"] <= solve["p99"] <= solve["max"]
    assert s["solve"]["overall"]["solve_ms"]["n"] == 240
    assert s["separation"]["min_m"] > 3.0 and len(s["separation"]["pairs"]) == 3
    assert json.loads((demo / "report" / "summary.json").read_text())["tracking"] == s["tracking"]
    text = (demo / "report" / "report.md").read_text()
    assert "| auv1 | 0 | 0 straight | 0-120 |" in text and "## Constraints" in text
    assert not s["source"]["recovered"] and s["source"]["last_time_s"] == 120.0 and s["source"]["notes"] == []
    assert s["source"]["log_limit"] is None and "Recovered" not in text and "Size limit" not in text


def test_figures_are_non_empty_pngs(demo, demo_report):
    expected = ["trajectories.png", "velocities.png", "errors_auv1.png", "errors_auv2.png"]
    assert [f for f in demo_report["figures"] if f != "trajectories_3d.png"] == expected  # 3D if depth varies > 1 m
    for name in demo_report["figures"]:
        data = (demo / "report" / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name


def test_json_flag_prints_the_summary(demo, tmp_path, capsys):
    assert main([str(demo / "run.mcap"), "--json", "--no-figures", "--out", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["tracking"]["auv2"][0]["samples"] == 121 and printed["figures"] == []
    assert (tmp_path / "summary.json").exists() and (tmp_path / "report.md").exists()
    assert not list(tmp_path.glob("*.png"))


def test_python_m_fleet_report_runs(demo, tmp_path):
    done = subprocess.run([sys.executable, "-m", "fleet.report", str(demo), "--no-figures", "--out", str(tmp_path)],
                          capture_output=True, text=True, env=ENV, timeout=60, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("# Run report: case1") and "| auv2 |" in done.stdout


def test_a_truncated_log_is_refused_clearly_unless_partial(demo, tmp_path, capsys):
    data = (demo / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(ReportError, match="truncated"):
        build_report(cut, tmp_path / "r1", figures=False)
    assert main([str(cut), "--no-figures"]) == 2
    assert "truncated" in capsys.readouterr().err
    s = build_report(cut, tmp_path / "r2", figures=False, partial=True)
    assert s["source"]["truncated"] and 0 < s["time_s"][1] < 120
    last = s["source"]["last_time_s"]
    assert s["source"]["recovered"] and s["time_s"][1] <= last < 120 and s["source"]["log_limit"] is None
    text = (tmp_path / "r2" / "report.md").read_text()  # said under the title, with the last time the log holds
    assert text.split("\n\n")[1].startswith("> **Recovered log**") and f"up to t = {last:g} s" in text
    assert s["source"]["notes"] == [text.split("\n\n")[1][2:]]


def _record_starts(data: bytes) -> list[int]:
    """Where each record of an MCAP file begins, after the magic: opcode (1 byte), length (8 bytes), body."""
    starts, pos = [], len(MCAP_MAGIC)
    while pos + 9 <= len(data):
        starts.append(pos)
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
    return starts


def test_a_log_cut_inside_a_record_header_is_read_up_to_there(tmp_path):
    """A killed writer can leave half a record's opcode and length, or half a chunk's fixed fields (44 bytes): the
    partial reader stops there and keeps what came before, as for a cut anywhere else."""
    data = _synthetic(tmp_path / "run.mcap", chunk_size=1024).read_bytes()
    cut = tmp_path / "cut.mcap"
    held = []
    for start in _record_starts(data)[3:23]:  # after the header, the attachment and the run metadata
        for length in range(start + 1, start + 9 + 44):
            cut.write_bytes(data[:length])
            try:
                log = read_run(cut, partial=True)
            except ReportError as exc:
                assert "no vehicle states" in str(exc)
                continue
            assert log.truncated and log.last_time_s == max(track.t[-1] for track in log.states.values())
            held.append(len(log.states["auv0"].t))
    assert held == sorted(held) and held[-1] >= 4


def test_a_log_past_its_size_limit_says_so_under_the_title(tmp_path):
    """The synthetic run logged with a 16 KiB limit: its states are all there, its commands and statuses only up
    to the limit, and the report says when the limit came and what it left out, as it does for a log of a run
    killed after its limit (from the log_limit record written then, without the counts)."""
    path = _synthetic(tmp_path / "run.mcap", chunk_size=1024, max_bytes=16_000)
    s = build_report(path, tmp_path / "out", figures=False)
    limit = s["source"]["log_limit"]
    assert limit["max_bytes"] == 16_000 and 0 < limit["reached_at_s"] <= 20 and limit["stopped_at_s"] is None
    left = limit["left_out"]["status"]
    assert limit["left_out"] == {"cmd": left, "status": left} and 0 < left < 20
    assert s["solve"]["auv1"]["solve_ms"]["n"] == 20 - left and s["tracking"]["auv1"][-1]["end_s"] == 20.0
    text = (tmp_path / "out" / "report.md").read_text()
    assert text.split("\n\n")[1] == (f"> **Size limit reached** at t = {limit['reached_at_s']:g} s (15.62 KiB): from "
                                      f"then on only states and formation schedules are logged; left out: {left} "
                                      f"cmd, {left} status.")
    data = path.read_bytes()
    metadata = [start for start in _record_starts(data) if data[start] == 0x0C]  # run, log_limit, summary
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[:metadata[1] + 200])  # a run killed just after its limit
    s = build_report(cut, tmp_path / "killed", figures=False, partial=True)
    assert s["source"]["log_limit"] == {**limit, "left_out": {}} and s["source"]["recovered"]
    notes = (tmp_path / "killed" / "report.md").read_text().split("\n\n")[1].split("\n>\n")
    assert [n[:23] for n in notes] == ["> **Recovered log**: it", "> **Size limit reached*"]


# --- errors -----------------------------------------------------------------------------------------------------------
def test_missing_and_unreadable_files_are_clear_errors(tmp_path, capsys):
    assert main([str(tmp_path / "nope")]) == 2
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(ReportError, match="no run.mcap in this directory"):
        build_report(tmp_path)
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(ReportError, match="not an MCAP file"):
        build_report(tmp_path / "junk.mcap")


# --- synthetic logs with known answers --------------------------------------------------------------------------------
def _scenario(fleet: str, leader: str, offset: list[float], program: str, extra: str = "") -> str:
    """A scenario with a leader and one follower ``auv1`` at ``offset``, as TOML text."""
    return f"""
name = "{fleet}"
fleet = "{fleet}"
duration = 20.0
{extra}
[formation]
[[formation.phases]]
t = 0.0
offsets = {{ auv1 = {offset} }}
[[vehicles]]
id = "{leader}"
role = "leader"
program = {program}
[[vehicles]]
id = "auv1"
role = "follower"
"""


def _formation(offset: list[float]) -> dict:
    return {"transition": "instant", "blend_time": 60.0, "phases": [{"t": 0.0, "offsets": {"auv1": list(offset)}}]}


PROGRAM = "[ { t = 0.0, rpm = 896.0 }, { t = 10.0, rpm = 896.0, rudder_deg = 4.0 } ]"
OFFSET = np.array([-10.0, 10.0, 0.0])
SWAY_ERROR = 0.5
SURGE_ERROR = 2.0  # until t = 4 s, then 0


def _leader_eta(t: float) -> np.ndarray:
    yaw = 0.0 if t < 10 else 0.02 * (t - 10)  # straight, then turning right
    return np.array([1.5 * t, 0.1 * t, 20.0, 0.0, 0.0, yaw])


def _level_to_ned(yaw: float, v: np.ndarray) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def _state(vid: str, k: int, t: float, eta: np.ndarray, nu: np.ndarray) -> dict:
    if not np.all(np.isfinite(eta)):  # refused by this runtime: logged as another program would (JSON null)
        return {**_state(vid, k, t, np.zeros(6), nu), "eta": np.asarray(eta, dtype=float)}
    return m.decode(m.encode("state", id=vid, k=k, t=t, eta=eta, nu=nu, act=[896.0, 0.0, 0.0]))


def _write(path: Path, scenario: str, fleet: str, samples: list[tuple[float, dict[str, tuple]]],
           offset: list[float], extra=(), **options) -> None:
    """The log of a run: the formation, the states, then ``extra`` (key, message, t); ``options`` for the logger."""
    with McapLogger(path, fleet, scenario, "synthetic", **options) as log:
        log.log(keys.formation(fleet), m.decode(m.encode("formation", seq=0, **_formation(offset))), 0.0)
        for k, (t, vehicles) in enumerate(samples):
            for vid, (eta, nu) in vehicles.items():
                log.log(keys.state(fleet, vid), _state(vid, k, t, eta, nu), t)
        for key, msg, t in extra:
            log.log(key, msg, t)
        log.close({"outcome": "completed"})


@pytest.fixture
def synthetic(tmp_path):
    return _synthetic(tmp_path / "run.mcap")


def _synthetic(path: Path, **options) -> Path:
    """A leader and one follower exactly 0.5 m starboard of its slot (and 2 m ahead of it until 4 s), logged at
    1 Hz for 0-20 s, with a few planted constraint violations and known solve times."""
    samples = []
    for k in range(21):
        t = float(k)
        leader = _leader_eta(t)
        error = np.array([SURGE_ERROR if t < 4 else 0.0, SWAY_ERROR, 0.0])
        position = leader[0:3] + _level_to_ned(leader[5], OFFSET + error)
        follower = np.concatenate([position, [0.0, math.radians(35.0) if k == 7 else 0.0, leader[5]]])
        if k == 12:
            follower[5] += math.radians(100.0)  # looks away: the leader is outside its 60 degree cone
        r = 0.5 if k == 15 else (0.02 if t >= 10 else 0.0)  # at 15 s: a 3 m turning radius at 1.5 m/s
        samples.append((t, {"auv0": (leader, [1.5, 0, 0, 0, 0, 0.02 if t >= 10 else 0.0]),
                            "auv1": (follower, [1.5, 0, 0, 0, 0, r])}))
    extra = []
    for k in range(20):
        u = [900.0, 0.6 if k == 5 else 0.0, 0.0]  # rudder 0.6 rad > 30 deg once: a bound and two rate violations
        extra.append((keys.cmd("syn", "auv1"), m.decode(m.encode("cmd", id="auv1", k=k, t=float(k), u=u)), float(k)))
        status = m.encode("status", id="auv1", k=k, t=float(k), solve_ms=float(k + 1), qp_ms=0.5, status="solved",
                          mode="mpc", iterations=3, slack={"cone": 0.0}, rejected=0)
        extra.append((keys.status("syn", "auv1"), m.decode(status), float(k)))
    _write(path, _scenario("syn", "auv0", OFFSET.tolist(), PROGRAM), "syn", samples, OFFSET.tolist(), extra,
           **options)
    return path


def test_a_known_constant_offset_error_is_reported_exactly(synthetic, tmp_path):
    s = build_report(synthetic, tmp_path / "out", figures=False, tolerance=0.6)
    assert [(p["start_s"], p["end_s"], p["label"]) for p in s["parts"]] == \
        [(0.0, 10.0, "straight"), (10.0, 20.0, "turning right")]  # split where the leader's program changes
    first, second = s["tracking"]["auv1"]
    assert first["samples"] == 10 and second["samples"] == 11  # [0, 10) and, the run's last, [10, 20]
    np.testing.assert_allclose(first["steady_state_m"], [0.0, SWAY_ERROR, 0.0], atol=1e-12)
    np.testing.assert_allclose(second["steady_state_m"], [0.0, SWAY_ERROR, 0.0], atol=1e-12)
    np.testing.assert_allclose(first["max_abs_m"], [SURGE_ERROR, SWAY_ERROR, 0.0], atol=1e-12)
    assert first["t_max_s"][0] == 0.0
    np.testing.assert_allclose(first["rms_m"], [math.sqrt(4 * SURGE_ERROR**2 / 10), SWAY_ERROR, 0.0], atol=1e-12)
    np.testing.assert_allclose(second["rms_m"], [0.0, SWAY_ERROR, 0.0], atol=1e-12)
    assert first["settling_time_s"] == 4.0 and second["settling_time_s"] == 0.0  # within 0.6 m from 4 s on
    # a 0.4 m band never holds the 0.5 m sway error
    tight = build_report(synthetic, tmp_path / "c", figures=False, tolerance=0.4)["tracking"]["auv1"]
    assert tight[0]["settling_time_s"] is None and tight[0]["first_within_s"] is None
    whole = build_report(synthetic, tmp_path / "d", figures=False, parts="phases", tolerance=0.6)
    assert [(p["start_s"], p["end_s"]) for p in whole["parts"]] == [(0.0, 20.0)]
    np.testing.assert_allclose(whole["tracking"]["auv1"][0]["steady_state_m"], [0.0, SWAY_ERROR, 0.0], atol=1e-12)


def test_planted_constraint_violations_are_counted_with_their_worst_values(synthetic, tmp_path):
    s = build_report(synthetic, tmp_path, figures=False)
    c = s["constraints"]["auv1"]
    rudder = c["actuators"]["rudder"]
    assert rudder["bounds"]["count"] == 1 and rudder["bounds"]["worst"] == 0.6 and rudder["bounds"]["t_worst_s"] == 5.0
    assert rudder["rate"]["count"] == 2 and rudder["rate"]["worst"] == pytest.approx(0.6)
    assert c["actuators"]["rpm"]["bounds"]["count"] == 0 and c["actuators"]["rpm"]["rate"]["count"] == 0
    assert c["pitch"]["count"] == 1 and c["pitch"]["worst"] == pytest.approx(35.0) and c["pitch"]["t_worst_s"] == 7.0
    assert c["turn_radius"]["count"] == 1 and c["turn_radius"]["worst_radius_m"] == pytest.approx(3.0)
    cone = c["sensor_cone"]
    assert cone["all"]["count"] == 1 and cone["all"]["t_worst_s"] == 12.0 and cone["all"]["samples"] == 21
    assert cone["slot_inside"]["count"] == 1 and cone["slot_inside"]["samples"] == 21
    assert cone["all"]["fraction"] == pytest.approx(1 / 21)
    sep = s["separation"]
    assert sep["pair"] == ["auv0", "auv1"] and sep["t_s"] == 0.0  # 2 m closer in surge until 4 s
    assert sep["min_m"] == pytest.approx(math.hypot(-10 + SURGE_ERROR, 10 + SWAY_ERROR))
    solve = s["solve"]["auv1"]["solve_ms"]
    assert solve["n"] == 20 and solve["p50"] == 10.5 and solve["max"] == 20.0 and solve["first"] == 1.0
    assert s["solve"]["auv1"]["status"] == {"solved": 20}


def test_the_cone_is_counted_apart_when_the_slot_itself_is_outside_it(tmp_path):
    """A slot abreast of the leader sees it at 90 degrees: every sample is outside the cone, none counts as a
    violation of a cone the formation allows."""
    samples = []
    for k in range(11):
        leader = _leader_eta(float(k))
        follower = np.concatenate([leader[0:3] + _level_to_ned(leader[5], np.array([0.0, 10.0, 0.0])),
                                   [0.0, 0.0, leader[5]]])
        samples.append((float(k), {"auv0": (leader, [1.5, 0, 0, 0, 0, 0]), "auv1": (follower, [1.5, 0, 0, 0, 0, 0])}))
    _write(tmp_path / "run.mcap", _scenario("syn", "auv0", [0.0, 10.0, 0.0], PROGRAM), "syn", samples, [0.0, 10.0, 0.0])
    cone = build_report(tmp_path, figures=False)["constraints"]["auv1"]["sensor_cone"]
    assert cone["all"]["count"] == 11 and cone["all"]["worst"] == pytest.approx(90.0)
    assert cone["slot_inside"] == {**cone["slot_inside"], "count": 0, "samples": 0}


def test_pool_run_depth_and_heading_error_after_acquisition(tmp_path):
    """A [pool] table (which this build's scenario loader may not know: read as plain TOML): depth error 0.3 m
    until 5 s then 0.05 m; heading error 10 degrees until 3 s then 2 degrees."""
    samples = []
    for k in range(11):
        t = float(k)
        target = np.array([0.5 * t, 0.0, 2.33, 0.0, 0.0, 0.0])
        depth_error = 0.3 if t < 5 else 0.05
        heading_error = math.radians(10.0 if t < 3 else 2.0)
        follower = np.array([0.5 * t - 3.0, 0.0, 2.33 + depth_error, 0.0, 0.0, heading_error])
        samples.append((t, {"target": (target, [0.5, 0, 0, 0, 0, 0]), "auv1": (follower, [0.5, 0, 0, 0, 0, 0])}))
    scenario = _scenario("pool", "target", [-3.0, 0.0, 0.0], "[ { t = 0.0, rpm = 300.0 } ]",
                         "[pool]\nheading_tolerance_deg = 2.5")
    _write(tmp_path / "run.mcap", scenario, "pool", samples, [-3.0, 0.0, 0.0])
    s = build_report(tmp_path)
    pool = s["pool"]
    assert pool["follower"] == "auv1" and pool["target"] == "target"
    assert pool["depth"]["acquired_s"] == 5.0 and pool["depth"]["tolerance"] == 0.1
    assert pool["depth"]["max_abs"] == pytest.approx(0.05) and pool["depth"]["rms"] == pytest.approx(0.05)
    assert pool["heading"]["acquired_s"] == 3.0 and pool["heading"]["tolerance"] == 2.5
    assert pool["heading"]["max_abs"] == pytest.approx(2.0) and pool["heading"]["rms"] == pytest.approx(2.0)
    assert "pool_auv1.png" in s["figures"] and (tmp_path / "report" / "pool_auv1.png").read_bytes().startswith(PNG)
    assert "## Pool tracking" in (tmp_path / "report" / "report.md").read_text()


def test_a_formation_change_in_the_log_starts_a_new_phase(tmp_path):
    """A second formation message (seq 1) at 6 s: the errors after it are measured against the new slot."""
    samples = []
    for k in range(13):
        t = float(k)
        leader = _leader_eta(t)
        offset = OFFSET if t < 6 else np.array([-5.0, 0.0, 0.0])
        follower = np.concatenate([leader[0:3] + _level_to_ned(leader[5], offset + [0.0, 0.0, 1.0]),
                                   [0.0, 0.0, leader[5]]])
        samples.append((t, {"auv0": (leader, [1.5, 0, 0, 0, 0, 0]), "auv1": (follower, [1.5, 0, 0, 0, 0, 0])}))
    extra = [(keys.formation("syn"), m.decode(m.encode("formation", seq=1, **_formation([-5.0, 0.0, 0.0]))), 6.0)]
    _write(tmp_path / "run.mcap", _scenario("syn", "auv0", OFFSET.tolist(), PROGRAM), "syn", samples, OFFSET.tolist(),
           extra)
    s = build_report(tmp_path, figures=False, parts="phases")
    assert [(p["seq"], p["start_s"], p["end_s"]) for p in s["phases"]] == [(0, 0.0, 6.0), (1, 6.0, 12.0)]
    for part in s["tracking"]["auv1"]:
        np.testing.assert_allclose(part["max_abs_m"], [0.0, 0.0, 1.0], atol=1e-12)  # 1 m deep of each slot


def _on_slot(n: int, error=lambda k: np.zeros(3)) -> list[tuple[float, dict[str, tuple]]]:
    """The leader and auv1 at its slot (OFFSET) plus ``error(k)`` in the level frame, at 1 Hz for k = 0..n-1."""
    samples = []
    for k in range(n):
        leader = _leader_eta(float(k))
        position = leader[0:3] + _level_to_ned(leader[5], OFFSET + error(k))
        samples.append((float(k), {"auv0": (leader, [1.5, 0, 0, 0, 0, 0]),
                                   "auv1": (np.concatenate([position, [0.0, 0.0, leader[5]]]), [1.5, 0, 0, 0, 0, 0])}))
    return samples


def test_the_runs_final_sample_counts_in_its_last_part(tmp_path):
    """100 m off only at the final tick (20 s): the last part, [10, 20], holds it; the first, [0, 10), keeps its
    boundary rule. A single-tick log has no part: it says so."""
    scenario = _scenario("syn", "auv0", OFFSET.tolist(), PROGRAM)
    _write(tmp_path / "run.mcap", scenario, "syn", _on_slot(21, lambda k: np.array([100.0 if k == 20 else 0, 0, 0])),
           OFFSET.tolist())
    s = build_report(tmp_path, figures=False)
    first, last = s["tracking"]["auv1"]
    assert (first["end_s"], first["samples"], first["settling_time_s"]) == (10.0, 10, 0.0)
    np.testing.assert_allclose(first["max_abs_m"], [0.0, 0.0, 0.0], atol=1e-9)
    assert last["samples"] == 11 and last["max_abs_m"][0] == pytest.approx(100.0) and last["t_max_s"][0] == 20.0
    assert last["settling_time_s"] is None and not s["warnings"]
    _write(tmp_path / "one.mcap", scenario, "syn", _on_slot(1), OFFSET.tolist())
    one = build_report(tmp_path / "one.mcap", tmp_path / "one", figures=False)
    assert one["tracking"]["auv1"] == [] and any("auv1: 1 state sample" in w for w in one["warnings"])


def test_null_states_are_outside_the_band_and_skipped_by_the_figures(tmp_path):
    """auv1 2 m off in surge at 1-2 s, pitched 35 degrees at 3 s, its states null at 0, 6 and 7 s (as another
    program might log them): it settles at 8 s, not before, and the maxima, RMS and pitch come from the rest."""
    samples = _on_slot(11, lambda k: np.array([2.0 if k in (1, 2) else 0, 0, 0]))
    samples[3][1]["auv1"][0][4] = math.radians(35.0)
    for k in (0, 6, 7):
        samples[k][1]["auv1"][0][:] = np.nan
    _write(tmp_path / "run.mcap", _scenario("syn", "auv0", OFFSET.tolist(), PROGRAM), "syn", samples, OFFSET.tolist())
    s = build_report(tmp_path, figures=False)
    (part,) = s["tracking"]["auv1"]
    assert part["settling_time_s"] == 8.0 and part["first_within_s"] == 3.0
    np.testing.assert_allclose(part["max_abs_m"], [2.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(part["rms_m"], [1.0, 0.0, 0.0], atol=1e-9)  # sqrt(2 * 4 / 8 finite samples)
    np.testing.assert_allclose(part["steady_state_m"], [0.0, 0.0, 0.0], atol=1e-9)
    pitch = s["constraints"]["auv1"]["pitch"]
    assert (pitch["count"], pitch["samples"], pitch["t_worst_s"]) == (1, 8, 3.0)
    assert pitch["worst"] == pytest.approx(35.0)
    assert "auv1: 3 of 11 logged states hold non-finite values" in " ".join(s["warnings"]) and part["samples"] == 11


STATUS = keys.status("syn", "auv1")


def _status(k: int, **values) -> tuple[str, dict, float]:
    ok = m.decode(m.encode("status", id="auv1", k=k, t=float(k), solve_ms=2.0, qp_ms=0.5, status="solved",
                           mode="mpc", iterations=3, slack={"cone": 0.25}, rejected=0))
    return STATUS, {**ok, **values}, float(k)


@pytest.mark.parametrize("mpc, extra, says", [
    ("", [_status(0), _status(1, solve_ms=None), _status(2, slack={"cone": None})],
     f"{STATUS}: values that are not finite numbers skipped: solve_ms in 1 message(s), slack.cone in 1 message(s)"),
    ('mpc = "abc"', [], "the scenario's auv1.mpc is a str, not a table: ignored (defaults used)"),
    ("mpc = { min_separation = nan }", [], "auv1: mpc.min_separation = nan is not a finite number; the default 3"),
])
def test_odd_logged_or_scenario_values_are_skipped_with_a_warning_naming_them(tmp_path, mpc, extra, says):
    """A null solve_ms or slack, a wrong-typed mpc table, a NaN limit (a hand-edited log or scenario): the report
    is written (valid JSON), with MpcConfig's defaults and a warning naming the topic or table."""
    _write(tmp_path / "run.mcap", _scenario("syn", "auv0", OFFSET.tolist(), PROGRAM) + mpc, "syn", _on_slot(5),
           OFFSET.tolist(), extra)
    s = build_report(tmp_path, figures=False)
    assert any(says in w for w in s["warnings"]), s["warnings"]
    assert s["limits"]["auv1"]["min_separation_m"] == 3.0 and s["separation"]["threshold_m"] == 3.0
    assert json.loads((tmp_path / "report" / "summary.json").read_text())["warnings"] == s["warnings"]
    if extra:
        solve = s["solve"]["auv1"]
        assert solve["solve_ms"]["n"] == 2 and solve["qp_ms"]["n"] == 3 and solve["slack_max"] == {"cone": 0.25}


def test_without_matplotlib_the_report_is_written_and_figures_are_refused_clearly(synthetic, tmp_path, monkeypatch,
                                                                                 capsys):
    for name in [n for n in sys.modules if n.partition(".")[0] == "matplotlib" or n == "fleet.report.figures"]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now fails, as when it is not installed
    s = build_report(synthetic, tmp_path / "a", figures=False)
    assert s["figures"] == [] and (tmp_path / "a" / "report.md").exists()
    assert main([str(synthetic), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "need matplotlib" in err and "--no-figures" in err and "Traceback" not in err
    assert not (tmp_path / "b").exists()  # refused before anything is written


def test_the_report_imports_matplotlib_only_to_draw_and_its_modules_do_not_import_the_command():
    check = ("import sys, fleet.report.cli; assert 'matplotlib' not in sys.modules; "
             "[sys.modules.pop(n) for n in list(sys.modules) if n.startswith('fleet.report')]; "
             "import fleet.report.figures, fleet.report.analysis, fleet.report.markdown; "
             "assert 'fleet.report.cli' not in sys.modules, 'a report module imports the command back'")
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, env=ENV, timeout=60,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr


def test_report_directory_can_be_elsewhere_and_is_made(synthetic, tmp_path):
    out = tmp_path / "a" / "b"
    s = build_report(synthetic, out, figures=False)
    assert Path(s["output_dir"]) == out and (out / "summary.json").exists()
    shutil.rmtree(out)


def _foreign_log(path, extra):
    """An MCAP written by another program (the plain mcap writer): two vehicles' states, then ``extra``."""
    from mcap.writer import Writer

    msgs = [(f"fleet/x/auv/{vid}/state",
             json.dumps({"t": float(k), "eta": [k, e, 0, 0, 0, 0], "nu": [1, 0, 0, 0, 0, 0]}))
            for k in range(5) for vid, e in (("lead", 0.0), ("f1", 10.0))] + extra
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("", "other-program")
        schema, channels = w.register_schema("x", "jsonschema", b"{}"), {}
        for i, (topic, data) in enumerate(msgs):
            channels.setdefault(topic, w.register_channel(topic, "json", schema))
            w.add_message(channels[topic], log_time=i, publish_time=i, data=data.encode())
        w.finish()
    return path


FORMATION = ("fleet/x/formation", json.dumps({"seq": 0, "transition": "instant", "blend_time": 60.0,
                                               "phases": [{"t": 0.0, "offsets": {"f1": [0.0, 10.0, 0.0]}}]}))


@pytest.mark.parametrize("extra, says", [
    ([FORMATION, ("fleet/x/auv/f1/status", json.dumps({"solve_ms": 1.0}))], "malformed status message"),
    ([(FORMATION[0], FORMATION[1].replace('"seq": 0', '"seq": "first"'))], "seq that is not a number"),
    ([(FORMATION[0], json.dumps({"seq": 0, "phases": "none"}))], "logged formation (seq 0) is not a valid schedule"),
    ([("fleet/x/formation", "[1, 2]")], "not a JSON object"),
    ([FORMATION, ("fleet/x/auv/f1/status", "[]")], "not a JSON object"),
])
def test_a_log_of_another_program_gets_a_clear_error_not_a_traceback(tmp_path, capsys, extra, says):
    log = _foreign_log(tmp_path / "other.mcap", extra)
    assert main([str(log), "--no-figures", "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err


def test_a_phase_beginning_at_the_final_sample_leaves_that_sample_out(tmp_path):
    """A run cut at a phase change (``fleet run case2.toml --duration 600``): the final sample is measured
    against the new slot, so the part before it stays half-open, and a warning says the sample is left out."""
    offset = OFFSET.tolist()
    with McapLogger(tmp_path / "run.mcap", "syn", _scenario("syn", "auv0", offset, PROGRAM), "synthetic") as log:
        phases = [{"t": 0.0, "offsets": {"auv1": offset}}, {"t": 20.0, "offsets": {"auv1": [-30.0, 0.0, 0.0]}}]
        log.log(keys.formation("syn"), m.decode(m.encode("formation", seq=0, transition="instant", blend_time=60.0,
                                                         phases=phases)), 0.0)
        for k, (t, vehicles) in enumerate(_on_slot(21)):
            for vid, (eta, nu) in vehicles.items():
                log.log(keys.state("syn", vid), _state(vid, k, t, eta, nu), t)
        log.close({"outcome": "completed"})
    s = build_report(tmp_path, figures=False)
    last = s["tracking"]["auv1"][-1]
    assert last["end_s"] == 20.0 and last["settling_time_s"] == 0.0
    np.testing.assert_allclose(last["max_abs_m"], [0.0, 0.0, 0.0], atol=1e-9)
    assert any("begins at the run's last sample (20 s)" in w for w in s["warnings"])


# --- navigation and health ------------------------------------------------------------------------------------------
NAV_TABLE = "[vehicles.navigation]\nseed = {seed}\n[vehicles.navigation.relative_fix]\n"
LIMITS = "[vehicles.mpc.limits]\nmin_input = [100.0, -1.0, -1.0]\n"
# auv2's monitor judges a horizontal 1-sigma above 0.3 m uncertain: its filter starts at 1 m, so it flies degraded,
# then safe (after 2 s), then degraded and nominal again (3 s after the sigma falls below 0.3 m)
TIGHT_MONITOR = "[vehicles.monitor]\nposition_sigma_m = 0.3\nsafe_after_s = 2.0\nrecover_s = 3.0\n"


def _navigating_case1() -> str:
    """deploy/scenarios/case1.toml with a relative-fix navigation table for each follower (seeds 1 and 2)."""
    first, second, third = resources.scenario("case1").read_text().split(LIMITS)
    return (first + LIMITS + NAV_TABLE.format(seed=1) + second + LIMITS + NAV_TABLE.format(seed=2) + TIGHT_MONITOR
            + third)


@pytest.fixture(scope="module")
def nav_run(tmp_path_factory):
    """20 s of case 1 with both followers flying on their navigation estimates, real processes; auv2 leaves
    nominal, so the run ends 'degraded' (exit 3)."""
    out = tmp_path_factory.mktemp("nav")
    scenario = out / "case1-nav.toml"
    scenario.write_text(_navigating_case1())
    done = subprocess.run([sys.executable, "-m", "fleet", "run", str(scenario), "--out", str(out / "run"),
                           "--duration", "20", "--no-progress"], capture_output=True, text=True, env=ENV,
                          timeout=180, cwd=ROOT)
    assert done.returncode == 3, done.stderr
    return out / "run"


@pytest.fixture(scope="module")
def nav_report(nav_run):
    return build_report(nav_run)


def _expected_nav(mcap: Path, vid: str) -> dict:
    """The navigation columns of the run's only part, computed here from the topics alone."""
    from fleet.mcaplog import read_topic

    truth = {s["t"]: np.array(s["eta"][0:3]) for s in read_topic(mcap, keys.state("case1", vid))}
    navs = read_topic(mcap, keys.nav("case1", vid))
    error = np.array([np.array(n["eta"][0:3]) - truth[n["t"]] for n in navs])
    sigma = np.array([math.sqrt(np.linalg.eigvalsh([[c[0], c[1]], [c[1], c[3]]])[-1])
                      for c in (n["position_cov"] for n in navs)])
    horizontal = np.linalg.norm(error[:, 0:2], axis=1)
    return {"samples": len(navs), "horizontal_rms_m": math.sqrt(np.mean(horizontal ** 2)),
            "horizontal_max_m": horizontal.max(), "t_horizontal_max_s": navs[int(np.argmax(horizontal))]["t"],
            "depth_rms_m": math.sqrt(np.mean(error[:, 2] ** 2)), "sigma_h_mean_m": sigma.mean(),
            "within_2sigma_fraction": np.mean(horizontal <= 2 * sigma)}


def test_navigation_columns_equal_an_independent_computation_from_the_topics(nav_run, nav_report):
    from fleet.mcaplog import read_topic

    s, mcap = nav_report, nav_run / "run.mcap"
    assert [(p["start_s"], p["end_s"]) for p in s["parts"]] == [(0.0, 20.0)]
    summary = json.loads((nav_run / "summary.json").read_text())
    for vid in ("auv1", "auv2"):
        (nav,) = s["navigation"][vid]
        expected = _expected_nav(mcap, vid)
        assert expected["samples"] == 20  # one estimate a tick, at 0 to 19 s
        assert {name: nav[name] for name in expected} == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert 0 < nav["horizontal_rms_m"] < 2.0 and 0 < nav["sigma_h_mean_m"] < 1.0
        rms_x, rms_y, _ = s["tracking"][vid][0]["rms_m"]
        assert nav["slot_horizontal_rms_m"] == pytest.approx(math.hypot(rms_x, rms_y), rel=1e-12)
        (health,) = s["health"][vid]
        modes = [h["mode"] for h in read_topic(mcap, keys.health("case1", vid))]
        assert health["seconds"] == {mode: float(modes.count(mode)) for mode in ("nominal", "degraded", "safe")}
        assert health["seconds"] == summary["vehicles"][vid]["health_s"]  # the supervisor's books, Ts = 1 s
    assert s["health"]["auv2"][0]["seconds"]["safe"] > 0 and s["health"]["auv2"][0]["seconds"]["degraded"] > 0
    assert s["health"]["auv2"][0]["causes_s"]["uncertain"] > 0
    assert s["source"]["outcome"] == "degraded" and not s["warnings"]
    text = (nav_run / "report" / "report.md").read_text()
    nav, seconds = s["navigation"]["auv2"][0], s["health"]["auv2"][0]["seconds"]
    assert "## Navigation and health" in text and "| nav error RMS (m) |" in text
    assert (f"| auv2 | 0 straight | 0-20 | {nav['slot_horizontal_rms_m']:.2f} | {nav['horizontal_rms_m']:.3f} | "
            f"{nav['horizontal_max_m']:.3f} |") in text
    assert f"| {seconds['nominal']:.0f} | {seconds['degraded']:.0f} | {seconds['safe']:.0f} |" in text


def test_each_navigating_follower_gets_a_navigation_figure(nav_run, nav_report):
    assert {"nav_auv1.png", "nav_auv2.png", "errors_auv2.png"} <= set(nav_report["figures"])
    for name in ("nav_auv1.png", "nav_auv2.png"):
        data = (nav_run / "report" / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name


def test_a_log_without_navigation_has_no_navigation_columns(demo, demo_report):
    """Case 1 without navigation tables: its followers are monitored (health topics), none navigates."""
    assert demo_report["navigation"] == {} and set(demo_report["health"]) == {"auv1", "auv2"}
    assert demo_report["health"]["auv1"][0]["seconds"] == {"nominal": 120.0, "degraded": 0.0, "safe": 0.0}
    assert not [f for f in demo_report["figures"] if f.startswith("nav_")]
    text = (demo / "report" / "report.md").read_text()
    assert "## Navigation and health" in text and "nominal (s)" in text
    assert "nav error" not in text and "claimed sigma" not in text


NAV_ERROR = np.array([0.3, 0.4, 0.1])  # estimate less truth: 0.5 m horizontally, 0.1 m in depth
NAV_COV = [0.09, 0.0, 0.0, 0.04, 0.0, 0.01]  # a claimed horizontal 1-sigma of 0.3 m (the larger axis)


def _nav(k: int, samples: list, **edits) -> tuple[str, dict, float]:
    """The nav message of tick k: auv1's true position plus NAV_ERROR, then ``edits`` (None: the field left out)."""
    t, vehicles = samples[k]
    eta = np.array(vehicles["auv1"][0], dtype=float)
    eta[0:3] += NAV_ERROR
    msg = m.decode(m.encode("nav", id="auv1", k=k, t=t, eta=eta, nu=vehicles["auv1"][1], position_cov=NAV_COV,
                            heading_bias=0.0, heading_bias_std=0.01, counts={"ticks": k + 1}))
    msg = {**msg, **edits}
    return keys.nav("syn", "auv1"), {n: v for n, v in msg.items() if v is not None}, t


def _health(k: int, mode: str) -> tuple[str, dict, float]:
    msg = m.decode(m.encode("health", id="auv1", k=k, t=float(k), mode="nominal", causes=[]))
    return keys.health("syn", "auv1"), {**msg, "mode": mode}, float(k)


def test_a_bad_nav_or_health_message_is_skipped_with_a_warning(tmp_path):
    """A hand-edited log: of 7 nav messages one lacks its position_cov and one holds a null in its eta, one
    health message has a mode this runtime does not know. The report is written, from the rest, with a warning
    per topic; the known navigation error is reported exactly."""
    samples = _on_slot(8)
    extra = [_nav(k, samples) for k in range(5)] + [_nav(5, samples, position_cov=None),
                                                   _nav(6, samples, eta=[0.0, None, 0, 0, 0, 0])]
    extra += [_health(k, "degraded" if k in (2, 3) else "nominal") for k in range(7)] + [_health(7, "confused")]
    _write(tmp_path / "run.mcap", _scenario("syn", "auv0", OFFSET.tolist(), PROGRAM), "syn", samples,
           OFFSET.tolist(), extra)
    s = build_report(tmp_path)
    warnings = " ".join(s["warnings"])
    assert ("fleet/syn/auv/auv1/nav: 2 of 7 message(s) skipped, a field missing or not what this runtime writes "
            "(position_cov in 1, eta in 1)") in warnings
    assert "fleet/syn/auv/auv1/health: 1 of 8 message(s) skipped" in warnings and "(mode in 1)" in warnings
    (nav,) = s["navigation"]["auv1"]
    assert nav["samples"] == 5 and nav["t_horizontal_max_s"] is not None
    for name, value in (("horizontal_rms_m", 0.5), ("horizontal_max_m", 0.5), ("depth_rms_m", 0.1),
                        ("sigma_h_mean_m", 0.3), ("within_2sigma_fraction", 1.0), ("slot_horizontal_rms_m", 0.0)):
        assert nav[name] == pytest.approx(value, abs=1e-9), name
    assert s["health"]["auv1"][0]["seconds"] == {"nominal": 5.0, "degraded": 2.0, "safe": 0.0}
    assert "nav_auv1.png" in s["figures"]
    assert json.loads((tmp_path / "report" / "summary.json").read_text())["navigation"] == s["navigation"]


def test_states_from_stale_telemetry_are_left_out_of_tracking_and_counted(tmp_path):
    """A bridged follower frozen 100 m off for 3 ticks while its telemetry was stale: those states carry the
    bridge's ``telemetry`` fault, and the report leaves them out, saying how many; a fault that does not make the
    telemetry stale (disarmed) leaves the state in."""
    scenario = _scenario("syn", "auv0", OFFSET.tolist(), PROGRAM)
    samples = _on_slot(21, lambda k: np.array([100.0 if 5 <= k < 9 else 0.0, 0, 0]))
    path = tmp_path / "run.mcap"
    with McapLogger(path, "syn", scenario, "synthetic") as log:
        log.log(keys.formation("syn"), m.decode(m.encode("formation", seq=0, **_formation(OFFSET.tolist()))), 0.0)
        for k, (t, vehicles) in enumerate(samples):
            for vid, (eta, nu) in vehicles.items():
                faults = {"telemetry": 0.1 * k} if vid == "auv1" and 5 <= k < 8 else {}
                if vid == "auv1" and k == 8:
                    faults = {"disarmed": 1.0}
                state = m.decode(m.encode("state", id=vid, k=k, t=t, eta=eta, nu=nu, act=[896.0, 0.0, 0.0],
                                          **({"faults": faults} if faults else {})))
                log.log(keys.state("syn", vid), state, t)
        log.close({"outcome": "degraded"})
    s = build_report(tmp_path, figures=False)
    assert s["vehicles"]["stale_states"] == {"auv1": 3}
    assert any("auv1: 3 states from stale telemetry" in w for w in s["warnings"])
    first = s["tracking"]["auv1"][0]
    assert first["samples"] == 7 and first["max_abs_m"][0] == pytest.approx(100.0)  # the disarmed one counts


def test_ekf_origin_changes_are_counted_and_said_and_their_states_tracked(tmp_path):
    """A bridged follower whose EKF origin changed three times (its states carry the bridge's ``ekf_origin`` fault
    with its age, the third raised anew while the second stood): three changes, a warning, and every state tracked
    (re-expressed positions are where the vehicle was)."""
    scenario = _scenario("syn", "auv0", OFFSET.tolist(), PROGRAM)
    samples = _on_slot(21, lambda k: np.zeros(3))
    ages = {5: 0.4, 6: 1.4, 12: 0.9, 13: 0.2}
    with McapLogger(tmp_path / "run.mcap", "syn", scenario, "synthetic") as log:
        log.log(keys.formation("syn"), m.decode(m.encode("formation", seq=0, **_formation(OFFSET.tolist()))), 0.0)
        for k, (t, vehicles) in enumerate(samples):
            for vid, (eta, nu) in vehicles.items():
                faults = {"ekf_origin": ages[k]} if vid == "auv1" and k in ages else {}
                state = m.decode(m.encode("state", id=vid, k=k, t=t, eta=eta, nu=nu, act=[896.0, 0.0, 0.0],
                                          **({"faults": faults} if faults else {})))
                log.log(keys.state("syn", vid), state, t)
        log.close({"outcome": "degraded"})
    s = build_report(tmp_path, figures=False)
    assert s["vehicles"]["origin_changes"] == {"auv1": 3} and s["vehicles"]["stale_states"] == {}
    assert any(w.startswith("auv1: its EKF origin changed 3 times") for w in s["warnings"])
    assert sum(part["samples"] for part in s["tracking"]["auv1"]) == 21
