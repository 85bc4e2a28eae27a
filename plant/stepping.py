"""Compiled advance of the plant and the actuator over one communication step.

Used by the FMUs (and any master) that step the vehicle or the actuator
alone with inputs held over ``[t, t + h]``.  :class:`Stepper` owns the
tableau, the stage storage and the adaptive step so a caller only passes
state, inputs and parameters.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .jit import njit
from .dynamics import actuator_rhs, closed_rhs, plant_rhs
from .integrators import rk_adaptive, rk_fixed, tableau

Arr = NDArray[np.float64]

PLANT, ACTUATOR, CLOSED = 0, 1, 2


@njit
def advance(system, y, t, h, n_sub, u, p, adaptive, rtol, atol, A, B, C, E, err_exp,
            K, y_new, h_ad):
    """Advance ``system`` (PLANT, ACTUATOR or CLOSED) from ``t`` to ``t + h``
    in place on ``y``.  Fixed step: ``n_sub`` equal substeps; adaptive: error
    control, starting from the trial step ``h_ad[0]`` (updated).  Returns
    ``False`` if the state became non-finite."""
    if adaptive:
        if system == PLANT:
            h_ad[0], _, _ = rk_adaptive(plant_rhs, t, y, t + h, h_ad[0], rtol, atol, u, p,
                                        A, B, C, E, err_exp, K, y_new)
        elif system == ACTUATOR:
            h_ad[0], _, _ = rk_adaptive(actuator_rhs, t, y, t + h, h_ad[0], rtol, atol, u, p,
                                        A, B, C, E, err_exp, K, y_new)
        else:
            h_ad[0], _, _ = rk_adaptive(closed_rhs, t, y, t + h, h_ad[0], rtol, atol, u, p,
                                        A, B, C, E, err_exp, K, y_new)
    else:
        if system == PLANT:
            rk_fixed(plant_rhs, t, y, h, n_sub, u, p, A, B, C, K, y_new)
        elif system == ACTUATOR:
            rk_fixed(actuator_rhs, t, y, h, n_sub, u, p, A, B, C, K, y_new)
        else:
            rk_fixed(closed_rhs, t, y, h, n_sub, u, p, A, B, C, K, y_new)
    for i in range(y.shape[0]):
        if not np.isfinite(y[i]):
            return False
    return True


class Stepper:
    """Steps one system with a named integrator (see :data:`plant.integrators.TABLEAUS`).

    >>> s = Stepper(PLANT, 13, "dopri5", substeps=1)
    >>> ok = s.advance(y, t, h, u, p)
    """

    def __init__(self, system: int, n_states: int, integrator: str = "dopri5",
                 substeps: int = 1, rtol: float = 1e-10, atol: float = 1e-12) -> None:
        if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
            raise ValueError(f"substeps: must be an integer >= 1, got {substeps!r}")
        tab = tableau(integrator)
        self.system = int(system)
        self.tableau = tab
        self.substeps = int(substeps)
        self.rtol, self.atol = float(rtol), float(atol)
        self._E = tab.E if tab.E is not None else np.zeros(tab.n_stages)
        self._err_exp = 1.0 / (tab.error_order + 1) if tab.adaptive else 0.0
        self._K = np.zeros((tab.n_stages, n_states))
        self._y_new = np.zeros(n_states)
        self.h_adaptive = np.zeros(1)

    def advance(self, y: Arr, t: float, h: float, u: Arr, p: Arr) -> bool:
        """Advance ``y`` in place over ``[t, t + h]``; ``False`` if it became non-finite."""
        tab = self.tableau
        if self.h_adaptive[0] <= 0.0:
            self.h_adaptive[0] = h / self.substeps
        return advance(self.system, y, t, h, self.substeps, u, p, tab.adaptive, self.rtol,
                       self.atol, tab.A, tab.B, tab.C, self._E, self._err_exp, self._K,
                       self._y_new, self.h_adaptive)
