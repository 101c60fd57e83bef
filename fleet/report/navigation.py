"""A navigating follower's estimate against its true state, and a monitored follower's health, per part.

Read from the log's ``nav`` and ``health`` topics (docs/messages.md); the ``state`` topic is the truth. A message
with a field missing or not what this runtime writes (a hand-edited log, another program's) is skipped and
counted, with one warning per topic: the report is still written. docs/report.md defines every number.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from fleet.report.log import Track, eta_at, sorted_unique
from vehicles.metrics import finite_number, finite_or_none, window
from vehicles.monitor import CAUSES, MODES
from vehicles.navigation.navigator import horizontal_sigma as covariance_sigma

UNHEALTHY = ("degraded", "safe")  # the modes the figures shade


@dataclass
class NavData:
    """A follower's logged estimates at their times, against its true state at the same times."""

    t: np.ndarray
    error: np.ndarray  # (n, 3): estimated position less true position, NED, m (NaN where the truth is unknown)
    sigma_h: np.ndarray  # (n,): the claimed horizontal 1-sigma, m (``horizontal_sigma``)


@dataclass
class HealthData:
    """A follower's logged health: the time of each message, its mode and its causes."""

    t: np.ndarray
    mode: np.ndarray  # (n,) of str, each one of MODES
    causes: list[tuple[str, ...]]


def horizontal_sigma(position_cov: np.ndarray) -> np.ndarray:
    """The horizontal 1-sigma an estimate claims: the square root of the larger eigenvalue of its north-east
    covariance (``position_cov`` rows: nn, ne, nd, ee, ed, dd), the figure its follower's monitor judges."""
    return covariance_sigma(position_cov[:, 0], position_cov[:, 1], position_cov[:, 3])


# --- reading ----------------------------------------------------------------------------------------------------------
def _vector(n: int) -> Callable[[Any], np.ndarray | None]:
    def parse(value: Any) -> np.ndarray | None:
        if not isinstance(value, list) or len(value) != n:
            return None
        numbers = [finite_number(v) for v in value]
        return None if any(x is None for x in numbers) else np.array(numbers)
    return parse


def _causes(value: Any) -> tuple[str, ...] | None:
    if not isinstance(value, list) or not all(isinstance(c, str) and c in CAUSES for c in value):
        return None
    return tuple(value)


NAV_FIELDS: dict[str, Callable[[Any], Any]] = {"t": finite_number, "eta": _vector(6), "position_cov": _vector(6)}
HEALTH_FIELDS: dict[str, Callable[[Any], Any]] = {
    "t": finite_number, "mode": lambda v: v if isinstance(v, str) and v in MODES else None, "causes": _causes}


def valid_rows(msgs: Sequence[Any], fields: Mapping[str, Callable[[Any], Any]], topic: str, warnings: list[str],
               effect: str = "the navigation and health figures are of the rest") -> list[dict[str, Any]]:
    """The messages whose every field parses; the others are left out, with one warning naming the topic and, per
    field, in how many messages it is missing or not what this runtime writes, and ``effect``."""
    rows, bad, skipped = [], {}, 0
    for msg in msgs:
        if not isinstance(msg, Mapping):
            bad["not a JSON object"] = bad.get("not a JSON object", 0) + 1
            skipped += 1
            continue
        row = {name: parse(msg.get(name)) for name, parse in fields.items()}
        wrong = [name for name, value in row.items() if value is None]
        for name in wrong:
            bad[name] = bad.get(name, 0) + 1
        if wrong:
            skipped += 1
        else:
            rows.append(row)
    if skipped:
        warnings.append(f"{topic}: {skipped} of {len(msgs)} message(s) skipped, a field missing or not what this "
                        f"runtime writes (" + ", ".join(f"{name} in {n}" for name, n in bad.items())
                        + f"); {effect}")
    return rows


def nav_data(msgs: Sequence[Any], truth: Track, topic: str, warnings: list[str]) -> NavData:
    """A follower's estimates (sorted by time, the last of equal times) and their errors against ``truth``."""
    rows = valid_rows(msgs, NAV_FIELDS, topic, warnings)
    t = np.array([r["t"] for r in rows], dtype=float)
    position = np.array([r["eta"][0:3] for r in rows], dtype=float).reshape(-1, 3)
    cov = np.array([r["position_cov"] for r in rows], dtype=float).reshape(-1, 6)
    index = sorted_unique(t)
    t, position, cov = t[index], position[index], cov[index]
    return NavData(t, position - eta_at(truth, t)[:, 0:3], horizontal_sigma(cov))


def health_data(msgs: Sequence[Any], topic: str, warnings: list[str]) -> HealthData:
    """A follower's health messages, sorted by time (the last of equal times)."""
    rows = valid_rows(msgs, HEALTH_FIELDS, topic, warnings)
    t = np.array([r["t"] for r in rows], dtype=float)
    index = sorted_unique(t)
    return HealthData(t[index], np.array([rows[i]["mode"] for i in index], dtype=object),
                      [rows[i]["causes"] for i in index])


# --- per part ---------------------------------------------------------------------------------------------------------
def _rms(values: np.ndarray) -> float | None:
    return finite_or_none(np.sqrt(np.mean(values ** 2))) if len(values) else None


def slot_horizontal_rms(t: np.ndarray, errors: np.ndarray, start: float, end: float, closed: bool) -> float | None:
    """RMS of the true position's horizontal distance from its slot (Err_x, Err_y) over a part, finite samples."""
    e = errors[window(t, start, end, closed)]
    e = e[np.all(np.isfinite(e[:, 0:2]), axis=1)]
    return _rms(np.hypot(e[:, 0], e[:, 1]))


def nav_part(d: NavData, start: float, end: float, closed: bool) -> dict[str, Any]:
    """Navigation error over one part: samples (with a known truth and a claimed sigma), horizontal RMS, max and
    when, depth RMS, the mean claimed horizontal 1-sigma and the share of samples within twice it."""
    m = window(d.t, start, end, closed)
    t, e, sigma = d.t[m], d.error[m], d.sigma_h[m]
    ok = np.all(np.isfinite(e), axis=1) & np.isfinite(sigma)
    t, e, sigma = t[ok], e[ok], sigma[ok]
    horizontal = np.hypot(e[:, 0], e[:, 1])
    worst = int(np.argmax(horizontal)) if len(t) else -1
    return {"samples": int(ok.sum()), "horizontal_rms_m": _rms(horizontal),
            "horizontal_max_m": finite_or_none(horizontal[worst]) if len(t) else None,
            "t_horizontal_max_s": finite_or_none(t[worst]) if len(t) else None, "depth_rms_m": _rms(e[:, 2]),
            "sigma_h_mean_m": finite_or_none(np.mean(sigma)) if len(t) else None,
            "within_2sigma_fraction": finite_or_none(np.mean(horizontal <= 2 * sigma)) if len(t) else None}


def health_part(h: HealthData, start: float, end: float, closed: bool, ts: float) -> dict[str, Any]:
    """Seconds in each mode and with each cause over one part: each health message stands for one period ``ts``."""
    m = np.flatnonzero(window(h.t, start, end, closed))
    modes = h.mode[m]
    return {"samples": len(m), "seconds": {mode: float(np.sum(modes == mode) * ts) for mode in MODES},
            "causes_s": {c: float(sum(c in h.causes[i] for i in m) * ts) for c in CAUSES}}


def unhealthy_spans(h: HealthData, ts: float) -> list[tuple[float, float, str]]:
    """(start, end, mode) of each run of consecutive messages in a mode of UNHEALTHY, each lasting ``ts``."""
    spans: list[tuple[float, float, str]] = []
    for t, mode in zip(h.t, h.mode):
        if mode not in UNHEALTHY:
            continue
        if spans and spans[-1][2] == mode and abs(spans[-1][1] - t) < 1e-9 * max(1.0, abs(t)):
            spans[-1] = (spans[-1][0], t + ts, mode)
        else:
            spans.append((float(t), float(t) + ts, mode))
    return spans
