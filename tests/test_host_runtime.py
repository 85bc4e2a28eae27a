"""A C host needs no setup: the status shim finds and loads a Python runtime
itself (``fmus/shim/runtime.c``), and says what it tried when none fits.

The host is the project's own (``tests/c_host.c``), compiled here, run on an
FMU extracted outside the checkout with a clean environment: no LD_PRELOAD,
PYTHONHOME or PYTHONPATH, only HOME (and XDG_CACHE_HOME if set, so that the
kernels compiled by earlier runs are found) and what each case names.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fmus.documentation import ENV_VAR, PYTHON_RECORD

ROOT = Path(__file__).resolve().parents[1]
C_HOST = Path(__file__).resolve().parent / "c_host.c"
TS = 2e-4
STEPS = 100
#: fmi2Instantiate returned NULL (tests/c_host.c)
INSTANTIATE_FAILED = 4

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or not sys.platform.startswith("linux"),
                                reason="needs gcc on Linux")


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    import fmpy

    exe = tmp_path_factory.mktemp("chost") / "host"
    subprocess.run(["gcc", "-O1", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(exe),
                    str(C_HOST), "-ldl"], check=True)
    return exe


@pytest.fixture(scope="module")
def plant(fmu_dir, tmp_path_factory) -> Path:
    """AUVPlant.fmu extracted to a folder outside the checkout."""
    out = tmp_path_factory.mktemp("plant")
    assert ROOT not in out.parents
    return Path(extract(str(fmu_dir / "AUVPlant.fmu"), unzipdir=str(out)))


def clean_env(**extra: str) -> dict[str, str]:
    env = {"HOME": os.environ.get("HOME", "/nonexistent")}
    if "XDG_CACHE_HOME" in os.environ:
        env["XDG_CACHE_HOME"] = os.environ["XDG_CACHE_HOME"]
    env.update(extra)
    return env


def run_host(host: Path, unzipped: Path, env: dict[str, str], cwd: Path
             ) -> subprocess.CompletedProcess:
    md = read_model_description(str(unzipped / "modelDescription.xml"))
    binary = unzipped / "binaries" / "linux64" / "AUVPlant.so"
    return subprocess.run([str(host), str(binary), md.guid, (unzipped / "resources").as_uri(),
                           str(STEPS), repr(TS)], env=env, cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def fmpy_state(fmu: Path) -> np.ndarray:
    """r, quat, nu after the C host's run, by fmpy in this process."""
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier="AUVPlant", instanceName="fmpy")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setReal([vr["tau[3]"]], [80.0])
    for k in range(STEPS):
        slave.doStep(k * TS, TS)
    names = [f"r[{i}]" for i in range(1, 4)] + [f"quat[{i}]" for i in range(1, 5)] + \
        [f"nu[{i}]" for i in range(1, 7)]
    y = np.array(slave.getReal([vr[n] for n in names]))
    slave.terminate()
    slave.freeInstance()
    return y


def copy_of(unzipped: Path, dest: Path, record: str | None) -> Path:
    """A copy of the extracted FMU whose recorded build interpreter is
    ``record`` (None: no record)."""
    shutil.copytree(unzipped, dest)
    if record is None:
        (dest / PYTHON_RECORD).unlink()
    else:
        (dest / PYTHON_RECORD).write_text(record + "\n")
    return dest


def test_the_build_records_its_interpreter(plant):
    assert (plant / PYTHON_RECORD).read_text().strip() == sys.executable


@pytest.mark.parametrize("how", ["named", "recorded", "path"])
def test_a_c_host_with_a_clean_environment_runs_the_plant_like_fmpy(fmu_dir, host, plant,
                                                                    tmp_path, how):
    """Found by AUV2SM_PYTHON, as the interpreter of the build, or as python3
    on the PATH (the record removed): the same state as fmpy's to 1e-15."""
    bindir = str(Path(sys.executable).parent)
    if how == "path" and not (Path(bindir) / "python3").exists():
        pytest.skip(f"no python3 beside {sys.executable}")
    unzipped = plant if how != "path" else copy_of(plant, tmp_path / "fmu", None)
    env = {"named": clean_env(**{ENV_VAR: sys.executable}),
           "recorded": clean_env(),
           "path": clean_env(PATH=bindir)}[how]
    done = run_host(host, unzipped, env, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.split()
    assert lines[-1] == "freed"
    y_c = np.array([float(x) for x in lines[:-1]])
    y_py = fmpy_state(fmu_dir / "AUVPlant.fmu")
    assert y_c[9] > 0.01  # it moved: heave velocity from W - B and tau[3]
    np.testing.assert_allclose(y_c, y_py, rtol=0, atol=1e-15)


def test_an_interpreter_named_that_is_not_there_is_reported(host, plant, tmp_path):
    done = run_host(host, plant, clean_env(**{ENV_VAR: "/nonexistent/python3"}), tmp_path)
    assert done.returncode == INSTANTIATE_FAILED, done.stderr
    assert "found no usable Python runtime" in done.stderr
    assert f"{ENV_VAR}=/nonexistent/python3: no such executable file" in done.stderr
    assert "python3 on the PATH (" not in done.stderr  # a named interpreter is the only one tried


def test_with_no_python_reachable_instantiate_says_what_it_tried(host, plant, tmp_path):
    """No AUV2SM_PYTHON, the build's interpreter gone, nothing on the PATH:
    fmi2Instantiate returns NULL with the documented message, no crash."""
    gone = tmp_path / "gone" / "bin" / "python3"
    unzipped = copy_of(plant, tmp_path / "fmu", str(gone))
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    done = run_host(host, unzipped, clean_env(PATH=str(empty)), tmp_path)
    assert done.returncode == INSTANTIATE_FAILED, done.stderr
    err = done.stderr
    assert "fmi2Instantiate: this FMU runs its model in Python and found no usable Python " \
           "runtime" in err
    assert f"{ENV_VAR}: not set" in err
    assert f"the interpreter this FMU was built with, {gone}: no longer there" in err
    assert f"python3 on the PATH ({empty}): none" in err
    assert "CPython 3.9 or newer with numpy 1.26" in err and "documentation/index.html" in err


@pytest.mark.parametrize("answer, reason", [
    ("version 3.12.0\nnonumpy ModuleNotFoundError: No module named numpy\nnumba no\nend\n",
     "Python 3.12.0 cannot import numpy (ModuleNotFoundError: No module named numpy)"),
    ("version 3.12.0\nnumpy 1.24.4 old\nnumba no\nend\n",
     "Python 3.12.0 has numpy 1.24.4, older than 1.26"),
    ("version 3.13.0\nPy_GIL_DISABLED 1\nnumpy 2.1.0 ok\nnumba no\nend\n",
     "Python 3.13.0 is a free-threaded build"),
    ("version 3.8.18\nend\n", "Python 3.8.18, older than 3.9"),
    ("version 3.12.0\nnumpy 2.1.0 ok\nnumba no\nLIBDIR /nowhere\nINSTSONAME libnope.so.1\nend\n",
     "Python 3.12.0: it has no shared libpython (no libnope.so.1 in /nowhere"),
], ids=["no-numpy", "old-numpy", "free-threaded", "old-python", "no-libpython"])
def test_an_interpreter_that_does_not_fit_is_refused_with_the_reason(host, plant, tmp_path,
                                                                     answer, reason):
    """A python3 on the PATH that does not fit (a stand-in that answers the
    check as such a Python would) is named with what does not fit."""
    fake = tmp_path / "bin" / "python3"
    fake.parent.mkdir()
    fake.write_text(f"#!{sys.executable} -S\nimport sys\nsys.stdout.write({answer!r})\n")
    fake.chmod(0o755)
    unzipped = copy_of(plant, tmp_path / "fmu", None)
    done = run_host(host, unzipped, clean_env(PATH=str(fake.parent)), tmp_path)
    assert done.returncode == INSTANTIATE_FAILED, done.stderr
    assert f"python3 on the PATH, {fake}: {reason}" in done.stderr


# -- a standalone FMU where no Python is installed ------------------------------

#: every Python installation of the machine: folders hidden under an empty
#: tmpfs, files (interpreters, libpython) under /dev/null
HIDDEN_DIRS = ("/root/.pyenv", "/usr/lib/python3*", "/usr/local/lib/python3*")
HIDDEN_FILES = ("/usr/bin/python*", "/usr/local/bin/python*",
                "/usr/lib/x86_64-linux-gnu/libpython*", "/usr/local/lib/libpython*")


def _namespace_command() -> list[str] | None:
    """``unshare`` for a private mount namespace (as root, else in a user
    namespace), or None if this machine allows neither."""
    if shutil.which("unshare") is None:
        return None
    for cmd in (["unshare", "-m", "--propagation", "private"],
                ["unshare", "-r", "-m", "--propagation", "private"]):
        if subprocess.run([*cmd, "true"], capture_output=True).returncode == 0:
            return cmd
    return None


@pytest.fixture(scope="module")
def standalone_plant(tmp_path_factory) -> Path:
    from fmus import build

    out = tmp_path_factory.mktemp("standalone")
    return build.build(out, ["AUVPlant"], standalone=True)[0]


def test_a_standalone_fmu_runs_where_no_python_is_installed(standalone_plant, host, tmp_path):
    """In a mount namespace that hides every Python installation (and the
    build's interpreter with them), the C host runs the standalone plant on
    the runtime it carries, like fmpy to 1e-15."""
    unshare = _namespace_command()
    if unshare is None:
        pytest.skip("no mount namespace here (unshare -m needs root or user namespaces)")
    hidden = [str(Path(sys.base_prefix)), str(Path(sys.prefix))]
    hidden = [p for p in hidden if p not in ("/usr", "/usr/local", "/")]
    unzipped = Path(extract(str(standalone_plant), unzipdir=str(tmp_path / "fmu")))
    md = read_model_description(str(unzipped / "modelDescription.xml"))
    binary = unzipped / "binaries" / "linux64" / "AUVPlant.so"
    env = " ".join(f"{k}={v}" for k, v in clean_env(PATH="/usr/bin:/bin").items())
    script = "\n".join([
        "set -e",
        f"for d in {' '.join(HIDDEN_DIRS + tuple(hidden))}; do",
        '  if [ -d "$d" ]; then mount -t tmpfs tmpfs "$d"; fi; done',
        f"for f in {' '.join(HIDDEN_FILES)}; do",
        '  if [ -e "$f" ]; then mount --bind /dev/null "$f"; fi; done',
        f"if PATH=/usr/bin:/bin python3 -c 1 2>/dev/null || [ -x {sys.executable} ]; then",
        "  echo 'a Python is still reachable'; exit 97; fi",
        f"exec env -i {env} {host} {binary} {md.guid} {(unzipped / 'resources').as_uri()} "
        f"{STEPS} {TS!r}",
    ])
    done = subprocess.run([*unshare, "sh", "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    lines = done.stdout.split()
    assert lines[-1] == "freed"
    y_c = np.array([float(x) for x in lines[:-1]])
    np.testing.assert_allclose(y_c, fmpy_state(standalone_plant), rtol=0, atol=1e-15)
    assert y_c[9] > 0.01


def test_a_standalone_fmu_says_so_in_its_documentation(standalone_plant):
    import zipfile

    with zipfile.ZipFile(standalone_plant) as zf:
        page = zf.read("documentation/index.html").decode()
        names = set(zf.namelist())
    assert "This FMU carries its own Python runtime" in page
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    assert f"resources/python/lib/{version}/os.py" in names
    assert any(n.startswith(f"resources/python/lib/{version}/site-packages/numpy/") for n in names)


# -- documentation/index.html ------------------------------------------------------

def test_each_fmu_documents_its_host_needs_ports_and_parameters(fmu_dir):
    """The page is made from the FMU itself: every variable of its model
    description, the C library versions measured on its linux64 binaries,
    the interpreter variable; and fmpy still finds the FMU valid."""
    import html
    import zipfile

    from fmpy.validation import validate_fmu

    from fmus import build
    from fmus.documentation import library_needs

    for name in build.FMUS:
        fmu = fmu_dir / f"{name}.fmu"
        with zipfile.ZipFile(fmu) as zf:
            page = html.unescape(zf.read("documentation/index.html").decode())
            needs = library_needs(zf.read(f"binaries/linux64/{name}.so"))
            inner = library_needs(zf.read(f"binaries/linux64/{name}.pythonfmu.so"))
        md = read_model_description(str(fmu))
        assert all(f"<td>{v.name}</td>" in page for v in md.modelVariables), name
        assert {v.causality for v in md.modelVariables} >= {"parameter", "output"}
        assert ENV_VAR in page and PYTHON_RECORD in page and "CPython 3.9 or newer" in page
        newest = max(needs["GLIBC"], inner["GLIBC"], key=lambda v: tuple(map(int, v.split("."))))
        assert f"glibc {newest} or newer" in page
        assert f"GLIBCXX {inner['GLIBCXX']} or newer" in page
        assert validate_fmu(str(fmu)) == []


def test_each_fmi3_fmu_documents_itself_as_fmi3(fmu_dir):
    """The FMI 3.0 version's page is made from its own model description and
    binaries: its arrays with their sizes, its instantiation token, the FMI
    3.0 folders and calls, and no FMI 2.0 call or folder."""
    import html
    import zipfile
    from xml.etree import ElementTree as ET

    from fmus import build
    from fmus.documentation import library_needs
    from fmus.fmi3 import fmi3_name

    for name in build.FMUS:
        fmu = fmu_dir / f"{fmi3_name(name)}.fmu"
        with zipfile.ZipFile(fmu) as zf:
            page = html.unescape(zf.read("documentation/index.html").decode())
            root = ET.fromstring(zf.read("modelDescription.xml"))
            needs = library_needs(zf.read(f"binaries/x86_64-linux/{name}.so"))
        for var in root.find("ModelVariables"):
            dims = [d.get("start") for d in var.findall("Dimension")]
            sizes = f"[{','.join(dims)}]" if dims else ""
            assert f"<td>{var.get('name')}</td>" in page, (name, var.get("name"))
            assert f"<td>{var.tag}{sizes}</td>" in page, (name, var.get("name"), sizes)
        assert "FMI 3.0" in page and root.get("instantiationToken") in page
        assert "fmi3InstantiateCoSimulation" in page
        assert ("fmi3InstantiateModelExchange" in page) == (root.find("ModelExchange")
                                                            is not None)
        assert f"glibc {needs['GLIBC']}" in page or "GLIBC" not in needs
        assert "fmi2" not in page and "linux64" not in page, name
        assert "x86_64-linux" in page
    plant = html.unescape(zipfile.ZipFile(fmu_dir / "AUVPlant-fmi3.fmu")
                          .read("documentation/index.html").decode())
    assert "<td>Float64[6,6]</td>" in plant and "<td>Float64[6]</td>" in plant
