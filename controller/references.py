"""Reference velocities: position (57) and attitude, the paper's (58) and
Fossen's (27).  Inputs are the measured ``r, q`` and the desired
``r_d, r_d_dot, q_d, omega_d`` of :mod:`controller.trajectory`."""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from plant.jit import njit
from plant.dynamics import matvec
from plant.quaternion import Rquat, Uquat, quat_conj, quat_product

Vec = NDArray[np.float64]


@njit
def sign_pos(x: float) -> float:
    """``sign`` with ``sign(0) := +1``, as the paper defines it for (58)."""
    return 1.0 if x >= 0.0 else -1.0


@njit
def position_reference(q: Vec, r: Vec, r_d: Vec, r_d_dot: Vec, lam: float) -> tuple[Vec, Vec]:
    """Eq. (46)=(57): ``nu1_r = nu1_d - lambda R(q)^T e_r`` with
    ``nu1_d = R(q)^T r_d_dot`` (21) and ``e_r = r - r_d``.
    Returns ``(nu1_r, e_r)``; under ``nu1 = nu1_r``, ``e_r_dot = -lambda e_r``."""
    e_r = r - r_d
    RT = Rquat(q).T.copy()
    return matvec(RT, r_d_dot - lam * e_r), e_r


@njit
def attitude_error(q: Vec, q_d: Vec) -> Vec:
    """Eq. (28): ``q~ = conj(q_d) (x) q = [eta~, eps~]``; ``eta~ = +-1`` at the
    desired attitude."""
    return quat_product(quat_conj(q_d), q)


@njit
def proposed_attitude_reference(q: Vec, q_d: Vec, omega_d: Vec, k: float) -> tuple[Vec, float]:
    """Eq. (42)=(58): ``nu2_r = nu2_d - 2 k sign(eta~) eps~ / (1 + |eta~|)``,
    ``nu2_d = omega_d``, ``sign(0) := +1``.  Returns ``(nu2_r, eta~)``.

    Under ``nu2 = nu2_r``, ``V = 1 - |eta~|`` obeys ``V_dot = -k V``
    (Proposition 1) and the vehicle takes the shorter rotation."""
    qt = attitude_error(q, q_d)
    eta_t = qt[0]
    gain = 2.0 * k * sign_pos(eta_t) / (1.0 + abs(eta_t))
    return omega_d - gain * qt[1:4], eta_t


@njit
def fossen_attitude_reference(q: Vec, q_d: Vec, omega_d: Vec, Kp: float) -> tuple[Vec, float]:
    """Eq. (27): ``nu2_r = 2 U(q)^T (q_d_dot - Kp (q - q_d))`` with
    ``q_d_dot = 1/2 U(q_d) omega_d``.  Always drives ``q -> +q_d``, the long
    way round when ``eta~ < 0``.  Returns ``(nu2_r, eta~)``."""
    q_d_dot = 0.5 * matvec(Uquat(q_d), omega_d)
    UT = Uquat(q).T.copy()
    nu2_r = 2.0 * matvec(UT, q_d_dot - Kp * (q - q_d))
    return nu2_r, attitude_error(q, q_d)[0]


def attitude_error_angle(eta_tilde: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation angle between ``q`` and ``q_d``, ``2 acos|eta~|`` (rad), from
    the scalar part of the attitude error (28); plain NumPy, for results."""
    return 2.0 * np.arccos(np.clip(np.abs(eta_tilde), 0.0, 1.0))

