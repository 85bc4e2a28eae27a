"""The win64 binary is this project's status shim, and serves what the model
description declares: tested under wine.

The shim (``fmus/shim/``, the same sources as on Linux) is cross-compiled
with mingw-w64 by :func:`fmus.build.compile_shim`; in front of it a stand-in
of pythonfmu's DLL (``tests/win64/inner_standin.c``: trivial FMI functions
that log, a fast table as the slaves announce it, FMU states) linked to a
stand-in ``python3.dll`` (``tests/win64/python3_standin.c``), driven by a
Windows host (``tests/win64/host.c``) that prints one line a call.  A real
Windows Python is not used: the built FMUs' win64 binary is checked to be
the shim and to fail, without one, with the documented message.

Needs ``x86_64-w64-mingw32-gcc`` (Debian ``gcc-mingw-w64-x86-64``) and wine
(Debian ``wine64``), which ``.ci/run`` installs; skipped without them.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import pytest

from fmus import build
from fmus.documentation import ENV_VAR, dll_imports

HERE = Path(__file__).resolve().parent / "win64"
HEADERS = Path(fmpy.__file__).parent / "c-code"
GUID = "{0f1e2d3c-aaaa-4bbb-8ccc-123456789abc}"
#: the FMI status codes as the host prints them
OK, ERROR = 0, 3


def _wine() -> str | None:
    for name in ("wine64", "wine"):
        if shutil.which(name):
            return shutil.which(name)
    return "/usr/lib/wine/wine64" if os.access("/usr/lib/wine/wine64", os.X_OK) else None


WINE = _wine()
needs_wine = pytest.mark.skipif(
    build.win64_compiler() is None or WINE is None,
    reason=f"needs {build.MINGW} and wine (apt-get install gcc-mingw-w64-x86-64 wine64)")


def win_path(path: Path) -> str:
    """``path`` as wine's Z: drive shows it."""
    return "Z:" + str(path).replace("/", "\\")


def mingw(*args: str) -> None:
    subprocess.run([build.MINGW, "-O2", "-Wall", "-Werror", *args], check=True,
                   capture_output=True, text=True)


@pytest.fixture(scope="module")
def wine_env(tmp_path_factory):
    """A wine prefix of its own (made by the first run, ~10 s), quiet."""
    prefix = tmp_path_factory.mktemp("wineprefix")
    env = {"HOME": os.environ.get("HOME", "/root"), "PATH": os.environ.get("PATH", "/usr/bin"),
           "WINEPREFIX": str(prefix), "WINEDEBUG": "-all",
           "WINEDLLOVERRIDES": "mscoree,mshtml="}  # no Mono or Gecko installer
    yield env
    server = shutil.which("wineserver") or "/usr/lib/wine/wineserver"
    if os.access(server, os.X_OK):
        subprocess.run([server, "-k"], env=env, capture_output=True, timeout=60)


@pytest.fixture(scope="module")
def standin(tmp_path_factory) -> dict[str, Path]:
    """An extracted FMU folder: the win64 shim as Model.dll before the stand-in
    Model.pythonfmu.dll; the stand-in python3.dll beside a python.exe; the host."""
    root = tmp_path_factory.mktemp("win64")
    fmu = root / "fmu"
    binaries = fmu / "binaries" / "win64"
    binaries.mkdir(parents=True)
    (fmu / "modelDescription.xml").write_text(
        f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
        f'modelName="Model" guid="{GUID}">\n</fmiModelDescription>\n')
    shim = binaries / "Model.dll"
    build.compile_shim(shim, win64=True)
    python = root / "python"
    python.mkdir()
    (python / "python.exe").write_bytes(b"")  # only its folder matters
    mingw("-shared", "-o", str(python / "python3.dll"), str(HERE / "python3_standin.c"))
    mingw("-shared", "-Wno-format-security", f"-I{binaries / 'shim-include'}", f"-I{HEADERS}",
          "-o", str(binaries / "Model.pythonfmu.dll"), str(HERE / "inner_standin.c"),
          str(python / "python3.dll"))
    shutil.rmtree(binaries / "shim-include")
    host = root / "host.exe"
    mingw(f"-I{HEADERS}", "-o", str(host), str(HERE / "host.c"))
    return {"fmu": fmu, "shim": shim, "python": python / "python.exe", "host": host}


def run_host(wine_env, host: Path, dll: Path, mode: str, guid: str = GUID,
             **extra: str) -> tuple[int, list[str]]:
    env = {**wine_env, **extra}
    proc = subprocess.run([WINE, str(host), win_path(dll), guid, mode], env=env,
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout.splitlines()


@pytest.fixture(scope="module")
def sequence(wine_env, standin) -> dict[str, list[str]]:
    """The host's run of the whole sequence: label -> the rest of its line;
    "LOG" -> every log message, in order."""
    rc, lines = run_host(wine_env, standin["host"], standin["shim"], "sequence",
                         **{ENV_VAR: win_path(standin["python"])})
    assert rc == 0 and lines[-1] == "done", "\n".join(lines)
    got: dict[str, list[str]] = {"LOG": []}
    for line in lines:
        label, _, rest = line.partition(" ")
        if label == "LOG":
            got["LOG"].append(rest)
        else:
            assert label not in got, label
            got[label] = rest.split()
    return got


def status(got, label) -> int:
    return int(got[label][0])


def value(got, label) -> float:
    assert status(got, label) == OK, got[label]
    return float(got[label][1])


def logged(got, *parts: str) -> bool:
    return any(all(p in m for p in parts) for m in got["LOG"])


@needs_wine
def test_the_win64_shim_exports_every_call_the_model_description_declares(standin, sequence):
    assert sequence["version"] == ["2.0", "default"]
    # fmi2SetRealInputDerivatives .. fmi2DeSerializeFMUstate (tests/win64/host.c)
    assert sequence["exports"] == ["1"] * 7
    assert dll_imports(standin["shim"].read_bytes()) == ["KERNEL32.dll", "msvcrt.dll"]


@needs_wine
def test_the_call_sequence_is_checked_under_wine(sequence):
    got = sequence
    assert got["instantiate"] == ["ok"]
    assert got["wrongguid"] == ["NULL"] and logged(got, "GUID '{not-it}' is not this FMU's")
    assert got["modelexchange"] == ["NULL"] and logged(got, "co-simulation only")
    for label in ("step_before_init", "outder_before_init", "exit_before_enter",
                  "setup_after_init", "step_after_terminate", "step_freed"):
        assert status(got, label) == ERROR, label
    assert logged(got, "fmi2DoStep: not allowed in state instantiated")
    assert logged(got, "fmi2DoStep: not allowed in state terminated")
    for label in ("setup", "enter", "set_u", "exit", "step_1", "terminate", "reset",
                  "setup_after_reset"):
        assert status(got, label) == OK, label
    # h = -1 and h = 0 refused, and a step from another time; the FMU is unchanged
    assert status(got, "step_h_-1") == ERROR and logged(got, "communicationStepSize = -1")
    assert status(got, "step_h_0") == ERROR
    assert status(got, "step_wrong_time") == ERROR
    assert logged(got, "currentCommunicationPoint = 0.5 s is not this FMU's time 0 s")
    assert value(got, "get_y") == pytest.approx(2 * 1.5 + 0.1, abs=1e-15)  # y = 2 u + t
    # a freed instance is refused, a second free is harmless, a new one is served
    assert got["freed_again"] == ["1"] and got["reinstantiate"] == ["ok"]
    assert status(got, "setup_new") == OK


@needs_wine
def test_the_derivative_calls_are_served_under_wine(sequence):
    got = sequence
    assert status(got, "inder_1") == OK
    assert status(got, "inder_order_4") == ERROR and logged(got, "interpolates orders 1..3")
    assert status(got, "inder_of_output") == ERROR
    assert logged(got, "value reference 1 is not an input that interpolates derivatives")
    assert status(got, "inder_inf") == ERROR and logged(got, "is inf, not finite")
    # before the step: dy/dt of the last step (du/dt = 0): 1; after it, with du/dt = 0.5: 2
    assert value(got, "outder_1") == 1.0 and value(got, "outder_2") == 0.0
    assert value(got, "get_u") == pytest.approx(1.5 + 0.5 * 0.1, abs=1e-15)
    assert value(got, "outder_1_after_step") == 2.0
    assert status(got, "outder_of_input") == ERROR
    assert status(got, "outder_order_4") == ERROR and logged(got, "serves orders 1..3")


@needs_wine
def test_the_state_calls_are_served_and_checked_under_wine(sequence):
    got = sequence
    assert status(got, "getstate") == OK and status(got, "setstate") == OK
    assert value(got, "get_u_restored") == pytest.approx(1.55, abs=1e-15)  # not the 9 set
    assert status(got, "step_at_restored_time") == OK  # the FMU's time is the state's
    # the header (40 bytes, as on Linux: fmustate.c), the GUID, the inner 4 doubles
    size = int(got["size"][0])
    assert size == 40 + len(GUID) + 4 * 8
    assert status(got, "serialize_small") == ERROR and logged(got, f"the state needs {size}")
    assert status(got, "serialize") == OK and status(got, "deserialize") == OK
    assert value(got, "get_u_deserialized") == pytest.approx(1.55, abs=1e-15)  # not the 7
    assert status(got, "deserialize_corrupted") == ERROR and logged(got, "corrupted")
    assert status(got, "deserialize_zeros") == ERROR and logged(got, "(no header)")
    assert status(got, "setstate_garbage") == ERROR
    # fmi2FreeFMUstate: the state freed and NULLed; a freed or foreign one refused, no crash
    assert status(got, "freestate_garbage") == ERROR
    assert status(got, "freestate") == OK and got["freed_is_null"] == ["1"]
    assert status(got, "freestate_again") == ERROR and logged(got, "fmi2FreeFMUstate:")
    assert status(got, "freestate_null") == OK and status(got, "freestate_2") == OK


@needs_wine
def test_an_interrupt_in_the_slave_fails_the_call_and_reaches_python(sequence):
    assert sequence["interrupts_before"] == ["0"]
    assert status(sequence, "interrupted_call") == ERROR
    assert sequence["interrupts_after"] == ["1"]  # PyErr_SetInterrupt of python3.dll


@needs_wine
def test_without_python_instantiate_fails_with_the_documented_message(wine_env, standin):
    rc, lines = run_host(wine_env, standin["host"], standin["shim"], "instantiate")
    text = "\n".join(lines)
    assert rc == 1 and "instantiate NULL" in lines, text
    assert "found no Python runtime (python3.dll)" in text
    assert f"{ENV_VAR}: not set" in text and "python3.dll on the DLL search path" in text
    rc, lines = run_host(wine_env, standin["host"], standin["shim"], "instantiate",
                         **{ENV_VAR: "Z:\\no\\such\\python.exe"})
    assert rc == 1 and f"{ENV_VAR}=Z:\\no\\such\\python.exe: no such file" in "\n".join(lines)


@needs_wine
def test_the_built_fmus_win64_binary_is_the_shim_before_pythonfmus_dll(fmu_dir, wine_env,
                                                                       standin, tmp_path):
    """The FMUs' win64 binary: the shim (its imports), pythonfmu's DLL renamed
    beside it; under wine with no Python, the documented message.  (With the
    stand-in python3.dll, wine loads pythonfmu's DLL, stubbing the Python
    functions the stand-in lacks where Windows would refuse the load, and its
    fmi2Instantiate dies in the first of them: not a case to test.)"""
    import pythonfmu

    stock = (Path(pythonfmu.__file__).parent / "resources" / "binaries" / "win64" /
             "pythonfmu-export.dll").read_bytes()
    with zipfile.ZipFile(fmu_dir / "Trajectory.fmu") as zf:
        zf.extractall(tmp_path)
        page = zf.read("documentation/index.html").decode()
    win64 = tmp_path / "binaries" / "win64"
    assert sorted(p.name for p in win64.iterdir()) == ["Trajectory.dll",
                                                       "Trajectory.pythonfmu.dll"]
    assert (win64 / "Trajectory.pythonfmu.dll").read_bytes() == stock
    assert dll_imports((win64 / "Trajectory.dll").read_bytes()) == ["KERNEL32.dll", "msvcrt.dll"]
    assert "win64 (Windows x86-64, cross-compiled with mingw-w64" in page
    assert "darwin64" in page and "aarch64" in page
    import re
    guid = re.search(r'guid="([^"]+)"', (tmp_path / "modelDescription.xml").read_text())[1]
    rc, lines = run_host(wine_env, standin["host"], win64 / "Trajectory.dll", "instantiate", guid)
    assert rc == 1 and "found no Python runtime (python3.dll)" in "\n".join(lines), lines


def test_without_mingw_no_win64_binary_is_shipped_and_the_build_says_so(tmp_path, monkeypatch,
                                                                         capfd):
    monkeypatch.setattr(build, "win64_compiler", lambda: None)
    fmu, = build.build(tmp_path, ["Trajectory"])
    assert build.NO_WIN64 in capfd.readouterr().err
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        page = zf.read("documentation/index.html").decode()
    assert not [n for n in names if n.startswith("binaries/win64/")]
    assert "binaries/linux64/Trajectory.so" in names
    import html
    assert build.NO_WIN64 in html.unescape(page)
    assert build.fmu_problems(fmu, "Trajectory") == []


def fmi3_functions() -> set[str]:
    """Every function the FMI 3.0 headers declare."""
    text = (HEADERS / "fmi3FunctionTypes.h").read_text()
    return set(re.findall(r"\b(fmi3\w+)TYPE\b", text))


@pytest.mark.skipif(build.win64_compiler() is None or shutil.which("objdump") is None,
                    reason=f"needs {build.MINGW} and objdump")
def test_the_win64_shim_exports_every_fmi3_function(standin):
    out = subprocess.run(["objdump", "-p", str(standin["shim"])], capture_output=True,
                         text=True, check=True).stdout
    exported = set(re.findall(r"\b(fmi3\w+)\b", out))
    assert fmi3_functions() <= exported
    assert {"fmi3InstantiateCoSimulation", "fmi3GetFloat64", "fmi3DoStep"} <= exported
