"""The monolithic reference: plant, actuator and controller in one loop, no FMI.

The vehicle and the actuator (19 states) are integrated together, as the
paper's Simulink model did; the controller is sampled every ``Ts`` and its
``cmd`` held over ``[t_k, t_k+1)`` (ZOH); the disturbance is evaluated at the
integrator's stage times.  The whole loop is one compiled kernel; it is the
accuracy and speed reference for every co-simulation.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from controller.references import attitude_error_angle
from controller.laws import FIRST_ORDER, TWISTING, boundary_layer_smc, first_order_smc
from controller.parameters import CONTROLLER_LAYOUT
from controller.smc import sliding_vector, twisting_law
from controller.trajectory import trajectory
from plant.jit import njit
from plant.dynamics import NV, body_acceleration, closed_rhs, disturbance, kinematics
from numerics.integrators import rk_adaptive, rk_fixed, tableau
from plant.parameters import DISTURBANCE_LAYOUT
from plant.quaternion import euler_from_quat

from .experiments import Experiment, experiment

Arr = NDArray[np.float64]

# offsets of the 2-SM gains in the packed controller parameters (numba constants)
_A, _B = CONTROLLER_LAYOUT["a"], CONTROLLER_LAYOUT["b"]
# the disturbance's place in the parameters of a law that sets the force directly
_DIST, _DIST_END = NV, NV + DISTURBANCE_LAYOUT.size


@njit
def forced_rhs(t: float, y: Arr, u: Arr, p: Arr, out: Arr) -> None:
    """Vehicle (10) with the held force ``u = tau`` plus the disturbance at
    ``t``; ``p = [vehicle, disturbance]`` (a law that sets the force directly)."""
    q = y[3:7]
    nu = y[7:13]
    kinematics(q, nu, out)
    out[7:13] = body_acceleration(q, nu, u + disturbance(t, p[_DIST:_DIST_END]), p[0:NV])


@njit
def _law_output(law, k, sigma, sigma_prev, c, gains, phi):
    """The law's output at sample ``k`` (the 2-SM law keeps ``sigma_prev``,
    with ``sigma_{-1} := sigma_0``)."""
    if law == TWISTING:
        if k == 0:
            sigma_prev[:] = sigma
        u = twisting_law(sigma, sigma_prev, c[_A], c[_B])
        sigma_prev[:] = sigma
        return u
    if law == FIRST_ORDER:
        return first_order_smc(sigma, gains)
    return boundary_layer_smc(sigma, gains, phi)


@njit
def _loop(y, t0, Ts, n_steps, n_sub, law, gains, phi, adaptive, rtol, atol, A, B, C, E,
          err_exp, p, c, traj, rec_every, T, Y, U, SIG, ER, ETA, RD, QD):
    """Run ``n_steps`` controller samples from state ``y`` (modified in place),
    recording every ``rec_every``-th sample into the preallocated arrays.

    ``law`` is one of :data:`controller.laws.LAWS`: ``TWISTING`` is the 2-SM
    law (55)/(76), whose output ``cmd`` drives the actuator (vehicle and
    actuator integrated together, 19 states, fixed-step or adaptive); the
    others set the force ``tau = law(sigma)`` directly (13 states, gains
    ``gains`` and ``phi``, fixed step).  The law's output is held over
    ``[t_k, t_k+1)`` and recorded in ``U``.  Returns ``(samples recorded,
    first non-finite step or -1, accepted steps, rejected steps)``."""
    n = y.shape[0]
    K = np.zeros((B.shape[0], n))
    y_new = np.empty(n)
    sigma_prev = np.zeros(6)
    h = Ts / n_sub
    j = 0
    n_acc = 0
    n_rej = 0
    for k in range(n_steps + 1):
        t = t0 + k * Ts
        r_d, r_d_dot, q_d, omega_d = trajectory(t, traj)
        sigma, e_r, eta_t = sliding_vector(
            y[0:3], y[3:7], y[7:13], r_d, r_d_dot, q_d, omega_d, c
        )
        u = _law_output(law, k, sigma, sigma_prev, c, gains, phi)
        if k % rec_every == 0 or k == n_steps:
            T[j], Y[j], U[j], SIG[j], ER[j], ETA[j], RD[j], QD[j] = (t, y, u, sigma, e_r, eta_t,
                                                                     r_d, q_d)
            j += 1
        if k == n_steps:
            break
        if law != TWISTING:
            rk_fixed(forced_rhs, t, y, Ts, n_sub, u, p, A, B, C, K, y_new)
            n_acc += n_sub
        elif adaptive:
            h, a_, r_ = rk_adaptive(closed_rhs, t, y, t + Ts, h, rtol, atol, u, p,
                                    A, B, C, E, err_exp, K, y_new)
            n_acc += a_
            n_rej += r_
        else:
            rk_fixed(closed_rhs, t, y, Ts, n_sub, u, p, A, B, C, K, y_new)
            n_acc += n_sub
        for i in range(n):
            if not np.isfinite(y[i]):
                return j, k, n_acc, n_rej
    return j, -1, n_acc, n_rej


def run_loop(y: Arr, ex: Experiment, law: int, p: Arr, gains: Arr | None = None,
             phi: float = 1.0) -> tuple[dict[str, Arr], int, int, int, float]:
    """:func:`_loop` over the experiment ``ex`` from ``y`` (in place): the
    recorded arrays, the first non-finite step (or -1), accepted and
    rejected steps, and the wall time of the loop alone."""
    tab = tableau(ex.integrator)
    c = ex.controller.packed()
    traj = ex.trajectory.packed()
    n_rec = ex.n_steps // ex.record_every + 2
    rec = {"t": np.zeros(n_rec), "y": np.zeros((n_rec, y.shape[0])), "u": np.zeros((n_rec, 6)),
           "sigma": np.zeros((n_rec, 6)), "e_r": np.zeros((n_rec, 3)),
           "eta_tilde": np.zeros(n_rec), "r_d": np.zeros((n_rec, 3)), "q_d": np.zeros((n_rec, 4))}
    E = tab.E if tab.E is not None else np.zeros(tab.n_stages)
    err_exp = 1.0 / (tab.error_order + 1) if tab.adaptive else 0.0
    g = np.zeros(6) if gains is None else gains
    args = (law, g, phi, tab.adaptive, ex.rtol, ex.atol, tab.A, tab.B, tab.C, E, err_exp,
            p, c, traj)
    # a zero-length call first, so that the wall time excludes loading the kernel
    _loop(y.copy(), 0.0, ex.Ts, 0, ex.substeps, *args, 1, *rec.values())
    t0 = time.perf_counter()
    j, bad, n_acc, n_rej = _loop(y, 0.0, ex.Ts, ex.n_steps, ex.substeps, *args,
                                 ex.record_every, *rec.values())
    wall = time.perf_counter() - t0
    return {k: v[:j] for k, v in rec.items()}, bad, n_acc, n_rej, wall


@dataclass(eq=False)
class SimulationResult:
    """Time series of one closed-loop run (rows are the recorded samples
    ``t_k``; ``cmd`` is the value held over ``[t_k, t_k+1)``)."""

    experiment: Experiment
    t: Arr
    r: Arr  # position (m), (n, 3)
    quat: Arr  # attitude quaternion, (n, 4)
    nu: Arr  # body velocity (m/s, rad/s), (n, 6)
    tau: Arr  # actuator force/torque (N, N m), (n, 6)
    cmd: Arr  # controller output (N/s, N m/s), (n, 6)
    sigma: Arr  # sliding vector, (n, 6)
    e_r: Arr  # position error r - r_d (m), (n, 3)
    eta_tilde: Arr  # scalar part of the attitude error quaternion, (n,)
    r_d: Arr
    q_d: Arr
    wall_time: float = 0.0
    vehicle: dict[str, Any] = field(default_factory=dict)  # parameters simulated
    perturbation: dict[str, Any] | None = None  # TEST 4 factors
    stats: dict[str, Any] = field(default_factory=dict)
    failure: str | None = None  # why the run stopped early, if it did

    @property
    def euler(self) -> Arr:
        """Roll, pitch, yaw (rad), zyx convention, (n, 3)."""
        return euler_from_quat(self.quat)

    @property
    def attitude_error(self) -> Arr:
        """Attitude error angle ``2 acos|eta~|`` (rad)."""
        return attitude_error_angle(self.eta_tilde)

    @property
    def delta(self) -> Arr:
        """The disturbance at the recorded times, (n, 6)."""
        d = self.experiment.disturbance.packed()
        return np.array([disturbance(float(t), d) for t in self.t]).reshape(-1, 6)

    def window(self, t_from: float, t_to: float | None = None) -> NDArray[np.bool_]:
        t_to = self.t[-1] if t_to is None else t_to
        return (self.t >= t_from - 1e-12) & (self.t <= t_to + 1e-12)

    def summary(self, steady_from: float = 10.0) -> dict[str, Any]:
        """Headline figures: steady-state position and attitude errors."""
        w = self.window(steady_from)
        steady = w.any()
        return {
            "name": self.experiment.name,
            "seed": self.experiment.seed,
            "t_end": float(self.t[-1]),
            "steady_from": steady_from,
            "steady_position_error_max":
                float(np.max(np.abs(self.e_r[w]))) if steady else None,
            "steady_position_error_norm_max":
                float(np.max(np.linalg.norm(self.e_r[w], axis=1))) if steady else None,
            "steady_one_minus_abs_eta_max":
                float(np.max(1 - np.abs(self.eta_tilde[w]))) if steady else None,
            "final_attitude_error_rad": float(self.attitude_error[-1]),
            "wall_time_s": self.wall_time,
            "failure": self.failure,
        }

    def arrays(self) -> dict[str, Arr]:
        return {
            "t": self.t, "r": self.r, "quat": self.quat, "nu": self.nu, "tau": self.tau,
            "cmd": self.cmd, "sigma": self.sigma, "e_r": self.e_r,
            "eta_tilde": self.eta_tilde, "r_d": self.r_d, "q_d": self.q_d,
        }

    def metadata(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment.as_dict(), "vehicle": self.vehicle,
            "perturbation": self.perturbation, "stats": self.stats,
            "wall_time_s": self.wall_time, "failure": self.failure,
        }

    def table(self) -> tuple[list[str], Arr]:
        """The arrays as one table: column names (``t``, ``r[1]``, ...) and rows."""
        cols, names = [], []
        for k, v in self.arrays().items():
            v2 = v.reshape(len(self.t), -1)
            cols.append(v2)
            names += ([k] if v2.shape[1] == 1 and v.ndim == 1
                      else [f"{k}[{i + 1}]" for i in range(v2.shape[1])])
        return names, np.hstack(cols)

    def save(self, out_dir: str | Path,
             write_csv: Callable[[Path, list[str], Arr], Any] | None = None) -> dict[str, Path]:
        """Write ``result.npz`` (arrays and metadata JSON), ``result.csv`` and
        ``summary.json`` into ``out_dir``.

        The CSV holds :meth:`table`, each value ``%.12g`` as a co-simulation's
        recorder writes it; ``write_csv(path, names, rows)`` writes it (the
        command line passes the recorder's compiled formatter,
        :func:`cosim.master.native.csvtext.write_csv`), else numpy's ``savetxt``
        writes the same bytes, some ten times slower.  The ``.npz`` is not
        compressed: compressing takes longer than the run."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        npz = out / "result.npz"
        np.savez(npz, metadata=json.dumps(self.metadata()), **self.arrays())
        names, rows = self.table()
        csv = out / "result.csv"
        if write_csv is None:
            np.savetxt(csv, rows, delimiter=",", header=",".join(names), comments="",
                       fmt="%.12g")
        else:
            write_csv(csv, names, rows)
        summ = out / "summary.json"
        summ.write_text(json.dumps({**self.summary(), "metadata": self.metadata()}, indent=2))
        return {"npz": npz, "csv": csv, "summary": summ}


def initial_state() -> Arr:
    """At rest at the origin, level: ``r = 0, q = [1,0,0,0], nu = 0, tau = 0``."""
    y = np.zeros(19)
    y[3] = 1.0
    return y


def simulate(exp: str | Experiment = "TEST3", overrides: Mapping[str, Any] | None = None,
             **kw: Any) -> SimulationResult:
    """Run the monolithic reference for a TEST name (or an Experiment) with
    overrides (see :func:`cosim.reference.experiments.experiment`)."""
    ex = experiment(exp, overrides, **kw)
    vehicle, factors = ex.plant_vehicle()
    p = np.concatenate([vehicle.packed(), ex.actuator.packed(), ex.disturbance.packed()])
    rec, bad, n_acc, n_rej, wall = run_loop(initial_state(), ex, TWISTING, p)
    failure = None
    if bad >= 0:
        failure = (f"state became non-finite in step {bad} (t = {bad * ex.Ts:.6g} s); "
                   f"try a smaller Ts or more substeps")
    Y = rec["y"]
    return SimulationResult(
        experiment=ex, t=rec["t"], r=Y[:, 0:3], quat=Y[:, 3:7], nu=Y[:, 7:13], tau=Y[:, 13:19],
        cmd=rec["u"], sigma=rec["sigma"], e_r=rec["e_r"], eta_tilde=rec["eta_tilde"],
        r_d=rec["r_d"], q_d=rec["q_d"],
        wall_time=wall, vehicle=vehicle.as_dict(), perturbation=factors,
        stats={"steps": ex.n_steps, "accepted": int(n_acc), "rejected": int(n_rej),
               "integrator": ex.integrator, "substeps": ex.substeps},
        failure=failure,
    )
