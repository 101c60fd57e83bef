"""Frames and rotations (Fossen's notation), compiled with numba.

Conventions used everywhere in the project:

* Earth frame: NED (north, east, down), metres.
* Body frame: x forward, y starboard, z down; origin at the centre of origin (CO).
* Attitude: zyx Euler angles (roll phi, pitch theta, yaw psi), radians; R = Rz(psi) Ry(theta) Rx(phi).
* eta = [north, east, down, roll, pitch, yaw]; nu = [u, v, w, p, q, r] (body-frame velocity over ground).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def rzyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rotation matrix from body to NED for zyx Euler angles."""
    r = np.empty((3, 3))
    rzyx_into(phi, theta, psi, r)
    return r


@nb.njit(cache=True, nogil=True)
def rzyx_into(phi: float, theta: float, psi: float, r: np.ndarray) -> None:
    """``rzyx`` written into a given 3x3 array (the prediction's inner loop allocates nothing)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    r[0, 0] = cpsi * cth
    r[0, 1] = -spsi * cphi + cpsi * sth * sphi
    r[0, 2] = spsi * sphi + cpsi * cphi * sth
    r[1, 0] = spsi * cth
    r[1, 1] = cpsi * cphi + sphi * sth * spsi
    r[1, 2] = -cpsi * sphi + sth * spsi * cphi
    r[2, 0] = -sth
    r[2, 1] = cth * sphi
    r[2, 2] = cth * cphi


@nb.njit(cache=True)
def tzyx(phi: float, theta: float) -> np.ndarray:
    """Euler-angle rate transform: d(phi, theta, psi)/dt = T(phi, theta) [p, q, r]. Singular at theta = +-90 deg."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    t = np.empty((3, 3))
    t[0, 0] = 1.0
    t[0, 1] = sphi * sth / cth
    t[0, 2] = cphi * sth / cth
    t[1, 0] = 0.0
    t[1, 1] = cphi
    t[1, 2] = -sphi
    t[2, 0] = 0.0
    t[2, 1] = sphi / cth
    t[2, 2] = cphi / cth
    return t


@nb.njit(cache=True)
def wrap_angle(angle: float) -> float:
    """Smallest signed angle, in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Vectorised smallest signed angle, in [-pi, pi), for plain numpy use."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_rotation(psi: float) -> np.ndarray:
    """2-D rotation from a level frame with heading psi to north-east."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s], [s, c]])


def level_to_ned(psi: float, vector: np.ndarray) -> np.ndarray:
    """Rotate [forward, starboard, down] in a level frame of heading psi into [north, east, down]."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * vector[0] - s * vector[1], s * vector[0] + c * vector[1], vector[2]])


@nb.njit(cache=True, nogil=True)
def offsets_to_ned(origin: np.ndarray, c: np.ndarray, s: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Positions (n, 3): ``origin[k, 0:3]`` plus offsets ``off[k]`` given in a level frame whose yaw has cosine
    ``c[k]`` and sine ``s[k]`` (formation slots from the leader's track)."""
    n = origin.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        out[k, 0] = origin[k, 0] + (c[k] * off[k, 0] - s[k] * off[k, 1])
        out[k, 1] = origin[k, 1] + (s[k] * off[k, 0] + c[k] * off[k, 1])
        out[k, 2] = origin[k, 2] + off[k, 2]
    return out


def ned_to_level(psi: float, vector: np.ndarray) -> np.ndarray:
    """Inverse of :func:`level_to_ned`."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * vector[0] + s * vector[1], -s * vector[0] + c * vector[1], vector[2]])


def moved_on(x: np.ndarray, dt: float) -> np.ndarray:
    """A copy of state x (eta, nu, ...) with its position moved on by its own body velocity over dt seconds: where
    a vehicle will be if it keeps its velocity (a navigating vehicle's plan start, a bridge's state carried on)."""
    ahead = np.array(x, dtype=float)
    if ahead.ndim != 1 or ahead.shape[0] < 9:
        raise ValueError(f"moved_on: a state of at least 9 numbers (eta, u, v, w), got shape {ahead.shape}")
    _move_position(ahead, float(dt))
    return ahead


@nb.njit(cache=True, nogil=True)
def _move_position(x: np.ndarray, dt: float) -> None:
    """x[0:3] += dt R(x[3:6]) x[6:9], in place."""
    r = np.empty((3, 3))
    rzyx_into(x[3], x[4], x[5], r)
    u, v, w = x[6], x[7], x[8]
    for i in range(3):
        x[i] += dt * (r[i, 0] * u + r[i, 1] * v + r[i, 2] * w)
