"""AUVPlant and Actuator as FMI 2.0 model exchange: one model description
declares both interfaces; the states, their nominal values and their
derivatives, which are the right-hand sides the co-simulation solvers
integrate (bit for bit, compiled or in Python); the model-exchange call
sequence (standard section 3.2.3) through the binary fmpy loads; the FMU
state in the middle of a run; and TEST 3 with both integrated by this
master's dopri5, against the co-simulation FMUs."""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from conftest import run
from fmus.slave import PortSlave
from plant.dynamics import actuator_rhs, plant_rhs
from plant.parameters import ActuatorParameters, VehicleParameters
from test_fmi_sequence import ERROR, OK, Ports, Raw

ME, CS = 0, 1
STATE_NAMES = {"AUVPlant": [f"r[{i}]" for i in range(1, 4)] + [f"quat[{i}]" for i in range(1, 5)]
               + [f"nu[{i}]" for i in range(1, 7)],
               "Actuator": [f"tau[{i}]" for i in range(1, 7)]}
INPUTS = {"AUVPlant": [f"{p}[{i}]" for p in ("tau", "delta") for i in range(1, 7)],
          "Actuator": [f"cmd[{i}]" for i in range(1, 7)]}
NOMINALS = {"AUVPlant": [1.0] * 13, "Actuator": [100.0] * 6}
#: the paper's macro step
TS = 2e-4
#: TEST 3 with the plant and the actuator as model exchange, integrated by the master's dopri5
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "TEST3-ME.toml"


def rhs_of(name: str, y: np.ndarray, u: np.ndarray, t: float) -> np.ndarray:
    """What the co-simulation FMU's stepper integrates at ``(t, y)``, inputs ``u``."""
    out = np.zeros(len(y))
    if name == "AUVPlant":
        plant_rhs(t, y, u, VehicleParameters().packed(), out)
    else:
        actuator_rhs(t, y, u, ActuatorParameters().packed(), out)
    return out


def doubles(values) -> ctypes.Array:
    return (ctypes.c_double * len(values))(*values)


class RawME(Raw):
    """The table's raw binary, instantiated for model exchange."""

    def __init__(self, ports: Ports) -> None:
        super().__init__(ports)
        self.lib.fmi2SetTime.argtypes = [ctypes.c_void_p, ctypes.c_double]
        md = read_model_description(str(ports.unzipped / "modelDescription.xml"))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.nx = md.numberOfContinuousStates

    def instantiate(self, kind: int = ME) -> ctypes.c_void_p:
        c = self.lib.fmi2Instantiate(b"me", kind, self.p.guid.encode(),
                                     self.p.resources.encode(), ctypes.byref(self.cb), 0, 0)
        assert c, self.messages
        return ctypes.c_void_p(c)

    def into(self, state: str, kind: int = ME) -> ctypes.c_void_p:
        f, c = self.lib, self.instantiate(kind)
        if state == "instantiated":
            return c
        if state == "error":
            assert self.set_real(c, self.p.bad, self.p.bad_value) == OK
        assert f.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
        assert f.fmi2EnterInitializationMode(c) == OK
        if state == "initializationMode":
            return c
        assert f.fmi2ExitInitializationMode(c) == (ERROR if state == "error" else OK)
        if state in ("continuousTimeMode", "terminated"):
            assert f.fmi2EnterContinuousTimeMode(c) == OK
        if state == "terminated":
            assert f.fmi2Terminate(c) == OK
        return c

    def set_states(self, c, y) -> int:
        return self.lib.fmi2SetContinuousStates(c, doubles(y), ctypes.c_size_t(len(y)))

    def get(self, c, function: str, n: int) -> tuple[int, np.ndarray]:
        out = (ctypes.c_double * max(n, 1))()
        st = getattr(self.lib, function)(c, out, ctypes.c_size_t(n))
        return st, np.array(out[:n])

    def set_inputs(self, c, u) -> int:
        vrs = [self.vr[n] for n in INPUTS[self.p.name]]
        return self.lib.fmi2SetReal(c, (ctypes.c_uint * len(vrs))(*vrs), ctypes.c_size_t(len(vrs)),
                                    doubles(u))


@pytest.fixture(scope="module")
def me_fmus(fmu_dir) -> dict[str, RawME]:
    return {name: RawME(Ports(fmu_dir / f"{name}.fmu")) for name in STATE_NAMES}


@pytest.fixture(scope="module")
def bare_fmus(fmu_dir) -> dict[str, RawME]:
    """Extracted without their model description, as fmpy's ``simulate_fmu``
    extracts an FMU.  Module-scoped: fmpy's logger proxy calls the logger
    registered last, which must outlive every instance that logs."""
    bare = {name: RawME(Ports(fmu_dir / f"{name}.fmu")) for name in ("AUVPlant", "Trajectory")}
    for r in bare.values():
        (r.p.unzipped / "modelDescription.xml").unlink()
    return bare


# -- the model description ---------------------------------------------------------------

@pytest.mark.parametrize("name", list(STATE_NAMES))
def test_one_model_description_declares_both_interfaces_states_nominals_and_no_events(
        fmu_dir, name):
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == name
    assert not md.modelExchange.needsCompletedIntegratorStep
    assert md.modelExchange.canGetAndSetFMUstate and md.modelExchange.canSerializeFMUstate
    assert md.numberOfEventIndicators == 0
    states = [d.variable.derivative for d in md.derivatives]
    assert [s.name for s in states] == STATE_NAMES[name]
    assert [d.variable.name for d in md.derivatives] == [f"der({n})" for n in STATE_NAMES[name]]
    assert [float(s.nominal) for s in states] == NOMINALS[name]
    assert all(s.causality == "output" and s.initial == "exact" for s in states)
    unknowns = {u.variable.name for u in md.initialUnknowns}
    assert {d.variable.name for d in md.derivatives} <= unknowns
    assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []


def test_derivative_dependencies_are_those_of_the_equations(fmu_dir):
    """(5)-(9): ``r_dot`` on ``q, nu1``, ``q_dot`` on ``q, nu2``; (10): ``nu_dot``
    on ``q, nu`` and all of ``tau, delta`` (through ``M^-1``); (18):
    ``tau_dot[i]`` on ``tau[i], cmd[i]`` alone."""
    deps = {}
    for name in STATE_NAMES:
        md = read_model_description(str(fmu_dir / f"{name}.fmu"))
        deps.update({d.variable.name: {v.name for v in d.dependencies} for d in md.derivatives})
    quat = {f"quat[{i}]" for i in range(1, 5)}
    nu = [f"nu[{i}]" for i in range(1, 7)]
    assert deps["der(r[2])"] == quat | set(nu[:3])
    assert deps["der(quat[1])"] == quat | set(nu[3:])
    assert deps["der(nu[5])"] == quat | set(nu) | set(INPUTS["AUVPlant"])
    assert deps["der(tau[4])"] == {"tau[4]", "cmd[4]"}


@pytest.mark.parametrize("name", ["SMController", "Trajectory", "Disturbance"])
def test_the_components_without_states_stay_cosimulation_only(fmu_dir, name):
    assert read_model_description(str(fmu_dir / f"{name}.fmu")).modelExchange is None


# -- the derivatives ---------------------------------------------------------------------

class CountedReads:
    """Counts the Python slaves' computations of ``der(x)``."""

    def __init__(self, monkeypatch) -> None:
        self.calls = 0
        original = PortSlave._compute_state_derivatives

        def counted(slave):
            self.calls += 1
            return original(slave)

        monkeypatch.setattr(PortSlave, "_compute_state_derivatives", counted)


@pytest.mark.parametrize("fast", ["1", "0"])
@pytest.mark.parametrize("name", list(STATE_NAMES))
def test_derivatives_are_the_right_hand_side_the_cosimulation_solvers_integrate(
        me_fmus, monkeypatch, rng, name, fast):
    """At random states, inputs and times, bit for bit, the compiled kernel
    (no Python call) and the Python slave alike; the states and nominals
    read back as set and declared."""
    monkeypatch.setenv("AUV_FMU_FAST", fast)
    counted = CountedReads(monkeypatch)
    r = me_fmus[name]
    c = r.into("continuousTimeMode")
    for k in range(5):
        y = rng.normal(size=r.nx)
        if name == "AUVPlant":
            y[3:7] /= np.linalg.norm(y[3:7])
        u = rng.normal(size=len(INPUTS[name])) * 100.0
        t = float(rng.uniform(0.0, 20.0))
        assert r.lib.fmi2SetTime(c, t) == OK
        assert r.set_states(c, y) == OK and r.set_inputs(c, u) == OK
        st, dx = r.get(c, "fmi2GetDerivatives", r.nx)
        assert st == OK
        assert np.array_equal(dx, rhs_of(name, y, u, t)), k
        assert np.array_equal(r.get(c, "fmi2GetContinuousStates", r.nx)[1], y)
    assert counted.calls == (0 if fast == "1" else 5)
    assert r.get(c, "fmi2GetNominalsOfContinuousStates", r.nx)[1].tolist() == NOMINALS[name]
    r.lib.fmi2FreeInstance(c)


def test_a_non_finite_input_makes_get_derivatives_an_error_naming_it(me_fmus):
    r = me_fmus["AUVPlant"]
    c = r.into("continuousTimeMode")
    u = np.zeros(12)
    u[7] = np.nan
    assert r.set_inputs(c, u) == OK
    r.messages.clear()
    assert r.get(c, "fmi2GetDerivatives", 13)[0] == ERROR
    assert any("input delta[2] = nan is not finite" in m for m in r.messages), r.messages
    u[7] = 1.0
    assert r.set_inputs(c, u) == OK
    assert r.get(c, "fmi2GetDerivatives", 13)[0] == OK  # refused, not broken
    r.lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("name", ["AUVPlant", "Trajectory"])
def test_without_a_model_description_the_slave_says_whether_it_is_model_exchange(bare_fmus,
                                                                                   name):
    """fmpy's ``simulate_fmu`` extracts only ``binaries/`` and ``resources/``:
    the shim then asks the slave whether it has continuous states."""
    r = bare_fmus[name]
    c = r.lib.fmi2Instantiate(b"me", ME, r.p.guid.encode(), r.p.resources.encode(),
                              ctypes.byref(r.cb), 0, 0)
    if name == "AUVPlant":
        assert c and r.lib.fmi2FreeInstance(ctypes.c_void_p(c)) is None
    else:
        assert not c and "for co-simulation only (it has no continuous states)" in r.messages[-1]


def test_wrong_sizes_and_the_other_interfaces_calls_are_refused_with_a_message(me_fmus):
    r = me_fmus["Actuator"]
    c = r.into("continuousTimeMode")
    r.messages.clear()
    assert r.get(c, "fmi2GetDerivatives", 13)[0] == ERROR
    assert "nx = 13, but this FMU has 6 continuous states" in r.messages[-1]
    assert r.lib.fmi2DoStep(c, ctypes.c_double(0.0), ctypes.c_double(TS), 1) == ERROR
    assert r.messages[-1].startswith("fmi2DoStep: not a call of FMI 2.0 model exchange")
    assert r.get(c, "fmi2GetEventIndicators", 1)[0] == ERROR
    assert r.get(c, "fmi2GetEventIndicators", 0)[0] == OK
    r.lib.fmi2FreeInstance(c)
    cs = r.into("stepComplete", CS)
    assert r.lib.fmi2SetTime(cs, 0.0) == ERROR
    assert r.messages[-1].startswith("fmi2SetTime: not a call of FMI 2.0 co-simulation")
    assert r.get(cs, "fmi2GetDerivatives", 6)[0] == ERROR
    r.lib.fmi2FreeInstance(cs)


#: FMI 2.0 model exchange, section 3.2.3: where each call is allowed
MODES = {"eventMode", "continuousTimeMode"}
ME_ALLOWED = {
    "fmi2SetTime": MODES,
    "fmi2SetContinuousStates": {"continuousTimeMode"},
    "fmi2EnterEventMode": MODES,
    "fmi2NewDiscreteStates": {"eventMode"},
    "fmi2EnterContinuousTimeMode": {"eventMode"},
    "fmi2CompletedIntegratorStep": {"continuousTimeMode"},
    "fmi2GetEventIndicators": {"initializationMode", "terminated", "error"} | MODES,
    "fmi2GetContinuousStates": {"initializationMode", "terminated", "error"} | MODES,
    "fmi2GetDerivatives": {"terminated"} | MODES,  # error too, where the slave then refuses
    "fmi2GetNominalsOfContinuousStates": {"instantiated", "terminated", "error"} | MODES,
    "fmi2SetReal": {"instantiated", "initializationMode"} | MODES,
    "fmi2SetInteger": {"instantiated", "initializationMode", "eventMode"},
    "fmi2Terminate": MODES,
    "fmi2DoStep": set(),
}
ME_STATES = ("instantiated", "initializationMode", "eventMode", "continuousTimeMode",
             "terminated", "error")


def _me_call(r: RawME, function: str, state: str) -> int:
    f, c = r.lib, r.into(state)
    n = r.nx
    flag = ctypes.c_int()
    info = ctypes.create_string_buffer(64)  # an fmi2EventInfo (32 bytes)
    calls = {
        "fmi2SetTime": lambda: f.fmi2SetTime(c, 0.0),
        "fmi2SetContinuousStates": lambda: r.set_states(c, [1.0] + [0.0] * (n - 1)),
        "fmi2EnterEventMode": lambda: f.fmi2EnterEventMode(c),
        "fmi2NewDiscreteStates": lambda: f.fmi2NewDiscreteStates(c, info),
        "fmi2EnterContinuousTimeMode": lambda: f.fmi2EnterContinuousTimeMode(c),
        "fmi2CompletedIntegratorStep": lambda: f.fmi2CompletedIntegratorStep(
            c, 1, ctypes.byref(flag), ctypes.byref(flag)),
        "fmi2GetEventIndicators": lambda: r.get(c, function, 0)[0],
        "fmi2GetContinuousStates": lambda: r.get(c, function, n)[0],
        "fmi2GetDerivatives": lambda: r.get(c, function, n)[0],
        "fmi2GetNominalsOfContinuousStates": lambda: r.get(c, function, n)[0],
        "fmi2SetReal": lambda: r.set_inputs(c, [0.5] * len(INPUTS[r.p.name])),
        "fmi2SetInteger": lambda: f.fmi2SetInteger(c, (ctypes.c_uint * 1)(), ctypes.c_size_t(0),
                                                   None),
        "fmi2Terminate": lambda: f.fmi2Terminate(c),
        "fmi2DoStep": lambda: f.fmi2DoStep(c, ctypes.c_double(0.0), ctypes.c_double(TS), 1),
    }
    try:
        return calls[function]()
    finally:
        f.fmi2FreeInstance(c)


@pytest.mark.parametrize("name", list(STATE_NAMES))
def test_every_model_exchange_call_in_every_state_returns_what_fmi2_allows(me_fmus, name):
    r = me_fmus[name]
    got = {(fn, s): _me_call(r, fn, s) for fn in ME_ALLOWED for s in ME_STATES}
    want = {(fn, s): OK if s in ME_ALLOWED[fn] else ERROR for fn, s in got}
    want[("fmi2GetDerivatives", "error")] = ERROR  # allowed, but the instance cannot compute
    assert {k: v for k, v in got.items() if v != want[k]} == {}
    assert sum(v == OK for v in got.values()) == 35


def fmpy_cvode_error(fmu: Path, rtol: float) -> float:
    """fmpy's own model-exchange simulation (``simulate_fmu``, which extracts
    no model description, and CVode) of the Actuator with ``cmd`` held:
    its largest error against ``tau(t) = e^(H t) (tau0 + cmd/H) - cmd/H``,
    relative to ``max(100, |tau|)`` (100 N, the states' nominal value, which
    scales CVode's absolute tolerance)."""
    import fmpy

    H = np.array([-2.0, -0.5, -3.0, -1.0, -7.5, -0.25])
    cmd = np.array([300.0, -100.0, 50.0, 200.0, -400.0, 12.5])
    tau0 = np.array([0.0, 150.0, -200.0, 25.0, 1000.0, -300.0])
    start = {**{f"H[{i}]": H[i - 1] for i in range(1, 7)},
             **{f"cmd[{i}]": cmd[i - 1] for i in range(1, 7)},
             **{f"tau[{i}]": tau0[i - 1] for i in range(1, 7)}}
    names = STATE_NAMES["Actuator"]
    result = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode",
                               relative_tolerance=rtol, stop_time=2.0, output_interval=0.01,
                               start_values=start, output=names)
    tau = np.column_stack([result[n] for n in names])
    exact = np.exp(np.outer(result["time"], H)) * (tau0 + cmd / H) - cmd / H
    return float((np.abs(tau - exact) / np.maximum(NOMINALS["Actuator"][0], np.abs(exact))).max())


def test_fmpy_integrates_the_model_exchange_actuator_to_its_tolerance(fmu_dir):
    coarse = fmpy_cvode_error(fmu_dir / "Actuator.fmu", 1e-6)
    fine = fmpy_cvode_error(fmu_dir / "Actuator.fmu", 1e-10)
    assert coarse < 1e-4 and fine < 1e-7  # over 2 s the global error grows to tens of rtol
    assert fine < coarse / 100  # follows the tolerance, which a wrong right-hand side would not


# -- FMU state ---------------------------------------------------------------------------

def _euler(r: RawME, c, y: np.ndarray, u: np.ndarray, t: float, n: int) -> np.ndarray:
    """``n`` explicit Euler steps of ``TS`` through the FMU's derivatives."""
    assert r.set_inputs(c, u) == OK
    for k in range(n):
        assert r.lib.fmi2SetTime(c, t + k * TS) == OK and r.set_states(c, y) == OK
        st, dx = r.get(c, "fmi2GetDerivatives", r.nx)
        assert st == OK
        y = y + TS * dx
        assert r.lib.fmi2CompletedIntegratorStep(c, 1, ctypes.byref(ctypes.c_int()),
                                                 ctypes.byref(ctypes.c_int())) == OK
    return y


def test_a_state_saved_in_continuous_time_mode_restores_bit_identically(me_fmus, rng):
    """Saved mid-run (and serialized and read back), restored after the run
    went on with other inputs: the same steps give the same states, bit
    for bit, and the instance is back in continuous-time mode."""
    r = me_fmus["AUVPlant"]
    c = r.into("continuousTimeMode")
    u1, u2 = rng.normal(size=12) * 50.0, rng.normal(size=12) * 50.0
    y = _euler(r, c, r.get(c, "fmi2GetContinuousStates", 13)[1], u1, 0.0, 20)
    assert r.set_states(c, y) == OK
    saved = r.get_state(c)
    st, copy = r.deserialize(c, r.serialize(c, saved))
    assert st == OK
    first = _euler(r, c, y, u2, 20 * TS, 30)
    _euler(r, c, first, u1, 50 * TS, 10)  # somewhere else
    assert r.lib.fmi2EnterEventMode(c) == OK
    for state in (saved, copy):
        assert r.lib.fmi2SetFMUstate(c, state) == OK
        y0 = r.get(c, "fmi2GetContinuousStates", 13)[1]
        assert np.array_equal(y0, y)
        assert np.array_equal(_euler(r, c, y0, u2, 20 * TS, 30), first)  # CT mode: allowed
    r.lib.fmi2FreeInstance(c)


def test_a_cosimulation_state_is_refused_by_a_model_exchange_instance(me_fmus):
    r = me_fmus["Actuator"]
    cs = r.into("stepComplete", CS)
    blob = r.serialize(cs, r.get_state(cs))
    r.lib.fmi2FreeInstance(cs)
    c = r.into("eventMode")
    st, _ = r.deserialize(c, blob)
    assert st == ERROR and "the state is of a co-simulation instance" in r.messages[-1]
    r.lib.fmi2FreeInstance(c)


# -- TEST 3 in this master ---------------------------------------------------------------

def test_test3_with_the_model_exchange_plant_and_actuator_equals_cosimulation(fmu_dir):
    """The master's dopri5 at the paper's step over the derivatives of the
    model-exchange FMUs, against their co-simulation solvers (dopri5, one
    step per communication step): the same trajectory to round-off."""
    from cosim.master import Execution
    from cosim.scenario import apply_overrides, load_scenario

    stop = 0.1
    cs = run(fmu_dir, stop=stop)
    sc = apply_overrides(load_scenario(EXAMPLE, fmu_dir=fmu_dir), {"experiment.stop": stop})
    assert {c.name: (c.interface, c.integrator) for c in sc.components
            if c.name in ("plant", "actuator")} == {"plant": ("model-exchange", "dopri5"),
                                                   "actuator": ("model-exchange", "dopri5")}
    me = Execution(sc.components, sc.connections, sc.settings, sc.events).run()
    assert me.stats["python_loop_reason"] is None  # integrated in the compiled loop (me.c)
    assert me.names == cs.names
    cols = [i for i, n in enumerate(cs.names) if n.startswith(("plant.", "actuator."))]
    r = [cs.names.index(f"plant.r[{i}]") for i in range(1, 4)]
    assert len(cols) == 19 and np.abs(cs.data[-1, r]).max() > 1e-5  # the vehicle moved
    assert np.abs(me.data[:, cols] - cs.data[:, cols]).max() <= 1e-14


def test_the_fmusim_comparison_ends_cleanly_without_fmusim(tmp_path, capsys):
    """``python -m cosim.bench.integrators`` needs a built fmusim, which a
    clone does not have: without one it says so and writes nothing."""
    from cosim.bench import integrators

    out = tmp_path / "integrators.json"
    assert integrators.main(["--tools", str(tmp_path), "--json", str(out)]) == 0
    assert "skipped" in capsys.readouterr().out and not out.exists()
