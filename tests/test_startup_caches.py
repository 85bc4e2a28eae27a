"""What a run no longer does again each time, and that it still catches what
the full work caught: the CRCs of a project FMU are read once per file (the
folder's ``.checked.json``), and a project FMU is extracted once, into a
folder named by the hash of its bytes, shared by later runs and by
processes running at once."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path

import pytest

from cosim.fmi import component, load_component
from cosim.scenario import resolver
from cosim.scenario.resolver import ensure_project_fmus
from fmus.build import (
    CHECKED_NAME, FMUS, PART_PREFIX, SOURCES_MEMBER, CrcRecord, build, fmu_problems,
    sources_digests,
)
from fmus.fmi3 import fmi3_name
from conftest import flip_member

ROOT = Path(__file__).resolve().parents[1]
FILES = [v for name in FMUS for v in (name, fmi3_name(name))]
PYTHONFMU_SO = "binaries/linux64/AUVPlant.pythonfmu.so"

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the FMUs carry their shim on Linux only")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fmus")
    build(out)
    return out


@pytest.fixture
def folder(tmp_path, built, monkeypatch) -> Path:
    """A folder of copies of the project's FMUs, none of them checked yet
    (by this process either)."""
    d = tmp_path / "fmus"
    d.mkdir()
    for name in FILES:
        shutil.copy2(built / f"{name}.fmu", d / f"{name}.fmu")
    monkeypatch.setattr(resolver, "_VERIFIED", {})
    return d


@pytest.fixture
def crc_reads(monkeypatch) -> list[str]:
    """The files whose every member's CRC is read (zipfile's testzip)."""
    reads: list[str] = []
    testzip = zipfile.ZipFile.testzip

    def counted(self):
        reads.append(Path(getattr(self.fp, "name", self.filename) or "").name)
        return testzip(self)

    monkeypatch.setattr(zipfile.ZipFile, "testzip", counted)
    return reads




# ------------------------------------------------------------------ the CRC record

def test_a_second_check_of_unchanged_fmus_reads_no_member_again(folder, crc_reads, monkeypatch):
    ensure_project_fmus(folder)
    assert sorted(crc_reads) == sorted(f"{n}.fmu" for n in FILES)
    record = json.loads((folder / CHECKED_NAME).read_text())
    assert sorted(record) == sorted(f"{n}.fmu" for n in FILES)
    del crc_reads[:]
    monkeypatch.setattr(resolver, "_VERIFIED", {})  # as a new process finds it
    assert ensure_project_fmus(folder) == folder
    assert crc_reads == []


@linux_only
@pytest.mark.parametrize("how", ["in place, times set back", "replaced"])
def test_a_file_damaged_after_its_check_is_read_again_and_rebuilt(folder, crc_reads, monkeypatch,
                                                                  capsys, how):
    ensure_project_fmus(folder)
    fmu = folder / "AUVPlant.fmu"
    before = os.stat(fmu)
    if how == "replaced":
        damaged = folder / "damaged.tmp"
        shutil.copy2(fmu, damaged)
        flip_member(damaged, PYTHONFMU_SO)
        os.replace(damaged, fmu)
    else:
        flip_member(fmu, PYTHONFMU_SO)
        os.utime(fmu, ns=(before.st_atime_ns, before.st_mtime_ns))
        assert os.stat(fmu).st_mtime_ns == before.st_mtime_ns
    del crc_reads[:]
    monkeypatch.setattr(resolver, "_VERIFIED", {})
    ensure_project_fmus(folder)
    # that file only (then the build's own check of it and of what it built)
    assert {r for r in crc_reads if not r.startswith(PART_PREFIX)} == {"AUVPlant.fmu"}
    assert f"member '{PYTHONFMU_SO}' fails its CRC check" in capsys.readouterr().err
    digest = sources_digests(["AUVPlant"])["AUVPlant"]
    assert fmu_problems(fmu, "AUVPlant", digest) == []  # rebuilt, whole
    assert os.stat(fmu).st_ino != before.st_ino


def test_a_noted_file_from_other_sources_or_without_its_binary_is_still_refused(folder, tmp_path):
    record = CrcRecord(folder)
    fmu = folder / "AUVPlant.fmu"
    digest = sources_digests(["AUVPlant"])["AUVPlant"]
    assert fmu_problems(fmu, "AUVPlant", digest, record) == []
    assert record.whole(fmu.name, os.stat(fmu))
    assert fmu_problems(fmu, "AUVPlant", "0" * 64, record) == [
        "built from other sources than the current ones"]
    # a copy without the shim is a file of its own: noted apart, refused
    lacking = folder / "Lacking.fmu"
    with zipfile.ZipFile(fmu) as zs, zipfile.ZipFile(lacking, "w") as zd:
        for info in zs.infolist():
            if info.filename != "binaries/linux64/AUVPlant.so":
                zd.writestr(info, zs.read(info))
    if sys.platform.startswith("linux"):
        assert fmu_problems(lacking, "AUVPlant", digest, record) == [
            "member 'binaries/linux64/AUVPlant.so' is missing"]


@pytest.mark.parametrize("record", ["torn", "a folder"])
def test_a_torn_or_unwritable_record_costs_a_full_check_and_nothing_else(folder, crc_reads,
                                                                       monkeypatch, record):
    stamp = folder / CHECKED_NAME
    if record == "torn":  # what a process killed while writing cannot leave, and worse
        stamp.write_text('{"AUVPlant.fmu": [1, 2')
        (folder / f"{PART_PREFIX}checked-1-abc.json").write_text("{")
    else:
        stamp.mkdir()
    for _ in range(2):
        del crc_reads[:]
        monkeypatch.setattr(resolver, "_VERIFIED", {})
        assert ensure_project_fmus(folder) == folder
        assert len(crc_reads) == (len(FILES) if record == "a folder" or _ == 0 else 0)
    if record == "torn":
        assert sorted(json.loads(stamp.read_text())) == sorted(f"{n}.fmu" for n in FILES)
    else:
        assert stamp.is_dir() and not list(folder.glob(f"{PART_PREFIX}checked-*"))


CHECKER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    d, go = Path(sys.argv[1]), Path(sys.argv[2])
    from cosim.scenario.resolver import ensure_project_fmus
    while not go.exists():
        time.sleep(0.002)
    ensure_project_fmus(d)
""")


def test_two_processes_checking_at_once_both_pass_and_leave_a_whole_record(folder, tmp_path):
    go = tmp_path / "go"
    procs = [subprocess.Popen([sys.executable, "-c", CHECKER, str(folder), str(go)], cwd=ROOT,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    time.sleep(1.5)
    go.touch()
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        assert "building" not in err
    record = CrcRecord(folder)
    assert all(record.whole(f"{n}.fmu", os.stat(folder / f"{n}.fmu")) for n in FILES)
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [CHECKED_NAME] + [f"{n}.fmu" for n in FILES])


# ------------------------------------------------------------ the extraction cache

LOADER = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    go = Path(sys.argv[2])
    from cosim.fmi import load_component
    while not go.exists():
        time.sleep(0.002)
    c = load_component("plant", sys.argv[1])
    print(c.unzip_dir, os.stat(c.unzip_dir).st_ino)
""")


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    d = tmp_path / "extracted"
    monkeypatch.setenv(component.EXTRACT_CACHE_VAR, str(d))
    monkeypatch.setattr(component, "_SWEPT", set())
    return d


def _load_in_processes(fmu: Path, n: int, tmp_path: Path) -> list[tuple[Path, int]]:
    go = tmp_path / f"go-{time.monotonic_ns()}"
    procs = [subprocess.Popen([sys.executable, "-c", LOADER, str(fmu), str(go)], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(n)]
    time.sleep(1.5 if n > 1 else 0)
    go.touch()
    out = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=120)
        assert p.returncode == 0, stderr
        folder, inode = stdout.split()
        out.append((Path(folder), int(inode)))
    return out


def _same_as_archive(folder: Path, fmu: Path) -> None:
    with zipfile.ZipFile(fmu) as zf:
        files = [i for i in zf.infolist() if not i.is_dir()]
        for info in files:
            assert (folder / info.filename).read_bytes() == zf.read(info), info.filename
    written = {p.relative_to(folder).as_posix() for p in folder.rglob("*")
               if p.is_file() and "__pycache__" not in p.parts}
    assert written == {i.filename for i in files} | {component.COMPLETE}


def test_a_project_fmu_is_extracted_once_for_the_processes_that_follow(built, cache, tmp_path):
    fmu = shutil.copy2(built / "AUVPlant.fmu", tmp_path / "AUVPlant.fmu")
    (first, inode), = _load_in_processes(fmu, 1, tmp_path)
    (again, inode_again), = _load_in_processes(fmu, 1, tmp_path)
    assert first.parent == cache and again == first and inode_again == inode
    _same_as_archive(first, fmu)
    # a rebuilt FMU (other bytes at the same path) gets a folder of its own
    with zipfile.ZipFile(fmu, "a") as zf:
        zf.writestr("documentation/extra.txt", "x")
    (changed, _), = _load_in_processes(fmu, 1, tmp_path)
    assert changed.parent == cache and changed != first
    _same_as_archive(changed, fmu)


def test_two_processes_extracting_at_once_share_one_whole_folder(built, cache, tmp_path):
    fmu = shutil.copy2(built / "AUVPlant.fmu", tmp_path / "AUVPlant.fmu")
    (a, ia), (b, ib) = _load_in_processes(fmu, 2, tmp_path)
    assert a == b and ia == ib
    assert [p.name for p in cache.iterdir()] == [a.name]  # no .part left
    _same_as_archive(a, fmu)


KILLED = textwrap.dedent("""
    import shutil, sys, time
    from pathlib import Path
    from cosim.fmi import archive, load_component
    copy, done = shutil.copyfileobj, []
    def slow(src, dst, n):
        copy(src, dst, n)
        done.append(1)
        if len(done) == 20:
            Path(sys.argv[2]).touch()
            time.sleep(600)
    archive.shutil.copyfileobj = slow
    load_component("plant", sys.argv[1])
""")


def test_an_extraction_killed_half_way_is_never_used_and_is_removed(built, cache, tmp_path,
                                                                   monkeypatch):
    fmu = shutil.copy2(built / "AUVPlant.fmu", tmp_path / "AUVPlant.fmu")
    halfway = tmp_path / "halfway"
    p = subprocess.Popen([sys.executable, "-c", KILLED, str(fmu), str(halfway)], cwd=ROOT,
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not halfway.exists() and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.01)
    assert halfway.exists(), p.stderr.read() if p.poll() is not None else "no progress"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    part, = cache.iterdir()
    assert part.name.startswith(f"{component.EXTRACT_PREFIX}{p.pid}-") and part.suffix == ".part"
    monkeypatch.setattr(component, "CACHE_STALE_AFTER_S", 0.0)  # an hour in a cache
    c = load_component("plant", fmu)
    assert c.unzip_dir.parent == cache and not part.exists()
    _same_as_archive(c.unzip_dir, fmu)


def test_an_fmu_not_built_by_the_project_is_extracted_for_the_process_alone(built, cache,
                                                                            tmp_path,
                                                                            monkeypatch):
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    other = tmp_path / "Other.fmu"
    with zipfile.ZipFile(built / "AUVPlant.fmu") as zs, zipfile.ZipFile(other, "w") as zd:
        for info in zs.infolist():
            if info.filename != SOURCES_MEMBER:
                zd.writestr(info, zs.read(info))
    c = load_component("plant", other)
    assert c.unzip_dir.parent == private
    assert c.unzip_dir.name.startswith(f"{component.EXTRACT_PREFIX}{os.getpid()}-Other-")
    assert not cache.exists() or list(cache.iterdir()) == []
    assert c.unzip_dir in component._PRIVATE  # removed at exit


def test_unused_cached_extractions_are_removed_and_recent_ones_kept(tmp_path):
    """Only cached extractions (named and marked so) go: the variable may name
    a folder that holds a user's own folders, however old."""
    old, recent = tmp_path / f"AUVPlant-{'a' * 32}", tmp_path / f"AUVPlant-{'b' * 32}"
    theirs, unmarked = tmp_path / "my-results", tmp_path / f"Actuator-{'c' * 32}"
    for d in (old, recent, theirs, unmarked):
        (d / "resources").mkdir(parents=True)
    for d in (old, recent):
        (d / component.COMPLETE).write_text("x\n")
    long_ago = time.time() - 2 * component.UNUSED_FOR_S
    for d in (old, theirs, unmarked):
        os.utime(d, (long_ago, long_ago))
    assert component.remove_unused_extractions(tmp_path) == [old]
    assert recent.is_dir() and not old.exists() and theirs.is_dir() and unmarked.is_dir()
    assert not list(tmp_path.glob(f"{component.TRASH}*"))  # renamed aside, then removed


def test_a_cached_extraction_not_marked_whole_is_made_again(built, cache, tmp_path):
    """A folder a removal cut short (or anything not marked whole) is never
    used: it is moved aside and the FMU extracted anew."""
    fmu = shutil.copy2(built / "AUVPlant.fmu", tmp_path / "AUVPlant.fmu")
    first = load_component("plant", fmu).unzip_dir
    (first / component.COMPLETE).unlink()
    shutil.rmtree(first / "binaries")  # as a killed removal leaves it
    component._EXTRACTED.clear()
    again = load_component("plant", fmu).unzip_dir
    assert again == first
    _same_as_archive(again, fmu)
