"""The report's PNG figures, drawn like the paper's: trajectories, velocities, and position errors per follower;
a navigating follower's navigation error; the age of the leader's information over an acoustic link; a survey's
plan view with the sonar's coverage.

Drawn with matplotlib's object API (``Figure``, Agg canvas): no pyplot state, no display needed. Only this module
imports matplotlib, and ``fleet.report`` imports it only when figures are drawn, so a report without figures
needs no matplotlib.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from fleet.report.navigation import unhealthy_spans
from fleet.report.timeline import DEPTH_CHANGE_M

if TYPE_CHECKING:
    from fleet.report.analysis import Analysis

DPI = 120
LEADER_COLOUR = "black"
HEALTH_COLOURS = {"degraded": "C1", "safe": "C3"}


def _save(fig: Figure, out: Path, name: str) -> str:
    FigureCanvasAgg(fig)
    fig.savefig(out / name, dpi=DPI)
    return name


def _colours(ids: list[str]) -> dict[str, str]:
    return {vid: f"C{i}" for i, vid in enumerate(ids)}


def _boundaries(ax, analysis: "Analysis") -> None:
    """Formation phase starts as solid grey lines, the other part starts (leader program changes) dotted."""
    phase_starts = {p.start for p in analysis.phases[1:]}
    for t in sorted(phase_starts):
        ax.axvline(t, color="0.4", lw=1.0)
    for p in analysis.parts[1:]:
        if p.start not in phase_starts:
            ax.axvline(p.start, color="0.55", lw=0.9, ls=":")


def _depth_changes(analysis: "Analysis") -> bool:
    depths = np.concatenate([tr.eta[:, 2] for tr in analysis.log.states.values()])
    return float(np.ptp(depths)) > DEPTH_CHANGE_M


def trajectories(analysis: "Analysis", out: Path) -> list[str]:
    """Plan view (east right, north up), followers' commanded slots dashed; a 3D view too when depth changes."""
    states, leader = analysis.log.states, analysis.ctx.leader
    ids = [leader, *[v for v in sorted(states) if v != leader]]
    colour = {leader: LEADER_COLOUR, **_colours([v for v in ids if v != leader])}
    fig = Figure(figsize=(7, 6.5), layout="constrained")
    ax = fig.add_subplot()
    for vid in ids:
        eta = states[vid].eta
        ax.plot(eta[:, 1], eta[:, 0], color=colour[vid], lw=1.4, label=vid + (" (leader)" if vid == leader else ""))
        ax.plot(eta[0, 1], eta[0, 0], "o", color=colour[vid], ms=5)
        ax.plot(eta[-1, 1], eta[-1, 0], "s", color=colour[vid], ms=4)
    for vid, d in analysis.followers.items():
        ax.plot(d.slots[:, 1], d.slots[:, 0], color=colour[vid], lw=0.8, ls="--", alpha=0.7)
    lt = states[leader]
    for p in analysis.parts[1:]:
        i = int(np.clip(np.searchsorted(lt.t, p.start), 0, len(lt.t) - 1))
        ax.plot(lt.eta[i, 1], lt.eta[i, 0], "x", color="0.3", ms=7)
        ax.annotate(f"{p.start:g} s", (lt.eta[i, 1], lt.eta[i, 0]), textcoords="offset points", xytext=(5, 5),
                    fontsize=8, color="0.3")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Trajectories (dashed: commanded slots; o start, square end)")
    names = [_save(fig, out, "trajectories.png")]
    if _depth_changes(analysis):
        fig = Figure(figsize=(8, 7), layout="constrained")
        ax = fig.add_subplot(projection="3d")
        for vid in ids:
            eta = states[vid].eta
            ax.plot(eta[:, 1], eta[:, 0], eta[:, 2], color=colour[vid], lw=1.3, label=vid)
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_zlabel("depth (m)")
        ax.invert_zaxis()
        ax.legend(fontsize=8)
        ax.set_title("Trajectories in 3D")
        names.append(_save(fig, out, "trajectories_3d.png"))
    return names


def velocities(analysis: "Analysis", out: Path) -> list[str]:
    """Surge, sway (heave when depth changes) and yaw rate of every vehicle against time."""
    states, leader = analysis.log.states, analysis.ctx.leader
    ids = [leader, *[v for v in sorted(states) if v != leader]]
    colour = {leader: LEADER_COLOUR, **_colours([v for v in ids if v != leader])}
    rows = [("surge u (m/s)", 0, 1.0), ("sway v (m/s)", 1, 1.0)]
    if _depth_changes(analysis):
        rows.append(("heave w (m/s)", 2, 1.0))
    rows.append(("yaw rate r (deg/s)", 5, math.degrees(1.0)))
    fig = Figure(figsize=(9, 2.3 * len(rows) + 0.6), layout="constrained")
    axes = fig.subplots(len(rows), 1, sharex=True)
    for ax, (label, j, scale) in zip(axes, rows):
        for vid in ids:
            ax.plot(states[vid].t, scale * states[vid].nu[:, j], color=colour[vid], lw=1.1, label=vid)
        _boundaries(ax, analysis)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8, ncol=len(ids))
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Velocities (body frame, over ground)")
    return [_save(fig, out, "velocities.png")]


def errors(analysis: "Analysis", out: Path) -> list[str]:
    """One figure per follower: Err_x, Err_y, Err_z against time, the settling band shaded, parts marked, its
    degraded and safe spans shaded."""
    names = []
    band = analysis.tolerance
    for i, (vid, d) in enumerate(analysis.followers.items()):
        fig = Figure(figsize=(9, 7), layout="constrained")
        axes = fig.subplots(3, 1, sharex=True)
        for ax, j, label in zip(axes, range(3), ("Err_x surge (m)", "Err_y sway (m)", "Err_z heave (m)")):
            ax.axhspan(-band, band, color="0.85", lw=0)
            ax.plot(d.t, d.errors[:, j], color=f"C{i}", lw=1.2)
            ax.axhline(0.0, color="0.5", lw=0.6)
            _boundaries(ax, analysis)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        if _health(axes, analysis, vid):
            axes[0].legend(loc="upper right", fontsize=8)
        for part in analysis.parts:
            if part.label:
                axes[0].text((part.start + part.end) / 2, 1.02, part.label, transform=axes[0].get_xaxis_transform(),
                             ha="center", va="bottom", fontsize=8, color="0.3")
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(f"{vid}: position error in {analysis.ctx.leader}'s level frame (band +-{band:g} m)")
        names.append(_save(fig, out, f"errors_{vid}.png"))
    return names


def _health(axes, analysis: "Analysis", vid: str) -> bool:
    """A follower's degraded and safe spans shaded on every axis, each mode labelled once on the first axis; True
    if there was any."""
    h = analysis.health.get(vid)
    if h is None:
        return False
    labelled: set[str] = set()
    for start, end, mode in unhealthy_spans(h, analysis.ctx.ts):
        for ax in axes:
            ax.axvspan(start, end, color=HEALTH_COLOURS[mode], alpha=0.2, lw=0,
                       label=mode if ax is axes[0] and mode not in labelled else None)
        labelled.add(mode)
    return bool(labelled)


def navigation(analysis: "Analysis", out: Path) -> list[str]:
    """One figure per navigating follower: its true distance from its slot, and its navigation error with the
    claimed 2-sigma band, against time; parts marked, degraded and safe spans shaded."""
    names = []
    for i, (vid, d) in enumerate(analysis.followers.items()):
        nav = analysis.navigation.get(vid)
        if nav is None:
            continue
        fig = Figure(figsize=(9, 6), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True)
        top.plot(d.t, np.hypot(d.errors[:, 0], d.errors[:, 1]), color=f"C{i}", lw=1.2, label="horizontal")
        top.plot(d.t, np.abs(d.errors[:, 2]), color=f"C{i}", lw=0.9, ls="--", label="|Err_z|")
        top.set_ylabel("true error from slot (m)")
        bottom.fill_between(nav.t, 0.0, 2.0 * nav.sigma_h, color="0.85", lw=0, label="claimed 2 sigma (horizontal)")
        bottom.plot(nav.t, np.hypot(nav.error[:, 0], nav.error[:, 1]), color=f"C{i}", lw=1.2, label="horizontal")
        bottom.plot(nav.t, np.abs(nav.error[:, 2]), color=f"C{i}", lw=0.9, ls="--", label="|depth|")
        bottom.set_ylabel("navigation error (m)")
        _health((top, bottom), analysis, vid)
        for ax in (top, bottom):
            ax.set_ylim(bottom=0.0)
            _boundaries(ax, analysis)
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        for part in analysis.parts:
            if part.label:
                top.text((part.start + part.end) / 2, 1.02, part.label, transform=top.get_xaxis_transform(),
                         ha="center", va="bottom", fontsize=8, color="0.3")
        bottom.set_xlabel("time (s)")
        fig.suptitle(f"{vid}: true position against its slot, navigation estimate against the truth")
        names.append(_save(fig, out, f"nav_{vid}.png"))
    return names


def link_age(analysis: "Analysis", out: Path) -> list[str]:
    """An acoustic link's run: per follower, the age of the leader's information against time with the
    leader_timeout_s and leader_lost_s levels, the leader's packets to it that were lost (x) or silenced (|) where
    they would have arrived, its degraded and safe spans shaded."""
    link = analysis.link
    if link is None or not link.ages:
        return []
    fig = Figure(figsize=(9, 1.2 + 2.4 * len(link.ages)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(link.ages), 1, sharex=True, squeeze=False)[:, 0])
    for ax, (vid, a) in zip(axes, link.ages.items()):
        ax.plot(a.t, a.age, color=LEADER_COLOUR, lw=1.1, drawstyle="steps-post", label="age")
        ax.axhline(link.timeout_s, color="C1", lw=1.0, ls="--", label=f"leader_timeout_s {link.timeout_s:g} s")
        ax.axhline(link.lost_s, color="C3", lw=1.0, ls="--", label=f"leader_lost_s {link.lost_s:g} s")
        ax.plot(a.lost_t, np.zeros(len(a.lost_t)), "x", color="0.3", ms=4, label="lost packet")
        ax.plot(a.silenced_t, np.zeros(len(a.silenced_t)), "|", color="0.5", ms=7, label="silenced packet")
        _health((ax,), analysis, vid)
        _boundaries(ax, analysis)
        ax.set_ylim(bottom=-0.05 * max(link.lost_s, float(np.max(a.age, initial=0.0))))
        ax.set_ylabel(f"{vid}: age (s)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Age of {analysis.ctx.leader}'s information at each follower (acoustic link)")
    return [_save(fig, out, "link_age.png")]


def pool(analysis: "Analysis", out: Path) -> list[str]:
    """Pool runs: depth and heading error against time, with when each was acquired."""
    if analysis.pool is None:
        return []
    vid = next(iter(analysis.followers))
    p = analysis.pool
    fig = Figure(figsize=(9, 5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for ax, key, label in zip(axes, ("depth", "heading_deg"), ("depth error (m)", "heading error (deg)")):
        ax.plot(p["t"], p[key], color="C0", lw=1.2)
        ax.axhline(0.0, color="0.5", lw=0.6)
        if p["acquired_s"][key] is not None:
            ax.axvline(p["acquired_s"][key], color="C2", lw=1.0, ls="--", label="acquired")
            ax.legend(loc="best", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{vid} tracking {analysis.ctx.leader}")
    return [_save(fig, out, f"pool_{vid}.png")]


def survey(analysis: "Analysis", out: Path) -> list[str]:
    """A survey's plan view: the surveyed area's cells seen by some vehicle's sonar strip (light) and those none saw
    (red), the lines, and every vehicle's track (east right, north up)."""
    data = analysis.survey
    if data is None:
        return []
    cov, frame = data.coverage, data.frame
    along, across = np.meshgrid(cov.along, cov.across, indexing="ij")
    right = np.array([-frame.direction[1], frame.direction[0]])  # across positive to the right of the first line
    north = frame.start[0] + along * frame.direction[0] + across * right[0]
    east = frame.start[1] + along * frame.direction[1] + across * right[1]
    fig = Figure(figsize=(8, 7), layout="constrained")
    ax = fig.add_subplot()
    ax.pcolormesh(east, north, np.where(cov.covered, 1.0, 0.0), cmap="RdYlGn", vmin=-1.0, vmax=1.6,
                  shading="nearest", alpha=0.45, rasterized=True)
    for line in data.lines:
        ax.plot([line.start[1], line.end[1]], [line.start[0], line.end[0]], color="0.35", lw=0.8, ls="--")
    states, leader = analysis.log.states, analysis.ctx.leader
    colour = {leader: LEADER_COLOUR, **_colours([v for v in sorted(states) if v != leader])}
    for vid in [leader, *[v for v in sorted(states) if v != leader]]:
        eta = states[vid].eta
        ax.plot(eta[:, 1], eta[:, 0], color=colour[vid], lw=1.0, label=vid + (" (leader)" if vid == leader else ""))
    summary = cov.summary()
    gaps = "no gap" if summary["full"] else (f"gaps {cov.gap_area_m2:.0f} m^2 (red), widest "
                                             f"{summary['widest_gap_m']:.1f} m")
    ax.set_title(f"Survey: {data.swath:g} m swath covers {cov.fraction:.1%} of the lines' area; {gaps}")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return [_save(fig, out, "survey.png")]


def draw_all(analysis: "Analysis", out: Path) -> list[str]:
    """Every figure into ``out``; returns the file names (relative to ``out``)."""
    names: list[str] = []
    for draw in (trajectories, velocities, errors, navigation, link_age, pool, survey):
        names += draw(analysis, out)
    return names
