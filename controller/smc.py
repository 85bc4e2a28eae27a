"""Sliding vector (48) and the second-order sliding-mode law (55), (76)."""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from plant.jit import njit

from .parameters import CONTROLLER_LAYOUT

from .references import (
    fossen_attitude_reference,
    position_reference,
    proposed_attitude_reference,
)

Vec = NDArray[np.float64]

PROPOSED, FOSSEN = 0, 1
# offsets in the packed controller parameters (compile-time constants for numba)
_A, _B, _LAM, _K, _KP, _ATT = (CONTROLLER_LAYOUT[f] for f in
                               ("a", "b", "lam", "k", "Kp", "attitude_reference"))


@njit
def twisting_law(sigma: Vec, sigma_prev: Vec, a: float, b: float) -> Vec:
    """Eq. (55) with Remark 2 (76), componentwise:
    ``cmd = -a sign(sigma_k) - b sign(sigma_k - sigma_{k-1})``.

    The first difference replaces ``sign(sigma_dot)``: no differentiation.
    Here ``sign(0) = 0`` (the paper fixes ``sign(0) = +1`` only for (58));
    with ``sigma_{-1} := sigma_0`` the first sample has no ``b`` term."""
    return -a * np.sign(sigma) - b * np.sign(sigma - sigma_prev)


@njit
def sliding_vector(
    r: Vec, q: Vec, nu: Vec, r_d: Vec, r_d_dot: Vec, q_d: Vec, omega_d: Vec, c: Vec
) -> tuple[Vec, Vec, float]:
    """Eq. (48): ``sigma = nu - nu_r`` with ``nu_r = [nu1_r (57); nu2_r]``,
    ``nu2_r`` from (58) or (27) by ``attitude_reference``.  ``c`` is a packed
    :class:`ControllerParameters`.  Returns ``(sigma, e_r, eta~)``."""
    nu1_r, e_r = position_reference(q, r, r_d, r_d_dot, c[_LAM])
    if int(c[_ATT]) == FOSSEN:
        nu2_r, eta_t = fossen_attitude_reference(q, q_d, omega_d, c[_KP])
    else:
        nu2_r, eta_t = proposed_attitude_reference(q, q_d, omega_d, c[_K])
    sigma = np.empty(6)
    sigma[0:3] = nu[0:3] - nu1_r
    sigma[3:6] = nu[3:6] - nu2_r
    return sigma, e_r, eta_t


@njit
def control(
    r: Vec, q: Vec, nu: Vec, r_d: Vec, r_d_dot: Vec, q_d: Vec, omega_d: Vec,
    sigma_prev: Vec, c: Vec,
) -> tuple[Vec, Vec, Vec, float]:
    """One sample of the 2-SM controller at ``t_k``: ``(cmd, sigma, e_r, eta~)``.
    The caller keeps ``sigma`` as the next ``sigma_prev``."""
    sigma, e_r, eta_t = sliding_vector(r, q, nu, r_d, r_d_dot, q_d, omega_d, c)
    return twisting_law(sigma, sigma_prev, c[_A], c[_B]), sigma, e_r, eta_t


@njit
def control_into(x: Vec, c: Vec, sigma_prev: Vec, has_prev: bool, out: Vec) -> None:
    """:func:`control` on packed vectors, for adapters that keep their ports
    in one array: ``x = [r (3), q (4), nu (6), r_d (3), r_d_dot (3), q_d (4),
    omega_d (3)]`` in, ``out = [cmd (6), sigma (6), e_r (3), eta~]``; without
    ``has_prev`` the sample is the first (``sigma_{-1} := sigma_0``)."""
    sigma, e_r, eta_t = sliding_vector(x[0:3], x[3:7], x[7:13], x[13:16], x[16:19],
                                       x[19:23], x[23:26], c)
    cmd = twisting_law(sigma, sigma_prev if has_prev else sigma, c[_A], c[_B])
    out[0:6] = cmd
    out[6:12] = sigma
    out[12:15] = e_r
    out[15] = eta_t
