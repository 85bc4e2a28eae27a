"""FMI 3.0 Float64 arrays in the compiled loop (cosim/master/native): each
fmi3Get/SetFloat64 carries its own nValues (an array counts all its
elements); whole arrays in order move straight from the value array, a part
of an array or elements out of order through the array the component keeps
for it, element by element, as the Python loop moves them.  So the same
numbers bit for bit, the same calls counted, the same message and rows on a
refused set."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.master import CallCounter, Execution, SimulationError
from cosim.master.native import ENV
from cosim.scenario import load_scenario
from fmus.fmi3 import fmi3_name

from conftest import scenario

FMI3_VERSIONS = "".join(f'[components.{c}]\nfmu = "{fmi3_name(m)}"\n' for c, m in (
    ("trajectory", "Trajectory"), ("disturbance", "Disturbance"), ("controller", "SMController"),
    ("actuator", "Actuator"), ("plant", "AUVPlant")))
RECORD = ('[experiment]\nrecord = ["plant.r", "plant.quat", "plant.nu", "plant.tau", '
          '"plant.delta", "actuator.tau", "controller.cmd", "controller.sigma", '
          '"trajectory.r_d", "trajectory.q_d"]\n')


def _test3(fmu_dir: Path, extra: str, algorithm: str):
    sc = scenario(fmu_dir, extra + RECORD, stop=0.05, output_interval=2e-4, algorithm=algorithm)
    return Execution(sc.components, sc.connections, sc.settings, sc.events).run()


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_test3_with_the_fmi3_versions_runs_compiled_as_python_and_fmi2_bit_for_bit(
        fmu_dir, monkeypatch, algorithm):
    """TEST 3 for 0.05 s, every step recorded (the plant's array outputs and
    inputs, the controller's cmd and sigma, the references): the FMI
    3.0 versions in the compiled loop give the rows of the Python loop and of
    the FMI 2.0 versions, all 251 of them, bit for bit."""
    fast = _test3(fmu_dir, FMI3_VERSIONS, algorithm)
    fmi2 = _test3(fmu_dir, "", algorithm)
    monkeypatch.setenv(ENV, "0")
    slow = _test3(fmu_dir, FMI3_VERSIONS, algorithm)
    assert fast.stats["loop"] == "native" and fast.stats["python_loop_reason"] is None
    assert slow.stats["loop"] == "python" and slow.stats["python_loop_reason"] == f"${ENV} = 0"
    assert fmi2.stats["loop"] == "native"
    assert fast.names == slow.names == fmi2.names
    assert fast.data.shape == (251, 1 + 3 + 4 + 6 + 6 + 6 + 6 + 6 + 6 + 3 + 4)
    assert np.array_equal(fast.data, slow.data)
    assert np.array_equal(fast.data, fmi2.data)
    assert np.max(np.abs(np.diff(fast["controller.cmd"], axis=0))) > 0  # it moved


# -- a third-party FMU with array ports: CArray3 (tests/cfmus/array_fmi3.c) ---------------

K_SRC = [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 3.0]]
K_DST = [[0.5, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, -2.0, 0.25]]
#: y = K u in each; dst.u takes src.y's elements crossed over and keeps u[2] as
#: set; src.u is dst.x whole.  src's outputs are read out of array order (y[3],
#: y[1] as connected, then y[2] and x recorded), dst's inputs are a part of u:
#: both through the arrays the component keeps
SYSTEM = f"""
[components.src]
fmu = "FMU"
parameters = {{ K = {K_SRC} }}
start = {{ u = [1.0, 2.0, 3.0] }}
[components.dst]
fmu = "FMU"
parameters = {{ K = {K_DST} }}
start = {{ "u[2]" = 7.0 }}
"""
CONNECTIONS = ["src.y[3] -> dst.u[1]", "src.y[1] -> dst.u[3]", "dst.x -> src.u"]
ARRAYS_RECORD = ["src.y", "src.x", "src.u", "dst.u", "dst.y", "dst.x"]


def _arrays(fmu: Path, algorithm: str, native: bool, events: str = "",
            connections: list[str] = CONNECTIONS, record: list[str] = ARRAYS_RECORD,
            dst: str = "") -> Execution:
    """The system of two CArray3 (``dst``: more of dst's table)."""
    head = (f"connections = {connections!r}\n[experiment]\nstop = 1.0\nstep = 0.1\n"
            f"output_interval = 0.1\nrecord = {record!r}\nalgorithm = {algorithm!r}\n")
    sc = load_scenario(text=head + SYSTEM.replace("FMU", str(fmu)) + dst + events)
    return Execution(sc.components, sc.connections, sc.settings, sc.events, native=native)


@pytest.fixture(scope="module")
def carray3(fmu_dir) -> Path:
    return fmu_dir / "CArray3.fmu"


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_a_third_party_fmi3_fmu_with_array_ports_runs_compiled_bit_for_bit(carray3, algorithm):
    """Two CArray3 in a loop through their arrays, 10 steps of 0.1 s: the
    compiled loop's rows are the Python loop's, bit for bit, and the same
    calls by FMI function are counted; dst.u[2] keeps the 7 it was given
    while u[1] and u[3] follow src.y crossed over (a part of an array,
    written whole every step)."""
    runs, counts = {}, {}
    for native in (True, False):
        ex = _arrays(carray3, algorithm, native)
        counter = ex.add_observer(CallCounter())
        runs[native] = ex.run()
        counts[native] = counter.by_function
    fast, slow = runs[True], runs[False]
    assert fast.stats["loop"] == "native" and fast.stats["python_loop_reason"] is None
    assert slow.stats["loop"] == "python"
    assert fast.data.shape == (11, 1 + 6 * 3)
    assert np.array_equal(fast.data, slow.data)
    assert counts[True] == counts[False]
    assert set(counts[True]) == {"fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep"}
    assert np.all(fast["dst.u"][:, 1] == 7.0)
    assert np.array_equal(fast["dst.u"][:, [0, 2]], fast["src.y"][:, [2, 0]])
    assert np.array_equal(fast["src.u"], fast["dst.x"])  # the value array, in place
    assert np.allclose(fast["dst.y"], fast["dst.u"] @ np.array(K_DST).T, rtol=0, atol=1e-12)
    assert np.max(np.abs(fast["src.x"][-1])) > 1.0  # the loop moved


#: a refused set in the middle of the run, by the compiled loop's op (dst
#: declared without feedthrough, so that the event's value is written in the
#: step): NaN into u[2] of dst, written with u[1] and u[3] through its array,
#: or into u[1] of a dst.u written whole in place; and by the evaluation of
#: the feedthrough dst that the event starts between two chunks, in Python
#: (whose message names the component's time, which the compiled loop keeps)
NO_FEEDTHROUGH = "feedthrough = false\n"
REFUSED = {"staged": (CONNECTIONS, "u[2]", NO_FEEDTHROUGH),
           "in-place": (["src.y -> dst.u", "dst.x -> src.u"], "u[1]", NO_FEEDTHROUGH),
           "between-steps": (CONNECTIONS, "u[2]", "")}


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("where", list(REFUSED))
def test_a_refused_set_gives_the_same_message_and_rows_in_either_loop(carray3, algorithm,
                                                                      where):
    """CArray3 refuses a non-finite u (fmi3Error, nothing set): the run
    stops at 0.5 s with the Python loop's message, naming the component,
    fmi3SetFloat64, the time and the FMU's reason, and keeps the same 6
    rows."""
    connections, var, dst = REFUSED[where]
    comp = "dst"
    events = f'[[events]]\ntime = 0.5\nset = {{ "{comp}.{var}" = nan }}\n'
    errors = {}
    for native in (True, False):
        with pytest.raises(SimulationError) as err:
            _arrays(carray3, algorithm, native, events, connections,
                    ["src.y", "src.x", "dst.u", "dst.x"], dst).run()
        errors[native] = err.value
    fast, slow = errors[True], errors[False]
    assert fast.result.stats["loop"] == "native" and slow.result.stats["loop"] == "python"
    assert str(fast) == str(slow)
    assert str(fast).startswith(f"component {comp}: fmi3SetFloat64 returned error at t = 0.5 s\n"
                                f"  FMU log:")
    assert f"fmi3SetFloat64: {var} = nan is not finite; nothing was set" in str(fast)
    assert fast.result.stats["steps"] == slow.result.stats["steps"] == 5
    assert len(fast.result.t) == 6
    assert np.array_equal(fast.result.data, slow.result.data)


def test_values_of_other_types_keep_the_python_loop_and_say_so(carray3):
    """An Int32 output into an Int32 input: the compiled loop moves Float64
    only, so the run takes the Python loop and names the component."""
    res = _arrays(carray3, "jacobi", True, connections=["src.count -> dst.k"],
                  record=["dst.count"]).run()
    assert res.stats["loop"] == "python"
    assert res.stats["python_loop_reason"] == ("component src exchanges values other than "
                                               "Float64 (FMI 2.0: Real)")
    assert np.array_equal(res["dst.count"], 2 * np.arange(11))  # k = src's steps, + dst's
