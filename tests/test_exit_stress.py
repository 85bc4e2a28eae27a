"""Short Python processes that load all five FMUs, step, some get Ctrl-C,
and exit: every one ends with its own exit code, none aborts.

pythonfmu's binary released its interpreter state at exit after the static
that held it was destroyed, writing into freed heap memory; a later
exit-time free then aborted the process ('corrupted double-linked list',
rc 134) in about half of such runs, and a Ctrl-C that landed inside a slave
became fmi2Fatal with a double release of its Python objects (a crash at
exit).  ``STRESS_PROCESSES`` (environment) runs more of them."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fmus import build

CHILD = r"""
import os, signal, sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

fmu_dir, steps, scratch = sys.argv[1], int(sys.argv[2]), sys.argv[3]
slaves = []
try:
    for name in ("AUVPlant", "Actuator", "SMController", "Trajectory", "Disturbance"):
        path = os.path.join(fmu_dir, name + ".fmu")
        md = read_model_description(path)
        folder = extract(path, tempfile.mkdtemp(prefix=f"{name}-", dir=scratch))
        s = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        slaves.append(s)
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
    print("stepping", flush=True)
    for k in range(steps):
        for s in slaves:
            s.doStep(k * 2e-4, 2e-4)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    rc = 0
except KeyboardInterrupt:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the interrupt is taken: no second one
    rc = 1
finally:
    for s in slaves:
        try:
            s.terminate()
        except Exception:
            pass
        s.freeInstance()
print("exit", rc, flush=True)
sys.exit(rc)
"""


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fmus")
    build.build(out)
    return out


def run_child(fmu_dir: Path, script: Path, interrupt: bool, seed: int
              ) -> tuple[int, str, str]:
    """One process: its exit code, what it printed, its standard error.
    With ``interrupt`` it gets SIGINT while stepping, again every 0.1 s
    until it has taken one (a signal that falls into a ctypes callback, as
    numba's compiler makes, is swallowed there)."""
    proc = subprocess.Popen([sys.executable, str(script), str(fmu_dir),
                             "40000" if interrupt else "20", str(script.parent)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if interrupt:
        out = proc.stdout.readline()
        time.sleep(random.Random(seed).uniform(0.0, 0.3))
        while True:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=0.1)
                break
            except subprocess.TimeoutExpired:
                continue
    else:
        out = ""
    rest, err = proc.communicate(timeout=300)
    return proc.returncode, out + rest, err


def test_processes_that_load_step_interrupt_and_exit_end_with_their_own_exit_code(
        fmu_dir, tmp_path):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    n = int(os.environ.get("STRESS_PROCESSES", "16"))
    interrupted = [i % 3 == 1 for i in range(n)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda i: run_child(fmu_dir, script, interrupted[i], i),
                                range(n)))
    # each process ends with the exit code it chose: 1 for the interrupted
    # (every one took its interrupt), 0 for the others
    wrong = [(i, rc, out.split(), err.strip().splitlines()[-1:])
             for i, (rc, out, err) in enumerate(results)
             if out.split()[-2:] != ["exit", str(rc)] or rc != int(interrupted[i])
             or "fatal" in err.lower()]
    assert wrong == [], f"{len(wrong)} of {n} processes ended badly"
