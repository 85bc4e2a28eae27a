"""The paper's figure panels for a run, and an overlay of two runs (PNG).

Works on any result with the attributes of
:class:`cosim.reference.monolithic.SimulationResult` (``t, r, quat, nu, tau, e_r,
eta_tilde, r_d, q_d``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controller.references import attitude_error_angle  # noqa: E402
from plant.quaternion import euler_from_quat  # noqa: E402

from ..errors import CosimError  # noqa: E402

class PaperSignals:
    """The signals the paper's panels need, taken from a co-simulation result
    by name (defaults: this project's port names; a scenario's ``[plot]``
    table maps other names)."""

    DEFAULTS = {
        "r": "plant.r", "quat": "plant.quat", "nu": "plant.nu", "tau": "actuator.tau",
        "e_r": "controller.e_r", "eta_tilde": "controller.eta_tilde",
        "r_d": "trajectory.r_d", "q_d": "trajectory.q_d",
    }

    def __init__(self) -> None:
        self.missing: list[str] = []

    @classmethod
    def from_result(cls, res: Any, mapping: dict[str, str] | None = None) -> "PaperSignals":
        self = cls()
        names = {**cls.DEFAULTS, **(mapping or {})}
        self.t = res.t
        for attr, sig in names.items():
            try:
                setattr(self, attr, res[sig])
            except KeyError:
                self.missing.append(sig)
        return self


def load_run(path: str | Path) -> Any:
    """The paper signals of a saved run: a co-simulation's or the monolithic
    reference's ``result.npz`` (or the folder holding it)."""
    p = Path(path)
    if p.is_dir():
        p = p / "result.npz"
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such result (give a result.npz or its folder)")
    d = np.load(p)
    if "names" in d:
        from ..master import CosimResult

        res = CosimResult(names=list(d["names"]), units=list(d["units"]), data=d["data"])
        sig = PaperSignals.from_result(res)
        if sig.missing:
            raise CosimError(f"{p}: not recorded: {', '.join(sig.missing)}")
        return sig
    sig = PaperSignals()
    for k in ("t", "r", "quat", "nu", "tau", "e_r", "eta_tilde", "r_d", "q_d"):
        setattr(sig, k, d[k])
    return sig


_ANGLES = ("roll $\\phi$", "pitch $\\theta$", "yaw $\\psi$")


def _euler_deg(quat: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.unwrap(euler_from_quat(quat), axis=0))


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _three_by_two(t: np.ndarray, x: np.ndarray, labels: Sequence[str],
                  ylabels: Sequence[str], title: str, path: Path) -> Path:
    """Columns 1-3 of ``x`` above, 4-6 below (linear / angular)."""
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for row in range(2):
        for i in range(3):
            ax[row].plot(t, x[:, 3 * row + i], label=labels[3 * row + i])
        ax[row].set_ylabel(ylabels[row])
        ax[row].legend(ncol=3)
        ax[row].grid(True, alpha=0.3)
    ax[0].set_title(title)
    ax[-1].set_xlabel("t (s)")
    return _save(fig, path)


def plot_result(res: Any, out_dir: str | Path, title: str | None = None,
                steady_from: float = 10.0) -> list[Path]:
    """Write the panels of one run into ``out_dir``; returns the PNG paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    title = title or getattr(getattr(res, "experiment", None), "name", "run")
    t = res.t
    paths = []

    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    e, ed = _euler_deg(res.quat), _euler_deg(res.q_d)
    for i in range(3):
        ax[i].plot(t, e[:, i], label="actual")
        ax[i].plot(t, ed[:, i], "--", label="desired")
        ax[i].set_ylabel(f"{_ANGLES[i]} (deg)")
        ax[i].grid(True, alpha=0.3)
    ax[0].legend()
    ax[0].set_title(f"{title}: attitude (zyx Euler angles)")
    ax[-1].set_xlabel("t (s)")
    paths.append(_save(fig, out / "attitude.png"))

    paths.append(_three_by_two(t, res.nu, ("u", "v", "w", "p", "q", "r"),
                               ("linear (m/s)", "angular (rad/s)"),
                               f"{title}: body velocities", out / "velocities.png"))

    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, n in enumerate(("$\\eta$", "$\\epsilon_1$", "$\\epsilon_2$", "$\\epsilon_3$")):
        ax[0].plot(t, res.quat[:, i], label=n)
    ax[0].set_ylabel("quaternion")
    ax[0].legend(ncol=4)
    ax[0].set_title(f"{title}: attitude quaternion and error $\\tilde\\eta$")
    ax[1].plot(t, res.eta_tilde)
    ax[1].set_ylabel("$\\tilde\\eta$")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[-1].set_xlabel("t (s)")
    paths.append(_save(fig, out / "quaternion.png"))

    fig, ax = plt.subplots(2, 1, figsize=(8, 6))
    for i, n in enumerate("xyz"):
        ax[0].plot(t, res.e_r[:, i], label=f"$e_{n}$")
    ax[0].set_ylabel("position error (m)")
    ax[0].legend(ncol=3)
    ax[0].set_title(f"{title}: position error $r - r_d$")
    w = t >= steady_from
    if w.any():
        for i, n in enumerate("xyz"):
            ax[1].plot(t[w], res.e_r[w, i], label=f"$e_{n}$")
        ax[1].axhline(5e-4, color="k", lw=0.8, ls=":")
        ax[1].axhline(-5e-4, color="k", lw=0.8, ls=":")
        ax[1].set_ylabel(f"zoom, t >= {steady_from:g} s (m)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.set_xlabel("t (s)")
    paths.append(_save(fig, out / "position_error.png"))

    paths.append(_three_by_two(t, res.tau, [f"$\\tau_{i}$" for i in range(1, 7)],
                               ("force (N)", "torque (N m)"),
                               f"{title}: actuator forces and torques", out / "forces.png"))
    return paths


def plot_comparison(runs: Sequence[Any], labels: Sequence[str], path: str | Path) -> Path:
    """Overlay of position error, attitude error angle and forces of runs."""
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for res, label in zip(runs, labels):
        ax[0].plot(res.t, np.linalg.norm(res.e_r, axis=1), label=label)
        ax[1].plot(res.t, np.rad2deg(attitude_error_angle(res.eta_tilde)), label=label)
        ax[2].plot(res.t, np.linalg.norm(res.tau[:, :3], axis=1), label=label)
    ax[0].set_ylabel("|r - r_d| (m)")
    ax[0].set_yscale("log")
    ax[1].set_ylabel("attitude error (deg)")
    ax[1].set_yscale("log")
    ax[2].set_ylabel("|force| (N)")
    ax[2].set_xlabel("t (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend()
    return _save(fig, Path(path))
