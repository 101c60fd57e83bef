"""fleet report on an acoustic link: on a real run of case2-acoustic-silent (real OS processes, the leader's modem
silent from 300 s to 420 s) read back from its MCAP log, and on a small synthetic log whose ages are known."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fleet import keys, resources
from fleet import messages as m
from fleet.mcaplog import McapLogger, read_topic
from fleet.report.analysis import analyse
from fleet.report.cli import build_report
from fleet.report.link import leader_info_age
from fleet.report.log import read_run
from tests.fleet.runs import CASE1, run_fleet

SILENT = resources.scenario("case2-acoustic-silent")
SILENCE = (300.0, 420.0)  # the leader's modem is quiet from 300 s until 420 s (the scenario's [link] silences)
LEADER_PERIOD_S = 4.0  # the leader's slot comes every 4 s (order auv0, auv1, auv0, auv2 of 2 s slots)
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def silent(tmp_path_factory) -> Path:
    """480 s of case2-acoustic-silent through ``fleet run``: the supervisor, a router, one process per vehicle."""
    out = tmp_path_factory.mktemp("silent")
    done = run_fleet(out, "--duration", "480", scenario=SILENT)
    assert done.returncode == 3, done.stderr  # degraded: the followers left nominal while the leader was silent
    assert json.loads((out / "summary.json").read_text())["outcome"] == "degraded"
    return out


@pytest.fixture(scope="module")
def silent_report(silent) -> dict:
    return build_report(silent)


@pytest.fixture(scope="module")
def silent_analysis(silent):
    return analyse(read_run(silent))[0]


def test_counts_equal_the_supervisors_and_the_logged_link_messages(silent, silent_report):
    link = silent_report["link"]
    run = json.loads((silent / "summary.json").read_text())["link"]
    fleet = silent_report["source"]["fleet"]
    logged = read_topic(silent / "run.mcap", keys.link(fleet))
    assert len(logged) >= 470 and link["messages"] == len(logged)
    for outcome in ("delivered", "lost", "silenced"):
        assert link[outcome] == run[outcome] == sum(msg["outcome"] == outcome for msg in logged), outcome
    assert link["silenced"] > 0 and link["lost"] > 0
    assert set(link["packets"]) == set(run["packets"]) == {"auv0", "auv1", "auv2"}
    for sender, entry in link["packets"].items():
        assert set(entry["to"]) == set(run["packets"][sender])
        for to, counts in entry["to"].items():
            mine = [msg for msg in logged if msg["sender"] == sender and msg["to"] == to]
            for outcome in ("delivered", "lost", "silenced"):
                assert counts[outcome] == run["packets"][sender][to].get(outcome, 0), (sender, to, outcome)
            assert counts["total"] == len(mine)
            assert counts["delivered_fraction"] == pytest.approx(counts["delivered"] / len(mine))
        # each packet sent is one message per recipient, but the last, sent as the run ended (not in the water)
        sent = len(read_topic(silent / "run.mcap", keys.packet(fleet, sender)))
        assert entry["sent"] == sent and sent - 1 <= len([x for x in logged if x["sender"] == sender]) / 2 <= sent
    delays = [msg["delay_s"] for msg in logged if msg["outcome"] == "delivered"]
    assert link["delay_s"]["n"] == len(delays) and link["delay_s"]["max"] == pytest.approx(max(delays))
    assert link["delay_s"]["p50"] == pytest.approx(run["delay_s"]["p50"])


def test_leader_age_passes_leader_lost_in_the_silence_and_stays_short_outside(silent_report, silent_analysis):
    link = silent_report["link"]
    assert (link["leader_timeout_s"], link["leader_lost_s"]) == (20.0, 60.0)  # the scenario's [link]
    for vid in ("auv1", "auv2"):
        age = silent_analysis.link.ages[vid]
        inside = (age.t >= SILENCE[0]) & (age.t <= SILENCE[1])
        assert age.age[inside].max() > 60.0
        # outside it, a packet every 4 s with now and then one or two lost in a row
        assert age.age[~inside].max() <= 3 * LEADER_PERIOD_S and age.age[~inside].min() >= 0.0
        stats = link["followers"][vid]["leader_age"]
        assert stats["samples"] == 481 and stats["max_s"] == pytest.approx(age.age.max())
        assert 120.0 <= stats["max_s"] <= 128.0 and 419.0 <= stats["t_max_s"] <= 421.0
        # from the last packet before the silence (sent in 292-300 s) until the first after it (~421 s)
        assert 96.0 <= stats["above_timeout_s"] <= 106.0 and 56.0 <= stats["above_lost_s"] <= 66.0
        assert stats["p50_s"] <= LEADER_PERIOD_S < stats["p95_s"]


def test_age_above_leader_timeout_is_exactly_when_the_follower_says_leader_silent(silent, silent_analysis):
    """The follower's own monitor, in its own process, judged the same age: every logged health message says
    ``leader_silent`` exactly at the ticks whose age in the report is above leader_timeout_s."""
    fleet = read_run(silent).fleet
    for vid in ("auv1", "auv2"):
        age = silent_analysis.link.ages[vid]
        health = read_topic(silent / "run.mcap", keys.health(fleet, vid))
        assert len(health) >= 480
        at = {t: a for t, a in zip(age.t.tolist(), age.age.tolist())}
        assert [("leader_silent" in h["causes"]) for h in health] == [at[h["t"]] > 20.0 for h in health]


def test_transitions_degraded_then_safe_then_back_after_the_silence(silent, silent_report):
    run = json.loads((silent / "summary.json").read_text())["vehicles"]
    for vid in ("auv1", "auv2"):
        changes = silent_report["link"]["followers"][vid]["transitions"]
        assert changes == run[vid]["transitions"]  # as the supervisor counted them while the run went on
        first, second, *back = changes
        assert (first["from"], first["to"], first["causes"]) == ("nominal", "degraded", ["leader_silent"])
        assert (second["from"], second["to"], second["causes"]) == ("degraded", "safe", ["leader_silent"])
        assert 315.0 <= first["t"] <= 319.0 and 355.0 <= second["t"] <= 359.0
        assert back and all(c["t"] > SILENCE[1] for c in back) and back[-1]["to"] == "nominal"


def test_markdown_section_and_figure(silent, silent_report):
    text = (silent / "report" / "report.md").read_text()
    section = text.split("## Acoustic link", 1)[1].split("\n## ", 1)[0]
    c = silent_report["link"]["packets"]["auv0"]["to"]["auv1"]
    sent = silent_report["link"]["packets"]["auv0"]["sent"]
    assert f"| auv0 | {sent} | auv1 | {c['delivered']} | {c['lost']} | {c['silenced']} |" in section
    age = silent_report["link"]["followers"]["auv2"]["leader_age"]
    assert f"| auv2 | {age['max_s']:.1f} | {age['t_max_s']:.1f} |" in section
    first = silent_report["link"]["followers"]["auv1"]["transitions"][0]
    assert f"| auv1 | {first['t']:.1f} | nominal | degraded | leader_silent |" in section
    assert "link_age.png" in silent_report["figures"] and "![link_age](link_age.png)" in text
    data = (silent / "report" / "link_age.png").read_bytes()
    assert data.startswith(PNG) and len(data) > 20_000


def test_a_run_without_a_link_has_no_link_section(tmp_path):
    done = run_fleet(tmp_path, "--duration", "20", scenario=CASE1)
    assert done.returncode == 0, done.stderr
    s = build_report(tmp_path)
    assert s["link"] is None and "link_age.png" not in s["figures"]
    assert not (tmp_path / "report" / "link_age.png").exists()
    assert "## Acoustic link" not in (tmp_path / "report" / "report.md").read_text()


# --- a synthetic log whose ages are known ----------------------------------------------------------------------------
SCENARIO = """
name = "syn"
fleet = "syn"
duration = 20.0
ts = 1.0
[link]
kind = "acoustic"
leader_timeout_s = 3.0
leader_lost_s = 6.0
[formation]
[[formation.phases]]
t = 0.0
offsets = { auv1 = [-10.0, 0.0, 0.0] }
[[vehicles]]
id = "auv0"
role = "leader"
program = [ { t = 0.0, rpm = 896.0 } ]
[[vehicles]]
id = "auv1"
role = "follower"
"""
# (sent_t, outcome, arrival t) of the leader's packets to auv1
LEADER_PACKETS = [(0.0, "delivered", 0.5), (2.0, "lost", 2.5), (4.0, "delivered", 4.5), (6.0, "silenced", 6.5),
                  (8.0, "silenced", 8.5), (10.0, "lost", 10.5), (12.0, "delivered", 12.9),
                  (14.0, "delivered", 14.0),  # no delay: used from the next tick, not the one it was sent in
                  (16.0, "delivered", 17.0)]  # arrives at a tick: used at it
AGES = [0, 1, 2, 3, 4, 1, 2, 3, 4, 5, 6, 7, 8, 1, 2, 1, 2, 1, 2, 3, 4]  # at t = 0 ... 20


def _link(sender: str, to: str, sent_t: float, outcome: str, t: float) -> dict:
    return m.decode(m.encode("link", t=t, sender=sender, to=to, k=int(sent_t), sent_t=sent_t, outcome=outcome,
                             range_m=10.0, delay_s=t - sent_t, size=32))


def _mode(age: int) -> tuple[str, list[str]]:
    return ("safe", ["leader_silent"]) if age > 6 else ("degraded", ["leader_silent"]) if age > 3 else ("nominal", [])


def _synthetic(path: Path, extra_links: tuple[dict, ...] = ()) -> Path:
    """A leader and its follower 10 m astern at 1 Hz for 0-20 s, the leader's packets as LEADER_PACKETS (one
    packet more sent at 18 s, not yet in the water at the end), one follower packet, health as the ages say, then
    ``extra_links`` on the link topic."""
    with McapLogger(path, "syn", SCENARIO, "synthetic") as log:
        log.log(keys.formation("syn"), m.decode(m.encode(
            "formation", seq=0, transition="instant", blend_time=60.0,
            phases=[{"t": 0.0, "offsets": {"auv1": [-10.0, 0.0, 0.0]}}])), 0.0)
        for k in range(21):
            t = float(k)
            for vid, north in (("auv0", 1.5 * t), ("auv1", 1.5 * t - 10.0)):
                state = m.encode("state", id=vid, k=k, t=t, eta=[north, 0, 20, 0, 0, 0], nu=[1.5, 0, 0, 0, 0, 0],
                                 act=[896.0, 0.0, 0.0])
                log.log(keys.state("syn", vid), m.decode(state), t)
            mode, causes = _mode(AGES[k])
            log.log(keys.health("syn", "auv1"), m.decode(m.encode("health", id="auv1", k=k, t=t, mode=mode,
                                                                  causes=causes)), t)
        for sent_t, outcome, t in LEADER_PACKETS + [(18.0, None, None)]:
            log.log(keys.packet("syn", "auv0"), m.decode(m.encode("packet", id="auv0", k=int(sent_t), t=sent_t,
                                                                  data=b"\x01" * 32)), sent_t)
            if outcome is not None:
                log.log(keys.link("syn"), _link("auv0", "auv1", sent_t, outcome, t), t)
        log.log(keys.link("syn"), _link("auv1", "auv0", 2.0, "delivered", 2.5), 2.5)
        for msg in extra_links:
            log.log(keys.link("syn"), msg, 20.0)
        log.close({"outcome": "degraded"})
    return path


def test_ages_counts_and_transitions_of_a_synthetic_log_are_exact(tmp_path):
    s = build_report(_synthetic(tmp_path / "run.mcap"), tmp_path / "report")
    link = s["link"]
    assert (link["messages"], link["delivered"], link["lost"], link["silenced"]) == (10, 6, 2, 2)
    assert (link["leader_timeout_s"], link["leader_lost_s"]) == (3.0, 6.0)
    assert link["packets"]["auv0"] == {"sent": 10, "to": {"auv1": {"delivered": 5, "lost": 2, "silenced": 2,
                                                                   "total": 9, "delivered_fraction": 5 / 9}}}
    assert link["packets"]["auv1"] == {"sent": None, "to": {"auv0": {"delivered": 1, "lost": 0, "silenced": 0,
                                                                     "total": 1, "delivered_fraction": 1.0}}}
    assert link["delay_s"]["n"] == 6 and link["delay_s"]["max"] == pytest.approx(1.0)
    age = link["followers"]["auv1"]["leader_age"]
    assert age == {"samples": 21, "max_s": 8.0, "t_max_s": 12.0, "p50_s": 2.0, "p95_s": 7.0,
                   "above_timeout_s": 7.0, "above_lost_s": 2.0}
    assert [(c["t"], c["from"], c["to"]) for c in link["followers"]["auv1"]["transitions"]] == [
        (4.0, "nominal", "degraded"), (5.0, "degraded", "nominal"), (8.0, "nominal", "degraded"),
        (11.0, "degraded", "safe"), (13.0, "safe", "nominal"), (20.0, "nominal", "degraded")]
    assert "link_age.png" in s["figures"] and (tmp_path / "report" / "link_age.png").read_bytes().startswith(PNG)


def test_leader_info_age_takes_the_newest_packet_not_the_last_to_arrive():
    ticks = np.arange(0.0, 21.0)
    sent = np.array([s for s, outcome, _ in LEADER_PACKETS if outcome == "delivered"])
    arrival = np.array([t for _, outcome, t in LEADER_PACKETS if outcome == "delivered"])
    assert leader_info_age(ticks, arrival, sent).tolist() == AGES
    order = np.array([4, 2, 0, 3, 1])  # the order of arrival does not matter
    assert leader_info_age(ticks, arrival[order], sent[order]).tolist() == AGES
    # a packet of 3 s overtaken by one of 5 s: the older one, arriving later, does not make the age grow
    assert leader_info_age(np.array([4.0, 6.0, 8.0]), np.array([7.0, 5.5]), np.array([3.0, 5.0])).tolist() == [
        4.0, 1.0, 3.0]
    assert leader_info_age(np.array([0.0, 5.0]), np.array([]), np.array([])).tolist() == [0.0, 5.0]


def test_a_link_message_not_as_this_runtime_writes_is_skipped_with_a_warning(tmp_path):
    bad = {**_link("auv0", "auv1", 18.0, "delivered", 18.5), "outcome": "arrived", "sent_t": None}
    s = build_report(_synthetic(tmp_path / "run.mcap", (bad,)), tmp_path / "report", figures=False)
    assert s["link"]["messages"] == 10 and s["link"]["packets"]["auv0"]["to"]["auv1"]["total"] == 9
    assert s["link"]["followers"]["auv1"]["leader_age"]["above_timeout_s"] == 7.0  # with it, 6 (20 s: 2 old)
    (warning,) = [w for w in s["warnings"] if w.startswith("fleet/syn/link")]
    assert "1 of 11 message(s) skipped" in warning and "sent_t in 1" in warning and "outcome in 1" in warning
