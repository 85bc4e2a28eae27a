"""Fingerprints of what the project computes, to show a redesign changed nothing.

Each case runs a command of ``auv-cosim`` in a fresh process (the command
line is the contract, whatever the code behind it) and hashes what it
recorded: the arrays of a run's ``result.npz`` (names, units and data; not the
metadata, which holds paths), a campaign's rows and a sweep's table with the
columns that change from run to run left out (wall and FMU times, process
ids).  Run it on two trees and compare::

    python -m cosim.bench.fingerprints --json before.json          # on the old tree
    python -m cosim.bench.fingerprints --compare before.json       # on the new one

(``PYTHONPATH=OLD python NEW/cosim/bench/fingerprints.py --json before.json``
runs the cases on a tree that does not have this file yet.)

It prints one line per case and exits 1 when a fingerprint differs.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

#: columns of a sweep's table and a campaign's rows that differ between two
#: runs of the same thing
VOLATILE = ("wall_time", "sim_wall_time", "fmu_time", "pid")

GS = ["--algorithm", "gauss-seidel"]
EVENT = '\n[[events]]\ntime = 0.5\nadd = { "plant.tau[1]" = 20.0 }\n' \
        '\n[[events]]\ntime = 1.0\nadd = { "plant.delta[3]" = -5.0 }\n'
MULTI_RATE = ["--set", "components.trajectory.rate=5", "--set", "components.disturbance.rate=5"]

#: name -> (the auv-cosim arguments after the scenario, the text appended to a
#: copy of TEST3.toml or None for the scenario named first)
RUNS: dict[str, tuple[list[str], str | None]] = {
    "TEST1": (["TEST1"], None),
    "TEST2": (["TEST2"], None),
    "TEST3": (["TEST3"], None),
    "TEST4": (["TEST4"], None),
    "TEST3 gauss-seidel": (["TEST3", *GS], None),
    "TEST3 multi-rate": (["TEST3", "--stop", "2", *MULTI_RATE], None),
    "TEST3 multi-rate gauss-seidel": (["TEST3", "--stop", "2", *GS, *MULTI_RATE], None),
    "TEST3 timed events jacobi": (["--stop", "2"], EVENT),
    "TEST3 timed events gauss-seidel": (["--stop", "2", *GS], EVENT),
    "TEST3 input derivatives order 3": (["TEST3", "--set", "experiment.derivative_order=3"],
                                        None),
    "TEST3 input derivatives gauss-seidel": (["TEST3", "--stop", "2", *GS, "--set",
                                              "experiment.derivative_order=2"], None),
}
MONOLITHIC = ("TEST1", "TEST2", "TEST3", "TEST4")


def _auv(args: Sequence[str], cwd: Path) -> None:
    """Run ``auv-cosim ARGS`` in a fresh interpreter of this Python; raise
    with its output when it fails."""
    cmd = [sys.executable, "-m", "cosim", *args]
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True,
                       env={**os.environ, "AUV_PROGRESS": "0"})
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} exited {p.returncode}:\n{p.stdout}{p.stderr}")


def npz_digest(path: Path) -> str:
    """sha256 of the arrays of an ``.npz`` other than ``metadata``, in name order."""
    h = hashlib.sha256()
    with np.load(path, allow_pickle=False) as z:
        for name in sorted(z.files):
            if name == "metadata":
                continue
            a = np.ascontiguousarray(z[name])
            h.update(f"{name}:{a.dtype.str}:{a.shape}\n".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def table_digest(text: str) -> str:
    """sha256 of a CSV table with the volatile columns left out."""
    rows = list(csv.reader(io.StringIO(text)))
    keep = [i for i, c in enumerate(rows[0]) if c not in VOLATILE]
    return hashlib.sha256("\n".join(",".join(r[i] for i in keep if i < len(r))
                                    for r in rows).encode()).hexdigest()


def rows_digest(files: Sequence[Path]) -> str:
    """sha256 of JSON rows (one file each) with the volatile keys left out."""
    h = hashlib.sha256()
    for f in sorted(files, key=lambda p: p.name):
        row = json.loads(f.read_text())
        row = {k: v for k, v in row.items() if k not in VOLATILE}
        h.update(f.name.encode() + json.dumps(row, sort_keys=True).encode())
    return h.hexdigest()


def _run_case(args: list[str], extra: str | None, tmp: Path) -> str:
    out = tmp / "out"
    if extra is not None:
        from cosim.scenario.resolver import shipped_scenario
        text = shipped_scenario("TEST3").read_text() + extra
        scenario = tmp / "TEST3-case.toml"
        scenario.write_text(text)
        # the copy names the project's FMUs, found as for a shipped scenario
        args = [str(scenario), *args]
    _auv(["run", *args, "--no-plots", "--out", str(out)], tmp)
    return npz_digest(out / "result.npz")


def _monolithic_case(test: str, tmp: Path) -> str:
    out = tmp / "out"
    _auv(["reference", test, "--no-plots", "--out", str(out)], tmp)
    return npz_digest(out / "result.npz")


def _campaign_case(tmp: Path) -> str:
    out = tmp / "out"
    _auv(["campaign", "run", "--seeds", "0:3", "--workers", "1", "--t-end", "2",
          "--out", str(out)], tmp)
    return rows_digest(list((out / "runs").glob("*.json")))


def _scenario_campaign_case(tmp: Path) -> str:
    out = tmp / "out"
    _auv(["campaign", "run", "--scenario", "TEST3", "--param", "plant.W=normal:0.05",
          "--param", "actuator.H=uniform:0.3", "--metric", "steady=absmax:controller.e_r:1:2",
          "--seeds", "0:2", "--workers", "1", "--t-end", "2", "--out", str(out)], tmp)
    return rows_digest(list((out / "runs").glob("*.json")))


def _sweep_case(tmp: Path) -> str:
    out = tmp / "out"
    _auv(["sweep", "TEST3", "--grid", "experiment.step=8e-4,4e-4", "--grid",
          "plant.solver=rk4,dopri5", "--reference", "experiment.step=2e-4",
          "--set", "experiment.stop=1", "--workers", "1", "--no-plots", "--out", str(out)], tmp)
    return table_digest((out / "sweep.csv").read_text())


def _monolithic_sweep_case(tmp: Path) -> str:
    out = tmp / "out"
    _auv(["sweep", "monolithic:TEST3", "--grid", "experiment.step=8e-4,4e-4", "--reference",
          "experiment.step=2e-4", "--set", "experiment.stop=1", "--workers", "1", "--no-plots",
          "--out", str(out)], tmp)
    return table_digest((out / "sweep.csv").read_text())


def cases() -> dict[str, Callable[[Path], str]]:
    """Every case by name: a function of a fresh temporary folder that
    returns the fingerprint."""
    out: dict[str, Callable[[Path], str]] = {}
    for name, (args, extra) in RUNS.items():
        out[name] = lambda tmp, a=args, e=extra: _run_case(list(a), e, tmp)
    for test in MONOLITHIC:
        out[f"monolithic {test}"] = lambda tmp, t=test: _monolithic_case(t, tmp)
    out["TEST 4 campaign rows (monolithic, seeds 0-2)"] = _campaign_case
    out["scenario campaign rows (TEST3, seeds 0-1)"] = _scenario_campaign_case
    out["sweep table (TEST3, step x solver)"] = _sweep_case
    out["sweep table (monolithic TEST3)"] = _monolithic_sweep_case
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cosim.bench.fingerprints",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path, help="write the fingerprints to this file")
    ap.add_argument("--compare", type=Path, help="compare with the fingerprints in this file")
    ap.add_argument("--only", action="append", default=[],
                    help="run only the cases whose name contains this text (repeatable)")
    a = ap.parse_args(argv)
    before = json.loads(a.compare.read_text()) if a.compare else {}
    found: dict[str, str] = {}
    differ = failed = 0
    for name, case in cases().items():
        if a.only and not any(s in name for s in a.only):
            continue
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="auv-fp-") as tmp:
            try:
                found[name] = case(Path(tmp))
            except RuntimeError as exc:
                found[name] = f"failed: {exc}"
        mark = ""
        failed += found[name].startswith("failed")
        if name in before:
            same = before[name] == found[name]
            differ += not same
            mark = "  same" if same else f"  DIFFERS (before {before[name][:16]})"
        print(f"{found[name][:16]}  {time.perf_counter() - t0:5.1f} s  {name}{mark}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(found, indent=1) + "\n")
    if a.compare:
        missing = sorted(set(before) - set(found)) if not a.only else []
        for name in missing:
            print(f"missing: {name}")
        print(f"{len(found) - differ} of {len(found)} the same" + (f", {len(missing)} missing"
                                                                   if missing else ""))
        return 1 if differ or missing or failed else 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
