"""The master's compiled loop (cosim/master/native): the same FMI calls in
the same order with the same values as the Python loop, so the same numbers
bit for bit; the same messages on a fault; the Python loop where it cannot
run; compiled once per source and shared between processes."""
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from cosim.master import CallCounter, CallTimer, Execution, Observer, SimulationError
from cosim.master.native import ENV, NativeLoop, build
from cosim.master.result import Interrupted

from conftest import scenario

MULTI_RATE = "[components.trajectory]\nrate = 5\n[components.controller]\nrate = 2\n"
#: an input bias between two communication points, an input of the
#: feedthrough controller replaced (it is evaluated again at once), a bias
#: on the actuator's command
EVENTS = ('[[events]]\ntime = 0.0101\nadd = { "plant.tau[1]" = 30.0 }\n'
          '[[events]]\ntime = 0.02\nset = { "controller.r[2]" = 0.01 }\n'
          '[[events]]\ntime = 0.03\nadd = { "actuator.cmd[2]" = -80.0 }\n')


def execution(fmu_dir, extra="", native=True, **sets):
    sc = scenario(fmu_dir, extra, **sets)
    return Execution(sc.components, sc.connections, sc.settings, sc.events, native=native)


def both(fmu_dir, extra="", **sets):
    """The run in the compiled loop and in the Python loop."""
    fast = execution(fmu_dir, extra, True, **sets).run()
    slow = execution(fmu_dir, extra, False, **sets).run()
    assert (fast.stats["loop"], slow.stats["loop"]) == ("native", "python")
    assert slow.stats["python_loop_reason"] == "Execution(native=False)"
    return fast, slow


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("extra", ["", MULTI_RATE, EVENTS, MULTI_RATE + EVENTS],
                         ids=["single-rate", "rates-5-2", "events", "rates-5-2-events"])
def test_compiled_and_python_loops_give_the_same_numbers_bit_for_bit(fmu_dir, algorithm, extra):
    """TEST 3 for 0.05 s, every step recorded (42 signals: outputs and the
    plant's connected inputs).  A wrong order, a value of one step too late
    or early, or an event one step off changes some of the 251 rows (the
    event at 0.0101 s acts from the step that starts at 0.0102 s)."""
    extra += '[experiment]\nrecord = ["plant.r", "plant.nu", "plant.tau", "plant.delta", ' \
             '"actuator.tau", "controller.cmd", "controller.sigma", "trajectory.r_d"]\n'
    fast, slow = both(fmu_dir, extra, stop=0.05, output_interval=2e-4, algorithm=algorithm)
    assert fast.data.shape == slow.data.shape == (251, 1 + 3 + 6 + 6 + 6 + 6 + 6 + 6 + 3)
    assert np.array_equal(fast.data, slow.data)
    assert np.max(np.abs(np.diff(fast["controller.cmd"], axis=0))) > 0  # it moved


#: the actuator a step behind the plant: under Jacobi its outputs are of
#: ``t_k - h`` at every second step, re-centred on the plant's ``t_k``
SLOW_ACTUATOR = "[components.actuator]\nrate = 2\n"


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("extra", ["", SLOW_ACTUATOR], ids=["single-rate", "actuator-rate-2"])
def test_input_derivatives_run_in_the_compiled_loop_bit_for_bit(fmu_dir, algorithm, extra):
    """TEST 3 for 0.1 s with derivatives of order 2 into the plant from the
    actuator and the disturbance: read with fmi2GetRealOutputDerivatives,
    re-centred on the plant's step start where the source is of another
    time (Gauss-Seidel: ``t_k+1``; the slow actuator under Jacobi: ``t_k -
    h``) and set with fmi2SetRealInputDerivatives.  A derivative of the
    wrong time, a wrong sum or a call in the wrong place changes the rows;
    the derivatives change the run (against order 0)."""
    extra += '[experiment]\nrecord = ["plant.r", "plant.tau", "actuator.tau"]\n'
    fast, slow = both(fmu_dir, extra, stop=0.1, output_interval=2e-4, algorithm=algorithm,
                      derivative_order=2)
    assert fast.stats.get("python_loop_reason") is None
    assert fast.data.shape == (501, 1 + 3 + 6 + 6)
    assert np.array_equal(fast.data, slow.data)
    held = execution(fmu_dir, extra, stop=0.1, output_interval=2e-4, algorithm=algorithm).run()
    assert np.max(np.abs(fast["plant.r"] - held["plant.r"])) > 1e-9


def test_fmi3_output_derivatives_run_in_the_compiled_loop(fmu_dir):
    """The C actuator in FMI 3.0 serves its derivatives with
    fmi3GetOutputDerivatives (one more argument, nValues), in the compiled
    loop, and they reach the plant: its velocity moves by about 5e-4 m/s
    (of 0.1) in 0.05 s against the run without derivatives."""
    extra = f'[components.actuator]\nfmu = "{fmu_dir / "CActuator3.fmu"}"\n'
    fast, slow = both(fmu_dir, extra, stop=0.05, output_interval=2e-4,
                      algorithm="gauss-seidel", derivative_order=2)
    assert fast.stats["python_loop_reason"] is None
    assert np.array_equal(fast.data, slow.data)
    held = execution(fmu_dir, extra, stop=0.05, output_interval=2e-4,
                     algorithm="gauss-seidel").run()
    assert np.max(np.abs(fast["plant.nu"] - held["plant.nu"])) > 1e-4


def test_extrapolated_input_derivatives_run_in_the_python_loop(fmu_dir):
    me = (f'[components.actuator]\nfmu = "{fmu_dir / "CActuator.fmu"}"\n'
          'interface = "model-exchange"\n')
    res = execution(fmu_dir, me, stop=0.01, derivative_order=2, extrapolation=2).run()
    assert res.stats["loop"] == "python"
    assert res.stats["python_loop_reason"] == ("input derivatives are extrapolated from past "
                                               "samples (actuator -> plant)")


def test_rows_at_the_output_interval_and_the_last_step_are_those_of_the_python_loop(fmu_dir):
    """Every 7th step of 0.02 s (100 steps): rows at 0, 7h, ..., 98h and at
    the last step, as the Python loop records them."""
    fast, slow = both(fmu_dir, stop=0.02, output_interval=7 * 2e-4)
    assert len(fast.t) == 1 + 14 + 1 and fast.t[-1] == pytest.approx(0.02, abs=1e-15)
    assert np.array_equal(fast.data, slow.data)


def test_fmi3_cosimulation_components_run_in_the_compiled_loop(fmu_dir):
    """The C actuator in FMI 3.0 (fmi3SetFloat64 / GetFloat64 / DoStep)."""
    extra = f'[components.actuator]\nfmu = "{fmu_dir / "CActuator3.fmu"}"\n'
    fast, slow = both(fmu_dir, extra, stop=0.02, output_interval=2e-4)
    assert np.array_equal(fast.data, slow.data)
    assert np.max(np.abs(fast["actuator.tau"][-1])) > 1.0


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_an_fmu_error_names_component_call_and_time_in_either_loop(fmu_dir, tmp_path, native):
    """NaN into the actuator at 0.01 s: its fmi2DoStep returns error there;
    the rows up to 0.01 s are kept, in memory and in the files."""
    extra = '[[events]]\ntime = 0.01\nset = { "actuator.cmd[4]" = nan }\n'
    sc = scenario(fmu_dir, extra, stop=0.1, output_interval=2e-4)
    ex = Execution(sc.components, sc.connections, sc.settings, sc.events, out_dir=tmp_path,
                   native=native)
    with pytest.raises(SimulationError) as err:
        ex.run()
    assert str(err.value).startswith("component actuator: fmi2DoStep returned error at "
                                      "t = 0.01 s\n  FMU log:")
    res = err.value.result
    assert res.stats["loop"] == ("native" if native else "python")
    assert res.stats["steps"] == 50 and len(res.t) == 51
    assert np.load(tmp_path / "result.npz")["data"].shape == (51, res.data.shape[1])


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_a_non_finite_signal_is_named_with_its_time_in_either_loop(fmu_dir, native):
    extra = '[components.trajectory.parameters]\nprofile = "B"\nr = [1.79e308, 0.0, 0.0]\n'
    with pytest.raises(SimulationError,
                       match=r"^signal controller.sigma\[1\] is -inf at t = 0.0022 s") as err:
        execution(fmu_dir, extra, native, stop=0.1, output_interval=2e-4).run()
    assert err.value.result.stats["steps"] == 10 and len(err.value.result.t) == 11


def test_the_environment_variable_forces_the_python_loop(fmu_dir, monkeypatch):
    monkeypatch.setenv(ENV, "0")
    res = execution(fmu_dir, stop=0.01).run()
    assert res.stats["loop"] == "python"
    assert res.stats["python_loop_reason"] == f"${ENV} = 0"


class Logs(Observer):
    """Wraps every FMU call (a log of them, as FMPy's fmi_call_logger)."""

    def __init__(self):
        self.calls = []

    def wrap_call(self, component, function, call):
        def logged(*args):
            self.calls.append((component, function))
            return call(*args)
        return logged


def test_an_observer_that_wraps_the_calls_runs_in_the_python_loop(fmu_dir):
    """Its own code around every FMU call (a model-exchange component runs
    compiled: tests/test_native_me.py)."""
    logged = execution(fmu_dir, stop=0.01)
    log = logged.add_observer(Logs())
    res = logged.run()
    assert res.stats["python_loop_reason"] == "an observer wraps the FMU calls (Logs)"
    assert len(log.calls) > 13 * 50


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_the_compiled_loop_counts_and_times_the_calls_the_python_loop_makes(fmu_dir, algorithm):
    """CallCounter and CallTimer are served by the compiled loop: the same
    calls by FMI function as the Python loop makes (multi-rate, events).
    Single-rate TEST 3 makes 13 a step with Jacobi and 15 with Gauss-Seidel,
    which evaluates the controller once more after the plant is read."""
    counts = {}
    for native in (True, False):
        ex = execution(fmu_dir, MULTI_RATE + EVENTS, native, stop=0.05, algorithm=algorithm)
        counter, timer = ex.add_observer(CallCounter()), ex.add_observer(CallTimer())
        res = ex.run()
        assert res.stats["loop"] == ("native" if native else "python")
        assert timer.calls == counter.count
        assert 0 < timer.seconds < res.wall_time
        counts[native] = (counter.count, counter.by_function)
    assert counts[True] == counts[False]
    assert set(counts[True][1]) == {"fmi2SetReal", "fmi2GetReal", "fmi2DoStep"}
    per_step = []
    for stop in (0.01, 0.02):
        ex = execution(fmu_dir, stop=stop, algorithm=algorithm)
        counter = ex.add_observer(CallCounter())
        ex.run()
        per_step.append(counter.count)
    assert per_step[1] - per_step[0] == {"jacobi": 13, "gauss-seidel": 15}[algorithm] * 50


class EveryStep(Observer):
    def __init__(self):
        self.steps = []

    def step_complete(self, k, t):
        self.steps.append((k, t))


class Sparse(EveryStep):
    step_interval = 7


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_observers_are_called_at_their_step_interval_and_the_last_step(fmu_dir, native):
    """The same steps in either loop: the execution calls the observers
    between chunks of steps, whichever loop makes them."""
    ex = execution(fmu_dir, native=native, stop=0.01)  # 50 steps
    every, sparse = ex.add_observer(EveryStep()), ex.add_observer(Sparse())
    res = ex.run()
    assert res.stats["loop"] == ("native" if native else "python")
    assert [k for k, _ in every.steps] == list(range(1, 51))
    assert [k for k, _ in sparse.steps] == [7, 14, 21, 28, 35, 42, 49, 50]
    assert max(abs(t - k * 2e-4) for k, t in every.steps) < 1e-15


class SignalSoon(Observer):
    """SIGTERM to this process 0.05 s after the steps start."""

    def started(self, ex, t):
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM)).start()


def interrupted(ex):
    ex.add_observer(SignalSoon())
    with pytest.raises(Interrupted, match=r"^terminated by SIGTERM at t = ") as err:
        ex.run()
    res = err.value.result
    assert res.stats["loop"] == "native"
    assert len(res.t) == 1  # the row of the start; the stop came before the last step
    return res.stats["steps"]


def test_a_signal_handled_inside_a_python_fmu_ends_the_chunk_at_the_next_step(
        fmu_dir, monkeypatch):
    """With their compiled path off (``AUV_FMU_FAST=0``) the project's FMUs
    run their Python slaves, so the signal handler runs during the chunk and
    sets the flag the compiled loop reads before each step.  With no other
    end of the chunk before the last step (no budget, one row at the end, no
    observer) only that flag can stop it before the 100,000 steps."""
    monkeypatch.setattr(NativeLoop, "BUDGET_S", 1e9)
    monkeypatch.setenv("AUV_FMU_FAST", "0")
    ex = execution(fmu_dir, stop=20.0, output_interval=20.0)
    assert 0 < interrupted(ex) < 100_000


def test_a_signal_stops_a_run_of_compiled_fmus_at_the_end_of_the_chunk(fmu_dir):
    """With logging off the FMUs' calls run without Python: the handler runs
    when the chunk returns, at most ``BUDGET_S`` later, long before the
    1,000,000 steps."""
    assert 0 < interrupted(execution(fmu_dir, stop=200.0, output_interval=200.0)) < 1_000_000


def test_the_loop_is_compiled_once_per_source_into_a_shared_cache(tmp_path):
    """Three processes load it at once into an empty cache: one compiles
    (under the lock), all load the same file, and no partial file is left."""
    code = ("from cosim.master.native import build; lib = build.library(); "
            "assert lib is not None, build.unavailable(); print(lib._name)")
    env = dict(os.environ, **{build.CACHE_ENV: str(tmp_path)})
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(3)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], [e for _, e in outs]
    folder = tmp_path / build.digest()
    assert {o.strip() for o, _ in outs} == {str(folder / build.LIBRARY_NAME)}
    assert sorted(p.name for p in folder.iterdir()) == [".lock", build.LIBRARY_NAME,
                                                        build.LIBRARY_NAME + ".sha256"]


@pytest.mark.parametrize("damage", ["truncated", "garbage", "no checksum"])
def test_a_damaged_cached_loop_is_compiled_again_with_one_line(tmp_path, damage):
    """A truncated library used to kill the process (SIGBUS), an overwritten
    one to turn every later run to the slow loop; now the cache is checked
    against its checksum, the damaged file replaced, and the run is native."""
    code = ("from cosim.master.native import build; lib = build.library(); "
            "assert lib is not None, build.unavailable(); "
            "assert lib.format_csv_rows is not None; print(lib._name)")
    env = dict(os.environ, **{build.CACHE_ENV: str(tmp_path)})
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, timeout=120)
    assert first.returncode == 0 and first.stderr == "", first.stderr
    lib = Path(first.stdout.strip())
    good = lib.read_bytes()
    if damage == "truncated":
        lib.write_bytes(good[:len(good) // 3])
    elif damage == "garbage":
        lib.write_bytes(b"\x7fELF" + bytes(range(256)) * 40)
    else:
        lib.with_name(lib.name + ".sha256").unlink()
    again = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert again.stderr.count("\n") == 1 and "does not match its checksum" in again.stderr
    assert lib.read_bytes() == good  # the same compiler output, whole again
    quiet = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, timeout=120)
    assert quiet.returncode == 0 and quiet.stderr == ""


def test_without_a_compiler_the_run_takes_the_python_loop_with_the_reason(fmu_dir, tmp_path):
    """No gcc on the PATH and an empty cache: the library cannot be made,
    the run says why and gives the numbers of the compiled loop's run."""
    code = ("import sys; sys.path.insert(0, {tests!r}); import numpy as np; "
            "from conftest import run; from pathlib import Path; "
            "res = run(Path({fmus!r}), stop=0.01, output_interval=2e-4); "
            "np.save({out!r}, res.data); print(res.stats['python_loop_reason'])")
    out = tmp_path / "data.npy"
    env = dict(os.environ, PATH=str(tmp_path), **{build.CACHE_ENV: str(tmp_path / "cache")})
    proc = subprocess.run([sys.executable, "-c", code.format(
        tests=os.path.dirname(__file__), fmus=str(fmu_dir), out=str(out))], env=env,
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "no C compiler: gcc was not found"
    native = execution(fmu_dir, stop=0.01, output_interval=2e-4).run()
    assert native.stats["loop"] == "native"
    assert np.array_equal(np.load(out), native.data)
