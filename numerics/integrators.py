"""Explicit Runge-Kutta integrators as data, driven by one stepper.

In the manner of SciPy's ``scipy/integrate/_ivp/rk.py``: a method is its
Butcher tableau (``A``, ``B``, ``C`` and, for an embedded pair, the error
weights ``E``); :func:`rk_step` does the arithmetic for all of them.  The
right-hand side has the signature ``fun(t, y, u, p, out)`` of
:mod:`plant.dynamics`.

``rk_step``, ``rk_fixed`` and ``rk_adaptive`` are inlined into compiled
callers (:func:`.compiled.inline`: they take a compiled right-hand side and
the callers stay cacheable) and, as ``py_func(rk_step)``, step any Python
callable (the master's model-exchange FMUs; its compiled loop runs the same
arithmetic in C, ``cosim/master/native/me.c``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .compiled import inline

Vec = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Tableau:
    """Butcher tableau of an explicit Runge-Kutta method."""

    name: str
    order: int
    A: Vec
    B: Vec
    C: Vec
    E: Vec | None = None  # B - B_hat of the embedded lower-order solution
    error_order: int = 0  # order of the embedded solution

    @property
    def n_stages(self) -> int:
        return len(self.B)

    @property
    def adaptive(self) -> bool:
        return self.E is not None


def _t(name, order, A, B, C, E=None, error_order=0) -> Tableau:
    return Tableau(
        name, order, np.array(A, float), np.array(B, float), np.array(C, float),
        None if E is None else np.array(E, float), error_order,
    )


EULER = _t("euler", 1, [[0.0]], [1.0], [0.0])
HEUN = _t("heun", 2, [[0, 0], [1, 0]], [0.5, 0.5], [0, 1])
RK4 = _t(
    "rk4", 4,
    [[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
    [1 / 6, 1 / 3, 1 / 3, 1 / 6], [0, 0.5, 0.5, 1],
)
_DP_A = [
    [0, 0, 0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0, 0],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0],
]
_DP_B = [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0]
_DP_C = [0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1, 1]
_DP_BHAT = [5179 / 57600, 0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40]
#: Dormand-Prince 5th-order solution used with a fixed step: Simulink's ode5
#: (6 stages: the 7th stage of the pair only serves the error estimate).
DOPRI5 = _t("dopri5", 5, [r[:6] for r in _DP_A[:6]], _DP_B[:6], _DP_C[:6])
#: Dormand-Prince 5(4) with error control, for reference solutions.
DOPRI54 = _t(
    "adaptive", 5, _DP_A, _DP_B, _DP_C,
    E=np.array(_DP_B) - np.array(_DP_BHAT), error_order=4,
)

TABLEAUS: dict[str, Tableau] = {m.name: m for m in (EULER, HEUN, RK4, DOPRI5, DOPRI54)}
FIXED_STEP = ("euler", "heun", "rk4", "dopri5")


def tableau(name: str) -> Tableau:
    """The method called ``name`` (one of :data:`TABLEAUS`)."""
    try:
        return TABLEAUS[name]
    except KeyError:
        raise ValueError(
            f"integrator {name!r} is unknown (choose one of: {', '.join(TABLEAUS)})"
        ) from None


@inline
def rk_step(fun, t, y, h, u, p, A, B, C, K, y_new):
    """One explicit Runge-Kutta step of size ``h`` from ``(t, y)``.

    Stage derivatives go into the preallocated ``K`` (``n_stages x n``), the
    solution ``y + h sum_i B_i K_i`` into ``y_new``.
    """
    n = y.shape[0]
    s = B.shape[0]
    for i in range(s):
        for j in range(n):
            acc = 0.0
            for m in range(i):
                acc += A[i, m] * K[m, j]
            y_new[j] = y[j] + h * acc
        fun(t + C[i] * h, y_new, u, p, K[i])
    for j in range(n):
        acc = 0.0
        for i in range(s):
            acc += B[i] * K[i, j]
        y_new[j] = y[j] + h * acc


@inline
def rk_fixed(fun, t, y, h, n_sub, u, p, A, B, C, K, y_new):
    """``n_sub`` equal steps over ``[t, t + h]``, in place on ``y``."""
    hs = h / n_sub
    for k in range(n_sub):
        rk_step(fun, t + k * hs, y, hs, u, p, A, B, C, K, y_new)
        y[:] = y_new


@inline
def rk_adaptive(fun, t, y, t_end, h, rtol, atol, u, p, A, B, C, E, err_exp, K, y_new,
                max_steps=2**62):
    """Integrate from ``t`` to ``t_end`` in place on ``y`` with error control
    (embedded pair, error weights ``E``); ``h`` is the first trial step.
    Returns ``(h_next, n_accepted, n_rejected)``; ``n_accepted = -1`` when
    ``max_steps`` trial steps did not reach ``t_end`` (``y`` is then part of
    the way: a tolerance that asks more than floating point gives)."""
    n = y.shape[0]
    s = B.shape[0]
    n_acc = 0
    n_rej = 0
    h_min = 1e-14 * max(1.0, abs(t_end))
    while t < t_end:
        if n_acc + n_rej >= max_steps:
            return h, -1, n_rej
        if t + h > t_end:
            h = t_end - t
        rk_step(fun, t, y, h, u, p, A, B, C, K, y_new)
        err = 0.0
        for j in range(n):
            e = 0.0
            for i in range(s):
                e += E[i] * K[i, j]
            sc = atol + rtol * max(abs(y[j]), abs(y_new[j]))
            err += (h * e / sc) ** 2
        err = np.sqrt(err / n)
        if err <= 1.0 or h <= h_min:
            t += h
            y[:] = y_new
            n_acc += 1
            fac = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** (-err_exp))
        else:
            n_rej += 1
            fac = max(0.2, 0.9 * err ** (-err_exp))
        h = max(h * fac, h_min)
    return h, n_acc, n_rej
