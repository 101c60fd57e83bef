"""The navigation filter's numerics: an extended Kalman filter on seven states, compiled with numba.

State ``xs`` = [north, east, down, b, s, v_n, v_e]: the position (m, NED), the AHRS heading bias b (rad: the AHRS
reads heading + b), the DVL scale error s (the DVL reads (1 + s) times the velocity) and the frame drift (m/s: how
fast the leader's believed position slides over the ground, which the relative fixes carry the estimate along
with); ``P`` its 7 x 7 covariance.
Attitude and velocity are not states: the AHRS and the DVL measure them at every tick, and the filter corrects
them by b and s. docs/navigation.md gives the equations in words.

Every function changes ``xs`` and ``P`` in place, and only when the result is finite (otherwise it leaves both
unchanged and says so). Small matrices in numpy are dominated by call overhead; these loops cost microseconds.
A navigator's tick is one call, :func:`fuse`, on its memory (one buffer of the state, the covariance and the last
readings), its constants and its counts.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from vehicles.frames import rzyx_into

N_STATE = 7
NORTH, EAST, DOWN, BIAS, SCALE, DRIFT_N, DRIFT_E = range(N_STATE)
USED, GATED, UNUSABLE = 0, 1, 2  # what an update did: fused, refused by the gate, not computable (geometry, S)


@nb.njit(cache=True, nogil=True)
def _ned_velocity(reading: np.ndarray, bias: float, rot: np.ndarray, out: np.ndarray) -> None:
    """R(roll, pitch, heading - bias) [u, v, w] from a reading [u, v, w, roll, pitch, heading]."""
    rzyx_into(reading[3], reading[4], reading[5] - bias, rot)
    for i in range(3):
        out[i] = rot[i, 0] * reading[0] + rot[i, 1] * reading[1] + rot[i, 2] * reading[2]


@nb.njit(cache=True, nogil=True)
def _skew(v: np.ndarray) -> np.ndarray:
    """[v]x: [v]x a = v x a."""
    s = np.zeros((3, 3))
    s[0, 1], s[0, 2], s[1, 2] = -v[2], v[1], -v[0]
    s[1, 0], s[2, 0], s[2, 1] = v[2], -v[1], v[0]
    return s


@nb.njit(cache=True, nogil=True)
def all_finite(a: np.ndarray) -> bool:
    """Every element finite (a tenth of numpy's isfinite(a).all() on a few numbers)."""
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True


@nb.njit(cache=True, nogil=True)
def fill_estimate(xs: np.ndarray, velocity: np.ndarray, attitude: np.ndarray, rates: np.ndarray,
                  out: np.ndarray) -> None:
    """out[0:12] = the estimated eta and nu: the filter's position; the (smoothed) roll and pitch, the heading less
    the bias (wrapped); the DVL's ``velocity`` [u, v, w] less the scale error; the rates as read."""
    out[0], out[1], out[2] = xs[NORTH], xs[EAST], xs[DOWN]
    out[3], out[4] = attitude[0], attitude[1]
    out[5] = (attitude[2] - xs[BIAS] + math.pi) % (2.0 * math.pi) - math.pi
    k = 1.0 / (1.0 + xs[SCALE])
    out[6], out[7], out[8] = velocity[0] * k, velocity[1] * k, velocity[2] * k
    out[9], out[10], out[11] = rates[0], rates[1], rates[2]


@nb.njit(cache=True, nogil=True)
def smooth_attitude(att: np.ndarray, var: np.ndarray, measured: np.ndarray, rates: np.ndarray, dt: float,
                    var_measured: np.ndarray, var_rate: float) -> None:
    """One step of a scalar Kalman filter per attitude angle [roll, pitch, heading], in place: predicted by the body
    rates (the mean of the last and this tick's [p, q, r], through the Euler-angle kinematics), corrected by the
    AHRS reading. The controller gets this smoothed attitude: the white noise of the reading, which the rates
    average out, would otherwise reach its commands. ``var``: each angle's variance, ``var_measured`` the reading's,
    ``var_rate`` a body rate's (rad^2/s^2)."""
    phi, theta = att[0], att[1]
    c_phi, s_phi = math.cos(phi), math.sin(phi)
    c_theta = max(math.cos(theta), 0.1)
    p, q, r = rates[0], rates[1], rates[2]
    rate = (p + (q * s_phi + r * c_phi) * math.tan(theta), q * c_phi - r * s_phi, (q * s_phi + r * c_phi) / c_theta)
    for i in range(3):
        predicted = att[i] + rate[i] * dt
        v = var[i] + var_rate * dt * dt
        gain = v / (v + var_measured[i])
        innovation = (measured[i] - predicted + math.pi) % (2.0 * math.pi) - math.pi
        att[i] = predicted + gain * innovation
        var[i] = (1.0 - gain) * v
    att[2] = (att[2] + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(cache=True, nogil=True)
def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a b, by loops (numba's @ goes through BLAS, whose call costs more than these small products)."""
    out = np.zeros((a.shape[0], b.shape[1]))
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            aik = a[i, k]
            if aik != 0.0:
                for j in range(b.shape[1]):
                    out[i, j] += aik * b[k, j]
    return out


@nb.njit(cache=True, nogil=True)
def _mul_bt(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a b'."""
    out = np.zeros((a.shape[0], b.shape[0]))
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            acc = 0.0
            for k in range(a.shape[1]):
                acc += a[i, k] * b[j, k]
            out[i, j] = acc
    return out


@nb.njit(cache=True, nogil=True)
def _sandwich(a: np.ndarray, p: np.ndarray) -> np.ndarray:
    """a p a', symmetrised."""
    out = _mul_bt(_mul(a, p), a)
    for i in range(out.shape[0]):
        for j in range(i):
            v = 0.5 * (out[i, j] + out[j, i])
            out[i, j] = out[j, i] = v
    return out


@nb.njit(cache=True, nogil=True)
def propagate(xs: np.ndarray, p: np.ndarray, prev: np.ndarray, now: np.ndarray, dt: float,
              noise: np.ndarray) -> bool:
    """Dead reckoning over dt from the reading ``prev`` (at the last tick) to ``now`` (this tick), each
    [u, v, w, roll, pitch, heading]: the trapezoid of the two NED velocities, corrected by b and s.

    The horizontal position moves by the frame drift [v_n, v_e] too (the states DRIFT_N, DRIFT_E): how fast the
    frame the relative fixes put the follower in (the leader's believed position) slides over the ground.

    ``noise`` = [DVL variance per axis (m^2/s^2), roll and pitch variance, heading variance (rad^2), heading-bias
    walk (rad^2/s), position walk (m^2/s), frame-drift walk (m^2/s^3)]. Each reading's white noise enters two
    trapezoid steps; over many steps the position's error then grows by dt^2 times the reading's variance a step,
    which is what Q holds."""
    rot = np.empty((3, 3))
    u0 = np.empty(3)
    u1 = np.empty(3)
    _ned_velocity(prev, xs[BIAS], rot, u0)
    _ned_velocity(now, xs[BIAS], rot, u1)
    k = 1.0 / (1.0 + xs[SCALE])
    ubar = 0.5 * (u0 + u1) * k  # the NED velocity over the period
    f = np.eye(N_STATE)
    f[NORTH, BIAS] = dt * ubar[1]  # d(R(psi - b) u)/db = (u_east, -u_north, 0)
    f[EAST, BIAS] = -dt * ubar[0]
    for i in range(3):
        f[i, SCALE] = -dt * ubar[i] * k  # d(u / (1 + s))/ds = -u / (1 + s)^2
    f[NORTH, DRIFT_N] = f[EAST, DRIFT_E] = dt
    q = np.zeros((N_STATE, N_STATE))
    c = _skew(ubar)  # an attitude error da (NED axes) turns the velocity by da x u = -[u]x da
    var_att = np.array([noise[1], noise[1], noise[2]])
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += c[i, m] * var_att[m] * c[j, m]
            q[i, j] = dt * dt * acc
        q[i, i] += dt * dt * noise[0] * k * k + noise[4] * dt
    q[BIAS, BIAS] = noise[3] * dt
    q[DRIFT_N, DRIFT_N] = q[DRIFT_E, DRIFT_E] = noise[5] * dt
    q[NORTH, DRIFT_N] = q[DRIFT_N, NORTH] = q[EAST, DRIFT_E] = q[DRIFT_E, EAST] = 0.5 * noise[5] * dt * dt
    q[NORTH, NORTH] += noise[5] * dt**3 / 3.0
    q[EAST, EAST] += noise[5] * dt**3 / 3.0
    p_new = _sandwich(f, p) + q
    if not (all_finite(p_new) and all_finite(ubar)):
        return False
    p[:, :] = p_new
    for i in range(3):
        xs[i] += dt * ubar[i]
    xs[NORTH] += dt * xs[DRIFT_N]
    xs[EAST] += dt * xs[DRIFT_E]
    return True


@nb.njit(cache=True, nogil=True)
def _inverse_spd(s: np.ndarray, out: np.ndarray) -> bool:
    """out = inverse of the symmetric positive definite s (Cholesky); False if s is not (or not finite)."""
    m = s.shape[0]
    low = np.zeros((m, m))
    for j in range(m):
        d = s[j, j]
        for k in range(j):
            d -= low[j, k] * low[j, k]
        if not d > 1e-300:  # also false for NaN
            return False
        low[j, j] = math.sqrt(d)
        for i in range(j + 1, m):
            acc = s[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            low[i, j] = acc / low[j, j]
    inv_low = np.zeros((m, m))
    for i in range(m):
        inv_low[i, i] = 1.0 / low[i, i]
        for j in range(i):
            acc = 0.0
            for k in range(j, i):
                acc -= low[i, k] * inv_low[k, j]
            inv_low[i, j] = acc / low[i, i]
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(max(i, j), m):
                acc += inv_low[k, i] * inv_low[k, j]
            out[i, j] = acc
    return True


@nb.njit(cache=True, nogil=True)
def kalman_update(xs: np.ndarray, p: np.ndarray, nu: np.ndarray, h: np.ndarray, r: np.ndarray,
                  gate: float) -> tuple[int, float]:
    """Fuse the innovation ``nu`` (m components) with Jacobian ``h`` (m x N_STATE) and noise ``r`` (m x m) unless its
    normalised squared innovation nu' S^-1 nu (S = H P H' + R) exceeds ``gate``. Joseph form for P. Returns the
    status and the normalised innovation."""
    m = nu.shape[0]
    pht = _mul_bt(p, h)
    s = _mul(h, pht) + r
    s_inv = np.empty((m, m))
    if not _inverse_spd(s, s_inv):
        return UNUSABLE, math.nan
    nis = 0.0
    for i in range(m):
        for j in range(m):
            nis += nu[i] * s_inv[i, j] * nu[j]
    if not nis <= gate:  # also refuses a NaN
        return GATED, nis
    gain = _mul(pht, s_inv)
    ikh = np.eye(N_STATE) - _mul(gain, h)
    p_new = _sandwich(ikh, p) + _sandwich(gain, r)
    dx = np.zeros(N_STATE)
    for i in range(N_STATE):
        for j in range(m):
            dx[i] += gain[i, j] * nu[j]
    if not (all_finite(p_new) and all_finite(dx)):
        return UNUSABLE, nis
    p[:, :] = p_new
    for i in range(N_STATE):
        xs[i] += dx[i]
    return USED, nis


@nb.njit(cache=True, nogil=True)
def update_depth(xs: np.ndarray, p: np.ndarray, depth: float, variance: float, gate: float,
                 disagreement: np.ndarray) -> tuple[int, float]:
    """The depth sensor: z = down + noise. ``disagreement`` gets (0, 0, z - down)."""
    h = np.zeros((1, N_STATE))
    h[0, DOWN] = 1.0
    nu = np.array([depth - xs[DOWN]])
    disagreement[0], disagreement[1], disagreement[2] = 0.0, 0.0, nu[0]
    return kalman_update(xs, p, nu, h, np.array([[variance]]), gate)


@nb.njit(cache=True, nogil=True)
def update_absolute(xs: np.ndarray, p: np.ndarray, north: float, east: float, variance: float, gate: float,
                    disagreement: np.ndarray) -> tuple[int, float]:
    """An absolute fix: z = (north, east) + noise. ``disagreement`` gets (z - estimate, 0)."""
    h = np.zeros((2, N_STATE))
    h[0, NORTH] = h[1, EAST] = 1.0
    nu = np.array([north - xs[NORTH], east - xs[EAST]])
    disagreement[0], disagreement[1], disagreement[2] = nu[0], nu[1], 0.0
    return kalman_update(xs, p, nu, h, variance * np.eye(2), gate)


@nb.njit(cache=True, nogil=True)
def update_relative(xs: np.ndarray, p: np.ndarray, ahrs: np.ndarray, leader: np.ndarray, z: np.ndarray,
                    sigma: np.ndarray, var_att: np.ndarray, gate: float, min_horizontal: float,
                    disagreement: np.ndarray) -> tuple[int, float]:
    """A relative fix z = (range, bearing, elevation) of the leader in the body frame, predicted from the leader's
    BELIEVED position ``leader`` (NED) and the own estimate: d = leader - position, d_body = R(roll, pitch,
    heading - b)' d, h = polar(d_body). ``ahrs`` = [roll, pitch, heading] read at this tick; ``sigma`` the fix's
    1-sigma; ``var_att`` the AHRS white-noise variances (roll, pitch, heading), which enter the prediction through
    R and are added to the fix's noise. ``disagreement`` gets the own position the fix implies minus the estimate.
    UNUSABLE when the leader is predicted nearer than ``min_horizontal`` horizontally (the bearing is singular)."""
    rot = np.empty((3, 3))
    rzyx_into(ahrs[0], ahrs[1], ahrs[2] - xs[BIAS], rot)
    d = np.empty(3)
    for i in range(3):
        d[i] = leader[i] - xs[i]
    db = np.zeros(3)
    for i in range(3):
        for k in range(3):
            db[i] += rot[k, i] * d[k]
    hor2 = db[0] * db[0] + db[1] * db[1]
    hor = math.sqrt(hor2)
    r2 = hor2 + db[2] * db[2]
    rng = math.sqrt(r2)
    if not hor >= min_horizontal:
        return UNUSABLE, math.nan
    nu = np.empty(3)
    nu[0] = z[0] - rng
    nu[1] = (z[1] - math.atan2(db[1], db[0]) + math.pi) % (2.0 * math.pi) - math.pi
    nu[2] = (z[2] - math.atan2(db[2], hor) + math.pi) % (2.0 * math.pi) - math.pi
    hd = np.empty((3, 3))  # d(range, bearing, elevation)/d(d_body)
    hd[0, 0], hd[0, 1], hd[0, 2] = db[0] / rng, db[1] / rng, db[2] / rng
    hd[1, 0], hd[1, 1], hd[1, 2] = -db[1] / hor2, db[0] / hor2, 0.0
    hd[2, 0], hd[2, 1], hd[2, 2] = -db[0] * db[2] / (r2 * hor), -db[1] * db[2] / (r2 * hor), hor / r2
    a = _mul_bt(hd, rot)  # d h / d d (NED)
    ez_d = np.array([-d[1], d[0], 0.0])  # e_z x d: d(d_body)/db = R' (e_z x d)
    h = np.zeros((3, N_STATE))
    h[:, 0:3] = -a
    j = _mul(a, _skew(d))  # d h / d(attitude error, NED axes), up to its sign
    for i in range(3):
        h[i, BIAS] = a[i, 0] * ez_d[0] + a[i, 1] * ez_d[1]
    r = np.zeros((3, 3))
    for i in range(3):
        r[i, i] = sigma[i] * sigma[i]
        for k in range(3):
            acc = 0.0
            for m in range(3):
                acc += j[i, m] * var_att[m] * j[k, m]
            r[i, k] += acc
    ce = math.cos(z[2])
    measured_body = np.array([z[0] * ce * math.cos(z[1]), z[0] * ce * math.sin(z[1]), z[0] * math.sin(z[2])])
    for i in range(3):
        implied = rot[i, 0] * measured_body[0] + rot[i, 1] * measured_body[1] + rot[i, 2] * measured_body[2]
        disagreement[i] = leader[i] - implied - xs[i]
    return kalman_update(xs, p, nu, h, r, gate)


DVL_REFUSED, AHRS_REFUSED, OVERFLOW, DEPTH_REFUSED, ACTUATORS_REFUSED = 1, 2, 4, 8, 16  # what ``advance`` refused
NOT_TRIED = -1  # ``advance``'s depth status when the depth reading was refused


@nb.njit(cache=True, nogil=True)
def advance(xs: np.ndarray, p: np.ndarray, last: np.ndarray, prev: np.ndarray, rates: np.ndarray,
            attitude: np.ndarray, attitude_var: np.ndarray, dvl: np.ndarray, ahrs: np.ndarray, depth: float,
            dt: float, started: bool, var_att: np.ndarray, var_rate: float, noise: np.ndarray,
            depth_variance: float, depth_gate: float, disagreement: np.ndarray, actuators_read: np.ndarray,
            actuators: np.ndarray, estimate: np.ndarray) -> tuple[int, int]:
    """One tick's own readings, in one compiled call: the DVL's [u, v, w] and the AHRS's [roll, pitch, heading,
    p, q, r] become the newest reading ``last`` = [u, v, w, roll, pitch, heading] and ``rates`` (each only when
    finite: a refused one leaves its last good values); the attitude is smoothed (:func:`smooth_attitude`), the
    position dead-reckoned over dt from ``prev`` to ``last`` (:func:`propagate`, not before the first reading:
    ``started`` False), ``prev`` becomes ``last``, and the depth is fused (:func:`update_depth`). The vehicle's
    measured ``actuators_read`` become ``actuators`` (none read: an empty array), and ``estimate`` gets the
    estimated state in the model's layout (:func:`fill_estimate`, then the actuators).

    Returns what was refused (the bits DVL_REFUSED, AHRS_REFUSED, OVERFLOW: the covariance overflowed and the
    estimate stayed, DEPTH_REFUSED and ACTUATORS_REFUSED: not finite) and the depth update's status (NOT_TRIED
    when refused)."""
    flags = 0
    if all_finite(dvl):
        last[0], last[1], last[2] = dvl[0], dvl[1], dvl[2]
    else:
        flags |= DVL_REFUSED
    if all_finite(ahrs):
        last[3], last[4], last[5] = ahrs[0], ahrs[1], ahrs[2]
        mean_rates = np.empty(3)
        for i in range(3):
            mean_rates[i] = 0.5 * (rates[i] + ahrs[3 + i])
            rates[i] = ahrs[3 + i]
        if started and dt > 0.0:
            smooth_attitude(attitude, attitude_var, ahrs[0:3], mean_rates, dt, var_att, var_rate)
        else:
            attitude[0], attitude[1], attitude[2] = ahrs[0], ahrs[1], ahrs[2]
    else:
        flags |= AHRS_REFUSED
    if not started:
        prev[:] = last
    if dt > 0.0 and not propagate(xs, p, prev, last, dt, noise):
        flags |= OVERFLOW
    prev[:] = last
    if actuators_read.shape[0] == actuators.shape[0]:
        if all_finite(actuators_read):
            actuators[:] = actuators_read
        else:
            flags |= ACTUATORS_REFUSED
    status = NOT_TRIED
    if math.isfinite(depth):
        status, _ = update_depth(xs, p, depth, depth_variance, depth_gate, disagreement)
    else:
        flags |= DEPTH_REFUSED
    fill_estimate(xs, last, attitude, rates, estimate)
    estimate[12:] = actuators
    return flags, status


# --- one tick in one compiled call -------------------------------------------------------------------------------
# The navigator's memory is one float64 buffer (a tick's data in a few cache lines, not a dozen small arrays), whose
# parts the navigator keeps as views: the state, its covariance, the newest and the previous reading
# [u, v, w, roll, pitch, heading], the body rates, the smoothed attitude and its variance, the last fix's
# disagreement, then the actuator states.
M_XS, M_P, M_LAST, M_PREV, M_RATES, M_ATT, M_ATT_VAR, M_DISAGREEMENT, M_ACTUATORS = 0, 7, 56, 62, 68, 71, 74, 77, 80
# its constants: the AHRS variances (roll, pitch, heading), a body rate's variance, propagate's noise (6), the depth
# sensor's variance, the chi-square gates for 1, 2 and 3 components, an absolute fix's variance, the relative
# fix's least horizontal distance, and the gated fixes in a row after which the covariance is widened (0: never)
C_VAR_ATT, C_VAR_RATE, C_NOISE, C_DEPTH_VARIANCE, C_GATE, C_ABSOLUTE_VARIANCE, C_MIN_HORIZONTAL, C_REACQUIRE = (
    0, 3, 4, 10, 11, 14, 15, 16)
N_CONSTANTS = 17
# its tally: the counts in navigator.NavCounts' order, then the gated fixes in a row per kind (depth, absolute,
# relative) and the relative fixes without a bearing
(T_TICKS, T_REFUSED, T_DEPTH_USED, T_DEPTH_REJECTED, T_ABSOLUTE_USED, T_ABSOLUTE_REJECTED, T_RELATIVE_USED,
 T_RELATIVE_REJECTED, T_RELATIVE_DROPPED, T_RELATIVE_OUT_OF_RANGE, T_REACQUISITIONS) = range(11)
T_STREAK, T_NO_BEARING, N_TALLY = 11, 14, 15
DEPTH, ABSOLUTE, RELATIVE = 0, 1, 2  # the kinds of fix, in the tally's order
ABSOLUTE_GIVEN, RELATIVE_GIVEN = 1, 2  # ``fuse``'s fixes: a finite absolute fix, a finite relative fix and leader


@nb.njit(cache=True, nogil=True)
def _counted(tally: np.ndarray, kind: int, status: int) -> None:
    """A fix's outcome counted: used (its gated streak ends), rejected by the gate, or not computable (for a
    relative fix, the leader right above or below: no bearing, counted out of range; otherwise refused)."""
    if status == USED:
        tally[T_STREAK + kind] = 0
        tally[T_DEPTH_USED + 2 * kind] += 1
    elif status == GATED:
        tally[T_DEPTH_REJECTED + 2 * kind] += 1
    elif kind == RELATIVE:
        tally[T_NO_BEARING] += 1
        tally[T_RELATIVE_OUT_OF_RANGE] += 1
    else:
        tally[T_REFUSED] += 1


@nb.njit(cache=True, nogil=True)
def _widen_after_streak(p: np.ndarray, tally: np.ndarray, kind: int, after: float, e: np.ndarray) -> bool:
    """A gated fix of ``kind``: one more in its streak; after ``after`` in a row (0: never) the position covariance
    is widened by the outer product of the disagreement ``e`` and True returned: fuse the fix again."""
    tally[T_STREAK + kind] += 1
    if after > 0.0 and tally[T_STREAK + kind] >= after:
        for i in range(3):
            for j in range(3):
                p[i, j] += e[i] * e[j]
        return True
    return False


@nb.njit(cache=True, nogil=True)
def fuse(memory: np.ndarray, constants: np.ndarray, tally: np.ndarray, dvl: np.ndarray, ahrs: np.ndarray,
         depth: float, dt: float, started: bool, actuators_read: np.ndarray, absolute: np.ndarray,
         relative: np.ndarray, leader: np.ndarray, fixes: int, dropped: int, out_of_range: int,
         estimate: np.ndarray) -> None:
    """A whole tick after the readings' checks: :func:`advance` (the own readings and the depth), then the absolute
    fix ``absolute`` [north, east] when ``fixes`` has ABSOLUTE_GIVEN, the relative fix ``relative`` [range,
    bearing, elevation and their 1-sigma] to the leader believed at ``leader`` when it has RELATIVE_GIVEN (refused
    without this tick's attitude), each through the chi-square gate and its streak (:func:`_widen_after_streak`),
    counted in ``tally``; ``dropped`` and ``out_of_range``: the simulated relative sensor's own counts of lost fixes
    (negative: none such). ``estimate`` gets the estimated state in the model's layout."""
    xs, p = memory[M_XS:M_P], memory[M_P:M_LAST].reshape((N_STATE, N_STATE))
    last, rates = memory[M_LAST:M_PREV], memory[M_RATES:M_ATT]
    attitude, e = memory[M_ATT:M_ATT_VAR], memory[M_DISAGREEMENT:M_ACTUATORS]
    var_att, noise = constants[C_VAR_ATT:C_VAR_RATE], constants[C_NOISE:C_DEPTH_VARIANCE]
    after = constants[C_REACQUIRE]
    tally[T_TICKS] += 1
    refused, depth_status = advance(xs, p, last, memory[M_PREV:M_RATES], rates, attitude,
                                    memory[M_ATT_VAR:M_DISAGREEMENT], dvl, ahrs, depth, dt, started, var_att,
                                    constants[C_VAR_RATE], noise, constants[C_DEPTH_VARIANCE], constants[C_GATE], e,
                                    actuators_read, memory[M_ACTUATORS:], estimate)
    for bit in (DVL_REFUSED, AHRS_REFUSED, OVERFLOW, DEPTH_REFUSED, ACTUATORS_REFUSED):
        if refused & bit:
            tally[T_REFUSED] += 1
    moved = tally[T_ABSOLUTE_USED] + tally[T_RELATIVE_USED] + tally[T_REACQUISITIONS]
    if depth_status == USED:  # the usual case
        tally[T_STREAK + DEPTH] = 0
        tally[T_DEPTH_USED] += 1
    elif depth_status != NOT_TRIED:
        if depth_status == GATED and _widen_after_streak(p, tally, DEPTH, after, e):
            depth_status, _ = update_depth(xs, p, depth, constants[C_DEPTH_VARIANCE], constants[C_GATE], e)
            if depth_status == USED:
                tally[T_REACQUISITIONS] += 1
        _counted(tally, DEPTH, depth_status)
    if fixes & ABSOLUTE_GIVEN:
        north, east, variance, gate = absolute[0], absolute[1], constants[C_ABSOLUTE_VARIANCE], constants[C_GATE + 1]
        status, _ = update_absolute(xs, p, north, east, variance, gate, e)
        if status == GATED and _widen_after_streak(p, tally, ABSOLUTE, after, e):
            status, _ = update_absolute(xs, p, north, east, variance, gate, e)
            if status == USED:
                tally[T_REACQUISITIONS] += 1
        _counted(tally, ABSOLUTE, status)
    if dropped >= 0:
        tally[T_RELATIVE_DROPPED] = dropped
        tally[T_RELATIVE_OUT_OF_RANGE] = out_of_range + tally[T_NO_BEARING]
    if fixes & RELATIVE_GIVEN:
        if refused & AHRS_REFUSED:  # no attitude of this tick to turn the fix with
            tally[T_REFUSED] += 1
        else:
            z, sigma, ahrs_now = relative[0:3], relative[3:6], last[3:6]
            gate, nearest = constants[C_GATE + 2], constants[C_MIN_HORIZONTAL]
            status, _ = update_relative(xs, p, ahrs_now, leader, z, sigma, var_att, gate, nearest, e)
            if status == GATED and _widen_after_streak(p, tally, RELATIVE, after, e):
                status, _ = update_relative(xs, p, ahrs_now, leader, z, sigma, var_att, gate, nearest, e)
                if status == USED:
                    tally[T_REACQUISITIONS] += 1
            _counted(tally, RELATIVE, status)
    if tally[T_ABSOLUTE_USED] + tally[T_RELATIVE_USED] + tally[T_REACQUISITIONS] != moved:  # a fix moved it on
        fill_estimate(xs, last, attitude, rates, estimate)
