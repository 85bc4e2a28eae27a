"""The step-size, integrator and coupling study (``auv-cosim study``): the
parts ``plant-order``, ``splitting``, ``closed-loop`` (a sweep of
:mod:`cosim.studies.sweep`) and ``sliding``, each a table and plots;
docs/studies.md says what each measures and why orders are fitted above
:data:`ERROR_FLOOR` only."""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from plant.dynamics import N_CLOSED, damping, gvect, m2c, matvec
from plant.parameters import ActuatorParameters, DisturbanceParameters, VehicleParameters
from plant.stepping import CLOSED, Stepper

from ..master import CallCounter, CosimResult, Execution
from ..system import ComponentSpec, Settings
from .batch import command, names
from .metrics import Signals, reference_error, run_metrics
from .orders import fit_series, grouped, observed_order, step_ticks
from .orders import plot_orders as _plot_orders
from .orders import plot_work_precision as _plot_work_precision
from .outputs import pyplot, write_table
from ..errors import CosimError
from ..progress import progress_bar

Arr = NDArray[np.float64]

FIXED = ("euler", "heun", "rk4", "dopri5")
EXPECTED_ORDER = {"euler": 1, "heun": 2, "rk4": 4, "dopri5": 5}
#: communication steps (s) of the plant-order study, in each solver's asymptotic range
PLANT_STEPS = {
    "euler": (0.02, 0.01, 0.005, 0.0025),
    "heun": (0.02, 0.01, 0.005, 0.0025),
    "rk4": (0.05, 0.025, 0.0125, 0.00625),
    "dopri5": (0.2, 0.1, 0.05, 0.025),
}
#: open-loop initial body velocity (m/s, rad/s): every component stays > 0.05
NU0 = (0.6, 0.4, 0.5, 0.3, 0.25, 0.35)
PLANT_RECORD = ["plant.r", "plant.quat", "plant.nu"]


class StudyError(CosimError):
    """A study asked for something it cannot do."""


# -- helpers ---------------------------------------------------------------


def holding_force(vehicle: VehicleParameters, nu: Sequence[float]) -> Arr:
    """``tau = C(nu) nu + D(nu) nu + g(q0)`` at level attitude, eqs. (10)-(17):
    the force for which ``nu_dot = 0`` at ``t = 0``."""
    nu_a = np.asarray(nu, float)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    return (matvec(m2c(vehicle.M, nu_a), nu_a) + damping(vehicle.DL, vehicle.DQ, nu_a) * nu_a
            + gvect(vehicle.W, vehicle.B, vehicle.rG, vehicle.rB, q0))


def run_counted(ex: Execution) -> CosimResult:
    """``ex.run()`` with ``stats["fmu_calls"]``, the master's batched FMI calls."""
    counter = ex.add_observer(CallCounter())
    res = ex.run()
    res.stats["fmu_calls"] = counter.count
    return res


def _plant_state(res: CosimResult) -> Arr:
    return np.concatenate([res["plant.r"][-1], res["plant.quat"][-1], res["plant.nu"][-1]])


def _fmu(fmu_dir: Path, name: str) -> str:
    path = Path(fmu_dir) / f"{name}.fmu"
    if not path.exists():
        raise StudyError(f"FMU {path} does not exist: build the FMUs with "
                         f"'python -m fmus.build --out {fmu_dir}'")
    return str(path)


# -- plant order (open loop, one FMU) --------------------------------------


def _plant(fmu_dir: Path, solver: str, substeps: int = 1, **start: Any) -> ComponentSpec:
    """The AUVPlant FMU starting at :data:`NU0`."""
    return ComponentSpec(name="plant", fmu=_fmu(fmu_dir, "AUVPlant"),
                         parameters={"solver": solver, "substeps": substeps},
                         start={"nu": list(NU0), **start})


def _final_state_rows(study: str, runs: Sequence[tuple[dict[str, Any], Callable[[], Execution]]],
                      y_ref: Arr) -> list[dict[str, Any]]:
    """One row per ``(fields, execution)``: its final-state error against ``y_ref``
    and its cost (each execution is built when it runs)."""
    rows = []
    with progress_bar(len(runs), study.replace("-", " "), "run") as bar:
        for fields, make in runs:
            res = run_counted(make())
            rows.append({"study": study, **fields, "steps": res.stats["steps"],
                         "error": float(np.max(np.abs(_plant_state(res) - y_ref))),
                         "wall_time": res.wall_time, "fmu_calls": res.stats["fmu_calls"]})
            bar.update()
    return rows


def _settings(h: float, t_end: float, **kw: Any) -> Settings:
    return Settings(start=0.0, stop=t_end, step=h, output_interval=t_end, record=PLANT_RECORD,
                    **kw)


def plant_order_study(fmu_dir: Path, t_end: float = 2.0,
                      steps: Mapping[str, Sequence[float]] | None = None) -> list[dict[str, Any]]:
    """Open-loop AUVPlant FMU: final-state error vs communication step per
    solver, against the adaptive solver at ``rtol = 1e-13``; one row per run."""
    tau = holding_force(VehicleParameters(), NU0).tolist()
    ref = _plant(fmu_dir, "adaptive", tau=tau)
    ref.parameters.update(rtol=1e-13, atol=1e-15)
    y_ref = _plant_state(run_counted(Execution([ref], [], _settings(0.1, t_end))))
    runs = [({"solver": s, "h": h},
             lambda s=s, h=h: Execution([_plant(fmu_dir, s, tau=tau)], [], _settings(h, t_end)))
            for s, hs in dict(steps or PLANT_STEPS).items() for h in hs]
    return _final_state_rows("plant-order", runs, y_ref)


# -- splitting (open-loop chain actuator -> plant) -------------------------


def chain_reference(t_end: float, tau0: Arr, cmd: Arr) -> Arr:
    """The final ``[r, q, nu]`` of actuator (18) + vehicle (10) as one 19-state
    ODE, constant ``cmd``, adaptive Dormand-Prince 5(4) at ``rtol = 1e-13``."""
    p = np.concatenate([VehicleParameters().packed(), ActuatorParameters().packed(),
                        DisturbanceParameters.none().packed()])
    y = np.zeros(N_CLOSED)
    y[3] = 1.0
    y[7:13] = NU0
    y[13:19] = tau0
    s = Stepper(CLOSED, N_CLOSED, "adaptive", 1, 1e-13, 1e-15)
    n = 100
    for k in range(n):
        if not s.advance(y, k * t_end / n, t_end / n, np.asarray(cmd, float), p):
            raise StudyError("the chain reference became non-finite")
    return y[:13].copy()


def splitting_study(fmu_dir: Path, t_end: float = 2.0,
                    steps: Sequence[float] = (0.04, 0.02, 0.01, 0.005, 0.0025),
                    algorithms: Sequence[str] = ("jacobi", "gauss-seidel"),
                    solver: str = "dopri5", substeps: int = 4,
                    derivative_orders: Sequence[int] = (0,)) -> list[dict[str, Any]]:
    """Coupling error of Actuator -> AUVPlant with a constant ``cmd`` that
    raises ``tau`` from the holding force to 1.3 times it, per macro step,
    algorithm and input-derivative order (0 holds ``tau``); both FMUs use
    ``solver``."""
    tau0 = holding_force(VehicleParameters(), NU0)
    cmd = -ActuatorParameters().H * 1.3 * tau0  # tau -> cmd / (-H) = 1.3 tau0
    y_ref = chain_reference(t_end, tau0, cmd)

    def chain(alg: str, order: int, h: float) -> Execution:
        actuator = ComponentSpec(name="actuator", fmu=_fmu(fmu_dir, "Actuator"),
                                 parameters={"solver": solver},
                                 start={"cmd": cmd.tolist(), "tau": tau0.tolist()})
        return Execution([actuator, _plant(fmu_dir, solver, substeps)],
                         ["actuator.tau -> plant.tau"],
                         _settings(h, t_end, algorithm=alg, derivative_order=order))

    runs = [({"algorithm": a, "derivative_order": o, "h": h}, lambda a=a, o=o, h=h: chain(a, o, h))
            for a in algorithms for o in derivative_orders for h in steps]
    return _final_state_rows("splitting", runs, y_ref)


# -- closed loop -----------------------------------------------------------

CLOSED_RECORD = ["plant.r", "plant.quat", "plant.nu", "actuator.tau", "controller.cmd",
                 "controller.sigma", "controller.e_r", "controller.eta_tilde"]


@dataclass(frozen=True)
class Case:
    """One run of the closed-loop sweep."""

    mode: str  # "co-simulation" or "monolithic"
    h: float  # macro step = controller sampling period Ts (s)
    solver: str
    substeps: int
    algorithm: str  # "jacobi", "gauss-seidel" or "-" (monolithic)


def sweep_cases(steps: Iterable[float], solvers: Iterable[str], substeps: Iterable[int],
                algorithms: Iterable[str], monolithic: bool = True,
                cosim: bool = True) -> list[Case]:
    """The cartesian product, co-simulation and monolithic."""
    cases = []
    for h in steps:
        for s in solvers:
            if s not in FIXED:
                raise StudyError(f"solver {s!r} is not a fixed-step solver ({', '.join(FIXED)})")
            for n in substeps:
                if cosim:
                    cases += [Case("co-simulation", h, s, n, a) for a in algorithms]
                if monolithic:
                    cases.append(Case("monolithic", h, s, n, "-"))
    return cases


#: the sweep's name of each of a case's settings
CASE_SETTINGS = {"h": "experiment.step", "algorithm": "experiment.algorithm",
                 "solver": "plant.solver", "substeps": "plant.substeps"}


def case_settings(c: Case) -> dict[str, Any]:
    """The settings of a case by their ``--set`` names (none of coupling if monolithic)."""
    out = {CASE_SETTINGS[k]: getattr(c, k) for k in ("h", "algorithm", "solver", "substeps")}
    if c.mode == "monolithic":
        del out["experiment.algorithm"]
    return out


def paper_metrics(outcome: Any) -> dict[str, Any]:
    """:func:`~cosim.studies.metrics.run_metrics` of a run, taken in its worker."""
    return {"paper_metrics": run_metrics(outcome.result)}


def closed_loop_sweep(scenario: Path, test: str, fmu_dir: Path | None, cases: Sequence[Case],
                      t_end: float, output_interval: float) -> Any:
    """The sweep of the cases, each against the monolithic adaptive reference at its ``Ts``."""
    from .sweep import Reference, Sweep
    from .systems import MonolithicSystem, ScenarioSystem

    common = {"experiment.stop": t_end, "experiment.output_interval": output_interval}
    mono = MonolithicSystem(test, common)
    cosim = (ScenarioSystem(scenario, {**common, "experiment.record": CLOSED_RECORD}, fmu_dir)
             if any(c.mode == "co-simulation" for c in cases) else None)
    runs = [(cosim if c.mode == "co-simulation" else mono, case_settings(c)) for c in cases]
    return Sweep(runs, list(CASE_SETTINGS.values()), Reference(mono),
                 signals=("plant.r", "plant.quat"), hook=paper_metrics, record=CLOSED_RECORD)


def _case_row(c: Case, run: Mapping[str, Any] | None, ref: Mapping[str, Any] | None,
              arrays: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The row of case ``c``: the case, its failure, its metrics and its
    :func:`reference_error` from the stored ``r`` and ``q``."""
    failure = None if run is None or run.get("status") == "ok" else run.get("error")
    row = {"mode": c.mode, "h": c.h, "solver": c.solver, "substeps": c.substeps,
           "algorithm": c.algorithm, "failure": failure if run is not None else "not run",
           "ref_rejected_steps": ref.get("rejected") if ref is not None else None}
    if run is None or failure is not None or ref is None or ref.get("status") != "ok":
        return row
    a, b = arrays[run["key"]], arrays[ref["key"]]
    errors = reference_error(Signals(t=a["t"], r=a["plant.r"], quat=a["plant.quat"]),
                             Signals(t=b["t"], r=b["plant.r"], quat=b["plant.quat"]))
    items = list(run["paper_metrics"].items())
    cut = [k for k, _ in items].index("wall_time")
    row.update(dict(items[:cut]))
    row.update(errors)
    row.update(dict(items[cut:]))
    return row


def closed_loop_study(scenario: Path, test: str, fmu_dir: Path | None, cases: Sequence[Case],
                      t_end: float, output_interval: float,
                      progress: Callable[[str], None] | None = None,
                      workers: int | None = None, out: Path | None = None
                      ) -> list[dict[str, Any]]:
    """One row per case against its reference, run here or on ``workers``
    processes; ``out`` keeps the runs (the same study there resumes)."""
    sweep = closed_loop_sweep(scenario, test, fmu_dir, cases, t_end, output_interval)
    labels = {sweep.run_keys[i]: c for i, c in enumerate(cases)}

    def show(r: dict[str, Any]) -> None:
        c = labels.get(r["key"])
        what = (f"{c.mode:13s} h={c.h:.3g} {c.solver:6s} x{c.substeps} {c.algorithm:12s}"
                if c is not None else f"reference {r['settings']}")
        progress(f"{what} {r['status']}, {r.get('wall_time', math.nan):.2f} s")

    result = sweep.run(out, workers, inline=workers is None,
                       progress=show if progress is not None else None)
    done = {r["key"]: r for r in result.rows + result.references}
    return [_case_row(c, done.get(key), done.get(sweep.reference_of[key]), result.arrays)
            for c, key in zip(cases, sweep.run_keys)]


#: closed-loop errors (m) at or below this are round-off, not a solver's
#: truncation error: over TEST 3's 20 s, the monolithic dopri5 run (the same
#: Dormand-Prince steps as the adaptive reference, which rejects none at these
#: steps) differs from the reference by 0.7e-12 to 5.5e-12 m, growing as h shrinks
ERROR_FLOOR = 1e-11


def same_steps_as_reference(rs: Sequence[Mapping[str, Any]]) -> bool:
    """Whether a monolithic series repeats its reference's steps (dopri5 x1,
    the reference rejecting none): only round-off separates them."""
    return all(r["mode"] == "monolithic" and r["solver"] == "dopri5" and r["substeps"] == 1
               and r.get("ref_rejected_steps") == 0 for r in rs)


def closed_loop_series(rows: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    """The rows compared with their reference, by :func:`series_label`."""
    return grouped([r for r in rows if r.get("failure") is None
                    and r.get("ref_position_error_max") is not None], series_label)


def errors_by_h(series: Mapping[str, Sequence[Mapping[str, Any]]]
                ) -> dict[str, tuple[list[float], list[float]]]:
    return {k: ([r["h"] for r in rs], [r["ref_position_error_max"] for r in rs])
            for k, rs in series.items()}


def closed_loop_orders(rows: Sequence[Mapping[str, Any]], floor: float = ERROR_FLOOR
                       ) -> dict[str, dict[str, Any]]:
    """Per closed-loop series, the :func:`fit_series` of ``max_t |r - r_ref|``
    in ``h`` and whether it repeats the reference's steps."""
    groups = closed_loop_series(rows)
    fits = fit_series(errors_by_h(groups), floor)
    return {k: {**f, "same_steps_as_reference": same_steps_as_reference(groups[k])}
            for k, f in fits.items()}


def describe_order(label: str, fit: Mapping[str, Any], floor: float) -> str:
    """One line of the study's output for :func:`closed_loop_orders`."""
    span = f"errors {fit['error_min']:.2g} to {fit['error_max']:.2g} m"
    if fit["order"] is not None:
        text = (f"{label}: order {fit['order']:.2f} "
                f"({fit['above_floor']} of {fit['points']} points, {span})")
    else:
        text = (f"{label}: no order, {fit['above_floor']} of {fit['points']} points above "
                f"the floor {floor:g} m ({span})")
    if fit["same_steps_as_reference"]:
        text += ("; the adaptive reference took one Dormand-Prince step per sample, the same "
                 "steps as this run, so the difference is round-off")
    return text


# -- sliding accuracy vs Ts ------------------------------------------------


def sliding_study(test: str = "TEST3", Ts: Sequence[float] = (1e-3, 5e-4, 2e-4, 1e-4, 5e-5),
                  t_end: float = 20.0) -> list[dict[str, Any]]:
    """Steady ``sup_{10-20 s} max_i |sigma_i|`` against ``Ts`` (monolithic, dopri5)."""
    from ..reference.monolithic import simulate

    rows = []
    with progress_bar(len(Ts), "sliding accuracy", "run") as bar:
        for ts in Ts:
            res = simulate(test, Ts=ts, t_end=t_end)
            m = run_metrics(res)
            rows.append({"study": "sliding", "Ts": ts, **m})
            bar.update()
    return rows


# -- plots -----------------------------------------------------------------


#: the final-state error of the open-loop studies mixes the units of the state
STATE_ERROR_LABEL = ("max$_i\\,|x_i(T) - x_{\\mathrm{ref},i}(T)|$\n"
                     "($x = r$ (m), $q$ (1), $\\nu$ (m/s, rad/s))")
POSITION_ERROR = "max$_t\\,|r - r_\\mathrm{ref}|$ (m)"
#: line style and marker of a closed-loop series by coupling (or monolithic)
_COUPLING_STYLE = {"jacobi": ("-", "o"), "gauss-seidel": ("--", "s"), "monolithic": (":", "^")}


def closed_loop_styles(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Styles of the closed-loop series: colour by solver and substeps, line
    and marker by coupling, markers shrinking so that coinciding ones show."""
    solvers = list(dict.fromkeys((r["solver"], r["substeps"]) for r in rows))
    styles = {}
    for r in rows:
        k = solvers.index((r["solver"], r["substeps"]))
        ls, marker = _COUPLING_STYLE["monolithic" if r["mode"] == "monolithic" else r["algorithm"]]
        styles[series_label(r)] = {"color": f"C{k % 10}", "ls": ls, "marker": marker,
                                   "ms": max(3.0, 9.0 - 1.5 * k)}
    return styles


def plot_orders(groups: Mapping[str, tuple[Sequence[float], Sequence[float]]], path: Path,
                title: str, xlabel: str = "step h (s)", ylabel: str = STATE_ERROR_LABEL,
                floor: float = 0.0, styles: Mapping[str, Mapping[str, Any]] | None = None
                ) -> Any:
    """:func:`cosim.studies.orders.plot_orders` labelled with the final-state error."""
    return _plot_orders(groups, path, title, xlabel, ylabel, floor, styles)


def series_label(r: Mapping[str, Any]) -> str:
    """``jacobi rk4 x1``, ``monolithic rk4 x1``: a closed-loop series."""
    if r["mode"] == "monolithic":
        return f"monolithic {r['solver']} x{r['substeps']}"
    return f"{r['algorithm']} {r['solver']} x{r['substeps']}"


def plot_work_precision(rows: Sequence[Mapping[str, Any]], path: Path, title: str,
                        floor: float = 0.0) -> Any:
    """Reference error against wall time and macro steps, one line per series."""
    groups = {k: sorted(rs, key=lambda r: r["h"]) for k, rs in closed_loop_series(rows).items()}
    return _plot_work_precision(groups, path, title, "ref_position_error_max", POSITION_ERROR,
                                [("wall_time", "wall time (s)"), ("steps", "macro steps")],
                                floor, closed_loop_styles([r for g in groups.values() for r in g]),
                                unit="m")


def plot_sliding(rows: Sequence[Mapping[str, Any]], path: Path, test: str = "TEST3") -> Any:
    """Steady ``sup |sigma|`` against ``Ts``, its slope and an ``O(Ts^2)`` guide."""
    plt = pyplot()
    ts = np.array([r["Ts"] for r in rows])
    s = np.array([r["sliding_accuracy_steady"] for r in rows])
    p = observed_order(ts, s)
    fig, ax = plt.subplots(figsize=(6.5, 4.5), layout="constrained")
    ax.loglog(ts, s, "o-", label=f"measured: slope {p:.2f}")
    k = int(np.argmin(ts))
    ax.loglog(ts, s[k] * (ts / ts[k]) ** 2, "k:", label="$O(T_s^2)$ through the finest point")
    step_ticks(ax.xaxis, ts)
    ax.set_xlabel("$T_s$ (s)")
    ax.set_ylabel("sup max$_i|\\sigma_i|$, 10-20 s (m/s, rad/s)")
    ax.set_title(f"2-SM sliding accuracy vs sampling period ({test}, monolithic)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


# -- orders summary --------------------------------------------------------


def _groups(rows: Sequence[Mapping[str, Any]], key: str, x: str = "h",
            y: str = "error") -> dict[str, tuple[list[float], list[float]]]:
    return {k: ([r[x] for r in rs], [r[y] for r in rs]) for k, rs in
            grouped([r for r in rows if r.get(y) is not None], lambda r: str(r[key])).items()}


def orders_by(rows: Sequence[Mapping[str, Any]], key: str, x: str = "h",
              y: str = "error") -> dict[str, float]:
    """Fitted order per value of ``key`` (e.g. per solver)."""
    return {k: observed_order(*xy) for k, xy in _groups(rows, key, x, y).items()}


# -- command line ----------------------------------------------------------

PARTS = ("plant-order", "splitting", "closed-loop", "sliding")

_MD_CLOSED = ["mode", "algorithm", "solver", "substeps", "h", "steps", "ref_position_error_max",
              "ref_attitude_error_max", "pos_rms_steady", "sliding_accuracy_steady",
              "tv_tau_total", "wall_time", "fmu_calls", "failure"]


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="auv-cosim study",
        description="Step-size, integrator and coupling studies: observed orders of the plant "
        "FMU's solvers, the co-simulation splitting error (Jacobi, Gauss-Seidel), a closed-loop "
        "sweep against the monolithic reference with work-precision diagrams, and the 2-SM "
        "sliding accuracy vs Ts.  Writes tables (CSV, Markdown) and PNG plots.")
    p.add_argument("--parts", type=names, default=list(PARTS),
                   help=f"comma-separated subset of {','.join(PARTS)} (default all)")
    p.add_argument("--scenario", type=Path, default=Path("TEST3"),
                   help="closed-loop scenario: a file or a shipped scenario's name (default "
                   "TEST3)")
    p.add_argument("--test", default="TEST3",
                   help="the monolithic experiment the scenario corresponds to (default TEST3)")
    p.add_argument("--steps", type=_floats, default=[8e-4, 4e-4, 2e-4],
                   help="closed-loop macro steps (s), default 8e-4,4e-4,2e-4")
    p.add_argument("--solvers", type=names, default=list(FIXED),
                   help="plant solvers of the closed-loop sweep (default euler,heun,rk4,dopri5)")
    p.add_argument("--substeps", type=lambda s: [int(x) for x in names(s)], default=[1],
                   help="plant substeps of the closed-loop sweep, e.g. 1,4 (default 1)")
    p.add_argument("--algorithms", type=names, default=["jacobi", "gauss-seidel"],
                   help="co-simulation algorithms of the closed-loop sweep, comma-separated "
                   "(default jacobi,gauss-seidel; empty: monolithic runs only)")
    p.add_argument("--no-monolithic", action="store_true",
                   help="closed loop: skip the monolithic runs of the sweep")
    p.add_argument("--derivative-orders", type=lambda s: [int(x) for x in names(s)],
                   default=[0, 1, 2, 3],
                   help="input-derivative orders of the splitting part (experiment."
                   "derivative_order; comma-separated, default 0,1,2,3)")
    p.add_argument("--t-end", type=float, default=20.0, help="closed-loop horizon (s), default 20")
    p.add_argument("--error-floor", type=float, default=ERROR_FLOOR,
                   help="closed loop: errors (m) at or below it are round-off and are left out "
                   f"of the fitted orders (default {ERROR_FLOOR:g})")
    p.add_argument("--sliding-ts", type=_floats, default=[1e-3, 5e-4, 2e-4, 1e-4, 5e-5],
                   help="sampling periods of the sliding-accuracy study (s)")
    p.add_argument("--workers", type=int, default=None,
                   help="closed loop: run the cases on this many local processes (default: "
                   "one after the other in this process)")
    p.add_argument("--fmu-dir", type=Path, default=None,
                   help="folder of the project's FMUs (default build/fmus, built if missing)")
    p.add_argument("--out", type=Path, default=Path("results/study"), help="output folder")
    return p


def _plant_order_part(args: argparse.Namespace, fmu_dir: Path, out: Path,
                      summary: dict[str, Any]) -> str:
    rows = plant_order_study(fmu_dir)
    orders = orders_by(rows, "solver")
    summary["plant_orders"] = orders
    write_table(rows, out / "plant_order.csv", out / "plant_order.md",
                title="Open-loop AUVPlant FMU: final-state error vs communication step",
                note="Reference: the same FMU with the adaptive Dormand-Prince 5(4) solver, "
                "rtol 1e-13.  Constant held force; nu(0) = " + str(list(NU0)) + ".")
    plot_orders({f"{k} (expected {EXPECTED_ORDER[k]})": v
                 for k, v in _groups(rows, "solver").items()}, out / "plant_order.png",
                "AUVPlant FMU, open loop: error vs step")
    print("plant-order: observed orders " + ", ".join(
        f"{k} {v:.2f} (expected {EXPECTED_ORDER[k]})" for k, v in orders.items()))
    return f"- plant solver orders: {orders}"


def _splitting_part(args: argparse.Namespace, fmu_dir: Path, out: Path,
                    summary: dict[str, Any]) -> str:
    rows = splitting_study(fmu_dir, derivative_orders=args.derivative_orders)
    for r in rows:
        r["coupling"] = f"{r['algorithm']}, derivative order {r['derivative_order']}"
    orders = orders_by(rows, "coupling")
    summary["splitting_orders"] = orders
    write_table(rows, out / "splitting.csv", out / "splitting.md",
                title="Co-simulation splitting error, Actuator -> AUVPlant, constant cmd",
                note="Reference: the coupled 19-state system, adaptive Dormand-Prince 5(4), "
                "rtol 1e-13.  Both FMUs dopri5 (plant 4 substeps).")
    plot_orders(_groups(rows, "coupling"), out / "splitting.png",
                "Splitting error, actuator -> plant (open loop)", xlabel="macro step h (s)")
    print("splitting (open-loop chain): observed orders " + ", ".join(
        f"{k} {v:.2f}" for k, v in orders.items()))
    return f"- open-loop splitting orders: {orders}"


def _closed_loop_part(args: argparse.Namespace, fmu_dir: Path, out: Path,
                      summary: dict[str, Any]) -> str:
    from .sweep import recording_interval

    cases = sweep_cases(args.steps, args.solvers, args.substeps, args.algorithms,
                        monolithic=not args.no_monolithic)
    interval = recording_interval(args.steps, None) or min(args.steps)
    rows = closed_loop_study(args.scenario, args.test, fmu_dir, cases, args.t_end, interval,
                             progress=lambda s: print("  " + s, flush=True),
                             workers=args.workers)
    floor = args.error_floor
    write_table(rows, out / "closed_loop.csv", out / "closed_loop.md", columns=_MD_CLOSED,
                title=f"Closed-loop sweep of {args.scenario.name}",
                note=f"Reference of each run: monolithic {args.test} at the same Ts with the "
                f"adaptive Dormand-Prince 5(4) solver (rtol 1e-10, atol 1e-12); recorded "
                f"every {interval:g} s.  Errors at or below {floor:g} m are "
                f"round-off and are not fitted; ref_rejected_steps = 0 means the reference "
                f"took one Dormand-Prince step per sample, the steps of monolithic dopri5 x1.")
    plot_work_precision(rows, out / "work_precision.png",
                        f"Work-precision, {args.scenario.stem} ({args.t_end:g} s)", floor=floor)
    series = closed_loop_series(rows)
    plot_orders(errors_by_h(series), out / "closed_loop_order.png",
                "Closed loop: error vs macro step", xlabel="macro step h = Ts (s)",
                ylabel=POSITION_ERROR, floor=floor,
                styles=closed_loop_styles([r for g in series.values() for r in g]))
    fits = closed_loop_orders(rows, floor)
    summary["closed_loop_orders"] = {k: v["order"] for k, v in fits.items()}
    summary["closed_loop_fit"] = {"error_floor_m": floor, "series": fits}
    print(f"closed loop: order of max |r - r_ref| in h, fitted on the errors above "
          f"{floor:g} m (below it they are round-off):")
    for k, v in fits.items():
        print("  " + describe_order(k, v, floor))
    return (f"- closed-loop orders (errors above {floor:g} m): "
            f"{summary['closed_loop_orders']}")


def _sliding_part(args: argparse.Namespace, fmu_dir: Path, out: Path,
                  summary: dict[str, Any]) -> str:
    rows = sliding_study(args.test, args.sliding_ts)
    p = observed_order([r["Ts"] for r in rows], [r["sliding_accuracy_steady"] for r in rows])
    summary["sliding_order"] = p
    write_table(rows, out / "sliding.csv", out / "sliding.md",
                columns=["Ts", "sliding_accuracy_steady", "reaching_time", "pos_peak_steady",
                         "att_peak_steady", "wall_time"],
                title="2-SM sliding accuracy vs Ts (monolithic, dopri5)",
                note=f"Fitted slope of sup|sigma| (10-20 s) vs Ts: {p:.2f} (theory: 2).")
    plot_sliding(rows, out / "sliding_accuracy.png", args.test)
    print(f"sliding accuracy: sup|sigma| ~ Ts^{p:.2f} (2-SM theory: Ts^2)")
    return f"- sliding accuracy slope: {p:.3f}"


#: each part of the study: it writes its tables and plots, adds to the
#: summary and returns its line of the report
_PARTS = {"plant-order": _plant_order_part, "splitting": _splitting_part,
          "closed-loop": _closed_loop_part, "sliding": _sliding_part}


def _run(args: argparse.Namespace) -> int:
    bad = [x for x in args.parts if x not in PARTS]
    if bad:
        raise StudyError(f"--parts: {', '.join(bad)} unknown (choose from {', '.join(PARTS)})")
    if args.workers is not None and args.workers < 1:
        raise StudyError(f"--workers {args.workers}: give a number of processes >= 1 (leave it "
                         f"out to run the cases in this process)")
    from ..scenario import ensure_project_fmus

    fmu_dir = ensure_project_fmus(args.fmu_dir)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "summary.json"
    # parts run separately add up in one summary
    summary: dict[str, Any] = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    t0 = time.perf_counter()
    report = ["# Study report", ""] + [part(args, fmu_dir, out, summary)
                                       for name, part in _PARTS.items() if name in args.parts]
    summary_path.write_text(json.dumps(summary, indent=2))
    tables = [f"{name.replace('-', '_')}.md" for name in PARTS
              if (out / f"{name.replace('-', '_')}.md").exists()]
    report += ["", "Tables: " + ", ".join(tables)]
    (out / "report.md").write_text("\n".join(report) + "\n")
    print(f"study done in {time.perf_counter() - t0:.1f} s; tables and plots in {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return command(_run, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
