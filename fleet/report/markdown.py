"""The report as Markdown, rendered from the summary dict alone (so a summary.json can be rendered again)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping


def _fmt(x: Any, digits: int = 2) -> str:
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        return " / ".join(_fmt(v, digits) for v in x)
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header), *("| " + " | ".join(r) + " |" for r in rows)]


def _violations(checks: Mapping[str, Mapping[str, Any]]) -> str:
    """"0" or "rudder 3 (0.61 rad), ..." for the inputs with violations."""
    bad = [f"{name} {c['count']} ({_fmt(c['worst'], 3)} {c['unit']})" for name, c in checks.items() if c["count"]]
    return ", ".join(bad) if bad else ("0" if checks else "-")


def _share(check: Mapping[str, Any]) -> str:
    if not check["samples"]:
        return "0 of 0"
    return f"{check['count']} of {check['samples']} ({100 * check['fraction']:.1f}%)"


def _navigation(summary: Mapping[str, Any]) -> list[str]:
    """The navigation and health table, when the log has nav or health topics: per follower and part, its true
    slot error beside its navigation error (only when any follower navigates) and its seconds per health mode."""
    navs, healths = summary.get("navigation") or {}, summary.get("health") or {}
    ids = [vid for vid in summary["vehicles"]["followers"] if vid in navs or vid in healths]
    if not ids:
        return []
    modes = ("nominal", "degraded", "safe")
    header = ["follower", "part", "t (s)"]
    text = ["", "## Navigation and health", ""]
    if navs:
        header += ["slot error RMS (m)", "nav error RMS (m)", "nav error max (m)", "depth nav error RMS (m)",
                   "claimed sigma (m)", "within 2 sigma"]
        text.append("Slot error: the true position's horizontal distance from the commanded slot. Nav error: the "
                    "follower's estimate (what its controller flew by) less its true position, horizontal unless "
                    "said; claimed sigma: the estimate's horizontal 1-sigma (larger axis), mean over the part; "
                    "within 2 sigma: the share of samples whose horizontal nav error is within twice it.")
    if healths:
        header += [f"{mode} (s)" for mode in modes]
        text += [""] if navs else []
        text.append("Health: seconds in each mode of the follower's monitor.")
    parts = {p["index"]: p for p in summary["parts"]}
    rows = []
    for vid in ids:
        nav = {e["part"]: e for e in navs.get(vid, [])}
        health = {e["part"]: e for e in healths.get(vid, [])}
        for index in sorted(set(nav) | set(health)):
            p = parts[index]
            row = [vid, f"{index} {p['label']}".strip(), f"{p['start_s']:g}-{p['end_s']:g}"]
            if navs:
                n = nav.get(index, {})
                within = n.get("within_2sigma_fraction")
                row += [_fmt(n.get("slot_horizontal_rms_m")), _fmt(n.get("horizontal_rms_m"), 3),
                        _fmt(n.get("horizontal_max_m"), 3), _fmt(n.get("depth_rms_m"), 3),
                        _fmt(n.get("sigma_h_mean_m"), 3), "-" if within is None else f"{100 * within:.0f}%"]
            if healths:
                seconds = health.get(index, {}).get("seconds")
                row += [_fmt(seconds[mode], 0) if seconds else "-" for mode in modes]
            rows.append(row)
    return [*text, "", *_table(header, rows)]


MAX_TRANSITIONS_SHOWN = 20  # per follower in report.md (summary.json has them all)


def _link(link: Mapping[str, Any] | None) -> list[str]:
    """The acoustic link section: packets by sender and recipient, the delivered packets' delay, per follower the
    age of the leader's information and its mode transitions."""
    if not link:
        return []
    lines = ["", "## Acoustic link", "",
             f"{link['messages']} packet deliveries (one per packet per recipient): {link['delivered']} delivered, "
             f"{link['lost']} lost, {link['silenced']} silenced (the sender's modem quiet).", ""]
    rows = []
    for sender, entry in link["packets"].items():
        for i, (to, c) in enumerate(entry["to"].items()):
            rows.append([sender, _fmt(entry["sent"]) if i == 0 else "", to, str(c["delivered"]), str(c["lost"]),
                         str(c["silenced"]), f"{100 * c['delivered_fraction']:.0f}%"])
    lines += _table(["sender", "sent", "recipient", "delivered", "lost", "silenced", "delivered share"], rows)
    delay = link.get("delay_s")
    if delay:
        lines += ["", f"Delay of the delivered packets (modem latency and the sound's travel): p50 "
                      f"{_fmt(delay['p50'], 3)} s, p99 {_fmt(delay['p99'], 3)} s, max {_fmt(delay['max'], 3)} s."]
    lines += ["", f"Age of the leader's information: at each of the follower's ticks, the time since the state of "
                  f"the newest leader packet it had by then (the start state before any). Above "
                  f"{link['leader_timeout_s']:g} s (leader_timeout_s) the leader counts as silent, above "
                  f"{link['leader_lost_s']:g} s (leader_lost_s) as lost.", ""]
    rows = [[vid, _fmt(a["max_s"], 1), _fmt(a["t_max_s"], 1), _fmt(a["p50_s"], 1), _fmt(a["p95_s"], 1),
             _fmt(a["above_timeout_s"], 0), _fmt(a["above_lost_s"], 0)]
            for vid, a in ((vid, f["leader_age"]) for vid, f in link["followers"].items())]
    lines += _table(["follower", "max (s)", "at (s)", "p50 (s)", "p95 (s)",
                     f"above {link['leader_timeout_s']:g} s (s)", f"above {link['leader_lost_s']:g} s (s)"], rows)
    rows = []
    for vid, f in link["followers"].items():
        changes = f["transitions"] or []
        rows += [[vid, _fmt(c["t"], 1), c["from"], c["to"], ", ".join(c["causes"]) or "-"]
                 for c in changes[:MAX_TRANSITIONS_SHOWN]]
        if len(changes) > MAX_TRANSITIONS_SHOWN:
            rows.append([vid, "...", f"{len(changes) - MAX_TRANSITIONS_SHOWN} more in summary.json", "", ""])
    if rows:
        lines += ["", "Health mode transitions:", "", *_table(["follower", "t (s)", "from", "to", "causes"], rows)]
    return lines


def _mission(mission: Mapping[str, Any] | None) -> list[str]:
    """The mission section: per straight leg the leader's cross-track error, how close it came to the leg's end and
    the followers' errors; per turn the largest errors and the closest two vehicles; a survey's sonar coverage."""
    if not mission:
        return []
    lines = ["", "## Mission", "",
             "Per straight leg (transit or survey line): the leader's cross-track error past the leg's first quarter, "
             "its closest approach to the leg's end, and each follower's steady state (mean |error| over the last "
             f"quarter of the leg's straight part, which ends {mission['preview_s']:g} s, the leader's plan horizon, "
             "before a turn: from there the followers prepare it) and RMS over the whole leg, Err_x / Err_y / Err_z "
             "(m). A turn runs from the end of one straight part to the next leg.", ""]
    rows, follower_rows = [], []
    for leg in mission["legs"]:
        ct = leg["leader_cross_track"]
        span = "-" if leg["start_s"] is None else f"{leg['start_s']:g}-{leg['end_s']:g}"
        rows.append([f"{leg['leg']} {leg['kind']}", span, _fmt(ct["rms"], 3), _fmt(ct["max"], 3),
                     _fmt(ct.get("rms_whole_leg"), 3), _fmt(leg["end_miss_m"])])
        follower_rows += [[f"{leg['leg']} {leg['kind']}", vid, f"{leg['start_s']:g}-{leg['straight_end_s']:g}",
                           _fmt(f["steady_m"], 3), _fmt(f["rms_m"], 3)] for vid, f in leg["followers"].items()]
    lines += _table(["leg", "t (s)", "leader cross-track RMS (m)", "max (m)", "RMS over the whole leg (m)",
                     "end passed at (m)"], rows)
    if follower_rows:
        lines += ["", *_table(["leg", "follower", "straight part (s)", "steady x / y / z (m)",
                               "RMS over the leg x / y / z (m)"], follower_rows)]
    rows = [[str(turn["turn"]), f"{turn['start_s']:g}-{turn['end_s']:g}",
             ", ".join(f"{vid} {_fmt(e)}" for vid, e in turn["largest_error_m"].items()) or "-",
             "-" if not turn["closest"] or turn["closest"]["pair"] is None else
             f"{'-'.join(turn['closest']['pair'])} {_fmt(turn['closest']['distance_m'])}"]
            for turn in mission["turns"]]
    if rows:
        lines += ["", *_table(["turn", "t (s)", "largest error, norm (m)", "closest two (m)"], rows)]
    survey = mission.get("survey")
    if survey:
        lines += ["", f"Sonar coverage of the survey lines' area ({_fmt(survey['area_m2'], 0)} m^2) by a "
                      f"{survey['swath_m']:g} m swath from every vehicle on the lines: {survey['covered_fraction']:.2%}"
                  + (" (no gap)." if survey["full"] else f", gaps {_fmt(survey['gap_area_m2'], 0)} m^2, the widest "
                                                       f"{_fmt(survey['widest_gap_m'], 1)} m across.")]
    return lines


def markdown(summary: Mapping[str, Any]) -> str:
    """The report as markdown: tracking per part, navigation and health, the acoustic link, constraints,
    separation, solve times, pool, figures."""
    src, settings = summary["source"], summary["settings"]
    lines = [f"# Run report: {src.get('scenario') or src['mcap']}", "",
             f"Log `{src['mcap']}`, fleet `{src['fleet']}`, leader `{summary['vehicles']['leader']}`, "
             f"{summary['time_s'][0]:g} to {summary['time_s'][1]:g} s"
             + (", **truncated log (completed chunks only)**" if src["truncated"] else "") + ".", ""]
    lines += ["## Formation tracking", "",
              f"Errors in the leader's level frame, Err_x / Err_y / Err_z (m). Steady state: mean |error| over the "
              f"last {settings['steady_fraction']:.0%} of the part; settling: time after the part's start from "
              f"which |error| <= {settings['tolerance_m']} m on every axis until its end (- if never).", ""]
    rows = []
    parts = {p["index"]: p for p in summary["parts"]}
    for vid, entries in summary["tracking"].items():
        for e in entries:
            p = parts[e["part"]]
            settled = _fmt(e["settling_time_s"], 0)
            if e["settling_time_s"] is None and e["first_within_s"] is not None:
                settled = f"- (in band at {e['first_within_s']:.0f})"
            rows.append([vid, str(p["phase"]), f"{e['part']} {p['label']}".strip(), f"{e['start_s']:g}-{e['end_s']:g}",
                         _fmt(e["steady_state_m"], 3), _fmt(e["max_abs_m"]), settled, _fmt(e["rms_m"])])
    lines += _table(["follower", "phase", "part", "t (s)", "steady state (m)", "max abs (m)", "settling (s)",
                     "RMS (m)"], rows)
    lines += _navigation(summary)
    lines += _link(summary.get("link"))
    lines += ["", "## Constraints", "",
              "Logged samples beyond a hard limit, worst value in brackets. Actuators: commands outside the bounds "
              "and rates between consecutive commands. Sensor cone: bearing to the leader outside +-cone of own "
              "heading, over all samples / over the samples where the commanded slot itself is inside the cone.",
              ""]
    rows = []
    for vid, c in summary["constraints"].items():
        act = c.get("actuators", {})
        row = [vid, _violations({n: a["bounds"] for n, a in act.items()}),
               _violations({n: a["rate"] for n, a in act.items()})]
        if "turn_radius" in c:
            turn, pitch, cone = c["turn_radius"], c["pitch"], c["sensor_cone"]
            row += [f"{turn['count']}" + (f" (R {_fmt(turn.get('worst_radius_m'), 1)} m)" if turn["count"] else ""),
                    f"{pitch['count']} (max {_fmt(pitch['worst'], 1)} deg)",
                    f"{_share(cone['all'])} / {_share(cone['slot_inside'])} (max {_fmt(cone['all']['worst'], 1)} deg)"]
        else:
            row += ["-", "-", "-"]
        rows.append(row)
    lines += _table(["vehicle", "actuator bounds", "actuator rates", "turn radius", "pitch", "sensor cone"], rows)
    sep = summary["separation"]
    lines += ["", "## Separation", "",
              f"Minimum distance between any two vehicles: {_fmt(sep['min_m'])} m, "
              f"{'-'.join(sep['pair']) if sep['pair'] else '-'} at {_fmt(sep['t_s'], 1)} s "
              f"(controller's minimum {sep['threshold_m']:g} m).", ""]
    lines += _table(["pair", "min (m)", "at (s)", f"samples < {sep['threshold_m']:g} m"],
                    [[k, _fmt(v["min_m"]), _fmt(v["t_s"], 1), str(v["below_threshold"])]
                     for k, v in sep["pairs"].items()])
    lines += ["", "## Controller timing", "", "solve_ms: the whole controller step; the first step (start-up) is "
              "also shown apart.", ""]
    rows = []
    for vid, s in summary["solve"].items():
        solve = s["solve_ms"]
        rows.append([vid, str(solve["n"]), _fmt(solve["p50"]), _fmt(solve["p99"]), _fmt(solve["max"]),
                     _fmt(solve.get("first")), _fmt(solve.get("max_after_first")),
                     ", ".join(f"{k} {v}" for k, v in s.get("status", {}).items()) or "-"])
    lines += _table(["follower", "n", "p50 (ms)", "p99 (ms)", "max (ms)", "first (ms)", "max after first (ms)",
                     "status"], rows)
    pool = summary.get("pool")
    if pool:
        lines += ["", "## Pool tracking", "", f"{pool['follower']} tracking {pool['target']}: {pool['definition']}.",
                  ""]
        lines += _table(["quantity", "acquired at (s)", "max abs", "RMS", "tolerance"],
                        [[f"{q} ({pool[q]['unit']})", _fmt(pool[q]["acquired_s"], 1), _fmt(pool[q]["max_abs"], 3),
                          _fmt(pool[q]["rms"], 3), _fmt(pool[q]["tolerance"])] for q in ("depth", "heading")])
    lines += _mission(summary.get("mission"))
    if summary.get("figures"):
        lines += ["", "## Figures", "", *(f"![{Path(f).stem}]({f})" for f in summary["figures"])]
    if summary.get("warnings"):
        lines += ["", "## Warnings", "", *(f"- {w}" for w in summary["warnings"])]
    return "\n".join(lines) + "\n"
