"""How long the commands take as a user sees them: the whole process, from
starting Python to its exit, against the computation the command reports.

``auv-cosim benchmark --commands`` runs each command of :data:`COMMANDS`
in a fresh process of this checkout, the commands in turn for ``repeat``
rounds (so that a busy spell of a shared machine hits all of them), after
one warm-up round that fills the caches (FMUs, compiled kernels); prints
the best and the median wall time of each, the median processor time and
the computation the command reports, and writes them as JSON.
"""
from __future__ import annotations

import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ..progress import progress_bar
from . import write_json

ROOT = Path(__file__).resolve().parents[2]

#: the commands timed (arguments of ``auv-cosim``; ``{out}`` is a scratch folder)
COMMANDS = {
    "run TEST3 (plots)": ["run", "scenarios/TEST3.toml", "--out", "{out}/run"],
    "run TEST3 --no-plots": ["run", "scenarios/TEST3.toml", "--no-plots", "--out",
                             "{out}/run-np"],
    "reference TEST3 (plots)": ["reference", "TEST3", "--out", "{out}/ref"],
    "reference TEST3 --no-plots": ["reference", "TEST3", "--no-plots", "--out", "{out}/ref-np"],
    "--help": ["--help"],
}

#: what the commands print about their computation (seconds)
COMPUTATION = [re.compile(r"steps in ([0-9.]+) s of stepping"),
               re.compile(r"with \w+ in ([0-9.]+) s \(real-time factor")]


def run_once(args: list[str], out: str) -> tuple[float, float, float | None]:
    """Whole-process wall time of ``auv-cosim args``, its processor time
    (user and system, less disturbed by other work on the machine than the
    wall time) and the computation's time it reports (None when it reports
    none)."""
    argv = [sys.executable, "-m", "cosim", *(a.format(out=out) for a in args)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    done = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    cpu = _children_cpu() - cpu0
    if done.returncode != 0:
        raise RuntimeError(f"auv-cosim {' '.join(args)} failed ({done.returncode}): "
                           f"{done.stderr.strip()[-500:]}")
    for pattern in COMPUTATION:
        m = pattern.search(done.stdout)
        if m:
            return wall, cpu, float(m.group(1))
    return wall, cpu, None


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_benchmark(repeat: int = 5) -> dict[str, Any]:
    """Time every command ``repeat`` times, in alternating rounds."""
    walls: dict[str, list[float]] = {name: [] for name in COMMANDS}
    cpus: dict[str, list[float]] = {name: [] for name in COMMANDS}
    computed: dict[str, list[float]] = {name: [] for name in COMMANDS}
    with tempfile.TemporaryDirectory(prefix="auv-commands-") as out:
        with progress_bar((repeat + 1) * len(COMMANDS), "commands", "run") as bar:
            for round_ in range(repeat + 1):
                for name, args in COMMANDS.items():
                    bar.set_postfix_str(name)
                    wall, cpu, comp = run_once(args, out)
                    if round_ > 0:  # the first round warms the caches
                        walls[name].append(wall)
                        cpus[name].append(cpu)
                        if comp is not None:
                            computed[name].append(comp)
                    bar.update()
    return {
        "benchmark": f"whole-process wall time of the commands, best and median of {repeat} "
                     f"alternating rounds after a warm-up round",
        "commands": {name: {"argv": ["auv-cosim", *COMMANDS[name]],
                            "best_s": min(w), "median_s": statistics.median(w), "all_s": w,
                            "cpu_median_s": statistics.median(cpus[name]),
                            "computation_median_s": (statistics.median(computed[name])
                                                     if computed[name] else None)}
                     for name, w in walls.items()},
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "platform": platform.platform(),
                    "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None},
    }


def main(repeat: int = 5, json_path: str | Path | None = None) -> dict[str, Any]:
    res = run_benchmark(repeat)
    print(res["benchmark"])
    print(f"  {'command':28s} {'best (s)':>9s} {'median (s)':>11s} {'cpu (s)':>8s} "
          f"{'computation (s)':>16s}")
    for name, r in res["commands"].items():
        comp = r["computation_median_s"]
        print(f"  {name:28s} {r['best_s']:9.2f} {r['median_s']:11.2f} {r['cpu_median_s']:8.2f} "
              f"{'-' if comp is None else f'{comp:.2f}':>16s}")
    write_json(res, json_path)
    return res
