"""Each integrator shows its order; the adaptive pair meets its tolerance."""
import numpy as np
import pytest

from numerics.compiled import py_func
from numerics.integrators import TABLEAUS, rk_step, tableau
from plant.parameters import VehicleParameters
from plant.sources import PACKAGES
from plant.stepping import PLANT, Stepper

# Smooth problem: the vehicle with its quadratic damping removed (|nu| is not
# smooth at 0), constant thrust, moving initially, over 2 s.
_P = VehicleParameters(DQ=np.zeros(6)).packed()
_U = np.array([50.0, -30, 20, 10, -5, 8, 0, 0, 0, 0, 0, 0])
_T = 2.0


def _solve(name: str, n: int) -> np.ndarray:
    y = np.zeros(13)
    y[3] = 1.0
    y[7:13] = [0.5, 0.2, -0.3, 0.3, -0.2, 0.4]
    assert Stepper(PLANT, 13, name, substeps=n).advance(y, 0.0, _T, _U, _P)
    return y


@pytest.fixture(scope="module")
def reference() -> np.ndarray:
    return _solve("dopri5", 8192)


@pytest.mark.parametrize(
    "name, steps",
    [
        ("euler", [256, 512, 1024, 2048]),
        ("heun", [64, 128, 256, 512]),
        ("rk4", [32, 64, 128, 256]),
        ("dopri5", [64, 96, 128, 192, 256]),
    ],
)
def test_fixed_step_integrator_converges_at_its_order(name, steps, reference):
    h = _T / np.array(steps)
    err = np.array([np.max(np.abs(_solve(name, n) - reference)) for n in steps])
    observed = np.polyfit(np.log(h), np.log(err), 1)[0]
    assert abs(observed - tableau(name).order) < 0.3, (name, err, observed)


def test_tableaus_are_consistent():
    for tab in TABLEAUS.values():
        assert abs(tab.B.sum() - 1.0) < 1e-14
        assert np.allclose(tab.A.sum(axis=1), tab.C, atol=1e-14)
        assert np.allclose(np.tril(tab.A, -1), tab.A)


def test_adaptive_pair_meets_its_tolerance_with_few_steps(reference):
    y = np.zeros(13)
    y[3] = 1.0
    y[7:13] = [0.5, 0.2, -0.3, 0.3, -0.2, 0.4]
    s = Stepper(PLANT, 13, "adaptive", rtol=1e-10, atol=1e-12)
    assert s.advance(y, 0.0, _T, _U, _P)
    assert np.max(np.abs(y - reference)) < 1e-8
    assert 0 < s.h_adaptive[0] < _T


def test_the_stepper_runs_uncompiled_on_a_python_right_hand_side():
    """``py_func(rk_step)`` steps any Python callable: y' = -y over 1 s."""
    step = py_func(rk_step)
    tab = tableau("rk4")
    y, y_new = np.array([1.0]), np.empty(1)
    K = np.zeros((tab.n_stages, 1))

    def fun(t, y, u, p, out):
        out[0] = -y[0]

    for k in range(100):
        step(fun, 0.01 * k, y, 0.01, None, None, tab.A, tab.B, tab.C, K, y_new)
        y[:] = y_new
    assert abs(y[0] - np.exp(-1.0)) < 1e-9


def test_kernel_cache_is_keyed_on_the_sources(tmp_path):
    """numba re-validates only the file of the function it loads; the cache
    folder must change when any kernel source changes, so that a kernel that
    inlined an edited function is recompiled, not served stale."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for pkg in PACKAGES:
        shutil.copytree(root / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    code = "import plant.jit as j; print(j.kernel_cache_dir())"
    env = {"AUV_NUMBA_CACHE": str(tmp_path / "cache"), "PATH": "/usr/bin:/bin"}

    def cache_dir() -> str:
        return subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, check=True,
                              capture_output=True, text=True).stdout.strip()

    first = cache_dir()
    for edited_file in ("plant/dynamics.py", "numerics/integrators.py"):  # both are inlined
        source = tmp_path / edited_file
        original = source.read_text()
        source.write_text(original + "\n# edited\n")
        edited = cache_dir()
        source.write_text(original)
        assert first != edited and cache_dir() == first, edited_file
    assert first.startswith(str(tmp_path / "cache"))
