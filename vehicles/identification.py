"""Identification of a BlueROV2's surge, sway, heave and yaw dynamics from its commands and measured velocities.

The equations fitted are the model's own (vehicles/models/bluerov2.py) on the four commanded axes, still water,
the body origin at the centre of gravity (M diagonal)::

    M_j dy_j/dt = f_j - c_j(y) - (d_j + e_j |y_j|) y_j - g_j(roll, pitch)        y = (u, v, w, r)

    c_u = M_w q w - M_v r v     c_v = M_u r u - M_w p w     c_w = M_v p v - M_u q u
    c_r = (M_v - M_u) u v + (I_q - I_p) p q
    g_u = -b sin(pitch)   g_v = b cos(pitch) sin(roll)   g_w = b cos(pitch) cos(roll)   (b: buoyancy less weight)

with f the demand through the thrusters' first-order lag and a dead zone z_j per axis (a demand within z_j gives
no force; beyond, the force is the demand less z_j). Unknowns: per axis the inertia M_j (rigid body plus added
mass), the linear and quadratic damping d_j, e_j and the dead zone z_j, and the net buoyancy b: 17 numbers.

A log holds a state a control period (often 1 s, longer than the dynamics' time constants), so the derivative
of y is not measured. The fit therefore starts from linear least squares on the equations averaged over each
period (the velocity change over the period against the period's mean forces: linear in every unknown but the
dead zone), and refines by nonlinear least squares (scipy) on the prediction of each period's end velocity, the
model's equations integrated over the period (RK4) with the command held: first from each period's measured start
(the model's one-step prediction, as a controller uses it), then period after period over segments of SEGMENT
periods, each from a start velocity fitted beside the parameters (and measured, like every state). A measured
start carries the navigation's noise, and a prediction from it is closer to the next measurement the faster it
decays: a fit from measured starts takes the noise for damping. On an excitation of steps from 10 % up and a
DVL's 0.02 m/s, ten seeds gave the surge's linear damping 3 to 25 % high over segments of 20 periods from
measured starts, -4 to +18 % over segments of 100, and -7 to +17 % (centred) over segments of 100 from fitted
starts.

A log of commands and motion cannot tell a thrust scale s from the rest: a vehicle whose force is s times the
demand moves as one with every inertia, damping and buoyancy divided by s. Every number is therefore per unit of
the demand (newtons of demand, not of thrust), which is what a controller sending demands needs; the thrust scale
relative to a model is the ratio of its inertia to the fitted (:attr:`Fit.inertia_ratio`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numba as nb
import numpy as np

from vehicles.models.base import MAX_BUOYANCY_FRACTION
from vehicles.models.bluerov2 import BlueROV2Params
from vehicles.schema import Config, Finite, NonNegative, decode

AXES = ("surge", "sway", "heave", "yaw")
NU_INDEX = (0, 1, 2, 5)  # of each axis in nu = [u, v, w, p, q, r]
UNITS = ("m/s", "m/s", "m/s", "rad/s")
N_PARAMS = 17  # inertia 4, linear damping 4, quadratic damping 4, buoyancy 1, dead zone 4
STEP_S = 0.1  # s: RK4 step of the prediction over a period
SEGMENT = 100  # periods: the fit's final stage predicts segments of this many, each from a fitted start
MIN_INTERVALS = 20
# m/s (rad/s for yaw): an axis whose measured velocity spreads less than this over the log was not moved by the
# excitation (a command inside the thrusters' dead band, say) and cannot be fitted
MIN_EXCITATION = 0.01
# The segments' fit ends when an iteration lowers the cost by less than this fraction. A parameter the vehicle does
# not have (a dead zone, the BlueROV2's linear sway damping) nears its bound of zero geometrically, an iteration
# at a time, while the others no longer move: on a 2620 s log, 40 evaluations and 300 left them within 0.1 %.
SEGMENT_FTOL = 1e-7


class IdentificationError(ValueError):
    """Data that cannot be fitted (too short, not finite, not excited); the message says what is missing."""


@dataclass(frozen=True)
class Series:
    """What the fit reads of one vehicle: states at times t (eta and nu, (n, 6) each) and the command u (n, 4) held
    from each time to the next. Rows whose next time is not ts later (a gap, a stale state left out) are not
    fitted."""

    t: np.ndarray
    eta: np.ndarray
    nu: np.ndarray
    u: np.ndarray


@dataclass(frozen=True)
class AxisFit:
    """One axis: its parameters with their standard errors, and how well the model predicts it."""

    name: str
    inertia: float  # kg (yaw: kg m^2), per unit of demand
    linear_damping: float  # N s/m (yaw: N m s/rad)
    quadratic_damping: float  # N s^2/m^2 (yaw: N m s^2/rad^2)
    dead_zone: float  # N (yaw: N m) of demand
    stderr: tuple[float, float, float, float]  # of the four above
    rms: float  # one-period prediction residual of the velocity, m/s or rad/s
    r2: float  # 1 - residual / variance of the velocity, free-run simulation from the commands alone
    r2_one_step: float  # the same of the one-period predictions


@dataclass(frozen=True)
class Fit:
    axes: tuple[AxisFit, ...]
    buoyancy_n: float  # buoyancy less weight, N of demand (positive: it floats up)
    buoyancy_stderr: float
    intervals: int  # periods fitted
    t: np.ndarray  # the start of each period fitted
    measured: np.ndarray  # (intervals, 4) velocity at each period's end
    one_step: np.ndarray  # its one-period prediction
    free_run: np.ndarray  # the free-run simulation from the first state, commands alone (others measured)
    inertia_ratio: tuple[float, ...]  # the nominal model's inertia over the fitted, per axis: the thrust scale
    # relative to the model if the vehicle's inertia is the model's

    def axis(self, name: str) -> AxisFit:
        return self.axes[AXES.index(name)]

    def unpredictable(self) -> str | None:
        """Why a controller could not predict with this model, or None: its own one-period predictions of the log
        are not finite somewhere (the fit made an axis stiffer than an integration over a period survives, which
        a log whose axis the model's equations do not describe can do: a stabilised autopilot mode steering it).
        Names the stiffest axis: its decay rate (linear damping plus twice the quadratic damping times the log's
        largest speed, over the inertia) and its free-run R-squared."""
        bad = int(np.sum(~np.isfinite(self.one_step).all(axis=1)))
        if bad == 0:
            return None
        speed = np.nanmax(np.abs(self.measured), axis=0)
        rates = [(a.linear_damping + 2.0 * a.quadratic_damping * speed[j]) / a.inertia
                 for j, a in enumerate(self.axes)]
        j = int(np.argmax(rates))
        a = self.axes[j]
        return (f"the fitted model's own one-period predictions are not finite on {bad} of {len(self.one_step)} "
                f"periods: a controller predicting with it would blow up. Its stiffest axis is {a.name}: inertia "
                f"{a.inertia:.3g}, quadratic damping {a.quadratic_damping:.3g} +- {a.stderr[2]:.2g}, a decay rate of "
                f"{rates[j]:.3g} 1/s at the log's {speed[j]:.2g} {UNITS[j]}, free-run R2 {a.r2:.2f}; the log's "
                f"{a.name} does not follow the model's equations (is the autopilot steering it, in a stabilised "
                f"mode?): identify from a run in which the commands alone drive it")


# ---------------------------------------------------------------------------------------------------------------
# The model on the four axes: its equations, and their integration over the periods of a log


@dataclass(frozen=True)
class _Data:
    t: np.ndarray  # (k,) start of each period
    dt: np.ndarray  # (k,)
    y0: np.ndarray  # (k, 4) velocity at the start
    y1: np.ndarray  # (k, 4) at the end
    pq0: np.ndarray  # (k, 2) roll and pitch rates at the start
    pq1: np.ndarray
    att0: np.ndarray  # (k, 2) roll and pitch at the start
    att1: np.ndarray
    u: np.ndarray  # (k, 4) demand over the period
    u_prev: np.ndarray  # (k, 4) demand over the period before (its thrust at the start: the lag's state)
    contiguous: np.ndarray  # (k,) whether the period before was fitted too (else the thrust starts at the demand)


def _unpack(theta: np.ndarray) -> tuple[np.ndarray, ...]:
    return theta[0:4], theta[4:8], theta[8:12], theta[12], theta[13:17]


def _rates(y: np.ndarray, force: np.ndarray, pq: np.ndarray, att: np.ndarray, theta: np.ndarray,
           ip_iq: tuple[float, float]) -> np.ndarray:
    """dy/dt (k, 4) of the four axes' equations (module docstring), vectorised over rows (the linear start's)."""
    m, d, e, b, _ = _unpack(theta)
    u, v, w, r = y[:, 0], y[:, 1], y[:, 2], y[:, 3]
    p, q = pq[:, 0], pq[:, 1]
    roll, pitch = att[:, 0], att[:, 1]
    c = np.stack([m[2] * q * w - m[1] * r * v,
                  m[0] * r * u - m[2] * p * w,
                  m[1] * p * v - m[0] * q * u,
                  (m[1] - m[0]) * u * v + (ip_iq[1] - ip_iq[0]) * p * q], axis=1)
    cp = np.cos(pitch)
    g = np.stack([-b * np.sin(pitch), b * cp * np.sin(roll), b * cp * np.cos(roll), np.zeros_like(u)], axis=1)
    return (force - c - (d + e * np.abs(y)) * y - g) / m


@nb.njit(cache=True)
def _axis_rates(y: np.ndarray, force: np.ndarray, p: float, q: float, roll: float, pitch: float,
                theta: np.ndarray, ip: float, iq: float, out: np.ndarray) -> None:
    """dy/dt of the four axes' equations (module docstring) at one instant, into out."""
    u, v, w, r = y[0], y[1], y[2], y[3]
    m0, m1, m2 = theta[0], theta[1], theta[2]
    b = theta[12]
    cp = math.cos(pitch)
    c = (m2 * q * w - m1 * r * v, m0 * r * u - m2 * p * w, m1 * p * v - m0 * q * u,
         (m1 - m0) * u * v + (iq - ip) * p * q)
    g = (-b * math.sin(pitch), b * cp * math.sin(roll), b * cp * math.cos(roll), 0.0)
    for j in range(4):
        out[j] = (force[j] - c[j] - (theta[4 + j] + theta[8 + j] * abs(y[j])) * y[j] - g[j]) / theta[j]


@nb.njit(cache=True)
def _simulate(theta: np.ndarray, dt: np.ndarray, y0: np.ndarray, pq0: np.ndarray, pq1: np.ndarray,
              att0: np.ndarray, att1: np.ndarray, u: np.ndarray, u_prev: np.ndarray, restart: np.ndarray,
              contiguous: np.ndarray, lag: float, ip: float, iq: float, step: float) -> np.ndarray:
    """Each period's end velocity (k, 4): from the measured start where ``restart`` says so, else from the end of
    the period before as simulated; the demand (less the dead zone) through the thrusters' first-order lag; roll,
    pitch and their rates the measured, linear over the period; RK4 in steps of at most ``step``."""
    k_n = dt.shape[0]
    out = np.empty((k_n, 4))
    y = np.zeros(4)
    f0 = np.zeros(4)
    target = np.zeros(4)
    force = np.zeros(4)
    tmp = np.zeros(4)
    k1, k2, k3, k4 = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4)
    for k in range(k_n):
        for j in range(4):
            zone = theta[13 + j]
            d = u[k, j]
            target[j] = math.copysign(max(abs(d) - zone, 0.0), d)
            if restart[k]:
                y[j] = y0[k, j]
                if contiguous[k]:  # the period before's demand, its lag settled (short against a period)
                    dp = u_prev[k, j]
                    f0[j] = math.copysign(max(abs(dp) - zone, 0.0), dp)
                else:
                    f0[j] = target[j]
        n = max(1, int(math.ceil(dt[k] / step - 1e-9)))
        h = dt[k] / n
        s = 0.0
        for _ in range(n):
            for stage in range(4):
                at = s if stage == 0 else (s + 0.5 * h if stage < 3 else s + h)
                frac = at / dt[k]
                decay = math.exp(-at / lag)
                for j in range(4):
                    force[j] = target[j] + (f0[j] - target[j]) * decay
                pp = pq0[k, 0] + (pq1[k, 0] - pq0[k, 0]) * frac
                qq = pq0[k, 1] + (pq1[k, 1] - pq0[k, 1]) * frac
                roll = att0[k, 0] + (att1[k, 0] - att0[k, 0]) * frac
                pitch = att0[k, 1] + (att1[k, 1] - att0[k, 1]) * frac
                if stage == 0:
                    _axis_rates(y, force, pp, qq, roll, pitch, theta, ip, iq, k1)
                    for j in range(4):
                        tmp[j] = y[j] + 0.5 * h * k1[j]
                elif stage == 1:
                    _axis_rates(tmp, force, pp, qq, roll, pitch, theta, ip, iq, k2)
                    for j in range(4):
                        tmp[j] = y[j] + 0.5 * h * k2[j]
                elif stage == 2:
                    _axis_rates(tmp, force, pp, qq, roll, pitch, theta, ip, iq, k3)
                    for j in range(4):
                        tmp[j] = y[j] + h * k3[j]
                else:
                    _axis_rates(tmp, force, pp, qq, roll, pitch, theta, ip, iq, k4)
            for j in range(4):
                y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            s += h
        decay = math.exp(-dt[k] / lag)
        for j in range(4):
            f0[j] = target[j] + (f0[j] - target[j]) * decay
            out[k, j] = y[j]
    return out


def _predict(data: _Data, theta: np.ndarray, lag: float, ip_iq: tuple[float, float],
             restart: np.ndarray, y0: np.ndarray | None = None) -> np.ndarray:
    """:func:`_simulate` of the data's periods, restarting from ``y0`` (default: the measured starts)."""
    return _simulate(np.ascontiguousarray(theta, dtype=float), data.dt, data.y0 if y0 is None else y0, data.pq0,
                     data.pq1, data.att0, data.att1, data.u, data.u_prev, restart, data.contiguous, lag, ip_iq[0],
                     ip_iq[1], STEP_S)


# ---------------------------------------------------------------------------------------------------------------
# The fit


def _periods(series: Series, ts: float) -> _Data:
    t = np.asarray(series.t, dtype=float)
    eta, nu, u = (np.asarray(a, dtype=float) for a in (series.eta, series.nu, series.u))
    if not (len(t) == len(eta) == len(nu) == len(u)) or eta.shape[1:] != (6,) or nu.shape[1:] != (6,) \
            or u.shape[1:] != (4,):
        raise IdentificationError("series: expected t (n), eta and nu (n, 6), u (n, 4)")
    state = np.all(np.isfinite(eta), axis=1) & np.all(np.isfinite(nu), axis=1)
    command = np.all(np.isfinite(u), axis=1)
    step = np.diff(t)
    keep = np.flatnonzero((np.abs(step - ts) <= 1e-6 * max(ts, 1.0)) & state[:-1] & state[1:] & command[:-1])
    if len(keep) < MIN_INTERVALS:
        raise IdentificationError(f"{len(keep)} periods of {ts:g} s with finite states and commands; the fit needs "
                                  f"at least {MIN_INTERVALS}")
    contiguous = np.zeros(len(keep), dtype=bool)
    contiguous[1:] = keep[1:] == keep[:-1] + 1
    y = nu[:, NU_INDEX]
    prev = np.where(contiguous[:, None], u[np.maximum(keep - 1, 0)], u[keep])
    return _Data(t[keep], step[keep], y[keep], y[keep + 1], nu[keep][:, 3:5], nu[keep + 1][:, 3:5],
                 eta[keep][:, 3:5], eta[keep + 1][:, 3:5], u[keep], prev, contiguous)


def _linear_start(data: _Data, nominal: np.ndarray, ip_iq: tuple[float, float]) -> np.ndarray:
    """Least squares on the equations averaged over each period (trapezoid), the Coriolis terms with the nominal
    inertia and no dead zone: linear in inertia, damping and buoyancy."""
    ya = 0.5 * (data.y0 + data.y1)
    dy = (data.y1 - data.y0) / data.dt[:, None]
    pqa, atta = 0.5 * (data.pq0 + data.pq1), 0.5 * (data.att0 + data.att1)
    theta0 = np.concatenate([nominal[0:4], np.zeros(9), np.zeros(4)])
    coriolis_and_force = _rates(ya, np.zeros_like(ya), pqa, atta, theta0, ip_iq) * nominal[0:4]  # -c, as M dy
    force = data.u  # the lag is short against a period: its mean thrust is the demand
    roll, pitch = atta[:, 0], atta[:, 1]
    g_column = np.stack([-np.sin(pitch), np.cos(pitch) * np.sin(roll), np.cos(pitch) * np.cos(roll),
                         np.zeros_like(roll)], axis=1)
    k = len(data.dt)
    rows, rhs = [], []
    for j in range(4):
        a = np.zeros((k, 13))
        a[:, j] = dy[:, j]
        a[:, 4 + j] = ya[:, j]
        a[:, 8 + j] = np.abs(ya[:, j]) * ya[:, j]
        a[:, 12] = g_column[:, j]
        scale = 1.0 / (np.std(data.y1[:, j]) + 1e-6)
        rows.append(a * scale)
        rhs.append((force[:, j] + coriolis_and_force[:, j]) * scale)
    solution = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    theta = np.concatenate([solution, np.zeros(4)])
    theta[0:4] = np.where(theta[0:4] > 0, theta[0:4], nominal[0:4])  # an axis the log does not excite
    theta[4:12] = np.maximum(theta[4:12], 0.0)
    return theta


def fit(series: Series, ts: float, nominal: BlueROV2Params | None = None, fit_dead_zone: bool = True) -> Fit:
    """The 17 parameters of the module docstring from one vehicle's ``series`` logged every ``ts`` seconds.
    ``nominal``: the model the fit starts from and compares with (default: BlueROV2Params()), whose thruster lag
    and roll and pitch inertia it takes as known."""
    from scipy.optimize import least_squares  # scipy only here: a scenario reads identified files without it

    nominal = nominal or BlueROV2Params()
    data = _periods(series, ts)
    lag = nominal.t_thruster
    ip_iq = (nominal.ixx + nominal.k_pdot, nominal.iyy + nominal.m_qdot)
    model_inertia = np.array([nominal.mass + nominal.x_udot, nominal.mass + nominal.y_vdot,
                              nominal.mass + nominal.z_wdot, nominal.izz + nominal.n_rdot])
    spread = np.std(data.y1, axis=0)
    still = [f"{name} ({spread[j]:.2g} {UNITS[j]})" for j, name in enumerate(AXES) if spread[j] < MIN_EXCITATION]
    if still:
        raise IdentificationError(f"the log does not move the vehicle on {', '.join(still)}: its velocity there "
                                  f"spreads less than {MIN_EXCITATION:g}; excite that axis harder (a larger force "
                                  f"or moment limit in the excitation program)")
    theta = _linear_start(data, model_inertia, ip_iq)
    scale = spread + 1e-6
    limit = MAX_BUOYANCY_FRACTION * nominal.weight * 4.0
    largest = np.max(np.abs(data.u), axis=0)
    lower = np.concatenate([1e-3 * model_inertia, np.zeros(8), [-limit], np.zeros(4)])
    upper = np.concatenate([1e3 * model_inertia, np.full(8, np.inf), [limit],
                            0.5 * largest + 1e-9 if fit_dead_zone else np.full(4, 1e-12)])
    theta = np.clip(theta, lower, upper - 1e-12)

    every = np.ones(len(data.dt), dtype=bool)
    # one period each from its measured start (quick, near), then segments (module docstring)
    try:
        theta = least_squares(lambda th: ((_predict(data, th, lag, ip_iq, every) - data.y1) / scale).ravel(),
                              theta, bounds=(lower, upper), x_scale="jac", method="trf").x
    except ValueError as exc:  # scipy's "residuals are not finite": the model diverges from where the fit starts
        raise IdentificationError(f"the model's prediction from the fit's linear start is not finite ({exc})") \
            from None
    segments = ~data.contiguous | (np.arange(len(data.dt)) % SEGMENT == 0)
    starts = np.flatnonzero(segments)

    def segment_residuals(z: np.ndarray) -> np.ndarray:
        """Each period's end velocity over the segments from their start velocities z[N_PARAMS:] (unknowns beside
        the parameters, each measured once: its residual is the first row)."""
        start = z[N_PARAMS:].reshape(-1, 4)
        y0 = data.y0.copy()
        y0[starts] = start
        ends = (_predict(data, z[:N_PARAMS], lag, ip_iq, segments, y0) - data.y1) / scale
        return np.concatenate([((start - data.y0[starts]) / scale).ravel(), ends.ravel()])

    z_lower = np.concatenate([lower, np.full(4 * len(starts), -np.inf)])
    z_upper = np.concatenate([upper, np.full(4 * len(starts), np.inf)])
    segment_of_row = np.concatenate([np.repeat(np.arange(len(starts)), 4),
                                     np.repeat(np.cumsum(segments) - 1, 4)])
    try:
        result = least_squares(segment_residuals, np.concatenate([theta, data.y0[starts].ravel()]),
                               jac=lambda z: _segment_jacobian(segment_residuals, z, z_lower, z_upper,
                                                               segment_of_row),
                               bounds=(z_lower, z_upper), x_scale="jac", method="trf", ftol=SEGMENT_FTOL)
    except ValueError as exc:
        raise IdentificationError(f"the model's prediction over the log's segments is not finite ({exc})") \
            from None
    theta = result.x[:N_PARAMS]
    one_step = _predict(data, theta, lag, ip_iq, every)
    free = _predict(data, theta, lag, ip_iq, ~data.contiguous)
    dof = max(result.fun.size - result.x.size, 1)
    cov = np.linalg.pinv(result.jac.T @ result.jac) * float(result.fun @ result.fun) / dof
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    axes = []
    for j, name in enumerate(AXES):
        resid = one_step[:, j] - data.y1[:, j]
        var = float(np.var(data.y1[:, j]))
        axes.append(AxisFit(name, float(theta[j]), float(theta[4 + j]), float(theta[8 + j]), float(theta[13 + j]),
                            (float(se[j]), float(se[4 + j]), float(se[8 + j]), float(se[13 + j])),
                            float(np.sqrt(np.mean(resid ** 2))),
                            _r2(free[:, j], data.y1[:, j], var), _r2(one_step[:, j], data.y1[:, j], var)))
    return Fit(tuple(axes), float(theta[12]), float(se[12]), len(data.dt), data.t, data.y1, one_step, free,
               tuple(float(x) for x in model_inertia / theta[0:4]))


def _segment_jacobian(residuals: Callable[[np.ndarray], np.ndarray], z: np.ndarray, lower: np.ndarray,
                      upper: np.ndarray, segment_of_row: np.ndarray) -> np.ndarray:
    """The Jacobian of the segments' residuals by forward differences (scipy's steps: sqrt(eps) max(1, |z|),
    backward where forward would leave the bounds), from the residuals at z and N_PARAMS + 4 stepped evaluations
    instead of one a column: a segment's start moves only that segment's rows (``segment_of_row``), so one
    component of every segment's start is stepped at once. (scipy's ``jac_sparsity`` groups the columns alike but
    then solves each step by LSMR instead of exactly, which changes the fit.)"""
    f0 = residuals(z)
    step = np.sqrt(np.finfo(float).eps) * np.where(z >= 0, 1.0, -1.0) * np.maximum(1.0, np.abs(z))
    step = np.where((z + step > upper) | (z + step < lower), -step, step)
    step = (z + step) - z  # the step the arithmetic makes
    jac = np.zeros((f0.size, z.size))
    for j in range(N_PARAMS):
        moved = z.copy()
        moved[j] += step[j]
        jac[:, j] = (residuals(moved) - f0) / step[j]
    rows = np.arange(f0.size)
    start_column_of_row = N_PARAMS + 4 * segment_of_row  # the row's segment's first start component
    for c in range(4):
        moved = z.copy()
        moved[N_PARAMS + c::4] += step[N_PARAMS + c::4]
        column = start_column_of_row + c
        jac[rows, column] = (residuals(moved) - f0) / step[column]
    return jac


def _r2(predicted: np.ndarray, measured: np.ndarray, variance: float) -> float:
    return float(1.0 - np.mean((predicted - measured) ** 2) / variance) if variance > 0 else float("nan")


# ---------------------------------------------------------------------------------------------------------------
# The identified file a scenario's vehicle names (model_params = "PARAMS.toml", docs/identification.md)

class AxisTable(Config):
    """One axis of an identified file."""

    inertia: Finite  # kg or kg m^2, rigid body plus added mass, per unit of demand
    linear_damping: NonNegative
    quadratic_damping: NonNegative
    dead_zone: NonNegative = 0.0  # for the record: what the bridge's pulses through the ESC band left

    def check(self) -> None:
        if not self.inertia > 0:
            raise ValueError(f"inertia: expected > 0 (rigid body plus added mass), got {self.inertia:g}")


class IdentifiedTable(Config):
    """An identified file: the model it is for, its four axes and its buoyancy; ``fit`` holds the fit's figures
    (read by people, not by the fleet)."""

    model: Literal["bluerov2"]
    surge: AxisTable
    sway: AxisTable
    heave: AxisTable
    yaw: AxisTable
    buoyancy_n: Finite = 0.0  # buoyancy less weight, N of demand
    fit: dict[str, object] = {}


def identified_table(data: object, source: str) -> IdentifiedTable:
    """An identified file's tables checked: ValueError naming the source and the field."""
    try:
        return decode(data, IdentifiedTable, prefix="")
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def model_overrides(table: IdentifiedTable, source: str, nominal: BlueROV2Params | None = None) -> dict[str, float]:
    """The BlueROV2 model's parameter overrides that make its four axes the identified ones: added mass as the
    inertia less the nominal rigid body (the weight, the roll and pitch axes and the thrusters stay nominal).
    A buoyancy beyond MAX_BUOYANCY_FRACTION of the weight is refused, naming the field."""
    nominal = nominal or BlueROV2Params()
    limit = MAX_BUOYANCY_FRACTION * nominal.weight
    if not abs(table.buoyancy_n) <= limit:
        raise ValueError(f"{source}: buoyancy_n: expected at most {limit:.3g} N either way "
                         f"({MAX_BUOYANCY_FRACTION:.0%} of the weight, {nominal.weight:.4g} N), "
                         f"got {table.buoyancy_n:g}")
    s, v, h, y = table.surge, table.sway, table.heave, table.yaw
    return {"x_udot": s.inertia - nominal.mass, "y_vdot": v.inertia - nominal.mass,
            "z_wdot": h.inertia - nominal.mass, "n_rdot": y.inertia - nominal.izz,
            "x_u": s.linear_damping, "y_v": v.linear_damping, "z_w": h.linear_damping, "n_r": y.linear_damping,
            "x_uu": s.quadratic_damping, "y_vv": v.quadratic_damping, "z_ww": h.quadratic_damping,
            "n_rr": y.quadratic_damping, "buoyancy_excess": table.buoyancy_n}


def true_axes(params: BlueROV2Params, mass: float = 1.0, added_mass: float = 1.0, drag: float = 1.0,
              thrust: float = 1.0, buoyancy_n: float = 0.0) -> dict[str, float]:
    """What the fit should find for a plant of ``params`` with the plant factors of vehicles/plant.py: every
    number per unit of demand (divided by the thrust factor). Keys: ``<axis>.inertia``, ``<axis>.linear_damping``,
    ``<axis>.quadratic_damping``, ``buoyancy_n``."""
    p = params
    rigid = (p.mass, p.mass, p.mass, p.izz)
    added = (p.x_udot, p.y_vdot, p.z_wdot, p.n_rdot)
    linear = (p.x_u, p.y_v, p.z_w, p.n_r)
    quadratic = (p.x_uu, p.y_vv, p.z_ww, p.n_rr)
    out = {}
    for j, name in enumerate(AXES):
        out[f"{name}.inertia"] = (mass * rigid[j] + added_mass * added[j]) / thrust
        out[f"{name}.linear_damping"] = drag * linear[j] / thrust
        out[f"{name}.quadratic_damping"] = drag * quadratic[j] / thrust
    out["buoyancy_n"] = (p.buoyancy_excess + buoyancy_n) / thrust
    return out
