"""C-callable kernels of the plant, the actuator and the disturbance.

The FMUs' status shim calls these without Python (see ``fmus/fastpath.py``
for the table that points at them).  Each kernel is ``int32 kernel(double t,
double h, const int64 *table)``; ``table[STEP]``, ``table[REFRESH]``,
``table[DERIVATIVES]`` and ``table[RHS]`` are the offsets of the sections the
step, the refresh (outputs computed on read), the output derivatives and the
state derivatives (model exchange) kernel read, each a list of array
addresses with their shapes and integers.  0 is success; 1 declines
(the kernel changed nothing: the caller does the call in Python, which
reports why).  They call the compiled functions the Python slaves call, in
the same order, so both give bit-identical results.  Without numba they
are None.
"""
from __future__ import annotations

from typing import Any, List

import numpy as np

from .jit import HAVE_NUMBA, cfunc, njit

#: indices into a slave's context array: its time, whether its lazy outputs
#: (and output derivatives) are stale, whether the shim may serve calls, the
#: highest input-derivative order set for the next step, whether the output
#: derivatives are stale
TIME, STALE, ENABLED, ORDER, DSTALE = range(5)
N_CTX = 5
#: the sections of a table
STEP, REFRESH, DERIVATIVES, RHS = range(4)

class Table:
    """The argument table of a slave's kernels.

    ``table[0..3]`` are the offsets of the sections read by the step, the
    refresh, the output derivatives and the state derivatives kernel; each
    section lists what its kernel reads, in that order.  Arrays must stay
    alive and in place while the table is in use: the table keeps a
    reference to each.
    """

    def __init__(self) -> None:
        self.items: List[int] = [0, 0, 0, 0]
        self.keep: List[Any] = []

    def section(self, kind: int) -> "Table":
        """Start the section of ``kind`` (STEP, REFRESH, DERIVATIVES or RHS)."""
        self.items[kind] = len(self.items)
        return self

    def vec(self, a: np.ndarray) -> "Table":
        """A 1-D float64 array (a contiguous view into ``v`` is fine)."""
        if not (a.dtype == np.float64 and a.ndim == 1 and a.flags.c_contiguous):
            raise ValueError(f"Table.vec: needs a contiguous 1-D float64 array, got "
                             f"{a.dtype} of shape {a.shape}")
        self.items += [a.ctypes.data, a.shape[0]]
        self.keep.append(a)
        return self

    def mat(self, a: np.ndarray) -> "Table":
        """A 2-D C-contiguous float64 array."""
        if not (a.dtype == np.float64 and a.ndim == 2 and a.flags.c_contiguous):
            raise ValueError(f"Table.mat: needs a C-contiguous 2-D float64 array, got "
                             f"{a.dtype} of shape {a.shape}")
        self.items += [a.ctypes.data, a.shape[0], a.shape[1]]
        self.keep.append(a)
        return self

    def int(self, i: int) -> "Table":
        self.items.append(int(i))
        return self

    def array(self) -> np.ndarray:
        out = np.array(self.items, dtype=np.int64)
        self.keep.append(out)
        return out


noop = stepper_step = actuator_derivatives = disturbance_refresh = disturbance_derivative = None
state_derivatives = None

if HAVE_NUMBA:
    from numba import carray, types
    from numba.extending import intrinsic

    from .dynamics import (actuator_output_derivatives, actuator_rhs, disturbance,
                           disturbance_derivatives, plant_rhs)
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
