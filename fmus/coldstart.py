"""First use of each FMU in a new host: ``python -m fmus.coldstart DIR [DIR ...]``.

For each FMU of each folder ``DIR`` (``auv-cosim build-fmus --out DIR``):
a fresh Python process with a fresh ``HOME``, ``XDG_CACHE_HOME`` and
``AUV_NUMBA_CACHE`` (empty temporary folders) and no ``PYTHONPATH`` loads
the FMU with fmpy alone, as any host would, and times ``fmi2Instantiate``,
``fmi2SetupExperiment`` + ``fmi2EnterInitializationMode`` +
``fmi2ExitInitializationMode`` and one ``fmi2DoStep`` (by then every kernel
the FMU uses is loaded or compiled): **cold**.  Then a second fresh process
with the same folders does the same: **warm** (what a host pays from the
second run on).  ``compiled`` counts the files numba wrote to the empty
cache during the cold run (0: nothing was compiled); ``log`` keeps the
FMU's warnings and errors (a shipped kernel that was not used says why).

To compare with another build (say the code before a change), build it into
another folder (``git archive <commit> | tar -x -C /tmp/old && cd /tmp/old
&& python -m fmus.build --out /tmp/fmus-old``) and name both folders.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Sequence

from .build import FMUS
from .location import default_fmu_dir

#: run in the fresh process: fmpy only (nothing of this project is imported
#: before the FMU imports it); prints one JSON line
CHILD = r"""
import ctypes, json, sys, time
t_start = time.perf_counter()
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE)
from fmpy import calloc, free
fmu, unzip = sys.argv[1], sys.argv[2]
md = read_model_description(fmu)
extract(fmu, unzipdir=unzip)
log = []
def logger(env, instance, status, category, message):
    if status >= 1 or category == b"logStatusWarning":
        log.append(message.decode(errors="replace"))
cb = fmi2CallbackFunctions()
cb.logger = fmi2CallbackLoggerTYPE(logger)
cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="coldstart")
t0 = time.perf_counter()
s.instantiate(callbacks=cb, loggingOn=True)
t1 = time.perf_counter()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
t2 = time.perf_counter()
s.doStep(0.0, 2e-4)
t3 = time.perf_counter()
s.terminate()
s.freeInstance()
print(json.dumps({"instantiate_s": t1 - t0, "initialize_s": t2 - t1, "step_s": t3 - t2,
                  "first_use_s": t3 - t0, "process_s": t3 - t_start, "log": log}))
"""


def _files(folder: Path) -> int:
    return sum(len(files) for _, _, files in os.walk(folder))


def fresh_env(home: Path, **extra: str) -> dict[str, str]:
    """This process's environment for a new host at ``home``: ``HOME`` and
    ``XDG_CACHE_HOME`` there, no ``PYTHONPATH``, no numba settings, then ``extra``."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "AUV_NUMBA_CACHE", "XDG_CACHE_HOME")
           and not k.startswith("NUMBA_")}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / "cache"), **extra)
    return env


def first_use(fmu: Path, home: Path, **extra: str) -> dict[str, Any]:
    """One fresh process using ``fmu`` with ``home`` as its HOME and caches
    (and the environment variables ``extra``)."""
    numba_cache = home / "numba"
    env = fresh_env(home, AUV_NUMBA_CACHE=str(numba_cache), **extra)
    before = _files(numba_cache) if numba_cache.exists() else 0
    with tempfile.TemporaryDirectory(prefix="auv2sm_unzip_") as unzip:
        proc = subprocess.run([sys.executable, "-c", CHILD, str(fmu), unzip], env=env,
                              cwd=home, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"fmus.coldstart: {fmu} failed its first use (rc {proc.returncode}):"
                         f"\n{proc.stdout}{proc.stderr}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["compiled"] = (_files(numba_cache) if numba_cache.exists() else 0) - before
    return result


def measure(fmu: Path, repeat: int = 1) -> dict[str, Any]:
    """Cold then warm first use of ``fmu`` (a fresh temporary HOME each
    time), ``repeat`` times; the run of the median cold time and that of
    the median warm time (the slower middle one for an even ``repeat``),
    with every time in ``cold_s`` and ``warm_s``."""
    runs = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="auv2sm_home_") as tmp:
            home = Path(tmp)
            (home / "cache").mkdir()
            (home / "numba").mkdir()
            runs.append((first_use(fmu, home), first_use(fmu, home)))
    colds = sorted(runs, key=lambda r: r[0]["first_use_s"])
    warms = sorted(runs, key=lambda r: r[1]["first_use_s"])
    return {"size_bytes": fmu.stat().st_size, "cold": colds[len(runs) // 2][0],
            "warm": warms[len(runs) // 2][1],
            "cold_s": [r[0]["first_use_s"] for r in runs],
            "warm_s": [r[1]["first_use_s"] for r in runs]}


def build_parser(prog: str = "python -m fmus.coldstart") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="First instantiate + initialize + one step of each FMU in a fresh "
                    "process with an empty cache and a fresh HOME (cold), then again with "
                    "the caches the first made (warm).")
    parser.add_argument("folders", type=Path, nargs="*", default=None,
                        help="folders with the five FMUs (default: where build-fmus writes "
                        "them: $AUV_FMU_DIR, build/fmus of the checkout, else "
                        "~/.cache/auv2sm/fmus)")
    parser.add_argument("--only", nargs="+", choices=list(FMUS), default=list(FMUS),
                        metavar="NAME", help="only these FMUs")
    parser.add_argument("--repeat", type=int, default=1,
                        help="measure each FMU this many times and report the median "
                             "(default 1)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "python -m fmus.coldstart") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    args.folders = args.folders or [default_fmu_dir()]
    if args.repeat < 1:
        parser.error(f"--repeat: must be >= 1, got {args.repeat}")
    results: dict[str, Any] = {}
    for folder in args.folders:
        for name in args.only:
            fmu = folder / f"{name}.fmu"
            if not fmu.is_file():
                raise SystemExit(f"{fmu} not found: build the FMUs first (python -m fmus.build "
                                 f"--out {folder})")
        results[str(folder)] = {}
        for name in args.only:
            r = measure(folder / f"{name}.fmu", args.repeat)
            results[str(folder)][name] = r
            c, w = r["cold"], r["warm"]
            print(f"{str(folder):28s} {name:13s} {r['size_bytes'] / 1e6:5.2f} MB  cold "
                  f"{c['first_use_s']:6.2f} s (instantiate {c['instantiate_s']:5.2f}, "
                  f"init {c['initialize_s']:5.2f}, step {c['step_s']:5.2f}; "
                  f"{c['compiled']} cache files written)  warm {w['first_use_s']:5.2f} s"
                  + (f"  (median of {args.repeat})" if args.repeat > 1 else ""),
                  flush=True)
            for line in c["log"]:
                print(f"    log: {line}")
    if args.json is not None:
        args.json.write_text(json.dumps({"python": sys.version, "results": results}, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
