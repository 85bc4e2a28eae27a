"""numba is imported when compiled code is first used, not when the
physics is imported (numerics/compiled.py, plant/jit.py): the deferred
functions are then made at once and handed to the modules and closures
that hold them, so numba compiles callers against compiled callees and the
results are those of numba's functions."""
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from plant import jit

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba's deferral")


def _fresh(code: str, tmp_path: Path, **env: str) -> dict:
    """Run ``code`` in a new interpreter (the project and ``tmp_path`` on
    the path); its last line of output is JSON."""
    import os

    environment = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(tmp_path)]), **env)
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=tmp_path,
                          env=environment, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


IMPORT_THEN_CALL = """
import json, sys
import numpy as np
import numerics.integrators, plant.dynamics, plant.stepping, plant.ckernels, controller.smc
import controller.trajectory, controller.references, fmus.slave, fmus.fastpath, cosim.fmi
from numerics.compiled import Deferred
modules = [numerics.integrators, plant.dynamics, plant.stepping, controller.smc,
           controller.trajectory, controller.references]
imported = "numba" in sys.modules
deferred = sum(type(v) is Deferred for m in modules for v in vars(m).values())
from plant.dynamics import plant_rhs
from plant.parameters import VehicleParameters
from numerics.compiled import py_func
y = np.zeros(13); y[3] = 1.0; y[7:13] = 0.3
u, p = np.linspace(-1.0, 1.0, 12), np.asarray(VehicleParameters().packed())
out, plain = np.zeros(13), np.zeros(13)
plant_rhs(0.0, y, u, p, out)
py_func(plant_rhs)(0.0, y, u, p, plain)
import numba
from numba.core.registry import CPUDispatcher
left = sum(type(v) is Deferred for m in modules for v in vars(m).values())
print(json.dumps({"imported_before": imported, "deferred_before": deferred,
                  "deferred_after": left,
                  "dispatcher": isinstance(plant.dynamics.plant_rhs, CPUDispatcher),
                  "stepping_sees": isinstance(vars(plant.stepping)["plant_rhs"], CPUDispatcher),
                  "max_diff": float(np.max(np.abs(out - plain))),
                  "moved": bool(np.any(out != 0.0))}))
"""


def test_the_physics_imports_without_numba_and_a_first_call_makes_every_function(tmp_path):
    """Importing the physics, the FMUs' slave base and the master's FMI
    side imports no numba; the first call of a compiled function imports
    it, and no module holds a deferred function afterwards (the stepping
    module's own name for the right-hand side is numba's function); the
    compiled right-hand side gives the plain function's numbers."""
    r = _fresh(IMPORT_THEN_CALL, tmp_path)
    assert r["imported_before"] is False, r
    assert r["deferred_before"] >= 20, r
    assert r["deferred_after"] == 0 and r["dispatcher"] and r["stepping_sees"], r
    assert r["moved"] and r["max_diff"] < 1e-12, r


CLOSURES = """
import json, sys
from plant.jit import njit

@njit
def inner(x):
    return x + 1.0

def make(k):
    @njit
    def outer(x):
        return k(x) * 2.0
    return outer

by_closure = make(inner)
@njit
def by_global(x):
    return inner(x) * 3.0

imported = "numba" in sys.modules
a, b = by_closure(1.0), by_global(1.0)
later = njit(lambda x: x - 1.0)
print(json.dumps({"imported_before": imported, "a": a, "b": b,
                  "later_is_deferred": type(later).__name__ == "Deferred",
                  "later": later(1.0)}))
"""


def test_deferred_functions_reach_callees_held_by_a_global_or_a_closure(tmp_path):
    """A compiled function calling another through a module global or a
    closure variable compiles and runs once made; a function decorated
    after that point is numba's at once."""
    r = _fresh(CLOSURES, tmp_path)
    assert r == {"imported_before": False, "a": 4.0, "b": 6.0, "later_is_deferred": False,
                 "later": 0.0}, r


SHIPPED_LATER = """
import json, sys
from plant import jit
before = jit.use_kernels({folder!r})
imported = "numba" in sys.modules
jit.load_numba()
print(json.dumps({{"before": before, "imported": imported, "notes": jit.kernel_notes(),
                   "used": [str(s.folder) for s in jit._SHIPPED]}}))
"""


def test_a_shipped_folder_handed_over_before_numba_is_checked_when_numba_comes(tmp_path):
    """``use_kernels`` before numba is imported imports nothing; the folder
    is checked when numba is imported, and one that does not fit is
    refused then, with the reason in the notes."""
    folder = tmp_path / "kernels"
    folder.mkdir()
    (folder / jit.MANIFEST).write_text(json.dumps(
        {"target": dict(jit.kernel_target(), numba="0.1.0"), "files": {}}))
    r = _fresh(SHIPPED_LATER.format(folder=str(folder)), tmp_path)
    assert r["before"] is None and r["imported"] is False, r
    assert r["used"] == [], r
    assert len(r["notes"]) == 1 and "numba '0.1.0'" in r["notes"][0], r


RUN = """
import json, sys
import numpy as np
sys.path.insert(0, {tests!r})
from pathlib import Path
from conftest import run
res = run(Path({fmus!r}), stop=0.2)
np.save({out!r}, res.data)
print(json.dumps({{"numba": "numba" in sys.modules, "names": res.names}}))
"""


def test_a_run_on_the_native_kernels_imports_no_numba_and_gives_numbas_numbers(fmu_dir,
                                                                               tmp_path):
    """TEST 3 through the five project FMUs for 0.2 s (1,000 macro steps),
    each way in a new process: on the FMUs' native kernels numba is never
    imported (not for the kernels, not for the reads of initialization);
    with them off (``AUV_NATIVE_KERNELS=0``) numba's kernels run; the two
    record the same numbers bit for bit."""
    import numpy as np

    runs = {}
    for native in ("1", "0"):
        out = tmp_path / f"native{native}.npy"
        r = _fresh(RUN.format(tests=str(ROOT / "tests"), fmus=str(fmu_dir), out=str(out)),
                   tmp_path, AUV_NATIVE_KERNELS=native, AUV_FMU_FAST="1")
        runs[native] = (r, np.load(out))
    assert runs["1"][0]["numba"] is False, runs["1"][0]
    assert runs["0"][0]["numba"] is True, runs["0"][0]
    assert runs["1"][0]["names"] == runs["0"][0]["names"]
    assert runs["1"][1].shape[0] == 201  # every 1 ms over 0.2 s
    assert np.array_equal(runs["1"][1], runs["0"][1])


COMPILE_NOTICE = """
import json, sys
sys.path.insert(0, {mod!r})
from plant import jit
said = []
jit.on_compile(lambda: said.append(1))
import tiny
a = tiny.one(1.0)
b = tiny.two(1.0)
print(json.dumps({{"said": len(said), "a": a, "b": b}}))
"""

TINY = """
from plant.jit import njit

@njit
def one(x):
    return x + 1.0

@njit
def two(x):
    return x * 2.0
"""


def test_the_compile_notice_is_given_once_and_only_when_numba_compiles(tmp_path):
    """A process that compiles (an empty cache) calls the hook once, however
    many functions it compiles; the next process loads them from the cache
    and calls it not at all."""
    (tmp_path / "mod").mkdir()
    (tmp_path / "mod" / "tiny.py").write_text(TINY)
    code = COMPILE_NOTICE.format(mod=str(tmp_path / "mod"))
    env = {"AUV_NUMBA_CACHE": str(tmp_path / "cache")}
    first = _fresh(code, tmp_path, **env)
    again = _fresh(code, tmp_path, **env)
    assert first == {"said": 1, "a": 2.0, "b": 2.0}, first
    assert again == {"said": 0, "a": 2.0, "b": 2.0}, again


BROKEN = """
import json, sys
import numpy as np
from numerics.compiled import HAVE_NUMBA, load_numba
from plant import ckernels
from plant.dynamics import plant_rhs
from plant.parameters import VehicleParameters
from fmus.kernels import compile_kernels
y = np.zeros(13); y[3] = 1.0; y[7:13] = 0.3
out = np.zeros(13)
plant_rhs(0.0, y, np.ones(12), np.asarray(VehicleParameters().packed()), out)
print(json.dumps({{"found": HAVE_NUMBA, "numba": load_numba() is not None,
                   "kernel": ckernels.stepper_step is None, "moved": bool(out[7] != 0.0),
                   "built": compile_kernels({out_dir!r}, ["auv2sm_plant"])}}))
"""


def test_a_numba_that_is_installed_but_does_not_import_leaves_the_plain_functions(tmp_path):
    """numba found but failing on import (a NumPy it does not support, say):
    the compiled functions run as plain Python, the FMUs' kernels are none
    (their Python path runs), and the build ships no compiled kernels, as
    without numba; no traceback."""
    fake = tmp_path / "fake" / "numba"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('raise ImportError("Numba needs NumPy 2.3 or less")\n')
    import os

    code = f"import sys; sys.path.insert(0, {str(tmp_path / 'fake')!r})\n" + textwrap.dedent(
        BROKEN.format(out_dir=str(tmp_path / "kernels")))
    environment = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=environment,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads(done.stdout.strip().splitlines()[-1])
    assert r == {"found": True, "numba": False, "kernel": True, "moved": True, "built": None}, r


READ_DERIVATIVES = """
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu = {fmu!r}
md = read_model_description(fmu)
vr = {{v.name: v.valueReference for v in md.modelVariables}}
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="reads")
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
s.setReal(ins[:2], [40.0, 0.2])
ders = [v.valueReference for v in md.modelVariables if v.name.startswith("der(")]
before = s.getReal(ders)
s.exitInitializationMode()
s.doStep(0.0, 2e-4)
after = s.getReal(ders)  # after the step: the output derivatives are computed first
print(json.dumps({{"numba": "numba" in sys.modules,
                   "values": [float(x).hex() for x in before + after]}}))
"""


@pytest.mark.parametrize("name", ["AUVPlant", "Actuator"])
def test_reading_the_state_derivatives_on_the_native_kernels_imports_no_numba(fmu_dir,
                                                                              tmp_path, name):
    """``der(...)`` read with ``fmi2GetReal`` (as fmusim records them), in
    initialization and after a step (the actuator's output derivatives are
    computed first), through fmpy in a new process: on the native library
    numba is never imported, and the values are those of numba's functions
    (``AUV_NATIVE_KERNELS=0``) bit for bit."""
    code = READ_DERIVATIVES.format(fmu=str(fmu_dir / f"{name}.fmu"))
    native = _fresh(code, tmp_path, AUV_NATIVE_KERNELS="1", AUV_FMU_FAST="1")
    numba = _fresh(code, tmp_path, AUV_NATIVE_KERNELS="0", AUV_FMU_FAST="1")
    assert native["numba"] is False and numba["numba"] is True
    assert native["values"] == numba["values"]
    assert len(set(native["values"])) > 2  # the derivatives are not all one value


#: make_all on one thread, held inside the second function's make: the
#: first function, made already, is not given to another thread before the
#: hand-over (its callees would still be Deferred globals); it is after it
PUBLISHED_LAST = """
import json, threading
from numerics import compiled

inside, go = threading.Event(), threading.Event()

def held(numba, f):
    inside.set()
    go.wait(30)
    return numba.njit(f)

def first(x):
    return second(x) + 1

def second(x):
    return 2 * x

first = compiled.deferred(first, lambda numba, f: numba.njit(f))
second = compiled.deferred(second, held)
maker = threading.Thread(target=compiled.make_all)
maker.start()
inside.wait(30)
early = first.compiled is not None  # what made() reads without the lock
go.set()
maker.join()
print(json.dumps({"early": early, "value": first(20), "handed": type(second).__name__}))
"""


def test_a_function_is_given_to_other_threads_only_after_the_hand_over(tmp_path):
    out = _fresh(PUBLISHED_LAST, tmp_path)
    assert out == {"early": False, "value": 41, "handed": "CPUDispatcher"}, out


#: the first hook given numba raises: numba is not handed out half-ready,
#: and the next call runs the hooks again
HOOK_RAISES = """
import json
from numerics import compiled

calls = []

def hook(numba):
    calls.append(1)
    if len(calls) == 1:
        raise RuntimeError("a hook that failed once")

compiled._ON_IMPORT.append(hook)
try:
    compiled.load_numba()
    first = "returned"
except RuntimeError as exc:
    first = str(exc)
numba = compiled.load_numba()
print(json.dumps({"first": first, "calls": len(calls), "numba": numba.__name__}))
"""


def test_numba_is_handed_out_only_once_its_hooks_ran(tmp_path):
    out = _fresh(HOOK_RAISES, tmp_path)
    assert out == {"first": "a hook that failed once", "calls": 2, "numba": "numba"}, out
