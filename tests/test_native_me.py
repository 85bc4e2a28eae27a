"""Model exchange in the compiled loop (cosim/master/native/me.c): the
master's integrator and its event handling in C give the Python loop's
numbers bit for bit, its messages word for word, and keep the same rows on
a fault.

The FMUs are the C test FMUs of tests/cfmus: the actuator of eq. (18) as
model exchange in TEST 3 (CActuator, FMI 2.0; CActuator3, FMI 3.0), and the
bouncing balls (CBouncingBall, CBouncingBall3) with state events (the
floor, the ceiling), a time event (the kick), step events (the apex) and
a request to terminate.  A wrong rounding, a call in another order or a
located event one ulp away changes some recorded value.
"""
from __future__ import annotations

import numpy as np
import pytest

from cosim.master import CallCounter, Execution, SimulationError
from cosim.master.native import build
from cosim.master.native.me import layout_problem
from cosim.scenario import load_scenario

from conftest import SCENARIOS, scenario

ACTUATORS = ("CActuator", "CActuator3")
BALLS = ("CBouncingBall", "CBouncingBall3")


def outcome(sc, native: bool, counter: CallCounter | None = None):
    """``(the failure's message or None, the result)`` of the run."""
    ex = Execution(sc.components, sc.connections, sc.settings, sc.events, native=native)
    if counter is not None:
        ex.add_observer(counter)
    try:
        return None, ex.run()
    except SimulationError as exc:
        return str(exc), exc.result


def both(sc_of, counted: bool = False):
    """The run in the compiled loop and in the Python loop (a fresh
    scenario each); asserts which loop ran each."""
    counters = (CallCounter(), CallCounter()) if counted else (None, None)
    fast = outcome(sc_of(), True, counters[0])
    slow = outcome(sc_of(), False, counters[1])
    assert fast[1].stats["loop"] == "native", fast[1].stats["python_loop_reason"]
    assert slow[1].stats["loop"] == "python"
    return fast, slow, counters


def test_the_steppers_layout_is_that_of_me_c():
    assert layout_problem(build.library()) is None


# -- TEST 3 with the C actuator as model exchange ------------------------------------------------


def actuator(fmu_dir, name: str, integrator: str = "rk4", substeps: int = 1,
             extra: str = "", H: tuple[float, ...] = (-2.0,) * 6) -> str:
    return (f'[components.actuator]\nfmu = "{fmu_dir / (name + ".fmu")}"\n'
            f'interface = "model-exchange"\nintegrator = "{integrator}"\nsubsteps = {substeps}\n'
            f'parameters = {{ H = [{", ".join(map(repr, H))}] }}\n' + extra)


RECORD = ('[experiment]\nrecord = ["plant.r", "plant.nu", "plant.tau", "actuator.tau", '
          '"controller.cmd"]\n')
#: a bias on the actuator's command between communication points, and the
#: trajectory at a slower rate (the actuator is read at every step still)
EVENTS = ('[[events]]\ntime = 0.0101\nadd = { "actuator.cmd[2]" = -80.0 }\n'
          '[components.trajectory]\nrate = 2\n')


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("name,integrator,substeps,extra", [
    ("CActuator", "rk4", 1, ""), ("CActuator", "dopri5", 3, EVENTS),
    ("CActuator3", "rk4", 1, ""), ("CActuator3", "heun", 2, EVENTS)])
def test_test3_with_the_model_exchange_actuator_is_the_python_loops_bit_for_bit(
        fmu_dir, algorithm, name, integrator, substeps, extra):
    """TEST 3 for 0.05 s, every step recorded (the plant, the actuator's
    states, the command), and the FMU calls counted alike."""
    sc_of = lambda: scenario(fmu_dir, actuator(fmu_dir, name, integrator, substeps, extra) + RECORD,
                             stop=0.05, output_interval=2e-4, algorithm=algorithm)
    (f_err, fast), (s_err, slow), (cf, cs) = both(sc_of, counted=True)
    assert f_err is s_err is None
    assert fast.data.shape == slow.data.shape == (251, 1 + 3 + 6 + 6 + 6 + 6)
    assert np.array_equal(fast.data, slow.data)
    assert np.max(np.abs(np.diff(fast["actuator.tau[2]"]))) > 0  # the states move
    assert cf.by_function == cs.by_function and cf.count == cs.count > 0


@pytest.mark.parametrize("name", ACTUATORS)
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_an_fmu_error_in_the_middle_of_a_step_has_the_python_loops_message_and_rows(
        fmu_dir, name, algorithm):
    """A NaN command set at 0.02 s: the actuator's GetDerivatives refuses it
    at the first stage of the step from 0.02 s."""
    nan = '[[events]]\ntime = 0.02\nset = { "actuator.cmd[2]" = nan }\n'
    sc_of = lambda: scenario(fmu_dir, actuator(fmu_dir, name, extra=nan) + RECORD, stop=0.05,
                             output_interval=2e-4, algorithm=algorithm)
    (f_err, fast), (s_err, slow), _ = both(sc_of)
    function = "fmi3GetContinuousStateDerivatives" if name.endswith("3") else "fmi2GetDerivatives"
    assert f_err == s_err
    assert f"component actuator: {function} returned error at t = 0.02 s" in f_err
    assert "input cmd[2] = nan is not finite" in f_err  # the FMU's log
    assert fast.data.shape == slow.data.shape == (101, 28)
    assert np.array_equal(fast.data, slow.data)
    assert fast.stats["steps"] == slow.stats["steps"] == 100


@pytest.mark.parametrize("name", ACTUATORS)
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_non_finite_derivatives_stop_the_run_as_in_the_python_loop(fmu_dir, name, algorithm):
    """A pole at -1e300 rad/s: the stages' derivatives overflow in the first
    step from 0.02 s (the bias there makes tau[1] non-zero)."""
    bias = '[[events]]\ntime = 0.02\nadd = { "actuator.cmd[1]" = 1.0 }\n'
    sc_of = lambda: scenario(fmu_dir, actuator(fmu_dir, name, extra=bias,
                                               H=(-1e300,) + (-2.0,) * 5) + RECORD,
                             stop=0.05, output_interval=2e-4, algorithm=algorithm)
    (f_err, fast), (s_err, slow), _ = both(sc_of)
    assert f_err == s_err
    assert f_err.startswith("component actuator: states became non-finite at t = ")
    assert fast.data.shape == slow.data.shape and len(fast.data) >= 2
    assert np.array_equal(fast.data, slow.data)


# -- the bouncing balls: every kind of event --------------------------------------------------


def ball(fmu_dir, name: str, stop: float = 3.0, step: float = 0.01, integrator: str = "rk4",
         substeps: int = 1, **parameters):
    def sc_of():
        values = ", ".join(f"{k} = {float(v)!r}" for k, v in parameters.items())
        text = (f'[experiment]\nstop = {stop!r}\nstep = {step!r}\noutput_interval = {step!r}\n'
                f'record = ["ball.h", "ball.v", "ball.bounces", "ball.t_bounce", "ball.apex"]\n'
                f'[components.ball]\nfmu = "{fmu_dir / (name + ".fmu")}"\n'
                f'interface = "model-exchange"\nintegrator = "{integrator}"\n'
                f'substeps = {substeps}\nparameters = {{ {values} }}\n')
        return load_scenario(text=text)
    return sc_of


@pytest.mark.parametrize("name", BALLS)
@pytest.mark.parametrize("step,substeps,integrator,parameters", [
    (0.01, 1, "rk4", {}),  # eleven bounces, then rest: state events
    (0.05, 3, "dopri5", {"t_kick": 2.8, "v_kick": 4.0}),  # the kick: a time event off the grid
    (0.1, 2, "euler", {"t_kick": 1.2345, "v_kick": 12.0, "h_max": 100.0}),  # apexes: step events
])
def test_the_balls_events_are_the_python_loops_bit_for_bit(fmu_dir, name, step, substeps,
                                                          integrator, parameters):
    (f_err, fast), (s_err, slow), (cf, cs) = both(
        ball(fmu_dir, name, 4.5, step, integrator, substeps, **parameters), counted=True)
    assert f_err is s_err is None
    assert np.array_equal(fast.data, slow.data)
    assert fast["ball.bounces"][-1] >= 3  # state events located
    assert cf.by_function == cs.by_function
    if "t_kick" in parameters:
        assert np.max(fast["ball.apex"]) > 0.5  # a step event took an apex after the kick


@pytest.mark.parametrize("name", BALLS)
def test_the_fmus_request_to_terminate_ends_the_compiled_run_as_the_python_one(fmu_dir, name):
    """Kicked up at 12 m/s under a ceiling at 5 m: the FMU asks to
    terminate at the located instant; the run ends normally with the same
    reason and rows."""
    (f_err, fast), (s_err, slow), _ = both(
        ball(fmu_dir, name, t_kick=1.2345, v_kick=12.0, h_max=5.0))
    assert f_err is s_err is None
    assert fast.stats["terminated"] == slow.stats["terminated"]
    assert "component ball: the FMU requested termination at t = 1.7359761 s" in \
        fast.stats["terminated"]
    assert fast.data.shape == slow.data.shape == (174, 6)
    assert np.array_equal(fast.data, slow.data)


def test_a_chattering_model_stops_the_compiled_run_with_the_python_loops_message(fmu_dir):
    """e = 0.1 and no v_min: the bounces pile up at t = 0.552 s."""
    (f_err, fast), (s_err, slow), _ = both(
        ball(fmu_dir, "CBouncingBall", stop=1.0, e=0.1, v_min=0.0))
    assert f_err == s_err
    assert "component ball: more than 1000 events between t = 0.55" in f_err
    assert np.array_equal(fast.data, slow.data) and len(fast.data) == 56


# -- the benchmark's case ----------------------------------------------------------------------


def test_the_model_exchange_benchmark_times_a_scenarios_me_fmu_beside_its_cosimulation(
        fmu_dir, tmp_path):
    """Any scenario with a model-exchange component is a case: the C
    actuator's (both interfaces) runs three ways; the ball's (model exchange
    only) says why it has no co-simulation run."""
    from cosim.bench.model_exchange import run_me_benchmark

    actuator_case = tmp_path / "actuator.toml"
    actuator_case.write_text(f'extends = "{SCENARIOS / "TEST3.toml"}"\n'
                             + actuator(fmu_dir, "CActuator"))
    r = run_me_benchmark(actuator_case, stop=0.02, repeat=1)
    assert r["loops"] == {"compiled": "native", "co-simulation": "native", "python": "python"}
    assert r["steps"] == 100 and r["python_loop_reason"] is None
    assert r["compiled_over_cosimulation"] == r["loop_s"]["compiled"] / r["loop_s"]["co-simulation"]
    ball_case = tmp_path / "ball.toml"
    ball_case.write_text(f'[experiment]\nstop = 1.0\nstep = 0.01\n[components.ball]\n'
                         f'fmu = "{fmu_dir / "CBouncingBall.fmu"}"\ninterface = "model-exchange"\n')
    r = run_me_benchmark(ball_case, stop=0.5, repeat=1)
    assert set(r["loop_s"]) == {"compiled", "python"} and r["steps"] == 50
    assert "no co-simulation interface" in r["no_cosimulation_because"]


def test_a_benchmark_case_without_model_exchange_is_refused_before_the_work(capsys):
    from cosim.cli import main

    assert main(["benchmark", "--me-scenario", str(SCENARIOS / "TEST3.toml")]) == 2
    assert 'TEST3.toml: no component has interface = "model-exchange"' in capsys.readouterr().err
