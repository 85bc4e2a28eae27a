"""The master's parts as a user extends them: the one-call API, observers and
the call hook, and algorithms that plan multi-rate phases."""
import re

import numpy as np
import pytest

import cosim
from cosim.master import (Algorithm, CallCounter, Execution, Jacobi, Manipulator, Observer,
                          SimulationError)
from cosim.master.algorithm import Op
from cosim.system.structure import SystemStructureError

from conftest import SCENARIOS, scenario


def _execution(fmu_dir, extra="", **sets):
    sc = scenario(fmu_dir, extra, **sets)
    return Execution(sc.components, sc.connections, sc.settings, sc.events)


def test_simulate_runs_a_scenario_file_with_overrides_and_returns_names_and_units(fmu_dir):
    base = cosim.simulate(SCENARIOS / "TEST3.toml", fmu_dir=fmu_dir, stop=0.2)
    tuned = cosim.simulate(SCENARIOS / "TEST3.toml", {"controller.a": 1500.0}, fmu_dir=fmu_dir,
                           stop=0.2)
    assert base.names[0] == "time" and base.t[-1] == pytest.approx(0.2, abs=1e-12)
    assert base.unit("plant.r[1]") == "m" and base.unit("actuator.tau[4]") == "N.m"
    assert base["plant.r"].shape == (len(base.t), 3)
    # the gain reaches the controller: the command's magnitude is a + b at the first samples
    assert np.max(np.abs(base["controller.cmd"][1])) == pytest.approx(1200.0 + 1000.0)
    assert np.max(np.abs(tuned["controller.cmd"][1])) == pytest.approx(1500.0 + 1000.0)


def test_simulate_reports_a_fault_with_what_was_computed(fmu_dir):
    with pytest.raises(SimulationError) as err:
        cosim.simulate(SCENARIOS / "TEST3.toml", {"plant.solver": "euler", "controller.a": 1e12,
                                                  "controller.b": 1.0},
                       fmu_dir=fmu_dir, stop=1.0, step=0.05, output_interval=0.05)
    # the rows are every recorded step before the one that went non-finite
    t_fail = float(re.search(r"at t = (\S+) s", str(err.value)).group(1))
    data = err.value.result.data
    assert t_fail == pytest.approx(0.35, abs=1e-12)
    assert data[:, 0] == pytest.approx(np.arange(7) * 0.05, abs=1e-12)  # 0 .. t_fail - step
    assert np.isfinite(data).all() and err.value.result.stats["steps"] == 6


class Log(Observer):
    def __init__(self):
        self.events = []

    def started(self, ex, t):
        self.events.append(("started", t))

    def step_complete(self, k, t):
        self.events.append((k, t))

    def ended(self, ex, steps, failure):
        self.events.append(("ended", steps, failure))


def test_an_observer_sees_the_start_every_step_and_the_end(fmu_dir):
    ex = _execution(fmu_dir, stop=0.01)
    log = ex.add_observer(Log())
    ex.run()
    h = 2e-4
    assert log.events[0] == ("started", 0.0)
    assert log.events[-1] == ("ended", 50, None)
    steps = log.events[1:-1]
    assert [k for k, _ in steps] == list(range(1, 51))
    assert max(abs(t - k * h) for k, t in steps) < 1e-15


def test_call_counter_sees_every_fmu_call_of_a_step(fmu_dir):
    """TEST 3 with Jacobi: 5 steps, 4 gets (the outputs of the components
    without feedthrough), 3 sets (actuator, plant; the trajectory and the
    disturbance have no inputs) and the controller's set + get: 13 a step,
    as the benchmark reports."""
    counts = []
    for stop in (0.01, 0.02):
        ex = _execution(fmu_dir, stop=stop)
        counter = ex.add_observer(CallCounter())
        ex.run()
        counts.append((counter.count, dict(counter.by_function)))
    (c1, f1), (c2, f2) = counts
    assert c2 - c1 == 13 * 50
    assert f2["fmi2DoStep"] - f1["fmi2DoStep"] == 5 * 50


def test_an_observer_that_raises_a_component_error_stops_the_run_with_its_results(fmu_dir):
    class Stop(Observer):
        def step_complete(self, k, t):
            if k == 20:
                from cosim.fmi import ComponentError
                raise ComponentError("stopped by the observer")

    ex = _execution(fmu_dir, stop=0.01, output_interval=2e-4)
    ex.add_observer(Stop())
    with pytest.raises(SimulationError, match="stopped by the observer") as err:
        ex.run()
    assert err.value.result.data.shape[0] == 21  # t0 and the 20 completed steps


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_multi_rate_phases_repeat_with_the_period_of_the_rates(fmu_dir, algorithm):
    """Rates 2 (controller) and 3 (trajectory): the plan has lcm = 6 phases;
    the controller's command changes only at its samples, every 2nd step."""
    extra = "[components.controller]\nrate = 2\n[components.trajectory]\nrate = 3\n"
    ex = _execution(fmu_dir, extra, stop=0.012, output_interval=2e-4, algorithm=algorithm)
    assert ex.algorithm.period == 6
    res = ex.run()

    def changed(signal):
        x = res[signal]
        return [k for k in range(1, len(x)) if np.any(x[k] != x[k - 1])]

    cmd = changed("controller.cmd")
    assert cmd and all(k % 2 == 0 for k in cmd)
    # outputs that move every sample move at each of the component's samples, and only then
    assert changed("controller.sigma") == list(range(2, 61, 2))
    assert changed("trajectory.r_d") == list(range(3, 61, 3))
    assert len(ex.algorithm._actions) == 6


def test_fmu_logging_survives_another_user_of_fmpys_logger_proxy(fmu_dir, tmp_path):
    """fmpy's native logger proxy keeps one logger per process; when another
    fmpy user installs its own and lets it be freed, an FMU's log call went
    to freed memory (a segfault inside fmi2ExitInitializationMode when the
    controller refused a parameter).  Run in a child: a crash must fail the
    test, not the session."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import ctypes, gc
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.logging import addLoggerProxy
        from cosim.master import SimulationError
        from conftest import run
        for _ in range(3):
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(lambda *a: None)
            addLoggerProxy(ctypes.byref(cb))
            del cb
            gc.collect()
            try:
                run({str(fmu_dir)!r}, "[components.controller.parameters]\\na = 900.0\\n",
                    stop=0.01)
            except SimulationError as exc:
                assert "a = 900" in str(exc), str(exc)
            else:
                raise AssertionError("the refused parameter was accepted")
        print("ok")
    """)
    tests = str(SCENARIOS.parent / "tests")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tests, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-2000:]


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_an_unconnected_input_is_recorded_at_its_start_value_then_as_an_event_sets_it(
        fmu_dir, native):
    """The plant without the disturbance: nothing drives delta, which holds
    its start values (delta[2] = 5 N, delta[3] = 3 N from the scenario, the
    FMU's 0 for the others); an event sets delta[3] = 7 N from 0.004 s on.
    The rows show those values (the row at 0.004 s is taken before the step
    the event acts on), and up to the event the run is bit-identical to the
    one without it: the master wrote the start value into delta[3], not 0."""
    def run(events=""):
        extra = ('[components.plant.start]\n"delta[2]" = 5.0\n"delta[3]" = 3.0\n'
                 '[experiment]\nrecord = ["plant.delta", "plant.nu"]\n' + events)
        sc = scenario(fmu_dir, extra, stop=0.01, output_interval=2e-4)
        conns = [c for c in sc.connections if not c.startswith("disturbance")]
        res = Execution(sc.components, conns, sc.settings, sc.events, native=native).run()
        assert res.stats["loop"] == ("native" if native else "python")
        return res

    held = run()
    assert np.array_equal(held["plant.delta"], np.tile([0.0, 5.0, 3.0, 0.0, 0.0, 0.0], (51, 1)))
    res = run('[[events]]\ntime = 0.004\nset = { "plant.delta[3]" = 7.0 }\n')
    before = res.t <= 0.004 + 1e-12
    assert before.sum() == 21
    assert np.array_equal(res.data[before], held.data[before])
    assert np.all(res["plant.delta"][~before] == [0.0, 5.0, 7.0, 0.0, 0.0, 0.0])
    assert np.max(np.abs(res["plant.nu"][-1] - held["plant.nu"][-1])) > 1e-4


def test_recording_a_parameter_is_refused_naming_what_is_recorded(fmu_dir):
    from cosim.system import SystemStructureError

    with pytest.raises(SystemStructureError,
                       match=r"controller.a is a parameter; inputs and outputs are recorded"):
        _execution(fmu_dir, '[experiment]\nrecord = ["controller.a"]\n', stop=0.01)


class CountsOnly(Observer):
    """Counts the calls by wrapping them, and says that counting is all it
    does: a capability, not a known type."""

    watches_calls = "count"

    def __init__(self):
        self.by_function = {}

    def wrap_call(self, component, function, call):
        def counted(*args):
            self.by_function[function] = self.by_function.get(function, 0) + 1
            return call(*args)
        return counted

    def calls_made(self, by_function, seconds):
        for f, n in by_function.items():
            self.by_function[f] = self.by_function.get(f, 0) + n


def test_an_observer_that_only_counts_the_calls_is_served_by_the_compiled_loop(fmu_dir):
    """Its own class, not CallCounter: the compiled loop runs and reports the
    calls it makes, by FMI function, as many as the Python loop wraps (TEST 3
    under Jacobi: 13 a step after the initialization's)."""
    counts = {}
    for native in (True, False):
        sc = scenario(fmu_dir, stop=0.02)
        ex = Execution.from_scenario(sc, native=native)
        ob = ex.add_observer(CountsOnly())
        res = ex.run()
        assert res.stats["loop"] == ("native" if native else "python")
        counts[native] = ob.by_function
    assert counts[True] == counts[False]
    assert set(counts[True]) == {"fmi2SetReal", "fmi2GetReal", "fmi2DoStep"}
    assert sum(counts[True].values()) - sum(_counted(fmu_dir, 0.01).values()) == 13 * 50


def _counted(fmu_dir, stop):
    ex = _execution(fmu_dir, stop=stop)
    ob = ex.add_observer(CountsOnly())
    ex.run()
    return ob.by_function


class PushAt(Manipulator):
    """Adds ``bias`` to the plant's ``tau[1]`` from ``time`` on (what an
    ``add`` event does), through the manipulator interface."""

    def __init__(self, ex, time, bias):
        self.slot, self.time, self.bias = ex.slots["plant"], time, bias

    def inputs(self):
        return [("plant", "tau[1]")]

    @property
    def next_time(self):
        return self.time

    def apply(self, t):
        self.slot.override_add[self.slot.in_names.index("tau[1]")] = self.bias
        self.time = float("inf")
        return True, self.slot.ft


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_a_manipulator_acts_between_steps_as_the_timed_event_it_mimics(fmu_dir, native):
    """A manipulator of a test's own gives the run of the scenario's ``add``
    event bit for bit, in either loop, and the push moves the vehicle."""
    event = '[[events]]\ntime = 0.0101\nadd = { "plant.tau[1]" = 30.0 }\n'
    sc = scenario(fmu_dir, event, stop=0.03, output_interval=2e-4)
    ref = Execution.from_scenario(sc, native=native).run()
    sc = scenario(fmu_dir, stop=0.03, output_interval=2e-4)
    ex = Execution.from_scenario(sc, native=native)
    ex.add_manipulator(PushAt(ex, 0.0101, 30.0))
    res = ex.run()
    plain = Execution.from_scenario(sc, native=native).run()
    assert res.stats["loop"] == ("native" if native else "python")
    assert np.array_equal(res.data, ref.data)
    assert not np.array_equal(res["plant.nu"], plain["plant.nu"])


def test_a_manipulator_of_an_input_outside_the_exchange_is_refused_by_name(fmu_dir):
    ex = _execution(fmu_dir, stop=0.01)
    push = PushAt(ex, 0.005, 1.0)
    push.inputs = lambda: [("plant", "tau[9]")]
    with pytest.raises(SystemStructureError,
                       match=r"manipulator PushAt: plant.tau\[9\] is not an input in the "
                             r"exchange; connect it, or set it by an event"):
        ex.add_manipulator(push)
    ex.close()


def test_an_algorithm_is_its_program_alone(fmu_dir):
    """A subclass without ``program`` cannot be made: the step has no other
    definition to fall back on."""
    class NoProgram(Algorithm):
        name = "none"

    ex = _execution(fmu_dir, stop=0.01)
    with pytest.raises(TypeError, match="abstract method program"):
        NoProgram(list(ex.slots.values()), ex.ft_order, ex.loops, ex.settings)
    ex.close()


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_an_action_neither_loop_makes_is_refused_by_name(fmu_dir, native):
    """A misspelt kind in a program stops the run before its first step, in
    either loop, naming the action and the component."""
    class Misspelt(Jacobi):
        def program(self, p):
            return [Op("wirte", self.slots[0])] + super().program(p)

    sc = scenario(fmu_dir, stop=0.01)
    ex = Execution.from_scenario(sc, native=native)
    ex.algorithm = Misspelt(list(ex.slots.values()), ex.ft_order, ex.loops, ex.settings)
    where = "has no op in the compiled loop" if native else "is not one the Python loop makes"
    with pytest.raises(ValueError, match=f"action 'wirte' of trajectory {where}"):
        ex.run()
