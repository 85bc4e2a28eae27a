"""Unit quaternions and rotation kinematics, eqs. (5)-(9) and (22).

Quaternions are ``q = [eta, eps1, eps2, eps3]`` (scalar first).  ``R(q)``
maps body-fixed vectors to the inertial (NED) frame.  All functions compile
with numba and run as plain NumPy.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .jit import njit

Vec = NDArray[np.float64]


@njit
def skew(a: Vec) -> Vec:
    """Skew-symmetric matrix ``S(a)`` with ``S(a) b = a x b``."""
    S = np.zeros((3, 3))
    S[0, 1] = -a[2]
    S[0, 2] = a[1]
    S[1, 0] = a[2]
    S[1, 2] = -a[0]
    S[2, 0] = -a[1]
    S[2, 1] = a[0]
    return S


@njit
def cross(a: Vec, b: Vec) -> Vec:
    """Vector product ``a x b``."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit
def qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    """Quaternion product (22) on components, as a tuple (no allocation):
    ``a (x) b = [a0 b0 - a.b ; a0 b + b0 a + a x b]``."""
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2,
            a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3,
            a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1)


@njit
def quat_product(q1: Vec, q2: Vec) -> Vec:
    """Quaternion product, eq. (22):
    ``q1 (x) q2 = [eta1 eta2 - eps1.eps2 ; eta1 eps2 + eta2 eps1 + eps1 x eps2]``."""
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = qmul(q1[0], q1[1], q1[2], q1[3], q2[0], q2[1], q2[2], q2[3])
    return out


@njit
def quat_conj(q: Vec) -> Vec:
    """Conjugate ``[eta, -eps]`` (the inverse of a unit quaternion)."""
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


@njit
def rotation_entries(q: Vec):
    """The entries of ``R(q) = I + 2 eta S(eps) + 2 S(eps)^2``, eq. (6), row
    by row, as a tuple (no allocation)."""
    eta, e1, e2, e3 = q[0], q[1], q[2], q[3]
    return (1.0 - 2.0 * (e2 * e2 + e3 * e3), 2.0 * (e1 * e2 - e3 * eta), 2.0 * (e1 * e3 + e2 * eta),
            2.0 * (e1 * e2 + e3 * eta), 1.0 - 2.0 * (e1 * e1 + e3 * e3), 2.0 * (e2 * e3 - e1 * eta),
            2.0 * (e1 * e3 - e2 * eta), 2.0 * (e2 * e3 + e1 * eta), 1.0 - 2.0 * (e1 * e1 + e2 * e2))


@njit
def Rquat(q: Vec) -> Vec:
    """Rotation matrix body -> inertial, eq. (6):
    ``R(q) = I + 2 eta S(eps) + 2 S(eps)^2``."""
    e = rotation_entries(q)
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = e[3 * i + j]
    return R


@njit
def Uquat(q: Vec) -> Vec:
    """Quaternion rate matrix, eq. (9): ``U(q) = [-eps^T ; eta I + S(eps)]``
    (4x3), so that ``q_dot = 1/2 U(q) w`` and ``U(q) w = q (x) [0; w]``."""
    eta, e1, e2, e3 = q[0], q[1], q[2], q[3]
    U = np.empty((4, 3))
    U[0, 0] = -e1
    U[0, 1] = -e2
    U[0, 2] = -e3
    U[1, 0] = eta
    U[1, 1] = -e3
    U[1, 2] = e2
    U[2, 0] = e3
    U[2, 1] = eta
    U[2, 2] = -e1
    U[3, 0] = -e2
    U[3, 1] = e1
    U[3, 2] = eta
    return U


@njit
def quat_from_axis_angle(n: Vec, theta: float) -> Vec:
    """``[cos(theta/2), n sin(theta/2)]`` for a unit axis ``n``, eq. (20)."""
    out = np.empty(4)
    s = np.sin(0.5 * theta)
    out[0] = np.cos(0.5 * theta)
    out[1] = n[0] * s
    out[2] = n[1] * s
    out[3] = n[2] * s
    return out


def quat_from_euler(phi: float, theta: float, psi: float) -> Vec:
    """Unit quaternion of the zyx Euler angles (roll ``phi``, pitch ``theta``,
    yaw ``psi``): ``R = Rz(psi) Ry(theta) Rx(phi)``."""
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quat(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """zyx Euler angles ``[phi, theta, psi]`` (rad) of quaternions ``q``
    (shape ``(4,)`` or ``(n, 4)``), the inverse of :func:`quat_from_euler`."""
    q = np.asarray(q, dtype=float)
    eta, e1, e2, e3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    phi = np.arctan2(2 * (eta * e1 + e2 * e3), 1 - 2 * (e1**2 + e2**2))
    theta = np.arcsin(np.clip(2 * (eta * e2 - e3 * e1), -1.0, 1.0))
    psi = np.arctan2(2 * (eta * e3 + e1 * e2), 1 - 2 * (e2**2 + e3**2))
    return np.stack([phi, theta, psi], axis=-1)
