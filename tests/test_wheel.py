"""The package as a user installs it: a wheel built from this tree,
installed into a fresh virtual environment, run from an empty folder
outside the checkout.  The shipped scenarios are found by name, a scenario
file given by path still works, and the FMUs are built into the user cache,
never into site-packages."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
STOP = 0.02


def test_the_listed_packages_are_the_trees():
    """``pyproject.toml`` lists the packages (so that it can map the
    scenarios): every folder of the tree with an ``__init__.py`` is listed,
    and every listed one exists."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    tree = {".".join(p.parent.relative_to(ROOT).parts)
            for top in ("numerics", "plant", "controller", "fmus", "cosim")
            for p in (ROOT / top).rglob("__init__.py")}
    mapped = conf["package-dir"]
    assert set(conf["packages"]) == tree | set(mapped)
    for package, folder in mapped.items():
        assert (ROOT / folder).is_dir() and not (ROOT / package.replace(".", "/")).exists()


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    """The wheel, a venv with it installed (the dependencies come from this
    interpreter's site-packages; the project itself only from the wheel),
    an empty folder, a fresh HOME and cache."""
    tmp = tmp_path_factory.mktemp("wheel")
    dist = tmp / "dist"
    # the tree as it is, without what builds leave in it (setuptools' build/lib
    # would bring files since removed from the tree into the wheel)
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", "build", "results", "__pycache__", "*.egg-info", ".pytest_cache"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(dist), str(src)], check=True, capture_output=True)
    (whl,) = dist.glob("*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)],
                   check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall",
                    str(whl)], check=True, capture_output=True)
    empty, home = tmp / "empty", tmp / "home"
    empty.mkdir()
    home.mkdir()
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "AUV_FMU_DIR", "XDG_CACHE_HOME")}
    # a fresh HOME and cache; the kernels' compiled code may stay where it is
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"),
               AUV_NUMBA_CACHE=os.environ.get("AUV_NUMBA_CACHE") or
               str(Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
                   / "auv2sm-numba"))
    return {"whl": whl, "venv": venv, "py": py, "empty": empty, "home": home, "env": env}


def _run(w, *args, cwd=None):
    proc = subprocess.run([*args], cwd=cwd or w["empty"], env=w["env"], capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, (args, proc.stdout, proc.stderr)
    return proc


def test_the_wheel_ships_the_scenarios_and_no_build_outputs(wheel_env):
    names = zipfile.ZipFile(wheel_env["whl"]).namelist()
    for test in ("TEST1", "TEST2", "TEST3", "TEST4"):
        assert f"cosim/scenarios/{test}.toml" in names
    assert "fmus/shim/status_shim.c" in names or any(n.startswith("fmus/shim/") for n in names)
    assert "fmus/kernel_runtime.c" in names  # the runtime of the FMUs' native kernel library
    assert not [n for n in names if n.endswith(".fmu") or n.startswith("build/")]


def test_the_installed_command_runs_a_shipped_scenario_by_name_from_an_empty_folder(wheel_env):
    w = wheel_env
    site = _run(w, str(w["py"]), "-c", "import cosim, plant; print(cosim.__file__); "
                "print(plant.__file__)").stdout.split()
    assert all(Path(f).is_relative_to(w["venv"]) for f in site), site  # the wheel's, not ROOT's
    proc = _run(w, str(w["venv"] / "bin" / "auv-cosim"), "run", "TEST3", "--set",
                f"experiment.stop={STOP}", "--no-plots")
    assert "TEST3: 5 components" in proc.stdout
    with np.load(w["empty"] / "results" / "TEST3" / "result.npz") as z:
        t = z["data"][:, 0]
    assert t[-1] == pytest.approx(STOP)
    built = w["home"] / ".cache" / "auv2sm" / "fmus"
    names = ("AUVPlant", "Actuator", "SMController", "Trajectory", "Disturbance")
    assert sorted(p.name for p in built.glob("*.fmu")) == sorted(
        [f"{n}.fmu" for n in names] + [f"{n}-fmi3.fmu" for n in names])  # one build, both FMIs
    assert not list(w["venv"].rglob("*.fmu"))  # nothing built into site-packages


def test_the_installed_api_and_a_scenario_file_by_path(wheel_env):
    """``cosim.simulate("TEST3")`` in the installed package equals the run of
    a user's file that extends the shipped scenario by name."""
    w = wheel_env
    (w["empty"] / "mine.toml").write_text(f'extends = "TEST3"\n[experiment]\nstop = {STOP}\n')
    code = ("import cosim, numpy as np\n"
            f"a = cosim.simulate('TEST3', stop={STOP})\n"
            "b = cosim.simulate('mine.toml')\n"
            "assert np.array_equal(a.data, b.data), 'different runs'\n"
            "print(len(a.t), a['plant.r'][-1][0])\n")
    rows, x = _run(w, str(w["py"]), "-c", code).stdout.split()
    assert int(rows) == round(STOP / 1e-3) + 1 and float(x) != 0.0
    _run(w, str(w["venv"] / "bin" / "auv-cosim"), "run", "mine.toml", "--no-plots")
    assert (w["empty"] / "results" / "mine" / "result.csv").is_file()


def test_the_installed_benchmarks_and_ssp_export_find_their_scenario(wheel_env):
    w = wheel_env
    exe = str(w["venv"] / "bin" / "auv-cosim")
    proc = _run(w, exe, "benchmark", "--t-end", "0.01", "--repeat", "1", "--json", "b.json")
    assert (w["empty"] / "b.json").is_file(), proc.stdout
    _run(w, exe, "ssp", "export", "TEST3", "t.ssp")
    assert zipfile.ZipFile(w["empty"] / "t.ssp").testzip() is None
