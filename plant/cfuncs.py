"""The C kernels of :mod:`plant.ckernels`, compiled by numba.

Imported only where numba compiles or loads them: where the FMU's native
library of the same kernels is used (:mod:`plant.native`), numba is not
imported at all.  See :mod:`plant.ckernels` for the calling convention.
"""
from __future__ import annotations

import numpy as np
from numba import carray, types
from numba.extending import intrinsic

from .ckernels import DERIVATIVES, ORDER, REFRESH, RHS, STEP
from .dynamics import (actuator_output_derivatives, actuator_rhs, disturbance,
                       disturbance_derivatives, plant_rhs)
from .jit import cfunc, njit
from .stepping import PLANT, advance, advance_taylor, all_finite


@intrinsic
def _f64(typingctx, address):
    """The int64 ``address`` as a ``double *``."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@njit(inline=True)
def vec(table, i):
    """The 1-D array at ``table[i]`` (address, length) and the next index."""
    return carray(_f64(table[i]), (table[i + 1],)), i + 2


@njit(inline=True)
def mat(table, i):
    """The 2-D array at ``table[i]`` (address, rows, columns) and the next index."""
    return carray(_f64(table[i]), (table[i + 1], table[i + 2])), i + 3


SIGNATURE = types.int32(types.float64, types.float64, types.CPointer(types.int64))


@cfunc(SIGNATURE)
def noop(t, h, table):
    """The step of a source whose outputs are a function of time."""
    return 0


@cfunc(SIGNATURE)
def stepper_step(t, h, table):
    """:meth:`plant.stepping.Stepper.advance` of the plant or the actuator.

    Section: ``[system, n_sub, adaptive, floats (rtol, atol, err_exp,
    max_substeps), ctx,
    y, u, p, A, B, C, E, K, y_new, h_ad, y_backup, h_backup, din, u0,
    work]`` (``din`` the input derivatives ``[order][n]``, ``u0`` the
    value reference of ``u[0]``).  Refuses (1) when an input or an input
    derivative is not finite, the state becomes non-finite or the
    adaptive solver takes ``max_substeps`` steps without reaching
    ``t + h``, leaving the state as it was."""
    i = table[STEP]
    system, n_sub, adaptive = table[i], table[i + 1], table[i + 2] != 0
    fl, i = vec(table, i + 3)
    ctx, i = vec(table, i)
    y, i = vec(table, i)
    u, i = vec(table, i)
    p, i = vec(table, i)
    A, i = mat(table, i)
    B, i = vec(table, i)
    C, i = vec(table, i)
    E, i = vec(table, i)
    K, i = mat(table, i)
    y_new, i = vec(table, i)
    h_ad, i = vec(table, i)
    y_backup, i = vec(table, i)
    h_backup, i = vec(table, i)
    din, i = mat(table, i)
    u0 = table[i]
    work, i = vec(table, i + 1)
    if not all_finite(u):
        return 1
    order = int(ctx[ORDER])
    du = din[:, u0:u0 + u.shape[0]]
    for k in range(order):
        if not all_finite(du[k]):
            return 1
    y_backup[:] = y
    h_backup[:] = h_ad
    if h_ad[0] <= 0.0:
        h_ad[0] = h / n_sub
    max_steps = np.int64(fl[3])
    if order > 0:
        status = advance_taylor(system, y, t, h, n_sub, u, du, order, p, adaptive, fl[0],
                                fl[1], A, B, C, E, fl[2], K, y_new, h_ad, work, max_steps)
    else:
        status = advance(system, y, t, h, n_sub, u, p, adaptive, fl[0], fl[1], A, B, C, E,
                         fl[2], K, y_new, h_ad, max_steps)
    if status != 0:
        y[:] = y_backup
        h_ad[:] = h_backup
        return 1
    return 0


@cfunc(SIGNATURE)
def actuator_derivatives(t, h, table):
    """Output derivatives of the actuator (18) with ``cmd`` held.
    Section: ``[tau, cmd, H, dout, tau0, order]``."""
    tau, i = vec(table, table[DERIVATIVES])
    cmd, i = vec(table, i)
    H, i = vec(table, i)
    dout, i = mat(table, i)
    tau0, order = table[i], table[i + 1]
    actuator_output_derivatives(tau, cmd, H, order, dout[:, tau0:tau0 + 6])
    return 0


@cfunc(SIGNATURE)
def disturbance_refresh(t, h, table):
    """``delta(t)``.  Section: ``[d, delta]``."""
    d, i = vec(table, table[REFRESH])
    delta, i = vec(table, i)
    delta[:] = disturbance(t, d)
    return 0


@cfunc(SIGNATURE)
def disturbance_derivative(t, h, table):
    """Time derivatives of ``delta`` at ``t``.  Section: ``[d, dout, delta0, order]``."""
    d, i = vec(table, table[DERIVATIVES])
    dout, i = mat(table, i)
    delta0, order = table[i], table[i + 1]
    disturbance_derivatives(t, d, order, dout[:, delta0:delta0 + 6])
    return 0


@cfunc(SIGNATURE)
def state_derivatives(t, h, table):
    """The right-hand side the steppers integrate, at ``t``, for model
    exchange: :func:`plant.dynamics.plant_rhs` or
    :func:`plant.dynamics.actuator_rhs` of the state ``y`` and the inputs
    ``u`` as they stand.  Section: ``[system, y, u, p, out]``.  Declines
    (1, ``out`` unchanged) when a state or an input is not finite."""
    i = table[RHS]
    system = table[i]
    y, i = vec(table, i + 1)
    u, i = vec(table, i)
    p, i = vec(table, i)
    out, i = vec(table, i)
    if not (all_finite(y) and all_finite(u)):
        return 1
    if system == PLANT:
        plant_rhs(t, y, u, p, out)
    else:
        actuator_rhs(t, y, u, p, out)
    return 0
