"""The five FMUs built by ``fmus.build``: validity, each alone, the closed
loop against the monolithic reference, bad input, state, instances, and a
C host that never initialised Python."""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu

from controller.parameters import ControllerParameters, TrajectoryParameters
from controller.smc import sliding_vector, twisting_law
from controller.trajectory import trajectory
from fmus import build, hostenv
from plant.dynamics import disturbance, gvect
from plant.parameters import ActuatorParameters, DisturbanceParameters, VehicleParameters
from plant.stepping import ACTUATOR, PLANT, Stepper

TS = 2e-4
FMI_ERROR = 3


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("fmus")
    return {p.stem: p for p in build.build(out)}


class Instance:
    """One FMU instance through ``fmpy.fmi2.FMU2Slave`` with its log captured."""

    def __init__(self, fmu: Path, name: str = "instance") -> None:
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                               modelIdentifier=md.coSimulation.modelIdentifier,
                               instanceName=name)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(ctypes.CDLL(None).calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(ctypes.CDLL(None).free)
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(self._callbacks))
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)

    def _log(self, env, instance, status, category, message) -> None:
        self.messages.append((status, message.decode()))

    def refs(self, name: str, n: int) -> list[int]:
        return [self.vr[f"{name}[{i + 1}]"] for i in range(n)]

    def init(self, reals: dict[str, float] | None = None, strings: dict[str, str] | None = None,
             t0: float = 0.0) -> None:
        self.slave.setupExperiment(startTime=t0)
        for k, x in (reals or {}).items():
            self.slave.setReal([self.vr[k]], [x])
        for k, x in (strings or {}).items():
            self.slave.setString([self.vr[k]], [x])
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def get(self, name: str, n: int) -> np.ndarray:
        return np.array(self.slave.getReal(self.refs(name, n)))


def test_every_fmu_passes_fmpy_validation(fmus):
    assert sorted(fmus) == sorted(build.FMUS)
    assert {name: validate_fmu(str(p)) for name, p in fmus.items()} == {n: [] for n in fmus}


def test_every_physical_variable_has_a_unit_and_outputs_declare_dependencies(fmus):
    md = read_model_description(str(fmus["SMController"]))
    without = [v.name for v in md.modelVariables if v.type == "Real" and v.unit is None]
    assert without == []
    declared = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert declared == _observed_controller_dependencies()
    assert declared["e_r[2]"] == {"r[2]", "r_d[2]"} and len(declared["cmd[1]"]) == 14
    plant = read_model_description(str(fmus["AUVPlant"]))
    assert all(u.dependencies == [] for u in plant.outputs)
    assert plant.defaultExperiment.stepSize == "0.0002"


def test_model_description_is_the_same_for_the_same_sources(fmus):
    """pythonfmu writes a random GUID and the build time; the build derives
    the GUID from the sources and drops the time: two descriptions of the
    plant are the same bytes, and describing the built one again changes nothing."""
    import zipfile
    from xml.etree import ElementTree as ET

    slave = build.slave_instance("auv2sm_plant")
    raw = [ET.tostring(build.slave_instance("auv2sm_plant").to_xml()) for _ in range(2)]
    assert raw[0] != raw[1]  # pythonfmu's GUIDs differ
    again = [build.complete_model_description(x, slave) for x in raw]
    with zipfile.ZipFile(fmus["AUVPlant"]) as z:
        built = z.read("modelDescription.xml")
    assert again[0] == again[1]
    assert build.complete_model_description(built, slave) == built
    md = read_model_description(str(fmus["AUVPlant"]))
    other = read_model_description(str(fmus["Actuator"]))
    assert md.guid != other.guid and len(md.guid) == 36
    assert md.version == "0.1.0" and md.generationDateAndTime is None


def test_limits_of_the_parameters_are_declared(fmus):
    def limits(name: str) -> dict[str, tuple]:
        md = read_model_description(str(fmus[name]))
        return {v.name: (v.min, v.max) for v in md.modelVariables
                if v.min is not None or v.max is not None}

    plant = limits("AUVPlant")
    assert plant["substeps"] == ("1", None) and plant["rtol"] == plant["atol"] == ("0.0", None)
    assert plant["M[3,3]"] == ("0.0", None) and "M[1,2]" not in plant
    assert limits("Actuator")["H[4]"] == (None, "0.0")
    assert {k: v for k, v in limits("SMController").items()} == {
        n: ("0.0", None) for n in ("a", "b", "lambda", "k", "Kp")}
    assert limits("Trajectory") == {"T": ("0.0", None)}


def test_units_the_descriptions_state_where_one_unit_cannot(fmus):
    md = read_model_description(str(fmus["Trajectory"]))
    by_name = {v.name: v for v in md.modelVariables}
    assert "profile B the rate in rad/s" in by_name["theta"].description
    assert "profile B the rate in m/s" in by_name["r[2]"].description
    ctrl = {v.name: v for v in read_model_description(str(fmus["SMController"])).modelVariables}
    assert "N.m/s on the torque channels" in ctrl["a"].description
    assert "N.m/s on the torque channels" in ctrl["b"].description


def _observed_controller_dependencies() -> dict[str, set[str]]:
    """Which outputs of :func:`sliding_vector` move when one input moves, at a
    generic point, for both attitude references (cmd_i follows sigma_i)."""
    rng = np.random.default_rng(3)
    sizes = {"r": 3, "quat": 4, "nu": 6, "r_d": 3, "r_d_dot": 3, "q_d": 4, "omega_d": 3}
    x = {k: rng.normal(size=n) for k, n in sizes.items()}
    x["quat"] /= np.linalg.norm(x["quat"])
    x["q_d"] /= np.linalg.norm(x["q_d"])
    names = ([f"sigma[{i}]" for i in range(1, 7)] + [f"e_r[{i}]" for i in range(1, 4)]
             + ["eta_tilde"])
    seen: dict[str, set[str]] = {n: set() for n in names}
    for reference in ("proposed", "fossen"):
        c = ControllerParameters(attitude_reference=reference).packed()

        def outputs(x):
            sigma, e_r, eta = sliding_vector(*(x[k] for k in sizes), c)
            return np.concatenate([sigma, e_r, [eta]])

        base = outputs(x)
        for k, n in sizes.items():
            for i in range(n):
                moved = {key: v.copy() for key, v in x.items()}
                moved[k][i] += 1e-3
                for j in np.flatnonzero(np.abs(outputs(moved) - base) > 1e-12):
                    seen[names[j]].add(f"{k}[{i + 1}]")
    seen.update({f"cmd[{i}]": seen[f"sigma[{i}]"] for i in range(1, 7)})
    return seen


def test_trajectory_fmu_reproduces_test3_profile_a(fmus):
    res = simulate_fmu(str(fmus["Trajectory"]), stop_time=12.0, step_size=0.01,
                       output_interval=0.01)
    c = TrajectoryParameters().packed()
    worst = 0.0
    for row in res:
        ref = np.concatenate(trajectory(float(row["time"]), c))
        got = np.array([row[n] for n in res.dtype.names[1:]])
        worst = max(worst, float(np.max(np.abs(got - ref))))
    assert len(res) == 1201 and worst <= 1e-12
    assert np.allclose([res[-1][f"r_d[{i}]"] for i in (1, 2, 3)], [2.0, 3.0, 4.0])


def test_disturbance_fmu_follows_its_formula(fmus):
    res = simulate_fmu(str(fmus["Disturbance"]), stop_time=5.0, step_size=0.05,
                       start_values={"amplitude[2]": 7.0, "omega[2]": 1.5})
    d = DisturbanceParameters(amplitude=(25, 7, 25, 40, 40, 40),
                              omega=(0.5 * np.pi, 1.5, 0.5 * np.pi) + (0.4 * np.pi,) * 3).packed()
    got = np.array([[row[f"delta[{i + 1}]"] for i in range(6)] for row in res])
    ref = np.array([disturbance(float(t), d) for t in res["time"]])
    assert np.max(np.abs(got - ref)) <= 1e-12


def test_plant_at_rest_sinks_with_the_restoring_acceleration(fmus):
    h = 1e-6
    res = simulate_fmu(str(fmus["AUVPlant"]), stop_time=h, step_size=h, output_interval=h)
    nu_dot = np.array([res[-1][f"nu[{i + 1}]"] for i in range(6)]) / h
    vp = VehicleParameters()
    g0 = gvect(vp.W, vp.B, vp.rG, vp.rB, np.array([1.0, 0, 0, 0]))
    assert np.allclose(g0, [0, 0, -50, -100, 100, 0])
    expected = -np.linalg.solve(vp.M, g0)
    assert expected[2] > 0  # heave down: W > B sinks the vehicle (z down)
    assert np.max(np.abs(nu_dot - expected)) <= 1e-4 * np.max(np.abs(expected))


def _components(fmus):
    return {name: Instance(fmus[name], name.lower()) for name in build.FMUS}


def _jacobi(c: dict[str, Instance], t_end: float):
    """The closed loop of docs/design.md section 4 stepped by Jacobi
    (section 5) with the controller's feedthrough resolved first; returns
    ``y`` and ``tau`` at the sampling instants."""
    P, A, C, T, D = (c[n] for n in build.FMUS)
    for inst in c.values():
        inst.init()
    p_out = P.refs("r", 3) + P.refs("quat", 4) + P.refs("nu", 6)
    c_in = (C.refs("r", 3) + C.refs("quat", 4) + C.refs("nu", 6) + C.refs("r_d", 3)
            + C.refs("r_d_dot", 3) + C.refs("q_d", 4) + C.refs("omega_d", 3))
    t_out = T.refs("r_d", 3) + T.refs("r_d_dot", 3) + T.refs("q_d", 4) + T.refs("omega_d", 3)
    p_in = P.refs("tau", 6) + P.refs("delta", 6)
    Y, TAU = [], []
    n = int(round(t_end / TS))
    for k in range(n + 1):
        y = P.slave.getReal(p_out)
        tau = A.slave.getReal(A.refs("tau", 6))
        C.slave.setReal(c_in, y + T.slave.getReal(t_out))
        cmd = C.slave.getReal(C.refs("cmd", 6))
        Y.append(y)
        TAU.append(tau)
        if k == n:
            break
        A.slave.setReal(A.refs("cmd", 6), cmd)
        P.slave.setReal(p_in, tau + D.slave.getReal(D.refs("delta", 6)))
        for inst in c.values():
            inst.slave.doStep(k * TS, TS)
    return np.array(Y), np.array(TAU)


def _jacobi_kernels(t_end: float):
    """The same splitting as :func:`_jacobi` with the model core called directly."""
    p = VehicleParameters().packed()
    H = ActuatorParameters().packed()
    c = ControllerParameters().packed()
    traj = TrajectoryParameters().packed()
    d = DisturbanceParameters().packed()
    plant, act = Stepper(PLANT, 13, "dopri5"), Stepper(ACTUATOR, 6, "dopri5")
    y = np.zeros(13)
    y[3] = 1.0
    tau = np.zeros(6)
    Y, TAU = [], []
    sigma_prev = None
    n = int(round(t_end / TS))
    for k in range(n + 1):
        t = k * TS
        t_fmu = (k - 1) * TS + TS if k else 0.0  # a source FMU's time after doStep(t, h): t + h
        sigma, _, _ = sliding_vector(y[0:3], y[3:7], y[7:13], *trajectory(t_fmu, traj), c)
        cmd = twisting_law(sigma, sigma if sigma_prev is None else sigma_prev, c[0], c[1])
        sigma_prev = sigma
        Y.append(y.copy())
        TAU.append(tau.copy())
        if k == n:
            break
        u = np.concatenate([tau, disturbance(t_fmu, d)])
        act.advance(tau, t, TS, cmd, H)
        plant.advance(y, t, TS, u, p)
    return np.array(Y), np.array(TAU)


@pytest.fixture(scope="module")
def closed_loop(fmus):
    return _jacobi(_components(fmus), 0.3)


def test_cosim_loop_is_the_jacobi_splitting_of_the_model_core_exactly(closed_loop):
    Y, TAU = closed_loop
    Yk, TAUk = _jacobi_kernels(0.3)
    assert np.array_equal(Y, Yk) and np.array_equal(TAU, TAUk)


def test_controller_cmd_is_direct_feedthrough_of_the_inputs_at_tk(fmus):
    C = Instance(fmus["SMController"])
    C.init()
    r, q, nu = np.array([0.1, -0.2, 0.3]), np.array([0.9, 0.1, -0.3, 0.3]), np.arange(6) / 10
    q /= np.linalg.norm(q)
    ref = trajectory(1.0, TrajectoryParameters().packed())
    refs = C.refs("r", 3) + C.refs("quat", 4) + C.refs("nu", 6)
    refs += C.refs("r_d", 3) + C.refs("r_d_dot", 3) + C.refs("q_d", 4) + C.refs("omega_d", 3)
    values = np.concatenate([r, q, nu, *ref])
    C.slave.setReal(refs, list(values))
    c = ControllerParameters().packed()
    sigma0, _, _ = sliding_vector(r, q, nu, *ref, c)
    assert np.array_equal(C.get("cmd", 6), twisting_law(sigma0, sigma0, c[0], c[1]))
    C.slave.doStep(0.0, TS)
    nu2 = nu - 0.05
    C.slave.setReal(C.refs("nu", 6), list(nu2))
    sigma1, _, _ = sliding_vector(r, q, nu2, *ref, c)
    assert np.array_equal(C.get("sigma", 6), sigma1)
    assert np.array_equal(C.get("cmd", 6), twisting_law(sigma1, sigma0, c[0], c[1]))


@pytest.mark.parametrize("fmu, reals, strings, named", [
    ("Actuator", {"H[2]": 2.0}, {}, "H[2]"),
    ("AUVPlant", {"M[1,1]": -215.0}, {}, "M: must be positive definite"),
    ("SMController", {"a": 900.0}, {}, "a = 900.0 <= b = 1000.0"),
    ("SMController", {"lambda": -1.0}, {}, "lambda: gain must be > 0, got -1.0"),
    ("AUVPlant", {}, {"solver": "rk7"}, "solver: 'rk7' is unknown"),
])
def test_invalid_parameter_fails_exit_initialization_with_fmi2error(fmus, fmu, reals, strings,
                                                                   named):
    inst = Instance(fmus[fmu])
    with pytest.raises(FMICallException) as err:
        inst.init(reals, strings)
    assert err.value.function == "fmi2ExitInitializationMode"
    assert err.value.status == FMI_ERROR
    assert any(s == FMI_ERROR and named in m for s, m in inst.messages), inst.messages
    with pytest.raises(FMICallException) as err:
        inst.slave.doStep(0.0, TS)
    assert err.value.status == FMI_ERROR


@pytest.mark.parametrize("fmu, variable, value", [
    ("AUVPlant", "tau[3]", float("nan")),
    ("AUVPlant", "delta[6]", float("inf")),
    ("SMController", "nu[2]", float("nan")),
    ("Actuator", "cmd[4]", float("-inf")),
])
def test_non_finite_input_makes_do_step_fail_naming_the_variable(fmus, fmu, variable, value):
    inst = Instance(fmus[fmu])
    inst.init()
    inst.slave.setReal([inst.vr[variable]], [value])
    with pytest.raises(FMICallException) as err:
        inst.slave.doStep(0.0, TS)
    assert err.value.function == "fmi2DoStep" and err.value.status == FMI_ERROR
    assert any(s == FMI_ERROR and f"{variable} = {value}" in m for s, m in inst.messages)


def test_setting_a_parameter_after_initialization_is_refused(fmus):
    inst = Instance(fmus["Actuator"])
    inst.init()
    with pytest.raises(FMICallException) as err:
        inst.slave.setReal([inst.vr["H[1]"]], [-5.0])
    assert err.value.status == FMI_ERROR
    assert inst.slave.getReal([inst.vr["H[1]"]]) == [-2.0]


@pytest.mark.parametrize("fmu", list(build.FMUS))
def test_state_save_step_restore_step_is_bit_identical(fmus, fmu):
    inst = Instance(fmus[fmu])
    inst.init()
    md = read_model_description(str(fmus[fmu]))
    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    rng = np.random.default_rng(1)
    t = 0.0
    for k in range(20):  # move away from the initial state first
        if ins:
            inst.slave.setReal(ins, list(rng.normal(size=len(ins))))
        inst.slave.doStep(t, TS)
        t += TS
    state = inst.slave.getFMUstate()
    blob = inst.slave.serializeFMUstate(state)
    drive = [list(rng.normal(size=len(ins))) for _ in range(10)]

    def run(t0):
        rows = []
        for k, u in enumerate(drive):
            if ins:
                inst.slave.setReal(ins, u)
            rows.append(inst.slave.getReal(outs))
            inst.slave.doStep(t0 + k * TS, TS)
        rows.append(inst.slave.getReal(outs))
        return np.array(rows)

    first = run(t)
    inst.slave.setFMUstate(state)
    again = run(t)
    inst.slave.setFMUstate(inst.slave.deSerializeFMUstate(blob))
    third = run(t)
    inst.slave.freeFMUstate(state)
    assert not np.array_equal(first[0], first[-1])  # the outputs did move
    assert np.array_equal(first, again) and np.array_equal(first, third)


def test_two_plant_instances_in_one_process_are_independent(fmus):
    alone = Instance(fmus["AUVPlant"], "alone")
    alone.init()
    for k in range(50):
        alone.slave.doStep(k * TS, TS)
    heavy, light = Instance(fmus["AUVPlant"], "heavy"), Instance(fmus["AUVPlant"], "light")
    heavy.init({"M[3,3]": 530.0})
    light.init()
    for k in range(50):  # interleaved
        heavy.slave.doStep(k * TS, TS)
        light.slave.doStep(k * TS, TS)
    assert np.array_equal(light.get("nu", 6), alone.get("nu", 6))
    assert 0 < heavy.get("nu", 6)[2] < 0.8 * light.get("nu", 6)[2]


# -- a C host that never initialised Python --------------------------------------

#: the C host, compiled by the tests
C_HOST = Path(__file__).resolve().parent / "c_host.c"


needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None or not sys.platform.startswith("linux"),
                               reason="needs gcc on Linux")


@pytest.fixture(scope="module")
def c_host(fmus, tmp_path_factory):
    """Run the C host on the extracted AUVPlant binary: 100 steps with tau[3] = 80 N."""
    import fmpy
    tmp = tmp_path_factory.mktemp("chost")
    exe = tmp / "host"
    subprocess.run(["gcc", "-O1", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(exe),
                    str(C_HOST), "-ldl"], check=True)
    md = read_model_description(str(fmus["AUVPlant"]))
    assert [md.modelVariables[12 + i].name for i in (0, 3, 7)] == ["r[1]", "quat[1]", "nu[1]"]
    unzipped = Path(extract(str(fmus["AUVPlant"])))
    binary = unzipped / "binaries" / "linux64" / "AUVPlant.so"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(hostenv.host_environment())
    return subprocess.run([str(exe), str(binary), md.guid, (unzipped / "resources").as_uri(),
                           "100", str(TS)], env=env, capture_output=True, text=True, timeout=120)


@needs_gcc
def test_c_host_without_python_runs_the_plant_like_fmpy(fmus, c_host):
    lines = c_host.stdout.split()
    assert lines[-1] == "freed", c_host.stderr  # instantiate .. terminate, freeInstance all ran
    y_c = np.array([float(x) for x in lines[:-1]])
    py = Instance(fmus["AUVPlant"])
    py.init()
    py.slave.setReal([py.vr["tau[3]"]], [80.0])
    for k in range(100):
        py.slave.doStep(k * TS, TS)
    y_py = np.concatenate([py.get("r", 3), py.get("quat", 4), py.get("nu", 6)])
    assert y_c[9] > 0.01  # it moved: heave velocity from W - B and tau[3]
    assert np.array_equal(y_c, y_py)


@needs_gcc
def test_c_host_exits_cleanly(c_host):
    """pythonfmu's binary released its interpreter state at exit after the
    static that held it was destroyed; the heap it corrupted made a later
    exit-time free (libgfortran's, loaded by numpy and SciPy) abort the host.
    The status shim releases that state first (fmus/shim/load.c)."""
    assert c_host.returncode == 0, c_host.stderr
