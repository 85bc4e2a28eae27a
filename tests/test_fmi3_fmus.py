"""The FMI 3.0 versions of the project's FMUs (``<Model>-fmi3.fmu``, made
by the same build from the same slaves): valid, their arrays the FMI 2.0
elements, TEST 3 with them the FMI 2.0 run bit for bit, a state saved in the
middle of a run and restored repeats the run bit for bit, and a bad call is
an fmi3Error with a logged message, never an abort of the host."""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from fmus import FMUS
from fmus.fmi3 import fmi3_name

from conftest import run

FMI3_OK, FMI3_ERROR = 0, 3
TS = 2e-4


@pytest.mark.parametrize("model", list(FMUS))
def test_every_fmi3_fmu_passes_fmpy_validation(fmu_dir, model):
    assert validate_fmu(str(fmu_dir / f"{fmi3_name(model)}.fmu")) == []


@pytest.mark.parametrize("model", list(FMUS))
def test_each_fmi3_array_is_the_fmi2_elements_with_their_starts_and_units(fmu_dir, model):
    md2 = read_model_description(str(fmu_dir / f"{model}.fmu"))
    md3 = read_model_description(str(fmu_dir / f"{fmi3_name(model)}.fmu"))
    assert md3.fmiVersion == "3.0"
    elements = {v.name: v for v in md2.modelVariables}
    covered = 0
    for v in md3.modelVariables:
        if v.causality == "independent":
            continue
        shape = [int(d.start) for d in v.dimensions]
        if not shape:
            names = [v.name]
        elif v.derivative is not None:  # der(r): the FMI 2.0 der(r[1]), der(r[2]), ...
            names = [f"der({v.derivative.name}[{i + 1}])" for i in range(shape[0])]
        elif len(shape) == 1:
            names = [f"{v.name}[{i + 1}]" for i in range(shape[0])]
        else:
            names = [f"{v.name}[{i + 1},{j + 1}]" for i in range(shape[0]) for j in range(shape[1])]
        members = [elements[n] for n in names]
        covered += len(members)
        assert v.valueReference == members[0].valueReference
        assert [m.valueReference for m in members] == list(range(v.valueReference,
                                                                 v.valueReference + len(names)))
        assert {m.causality for m in members} == {v.causality}
        if members[0].start is not None and v.type != "String":
            starts = str(v.start).split() if shape else [v.start]
            assert [float(s) for s in starts] == [float(m.start) for m in members], v.name
        units = {m.unit for m in members}
        assert v.unit == (units.pop() if len(units) == 1 else None), v.name
    # every FMI 2.0 variable, the state derivatives of model exchange too
    assert covered == len(md2.modelVariables)


def test_the_plant_declares_its_arrays_and_the_controller_its_dependencies(fmu_dir):
    md = read_model_description(str(fmu_dir / "AUVPlant-fmi3.fmu"))
    shapes = {v.name: [int(d.start) for d in v.dimensions] for v in md.modelVariables}
    assert shapes["r"] == [3] and shapes["quat"] == [4] and shapes["nu"] == [6]
    assert shapes["tau"] == [6] and shapes["M"] == [6, 6] and shapes["W"] == []
    md = read_model_description(str(fmu_dir / "SMController-fmi3.fmu"))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert deps["e_r"] == {"r", "r_d"}
    assert deps["eta_tilde"] == {"quat", "q_d"}
    assert deps["cmd"] == {"r", "quat", "nu", "r_d", "r_d_dot", "q_d", "omega_d"}
    assert len(vr) == len(set(vr.values()))


FMI3_VERSIONS = "".join(f'[components.{c}]\nfmu = "{fmi3_name(m)}"\n' for c, m in (
    ("trajectory", "Trajectory"), ("disturbance", "Disturbance"), ("controller", "SMController"),
    ("actuator", "Actuator"), ("plant", "AUVPlant")))


def test_test3_with_the_fmi3_versions_is_the_fmi2_run_bit_for_bit(fmu_dir):
    fmi2 = run(fmu_dir, stop=0.1)
    fmi3 = run(fmu_dir, FMI3_VERSIONS, stop=0.1)
    assert fmi3.names == fmi2.names
    assert fmi3.data.shape == fmi2.data.shape == (101, len(fmi2.names))
    assert np.abs(fmi2["plant.r"][-1]).max() > 1e-5  # the vehicle moved (5.8e-5 m)
    assert np.array_equal(fmi3.data, fmi2.data)


@pytest.mark.parametrize("native", ["1", "0"])
def test_an_fmi3_actuators_output_derivatives_are_the_fmi2_ones(fmu_dir, monkeypatch, native):
    """With derivative_order = 1 the FMI 2.0 plant takes the input
    derivatives of tau from the actuator: the FMI 3.0 actuator serves them
    with fmi3GetOutputDerivatives of its array tau (one value reference, six
    values an order), in either loop, and the run is the FMI 2.0 actuator's
    bit for bit, and not the run without derivatives."""
    monkeypatch.setenv("AUV_NATIVE_LOOP", native)
    swap = '[components.actuator]\nfmu = "Actuator-fmi3"\n'
    fmi3 = run(fmu_dir, swap, stop=0.05, derivative_order=1)
    fmi2 = run(fmu_dir, stop=0.05, derivative_order=1)
    held = run(fmu_dir, swap, stop=0.05)
    assert (fmi3.stats["python_loop_reason"] is None) == (native == "1")
    assert np.array_equal(fmi3.data, fmi2.data)
    assert not np.array_equal(fmi3.data, held.data)


def test_a_version_swapped_in_keeps_the_parameters_the_parent_gave(fmu_dir):
    from conftest import scenario

    sc = scenario(fmu_dir, '[components.controller]\nfmu = "SMController-fmi3"\n')
    controller = next(c for c in sc.components if c.name == "controller")
    assert Path(controller.fmu).name == "SMController-fmi3.fmu"
    assert controller.parameters["a"] == 1200.0 and controller.parameters["b"] == 1000.0


class Instance3:
    """An FMI 3.0 instance through fmpy's FMU3Slave, its log kept, and raw
    calls that return the status instead of raising."""

    def __init__(self, fmu: Path, name: str = "instance") -> None:
        md = read_model_description(str(fmu))
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.size = {v.name: int(np.prod([int(d.start) for d in v.dimensions]))
                     for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.slave = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(loggingOn=False, logMessage=self._log)

    def _log(self, env, status, category, message) -> None:
        self.messages.append((status, message.decode()))

    def raw(self, name: str, *args) -> int:
        return getattr(self.slave.dll, name)(ctypes.c_void_p(self.slave.component), *args)

    def get(self, name: str) -> np.ndarray:
        return np.array(self.slave.getFloat64([self.vr[name]], self.size[name]))

    def set(self, name: str, values) -> None:
        values = np.atleast_1d(np.asarray(values, dtype=float))
        self.slave.setFloat64([self.vr[name]], list(values))

    def init(self) -> None:
        self.slave.enterInitializationMode(startTime=0.0)
        self.slave.exitInitializationMode()


def vrs(*refs: int):
    return (ctypes.c_uint32 * len(refs))(*refs)


def test_a_state_saved_mid_run_and_restored_repeats_the_run_bit_for_bit(fmu_dir):
    plant = Instance3(fmu_dir / "AUVPlant-fmi3.fmu")
    plant.init()
    rng = np.random.default_rng(3)
    inputs = [rng.normal(scale=50.0, size=6) for _ in range(40)]
    t = 0.0
    for tau in inputs[:20]:
        plant.set("tau", tau)
        plant.slave.doStep(t, TS)
        t += TS
    state = plant.slave.getFMUState()
    blob = plant.slave.serializeFMUState(state)
    t_saved = t

    def rest() -> list[np.ndarray]:
        nonlocal t
        out = []
        for tau in inputs[20:]:
            plant.set("tau", tau)
            plant.slave.doStep(t, TS)
            t += TS
            out.append(np.concatenate([plant.get("r"), plant.get("quat"), plant.get("nu")]))
        return out

    first = rest()
    plant.slave.setFMUState(state)
    t = t_saved
    again = rest()
    restored = plant.slave.deserializeFMUState(blob)
    plant.slave.setFMUState(restored)
    t = t_saved
    from_bytes = rest()
    assert np.abs(first[-1][:3]).max() > 0.0
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert all(np.array_equal(a, b) for a, b in zip(first, from_bytes))
    plant.slave.freeFMUState(state)
    # a host that passes the state itself instead of its variable's address (fmusim
    # 0.0.39) gets it freed: then it is no state of the instance any more
    itself = ctypes.cast(restored, ctypes.POINTER(ctypes.c_void_p))
    assert plant.raw("fmi3FreeFMUState", itself) == FMI3_OK
    assert plant.raw("fmi3SetFMUState", restored) == FMI3_ERROR
    assert "is not a state of this instance" in plant.messages[-1][1]
    plant.slave.terminate()
    plant.slave.freeInstance()


def test_output_derivatives_of_the_actuator_are_those_of_fmi2(fmu_dir):
    act = Instance3(fmu_dir / "Actuator-fmi3.fmu")
    act.init()
    cmd = np.array([10.0, -20.0, 30.0, -40.0, 50.0, -60.0])
    act.set("cmd", cmd)
    act.slave.doStep(0.0, 0.1)
    tau = act.get("tau")
    d1 = np.array(_output_derivatives(act, "tau", 1))
    d2 = np.array(_output_derivatives(act, "tau", 2))
    np.testing.assert_allclose(d1, -2.0 * tau + cmd, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(d2, -2.0 * d1, rtol=1e-14, atol=1e-12)


def _output_derivatives(inst: Instance3, name: str, order: int) -> list[float]:
    n = inst.size[name]
    values = (ctypes.c_double * n)()
    orders = (ctypes.c_int32 * 1)(order)
    st = inst.raw("fmi3GetOutputDerivatives", vrs(inst.vr[name]), ctypes.c_size_t(1), orders,
                  values, ctypes.c_size_t(n))
    assert st == FMI3_OK, inst.messages
    return list(values)


def _get_float64(inst: Instance3, refs, n_values: int) -> int:
    values = (ctypes.c_double * max(n_values, 1))()
    return inst.raw("fmi3GetFloat64", vrs(*refs), ctypes.c_size_t(len(refs)), values,
                    ctypes.c_size_t(n_values))


def test_bad_calls_are_fmi3_errors_with_a_message_and_change_nothing(fmu_dir):
    plant = Instance3(fmu_dir / "AUVPlant-fmi3.fmu")
    step = plant.slave.dll.fmi3DoStep
    step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                     ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    flags = [ctypes.c_bool() for _ in range(3)]
    last = ctypes.c_double()

    def do_step(t: float, h: float) -> int:
        return step(ctypes.c_void_p(plant.slave.component), t, h, True, *(ctypes.byref(f) for f in flags),
                    ctypes.byref(last))

    assert do_step(0.0, TS) == FMI3_ERROR  # before initialization
    assert "fmi3DoStep: not allowed in state instantiated" in plant.messages[-1][1]
    assert "stepMode" in plant.messages[-1][1]
    plant.init()
    r0 = plant.get("r")
    cases = [
        ([999], 3, "value reference 999 is not a Float64 variable"),
        ([plant.vr["r"] + 1], 1, "is not a Float64 variable"),  # inside the array r
        ([plant.vr["r"]], 2, "nValues = 2, but the 1 variables given hold 3 values"),
        ([plant.vr["solver"]], 1, "is not a Float64 variable"),
    ]
    for refs, n, words in cases:
        before = len(plant.messages)
        assert _get_float64(plant, refs, n) == FMI3_ERROR
        assert plant.messages[before:] and words in plant.messages[-1][1], (words, plant.messages)
        assert plant.messages[-1][1].startswith("fmi3GetFloat64: ")
    values = (ctypes.c_double * 5)(*([7.0] * 5))
    assert plant.raw("fmi3SetFloat64", vrs(plant.vr["tau"]), ctypes.c_size_t(1), values,
                     ctypes.c_size_t(5)) == FMI3_ERROR
    assert "nValues = 5" in plant.messages[-1][1]
    assert plant.raw("fmi3SetFloat64", vrs(plant.vr["r"]), ctypes.c_size_t(1), values,
                     ctypes.c_size_t(3)) == FMI3_ERROR  # an output, after initialization
    assert "fmi3SetFloat64" in plant.messages[-1][1] and "fmi2" not in plant.messages[-1][1]
    f32 = (ctypes.c_float * 1)()
    assert plant.raw("fmi3GetFloat32", vrs(0), ctypes.c_size_t(1), f32,
                     ctypes.c_size_t(1)) == FMI3_ERROR
    assert plant.raw("fmi3EnterEventMode") == FMI3_ERROR
    assert "no Event Mode" in plant.messages[-1][1]
    assert do_step(1.0, TS) == FMI3_ERROR  # not the FMU's time
    assert "is not this FMU's time" in plant.messages[-1][1]
    assert np.array_equal(plant.get("r"), r0)
    assert do_step(0.0, TS) == FMI3_OK and last.value == TS
    assert not any(f.value for f in flags)
    time_value = (ctypes.c_double * 1)()
    md_time = next(v for v in plant.md.modelVariables if v.causality == "independent")
    assert plant.raw("fmi3GetFloat64", vrs(md_time.valueReference), ctypes.c_size_t(1),
                     time_value, ctypes.c_size_t(1)) == FMI3_OK
    assert time_value[0] == TS
    plant.slave.terminate()
    plant.slave.freeInstance()


def test_instantiation_refuses_event_mode_and_a_wrong_token_with_a_message(fmu_dir):
    fmu = fmu_dir / "Actuator-fmi3.fmu"
    md = read_model_description(str(fmu))
    folder = extract(str(fmu))
    for kwargs, token, words in (({"eventModeUsed": True}, md.guid, "no Event Mode"),
                                 ({}, "{not-this-one}", "instantiationToken")):
        messages = []
        slave = FMU3Slave(guid=token, unzipDirectory=folder,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
        with pytest.raises(Exception, match="Failed to instantiate"):
            slave.instantiate(logMessage=lambda env, st, cat, msg: messages.append(msg.decode()),
                              **kwargs)
        assert any(words in m for m in messages), messages
    # the host goes on: instantiate once more, properly
    ok = Instance3(fmu)
    ok.init()
    ok.slave.freeInstance()


def test_the_ssp_export_writes_fmi3_arrays_as_one_connector_and_reads_them_back(fmu_dir,
                                                                                tmp_path):
    import zipfile

    from lxml import etree

    from conftest import scenario
    from cosim.master import Execution
    from cosim.scenario import apply_overrides
    from cosim.ssp import export_ssp, load_ssp
    from cosim.ssp.format import NS, SSD_NAME

    sc = scenario(fmu_dir, FMI3_VERSIONS, stop=0.05)
    ssp = export_ssp(sc, tmp_path / "TEST3-fmi3.ssp")
    ssd = etree.fromstring(zipfile.ZipFile(ssp).read(SSD_NAME))
    plant = ssd.find(".//ssd:Component[@name='plant']", NS)
    connectors = [c.get("name") for c in plant.findall("ssd:Connectors/ssd:Connector", NS)]
    assert connectors == ["tau", "delta", "r", "quat", "nu"]
    connections = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                    c.get("endConnector")) for c in ssd.findall(".//ssd:Connection", NS)}
    assert len(connections) == 10  # TEST 3's ten port connections, one each
    assert ("plant", "r", "controller", "r") in connections
    back = load_ssp(ssp)
    ran = Execution(back.components, back.connections, back.settings, back.events).run()
    fmi2 = run(fmu_dir, stop=0.05)
    assert ran.names == fmi2.names and np.array_equal(ran.data, fmi2.data)


def test_the_linux_shim_exports_every_fmi3_function(fmu_dir, tmp_path):
    import re
    import shutil
    import subprocess
    import zipfile

    import fmpy

    if shutil.which("nm") is None:
        pytest.skip("needs nm")
    text = (Path(fmpy.__file__).parent / "c-code" / "fmi3FunctionTypes.h").read_text()
    declared = set(re.findall(r"\b(fmi3\w+)TYPE\b", text))
    with zipfile.ZipFile(fmu_dir / "AUVPlant-fmi3.fmu") as zf:
        (tmp_path / "AUVPlant.so").write_bytes(zf.read("binaries/x86_64-linux/AUVPlant.so"))
    out = subprocess.run(["nm", "-D", "--defined-only", str(tmp_path / "AUVPlant.so")],
                         capture_output=True, text=True, check=True).stdout
    assert declared <= set(re.findall(r" T (fmi3\w+)", out))


# -- the FMI 3.0 call sequence, function by function and state by state ------------------

STATES3 = ("instantiated", "initializationMode", "stepMode", "terminated", "error")
ALIVE3 = set(STATES3)
GET3 = {"initializationMode", "stepMode", "terminated", "error"}
SET3 = {"instantiated", "initializationMode", "stepMode"}
#: where FMI 3.0 co-simulation without Event Mode allows each function (these states)
ALLOWED3 = {
    "fmi3SetDebugLogging": ALIVE3, "fmi3EnterInitializationMode": {"instantiated"},
    "fmi3ExitInitializationMode": {"initializationMode"}, "fmi3Terminate": {"stepMode"},
    "fmi3Reset": ALIVE3, "fmi3GetFloat64": GET3, "fmi3SetFloat64": SET3, "fmi3GetInt32": GET3,
    "fmi3SetInt32": SET3, "fmi3GetString": GET3, "fmi3SetString": SET3,
    "fmi3GetFMUState": ALIVE3, "fmi3GetOutputDerivatives": {"stepMode", "terminated", "error"},
    "fmi3DoStep": {"stepMode"},
    # what these FMUs do not have in co-simulation (hasEventMode = false, no clocks, no
    # Configuration Mode, model exchange only in a model-exchange instance: the Actuator's
    # in tests/test_fmi3_model_exchange.py): refused in every state
    "fmi3EnterEventMode": set(), "fmi3EnterStepMode": set(), "fmi3EnterConfigurationMode": set(),
    "fmi3UpdateDiscreteStates": set(), "fmi3GetDirectionalDerivative": set(),
    "fmi3SetTime": set(), "fmi3GetNumberOfContinuousStates": set(),
}


class Raw3:
    """An FMI 3.0 FMU's binary called through ctypes with the raw statuses."""

    def __init__(self, fmu: Path) -> None:
        self.md = read_model_description(str(fmu))
        folder = Path(extract(str(fmu)))
        self.resources = str(folder / "resources") + "/"
        self.lib = ctypes.CDLL(str(folder / "binaries" / "x86_64-linux" /
                                   f"{self.md.coSimulation.modelIdentifier}.so"))
        self.messages: list[str] = []
        self._log = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
                                     ctypes.c_char_p)(
            lambda env, st, cat, msg: self.messages.append(msg.decode()))
        f = self.lib.fmi3InstantiateCoSimulation
        f.restype = ctypes.c_void_p
        f.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_bool,
                      ctypes.c_bool, ctypes.c_bool, ctypes.c_bool, ctypes.c_void_p,
                      ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self.lib.fmi3EnterInitializationMode.argtypes = [
            ctypes.c_void_p, ctypes.c_bool, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
            ctypes.c_double]
        self.lib.fmi3DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                        ctypes.c_bool] + [ctypes.c_void_p] * 4
        self.lib.fmi3SetTime.argtypes = [ctypes.c_void_p, ctypes.c_double]
        self.lib.fmi3FreeInstance.argtypes = [ctypes.c_void_p]
        vars_ = self.md.modelVariables
        self.out = next(v for v in vars_ if v.causality == "output")
        self.inp = next((v for v in vars_ if v.causality == "input"), None)
        self.bad = next(v for v in vars_ if v.causality == "parameter" and v.type == "Float64")

    def size(self, v) -> int:
        return int(np.prod([int(d.start) for d in v.dimensions]))

    def instance(self, state: str) -> int:
        c = self.lib.fmi3InstantiateCoSimulation(b"seq", self.md.guid.encode(),
                                                 self.resources.encode(), False, False, False,
                                                 False, None, 0, None, self._log, None)
        assert c, self.messages
        if state == "error":  # a parameter refused at initialization (NaN is never valid)
            self.set_float64(c, self.bad, float("nan"))
        if state != "instantiated":
            assert self.lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == 0
        if state in ("stepMode", "terminated", "error"):
            st = self.lib.fmi3ExitInitializationMode(ctypes.c_void_p(c))
            assert st == (FMI3_ERROR if state == "error" else FMI3_OK), self.messages[-3:]
        if state == "terminated":
            assert self.lib.fmi3Terminate(ctypes.c_void_p(c)) == FMI3_OK
        return c

    def set_float64(self, c: int, v, x: float) -> int:
        n = self.size(v)
        return self.lib.fmi3SetFloat64(ctypes.c_void_p(c), vrs(v.valueReference),
                                       ctypes.c_size_t(1), (ctypes.c_double * n)(*[x] * n),
                                       ctypes.c_size_t(n))

    def call(self, c: int, function: str) -> int:
        inst = ctypes.c_void_p(c)
        f = getattr(self.lib, function)
        zero = ctypes.c_size_t(0)
        none = vrs(0)
        buf = (ctypes.c_double * 64)()
        if function in ("fmi3ExitInitializationMode", "fmi3Terminate", "fmi3Reset",
                        "fmi3EnterEventMode", "fmi3EnterStepMode", "fmi3EnterConfigurationMode"):
            return f(inst)
        if function == "fmi3SetDebugLogging":
            return f(inst, ctypes.c_bool(False), zero, None)
        if function == "fmi3EnterInitializationMode":
            return f(inst, False, 0.0, 0.0, False, 0.0)
        if function == "fmi3GetFloat64":
            return f(inst, vrs(self.out.valueReference), ctypes.c_size_t(1), buf,
                     ctypes.c_size_t(self.size(self.out)))
        if function == "fmi3SetFloat64":
            target = self.inp or self.bad
            return f(inst, vrs(target.valueReference), ctypes.c_size_t(1), buf,
                     ctypes.c_size_t(self.size(target)))
        if function in ("fmi3GetInt32", "fmi3SetInt32", "fmi3GetString", "fmi3SetString"):
            return f(inst, none, zero, buf, zero)
        if function == "fmi3GetFMUState":
            state = ctypes.c_void_p()
            st = f(inst, ctypes.byref(state))
            if st == FMI3_OK:
                assert self.lib.fmi3FreeFMUState(inst, ctypes.byref(state)) == FMI3_OK
            return st
        if function == "fmi3GetOutputDerivatives":
            return f(inst, none, zero, (ctypes.c_int32 * 1)(1), buf, zero)
        if function == "fmi3DoStep":
            flags = [ctypes.c_bool() for _ in range(3)]
            last = ctypes.c_double()
            return f(inst, 0.0, TS, True, *(ctypes.addressof(x) for x in flags),
                     ctypes.addressof(last))
        if function == "fmi3UpdateDiscreteStates":
            flags = [ctypes.c_bool() for _ in range(5)]
            return f(inst, *(ctypes.byref(x) for x in flags), ctypes.byref(ctypes.c_double()))
        if function == "fmi3GetDirectionalDerivative":
            return f(inst, none, zero, none, zero, buf, zero, buf, zero)
        if function == "fmi3SetTime":
            return f(inst, 0.0)
        if function == "fmi3GetNumberOfContinuousStates":
            return f(inst, ctypes.byref(ctypes.c_size_t()))
        raise AssertionError(function)


#: an FMU without output derivatives (maxOutputDerivativeOrder = 0) refuses the call
SERVES_DERIVATIVES = {"Actuator", "Disturbance"}


@pytest.mark.parametrize("model", ["Actuator", "SMController"])
def test_every_fmi3_function_in_every_state_returns_what_fmi3_allows(fmu_dir, model):
    raw = Raw3(fmu_dir / f"{fmi3_name(model)}.fmu")
    wrong = []
    for function, allowed in ALLOWED3.items():
        for state in STATES3:
            c = raw.instance(state)
            before = len(raw.messages)
            got = raw.call(c, function)
            want = FMI3_OK if state in allowed else FMI3_ERROR
            if function == "fmi3GetOutputDerivatives" and model not in SERVES_DERIVATIVES:
                want = FMI3_ERROR
            if got != want:
                wrong.append((function, state, got, raw.messages[before:]))
            elif want == FMI3_ERROR and not any(function in m for m in raw.messages[before:]):
                wrong.append((function, state, "no message naming the call",
                              raw.messages[before:]))
            raw.lib.fmi3FreeInstance(ctypes.c_void_p(c))
    assert wrong == []
