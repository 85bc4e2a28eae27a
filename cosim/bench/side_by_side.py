"""TEST 3 side by side: the monolithic reference, this master on the exported
``.ssp``, the hand loop of :mod:`cosim.bench.master` on the same FMUs, and
the exported system in the SSP tools of :mod:`cosim.bench.ssp`.

Every run is a fresh process (``python -m cosim.bench.side_by_side --child
NAME JOB OUT``) whose wall time runs from loading the system (the kernels,
the ``.ssp``, the FMUs) to the end of its run; the rounds alternate the
runs, so that a noisy spell of a shared machine hits all of them, and the
best of each is kept.  A tool that is not installed is skipped, and the
output says so.  Printed as ratios to the monolithic run, written as JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..errors import CosimError
from ..progress import progress_bar
from ..scenario.resolver import scenarios_dir
from . import write_json
from .ssp import PEERS, Job, Peer, Recording, prepared_job, run_master

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = scenarios_dir() / "TEST3.toml"
#: what every run of the exported system records at every step
SIGNALS = [f"plant.r[{i}]" for i in range(1, 4)]


class BenchmarkError(CosimError):
    """A run of the side-by-side benchmark failed."""


def run_monolithic(job: Job) -> Recording:
    """The monolithic reference (no FMI) over the job's time."""
    from ..reference.monolithic import simulate

    t0 = time.perf_counter()
    res = simulate("TEST3", t_end=job.stop)
    return Recording(np.empty(0), np.empty((0, 0)), time.perf_counter() - t0, res.wall_time)


def run_hand_loop(job: Job) -> Recording:
    """The hand-written loop over the raw FMI calls of the project's FMUs.
    Its first steps load the FMUs' compiled kernels (the master does that
    in its initialization): ten steps run first, inside the wall time, so
    that the stepping time is the loop's own."""
    from .master import hand_loop

    t0 = time.perf_counter()
    hand_loop(Path(job.fmu_dir), 10 * job.step, job.step)
    loop = hand_loop(Path(job.fmu_dir), job.stop, job.step)
    return Recording(np.empty(0), np.empty((0, 0)), time.perf_counter() - t0, loop)


#: every run, by name: how it runs a job (in the fresh process)
RUNS: dict[str, Callable[[Job], Recording]] = {
    "monolithic": run_monolithic, "master": run_master, "hand-loop": run_hand_loop,
    **{name: p.run for name, p in PEERS.items()}}

#: how each run exchanges values between the components
EXCHANGE = {"monolithic": "one model", "master": "feedthrough", "hand-loop": "feedthrough",
            **{name: "feedthrough" if p.feedthrough else "zero-order hold"
               for name, p in PEERS.items()}}
#: runs also made with every FMU call through the Python slaves
#: (``AUV_FMU_FAST=0``: the FMUs as they were before their compiled path)
PYTHON_FMUS = ("master", "libcosim")
PYTHON_SUFFIX = " (Python FMUs)"
for _name in PYTHON_FMUS:
    RUNS[_name + PYTHON_SUFFIX] = RUNS[_name]
    EXCHANGE[_name + PYTHON_SUFFIX] = EXCHANGE[_name]


def _environment(name: str = "") -> dict[str, str]:
    """This process's environment with the project importable (also when it
    is not installed); the FMUs' compiled path off for a ``(Python FMUs)`` run."""
    path = os.environ.get("PYTHONPATH")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + (os.pathsep + path if path else "")}
    if name.endswith(PYTHON_SUFFIX):
        env["AUV_FMU_FAST"] = "0"
    return env


def unavailable(peer: Peer) -> str | None:
    """Why the peer cannot run here (its module does not import, in a fresh
    process, with the reason and how to install it), or None."""
    proc = subprocess.run([sys.executable, "-c", f"import {peer.module}"], capture_output=True,
                          text=True, env=_environment())
    if proc.returncode == 0:
        return None
    lines = proc.stderr.strip().splitlines()
    return (f"{peer.name}: 'import {peer.module}' fails ({lines[-1] if lines else proc.returncode})"
            f"; install: {peer.install}")


def run_fresh(name: str, job: Job, workdir: Path, timeout: float = 900) -> tuple[Recording, float]:
    """``RUNS[name]`` on ``job`` in a fresh process: its recording, and the
    process's whole duration (interpreter start and imports included)."""
    folder = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=workdir))
    job_file, out = folder / "job.json", folder / "recording.npz"
    job_file.write_text(json.dumps(job.as_dict()))
    cmd = [sys.executable, "-m", "cosim.bench.side_by_side", "--child", name, str(job_file),
           str(out)]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=_environment(name),
                              timeout=timeout, cwd=folder)
    except subprocess.TimeoutExpired:
        raise BenchmarkError(f"{name}: no result within {timeout:g} s") from None
    process = time.perf_counter() - t0
    if proc.returncode != 0 or not out.exists():
        tail = "\n".join(proc.stderr.strip().splitlines()[-12:])
        raise BenchmarkError(f"{name}: the run failed (exit status {proc.returncode}):\n{tail}")
    with np.load(out) as z:
        meta = json.loads(str(z["meta"]))
        rec = Recording(z["t"], z["values"], meta["wall_s"], meta["run_s"], meta["readback"])
    return rec, process


def _child(name: str, job_file: str, out: str) -> None:
    """The fresh process: run, and write the recording."""
    rec = RUNS[name](Job(**json.loads(Path(job_file).read_text())))
    meta = {"wall_s": rec.wall_s, "run_s": rec.run_s, "readback": rec.readback}
    np.savez(out, t=rec.t, values=rec.values, meta=json.dumps(meta))


def _entry(name: str, runs: list[tuple[Recording, float]], mono: dict[str, Any] | None
           ) -> dict[str, Any]:
    """The figures of one run over the rounds: the best wall time, and its
    ratios to the monolithic run's."""
    best, process = min(runs, key=lambda r: r[0].wall_s)
    e = {"wall_s": best.wall_s, "wall_all_s": [r.wall_s for r, _ in runs],
         "stepping_s": best.run_s, "process_s": process, "rows": int(len(best.t)),
         "exchange": EXCHANGE[name]}
    if mono is not None:
        e["wall_over_monolithic"] = best.wall_s / mono["wall_s"]
        e["stepping_over_monolithic"] = (best.run_s / mono["stepping_s"]
                                         if best.run_s is not None else None)
    return e


def run_side_by_side(stop: float = 2.0, repeat: int = 3, fmu_dir: Path | None = None,
                     names: Sequence[str] | None = None) -> dict[str, Any]:
    """Export TEST 3 with ``stop`` and run every entry (or ``names``) in
    fresh processes, ``repeat`` alternating rounds; the figures as a dict."""
    from ..scenario import apply_overrides, ensure_project_fmus, load_scenario
    from ..ssp import export_ssp

    fmu_dir = ensure_project_fmus(fmu_dir)
    sc = apply_overrides(load_scenario(SCENARIO, fmu_dir=fmu_dir), {"experiment.stop": stop})
    step = sc.settings.step
    wanted = list(names or RUNS)
    with tempfile.TemporaryDirectory(prefix="side-by-side-") as tmp:
        work = Path(tmp)
        ssp = export_ssp(sc, work / "TEST3.ssp")
        base = Job(ssp=str(ssp), stop=stop, step=step, signals=SIGNALS, fmu_dir=str(fmu_dir))
        jobs: dict[str, Job] = {}
        skipped: dict[str, str] = {}
        for name in wanted:
            peer = PEERS.get(name.removesuffix(PYTHON_SUFFIX))
            why = unavailable(peer) if peer is not None else None
            if why:
                skipped[name] = why
            else:
                jobs[name] = prepared_job(peer, base, work) if peer is not None else base
        # compiled kernels and FMU caches warm before the first timed round
        run_fresh("master", Job(**{**base.as_dict(), "stop": 10 * step}), work)
        rounds: dict[str, list[tuple[Recording, float]]] = {n: [] for n in jobs}
        with progress_bar(repeat * len(jobs), "side by side", "run") as bar:
            for _ in range(repeat):
                for name, job in jobs.items():
                    bar.set_postfix_str(name)
                    rounds[name].append(run_fresh(name, job, work))
                    bar.update()
    mono = _entry("monolithic", rounds["monolithic"], None) if "monolithic" in rounds else None
    entries = {name: _entry(name, runs, mono) for name, runs in rounds.items()}
    return {
        "benchmark": f"TEST 3 side by side: {stop:g} s at {step:g} s, fresh processes, wall time "
                     f"from loading to the end of the run, best of {repeat} alternating rounds",
        "stop_s": stop, "step_s": step, "steps": int(round(stop / step)), "repeat": repeat,
        "signals": SIGNALS, "entries": entries, "skipped": skipped,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "platform": platform.platform()},
    }


def _ratio(x: float | None) -> str:
    return f"{x:8.1f}x" if x is not None else f"{'':9s}"


def print_figures(r: dict[str, Any]) -> None:
    print(f"{r['benchmark']}: {r['steps']} steps")
    print(f"  {'':18s} {'wall (s)':>9s} {'/ mono':>9s} {'stepping':>9s} {'/ mono':>9s}  exchange")
    for name, e in r["entries"].items():
        stepping = f"{e['stepping_s']:9.3f}" if e["stepping_s"] is not None else f"{'-':>9s}"
        print(f"  {name:18s} {e['wall_s']:9.3f} {_ratio(e.get('wall_over_monolithic'))} "
              f"{stepping} {_ratio(e.get('stepping_over_monolithic'))}  {e['exchange']}")
    for name, why in r["skipped"].items():
        print(f"  skipped {why}")


def main(stop: float = 2.0, repeat: int = 3, json_path: str | Path | None = None,
         fmu_dir: Path | None = None) -> dict[str, Any]:
    """Run, print the figures, write them as JSON."""
    r = run_side_by_side(stop=stop, repeat=repeat, fmu_dir=fmu_dir)
    print_figures(r)
    write_json(r, json_path)
    return r


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="python -m cosim.bench.side_by_side",
                                description="One run of the side-by-side benchmark (internal).")
    p.add_argument("--child", nargs=3, metavar=("NAME", "JOB", "OUT"), required=True)
    _child(*p.parse_args().child)
