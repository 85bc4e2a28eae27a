"""Other sliding-mode laws on the sliding vector (48), for comparisons with
the 2-SM law (55) of :mod:`controller.smc`.

Both act on the force directly (``tau = law(sigma)``, no actuator
integrator in between), the textbook first-order designs:

- first-order SMC: ``tau = -K sign(sigma)``, componentwise; the sliding
  condition ``sigma_i sigma_dot_i < 0`` needs ``K`` to dominate the drift of
  (10); the force switches between ``+-K`` (chattering);
- boundary-layer SMC: ``tau = -K sat(sigma / phi)``, the switching replaced
  by a linear law inside ``|sigma_i| < phi``: continuous force, but the
  sliding accuracy is only ``O(phi)`` and a disturbance is rejected only up
  to ``phi |delta| / K``.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from plant.jit import njit

Vec = NDArray[np.float64]

TWISTING, FIRST_ORDER, BOUNDARY_LAYER = 0, 1, 2
LAWS = {"2sm": TWISTING, "first-order": FIRST_ORDER, "boundary-layer": BOUNDARY_LAYER}


@njit
def first_order_smc(sigma: Vec, K: Vec) -> Vec:
    """``tau_i = -K_i sign(sigma_i)`` (first-order sliding mode on (48))."""
    return -K * np.sign(sigma)


@njit
def saturation(x: Vec) -> Vec:
    """``sat(x) = x`` for ``|x| <= 1``, ``sign(x)`` outside, componentwise."""
    return np.minimum(1.0, np.maximum(-1.0, x))


@njit
def boundary_layer_smc(sigma: Vec, K: Vec, phi: float) -> Vec:
    """``tau_i = -K_i sat(sigma_i / phi)``: first-order SMC with a boundary
    layer of width ``phi`` (m/s, rad/s)."""
    return -K * saturation(sigma / phi)
