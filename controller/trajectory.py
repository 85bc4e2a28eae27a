"""Reference trajectories of the TESTs: desired position and attitude.

``trajectory(t, c)`` evaluates a packed :class:`TrajectoryParameters` ``c`` and
returns ``r_d, r_d_dot, q_d, omega_d``; for a fixed axis ``n_d``,
``q_d = [cos(theta_d/2), n_d sin(theta_d/2)]`` (20) and
``omega_d = 2 vec(conj(q_d) (x) q_d_dot) = theta_d_dot n_d`` (24).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from plant.jit import njit
from plant.quaternion import quat_from_axis_angle

from .parameters import TRAJECTORY_LAYOUT

Vec = NDArray[np.float64]

CONSTANT, PROFILE_A, PROFILE_B = 0, 1, 2
# offsets in the packed trajectory parameters (compile-time constants for numba)
_PROFILE, _AXIS, _THETA, _R, _T = (TRAJECTORY_LAYOUT[f] for f in ("profile", "axis", "theta", "r", "T"))


@njit
def smooth_step(x: float) -> tuple[float, float]:
    """``s(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7`` on ``[0, 1]`` (held outside)
    and its derivative ``s'(x) = 140 x^3 (1 - x)^3``."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    x2 = x * x
    x4 = x2 * x2
    s = x4 * (35.0 - 84.0 * x + 70.0 * x2 - 20.0 * x2 * x)
    ds = 140.0 * x2 * x * (1.0 - x) ** 3
    return s, ds


@njit
def trajectory(t: float, c: Vec) -> tuple[Vec, Vec, Vec, Vec]:
    """``(r_d, r_d_dot, q_d, omega_d)`` at time ``t``; ``c`` is packed
    ``[profile, axis (3), theta, r (3), T]``."""
    profile = int(c[_PROFILE])
    n = c[_AXIS:_AXIS + 3]
    theta = c[_THETA]
    r = c[_R:_R + 3]
    if profile == CONSTANT:
        s, ds = 1.0, 0.0
    elif profile == PROFILE_A:
        T = c[_T]
        s, ds = smooth_step(t / T)
        ds = ds / T
    else:
        s, ds = t, 1.0
    r_d = r * s
    r_d_dot = r * ds
    q_d = quat_from_axis_angle(n, theta * s)
    omega_d = n * (theta * ds)
    return r_d, r_d_dot, q_d, omega_d
