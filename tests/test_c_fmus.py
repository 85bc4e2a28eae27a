"""The plain-C FMUs (tests/cfmus/cbuild.py), loaded through fmpy as any
third-party FMU would be: the actuator of eq. (18), tau_dot = H tau + cmd, as
FMI 2.0 and FMI 3.0 CS + ME, and the static gain y = k u + c (FMI 2.0 CS)."""
from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu

from cfmus.cbuild import C_DIR, C_FMUS, CBuildError, build_c_fmus, compile_shared

CS_FMUS = ["CActuator", "CActuator3"]
ME_FMUS = ["CActuator", "CActuator3"]
#: per axis: pole H (1/s), held command cmd (N/s, N.m/s), start value tau(0) (N, N.m)
H = np.array([-2.0, -0.5, -3.0, -1.0, -7.5, -0.25])
CMD = np.array([3.0, -1.0, 0.5, 2.0, -4.0, 0.125])
TAU0 = np.array([0.0, 1.5, -2.0, 0.25, 10.0, -3.0])


def tau_exact(t: np.ndarray) -> np.ndarray:
    """tau(t) = e^{H t} tau0 + (e^{H t} - 1)/H cmd, one column per axis."""
    Ht = np.outer(t, H)
    return np.exp(Ht) * TAU0 + np.expm1(Ht) / H * CMD


def start_values() -> dict[str, float]:
    values = {}
    for i in range(6):
        values[f"H[{i + 1}]"] = H[i]
        values[f"cmd[{i + 1}]"] = CMD[i]
        values[f"tau[{i + 1}]"] = TAU0[i]
    return values


TAU = [f"tau[{i}]" for i in range(1, 7)]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    return build_c_fmus(tmp_path_factory.mktemp("c_fmus"))


class Logged:
    """A logger for fmpy's simulate_fmu that keeps the FMU's messages (FMI 2.0
    passes the instance name before the status, FMI 3.0 does not)."""

    def __init__(self) -> None:
        self.messages: list[str] = []

    def __call__(self, *args) -> None:
        self.messages.append(args[-1].decode())


def open_slave(fmus: dict[str, Path], name: str, tmp_path: Path, values: dict[str, float]):
    """An fmpy slave of the FMU, initialized with ``values``, at t = 0."""
    md = fmpy.read_model_description(str(fmus[name]))
    unzipdir = fmpy.extract(str(fmus[name]), str(tmp_path / name))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    if md.fmiVersion == "2.0":
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                          modelIdentifier=md.coSimulation.modelIdentifier)
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([vr[n] for n in values], list(values.values()))
        set_real, get_real = slave.setReal, slave.getReal
    else:
        slave = FMU3Slave(guid=md.guid, unzipDirectory=unzipdir,
                          modelIdentifier=md.coSimulation.modelIdentifier)
        slave.instantiate()
        slave.enterInitializationMode(startTime=0.0)
        slave.setFloat64([vr[n] for n in values], list(values.values()))
        set_real, get_real = slave.setFloat64, slave.getFloat64
    slave.exitInitializationMode()
    return slave, vr, set_real, get_real


#: the C FMUs build with CFLAGS (-Wall -Wextra); here every warning is an error
STRICT = ["-Werror", "-std=c99"]


@pytest.mark.parametrize("fmu", C_FMUS, ids=lambda f: f.model_identifier)
def test_c_sources_compile_as_c99_without_warnings(fmu, tmp_path):
    """Under -Werror a warning fails the compile and compile_shared raises
    with gcc's message, so any warning fails this test (the next one checks
    that it does)."""
    compile_shared([C_DIR / s for s in fmu.sources], tmp_path / "x.so", STRICT)


def test_a_warning_fails_the_strict_compile(tmp_path):
    """-Wextra warns of an unused parameter and -Werror makes it an error, so
    the test above does fail on a warning."""
    unused = tmp_path / "unused.c"
    unused.write_text("int f(int x) { return 0; }\n")
    with pytest.raises(CBuildError, match=r"compiling unused\.c failed(?s:.*)"
                                          r"\[-Werror=unused-parameter\]"):
        compile_shared([unused], tmp_path / "unused.so", STRICT)


@pytest.mark.parametrize("fmu", C_FMUS, ids=lambda f: f.model_identifier)
def test_each_fmu_declares_the_sources_it_is_compiled_from(fmu):
    """An importer that builds from source compiles what the FMU lists: the
    modelDescription's SourceFiles (FMI 2.0, per interface) or the
    buildDescription's SourceFileSet (FMI 3.0)."""
    if fmu.fmi_major == 2:
        root = ET.parse(fmu.description).getroot()
        lists = [[f.get("name") for f in interface.iter("File")]
                 for interface in root if interface.tag in ("CoSimulation", "ModelExchange")]
    else:
        root = ET.parse(fmu.description.with_name("buildDescription.xml")).getroot()
        lists = [[f.get("name") for f in root.iter("SourceFile")]]
    assert lists and all(names == list(fmu.sources) for names in lists), lists


def test_compile_error_names_command_and_gcc_message(tmp_path):
    bad = tmp_path / "broken.c"
    bad.write_text("int f(void) { return undeclared_name; }\n")
    with pytest.raises(CBuildError, match=r"(?s)compiling broken\.c failed.*gcc .*undeclared_name"):
        compile_shared([bad], tmp_path / "broken.so")


@pytest.mark.parametrize("name", CS_FMUS)
def test_fmu_passes_fmpy_validation(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", CS_FMUS)
def test_fmu_declares_port_contract_without_feedthrough(fmus, name):
    md = fmpy.read_model_description(str(fmus[name]))
    by_name = {v.name: v for v in md.modelVariables}
    for i in range(1, 7):
        tau, cmd, h = by_name[f"tau[{i}]"], by_name[f"cmd[{i}]"], by_name[f"H[{i}]"]
        assert (tau.valueReference, cmd.valueReference, h.valueReference) == (i, 12 + i, 18 + i)
        assert (tau.causality, cmd.causality, h.causality) == ("output", "input", "parameter")
        assert (tau.unit, cmd.unit, h.unit) == (("N", "N/s", "1/s") if i <= 3
                                                 else ("N.m", "N.m/s", "1/s"))
        assert float(h.start) == -2.0
    inputs = {v for v in md.modelVariables if v.causality == "input"}
    assert len(md.outputs) == 6
    for output in md.outputs:
        assert output.dependencies is not None, f"{output.variable.name} declares no dependencies"
        assert not set(output.dependencies) & inputs, f"{output.variable.name} depends on an input"


@pytest.mark.parametrize("name", CS_FMUS)
def test_cosimulation_step_is_exact_for_held_command(fmus, name):
    result = fmpy.simulate_fmu(str(fmus[name]), stop_time=2.0, output_interval=0.01,
                               start_values=start_values(), output=TAU)
    tau = np.column_stack([result[n] for n in TAU])
    assert len(result) == 201
    np.testing.assert_allclose(tau, tau_exact(result["time"]), rtol=0, atol=1e-12)


def model_exchange_error(fmu: Path, relative_tolerance: float) -> float:
    """Largest error of the ME run (fmpy's CVode) against tau_exact,
    relative to max(1, |tau|)."""
    result = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode",
                               relative_tolerance=relative_tolerance, stop_time=2.0,
                               output_interval=0.01, start_values=start_values(), output=TAU)
    tau = np.column_stack([result[n] for n in TAU])
    exact = tau_exact(result["time"])
    return float((np.abs(tau - exact) / np.maximum(1.0, np.abs(exact))).max())


@pytest.mark.parametrize("name", ME_FMUS)
def test_model_exchange_matches_analytic_solution_within_solver_tolerance(fmus, name):
    coarse = model_exchange_error(fmus[name], 1e-6)
    fine = model_exchange_error(fmus[name], 1e-10)
    # CVode controls the local error: over 2 s (15 time constants of the
    # fastest pole) the global error grows to some tens of rtol ...
    assert coarse < 1e-4
    assert fine < 1e-7
    # ... and follows the tolerance, which a wrong right-hand side would not
    assert fine < coarse / 100


@pytest.mark.parametrize("name", CS_FMUS)
@pytest.mark.parametrize("bad_pole", [0.0, 0.5])
def test_unstable_pole_is_rejected_at_initialization(fmus, name, bad_pole):
    logged = Logged()
    with pytest.raises(FMICallException) as raised:
        fmpy.simulate_fmu(str(fmus[name]), stop_time=0.1, start_values={"H[3]": bad_pole},
                          logger=logged)
    version = "2" if name == "CActuator" else "3"
    assert raised.value.function == f"fmi{version}ExitInitializationMode"
    assert raised.value.status == 3  # fmi2Error / fmi3Error
    assert any(f"H[3] = {bad_pole:g} 1/s is not a stable pole" in m and "negative" in m
               for m in logged.messages), logged.messages


@pytest.mark.parametrize("name", CS_FMUS)
def test_nan_command_fails_the_step_naming_the_input(fmus, name):
    signal = np.array([(0.0, 1.0), (0.05, np.nan)], dtype=[("time", float), ("cmd[4]", float)])
    logged = Logged()
    with pytest.raises(FMICallException) as raised:
        fmpy.simulate_fmu(str(fmus[name]), stop_time=0.1, output_interval=0.01, input=signal,
                          logger=logged)
    assert raised.value.function.endswith("DoStep")
    assert raised.value.status == 3
    assert any("input cmd[4] = nan is not finite" in m for m in logged.messages), logged.messages


@pytest.mark.parametrize("name", CS_FMUS)
def test_fmu_state_restore_is_bit_identical(fmus, name, tmp_path):
    slave, vr, set_real, get_real = open_slave(fmus, name, tmp_path, start_values())
    taus = [vr[n] for n in TAU]
    h, t = 0.01, 0.0
    try:
        for _ in range(10):
            slave.doStep(t, h)
            t += h
        state, t_saved = slave.getFMUState(), t

        def run(n: int) -> bytes:
            nonlocal t
            out = []
            for k in range(n):
                set_real([vr["cmd[2]"]], [np.sin(k)])  # an input that changes every step
                slave.doStep(t, h)
                t += h
                out.append(get_real(taus))
            return np.array(out).tobytes()

        first = run(20)
        slave.setFMUState(state)
        t = t_saved
        again = run(20)
        assert again == first

        slave.setFMUState(slave.deserializeFMUState(slave.serializeFMUState(state)))
        t = t_saved
        assert run(20) == first
        slave.freeFMUState(state)
    finally:
        slave.terminate()
        slave.freeInstance()


def open_fmi3_model(fmus: dict[str, Path], tmp_path: Path, values: dict[str, float]):
    """An fmpy FMI 3.0 ME instance of CActuator3, initialized with ``values``,
    in Continuous-Time Mode."""
    md = fmpy.read_model_description(str(fmus["CActuator3"]))
    model = FMU3Model(guid=md.instantiationToken,
                      unzipDirectory=fmpy.extract(str(fmus["CActuator3"]), str(tmp_path / "me")),
                      modelIdentifier=md.modelExchange.modelIdentifier)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    model.instantiate()
    model.enterInitializationMode(startTime=0.0)
    model.setFloat64([vr[n] for n in values], list(values.values()))
    model.exitInitializationMode()
    assert model.updateDiscreteStates()[:2] == (False, False)
    model.enterContinuousTimeMode()
    return model, md, vr


def test_fmi3_model_exchange_declares_six_states_and_derivatives(fmus):
    md = fmpy.read_model_description(str(fmus["CActuator3"]))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == "CActuator3"
    assert (md.numberOfContinuousStates, md.numberOfEventIndicators) == (6, 0)
    for i, unknown in enumerate(md.derivatives, start=1):
        der = unknown.variable
        assert (der.name, der.valueReference, der.derivative.name) == (f"der(tau[{i}])", 6 + i,
                                                                      f"tau[{i}]")
        assert der.unit == ("N/s" if i <= 3 else "N.m/s")
        assert [d.name for d in unknown.dependencies] == [f"tau[{i}]", f"cmd[{i}]"]


def test_fmi3_model_exchange_derivatives_are_H_tau_plus_cmd(fmus, tmp_path, rng):
    model, md, vr = open_fmi3_model(fmus, tmp_path, start_values())
    try:
        assert model.getNumberOfContinuousStates() == 6
        assert model.getNumberOfEventIndicators() == 0
        x, dx = np.zeros(6), np.zeros(6)
        model.getContinuousStates(x.ctypes.data_as(fmpy.fmi3.POINTER(fmpy.fmi3.fmi3Float64)), 6)
        assert np.array_equal(x, TAU0)
        for t in (0.1, 0.2):
            tau = rng.normal(scale=100.0, size=6)
            model.setTime(t)
            model.setContinuousStates(
                tau.ctypes.data_as(fmpy.fmi3.POINTER(fmpy.fmi3.fmi3Float64)), 6)
            model.getContinuousStateDerivatives(
                dx.ctypes.data_as(fmpy.fmi3.POINTER(fmpy.fmi3.fmi3Float64)), 6)
            np.testing.assert_allclose(dx, H * tau + CMD, rtol=1e-14, atol=0)
            # der(tau[i]) read as variables: the same numbers
            der = model.getFloat64([vr[f"der(tau[{i}])"] for i in range(1, 7)])
            np.testing.assert_allclose(der, dx, rtol=1e-14, atol=0)
            assert model.getFloat64([vr["time"]]) == [t]
        assert model.completedIntegratorStep() == (False, False)
    finally:
        model.terminate()
        model.freeInstance()


def test_fmi3_model_exchange_calls_are_refused_by_a_cosimulation_instance(fmus, tmp_path):
    import ctypes

    md = fmpy.read_model_description(str(fmus["CActuator3"]))
    slave = FMU3Slave(guid=md.instantiationToken,
                      unzipDirectory=fmpy.extract(str(fmus["CActuator3"]), str(tmp_path / "cs")),
                      modelIdentifier=md.coSimulation.modelIdentifier)
    logged = Logged()
    slave.instantiate(logMessage=lambda env, status, category, message: logged(message))
    try:
        n = ctypes.c_size_t(99)
        get_nx = slave.dll.fmi3GetNumberOfContinuousStates  # not bound by FMU3Slave
        get_nx.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_size_t)]
        get_nx.restype = ctypes.c_int
        status = get_nx(slave.component, ctypes.byref(n))
        assert status == 3  # fmi3Error
        assert n.value == 99
        assert any("fmi3GetNumberOfContinuousStates is not available in Co-Simulation" in m
                   and "fmi3InstantiateModelExchange" in m for m in logged.messages), \
            logged.messages
    finally:
        slave.freeInstance()


def test_gain_fmu_passes_validation_and_declares_direct_feedthrough(fmus):
    assert validate_fmu(str(fmus["CGain"])) == []
    md = fmpy.read_model_description(str(fmus["CGain"]))
    (y,) = md.outputs
    assert y.variable.name == "y"
    assert [d.name for d in y.dependencies] == ["u"]
    assert all(v.unit is None for v in md.modelVariables)


def test_gain_output_follows_its_input_without_a_step(fmus, tmp_path):
    from fmpy import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )

    md = fmpy.read_model_description(str(fmus["CGain"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid,
                      unzipDirectory=fmpy.extract(str(fmus["CGain"]), str(tmp_path / "gain")),
                      modelIdentifier=md.coSimulation.modelIdentifier)
    # own callbacks: fmpy's default ones log through a process-wide proxy that
    # may still point at the logger of an earlier simulate_fmu call
    logged = Logged()
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logged)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    slave.instantiate(callbacks=callbacks)
    try:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([vr["k"], vr["c"], vr["u"]], [-0.75, 2.5, 4.0])
        assert slave.getReal([vr["y"]]) == [-0.75 * 4.0 + 2.5]
        slave.exitInitializationMode()
        slave.setReal([vr["u"]], [-3.0])  # no doStep in between
        assert slave.getReal([vr["y"]]) == [-0.75 * -3.0 + 2.5]
        slave.doStep(0.0, 0.1)
        assert slave.getReal([vr["y"]]) == [-0.75 * -3.0 + 2.5]
        with pytest.raises(FMICallException):
            slave.setReal([vr["k"]], [1.0])
        assert any("k and c are fixed parameters" in m for m in logged.messages), logged.messages
        slave.terminate()
    finally:
        slave.freeInstance()


# -- FMI 2.0 Integer and Boolean ports (CCounter) ------------------------------------------

def _counters(fmus, algorithm: str, connections: str):
    from cosim.master import Execution
    from cosim.scenario import load_scenario

    text = f"""connections = [{connections}]
[experiment]
stop = 0.01
step = 0.001
algorithm = "{algorithm}"
record = ["c1.count", "c1.odd", "c1.level", "c2.count", "c2.increment", "c2.enable"]
[components.c1]
fmu = "{fmus['CCounter']}"
[components.c2]
fmu = "{fmus['CCounter']}"
"""
    sc = load_scenario(text=text)
    return Execution(sc.components, sc.connections, sc.settings, sc.events).run()


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_fmi2_integer_and_boolean_ports_are_connected_and_recorded(fmus, algorithm):
    """c1 counts 0, 1, 2, ...; c2 adds c1.count while c1.odd: with Jacobi the
    values of t_k (c2 sums the odd k below its step), with Gauss-Seidel those
    after c1's step.  Once refused ("the master exchanges only Real")."""
    assert validate_fmu(str(fmus["CCounter"])) == []
    res = _counters(fmus, algorithm, '"c1.count -> c2.increment", "c1.odd -> c2.enable"')
    k = np.arange(11)
    assert np.array_equal(res["c1.count"], k) and np.array_equal(res["c1.level"], k / 2)
    assert np.array_equal(res["c1.odd"], k % 2)
    lag = 0 if algorithm == "jacobi" else 1  # the c1 value c2's step k sees: k or k + 1
    expected = [sum(j for j in range(lag, n + lag) if j % 2) for n in k]
    assert np.array_equal(res["c2.count"], expected)
    assert np.array_equal(res["c2.increment"], k)  # an input as it stands at t_k
    assert set(np.unique(res["c2.enable"])) == {0.0, 1.0}


def test_a_boolean_into_an_integer_input_is_refused(fmus):
    from cosim import CosimError

    with pytest.raises(CosimError, match="FMI defines no conversion between Boolean and numbers"):
        _counters(fmus, "jacobi", '"c1.odd -> c2.increment"')
