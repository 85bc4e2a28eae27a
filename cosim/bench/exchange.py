"""The exported TEST 3 tracks in every tool: ``auv-cosim ssp tracking``.

TEST 3 at the paper's settings is exported as an ``.ssp`` and run in this
master in both exchanges (feedthrough honoured, the paper's zero-delay law;
and every output held for a step, as the SSP tools exchange) and in each SSP
tool installed, every run in a fresh process
(:func:`cosim.bench.side_by_side.run_fresh`).  Each run is compared with the
monolithic reference at the macro steps: the steady position error
``max |r - r_d|`` from half the run on (``t >= 10 s`` for the paper's 20 s),
``max |tau - tau_mono|`` and ``max |r - r_mono|`` over the run, and, for a
tool that holds every output, ``max |r - r_hold|`` against this master with
``feedthrough = false``.

With ``fmi3`` (``auv-cosim ssp tracking --fmi3``) the components are the
FMI 3.0 versions of the project's FMUs (``<Model>-fmi3.fmu``, array ports),
and the tools run are those that load FMI 3.0 (:data:`FMI3_TOOLS`); a tool
that fails on them is reported with its error, not taken for a result.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import CosimError
from . import write_json
from .side_by_side import SCENARIO, BenchmarkError, run_fresh, unavailable
from .ssp import PEERS, Job, Recording, prepared_job

R = [f"plant.r[{i}]" for i in range(1, 4)]
R_D = [f"trajectory.r_d[{i}]" for i in range(1, 4)]
TAU = [f"actuator.tau[{i}]" for i in range(1, 7)]
SIGNALS = R + R_D + TAU
#: the tools compared, besides this master and the monolithic model
TOOLS = ("libcosim", "ecos", "simulate_ssp", "fmpy-container")
#: the tools of :data:`TOOLS` that load FMI 3.0 FMUs (libcosim 0.0.6 and fmpy's SSP
#: functions load FMI 2.0 only)
FMI3_TOOLS = ("ecos",)
#: what each run of :func:`run_tracking` is: (tool, feedthrough forced in this master)
RUNS = {"master": ("master", None), "master, feedthrough = false": ("master", False),
        **{name: (name, None) for name in TOOLS}}


def _by_step(rec: Recording, step: float, n: int) -> np.ndarray:
    """The recording's rows at macro steps ``0..n`` (NaN where it has none;
    the tools record from the first step on, this master from the start)."""
    out = np.full((n + 1, rec.values.shape[1]), np.nan)
    k = np.rint(np.asarray(rec.t) / step).astype(np.int64)
    ok = (k >= 0) & (k <= n)
    out[k[ok]] = rec.values[ok]
    return out


def figures(values: np.ndarray, mono: Any, steady_from: float, step: float,
            hold: np.ndarray | None = None) -> dict[str, float]:
    """The comparison of one run (rows at the macro steps) with the
    monolithic result ``mono`` (rows at the same steps)."""
    n = min(len(values), len(mono.t))
    v, t = values[:n], np.arange(n) * step
    have = ~np.isnan(v[:, 0])
    r, r_d, tau = v[:, 0:3], v[:, 3:6], v[:, 6:12]
    steady = have & (t >= steady_from - 1e-9)
    out = {
        "steady_max_abs_r_minus_r_d_m": float(np.max(np.abs(r - r_d)[steady])),
        "max_abs_tau_minus_tau_mono": float(np.max(np.abs(tau - mono.tau[:n])[have])),
        "max_abs_r_minus_r_mono_m": float(np.max(np.abs(r - mono.r[:n])[have])),
    }
    if hold is not None:
        both = have & ~np.isnan(hold[:n, 0])
        out["max_abs_r_minus_r_hold_m"] = float(np.max(np.abs(r - hold[:n, 0:3])[both]))
    return out


def run_tracking(stop: float = 20.0, fmu_dir: Path | None = None,
                 tools: Sequence[str] = TOOLS, fmi3: bool = False) -> dict[str, Any]:
    """Export TEST 3 with ``stop`` (with ``fmi3``, of the FMI 3.0 versions of
    the FMUs) and run it in this master (both exchanges) and in ``tools``;
    the figures of each run against the monolithic model."""
    from fmus.fmi3 import fmi3_name

    from ..reference.monolithic import simulate
    from ..scenario import apply_overrides, ensure_project_fmus, load_scenario

    fmu_dir = ensure_project_fmus(fmu_dir)
    sc = apply_overrides(load_scenario(SCENARIO, fmu_dir=fmu_dir), {"experiment.stop": stop})
    if fmi3:
        tools = [t for t in tools if t in FMI3_TOOLS]
        for spec in sc.components:
            spec.fmu = str(Path(spec.fmu).with_name(f"{fmi3_name(Path(spec.fmu).stem)}.fmu"))
    step = sc.settings.step
    n = int(round(stop / step))
    mono = simulate("TEST3", t_end=stop)
    if not np.allclose(mono.t[:n + 1], np.arange(min(n + 1, len(mono.t))) * step, atol=1e-9):
        raise CosimError("the monolithic reference does not record at every macro step")
    steady_from = stop / 2
    rows: dict[str, Any] = {"monolithic": {
        "steady_max_abs_r_minus_r_d_m": float(np.max(np.abs(mono.e_r[mono.t >= steady_from - 1e-9]))),
        "max_abs_tau_minus_tau_mono": 0.0, "max_abs_r_minus_r_mono_m": 0.0,
        "exchange": "one model"}}
    skipped: dict[str, str] = {}
    values = _tool_runs(sc, stop, n, fmu_dir, tools, fmi3, skipped)
    hold = values.get("master, feedthrough = false")
    for label, v in values.items():
        name, feedthrough = RUNS[label]
        holds = feedthrough is False or (name in PEERS and not PEERS[name].feedthrough)
        rows[label] = {**figures(v, mono, steady_from, step,
                                 hold if holds and label != "master, feedthrough = false"
                                 else None),
                       "exchange": "every output held for a step" if holds
                       else "feedthrough honoured"}
    version = ", the FMI 3.0 FMUs" if fmi3 else ""
    return {"study": f"TEST 3 exported{version}, {stop:g} s at {step:g} s: tracking in each "
                     f"tool against the monolithic model (steady: t >= {steady_from:g} s)",
            "fmi": "3.0" if fmi3 else "2.0",
            "stop_s": stop, "step_s": step, "steady_from_s": steady_from, "runs": rows,
            "skipped": skipped}


def _tool_runs(sc: Any, stop: float, n: int, fmu_dir: Path, tools: Sequence[str], fmi3: bool,
               skipped: dict[str, str]) -> dict[str, np.ndarray]:
    """The signals at the macro steps of each run of :data:`RUNS` that
    ``tools`` names, the scenario exported once; a tool that cannot run (or,
    on the FMI 3.0 FMUs, fails or records nothing) is said in ``skipped``."""
    from ..ssp import export_ssp

    step = sc.settings.step
    with tempfile.TemporaryDirectory(prefix="tracking-") as tmp:
        work = Path(tmp)
        ssp = export_ssp(sc, work / "TEST3.ssp")
        base = Job(ssp=str(ssp), stop=stop, step=step, signals=SIGNALS, fmu_dir=str(fmu_dir))
        values: dict[str, np.ndarray] = {}
        for label, (name, feedthrough) in RUNS.items():
            if name != "master" and name not in tools:
                continue
            peer = PEERS.get(name)
            why = unavailable(peer) if peer is not None else None
            if why:
                skipped[label] = why
                continue
            job = prepared_job(peer, base, work) if peer is not None else \
                Job(**{**base.as_dict(), "feedthrough": feedthrough})
            try:
                rec, _ = run_fresh(name, job, work, timeout=3600)
            except BenchmarkError as exc:
                if not fmi3 or peer is None:
                    raise
                skipped[label] = f"{label} failed on the FMI 3.0 FMUs: {exc}"
                continue
            v = _by_step(rec, step, n)
            if np.isnan(v[:, 0]).all():  # a tool that cannot read the signals records none
                skipped[label] = (f"{label} recorded none of the signals "
                                  f"({', '.join(SIGNALS[:2])}, ...) at the macro steps")
                continue
            values[label] = v
    return values


def print_figures(r: dict[str, Any]) -> None:
    print(r["study"])
    print(f"  {'run':30s} {'steady max|r-r_d|':>18s} {'max|tau-tau_mono|':>18s} "
          f"{'max|r-r_mono|':>14s} {'max|r-r_hold|':>14s}  exchange")
    for label, e in r["runs"].items():
        hold = e.get("max_abs_r_minus_r_hold_m")
        print(f"  {label:30s} {e['steady_max_abs_r_minus_r_d_m']:18.3g} "
              f"{e['max_abs_tau_minus_tau_mono']:18.3g} {e['max_abs_r_minus_r_mono_m']:14.3g} "
              f"{'' if hold is None else format(hold, '.3g'):>14s}  {e['exchange']}")
    for label, why in r["skipped"].items():
        print(f"  skipped {why}")


def main(stop: float = 20.0, json_path: str | Path | None = None,
         fmi3: bool = False) -> dict[str, Any]:
    """Run, print the figures, write them as JSON."""
    r = run_tracking(stop=stop, fmi3=fmi3)
    print_figures(r)
    write_json(r, json_path)
    return r
