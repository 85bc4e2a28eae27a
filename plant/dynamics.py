"""AUV dynamics (10)-(17), actuator (18) and disturbance, as right-hand sides.

Every right-hand side has the signature ``fun(t, y, u, p, out)``: time, state,
inputs held over the step, packed parameters, and the derivative written into
``out``.  That is the form the integrators in :mod:`numerics.integrators` step.

State layouts:
- plant (13): ``[r (3), q (4), nu (6)]``
- actuator (6): ``tau``
- vehicle with actuator (19): ``[r, q, nu, tau]``
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .jit import njit
from .parameters import ACTUATOR_LAYOUT, DISTURBANCE_LAYOUT, VEHICLE_LAYOUT
from .quaternion import qmul, rotation_entries, skew

Vec = NDArray[np.float64]

# offsets in the packed vehicle parameters (compile-time constants for numba)
_M, _MINV, _DL, _DQ, _RG, _RB, _W, _B = (VEHICLE_LAYOUT[f] for f in
                                         ("M", "Minv", "DL", "DQ", "rG", "rB", "W", "B"))
NV = VEHICLE_LAYOUT.size  # vehicle parameter count
# the closed loop's parameters are [vehicle, actuator, disturbance]
_H = NV
_DIST = NV + ACTUATOR_LAYOUT.size
_NP_CLOSED = _DIST + DISTURBANCE_LAYOUT.size
_OMEGA = DISTURBANCE_LAYOUT["omega"]
N_PLANT, N_ACT, N_CLOSED = 13, 6, 19


@njit
def matvec(A: Vec, x: Vec) -> Vec:
    """``A x`` for small dense matrices (no BLAS needed under numba)."""
    n, m = A.shape
    out = np.zeros(n)
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += A[i, j] * x[j]
        out[i] = s
    return out


@njit
def m2c(M: Vec, nu: Vec) -> Vec:
    """Coriolis-centripetal matrix, eq. (13), Fossen's ``m2c``:
    ``C(nu) = [[0, -S(a)], [-S(a), -S(b)]]``, ``[a; b] = M nu``.
    Skew-symmetric, so ``nu^T C(nu) nu = 0``."""
    ab = matvec(M, nu)
    Sa = skew(ab[0:3])
    Sb = skew(ab[3:6])
    C = np.zeros((6, 6))
    C[0:3, 3:6] = -Sa
    C[3:6, 0:3] = -Sa
    C[3:6, 3:6] = -Sb
    return C


@njit
def damping(DL: Vec, DQ: Vec, nu: Vec) -> Vec:
    """Diagonal damping (14)-(16): ``D(nu) = diag(DL_i + DQ_i |nu_i|)``, as the
    vector of its diagonal."""
    return DL + DQ * np.abs(nu)


@njit
def gvect(W: float, B: float, rG: Vec, rB: Vec, q: Vec) -> Vec:
    """Restoring forces and moments, eq. (17):
    ``g(q) = [-(W - B) c ; c x (W rG - B rB)]`` with ``c = R(q)^T e3``."""
    g = np.empty(6)
    g[0], g[1], g[2], g[3], g[4], g[5] = restoring_force(W, B, rG, rB, q)
    return g


@njit
def coriolis_force(M: Vec, nu: Vec):
    """``C(nu) nu`` of eq. (13) without forming the matrix, as a tuple:
    with ``[a; b] = M nu``, ``C(nu) nu = -[a x nu2 ; a x nu1 + b x nu2]``."""
    a0 = a1 = a2 = b0 = b1 = b2 = 0.0
    for j in range(6):
        a0 += M[0, j] * nu[j]
        a1 += M[1, j] * nu[j]
        a2 += M[2, j] * nu[j]
        b0 += M[3, j] * nu[j]
        b1 += M[4, j] * nu[j]
        b2 += M[5, j] * nu[j]
    u, v, w, p, q, r = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    return (a2 * q - a1 * r, a0 * r - a2 * p, a1 * p - a0 * q,
            a2 * v - a1 * w + b2 * q - b1 * r,
            a0 * w - a2 * u + b0 * r - b2 * p,
            a1 * u - a0 * v + b1 * p - b0 * q)


@njit
def restoring_force(W: float, B: float, rG: Vec, rB: Vec, q: Vec):
    """``g(q)`` of eq. (17) as a tuple: ``[-(W - B) c ; c x (W rG - B rB)]``,
    ``c = R(q)^T e3`` (the third row of ``R``)."""
    e = rotation_entries(q)
    c0, c1, c2 = e[6], e[7], e[8]
    m0 = W * rG[0] - B * rB[0]
    m1 = W * rG[1] - B * rB[1]
    m2 = W * rG[2] - B * rB[2]
    wb = W - B
    return (-wb * c0, -wb * c1, -wb * c2,
            c1 * m2 - c2 * m1, c2 * m0 - c0 * m2, c0 * m1 - c1 * m0)


@njit
def body_acceleration_into(q: Vec, nu: Vec, force: Vec, p: Vec, out: Vec) -> None:
    """``out = M^-1 (force - C(nu) nu - D(nu) nu - g(q))``, eq. (10)
    (``force = tau + delta``), without allocating: the integrators' path."""
    _acceleration(q, nu, force[0], force[1], force[2], force[3], force[4], force[5], p, out)


@njit
def _acceleration(q: Vec, nu: Vec, F0: float, F1: float, F2: float, F3: float, F4: float,
                  F5: float, p: Vec, out: Vec) -> None:
    """:func:`body_acceleration_into` of the force ``F0 ... F5``, given one
    component at a time so that a right-hand side passes ``tau + delta``
    without an array for it (no allocation at each evaluation)."""
    M = p[_M:_M + 36].reshape((6, 6))
    cn = coriolis_force(M, nu)
    g = restoring_force(p[_W], p[_B], p[_RG:_RG + 3], p[_RB:_RB + 3], q)
    f0 = F0 - cn[0] - (p[_DL] + p[_DQ] * abs(nu[0])) * nu[0] - g[0]
    f1 = F1 - cn[1] - (p[_DL + 1] + p[_DQ + 1] * abs(nu[1])) * nu[1] - g[1]
    f2 = F2 - cn[2] - (p[_DL + 2] + p[_DQ + 2] * abs(nu[2])) * nu[2] - g[2]
    f3 = F3 - cn[3] - (p[_DL + 3] + p[_DQ + 3] * abs(nu[3])) * nu[3] - g[3]
    f4 = F4 - cn[4] - (p[_DL + 4] + p[_DQ + 4] * abs(nu[4])) * nu[4] - g[4]
    f5 = F5 - cn[5] - (p[_DL + 5] + p[_DQ + 5] * abs(nu[5])) * nu[5] - g[5]
    for i in range(6):
        k = _MINV + 6 * i
        out[i] = (p[k] * f0 + p[k + 1] * f1 + p[k + 2] * f2 + p[k + 3] * f3
                  + p[k + 4] * f4 + p[k + 5] * f5)


@njit
def body_acceleration(q: Vec, nu: Vec, force: Vec, p: Vec) -> Vec:
    """``nu_dot = M^-1 (force - C(nu) nu - D(nu) nu - g(q))``, eq. (10);
    ``force = tau + delta``."""
    out = np.empty(6)
    body_acceleration_into(q, nu, force, p, out)
    return out


@njit
def kinematics(q: Vec, nu: Vec, out: Vec) -> None:
    """``r_dot = R(q) nu1`` and ``q_dot = 1/2 U(q) nu2 = 1/2 q (x) [0; nu2]``,
    eqs. (5)-(9), into ``out[0:3]`` and ``out[3:7]``."""
    e = rotation_entries(q)
    u, v, w = nu[0], nu[1], nu[2]
    out[0] = e[0] * u + e[1] * v + e[2] * w
    out[1] = e[3] * u + e[4] * v + e[5] * w
    out[2] = e[6] * u + e[7] * v + e[8] * w
    d = qmul(q[0], q[1], q[2], q[3], 0.0, nu[3], nu[4], nu[5])
    for i in range(4):
        out[3 + i] = 0.5 * d[i]


@njit
def plant_rhs(t: float, y: Vec, u: Vec, p: Vec, out: Vec) -> None:
    """Vehicle alone (13 states); ``u = [tau (6), delta (6)]`` held."""
    q = y[3:7]
    nu = y[7:13]
    kinematics(q, nu, out)
    _acceleration(q, nu, u[0] + u[6], u[1] + u[7], u[2] + u[8], u[3] + u[9], u[4] + u[10],
                  u[5] + u[11], p, out[7:13])


@njit
def actuator_rhs(t: float, y: Vec, u: Vec, p: Vec, out: Vec) -> None:
    """Actuator (18), ``tau_dot = H tau + cmd``, diagonal ``H = p``; ``u = cmd``."""
    for i in range(6):
        out[i] = p[i] * y[i] + u[i]


@njit
def disturbance_at(t: float, d: Vec, i: int) -> float:
    """``delta_i(t) = A_i (1 - cos(omega_i t))`` with ``d = [A (6), omega (6)]``."""
    return d[i] * (1.0 - np.cos(d[_OMEGA + i] * t))


@njit
def disturbance_derivatives(t: float, d: Vec, order: int, out: Vec) -> None:
    """Time derivatives of :func:`disturbance_at`: ``out[k-1, i] = d^k delta_i / dt^k``
    for ``k = 1..order``; ``d^k/dt^k (-A cos(w t)) = -A w^k cos(w t + k pi/2)``,
    written out by ``k mod 4`` so that each is one sine or cosine."""
    for i in range(6):
        a = d[i]
        w = d[_OMEGA + i]
        s = np.sin(w * t)
        c = np.cos(w * t)
        wk = 1.0
        for k in range(1, order + 1):
            wk *= w
            m = k % 4
            if m == 1:
                out[k - 1, i] = a * wk * s
            elif m == 2:
                out[k - 1, i] = a * wk * c
            elif m == 3:
                out[k - 1, i] = -a * wk * s
            else:
                out[k - 1, i] = -a * wk * c


@njit
def actuator_output_derivatives(tau: Vec, cmd: Vec, H: Vec, order: int, out: Vec) -> None:
    """Time derivatives of the actuator's output with ``cmd`` held, from (18):
    ``tau^(1) = H tau + cmd`` and ``tau^(k) = H tau^(k-1)`` for ``k >= 2``
    (``H`` diagonal); ``out[k-1, i]`` is ``tau_i^(k)`` for ``k = 1..order``."""
    for i in range(6):
        x = H[i] * tau[i] + cmd[i]
        if order >= 1:
            out[0, i] = x
        for k in range(2, order + 1):
            x = H[i] * x
            out[k - 1, i] = x


@njit
def disturbance(t: float, d: Vec) -> Vec:
    """The disturbance vector ``delta(t)`` (6), see :func:`disturbance_at`."""
    out = np.empty(6)
    for i in range(6):
        out[i] = disturbance_at(t, d, i)
    return out


@njit
def closed_rhs(t: float, y: Vec, u: Vec, p: Vec, out: Vec) -> None:
    """Vehicle and actuator integrated together (19 states), the monolithic
    model; ``u = cmd`` held, the disturbance evaluated at ``t``;
    ``p = [vehicle (92), H (6), disturbance (12)]``."""
    q = y[3:7]
    nu = y[7:13]
    tau = y[13:19]
    kinematics(q, nu, out)
    dist = p[_DIST:_NP_CLOSED]
    _acceleration(q, nu, tau[0] + disturbance_at(t, dist, 0), tau[1] + disturbance_at(t, dist, 1),
                  tau[2] + disturbance_at(t, dist, 2), tau[3] + disturbance_at(t, dist, 3),
                  tau[4] + disturbance_at(t, dist, 4), tau[5] + disturbance_at(t, dist, 5),
                  p[0:NV], out[7:13])
    for i in range(6):
        out[13 + i] = p[_H + i] * tau[i] + u[i]
