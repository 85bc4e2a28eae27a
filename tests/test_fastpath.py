"""The FMUs' compiled path (``fmus/fastpath.py``, served by the status shim)
against the Python slaves it stands in for, and the derivative calls of FMI
2.0 co-simulation (input and output derivatives) that the shim serves."""
from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from conftest import run
from fmus import build
from fmus.slave import PortSlave
from plant.dynamics import disturbance
from plant.parameters import ActuatorParameters, DisturbanceParameters

ROOT = Path(__file__).resolve().parents[1]
TS = 2e-4
FMI_ERROR = 3


class Counted:
    """Counts the Python slave's ``do_step`` calls (every FMU of the process
    shares the project's ``fmus.slave`` module)."""

    def __init__(self, monkeypatch) -> None:
        self.calls = 0
        original = PortSlave.do_step

        def do_step(slave, t, h):
            self.calls += 1
            return original(slave, t, h)

        monkeypatch.setattr(PortSlave, "do_step", do_step)


def _run_both(fmu_dir, monkeypatch, base: str, stop: float):
    counted = Counted(monkeypatch)
    monkeypatch.setenv("AUV_FMU_FAST", "1")
    fast = run(fmu_dir, base=base, stop=stop)
    fast_calls = counted.calls
    monkeypatch.setenv("AUV_FMU_FAST", "0")
    slow = run(fmu_dir, base=base, stop=stop)
    return fast, slow, fast_calls, counted.calls - fast_calls


def test_the_compiled_path_serves_hosts_that_turn_logging_on(fmu_dir, monkeypatch):
    """libcosim instantiates with logging on: the calls are compiled all the same."""
    counted = Counted(monkeypatch)
    monkeypatch.setenv("AUV_FMU_FAST", "1")
    on = run(fmu_dir, stop=0.02, fmu_logging=True)
    assert counted.calls == 0
    assert np.array_equal(on.data, run(fmu_dir, stop=0.02).data)


@pytest.mark.parametrize("base", ["TEST1.toml", "TEST2.toml", "TEST3.toml"])
def test_compiled_and_python_paths_give_bit_identical_trajectories(fmu_dir, monkeypatch, base):
    fast, slow, fast_calls, slow_calls = _run_both(fmu_dir, monkeypatch, base, 0.1)
    steps = fast.stats["steps"]
    assert slow_calls >= 5 * steps  # the Python path steps all five FMUs in Python
    assert fast_calls == 0  # the compiled path never enters the Python slaves' step
    assert fast.names == slow.names
    assert np.array_equal(fast.data, slow.data)
    assert not np.array_equal(fast.data[0], fast.data[-1])


def _instance(fmu: Path, name: str = "i", messages: list | None = None
              ) -> tuple[FMU2Slave, dict[str, int]]:
    """An initialized instance, logging off; errors are still logged, into
    ``messages`` if given."""
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    callbacks = fmi2CallbackFunctions()
    sink = messages if messages is not None else []
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, inst, status, cat, msg: sink.append(msg.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
    slave._test_callbacks = callbacks  # alive as long as the instance
    slave.instantiate(callbacks=callbacks, loggingOn=False)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    return slave, {v.name: v.valueReference for v in md.modelVariables}


def _ports(fmu: Path) -> tuple[list[int], list[int]]:
    md = read_model_description(str(fmu))
    return ([v.valueReference for v in md.modelVariables if v.causality == "input"],
            [v.valueReference for v in md.modelVariables if v.causality == "output"])


def _drive(fmu: Path, fast: bool, monkeypatch) -> np.ndarray:
    """Random inputs for 20 steps, a state saved before step 10 and restored
    before step 20, then steps 10-19 again with their inputs: the outputs
    before every step and after the last."""
    monkeypatch.setenv("AUV_FMU_FAST", "1" if fast else "0")
    slave, _ = _instance(fmu)
    ins, outs = _ports(fmu)
    rng = np.random.default_rng(7)
    drive = rng.normal(size=(30, len(ins)))
    if "SMController" in fmu.name:
        drive[:, 3] += 1.0  # a unit-ish quaternion keeps the controller in its domain
    drive[20:] = drive[10:20]
    rows, t = [], 0.0
    state = None
    for k in range(30):
        if k == 10:
            state, t_saved = slave.getFMUstate(), t
        if k == 20:
            slave.setFMUstate(state)
            t = t_saved
        if ins:
            slave.setReal(ins, list(drive[k]))
        rows.append(slave.getReal(outs))
        slave.doStep(t, TS)
        t += TS
    rows.append(slave.getReal(outs))
    slave.freeFMUstate(state)
    slave.terminate()
    slave.freeInstance()
    return np.array(rows)


@pytest.mark.parametrize("name", list(build.FMUS))
def test_state_saved_and_restored_on_the_compiled_path_is_bit_identical(fmu_dir, monkeypatch,
                                                                        name):
    fmu = fmu_dir / f"{name}.fmu"
    counted = Counted(monkeypatch)
    fast = _drive(fmu, True, monkeypatch)
    assert counted.calls == 0  # the compiled path made every step
    slow = _drive(fmu, False, monkeypatch)
    assert counted.calls == 30  # the Python slave made them
    assert np.array_equal(fast, slow)
    assert np.array_equal(fast[20:30], fast[10:20])  # the restore went back to step 10
    assert not np.array_equal(fast[10], fast[19])  # and those steps moved the outputs


def test_non_finite_input_on_the_compiled_path_is_refused_by_the_python_slave(fmu_dir):
    slave, vr = _instance(fmu_dir / "AUVPlant.fmu")
    r0 = slave.getReal([vr["r[1]"]])
    slave.setReal([vr["tau[2]"]], [float("nan")])
    with pytest.raises(FMICallException) as err:
        slave.doStep(0.0, TS)
    assert err.value.status == FMI_ERROR
    assert slave.getReal([vr["r[1]"]]) == r0  # the state is as before the step
    slave.setReal([vr["tau[2]"]], [0.0])
    slave.doStep(0.0, TS)  # a corrected input steps again
    slave.terminate()
    slave.freeInstance()


NO_NUMBA = """
import json, sys
import numpy as np
sys.path.insert(0, {tests!r})
from plant import ckernels
assert ckernels.stepper_step is None, "numba is in use"
from conftest import run
from pathlib import Path
res = run(Path({fmus!r}), stop=0.02)
from fmus import fastpath
from plant import native
assert not fastpath.enabled() and native.native_library() is None, "a compiled path ran"
np.save({out!r}, res.data)
print(json.dumps(res.names))
"""


def test_python_path_runs_where_numba_is_absent(fmu_dir, tmp_path, monkeypatch):
    out = tmp_path / "plain.npy"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=os.pathsep.join(
        [str(ROOT), str(ROOT / "tests")]))
    proc = subprocess.run([sys.executable, "-c", NO_NUMBA.format(
        tests=str(ROOT / "tests"), fmus=str(fmu_dir), out=str(out))], env=env,
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    monkeypatch.setenv("AUV_FMU_FAST", "1")
    compiled = run(fmu_dir, stop=0.02)
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == compiled.names
    plain = np.load(out)
    assert plain.shape == compiled.data.shape
    # plain Python and numba may round differently in the last bits, no more
    assert np.allclose(plain, compiled.data, rtol=1e-9, atol=1e-9)


# -- derivatives ------------------------------------------------------------------


def _actuator_derivatives(tau: np.ndarray, cmd: np.ndarray, H: np.ndarray, k: int):
    x = H * tau + cmd
    return x * H ** (k - 1)


@pytest.mark.parametrize("fmu", ["Actuator", "CActuator", "CActuator3"])
@pytest.mark.parametrize("fast", ["1", "0"])
def test_actuator_serves_exact_output_derivatives_once_cmd_is_set(fmu_dir, monkeypatch, fmu,
                                                                 fast):
    monkeypatch.setenv("AUV_FMU_FAST", fast)
    path = fmu_dir / f"{fmu}.fmu"
    md = read_model_description(str(path))
    assert int(md.coSimulation.maxOutputDerivativeOrder) == 3
    if fmu == "CActuator3":
        return _check_fmi3_actuator(path)
    slave, vr = _instance(path)
    tau_vr = [vr[f"tau[{i}]"] for i in range(1, 7)]
    cmd = np.array([1.0, -2.0, 3.0, 0.5, 4.0, -1.0])
    slave.setReal([vr[f"cmd[{i}]"] for i in range(1, 7)], list(cmd))
    for k in range(3):
        slave.doStep(k * TS, TS)
    tau = np.array(slave.getReal(tau_vr))
    cmd2 = cmd * 3.0  # derivatives follow the command just set
    slave.setReal([vr[f"cmd[{i}]"] for i in range(1, 7)], list(cmd2))
    H = ActuatorParameters().H
    for k in (1, 2, 3):
        got = np.array(slave.getRealOutputDerivatives(tau_vr, [k] * 6))
        assert np.allclose(got, _actuator_derivatives(tau, cmd2, H, k), rtol=1e-15, atol=0)
    with pytest.raises(FMICallException):
        slave.getRealOutputDerivatives(tau_vr[:1], [4])
    with pytest.raises(FMICallException):
        slave.getRealOutputDerivatives([vr["cmd[1]"]], [1])
    slave.terminate()
    slave.freeInstance()


def _check_fmi3_actuator(path: Path) -> None:
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="a3")
    s.instantiate()
    s.enterInitializationMode()
    s.exitInitializationMode()
    cmd = [1.0, -2.0, 3.0, 0.5, 4.0, -1.0]
    s.setFloat64([vr[f"cmd[{i}]"] for i in range(1, 7)], cmd)
    s.doStep(0.0, TS)
    tau_vr = [vr[f"tau[{i}]"] for i in range(1, 7)]
    tau = np.array(s.getFloat64(tau_vr))
    H = ActuatorParameters().H
    for k in (1, 2, 3):
        got = np.array(s.getOutputDerivatives(tau_vr, [k] * 6))
        assert np.allclose(got, _actuator_derivatives(tau, np.array(cmd), H, k), rtol=1e-15)
    s.terminate()
    s.freeInstance()


@pytest.mark.parametrize("fast", ["1", "0"])
def test_disturbance_serves_the_derivatives_of_its_formula(fmu_dir, monkeypatch, fast):
    monkeypatch.setenv("AUV_FMU_FAST", fast)
    slave, vr = _instance(fmu_dir / "Disturbance.fmu")
    t = 0.0
    for k in range(2500):  # 0.5 s
        slave.doStep(t, TS)
        t += TS
    out = [vr[f"delta[{i}]"] for i in range(1, 7)]
    d = DisturbanceParameters().packed()
    eps = 1e-4
    values = np.array(slave.getReal(out))
    assert np.array_equal(values, disturbance(t, d))
    d1 = np.array(slave.getRealOutputDerivatives(out, [1] * 6))
    d2 = np.array(slave.getRealOutputDerivatives(out, [2] * 6))
    fd1 = (disturbance(t + eps, d) - disturbance(t - eps, d)) / (2 * eps)
    fd2 = (disturbance(t + eps, d) - 2 * disturbance(t, d) + disturbance(t - eps, d)) / eps ** 2
    scale = np.abs(d[:6]) + 1.0
    assert np.allclose(d1, fd1, atol=1e-6 * scale.max())
    assert np.allclose(d2, fd2, atol=1e-3 * scale.max())
    slave.terminate()
    slave.freeInstance()


TAU0 = np.array([100.0, 20.0, 40.0, 5.0, 8.0, 3.0])
SLOPE = np.array([5e3, -2e3, 1e3, 100.0, -200.0, 50.0])


def _plant(fmu_dir, monkeypatch, fast, inputs, h=0.01):
    """The plant's r, quat, nu after one step per entry of ``inputs``: each
    ``(tau, {order: derivative})`` is set before its step."""
    monkeypatch.setenv("AUV_FMU_FAST", fast)
    slave, vr = _instance(fmu_dir / "AUVPlant.fmu")
    tau = [vr[f"tau[{i}]"] for i in range(1, 7)]
    t = 0.0
    for value, derivatives in inputs:
        slave.setReal(tau, list(value))
        for order, d in derivatives.items():
            slave.setRealInputDerivatives(tau, [order] * 6, list(d))
        slave.doStep(t, h)
        t += h
    outs = [v for k, v in vr.items() if k.split("[")[0] in ("r", "quat", "nu")]
    y = np.array(slave.getReal(outs))
    slave.terminate()
    slave.freeInstance()
    return y


@pytest.mark.parametrize("fast", ["1", "0"])
def test_plant_follows_the_taylor_polynomial_of_its_inputs(fmu_dir, monkeypatch, fast):
    h = 0.01
    held = _plant(fmu_dir, monkeypatch, fast, [(TAU0, {})])
    zero = _plant(fmu_dir, monkeypatch, fast, [(TAU0, {1: np.zeros(6), 2: np.zeros(6)})])
    assert np.array_equal(held, zero)  # zero derivatives are the held input, bit for bit
    ramp = _plant(fmu_dir, monkeypatch, fast, [(TAU0, {1: SLOPE})])
    n = 100  # the ramp sampled at the midpoints of 100 substeps: second order in h / n
    fine = _plant(fmu_dir, monkeypatch, fast,
                  [(TAU0 + SLOPE * (k + 0.5) * h / n, {}) for k in range(n)], h / n)
    assert np.abs(ramp - fine).max() < 1e-3 * np.abs(held - fine).max()
    # used up by the step: the second step holds the input again
    two = _plant(fmu_dir, monkeypatch, fast, [(TAU0, {1: SLOPE}), (TAU0, {})])
    two_held = _plant(fmu_dir, monkeypatch, fast, [(TAU0, {}), (TAU0, {})])
    ramp_held = _plant(fmu_dir, monkeypatch, fast, [(TAU0, {1: SLOPE}), (TAU0, {})])
    assert np.array_equal(two, ramp_held) and not np.array_equal(two, two_held)


def test_the_two_paths_agree_on_input_derivatives_bit_for_bit(fmu_dir, monkeypatch):
    d = {1: SLOPE, 2: np.full(6, 3e4), 3: np.full(6, -1e5)}
    steps = [(TAU0, d), (TAU0 * 1.1, d), (TAU0 * 0.9, {1: SLOPE})]
    counted = Counted(monkeypatch)
    fast = _plant(fmu_dir, monkeypatch, "1", steps)
    assert counted.calls == 0  # the compiled path served the steps and their derivatives
    slow = _plant(fmu_dir, monkeypatch, "0", steps)
    assert counted.calls == 3
    assert np.array_equal(fast, slow)
    held = _plant(fmu_dir, monkeypatch, "1", [(v, {}) for v, _ in steps])
    assert not np.array_equal(fast, held)  # the derivatives were used


@pytest.mark.parametrize("vr_name,order,value,what", [
    ("tau[1]", 4, 1.0, "orders 1..3"),
    ("tau[1]", 0, 1.0, "orders 1..3"),
    ("r[1]", 1, 1.0, "not an input that interpolates"),
    ("M[1,1]", 1, 1.0, "not an input that interpolates"),
    ("tau[1]", 1, float("inf"), "not finite"),
])
def test_bad_input_derivatives_are_refused_with_a_message(fmu_dir, monkeypatch, vr_name,
                                                          order, value, what):
    md = read_model_description(str(fmu_dir / "AUVPlant.fmu"))
    assert md.coSimulation.canInterpolateInputs
    messages: list[str] = []
    slave, vr = _instance(fmu_dir / "AUVPlant.fmu", messages=messages)
    outs = [v for k, v in vr.items() if k.split("[")[0] in ("r", "quat", "nu")]
    with pytest.raises(FMICallException) as err:
        slave.setRealInputDerivatives([vr[vr_name]], [order], [value])
    assert err.value.status == FMI_ERROR
    assert any(what in m and "nothing was done" in m for m in messages), messages
    slave.doStep(0.0, 0.01)  # nothing was set: the step holds the input
    after = np.array(slave.getReal(outs))
    slave.terminate()
    slave.freeInstance()
    assert np.array_equal(after, _plant(fmu_dir, monkeypatch, "1", [(np.zeros(6), {})]))


def test_fmus_that_do_not_serve_derivatives_say_so(fmu_dir):
    slave, vr = _instance(fmu_dir / "AUVPlant.fmu")
    with pytest.raises(FMICallException):
        slave.getRealOutputDerivatives([vr["r[1]"]], [1])
    slave.terminate()
    slave.freeInstance()
    slave, vr = _instance(fmu_dir / "Actuator.fmu")
    with pytest.raises(FMICallException):
        slave.setRealInputDerivatives([vr["cmd[1]"]], [1], [1.0])
    slave.terminate()
    slave.freeInstance()


@pytest.mark.parametrize("fast", [True, False], ids=["compiled", "python"])
def test_controller_holds_cmd_k_across_the_step(fmu_dir, monkeypatch, fast):
    """``cmd`` read after ``doStep`` is the ``cmd_k`` read before it, on both
    paths; inputs set again (the same values) recompute it with
    ``sigma_{k-1} := sigma_k``: the first difference of (76) is then 0 and
    ``cmd = -a sign(sigma)``, which differs from the held ``cmd_k``."""
    monkeypatch.setenv("AUV_FMU_FAST", "1" if fast else "0")
    fmu = fmu_dir / "SMController.fmu"
    slave, vr = _instance(fmu)
    ins, _ = _ports(fmu)
    cmd = [vr[f"cmd[{i}]"] for i in range(1, 7)]
    sigma = [vr[f"sigma[{i}]"] for i in range(1, 7)]
    rng = np.random.default_rng(3)
    t = 0.0
    for k in range(4):
        x = rng.normal(size=len(ins))
        x[3] += 1.0
        slave.setReal(ins, list(x))
        held = slave.getReal(cmd)
        slave.doStep(t, TS)
        t += TS
        assert slave.getReal(cmd) == held  # held over the step
    s = np.array(slave.getReal(sigma))
    slave.setReal(ins, list(x))  # the inputs of the last sample again
    again = np.array(slave.getReal(cmd))
    assert np.array_equal(again, -1200.0 * np.sign(s))
    assert not np.array_equal(again, np.array(held))
    slave.terminate()
    slave.freeInstance()
