"""The C kernels of :mod:`controller.ckernels`, compiled by numba (imported
only where numba compiles or loads them; see :mod:`plant.cfuncs`)."""
from __future__ import annotations

from plant.cfuncs import SIGNATURE, all_finite, vec
from plant.ckernels import REFRESH, STEP
from plant.jit import cfunc

from .smc import control_into
from .trajectory import trajectory


@cfunc(SIGNATURE)
def controller_refresh(t, h, table):
    """The 2-SM controller's outputs (48), (55), (76) from its inputs.
    Section (also the step's): ``[x, c, sigma_prev, has_prev (1), out, sigma]``."""
    x, i = vec(table, table[REFRESH])
    c, i = vec(table, i)
    sigma_prev, i = vec(table, i)
    has_prev, i = vec(table, i)
    out, i = vec(table, i)
    control_into(x, c, sigma_prev, has_prev[0] != 0.0, out)
    return 0


@cfunc(SIGNATURE)
def controller_step(t, h, table):
    """Keep ``sigma_k`` for the next sample's first difference (76)."""
    x, i = vec(table, table[STEP])
    _, i = vec(table, i)
    sigma_prev, i = vec(table, i)
    has_prev, i = vec(table, i)
    _, i = vec(table, i)
    sigma, i = vec(table, i)
    if not all_finite(x):
        return 1
    sigma_prev[:] = sigma
    has_prev[0] = 1.0
    return 0


@cfunc(SIGNATURE)
def trajectory_refresh(t, h, table):
    """``(r_d, r_d_dot, q_d, omega_d)`` at ``t``.  Section: ``[c, out (13)]``."""
    c, i = vec(table, table[REFRESH])
    out, i = vec(table, i)
    r_d, r_d_dot, q_d, omega_d = trajectory(t, c)
    out[0:3] = r_d
    out[3:6] = r_d_dot
    out[6:10] = q_d
    out[10:13] = omega_d
    return 0
