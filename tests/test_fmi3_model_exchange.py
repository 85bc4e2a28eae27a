"""AUVPlant-fmi3 and Actuator-fmi3 as FMI 3.0 model exchange: one model
description declares both interfaces, the states as the arrays r, quat, nu
(tau) and their derivatives as Float64 arrays pointing at them; the
derivatives are the right-hand sides the co-simulation solvers integrate;
TEST 3 with both integrated by this master's dopri5 is the FMI 2.0
co-simulation run to round-off; an FMU state of a model-exchange instance
restores the run bit for bit; every call in every state of FMI 3.0 model
exchange returns what the standard allows (a refused one an fmi3Error with
a logged message); the FMUs without continuous states refuse model
exchange with a message."""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Model
from fmpy.validation import validate_fmu

from conftest import run
from fmus.fmi3 import fmi3_name
from test_fmi3_fmus import FMI3_ERROR, FMI3_OK, Raw3, vrs
from test_model_exchange_export import NOMINALS, rhs_of

#: the model-exchange FMUs, their states as FMI 3.0 arrays and their inputs
STATES = {"AUVPlant": ["r", "quat", "nu"], "Actuator": ["tau"]}
INPUTS = {"AUVPlant": ["tau", "delta"], "Actuator": ["cmd"]}
TS = 2e-4
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "TEST3-fmi3-ME.toml"


def fmu3(fmu_dir: Path, model: str) -> Path:
    return fmu_dir / f"{fmi3_name(model)}.fmu"


# -- the model description ---------------------------------------------------------------

@pytest.mark.parametrize("model", list(STATES))
def test_the_fmi3_model_exchange_fmus_pass_fmpy_validation(fmu_dir, model):
    md = read_model_description(str(fmu3(fmu_dir, model)))
    assert md.modelExchange is not None and md.coSimulation is not None
    assert validate_fmu(str(fmu3(fmu_dir, model))) == []


@pytest.mark.parametrize("model", list(STATES))
def test_states_are_the_arrays_and_each_derivative_array_points_at_its_state(fmu_dir, model):
    md = read_model_description(str(fmu3(fmu_dir, model)))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == model
    assert md.modelExchange.needsCompletedIntegratorStep is False
    by_name = {v.name: v for v in md.modelVariables}
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in STATES[model]]
    for name in STATES[model]:
        state, der = by_name[name], by_name[f"der({name})"]
        assert der.derivative is state and der.type == "Float64"
        assert [d.start for d in der.dimensions] == [d.start for d in state.dimensions]
        assert float(state.nominal) == NOMINALS[model][0]
    assert md.eventIndicators == [] and md.numberOfEventIndicators == 0
    initial = {u.variable.name for u in md.initialUnknowns}
    assert {f"der({s})" for s in STATES[model]} <= initial


# -- instances ---------------------------------------------------------------------------

class Model3:
    """An FMI 3.0 model-exchange instance through fmpy's FMU3Model, its log kept."""

    def __init__(self, fmu: Path) -> None:
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.size = {v.name: int(np.prod([int(d.start) for d in v.dimensions]))
                     for v in self.md.modelVariables}
        self.messages: list[str] = []
        self.fmu = FMU3Model(guid=self.md.guid, unzipDirectory=extract(str(fmu)),
                             modelIdentifier=self.md.modelExchange.modelIdentifier,
                             instanceName="me3")
        self.fmu.instantiate(logMessage=lambda env, st, cat, msg:
                             self.messages.append(msg.decode()))
        self.nx = self.fmu.getNumberOfContinuousStates()

    def start(self) -> None:
        """Initialized, in Continuous-Time Mode at t = 0."""
        self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        assert self.fmu.updateDiscreteStates()[0] is False  # no discrete states
        self.fmu.enterContinuousTimeMode()

    def _call(self, function, n: int, values: np.ndarray | None = None) -> np.ndarray:
        out = np.zeros(n) if values is None else np.ascontiguousarray(values, dtype=float)
        function(out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), n)
        return out

    def states(self) -> np.ndarray:
        return self._call(self.fmu.getContinuousStates, self.nx)

    def set_states(self, x: np.ndarray) -> None:
        self._call(self.fmu.setContinuousStates, self.nx, x)

    def derivatives(self) -> np.ndarray:
        return self._call(self.fmu.getContinuousStateDerivatives, self.nx)

    def nominals(self) -> np.ndarray:
        return self._call(self.fmu.getNominalsOfContinuousStates, self.nx)

    def set(self, name: str, values) -> None:
        self.fmu.setFloat64([self.vr[name]], list(np.atleast_1d(values).astype(float)))

    def get(self, name: str) -> np.ndarray:
        return np.array(self.fmu.getFloat64([self.vr[name]], self.size[name]))

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.mark.parametrize("model", list(STATES))
def test_the_derivatives_are_the_right_hand_side_the_cosimulation_solvers_integrate(
        fmu_dir, model, rng):
    from conftest import random_quat

    m = Model3(fmu3(fmu_dir, model))
    m.start()
    assert m.nx == sum(m.size[s] for s in STATES[model])
    assert np.array_equal(m.nominals(), NOMINALS[model])
    u = rng.normal(scale=40.0, size=sum(m.size[i] for i in INPUTS[model]))
    at = 0
    for name in INPUTS[model]:
        m.set(name, u[at:at + m.size[name]])
        at += m.size[name]
    for t in (0.0, 0.37):
        y = rng.normal(scale=0.5, size=m.nx)
        if model == "AUVPlant":
            y[3:7] = random_quat(rng)
        m.fmu.setTime(t)
        m.set_states(y)
        assert np.array_equal(m.states(), y)
        dx = m.derivatives()
        assert np.array_equal(dx, rhs_of(model, y, u, t)), model
        # the derivative arrays hold the same numbers
        got = np.concatenate([m.get(f"der({s})") for s in STATES[model]])
        assert np.array_equal(got, dx)
    m.free()


def test_fmus_without_continuous_states_refuse_model_exchange_with_a_message(fmu_dir):
    for model in ("SMController", "Trajectory", "Disturbance"):
        md = read_model_description(str(fmu3(fmu_dir, model)))
        assert md.modelExchange is None
        raw = Raw3(fmu3(fmu_dir, model))
        f = raw.lib.fmi3InstantiateModelExchange
        f.restype = ctypes.c_void_p
        f.argtypes = [ctypes.c_char_p] * 3 + [ctypes.c_bool] * 2 + [ctypes.c_void_p] * 2
        assert f(b"me", md.guid.encode(), raw.resources.encode(), False, False, None,
                 raw._log) is None
        assert "is for co-simulation only" in raw.messages[-1], model
        assert "fmi3InstantiateCoSimulation" in raw.messages[-1]


# -- TEST 3 in this master ---------------------------------------------------------------

def test_test3_with_the_fmi3_model_exchange_plant_and_actuator_equals_fmi2_cosimulation(
        fmu_dir):
    """The master's dopri5 at the paper's step over fmi3GetContinuousStateDerivatives,
    against the FMI 2.0 co-simulation FMUs' own dopri5: the same trajectory to round-off."""
    from cosim.master import Execution
    from cosim.scenario import apply_overrides, load_scenario

    stop = 0.1
    cs = run(fmu_dir, stop=stop)
    sc = apply_overrides(load_scenario(EXAMPLE, fmu_dir=fmu_dir), {"experiment.stop": stop})
    assert {c.name: (Path(c.fmu).name, c.interface, c.integrator) for c in sc.components
            if c.name in ("plant", "actuator")} == {
        "plant": ("AUVPlant-fmi3.fmu", "model-exchange", "dopri5"),
        "actuator": ("Actuator-fmi3.fmu", "model-exchange", "dopri5")}
    me = Execution(sc.components, sc.connections, sc.settings, sc.events).run()
    assert me.names == cs.names and me.data.shape == cs.data.shape
    cols = [i for i, n in enumerate(cs.names) if n.startswith(("plant.", "actuator."))]
    r = [cs.names.index(f"plant.r[{i}]") for i in range(1, 4)]
    assert len(cols) == 19 and np.abs(cs.data[-1, r]).max() > 1e-5  # the vehicle moved
    assert np.abs(me.data[:, cols] - cs.data[:, cols]).max() <= 1e-14


# -- FMU state ---------------------------------------------------------------------------

def test_an_fmu_state_of_a_model_exchange_instance_restores_the_run_bit_for_bit(fmu_dir, rng):
    """Explicit Euler by the host over the FMU's states (read back from the
    FMU each step), a state saved in the middle: restored, and deserialized,
    the rest of the run repeats bit for bit."""
    m = Model3(fmu3(fmu_dir, "AUVPlant"))
    m.start()
    inputs = [rng.normal(scale=50.0, size=6) for _ in range(40)]
    t = 0.0

    def steps(taus) -> list[np.ndarray]:
        nonlocal t
        out = []
        for tau in taus:
            m.set("tau", tau)
            x = m.states() + TS * m.derivatives()
            t += TS
            m.fmu.setTime(t)
            m.set_states(x)
            assert m.fmu.completedIntegratorStep() == (False, False)
            out.append(np.concatenate([m.states(), m.derivatives()]))
        return out

    steps(inputs[:20])
    state = m.fmu.getFMUState()
    blob = m.fmu.serializeFMUState(state)
    saved = t
    first = steps(inputs[20:])
    m.fmu.setFMUState(state)
    t = saved
    again = steps(inputs[20:])
    m.fmu.setFMUState(m.fmu.deserializeFMUState(blob))
    t = saved
    from_bytes = steps(inputs[20:])
    assert np.abs(first[-1][:3]).max() > 0.0 and not np.array_equal(first[0], first[-1])
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert all(np.array_equal(a, b) for a, b in zip(first, from_bytes))
    m.fmu.freeFMUState(state)
    m.free()


# -- the FMI 3.0 model-exchange call sequence ----------------------------------------------

STATES3 = ("instantiated", "initializationMode", "eventMode", "continuousTimeMode",
           "terminated", "error")
ALIVE3 = set(STATES3)
EVALUATE = {"initializationMode", "eventMode", "continuousTimeMode", "terminated"}
#: where FMI 3.0 model exchange allows each function (FMI 3.0 section 3.2, as the
#: Reference FMUs' fmi3Functions.c; no Instantiated or Error for the getters, as in
#: co-simulation); the calls of co-simulation are refused in every state
ALLOWED3 = {
    "fmi3EnterInitializationMode": {"instantiated"},
    "fmi3ExitInitializationMode": {"initializationMode"},
    "fmi3EnterEventMode": {"continuousTimeMode"},
    "fmi3UpdateDiscreteStates": {"eventMode"},
    "fmi3EnterContinuousTimeMode": {"eventMode"},
    "fmi3CompletedIntegratorStep": {"continuousTimeMode"},
    "fmi3SetTime": {"eventMode", "continuousTimeMode"},
    "fmi3SetContinuousStates": {"continuousTimeMode"},
    "fmi3GetContinuousStateDerivatives": EVALUATE,
    "fmi3GetContinuousStates": EVALUATE,
    "fmi3GetNominalsOfContinuousStates": EVALUATE,
    "fmi3GetEventIndicators": EVALUATE,
    "fmi3GetNumberOfContinuousStates": ALIVE3,
    "fmi3GetNumberOfEventIndicators": ALIVE3,
    "fmi3Terminate": {"eventMode", "continuousTimeMode"},
    "fmi3Reset": ALIVE3,
    "fmi3GetFMUState": ALIVE3,
    "fmi3GetFloat64": {"initializationMode", "eventMode", "continuousTimeMode", "terminated",
                       "error"},
    "fmi3SetFloat64": {"instantiated", "initializationMode", "eventMode", "continuousTimeMode"},
    "fmi3DoStep": set(), "fmi3EnterStepMode": set(), "fmi3GetOutputDerivatives": set(),
}


class RawME3(Raw3):
    """The binary of an FMI 3.0 FMU, instantiated for model exchange, raw statuses."""

    def __init__(self, fmu: Path) -> None:
        super().__init__(fmu)
        f = self.lib.fmi3InstantiateModelExchange
        f.restype = ctypes.c_void_p
        f.argtypes = [ctypes.c_char_p] * 3 + [ctypes.c_bool] * 2 + [ctypes.c_void_p] * 2
        self.lib.fmi3CompletedIntegratorStep.argtypes = [ctypes.c_void_p, ctypes.c_bool,
                                                         ctypes.c_void_p, ctypes.c_void_p]
        self.nx = sum(int(np.prod([int(d.start) for d in d_.variable.dimensions]))
                      for d_ in self.md.derivatives)

    def instance(self, state: str) -> int:
        lib = self.lib
        c = lib.fmi3InstantiateModelExchange(b"seq", self.md.guid.encode(),
                                             self.resources.encode(), False, False, None,
                                             self._log)
        assert c, self.messages
        if state == "error":  # a parameter refused at initialization (NaN is never valid)
            self.set_float64(c, self.bad, float("nan"))
        if state != "instantiated":
            assert lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == FMI3_OK
        if state in ("eventMode", "continuousTimeMode", "terminated", "error"):
            st = lib.fmi3ExitInitializationMode(ctypes.c_void_p(c))
            assert st == (FMI3_ERROR if state == "error" else FMI3_OK), self.messages[-3:]
        if state in ("continuousTimeMode", "terminated"):
            assert lib.fmi3EnterContinuousTimeMode(ctypes.c_void_p(c)) == FMI3_OK
        if state == "terminated":
            assert lib.fmi3Terminate(ctypes.c_void_p(c)) == FMI3_OK
        return c

    def call(self, c: int, function: str) -> int:
        inst = ctypes.c_void_p(c)
        f = getattr(self.lib, function)
        buf = (ctypes.c_double * 64)()
        nx = ctypes.c_size_t(self.nx)
        if function in ("fmi3EnterContinuousTimeMode",):
            return f(inst)
        if function == "fmi3CompletedIntegratorStep":
            flags = [ctypes.c_bool() for _ in range(2)]
            return f(inst, True, *(ctypes.addressof(x) for x in flags))
        if function in ("fmi3SetContinuousStates", "fmi3GetContinuousStateDerivatives",
                        "fmi3GetContinuousStates", "fmi3GetNominalsOfContinuousStates"):
            return f(inst, buf, nx)
        if function == "fmi3GetEventIndicators":
            return f(inst, buf, ctypes.c_size_t(0))
        if function == "fmi3GetNumberOfEventIndicators":
            return f(inst, ctypes.byref(ctypes.c_size_t()))
        return super().call(c, function)


def test_every_fmi3_model_exchange_call_in_every_state_returns_what_fmi3_allows(fmu_dir):
    raw = RawME3(fmu3(fmu_dir, "Actuator"))
    wrong = []
    for function, allowed in ALLOWED3.items():
        for state in STATES3:
            c = raw.instance(state)
            before = len(raw.messages)
            got = raw.call(c, function)
            want = FMI3_OK if state in allowed else FMI3_ERROR
            if got != want:
                wrong.append((function, state, got, raw.messages[before:]))
            elif want == FMI3_ERROR and not any(m.startswith(function + ": ")
                                                for m in raw.messages[before:]):
                wrong.append((function, state, "no message naming the call",
                              raw.messages[before:]))
            raw.lib.fmi3FreeInstance(ctypes.c_void_p(c))
    assert wrong == []


def test_a_refused_model_exchange_call_says_why_and_changes_nothing(fmu_dir):
    raw = RawME3(fmu3(fmu_dir, "Actuator"))
    c = raw.instance("continuousTimeMode")
    inst = ctypes.c_void_p(c)
    x = (ctypes.c_double * 6)(1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert raw.lib.fmi3SetContinuousStates(inst, x, ctypes.c_size_t(6)) == FMI3_OK
    assert raw.lib.fmi3SetContinuousStates(inst, (ctypes.c_double * 7)(),
                                           ctypes.c_size_t(7)) == FMI3_ERROR
    assert raw.messages[-1].startswith("fmi3SetContinuousStates: nx = 7, but this FMU has 6 "
                                       "continuous states")
    assert raw.lib.fmi3UpdateDiscreteStates(inst, *[None] * 6) == FMI3_ERROR
    assert "not allowed in state continuousTimeMode (FMI 3.0 model exchange allows it in: " \
           "eventMode)" in raw.messages[-1]
    assert raw.call(c, "fmi3DoStep") == FMI3_ERROR
    assert raw.messages[-1].startswith("fmi3DoStep: not a call of FMI 3.0 model exchange")
    back = (ctypes.c_double * 6)()
    assert raw.lib.fmi3GetContinuousStates(inst, back, ctypes.c_size_t(6)) == FMI3_OK
    assert list(back) == list(x)
    raw.lib.fmi3FreeInstance(inst)
    # a co-simulation instance of the same FMU refuses the calls of model exchange
    c = Raw3.instance(raw, "stepMode")
    assert raw.lib.fmi3GetContinuousStates(ctypes.c_void_p(c), back, ctypes.c_size_t(6)) \
        == FMI3_ERROR
    assert raw.messages[-1].startswith("fmi3GetContinuousStates: not a call of FMI 3.0 "
                                       "co-simulation (this instance was instantiated for "
                                       "co-simulation)")
    raw.lib.fmi3FreeInstance(ctypes.c_void_p(c))
