"""Builds and extraction under concurrency and against broken or hostile
files: two builders into one folder give one whole FMU; a broken or stale
project FMU is rebuilt; a third-party FMU that is damaged, lacks this
platform's binary, is not a regular file, expands too far or writes outside
its folder is refused by name and leaves nothing in the temporary folder;
extraction folders of killed runs are removed by a later one."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from cosim.fmi import ComponentError, component, load_component
from cosim.scenario.resolver import ensure_project_fmus
from fmus.build import FMUS, SOURCES_MEMBER, build, fmu_problems, sources_digests
from conftest import flip_member

ROOT = Path(__file__).resolve().parents[1]
TS = 2e-4
PYTHONFMU_SO = "binaries/linux64/AUVPlant.pythonfmu.so"

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the FMUs carry their shim on Linux only")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """The five project FMUs, built once by one builder."""
    out = tmp_path_factory.mktemp("fmus")
    build(out)
    return out


@pytest.fixture
def private_tmp(tmp_path, monkeypatch) -> Path:
    """A temporary folder of this test's own for the extractions (and
    ``tmp_path/extracted`` for the cached ones of the project's FMUs)."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    monkeypatch.setenv(component.EXTRACT_CACHE_VAR, str(tmp_path / "extracted"))
    return d


def copy_fmu(src: Path, dst: Path, drop=lambda name: False, extra=()) -> Path:
    """``src`` rewritten to ``dst`` without the members ``drop`` selects and
    with ``extra`` (name, bytes) members appended (a name may repeat)."""
    with zipfile.ZipFile(src) as zs, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zd:
        for info in zs.infolist():
            if not drop(info.filename):
                zd.writestr(info, zs.read(info))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "Duplicate name" is the point
            for name, data in extra:
                zd.writestr(name, data)
    return dst


def step_plant(fmu: Path, n: int = 50) -> np.ndarray:
    """r, quat, nu of AUVPlant after ``n`` steps of TS with tau[3] = 80 N."""
    c = load_component("plant", fmu)
    c.instantiate()
    try:
        c.setup(0.0, 1.0)
        c.enter_initialization()
        c.exit_initialization()
        c.set_value("tau[3]", 80.0)
        for k in range(n):
            c.step(k * TS, TS)
        assert c.time == pytest.approx(n * TS, rel=1e-12)
        names = [f"r[{i}]" for i in range(1, 4)] + [f"quat[{i}]" for i in range(1, 5)] + \
            [f"nu[{i}]" for i in range(1, 7)]
        return np.array([c.get_value(v) for v in names])
    finally:
        c.terminate()
        c.free()


# --------------------------------------------------------------------- builds

BUILDER = textwrap.dedent("""
    import json, os, sys, time
    from pathlib import Path
    out, ready, go = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    from fmus.build import build
    ready.touch()
    while not go.exists():
        time.sleep(0.005)
    fmu, = build(out, ["AUVPlant"])
    print(json.dumps({"inode": os.stat(fmu).st_ino}))
""")


@linux_only
def test_two_concurrent_builds_into_a_fresh_folder_give_one_whole_fmu(tmp_path, built,
                                                                       private_tmp):
    out = tmp_path / "fresh"
    go = tmp_path / "go"
    ready = [tmp_path / f"ready{i}" for i in range(2)]
    procs = [subprocess.Popen([sys.executable, "-c", BUILDER, str(out), str(r), str(go)],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for r in ready]
    deadline = time.monotonic() + 120
    while not all(r.exists() for r in ready) and time.monotonic() < deadline:
        time.sleep(0.01)
    go.touch()  # both start building within a few milliseconds of each other
    results = [p.communicate(timeout=180) for p in procs]
    for p, (stdout, stderr) in zip(procs, results):
        assert p.returncode == 0, stderr
        assert "Traceback" not in stderr
    # one built it; the other waited for the lock and found it up to date
    assert len({json.loads(stdout)["inode"] for stdout, _ in results}) == 1
    assert sum("waiting for the build in progress" in stderr for _, stderr in results) == 1
    fmu = out / "AUVPlant.fmu"
    assert sorted(p.name for p in out.iterdir()) == [".build.lock", "AUVPlant-fmi3.fmu",
                                                     "AUVPlant.fmu"]
    with zipfile.ZipFile(fmu) as zf:
        assert max(Counter(zf.namelist()).values()) == 1
        assert zf.testzip() is None
        assert len(zf.read("binaries/linux64/AUVPlant.so")) < len(zf.read(PYTHONFMU_SO))
    assert fmu_problems(fmu, "AUVPlant", sources_digests(["AUVPlant"])["AUVPlant"]) == []
    # it steps exactly as the FMU of a lone build does
    y = step_plant(fmu)
    assert y[9] > 1e-3  # heave velocity from tau[3] = 80 N: it moved
    assert np.array_equal(y, step_plant(built / "AUVPlant.fmu"))


def _duplicate_binary(fmu: Path, dst: Path) -> None:
    """The artefact of the old race: pythonfmu's binary twice, the second the shim."""
    with zipfile.ZipFile(fmu) as zf:
        shim = zf.read("binaries/linux64/AUVPlant.so")
    copy_fmu(fmu, dst, extra=[(PYTHONFMU_SO, shim)])


def _other_sources(fmu: Path, dst: Path) -> None:
    copy_fmu(fmu, dst, drop=lambda n: n == SOURCES_MEMBER, extra=[(SOURCES_MEMBER, "0" * 64)])


@linux_only
@pytest.mark.parametrize("breakage", [_duplicate_binary, _other_sources],
                         ids=["member-twice", "built-from-other-sources"])
def test_a_broken_or_stale_project_fmu_is_rebuilt_and_only_it(tmp_path, built, breakage):
    from fmus.fmi3 import fmi3_name

    d = tmp_path / "fmus"
    d.mkdir()
    files = [v for name in FMUS for v in (name, fmi3_name(name))]  # one build makes both
    for name in files:
        shutil.copy2(built / f"{name}.fmu", d / f"{name}.fmu")
    breakage(built / "AUVPlant.fmu", d / "AUVPlant.fmu")
    digest = sources_digests(["AUVPlant"])["AUVPlant"]
    assert fmu_problems(d / "AUVPlant.fmu", "AUVPlant", digest) != []
    inodes = {name: os.stat(d / f"{name}.fmu").st_ino for name in files}
    ensure_project_fmus(d)
    assert fmu_problems(d / "AUVPlant.fmu", "AUVPlant", digest) == []
    assert os.stat(d / "AUVPlant.fmu").st_ino != inodes["AUVPlant"]
    rebuilt = ("AUVPlant", fmi3_name("AUVPlant"))
    assert {n: os.stat(d / f"{n}.fmu").st_ino for n in files if n not in rebuilt} == \
        {n: i for n, i in inodes.items() if n not in rebuilt}


# ------------------------------------------------------------------ extraction




def test_a_corrupted_member_is_refused_naming_file_and_member(tmp_path, built, private_tmp):
    fmu = tmp_path / "Damaged.fmu"
    shutil.copy(built / "AUVPlant.fmu", fmu)
    flip_member(fmu, PYTHONFMU_SO)
    with pytest.raises(ComponentError) as err:
        load_component("plant", fmu)
    assert str(fmu) in str(err.value) and PYTHONFMU_SO in str(err.value)
    assert list(private_tmp.iterdir()) == []  # no half-extracted folder
    assert list((tmp_path / "extracted").iterdir()) == []  # nor in the cache


def test_an_fmu_without_a_binary_for_this_platform_is_refused_with_the_platforms_it_has(
        tmp_path, built, private_tmp):
    fmu = copy_fmu(built / "AUVPlant.fmu", tmp_path / "WindowsOnly.fmu",
                   drop=lambda n: n.startswith(("binaries/linux64/", "binaries/win64/")),
                   extra=[("binaries/win64/AUVPlant.dll", b"MZ")])  # built with mingw or not
    with pytest.raises(ComponentError) as err:
        load_component("plant", fmu)
    msg = str(err.value)
    assert str(fmu) in msg and "binaries/linux64/AUVPlant.so" in msg
    assert "it has binaries for win64" in msg
    assert list(private_tmp.iterdir()) == []


def test_a_member_twice_or_a_member_outside_the_folder_is_refused(tmp_path, built, private_tmp):
    twice = tmp_path / "Twice.fmu"
    _duplicate_binary(built / "AUVPlant.fmu", twice)
    with pytest.raises(ComponentError, match=rf"{PYTHONFMU_SO}' occurs twice"):
        load_component("plant", twice)
    escape = copy_fmu(built / "AUVPlant.fmu", tmp_path / "Escape.fmu",
                      extra=[("resources/../../escaped.txt", b"x")])
    with pytest.raises(ComponentError, match=r"outside the extraction folder.*'\.\.'"):
        load_component("plant", escape)
    assert not (tmp_path / "escaped.txt").exists() and not (private_tmp / "escaped.txt").exists()
    assert list(private_tmp.iterdir()) == []


PROBE = textwrap.dedent("""
    import sys
    from cosim.fmi import ComponentError, load_component
    for path in sys.argv[1:]:
        try:
            load_component("x", path)
            print("LOADED", path)
        except ComponentError as exc:
            print(exc)
""")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_a_device_or_a_directory_is_refused_before_it_is_opened(tmp_path):
    fifo = tmp_path / "pipe.fmu"
    os.mkfifo(fifo)
    folder = tmp_path / "folder.fmu"
    folder.mkdir()
    # in a child process: opening a FIFO to read it would block for ever
    proc = subprocess.run([sys.executable, "-c", PROBE, str(fifo), "/dev/null", str(folder)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines == [f"component x: {fifo} is a FIFO (named pipe), not a regular file: give "
                     f"the FMU as a file (a zip archive)",
                     "component x: /dev/null is a character device, not a regular file: give "
                     "the FMU as a file (a zip archive)",
                     f"component x: {folder} is a directory, not a regular file: give the FMU "
                     f"as a file (a zip archive)"]


@pytest.fixture(scope="module")
def bombs(built, tmp_path_factory) -> dict[str, Path]:
    """AUVPlant with 100 MB of zeros added (a few hundred kB compressed), and
    with 4 MB of zeros (over the ratio limit, under the size limit)."""
    d = tmp_path_factory.mktemp("bombs")
    out = {}
    for label, mib in (("big", 100), ("small", 4)):
        dst = copy_fmu(built / "AUVPlant.fmu", d / f"Bomb{label}.fmu")
        with zipfile.ZipFile(dst, "a", zipfile.ZIP_DEFLATED) as zf, \
                zf.open("resources/zeros.bin", "w") as fh:
            for _ in range(mib):
                fh.write(bytes(1 << 20))
        out[label] = dst
    # the zeros add a few hundred kB to the FMU
    assert out["big"].stat().st_size - (built / "AUVPlant.fmu").stat().st_size < 1_000_000
    return out


def test_a_zip_bomb_is_refused_by_the_size_limit_set_in_the_environment(bombs, private_tmp,
                                                                         monkeypatch):
    monkeypatch.setenv("AUV_MAX_EXTRACT_BYTES", str(50 << 20))
    with pytest.raises(ComponentError) as err:
        load_component("plant", bombs["big"])
    msg = str(err.value)
    assert str(bombs["big"]) in msg
    assert f"over the limit of {50 << 20} bytes" in msg and "AUV_MAX_EXTRACT_BYTES=" in msg
    assert list(private_tmp.iterdir()) == []


def test_a_zip_bomb_is_refused_by_the_ratio_limit_which_the_environment_raises(
        bombs, private_tmp, monkeypatch):
    with pytest.raises(ComponentError) as err:
        load_component("plant", bombs["small"])
    msg = str(err.value)
    assert "'resources/zeros.bin' expands" in msg and "ratio limit of 200" in msg
    assert "AUV_MAX_EXTRACT_RATIO=" in msg
    assert list(private_tmp.iterdir()) == []
    monkeypatch.setenv("AUV_MAX_EXTRACT_RATIO", "100000")
    c = load_component("plant", bombs["small"])
    assert (c.unzip_dir / "resources" / "zeros.bin").stat().st_size == 4 << 20


def test_extraction_folders_of_dead_processes_are_removed_and_live_ones_kept(
        tmp_path, built, private_tmp, monkeypatch):
    monkeypatch.setenv(component.EXTRACT_CACHE_VAR, "off")  # each process extracts its own
    dead = subprocess.Popen(["true"])
    dead.wait()
    live = subprocess.Popen(["sleep", "60"])
    try:
        old = time.time() - 10 * component.STALE_AFTER_S
        folders = {
            "dead": private_tmp / f"{component.EXTRACT_PREFIX}{dead.pid}-AUVPlant-abc",
            "dead-part": private_tmp / f"{component.EXTRACT_PREFIX}{dead.pid}-AUVPlant-def.part",
            "dead-young": private_tmp / f"{component.EXTRACT_PREFIX}{dead.pid}-AUVPlant-ghi",
            "live": private_tmp / f"{component.EXTRACT_PREFIX}{live.pid}-AUVPlant-jkl",
        }
        for label, f in folders.items():
            (f / "resources").mkdir(parents=True)
            (f / "resources" / "x.py").write_text("x = 1\n")
            if label != "dead-young":
                os.utime(f, (old, old))
        fmu = shutil.copy(built / "AUVPlant.fmu", tmp_path / "Fresh.fmu")
        c = load_component("plant", Path(fmu))
        left = {label for label, f in folders.items() if f.exists()}
        assert left == {"dead-young", "live"}
        assert c.unzip_dir.parent == private_tmp
        assert c.unzip_dir.name.startswith(f"{component.EXTRACT_PREFIX}{os.getpid()}-Fresh-")
    finally:
        live.kill()
        live.wait()
