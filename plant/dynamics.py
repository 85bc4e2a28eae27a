"""AUV dynamics (10)-(17), actuator (18) and disturbance, as right-hand sides.

Every right-hand side has the signature ``fun(t, y, u, p, out)``: time, state,
inputs held over the step, packed parameters, and the derivative written into
``out``.  That is the form the integrators in :mod:`plant.integrators` step.

State layouts:
- plant (13): ``[r (3), q (4), nu (6)]``
- actuator (6): ``tau``
- vehicle with actuator (19): ``[r, q, nu, tau]``
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._jit import njit
from .quaternion import Rquat, Uquat, cross, skew

Vec = NDArray[np.float64]

# packed vehicle parameters, see parameters.VEHICLE_LAYOUT
_M, _MINV, _DL, _DQ, _RG, _RB, _W, _B = 0, 36, 72, 78, 84, 87, 90, 91
NV = 92  # vehicle parameter count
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
    R = Rquat(q)
    c = R[2, :].copy()  # R^T e3 is the third row of R
    m = W * rG - B * rB
    g = np.empty(6)
    g[0:3] = -(W - B) * c
    g[3:6] = cross(c, m)
    return g


@njit
def body_acceleration(q: Vec, nu: Vec, force: Vec, p: Vec) -> Vec:
    """``nu_dot = M^-1 (force - C(nu) nu - D(nu) nu - g(q))``, eq. (10);
    ``force = tau + delta``."""
    M = p[_M:_M + 36].reshape((6, 6))
    Minv = p[_MINV:_MINV + 36].reshape((6, 6))
    C = m2c(M, nu)
    rhs = force - matvec(C, nu) - damping(p[_DL:_DL + 6], p[_DQ:_DQ + 6], nu) * nu
    rhs -= gvect(p[_W], p[_B], p[_RG:_RG + 3], p[_RB:_RB + 3], q)
    return matvec(Minv, rhs)


@njit
def kinematics(q: Vec, nu: Vec, out: Vec) -> None:
    """``r_dot = R(q) nu1`` and ``q_dot = 1/2 U(q) nu2``, eqs. (5)-(9), into
    ``out[0:3]`` and ``out[3:7]``."""
    out[0:3] = matvec(Rquat(q), nu[0:3])
    out[3:7] = 0.5 * matvec(Uquat(q), nu[3:6])


@njit
def plant_rhs(t: float, y: Vec, u: Vec, p: Vec, out: Vec) -> None:
    """Vehicle alone (13 states); ``u = [tau (6), delta (6)]`` held."""
    q = y[3:7]
    nu = y[7:13]
    kinematics(q, nu, out)
    out[7:13] = body_acceleration(q, nu, u[0:6] + u[6:12], p)


@njit
def actuator_rhs(t: float, y: Vec, u: Vec, p: Vec, out: Vec) -> None:
    """Actuator (18), ``tau_dot = H tau + cmd``, diagonal ``H = p``; ``u = cmd``."""
    for i in range(6):
        out[i] = p[i] * y[i] + u[i]


@njit
def disturbance(t: float, d: Vec) -> Vec:
    """``delta_i(t) = A_i (1 - cos(omega_i t))`` with ``d = [A (6), omega (6)]``."""
    return d[0:6] * (1.0 - np.cos(d[6:12] * t))


@njit
def closed_rhs(t: float, y: Vec, u: Vec, p: Vec, out: Vec) -> None:
    """Vehicle and actuator integrated together (19 states), the monolithic
    model; ``u = cmd`` held, the disturbance evaluated at ``t``;
    ``p = [vehicle (92), H (6), disturbance (12)]``."""
    q = y[3:7]
    nu = y[7:13]
    tau = y[13:19]
    kinematics(q, nu, out)
    force = tau + disturbance(t, p[NV + 6:NV + 18])
    out[7:13] = body_acceleration(q, nu, force, p[0:NV])
    for i in range(6):
        out[13 + i] = p[NV + i] * tau[i] + u[i]
