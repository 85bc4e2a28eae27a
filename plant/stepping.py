"""Compiled advance of the plant and the actuator over one communication step.

Used by the FMUs (and any master) that step the vehicle or the actuator
alone over ``[t, t + h]``, with the inputs held or, given their time
derivatives at ``t`` (FMI's input derivatives), as the Taylor polynomial
``u(t + s) = sum_k u^(k)(t) s^k / k!`` evaluated at every stage of every
substep.  :class:`Stepper` owns the tableau, the stage storage and the
adaptive step so a caller only passes state, inputs and parameters.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .jit import njit
from .dynamics import actuator_rhs, closed_rhs, plant_rhs
from numerics.integrators import rk_adaptive, rk_fixed, tableau

Arr = NDArray[np.float64]

PLANT, ACTUATOR, CLOSED = 0, 1, 2


#: what :func:`advance` returns
OK, NOT_FINITE, WORK_LIMIT = 0, 1, 2
#: the most integrator steps one communication step may take by default
#: (about 0.3 s of the plant's dopri5: a step that cannot finish ends soon)
MAX_SUBSTEPS = 100_000


@njit
def advance(system, y, t, h, n_sub, u, p, adaptive, rtol, atol, A, B, C, E, err_exp,
            K, y_new, h_ad, max_steps):
    """Advance ``system`` (PLANT, ACTUATOR or CLOSED) from ``t`` to ``t + h``
    in place on ``y``.  Fixed step: ``n_sub`` equal substeps; adaptive: error
    control, starting from the trial step ``h_ad[0]`` (updated), at most
    ``max_steps`` trial steps.  Returns OK, NOT_FINITE (the state became
    non-finite) or WORK_LIMIT (the adaptive solver did not reach ``t + h``)."""
    if adaptive:
        if system == PLANT:
            h_ad[0], acc, _ = rk_adaptive(plant_rhs, t, y, t + h, h_ad[0], rtol, atol, u, p,
                                          A, B, C, E, err_exp, K, y_new, max_steps)
        elif system == ACTUATOR:
            h_ad[0], acc, _ = rk_adaptive(actuator_rhs, t, y, t + h, h_ad[0], rtol, atol, u,
                                          p, A, B, C, E, err_exp, K, y_new, max_steps)
        else:
            h_ad[0], acc, _ = rk_adaptive(closed_rhs, t, y, t + h, h_ad[0], rtol, atol, u, p,
                                          A, B, C, E, err_exp, K, y_new, max_steps)
        if acc < 0:
            return WORK_LIMIT
    else:
        if system == PLANT:
            rk_fixed(plant_rhs, t, y, h, n_sub, u, p, A, B, C, K, y_new)
        elif system == ACTUATOR:
            rk_fixed(actuator_rhs, t, y, h, n_sub, u, p, A, B, C, K, y_new)
        else:
            rk_fixed(closed_rhs, t, y, h, n_sub, u, p, A, B, C, K, y_new)
    return OK if all_finite(y) else NOT_FINITE


@njit(inline=True)
def all_finite(y):
    """Whether every entry of the 1-D array ``y`` is finite."""
    for i in range(y.shape[0]):
        if not np.isfinite(y[i]):
            return False
    return True


@njit(inline=True)
def taylor_into(u0, du, order, s, out):
    """``out = u0 + sum_{k=1..order} du[k-1] s^k / k!`` (Horner's scheme)."""
    for j in range(u0.shape[0]):
        acc = du[order - 1, j]
        for k in range(order - 1, 0, -1):
            acc = du[k - 1, j] + s * acc / (k + 1)
        out[j] = u0[j] + s * acc


@njit(inline=True)
def plant_rhs_taylor(t, y, ud, p, out):
    """:func:`plant_rhs` with ``ud = (u0, du, order, t0, work)``: the inputs
    are the Taylor polynomial of ``u0`` and its derivatives ``du`` about ``t0``."""
    u0, du, order, t0, w = ud
    taylor_into(u0, du, order, t - t0, w)
    plant_rhs(t, y, w, p, out)


@njit(inline=True)
def actuator_rhs_taylor(t, y, ud, p, out):
    """:func:`actuator_rhs` with Taylor-polynomial inputs (see :func:`plant_rhs_taylor`)."""
    u0, du, order, t0, w = ud
    taylor_into(u0, du, order, t - t0, w)
    actuator_rhs(t, y, w, p, out)


@njit
def advance_taylor(system, y, t, h, n_sub, u, du, order, p, adaptive, rtol, atol, A, B, C, E,
                   err_exp, K, y_new, h_ad, work, max_steps):
    """:func:`advance` of PLANT or ACTUATOR with the inputs ``u`` and their
    first ``order`` time derivatives at ``t`` (``du[k-1]``, ``order >= 1``):
    every stage sees ``u`` at its own time; ``work`` (len ``u``) holds it."""
    ud = (u, du, order, t, work)
    if adaptive:
        if system == PLANT:
            h_ad[0], acc, _ = rk_adaptive(plant_rhs_taylor, t, y, t + h, h_ad[0], rtol, atol,
                                          ud, p, A, B, C, E, err_exp, K, y_new, max_steps)
        else:
            h_ad[0], acc, _ = rk_adaptive(actuator_rhs_taylor, t, y, t + h, h_ad[0], rtol,
                                          atol, ud, p, A, B, C, E, err_exp, K, y_new, max_steps)
        if acc < 0:
            return WORK_LIMIT
    else:
        if system == PLANT:
            rk_fixed(plant_rhs_taylor, t, y, h, n_sub, ud, p, A, B, C, K, y_new)
        else:
            rk_fixed(actuator_rhs_taylor, t, y, h, n_sub, ud, p, A, B, C, K, y_new)
    return OK if all_finite(y) else NOT_FINITE


class Stepper:
    """Steps one system with a named integrator (see :data:`numerics.integrators.TABLEAUS`).

    >>> s = Stepper(PLANT, 13, "dopri5", substeps=1)
    >>> ok = s.advance(y, t, h, u, p)
    """

    def __init__(self, system: int, n_states: int, integrator: str = "dopri5",
                 substeps: int = 1, rtol: float = 1e-10, atol: float = 1e-12,
                 max_substeps: int = MAX_SUBSTEPS) -> None:
        if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
            raise ValueError(f"substeps: must be an integer >= 1, got {substeps!r}")
        if not (isinstance(max_substeps, (int, np.integer)) and max_substeps >= 1):
            raise ValueError(f"max_substeps: must be an integer >= 1, got {max_substeps!r}")
        tab = tableau(integrator)
        if not tab.adaptive and substeps > max_substeps:
            raise ValueError(f"substeps: {substeps} is more than max_substeps = {max_substeps}, "
                             f"the most integrator steps one communication step may take; "
                             f"raise max_substeps if you mean it (a step of {substeps} "
                             f"substeps can run for minutes)")
        self.max_substeps = int(max_substeps)
        #: what the last :meth:`advance` gave (OK, NOT_FINITE or WORK_LIMIT)
        self.status = OK
        self.system = int(system)
        self.tableau = tab
        self.substeps = int(substeps)
        self.rtol, self.atol = float(rtol), float(atol)
        self._E = tab.E if tab.E is not None else np.zeros(tab.n_stages)
        self._err_exp = 1.0 / (tab.error_order + 1) if tab.adaptive else 0.0
        self._K = np.zeros((tab.n_stages, n_states))
        self._y_new = np.zeros(n_states)
        self.h_adaptive = np.zeros(1)
        self._work = np.zeros(0)

    def kernel_section(self, table, y: Arr, u: Arr, p: Arr, ctx: Arr, din: Arr, u0: int) -> None:
        """Write the step section of :func:`plant.ckernels.stepper_step` into
        ``table`` (a :class:`plant.ckernels.Table`): this stepper on ``y``
        with inputs ``u`` (``u[0]`` at column ``u0`` of the input
        derivatives ``din``), parameters ``p`` and the context ``ctx``."""
        tab = self.tableau
        table.int(self.system).int(self.substeps).int(tab.adaptive)
        table.vec(np.array([self.rtol, self.atol, self._err_exp, self.max_substeps])).vec(ctx)
        table.vec(y).vec(u).vec(p).mat(tab.A).vec(tab.B).vec(tab.C).vec(self._E)
        table.mat(self._K).vec(self._y_new).vec(self.h_adaptive)
        table.vec(np.zeros(y.shape[0])).vec(np.zeros(1)).mat(din).int(u0)
        table.vec(np.zeros(u.shape[0]))

    def advance(self, y: Arr, t: float, h: float, u: Arr, p: Arr, du: Arr | None = None,
                order: int = 0) -> bool:
        """Advance ``y`` in place over ``[t, t + h]``; ``False`` if it became
        non-finite or the adaptive solver took ``max_substeps`` steps without
        reaching ``t + h`` (:attr:`status` says which; ``y`` is then not to
        be used).  With ``order >= 1`` the inputs are ``u`` and their
        derivatives ``du[0..order-1]`` at ``t`` (a Taylor polynomial, PLANT
        and ACTUATOR only); ``order = 0`` holds ``u``."""
        tab = self.tableau
        if self.h_adaptive[0] <= 0.0:
            self.h_adaptive[0] = h / self.substeps
        if order > 0:
            if self.system == CLOSED:
                raise ValueError("input derivatives: the closed loop has no external inputs")
            if self._work.shape[0] != u.shape[0]:
                self._work = np.zeros(u.shape[0])
            self.status = advance_taylor(
                self.system, y, t, h, self.substeps, u, du, int(order), p, tab.adaptive,
                self.rtol, self.atol, tab.A, tab.B, tab.C, self._E, self._err_exp, self._K,
                self._y_new, self.h_adaptive, self._work, self.max_substeps)
        else:
            self.status = advance(self.system, y, t, h, self.substeps, u, p, tab.adaptive,
                                  self.rtol, self.atol, tab.A, tab.B, tab.C, self._E,
                                  self._err_exp, self._K, self._y_new, self.h_adaptive,
                                  self.max_substeps)
        return self.status == OK
