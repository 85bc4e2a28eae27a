"""The monolithic loop for the laws of :mod:`controller.laws`, which set the
force directly (no actuator).

The vehicle (13 states) is integrated with the force ``tau_k = law(sigma_k)``
held over ``[t_k, t_k+1)`` (ZOH) and the disturbance evaluated at the stage
times, as in :mod:`cosim.reference.monolithic`; the 2-SM law through the actuator is
:func:`cosim.reference.monolithic.simulate` itself (``law="2sm"`` delegates to it).
The result is a :class:`cosim.reference.monolithic.SimulationResult` whose ``tau`` and
``cmd`` are the held force.
"""
from __future__ import annotations

import time
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from controller.laws import BOUNDARY_LAYER, FIRST_ORDER, LAWS, boundary_layer_smc, first_order_smc
from controller.smc import sliding_vector
from controller.trajectory import trajectory
from plant.jit import njit
from plant.dynamics import N_PLANT, NV, body_acceleration, disturbance, kinematics
from plant.integrators import rk_fixed, tableau
from plant.parameters import ParameterError

from .experiments import experiment
from .monolithic import SimulationResult, simulate

Arr = NDArray[np.float64]


@njit
def forced_rhs(t: float, y: Arr, u: Arr, p: Arr, out: Arr) -> None:
    """Vehicle (10) with the held force ``u = tau`` plus the disturbance at
    ``t``; ``p = [vehicle (92), disturbance (12)]``."""
    q = y[3:7]
    nu = y[7:13]
    kinematics(q, nu, out)
    out[7:13] = body_acceleration(q, nu, u + disturbance(t, p[NV:NV + 12]), p[0:NV])


@njit
def _direct_loop(y, Ts, n_steps, n_sub, law, K, phi, A, B, C, p, c, traj, rec_every,
                 T, Y, TAU, SIG, ER, ETA, RD, QD):
    """``n_steps`` samples of a direct-force law from state ``y`` (in place);
    returns ``(samples recorded, first non-finite step or -1)``."""
    n = y.shape[0]
    Kst = np.zeros((B.shape[0], n))
    y_new = np.empty(n)
    j = 0
    for k in range(n_steps + 1):
        t = k * Ts
        r_d, r_d_dot, q_d, omega_d = trajectory(t, traj)
        sigma, e_r, eta_t = sliding_vector(
            y[0:3], y[3:7], y[7:13], r_d, r_d_dot, q_d, omega_d, c
        )
        if law == FIRST_ORDER:
            tau = first_order_smc(sigma, K)
        else:
            tau = boundary_layer_smc(sigma, K, phi)
        if k % rec_every == 0 or k == n_steps:
            T[j] = t
            Y[j] = y
            TAU[j] = tau
            SIG[j] = sigma
            ER[j] = e_r
            ETA[j] = eta_t
            RD[j] = r_d
            QD[j] = q_d
            j += 1
        if k == n_steps:
            break
        rk_fixed(forced_rhs, t, y, Ts, n_sub, tau, p, A, B, C, Kst, y_new)
        for i in range(n):
            if not np.isfinite(y[i]):
                return j, k
    return j, -1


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
    c = ex.controller.packed()
    traj = ex.trajectory.packed()
    n_rec = ex.n_steps // ex.record_every + 2
    T, Y = np.zeros(n_rec), np.zeros((n_rec, N_PLANT))
    TAU, SIG = np.zeros((n_rec, 6)), np.zeros((n_rec, 6))
    ER, ETA = np.zeros((n_rec, 3)), np.zeros(n_rec)
    RD, QD = np.zeros((n_rec, 3)), np.zeros((n_rec, 4))
    y = np.zeros(N_PLANT)
    y[3] = 1.0
    code = LAWS[law]
    args = (tab.A, tab.B, tab.C, p, c, traj)
    _direct_loop(y.copy(), ex.Ts, 0, ex.substeps, code, Kv, phi, *args, 1,
                 T, Y, TAU, SIG, ER, ETA, RD, QD)
    t0 = time.perf_counter()
    j, bad = _direct_loop(y, ex.Ts, ex.n_steps, ex.substeps, code, Kv, phi, *args,
                          ex.record_every, T, Y, TAU, SIG, ER, ETA, RD, QD)
    wall = time.perf_counter() - t0
    failure = None
    if bad >= 0:
        failure = (f"state became non-finite in step {bad} (t = {bad * ex.Ts:.6g} s); "
                   f"try a smaller Ts or lower gains")
    Y = Y[:j]
    return SimulationResult(
        experiment=ex, t=T[:j], r=Y[:, 0:3], quat=Y[:, 3:7], nu=Y[:, 7:13], tau=TAU[:j],
        cmd=TAU[:j].copy(), sigma=SIG[:j], e_r=ER[:j], eta_tilde=ETA[:j], r_d=RD[:j],
        q_d=QD[:j], wall_time=wall, vehicle=vehicle.as_dict(), perturbation=factors,
        stats={"steps": ex.n_steps, "integrator": ex.integrator, "substeps": ex.substeps,
               "law": law, "K": Kv.tolist(), "phi": phi},
        failure=failure,
    )
