"""The kernels an FMU carries (fmus/kernels.py, plant/jit.py): a new host
with an empty cache loads them instead of compiling; a shipped kernel that
does not fit or is damaged is compiled instead (with a log line saying why);
the shipped code gives the numbers of the code compiled here, bit for bit."""
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fmu_drive import SOURCE
from fmus.build import FMUS
from fmus.coldstart import first_use, fresh_env
from fmus.kernels import FOLDER
from plant import jit

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="the kernels are numba's")


#: run in a fresh process with fmpy only: each FMU for 60 steps with
#: changing inputs (and, for the plant, input derivatives), every output
#: and output derivative read after every step; prints them as hex floats
DRIVE = SOURCE + r"""
import json, sys
out = {}
for fmu in sys.argv[1:]:
    name = read_model_description(fmu).coSimulation.modelIdentifier
    out[name] = co_simulate(fmu, "drive", 60, logging=True)
print(json.dumps(out))
"""


def _drive(fmus, env, cwd) -> dict:
    proc = subprocess.run([sys.executable, "-c", DRIVE, *map(str, fmus)], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _files(folder: Path) -> list:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def test_every_fmu_ships_kernels_for_the_portable_cpu_only(fmu_dir):
    """The manifest fits this process and lists every file with its hash;
    every entry numba saved is for the generic CPU (code for this machine's
    CPU would not run on another; numba's key names the CPU, and the
    shipped lookup asks for the generic one only)."""
    for name in FMUS:
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            prefix = f"resources/{FOLDER}/"
            members = [n for n in z.namelist() if n.startswith(prefix) and not n.endswith("/")]
            manifest = json.loads(z.read(prefix + jit.MANIFEST))
            assert manifest["target"] == jit.kernel_target()
            assert sorted(manifest["files"]) == sorted(
                n[len(prefix):] for n in members if not n.endswith(jit.MANIFEST))
            indexes = [n for n in members if n.endswith(".nbi")]
            assert len(indexes) >= 30  # every compiled function of plant/ and controller/
            for n in indexes:
                overloads = jit.index_entries(z.read(n))
                assert overloads, n  # written by this numba for these sources
                for sig, magic, code in overloads:
                    assert magic[1:] == ("generic", ""), (n, magic)


@pytest.mark.parametrize("name", list(FMUS))
def test_a_new_host_loads_the_shipped_kernels_without_compiling(fmu_dir, tmp_path, name):
    """Fresh HOME, empty caches, fmpy only: instantiate, initialize and a
    step write nothing to numba's cache (nothing was compiled) and log
    nothing (no shipped kernel was refused)."""
    (tmp_path / "cache").mkdir()
    (tmp_path / "numba").mkdir()
    r = first_use(fmu_dir / f"{name}.fmu", tmp_path)
    assert r["compiled"] == 0 and r["log"] == [], r
    assert _files(tmp_path / "numba") == []


def test_a_damaged_shipped_kernel_is_compiled_instead(fmu_dir, tmp_path):
    """One data file of the shipped kernels altered by a byte: that kernel
    is compiled here (its two cache files written), one log line names the
    file, the others still load from the FMU and the FMU steps as usual."""
    src = fmu_dir / "Disturbance.fmu"
    bad = tmp_path / "Disturbance.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.startswith(f"resources/{FOLDER}/plant/cfuncs.noop-") \
                    and item.filename.endswith(".nbc"):
                data = data[:100] + bytes([data[100] ^ 1]) + data[101:]
                damaged = item.filename.rsplit("/", 1)[1]
            zout.writestr(item, data)
    home = tmp_path / "home"
    for d in ("cache", "numba"):
        (home / d).mkdir(parents=True)
    r = first_use(bad, home, AUV_NATIVE_KERNELS="0")  # the slaves on numba's kernels
    assert r["compiled"] == 2, r
    assert sorted(p.name for p in (home / "numba").rglob("*") if p.is_file())[0].startswith(
        "cfuncs.noop-")
    log = r["log"]  # the library turned off as asked is not logged: the damage only
    assert len(log) == 1 and damaged in log[0] and "damaged" in log[0], log


def test_shipped_kernels_that_do_not_fit_are_refused_with_the_reason(fmu_dir, tmp_path):
    """Another numba, another CPU, another source, an unreadable manifest:
    use_kernels refuses the folder and says why; the folder as shipped fits."""
    jit.load_numba()  # checked at once (before numba's import, when it is imported)
    jit.kernel_notes()  # the notes of earlier tests in this process
    with zipfile.ZipFile(fmu_dir / "AUVPlant.fmu") as z:
        z.extractall(tmp_path / "x", [n for n in z.namelist() if f"/{FOLDER}/" in n])
    shipped = tmp_path / "x" / "resources" / FOLDER
    manifest = json.loads((shipped / jit.MANIFEST).read_text())
    cases = {"numba": "0.1.0", "cpu": "znver3", "sources": "0" * 16, "python": "cpython-2.7"}
    for key, value in cases.items():
        folder = tmp_path / key
        shutil.copytree(shipped, folder)
        changed = dict(manifest, target=dict(manifest["target"], **{key: value}))
        (folder / jit.MANIFEST).write_text(json.dumps(changed))
        why = jit.use_kernels(folder)
        assert why is not None and key in why and repr(value) in why, why
    broken = tmp_path / "broken"
    shutil.copytree(shipped, broken)
    (broken / jit.MANIFEST).write_text("{not json")
    assert "unreadable" in jit.use_kernels(broken)
    assert jit._refusal(shipped) is None
    notes = jit.kernel_notes()
    assert len(notes) == 5 and all("compiled here" in n for n in notes), notes
    assert all(s.folder != folder for s in jit._SHIPPED for folder in [broken])


def test_shipped_kernels_give_the_numbers_of_the_ones_compiled_here(fmu_dir, tmp_path):
    """Each FMU 60 steps with changing inputs, input and output derivatives:
    run on the shipped (generic CPU) kernels in a new host, and with
    AUV_SHIPPED_KERNELS=0 on the kernels this machine compiles for its own
    CPU (numba's cache of this machine): the same outputs bit for bit."""
    fmus = [fmu_dir / f"{n}.fmu" for n in FMUS]
    new = tmp_path / "new"
    (new / "cache").mkdir(parents=True)
    (new / "numba").mkdir()
    shipped = _drive(fmus, fresh_env(new, AUV_NUMBA_CACHE=str(new / "numba")), new)
    assert _files(new / "numba") == []  # all of it ran on the shipped code
    here = tmp_path / "here"
    (here / "cache").mkdir(parents=True)
    env = fresh_env(here, AUV_SHIPPED_KERNELS="0",
               AUV_NUMBA_CACHE=str(Path(jit.kernel_cache_dir()).parent))
    local = _drive(fmus, env, here)
    assert set(shipped) == set(FMUS)
    for name in FMUS:
        assert len(shipped[name]) == 60
        assert shipped[name] == local[name], name
    assert len({tuple(r) for r in shipped["AUVPlant"]}) == 60  # the state moved


def test_the_sources_digest_covers_what_the_shipped_kernels_are_compiled_with(monkeypatch):
    """Another numba (llvmlite, NumPy, Python) compiles other code: the FMUs
    built before are out of date, as after an edit of the sources."""
    from fmus import build

    before = build.sources_digests(["AUVPlant"])
    here = build.toolchain()
    assert here.startswith(f"{sys.implementation.name} ") and f"numba {jit.load_numba().__version__}" in here
    monkeypatch.setattr(build, "toolchain", lambda: here.replace("numba ", "numba 0."))
    assert build.sources_digests(["AUVPlant"]) != before


#: in a fresh process: load the cached kernels, then compile a new function
#: that needs lowerings a load does not install (np.linalg, np.sort), and run both
LOAD_THEN_COMPILE = r"""
import sys
import numpy as np
from plant import ckernels, jit
from plant.dynamics import plant_rhs
kernel = ckernels.stepper_step
loaded_without_refresh = "numba.np.linalg" not in sys.modules
import numba

@numba.njit
def fresh(x):
    return np.linalg.norm(np.sort(x))

y = np.zeros(13); y[3] = 1.0; y[7:13] = 0.3
out = np.zeros(13)
from plant.parameters import VehicleParameters
plant_rhs(0.0, y, np.ones(12), np.asarray(VehicleParameters().packed()), out)
print(loaded_without_refresh, kernel.address != 0, fresh(np.array([4.0, 3.0])),
      bool(np.all(np.isfinite(out))), out[7] != 0.0)
"""


def test_loading_a_cached_kernel_skips_the_targets_refresh_and_a_later_compile_still_works():
    """A kernel loaded from the cache starts numba's runtime only, not its
    target refresh (every lowering imported, 0.2 s a process); a function
    compiled afterwards in the same process refreshes by itself and runs."""
    done = subprocess.run([sys.executable, "-c", LOAD_THEN_COMPILE], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["True", "True", "5.0", "True", "True"], done.stdout


def test_the_portable_compile_says_what_is_done_and_left_as_it_goes(tmp_path, monkeypatch,
                                                                    capfd):
    """The build's longest part on a new machine, the portable compile (up
    to a minute), says that it compiles, then a line a module with the time
    spent and an estimate of what is left; loaded from its cache, it says
    nothing of the kind."""
    from fmus import kernels

    monkeypatch.setattr(kernels, "_portable_cache", lambda: tmp_path / "portable")
    modules = ["auv2sm_disturbance", "auv2sm_trajectory"]
    assert kernels.compile_kernels(tmp_path / "first", modules) == tmp_path / "first"
    said = [line for line in capfd.readouterr().err.splitlines()
            if line.startswith("fmus.kernels: ")]
    assert said[0].startswith("fmus.kernels: compiling the FMUs' kernels"), said
    done = [line for line in said if " compiled (" in line]
    assert [line.split(" compiled (")[0] for line in done] == [
        f"fmus.kernels: {m}" for m in modules], said
    assert "(1 of 2, " in done[0] and "s left)" in done[0] and "(2 of 2, " in done[1], said
    assert kernels.compile_kernels(tmp_path / "again", modules) == tmp_path / "again"
    assert not [line for line in capfd.readouterr().err.splitlines()
                if "compil" in line], "a cached compile said it compiles"
