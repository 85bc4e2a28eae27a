"""The monolithic loop for the laws of :mod:`controller.laws`, which set the
force directly (no actuator).

The vehicle (13 states) is integrated, by the one loop of
:mod:`cosim.reference.monolithic`, with the force ``tau_k = law(sigma_k)``
held over ``[t_k, t_k+1)`` (ZOH) and the disturbance evaluated at the stage
times, as in :mod:`cosim.reference.monolithic`; the 2-SM law through the actuator is
:func:`cosim.reference.monolithic.simulate` itself (``law="2sm"`` delegates to it).
The result is a :class:`cosim.reference.monolithic.SimulationResult` whose ``tau`` and
``cmd`` are the held force.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from controller.laws import LAWS
from plant.dynamics import N_PLANT
from numerics.integrators import tableau
from plant.parameters import ParameterError

from .experiments import experiment
from .monolithic import SimulationResult, run_loop, simulate


def simulate_law(law: str = "2sm", exp: str = "TEST3", K: Any = 400.0, phi: float = 0.01,
                 overrides: Mapping[str, Any] | None = None, **kw: Any) -> SimulationResult:
    """Run ``exp`` with the control ``law`` (``"2sm"``, ``"first-order"``,
    ``"boundary-layer"``).  ``K`` (N, N m; a number or 6 values) and ``phi``
    (m/s, rad/s) are the gains of the direct-force laws; the integrator must
    be fixed-step."""
    if law not in LAWS:
        raise ParameterError(f"law: {law!r} is unknown (choose one of: {', '.join(LAWS)})")
    if law == "2sm":
        return simulate(exp, overrides, **kw)
    ex = experiment(exp, overrides, **kw)
    tab = tableau(ex.integrator)
    if tab.adaptive:
        raise ParameterError(f"integrator: {ex.integrator!r} is adaptive; the direct-force "
                             f"laws run with a fixed-step one (euler, heun, rk4, dopri5)")
    Kv = np.broadcast_to(np.asarray(K, float), (6,)).copy()
    if not np.all(Kv > 0):
        raise ParameterError(f"K: gains must be > 0, got {Kv.tolist()}")
    if not phi > 0:
        raise ParameterError(f"phi: boundary-layer width must be > 0, got {phi}")
    vehicle, factors = ex.plant_vehicle()
    p = np.concatenate([vehicle.packed(), ex.disturbance.packed()])
    y = np.zeros(N_PLANT)
    y[3] = 1.0
    rec, bad, _, _, wall = run_loop(y, ex, LAWS[law], p, Kv, phi)
    failure = None
    if bad >= 0:
        failure = (f"state became non-finite in step {bad} (t = {bad * ex.Ts:.6g} s); "
                   f"try a smaller Ts or lower gains")
    Y = rec["y"]
    return SimulationResult(
        experiment=ex, t=rec["t"], r=Y[:, 0:3], quat=Y[:, 3:7], nu=Y[:, 7:13], tau=rec["u"],
        cmd=rec["u"].copy(), sigma=rec["sigma"], e_r=rec["e_r"], eta_tilde=rec["eta_tilde"],
        r_d=rec["r_d"], q_d=rec["q_d"], wall_time=wall, vehicle=vehicle.as_dict(), perturbation=factors,
        stats={"steps": ex.n_steps, "integrator": ex.integrator, "substeps": ex.substeps,
               "law": law, "K": Kv.tolist(), "phi": phi},
        failure=failure,
    )
