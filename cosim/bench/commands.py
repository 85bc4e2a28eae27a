"""How long the commands take as a user sees them: the whole process, from
starting Python to its exit, against the computation the command reports.

``auv-cosim benchmark --commands`` runs each command of :data:`COMMANDS`
in a fresh process of this checkout, the commands in turn for ``repeat``
rounds (so that a busy spell of a shared machine hits all of them), after
one warm-up round that fills the caches (FMUs, compiled kernels); prints
the best and the median wall time of each, the median processor time and
the computation the command reports, and writes them as JSON.  With
``--against TREE`` (another checkout of the project, e.g. a ``git worktree``
of an earlier commit) each round runs every command in both trees, one
after the other, so that the two columns come from the same spells of the
machine.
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

from ..errors import CosimError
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

#: Python's switch that keeps it from writing bytecode: every process then
#: compiles the project's sources again (0.3-0.6 s a command here), so the
#: commands are timed without it, as Python runs by default
NO_BYTECODE = "PYTHONDONTWRITEBYTECODE"

#: what the commands print about their computation (seconds)
COMPUTATION = [re.compile(r"steps in ([0-9.]+) s of stepping"),
               re.compile(r"with \w+ in ([0-9.]+) s \(real-time factor")]


def run_once(args: list[str], out: str, root: Path = ROOT) -> tuple[float, float, float | None]:
    """Whole-process wall time of ``auv-cosim args`` in the checkout
    ``root``, its processor time (user and system, its children's included;
    less disturbed by other work on the machine than the wall time) and the
    computation's time it reports (None when it reports none)."""
    argv = [sys.executable, "-m", "cosim", *(a.format(out=out) for a in args)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(root)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    env.pop(NO_BYTECODE, None)  # as Python runs by default: the compiled sources kept
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    done = subprocess.run(argv, cwd=root, env=env, capture_output=True, text=True)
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


def checkout(path: str | Path) -> Path:
    """``path`` as a checkout of the project to time (``--against``)."""
    root = Path(path).expanduser().resolve()
    if not (root / "cosim" / "__main__.py").is_file() or not (root / "scenarios").is_dir():
        raise CosimError(f"--against {path}: not a checkout of this project (no cosim/__main__.py "
                         f"and scenarios/ in it); give one, e.g. made by 'git worktree add "
                         f"../before HEAD~1'")
    return root


def run_benchmark(repeat: int = 5, against: Path | None = None) -> dict[str, Any]:
    """Time every command ``repeat`` times, in alternating rounds, in this
    checkout and (``against``) another one."""
    trees = {"this": ROOT, **({"against": against} if against is not None else {})}
    walls = {tree: {name: [] for name in COMMANDS} for tree in trees}
    cpus = {tree: {name: [] for name in COMMANDS} for tree in trees}
    computed = {tree: {name: [] for name in COMMANDS} for tree in trees}
    with tempfile.TemporaryDirectory(prefix="auv-commands-") as out:
        with progress_bar((repeat + 1) * len(COMMANDS) * len(trees), "commands", "run") as bar:
            for round_ in range(repeat + 1):
                for name, args in COMMANDS.items():
                    for tree, root in trees.items():
                        bar.set_postfix_str(f"{name} ({tree})" if against else name)
                        wall, cpu, comp = run_once(args, f"{out}/{tree}", root)
                        if round_ > 0:  # the first round warms the caches
                            walls[tree][name].append(wall)
                            cpus[tree][name].append(cpu)
                            if comp is not None:
                                computed[tree][name].append(comp)
                        bar.update()
    res = {
        "benchmark": f"whole-process wall time of the commands, best and median of {repeat} "
                     f"alternating rounds after a warm-up round",
        "commands": _figures(walls["this"], cpus["this"], computed["this"]),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "platform": platform.platform(),
                    "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
                    "bytecode": f"written ({NO_BYTECODE} unset for the commands)"
                    if os.environ.get(NO_BYTECODE) else "written"},
    }
    if against is not None:
        res["against"] = {"checkout": str(against),
                          "commands": _figures(walls["against"], cpus["against"],
                                               computed["against"])}
    return res


def _figures(walls: dict[str, list[float]], cpus: dict[str, list[float]],
             computed: dict[str, list[float]]) -> dict[str, Any]:
    return {name: {"argv": ["auv-cosim", *COMMANDS[name]],
                   "best_s": min(w), "median_s": statistics.median(w), "all_s": w,
                   "cpu_median_s": statistics.median(cpus[name]),
                   "computation_median_s": (statistics.median(computed[name])
                                            if computed[name] else None)}
            for name, w in walls.items()}


def main(repeat: int = 5, json_path: str | Path | None = None,
         against: str | Path | None = None) -> dict[str, Any]:
    tree = checkout(against) if against is not None else None
    res = run_benchmark(repeat, tree)
    print(res["benchmark"])
    if os.environ.get(NO_BYTECODE):
        print(f"  (${NO_BYTECODE} is set here; the commands ran without it, as Python runs by "
              f"default)")
    tables = ({"": res["commands"]} if tree is None else
              {f"against {tree}": res["against"]["commands"], "this checkout": res["commands"]})
    for label, figures in tables.items():
        if label:
            print(f"  {label}:")
        print(f"  {'command':28s} {'best (s)':>9s} {'median (s)':>11s} {'cpu (s)':>8s} "
              f"{'computation (s)':>16s}")
        for name, r in figures.items():
            comp = r["computation_median_s"]
            print(f"  {name:28s} {r['best_s']:9.2f} {r['median_s']:11.2f} "
                  f"{r['cpu_median_s']:8.2f} {'-' if comp is None else f'{comp:.2f}':>16s}")
    write_json(res, json_path)
    return res
