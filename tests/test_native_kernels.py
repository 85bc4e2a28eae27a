"""The FMUs' C kernels as a native library (``fmus/kernels.py``
native_library, ``fmus/kernel_runtime.c``, ``plant/native.py``): every FMU
ships it, it loads without numba, it gives the numbers of numba's cfuncs bit
for bit, frees what it allocates, raises as numba does, and a damaged or
unfitting library is refused with the reason while numba serves."""
import ctypes
import hashlib
import importlib
import json
import os
import platform
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmus.build import FMUS
from fmus.coldstart import first_use
from fmu_drive import SOURCE
from fmus.kernels import (FOLDER, KERNEL_MODULES, NATIVE, NATIVE_NUMBA, CFuncObject,
                          bindings_source)
from plant import jit, native

pytestmark = [
    pytest.mark.skipif(not jit.HAVE_NUMBA, reason="the library is made of numba's code"),
    pytest.mark.skipif(not jit.HAVE_NUMBA or platform.system() != "Linux"
                       or platform.machine() != "x86_64"
                       or ".".join(jit.load_numba().__version__.split(".")[:2]) not in NATIVE_NUMBA,
                       reason="the build makes the library on Linux x86-64 with the numba "
                              "releases of fmus.kernels.NATIVE_NUMBA only")]

ROOT = Path(__file__).resolve().parents[1]


def _cfuncs() -> dict[str, str]:
    """The C kernels of fmus.kernels.KERNEL_MODULES: public name -> module."""
    from numba.core.ccallback import CFunc

    found = {}
    for package, stem in KERNEL_MODULES:
        module = importlib.import_module(f"{package}.{stem}")
        found.update({f"{package}.{k}": module.__name__ for k, v in vars(module).items()
                      if isinstance(v, CFunc)})
    return found


KERNELS = _cfuncs() if jit.HAVE_NUMBA else {}
NAMES = sorted(KERNELS)
Kernel = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_double, ctypes.c_double, ctypes.c_void_p)


def _shipped(fmu_dir: Path, tmp_path: Path, name: str = "AUVPlant") -> Path:
    """The kernels folder of FMU ``name``, extracted."""
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        z.extractall(tmp_path / name, [n for n in z.namelist() if f"/{FOLDER}/" in n])
    return tmp_path / name / "resources" / FOLDER


def test_every_fmu_ships_the_library_with_its_entries_and_what_it_fits(fmu_dir):
    for name in FMUS:
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            prefix = f"resources/{FOLDER}/"
            manifest = json.loads(z.read(prefix + jit.MANIFEST))
            entry = manifest["native"]
            data = z.read(prefix + NATIVE)
        assert entry["library"] == NATIVE and data[:4] == b"\x7fELF"
        assert entry["sha256"] == manifest["files"][NATIVE] == hashlib.sha256(data).hexdigest()
        assert sorted(entry["symbols"]) == NAMES and len(NAMES) == 9
        assert all(s.startswith("cfunc._ZN") for s in entry["symbols"].values())
        assert entry["fits"] == native.fit()
        assert entry["fits"]["python"] == jit.kernel_target()["python"]
        assert entry["numba"] == jit.load_numba().__version__


#: in a fresh process: register the library of two FMUs' folders, take the
#: nine addresses, call the no-op kernel; numba must stay out
NUMBA_FREE = r"""
import ctypes, json, sys
from plant import native
first, second, names = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
assert native.use_native(first) is None and native.use_native(second) is None
addresses = [native.native_address(n) for n in names]
noop = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_double, ctypes.c_double, ctypes.c_void_p)(
    native.native_address("plant.noop"))
print(json.dumps({"addresses": addresses, "loaded": len(native._LOADED), "noop": noop(0, 0, None),
                  "numba": sorted(m for m in sys.modules
                                  if m.split(".")[0] in ("numba", "llvmlite")),
                  "unknown": native.native_address("plant.nothing")}))
"""


def test_the_kernels_load_from_the_library_without_numba(fmu_dir, tmp_path):
    """use_native + native_address import neither numba nor llvmlite; the
    library of two FMUs (the same file, extracted twice) is loaded once."""
    first, second = _shipped(fmu_dir, tmp_path, "AUVPlant"), _shipped(fmu_dir, tmp_path, "Actuator")
    done = subprocess.run([sys.executable, "-c", NUMBA_FREE, str(first), str(second),
                           json.dumps(NAMES)], capture_output=True, text=True, timeout=300,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["numba"] == []
    assert out["loaded"] == 1 and out["noop"] == 0 and out["unknown"] is None
    assert all(isinstance(a, int) and a > 0 for a in out["addresses"])
    assert len(set(out["addresses"])) == len(NAMES)


def test_a_damaged_or_unfitting_library_is_refused_with_the_reason(fmu_dir, tmp_path, monkeypatch):
    """Other sources, Python, machine or OS, a byte changed, an unreadable
    manifest, AUV_NATIVE_KERNELS=0: refused, each with its reason, noted
    for the slaves' log."""
    jit.kernel_notes()
    shipped = _shipped(fmu_dir, tmp_path)
    manifest = json.loads((shipped / jit.MANIFEST).read_text())
    cases = {"sources": "0" * 16, "python": "cpython-2.7", "machine": "riscv64", "system": "Darwin"}
    for key, value in cases.items():
        folder = tmp_path / key
        shutil.copytree(shipped, folder)
        fits = dict(manifest["native"]["fits"], **{key: value})
        (folder / jit.MANIFEST).write_text(json.dumps(
            dict(manifest, native=dict(manifest["native"], fits=fits))))
        why = native.use_native(folder)
        assert why is not None and key in why and repr(value) in why, why
    damaged = tmp_path / "damaged"
    shutil.copytree(shipped, damaged)
    data = bytearray((damaged / NATIVE).read_bytes())
    data[5000] ^= 1
    (damaged / NATIVE).write_bytes(bytes(data))
    assert "is damaged" in native.use_native(damaged)
    (damaged / jit.MANIFEST).write_text("{not json")
    assert "unreadable" in native.use_native(damaged)
    monkeypatch.setenv("AUV_NATIVE_KERNELS", "0")
    assert native.use_native(shipped) == "AUV_NATIVE_KERNELS is off"
    notes = jit.kernel_notes()
    served = ("come from numba" if native.native_library() is None else
              "come from the library in use")  # an FMU of an earlier test registered one
    assert len(notes) == 6 and all(served in n for n in notes), notes  # not the one asked for


#: in a fresh process: the library of one folder, then another build of the
#: same sources (other bytes): refused, and noted as served by the first
SECOND_BUILD = r"""
import sys
from plant import jit, native
assert native.use_native(sys.argv[1]) is None
why = native.use_native(sys.argv[2])
print(why)
print(jit.kernel_notes()[-1])
"""


def test_another_build_of_the_same_sources_is_noted_as_served_by_the_first(fmu_dir, tmp_path):
    first = _shipped(fmu_dir, tmp_path, "AUVPlant")
    other = tmp_path / "other"
    shutil.copytree(first, other)
    with open(other / NATIVE, "ab") as f:  # other bytes, the same code: what another build gives
        f.write(b"\0" * 16)
    manifest = json.loads((other / jit.MANIFEST).read_text())
    digest = hashlib.sha256((other / NATIVE).read_bytes()).hexdigest()
    (other / jit.MANIFEST).write_text(json.dumps(
        dict(manifest, native=dict(manifest["native"], sha256=digest))))
    done = subprocess.run([sys.executable, "-c", SECOND_BUILD, str(first), str(other)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr[-3000:]
    why, note = done.stdout.strip().splitlines()[-2:]
    assert why.startswith("another native library of these sources is in use"), why
    assert note.endswith("the kernels come from the library in use"), note


def test_an_fmu_whose_library_is_damaged_steps_on_numba_and_logs_why(fmu_dir, tmp_path):
    """A fresh host (empty caches) with a damaged library: one log line
    says so, and the kernels load from numba's entries the FMU ships."""
    src, bad = fmu_dir / "Disturbance.fmu", tmp_path / "Disturbance.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith(NATIVE):
                data = data[:5000] + bytes([data[5000] ^ 1]) + data[5001:]
            zout.writestr(item, data)
    home = tmp_path / "home"
    for d in ("cache", "numba"):
        (home / d).mkdir(parents=True)
    r = first_use(bad, home)
    assert r["compiled"] == 0, r  # numba's shipped cache entries served
    assert len(r["log"]) == 1 and "native kernels" in r["log"][0] and "damaged" in r["log"][0]


#: in a fresh process with the project's packages (the FMUs use them), the
#: slaves on the library's kernels ("native", as they take them) or on
#: numba's ("numba", AUV_NATIVE_KERNELS=0); each FMU driven through fmpy as co-simulation (the
#: plant with its default dopri5, the adaptive solver and rk4 with three
#: substeps), the plant and the actuator as model
#: exchange; every output, output derivative and state derivative as hex
DRIVE = SOURCE + r"""
import ctypes, importlib, json, sys
import numpy as np
import numerics, plant, controller  # the FMUs take these (fmus/_runtime.py)
from fmpy.fmi2 import FMU2Model
from fmus import fastpath
from plant import native
from plant.ckernels import NativeKernel
mode, kernels, fmus = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3:]
used, numba_address = set(), fastpath.address

def address(kernel):
    if isinstance(kernel, NativeKernel):
        used.add(kernel.name)
    return numba_address(kernel)

fastpath.address = address
out = {}

def cosim(fmu, key, solver=None, substeps=1):
    out[key] = co_simulate(fmu, key, 80, solver, substeps)

def model_exchange(fmu, key):
    md = read_model_description(fmu)
    ins = [v for v in md.modelVariables if v.causality == "input"]
    nx = md.numberOfContinuousStates
    m = FMU2Model(guid=md.guid, unzipDirectory=extract(fmu),
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName=key)
    m.instantiate()
    m.setupExperiment(startTime=0.0)
    m.enterInitializationMode()
    m.exitInitializationMode()
    m.enterContinuousTimeMode()
    x, dx, rows = np.zeros(nx), np.zeros(nx), []
    ptr = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    m.getContinuousStates(ptr(x), nx)
    for k in range(40):
        m.setTime(k * 1e-3)
        m.setReal([v.valueReference for v in ins], inputs(ins, k))
        x += 1e-3 * np.cos(np.arange(nx) + k)
        m.setContinuousStates(ptr(x), nx)
        m.getDerivatives(ptr(dx), nx)
        rows.append([float(v).hex() for v in dx])
    m.terminate()
    m.freeInstance()
    out[key] = rows

for fmu in fmus:
    name = read_model_description(fmu).coSimulation.modelIdentifier
    cosim(fmu, name)
    if name == "AUVPlant":
        cosim(fmu, "AUVPlant adaptive", "adaptive")
        cosim(fmu, "AUVPlant rk4", "rk4", substeps=3)
    if name in ("AUVPlant", "Actuator"):
        model_exchange(fmu, name + " ME")
lib = native.native_library()
print(json.dumps({"rows": out, "used": sorted(used),
                  "live": lib.auv2sm_nrt_live() if lib else None,
                  "allocated": lib.auv2sm_nrt_allocated() if lib else None}))
"""


def _drive(mode: str, fmus, tmp_path: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "AUV_FMU_FAST": "1",
           "AUV_NATIVE_KERNELS": "0" if mode == "numba" else "1"}
    done = subprocess.run([sys.executable, "-c", DRIVE, mode, json.dumps(KERNELS),
                           *map(str, fmus)], capture_output=True, text=True, timeout=900,
                          cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_library_gives_numbas_numbers_bit_for_bit_and_frees_what_it_allocates(fmu_dir,
                                                                                  tmp_path):
    """The five FMUs 80 steps with changing inputs and input derivatives
    (the plant with three solvers, one adaptive), output
    derivatives after each, the plant and the actuator as model exchange:
    the library's kernels and numba's give the same bits; every kernel ran
    from the library, which allocated thousands of blocks and holds none."""
    fmus = [fmu_dir / f"{n}.fmu" for n in FMUS]
    on_numba = _drive("numba", fmus, tmp_path)
    on_native = _drive("native", fmus, tmp_path)
    assert on_numba["used"] == [] and on_native["used"] == NAMES
    assert set(on_native["rows"]) == set(FMUS) | {"AUVPlant adaptive", "AUVPlant rk4",
                                                  "AUVPlant ME", "Actuator ME"}
    for key, rows in on_numba["rows"].items():
        assert on_native["rows"][key] == rows, key
        assert len({tuple(r) for r in rows}) > len(rows) // 2, key  # the values moved
    plant = on_native["rows"]
    assert plant["AUVPlant rk4"] != plant["AUVPlant"] != plant["AUVPlant adaptive"]
    assert on_native["allocated"] > 1000 and on_native["live"] == 0, on_native


def _table(kind: int, *sizes: int):
    """A section of ``kind`` of 1-D arrays of ``sizes`` (zeros)."""
    from plant.ckernels import Table

    t = Table().section(kind)
    for n in sizes:
        t.vec(np.zeros(n))
    return t, t.array()


#: kernels made to raise: the name, its section (kind, array sizes), what the message says
RAISING = {
    # sigma_prev[:] = sigma with sigma_prev too short: numba's dynamic exception
    # (the exception info unpickled, the shapes boxed at run time)
    "dynamic": ("controller.controller_step", (0, 13, 20, 3, 1, 12, 4), "shape (3,)"),
    # the control law on arrays of 2: a static one (the pickled exception info as it is)
    "static": ("controller.controller_refresh", (1, 2, 2, 2, 2, 2), "unable to broadcast"),
}


@pytest.mark.parametrize("case", list(RAISING))
def test_a_kernel_that_raises_reports_as_it_does_under_numba(fmu_dir, tmp_path, monkeypatch,
                                                             case):
    """A kernel fed arrays of the wrong shapes, 20 times, by numba's cfunc and
    by the library: the same exception, message, traceback frames and
    object reported to sys.unraisablehook, the same result, and the same
    count of blocks kept (numba's raise leaves one a call)."""
    from numba.core.runtime import _nrt_python, rtsys

    name, (kind, *sizes), says = RAISING[case]
    package, function = name.split(".")
    cfunc = getattr(importlib.import_module(KERNELS[name]), function)
    assert native.use_native(_shipped(fmu_dir, tmp_path)) is None
    lib = native.native_library()
    seen: dict = {}

    def hook(u):
        frames, tb = [], u.exc_traceback
        while tb is not None:
            frames.append((tb.tb_frame.f_code.co_filename, tb.tb_frame.f_code.co_name,
                           tb.tb_lineno))
            tb = tb.tb_next
        seen.setdefault(mode, []).append((u.exc_type, str(u.exc_value), repr(u.object), frames))

    monkeypatch.setattr(sys, "unraisablehook", hook)
    stats_were_on = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    results, kept = {}, {}
    try:
        for mode, address in (("numba", cfunc.address), ("native", native.native_address(name))):
            before, stats = lib.auv2sm_nrt_live(), rtsys.get_allocation_stats()
            results[mode] = []
            for _ in range(20):
                _, array = _table(kind, *sizes)
                results[mode].append(Kernel(address)(0.0, 1e-3, array.ctypes.data))
            after = rtsys.get_allocation_stats()
            kept[mode] = (lib.auv2sm_nrt_live() - before) + (after.alloc - after.free) - (
                stats.alloc - stats.free)
    finally:
        if not stats_were_on:
            _nrt_python.memsys_disable_stats()
    assert seen["numba"] == seen["native"] and len(seen["native"]) == 20
    exc_type, message, _, frames = seen["native"][0]
    assert exc_type is ValueError and says in message, message
    assert frames, seen["native"][0]
    assert results["numba"] == results["native"]
    assert kept["numba"] == kept["native"]


def test_a_kernel_that_raised_runs_as_before_on_good_arrays(fmu_dir, tmp_path, monkeypatch):
    """controller_step after a raise: with sigma_prev of the right length it
    copies sigma (the library is not left in an error state)."""
    reported = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: reported.append(u.exc_type))
    assert native.use_native(_shipped(fmu_dir, tmp_path)) is None
    step = Kernel(native.native_address("controller.controller_step"))
    _, bad = _table(0, 13, 20, 3, 1, 12, 4)
    table, good = _table(0, 13, 20, 4, 1, 12, 4)
    table.keep[5][:] = [1.0, 2.0, 3.0, 4.0]
    step(0.0, 1e-3, bad.ctypes.data)
    assert reported == [ValueError]
    assert step(0.0, 1e-3, good.ctypes.data) == 0 and reported == [ValueError]
    assert list(table.keep[2]) == [1.0, 2.0, 3.0, 4.0] and table.keep[3][0] == 1.0


def test_the_allocating_kernels_leave_no_block_after_many_calls(fmu_dir, tmp_path):
    """controller_refresh allocates its temporaries at every call: after
    2000 calls from the library none is held."""
    from fmus.kernels import slave_instance

    assert native.use_native(_shipped(fmu_dir, tmp_path)) is None
    lib = native.native_library()
    s = slave_instance("auv2sm_controller")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    table = s.fast_kernels()[3]
    array = table.array()
    kernel = Kernel(native.native_address("controller.controller_refresh"))
    before, allocated = lib.auv2sm_nrt_live(), lib.auv2sm_nrt_allocated()
    for _ in range(2000):
        assert kernel(0.0, 0.0, array.ctypes.data) == 0
    assert lib.auv2sm_nrt_allocated() - allocated >= 2000
    assert lib.auv2sm_nrt_live() == before


def test_the_build_says_why_it_makes_no_library(monkeypatch, tmp_path):
    """Another machine, an empty cache, a cache entry of another layout or
    whose object is not x86-64 ELF: the build step refuses with the reason
    (``collect`` then ships the folder without the library and prints it)."""
    from types import SimpleNamespace

    from fmus import kernels

    with monkeypatch.context() as m:
        m.setattr(kernels.platform, "machine", lambda: "aarch64")
        with pytest.raises(kernels.NativeUnavailable, match="Linux x86-64 only, not Linux aarch64"):
            kernels.native_library(tmp_path, tmp_path)
    with pytest.raises(kernels.NativeUnavailable, match="no C callback of plant/cfuncs"):
        kernels.native_library(tmp_path / "out", tmp_path)
    with pytest.raises(kernels.NativeUnavailable, match="plant/x.nbc: a cache entry of a layout"):
        kernels.cfunc_object(("stepper_step", "object"), "plant/x.nbc")
    fndesc = SimpleNamespace(llvm_cfunc_wrapper_name="cfunc._ZN5plant1fE")
    env = SimpleNamespace(env_name="_ZN08NumbaEnv5plant1fE")
    payload = [("f", "object", (b"BC\xc0\xde" + b"\0" * 40, b"")), fndesc, *[None] * 6, (env,)]
    with pytest.raises(kernels.NativeUnavailable, match="no x86-64 ELF relocatable object"):
        kernels.cfunc_object(payload, "plant/x.nbc")
    elf = b"\x7fELF\x02\x01\x01" + b"\0" * 9 + b"\x01\x00\x3e\x00" + b"\0" * 40
    payload[0] = ("f", "object", (elf + b"cfunc._ZN5plant1fE\0", b""))
    assert kernels.cfunc_object(payload, "plant/x.nbc") == (
        payload[0][2][0], "cfunc._ZN5plant1fE", ("_ZN08NumbaEnv5plant1fE",))
    payload[0] = ("f", "object", (elf, b""))
    with pytest.raises(kernels.NativeUnavailable, match="entry symbol cfunc._ZN5plant1fE is not"):
        kernels.cfunc_object(payload, "plant/x.nbc")


#: in a fresh process (nothing registered, so that a case gets as far as
#: the symbols): use_native on each folder, its reasons as JSON
REFUSALS = r"""
import json, sys
from plant import native
print(json.dumps([native.use_native(folder) for folder in sys.argv[1:]]))
"""


def test_a_manifest_of_the_wrong_types_is_refused_not_raised(fmu_dir, tmp_path):
    """A manifest that parses but whose entries have other types (a number
    for the library's file, for a symbol, a list for what it fits) or that
    names a file outside its folder: ``use_native`` refuses it with the
    reason, it never raises into the FMU's import.  The symbol case has the
    real library (its SHA-256 the manifest's)."""
    shipped = _shipped(fmu_dir, tmp_path)
    real = json.loads((shipped / jit.MANIFEST).read_text())["native"]
    cases = {"library": (5, "not a file inside the folder"),
             "symbols": ({"plant.noop": 7}, "unusable (TypeError"),
             "fits": ([1, 2], "unreadable (TypeError"),
             "outside": ("../" + NATIVE, "not a file inside the folder"),
             "absolute": (str(shipped / NATIVE), "not a file inside the folder")}
    for key, (value, _) in cases.items():
        folder = tmp_path / key
        shutil.copytree(shipped, folder)
        entry = dict(real, **{"library" if key in ("outside", "absolute") else key: value})
        (folder / native.MANIFEST).write_text(json.dumps({"native": entry}))
    done = subprocess.run([sys.executable, "-c", REFUSALS, *(str(tmp_path / k) for k in cases)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr[-3000:]
    reasons = json.loads(done.stdout.strip().splitlines()[-1])
    for (key, (_, says)), why in zip(cases.items(), reasons):
        assert why is not None and says in why, (key, why)


def test_the_bindings_name_every_exception_variable_even_side_by_side():
    """numba's objects hold their undefined names NUL-separated, one after
    another (``\\0PyExc_SystemError\\0PyExc_RuntimeError\\0`` in every kernel):
    each is bound, so that a raise of any of them gets its class."""
    code = b"\x7fELF\0PyExc_SystemError\0PyExc_RuntimeError\0numba_gil_ensure\0PyExc_ValueError\0"
    source = bindings_source([CFuncObject(code, "cfunc._ZN5plant4noop", ())])
    bound = [line.strip(" &,") for line in source.splitlines() if "&PyExc_" in line]
    assert bound == ["PyExc_RuntimeError", "PyExc_SystemError", "PyExc_ValueError"], source
