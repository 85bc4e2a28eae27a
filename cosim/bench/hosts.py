"""The FMUs in other hosts, as a new user runs them: ``python -m
cosim.bench.hosts --tools DIR [--builds default standalone]``.

Each host runs ``AUVPlant.fmu`` for ``--steps`` steps of 2e-4 s in a fresh
process with a clean environment (only ``HOME``, a new empty folder, so that
numba's cache is empty: the time is that of a first instantiate) and either
no setup or the one ``python -m fmus.hostenv`` prints.  The hosts: fmusim
and the FMU Compliance Checker (from ``DIR``, e.g. a build of the Reference
FMUs' fmusim and of fmuCheck; left out if absent), the project's C host
(``tests/c_host.c``, compiled with gcc), fmpy and libcosim (libcosimpy) in
a Python child.  Each row gives the exit code, the wall time of the process
(its first instantiate dominates it) and the largest difference of the
final state (r, quat, nu) from fmpy's in this process, the master's
reference.  Then, for each of the project's FMUs with no environment set (the
user's HOME, a warm cache): its size, fmusim's exit code and fmuCheck's
counts of warnings and errors, of co-simulation and, for AUVPlant and
Actuator, of model exchange.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
C_HOST = ROOT / "tests" / "c_host.c"
TS = 2e-4
STATE = [f"r[{i}]" for i in range(1, 4)] + [f"quat[{i}]" for i in range(1, 5)] + \
    [f"nu[{i}]" for i in range(1, 7)]
#: the C host's constant heave force (tests/c_host.c)
C_HOST_TAU3 = 80.0

_FMPY_CHILD = r"""
import sys, json
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu, steps, h = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier="AUVPlant",
              instanceName="p")
s.instantiate(); s.setupExperiment(startTime=0.0)
s.enterInitializationMode(); s.exitInitializationMode()
for k in range(steps):
    s.doStep(k * h, h)
print(json.dumps(s.getReal([vr[n] for n in json.loads(sys.argv[4])])))
s.terminate(); s.freeInstance()
"""

_LIBCOSIM_CHILD = r"""
import sys, json
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.ERROR)
fmu, steps, h = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
ex = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
i = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name="p"))
last = CosimObserver.create_last_value()
ex.add_observer(last)
refs = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
ex.step(steps)
print(json.dumps(list(last.last_real_values(i, [refs[n] for n in json.loads(sys.argv[4])]))))
"""


def master_state(fmu: Path, steps: int, tau3: float = 0.0) -> np.ndarray:
    """The final state by fmpy in this process (the master's reference)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier="AUVPlant",
                  instanceName="master")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    if tau3:
        s.setReal([vr["tau[3]"]], [tau3])
    for k in range(steps):
        s.doStep(k * TS, TS)
    y = np.array(s.getReal([vr[n] for n in STATE]))
    s.terminate()
    s.freeInstance()
    return y


def _last_csv_row(path: Path) -> Optional[np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if len(rows) < 2:
        return None
    index = {name: i for i, name in enumerate(rows[0])}
    return np.array([float(rows[-1][index[n]]) for n in STATE])


class Host:
    """A host: how to run the plant in it and read its final state."""

    def __init__(self, name: str, tau3: float,
                 run: Callable[[Path, int, dict, Path], tuple[int, Optional[np.ndarray], str]]):
        self.name, self.tau3, self.run = name, tau3, run


def _fmusim(exe: Path) -> Host:
    def run(fmu, steps, env, tmp):
        out = tmp / "fmusim.csv"
        p = subprocess.run([str(exe), "--stop-time", repr(steps * TS), "--output-interval",
                            repr(TS), "--output-file", str(out), str(fmu)], env=env, cwd=tmp,
                           capture_output=True, text=True, timeout=900)
        return p.returncode, _last_csv_row(out) if out.exists() else None, p.stderr + p.stdout
    return Host("fmusim", 0.0, run)


def _fmucheck(exe: Path) -> Host:
    def run(fmu, steps, env, tmp):
        out, log = tmp / "fmucheck.csv", tmp / "fmucheck.log"
        p = subprocess.run([str(exe), "-h", repr(TS), "-s", repr(steps * TS), "-e", str(log),
                            "-o", str(out), str(fmu)], env=env, cwd=tmp, capture_output=True,
                           text=True, timeout=900)
        text = log.read_text(errors="replace") if log.exists() else p.stderr
        return p.returncode, _last_csv_row(out) if out.exists() else None, text
    return Host("fmuCheck", 0.0, run)


def _c_host(exe: Path) -> Host:
    from fmpy import extract, read_model_description

    def run(fmu, steps, env, tmp):
        md = read_model_description(str(fmu))
        unzipped = Path(extract(str(fmu), unzipdir=str(tmp / "unzipped")))
        p = subprocess.run([str(exe), str(unzipped / "binaries" / "linux64" / "AUVPlant.so"),
                            md.guid, (unzipped / "resources").as_uri(), str(steps), repr(TS)],
                           env=env, cwd=tmp, capture_output=True, text=True, timeout=900)
        lines = p.stdout.split()
        y = np.array([float(x) for x in lines[:-1]]) if lines[-1:] == ["freed"] else None
        return p.returncode, y, p.stderr
    return Host("C host", C_HOST_TAU3, run)


def _python_child(name: str, code: str) -> Host:
    def run(fmu, steps, env, tmp):
        p = subprocess.run([sys.executable, "-c", code, str(fmu), str(steps), repr(TS),
                            json.dumps(STATE)], env=env, cwd=tmp, capture_output=True,
                           text=True, timeout=900)
        try:
            y = np.array(json.loads(p.stdout.strip().splitlines()[-1]))
        except (ValueError, IndexError):
            y = None
        return p.returncode, y, p.stderr
    return Host(name, 0.0, run)


def hosts(tools: Optional[Path], tmp: Path) -> list[Host]:
    """The hosts this machine has."""
    import fmpy

    out = []
    if tools and (tools / "fmusim").exists():
        out.append(_fmusim(tools / "fmusim"))
    if tools and (tools / "fmuCheck").exists():
        out.append(_fmucheck(tools / "fmuCheck"))
    if shutil.which("gcc"):
        exe = tmp / "c_host"
        subprocess.run(["gcc", "-O1", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o",
                        str(exe), str(C_HOST), "-ldl"], check=True)
        out.append(_c_host(exe))
    out.append(_python_child("fmpy", _FMPY_CHILD))
    try:
        import libcosimpy  # noqa: F401
        out.append(_python_child("libcosim", _LIBCOSIM_CHILD))
    except ImportError:
        pass
    return out


def setups() -> dict[str, dict[str, str]]:
    """What each setup adds to the clean environment."""
    from fmus.hostenv import host_environment

    return {"none": {}, "hostenv": host_environment()}


def host_table(fmus: dict[str, Path], tools: Optional[Path], steps: int,
               builds: Sequence[str], tmp: Path) -> list[dict[str, Any]]:
    rows = []
    masters: dict[tuple[str, float], np.ndarray] = {}
    for build in builds:
        fmu = fmus[build]
        for host in hosts(tools, tmp):
            key = (build, host.tau3)
            if key not in masters:
                masters[key] = master_state(fmu, steps, host.tau3)
            for setup, extra in setups().items():
                run_dir = Path(tempfile.mkdtemp(prefix=f"{host.name.replace(' ', '')}-",
                                                dir=tmp))
                home = run_dir / "home"
                home.mkdir()
                env = {"HOME": str(home), **extra}
                t0 = time.perf_counter()
                rc, y, log = host.run(fmu, steps, env, run_dir)
                wall = time.perf_counter() - t0
                diff = float(np.max(np.abs(y - masters[key]))) if y is not None and \
                    len(y) == len(STATE) else None
                rows.append({"host": host.name, "build": build, "setup": setup, "rc": rc,
                             "seconds": round(wall, 2), "max_abs_diff": diff,
                             "log": "" if rc == 0 else log[-400:]})
                print(f"{host.name:9s} {build:10s} {setup:8s} rc={rc:<3d} {wall:6.1f} s  "
                      f"|diff| {'-' if diff is None else f'{diff:.1e}'}", flush=True)
    return rows


def fmu_checks(folder: Path, tools: Optional[Path], tmp: Path) -> list[dict[str, Any]]:
    """Size, fmusim's rc and fmuCheck's counts for each FMU of ``folder``,
    no environment set but the user's HOME; for the FMUs that are model
    exchange too, of both interfaces (``_me`` keys for model exchange)."""
    from fmpy import read_model_description

    from fmus.build import FMUS

    env = {"HOME": os.environ.get("HOME", "/")}
    rows = []
    for name in FMUS:
        fmu = folder / f"{name}.fmu"
        row: dict[str, Any] = {"fmu": name, "bytes": fmu.stat().st_size}
        kinds = ["cs"] + (["me"] if read_model_description(str(fmu)).modelExchange else [])
        for kind in kinds:
            suffix = "" if kind == "cs" else "_me"
            if tools and (tools / "fmusim").exists():
                row[f"fmusim{suffix}_rc"] = subprocess.run(
                    [str(tools / "fmusim"), "--interface-type", kind, "--stop-time", "0.02",
                     str(fmu)], env=env, cwd=tmp, capture_output=True, timeout=900).returncode
            if tools and (tools / "fmuCheck").exists():
                log = tmp / f"{name}.{kind}.check.log"
                row[f"fmuCheck{suffix}_rc"] = subprocess.run(
                    [str(tools / "fmuCheck"), "-h", repr(TS), "-s", "0.02", "-k", kind, "-e",
                     str(log), "-o", str(tmp / f"{name}.{kind}.check.csv"), str(fmu)], env=env,
                    cwd=tmp, capture_output=True, timeout=900).returncode
                text = log.read_text(errors="replace")
                counts = re.search(r"Checker reported:\s*(\d+) Warning\(s\)\s*(\d+) Error\(s\)",
                                   text)
                row[f"fmuCheck{suffix}_warnings"], row[f"fmuCheck{suffix}_errors"] = \
                    (int(counts[1]), int(counts[2])) if counts else (None, None)
        rows.append(row)
        print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    return rows


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m cosim.bench.hosts", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tools", type=Path, default=None,
                        help="folder with fmusim and fmuCheck (left out if not given)")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "hosts",
                        help="where the FMUs are built and hosts.json written")
    parser.add_argument("--steps", type=int, default=50, help="steps of 2e-4 s (default 50)")
    parser.add_argument("--builds", nargs="+", choices=["default", "standalone"],
                        default=["default"],
                        help="which builds to run (default: default; standalone: "
                             "build-fmus --standalone)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from fmus.build import build

    args = build_parser().parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    fmus = {}
    for kind in args.builds:
        build(args.out / kind, standalone=kind == "standalone")
        fmus[kind] = args.out / kind / "AUVPlant.fmu"
    with tempfile.TemporaryDirectory(prefix="auv2sm-hosts-") as tmpdir:
        tmp = Path(tmpdir)
        table = host_table(fmus, args.tools, args.steps, list(fmus), tmp)
        checks = {b: fmu_checks(p.parent, args.tools, tmp) for b, p in fmus.items()}
    report = args.out / f"hosts-{'-'.join(args.builds)}.json"
    report.write_text(json.dumps({"hosts": table, "fmus": checks}, indent=1))
    print(f"written {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
