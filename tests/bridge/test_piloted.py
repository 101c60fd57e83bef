"""A piloted leader under `fleet run`: the test vehicle's scripted pilot flies a track (straight, a turn, straight)
through its own modes, the bridge only observes it, and two simulated BlueROV2 followers hold their slots."""

from __future__ import annotations

import json
import subprocess

import numpy as np

from fleet import resources
from fleet.mcaplog import read_topic
from tests.bridge.conftest import free_udp_port
from tests.fleet.runs import ENV, fleet_command, logged_states, wait_for

SCENARIO = resources.scenario("piloted-leader")
# the vehicle's clock: the pilot takes it at 1 s and hovers while the fleet starts, goes straight at 8 s, swings
# 45 degrees to starboard at 3 deg/s from 32 s, and goes straight again
TRACK = [{"t": 1.0, "heading_deg": 0.0, "speed": 0.0, "depth": 2.0},
         {"t": 8.0, "heading_deg": 0.0, "speed": 0.5, "depth": 2.0},
         {"t": 32.0, "heading_deg": 45.0, "speed": 0.5, "depth": 2.0, "turn_rate_deg": 3.0}]
DURATION = 70.0
SETTLE_S = 15.0  # s after the leader starts a straight before its followers are judged on it
DRIVING = {"MAV_CMD_COMPONENT_ARM_DISARM", "MAV_CMD_DO_SET_MODE"}


def test_followers_hold_their_slots_behind_a_piloted_leader_that_the_bridge_only_observes(tmp_path, vehicles):
    from vehicles.formation import FormationSchedule
    from vehicles.metrics import formation_errors, steady_state_error

    track = tmp_path / "track.json"
    track.write_text(json.dumps(TRACK))
    port = free_udp_port()
    scenario = tmp_path / "piloted.toml"
    scenario.write_text(SCENARIO.read_text().replace("udpin:127.0.0.1:14552", f"udpin:127.0.0.1:{port}")
                        .replace("duration = 300.0", f"duration = {DURATION}")
                        .replace("bridge = { position_timeout = 60.0 }",
                                 "bridge = { position_timeout = 30.0, connect_timeout = 30.0 }"))
    fleet = subprocess.Popen(fleet_command("run", str(scenario), "--out", str(tmp_path / "out"), "--no-progress"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    # the pilot's track runs on the vehicle's clock: the vehicle starts once the launcher has warmed up its
    # compiled code and forked the fleet (the log exists), which after an install takes a minute of compiling
    wait_for(lambda: (tmp_path / "out" / "run.mcap").exists(), 240, "the fleet's log")
    vehicle = vehicles("--position-delay", "1.0", "--pilot", str(track), port=port)
    _, stderr = fleet.communicate(timeout=300)
    out = tmp_path / "out"
    assert fleet.returncode == 0, stderr + (out / "logs" / "rov0.log").read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "completed" and summary["ticks"] == DURATION

    # the bridge sent nothing that drives: no sticks, no arming, no mode; the pilot armed and chose ALT_HOLD
    assert vehicle.events("manual_control") == [] and vehicle.events("set_mode") == []
    commands = {e["name"] for e in vehicle.events("command")}
    assert commands and not commands & DRIVING, commands  # it asked for telemetry only
    assert [e["action"] for e in vehicle.events("pilot")] == ["arm"] and vehicle.events("failsafe") == []
    assert vehicle.events("state")[-1]["armed"] and vehicle.events("state")[-1]["mode"] == "ALT_HOLD"

    mcap = out / "run.mcap"
    times, leader = logged_states(mcap, "piloted", "rov0")
    yaw = np.degrees(np.unwrap(leader[:, 5]))
    speed = np.hypot(leader[:, 6], leader[:, 7])
    moving = times[np.argmax(speed > 0.45)]  # the first straight
    turn_start, turn_end = times[np.argmax(yaw > 1.0)], times[np.argmax(yaw > 44.0)]
    assert 10.0 <= turn_start - moving and turn_end - turn_start >= 10.0 and times[-1] - turn_end >= 20.0, \
        (moving, turn_start, turn_end)
    straights = ((moving + SETTLE_S, turn_start), (turn_end + SETTLE_S, times[-1] + 1.0))
    schedule = FormationSchedule.from_dict(read_topic(mcap, "fleet/piloted/formation")[-1])
    for vid in ("rov1", "rov2"):
        _, follower = logged_states(mcap, "piloted", vid)
        errors = formation_errors(times, leader[:, 0:6], follower[:, 0:6], schedule, vid)
        steady = [steady_state_error(times, errors, a, b, 1.0) for a, b in straights]
        in_turn = (times >= turn_start) & (times < turn_end + SETTLE_S)
        worst = np.max(np.linalg.norm(errors[in_turn], axis=1))
        print(vid, "steady |error| [surge, sway, heave] m, straight 1:", np.round(steady[0], 3), "straight 2:",
              np.round(steady[1], 3), "largest |error| in the turn m:", round(float(worst), 3))
        assert all(np.all(s <= 0.5) for s in steady), (vid, steady)

    plans = {p["t"]: p for p in read_topic(mcap, "fleet/piloted/auv/rov0/plan")}
    spread = {t: np.array(p["spread"]) for t, p in plans.items() if "spread" in p}
    assert len(spread) >= len(plans) - 3, "the piloted leader's plans carry their spread (from its third state)"
    assert all(np.all(np.diff(s) >= 0.0) for s in spread.values())  # never surer farther ahead
    for name, (a, b) in zip(("straight 1", "straight 2"), straights):
        on = [s for t, s in spread.items() if a <= t < b]
        print(f"spread on {name} (m, RMS) at 0, 6, 20, 40 s ahead: median",
              np.round(np.median([s[[0, 6, 20, 40]] for s in on], axis=0), 3))
    during = [s for t, s in spread.items() if turn_start <= t < turn_end]
    print("spread in the turn at 0, 6, 20, 40 s ahead: largest", np.round(np.max([s[[0, 6, 20, 40]] for s in during],
                                                                                 axis=0), 3))
    where = {round(t, 6): leader[i, 0:3] for i, t in enumerate(times)}
    for lead in (1, 6, 20):  # where the leader went, against where its plans said, and their spread
        pairs = [(np.linalg.norm(np.array(plans[t]["eta"][lead][0:3]) - where[round(t + lead, 6)]), s[lead])
                 for t, s in spread.items() if round(t + lead, 6) in where and t >= moving]
        missed, said = np.array(pairs).T
        within = float(np.mean(missed <= 2.0 * said))
        print(f"{lead} s ahead: missed by median {np.median(missed):.3f} m, largest {np.max(missed):.3f} m; "
              f"spread median {np.median(said):.3f} m; within twice the spread {within:.0%}")
        assert within >= 0.9, (lead, within)
