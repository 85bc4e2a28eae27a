"""The model-exchange plant under another tool's integrator: fmusim's CVODE
against the monolithic reference, ``python -m cosim.bench.integrators
--tools DIR`` (DIR holds a built ``fmusim`` of the Reference FMUs; without
one the benchmark says so and ends, exit 0).

fmusim runs one FMU, so the closed loop of TEST 3 cannot run there: the
plant runs alone, as model exchange, driven by the ``tau`` and ``delta``
the monolithic reference (:func:`cosim.reference.monolithic.simulate`)
recorded at every sampling instant ``t_k`` (an input file of one row per
``Ts``), at each relative tolerance with fmusim's output interval ``Ts``.
fmusim's CVODE (BDF, ``atol = rtol`` times the states' nominal values)
sets the inputs at the communication points only, not in its right-hand
side: the plant sees ``tau(t_k)`` and ``delta(t_k)`` held over
``[t_k, t_k+1)``, as a co-simulation plant does.  So each tolerance gets
two figures: ``max |r - r_mono|`` (the monolithic reference, where ``tau``
and ``delta`` vary within the step: the hold's error is in it) and
``max |r - r_held|``, against the same plant with the same held inputs
integrated by this project's Dormand-Prince 5(4) at ``rtol = 1e-12``
(:class:`plant.stepping.Stepper`): CVODE's own error.  Wall time is that
of the whole fmusim process (its start, the FMU's Python, the run).
"""
from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import write_json

ROOT = Path(__file__).resolve().parents[2]
#: the relative tolerances of the comparison
TOLERANCES = (1e-6, 1e-8, 1e-10)
#: the plant's states in the FMU, and its inputs in the order of the input file
STATES = [f"r[{i}]" for i in range(1, 4)] + [f"quat[{i}]" for i in range(1, 5)] + \
    [f"nu[{i}]" for i in range(1, 7)]
INPUTS = [f"{p}[{i}]" for p in ("tau", "delta") for i in range(1, 7)]


def recorded_inputs(stop: float) -> tuple[Any, np.ndarray]:
    """The monolithic TEST 3 up to ``stop`` and its ``[tau, delta]`` at
    every recorded ``t_k`` (one row each)."""
    from cosim.reference.monolithic import simulate

    mono = simulate("TEST3", {"t_end": stop})
    return mono, np.hstack([mono.tau, mono.delta])


def held_reference(t: np.ndarray, u: np.ndarray, rtol: float = 1e-12,
                   atol: float = 1e-14) -> np.ndarray:
    """The plant from rest with ``u[k]`` held over ``[t[k], t[k+1])``,
    integrated with error control; its state at every ``t[k]``."""
    from plant.parameters import VehicleParameters
    from plant.stepping import PLANT, Stepper

    p = VehicleParameters().packed()
    stepper = Stepper(PLANT, 13, "adaptive", rtol=rtol, atol=atol)
    y = np.zeros(13)
    y[3] = 1.0
    out = np.empty((len(t), 13))
    out[0] = y
    for k in range(len(t) - 1):
        if not stepper.advance(y, float(t[k]), float(t[k + 1] - t[k]), u[k].copy(), p):
            raise RuntimeError(f"the held-input reference failed at t = {t[k]:.9g} s")
        out[k + 1] = y
    return out


def write_inputs(path: Path, t: np.ndarray, u: np.ndarray) -> None:
    """fmusim's input file: ``time`` and one column a plant input."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *INPUTS])
        for tk, row in zip(t, u):
            w.writerow([repr(float(tk)), *(repr(float(x)) for x in row)])


def read_states(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Times and states (:data:`STATES`) of fmusim's output file."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    index = {name: i for i, name in enumerate(rows[0])}
    data = np.array([[float(x) for x in row] for row in rows[1:]])
    return data[:, index["time"]], data[:, [index[n] for n in STATES]]


def run_fmusim(exe: Path, fmu: Path, rtol: float, stop: float, step: float, inputs: Path,
               tmp: Path) -> tuple[int, float, np.ndarray, np.ndarray, str]:
    """fmusim with CVODE at ``rtol`` on the model-exchange interface:
    exit code, wall time, times, states and the end of its output."""
    from fmus.hostenv import host_environment

    out = tmp / f"fmusim-{rtol:g}.csv"
    env = {"HOME": os.environ.get("HOME", str(tmp)), **host_environment()}
    t0 = time.perf_counter()
    p = subprocess.run([str(exe), "--interface-type", "me", "--solver", "cvode",
                        "--tolerance", repr(rtol), "--stop-time", repr(stop),
                        "--output-interval", repr(step), "--input-file", str(inputs),
                        "--output-file", str(out), str(fmu)],
                       env=env, cwd=tmp, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    if p.returncode != 0 or not out.exists():
        return p.returncode, wall, np.zeros(0), np.zeros((0, 13)), (p.stderr + p.stdout)[-800:]
    t, y = read_states(out)
    return p.returncode, wall, t, y, ""


def compare(exe: Path, fmu_dir: Path, stop: float = 2.0,
            tolerances: Sequence[float] = TOLERANCES,
            interval: float | None = None) -> dict[str, Any]:
    """The figures of every tolerance (see the module docstring); fmusim's
    output interval is ``interval`` (default ``Ts``: a divisor of it sets
    the inputs more often, each linearly interpolated between the rows)."""
    mono, u = recorded_inputs(stop)
    t = mono.t
    step = float(mono.experiment.Ts)
    interval = step if interval is None else float(interval)
    t0 = time.perf_counter()
    held = held_reference(t, u)
    held_wall = time.perf_counter() - t0
    rows = []
    with tempfile.TemporaryDirectory(prefix="auv2sm-integrators-") as tmpdir:
        tmp = Path(tmpdir)
        inputs = tmp / "inputs.csv"
        write_inputs(inputs, t, u)
        for rtol in tolerances:
            rc, wall, t_sim, y, log = run_fmusim(exe, fmu_dir / "AUVPlant.fmu", rtol, stop,
                                                 interval, inputs, tmp)
            row: dict[str, Any] = {"rtol": rtol, "rc": rc, "wall_s": round(wall, 2)}
            if rc == 0:
                # the rows at the communication points t_k (an event adds none: the model has none)
                k = np.rint(t_sim / step).astype(int)
                keep = np.abs(t_sim - k * step) <= 1e-9 * step
                k, y = k[keep], y[keep]
                row["rows"] = int(len(k))
                row["max_abs_r_minus_r_mono"] = float(np.max(np.abs(y[:, :3] - mono.r[k])))
                row["max_abs_r_minus_r_held"] = float(np.max(np.abs(y[:, :3] - held[k, :3])))
            else:
                row["log"] = log
            rows.append(row)
            print(_line(row), flush=True)
    return {"scenario": "TEST3", "stop_s": stop, "step_s": step, "output_interval_s": interval,
            "tool": str(exe),
            "held_reference": {"integrator": "adaptive", "rtol": 1e-12, "atol": 1e-14,
                               "wall_s": round(held_wall, 2),
                               "max_abs_r_held_minus_r_mono": float(
                                   np.max(np.abs(held[:, :3] - mono.r)))},
            "fmusim_cvode": rows}


def _line(row: dict[str, Any]) -> str:
    if row["rc"] != 0:
        return f"rtol {row['rtol']:g}: fmusim failed (exit {row['rc']}): {row.get('log', '')}"
    return (f"rtol {row['rtol']:g}: max |r - r_mono| {row['max_abs_r_minus_r_mono']:.3e} m, "
            f"max |r - r_held| {row['max_abs_r_minus_r_held']:.3e} m, {row['wall_s']:.1f} s")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m cosim.bench.integrators",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tools", type=Path, default=None,
                        help="folder with a built fmusim (the benchmark ends without one)")
    parser.add_argument("--fmus", type=Path, default=None,
                        help="folder of the project's FMUs (default: where auv-cosim builds "
                             "them; built if missing)")
    parser.add_argument("--stop", type=float, default=2.0, help="stop time in s (default 2)")
    parser.add_argument("--tolerances", type=float, nargs="+", default=list(TOLERANCES),
                        help="CVODE's relative tolerances (default 1e-6 1e-8 1e-10)")
    parser.add_argument("--output-interval", type=float, default=None,
                        help="fmusim's output interval, where it sets the inputs (default: the "
                             "sampling step Ts = 2e-4 s, the rows of the input file)")
    parser.add_argument("--json", type=Path, default=ROOT / "results" / "integrators.json",
                        help="where the figures are written (default results/integrators.json)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    exe = args.tools / "fmusim" if args.tools is not None else None
    if exe is None or not (exe.is_file() and os.access(exe, os.X_OK)):
        where = "no --tools folder given" if exe is None else f"{exe} is not an executable"
        print(f"cosim.bench.integrators: skipped: {where} (give --tools DIR with a built "
              f"fmusim of the Reference FMUs)")
        return 0
    if not (args.stop > 0 and all(r > 0 for r in args.tolerances)
            and (args.output_interval is None or args.output_interval > 0)):
        print("cosim.bench.integrators: --stop, --output-interval and every --tolerances value "
              "must be > 0", file=sys.stderr)
        return 2
    from cosim.scenario.resolver import ensure_project_fmus

    fmu_dir = ensure_project_fmus(args.fmus)
    figures = compare(exe, fmu_dir, args.stop, args.tolerances, args.output_interval)
    write_json(figures, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
