"""The co-simulation master with third-party FMUs it has no other test for:
an FMI 3.0 model-exchange actuator stepped by the master's integrator, and
algebraic loops of direct-feedthrough gains (y = k u + c, FMI 2.0 CS)."""

import numpy as np
import pytest

from cosim.fmi.component import FMI3ModelExchange
from cosim.master import Execution, SimulationError
from cosim.system import AlgebraicLoopError
from cosim.scenario import load_scenario

from conftest import SCENARIOS, run, scenario


# -- FMI 3.0 model exchange --------------------------------------------------------


def test_fmi3_model_exchange_actuator_swaps_in(fmu_dir):
    """CActuator3 as model exchange, stepped by the master's dopri5, against
    the pythonfmu Actuator (dopri5 too).  As for the other swaps: over 0.3 s
    no switching instant of the 2-SM law moves, so the runs differ by
    rounding at most (measured: not at all); 1e-9 N on tau and 1e-12 on the
    vehicle state would catch a wrong port, sign, state or derivative at
    once."""
    extra = (f'[components.actuator]\nfmu = "{fmu_dir / "CActuator3.fmu"}"\n'
             'interface = "model-exchange"\nintegrator = "dopri5"\n')
    sc = scenario(fmu_dir, extra, stop=0.3, output_interval=2e-4)
    execution = Execution(sc.components, sc.connections, sc.settings)
    assert type(execution.comps["actuator"]) is FMI3ModelExchange
    res = execution.run()
    base = run(fmu_dir, stop=0.3, output_interval=2e-4)
    assert np.array_equal(res.t, base.t) and len(res.t) == 1501
    assert np.max(np.abs(res["actuator.tau"] - base["actuator.tau"])) < 1e-9
    assert np.max(np.abs(res["plant.r"] - base["plant.r"])) < 1e-12
    assert np.max(np.abs(res["plant.nu"] - base["plant.nu"])) < 1e-12
    assert np.max(np.abs(base["actuator.tau"][-1])) > 10.0  # the actuator did work


def test_fmi3_model_exchange_fault_names_the_fmi3_function_time_and_input(fmu_dir, tmp_path):
    extra = (f'[components.actuator]\nfmu = "{fmu_dir / "CActuator3.fmu"}"\n'
             'interface = "model-exchange"\nintegrator = "dopri5"\n'
             '[[events]]\ntime = 0.01\nset = { "actuator.cmd[4]" = nan }\n')
    with pytest.raises(SimulationError) as err:
        run(fmu_dir, extra, stop=0.1, output_interval=2e-4, out_dir=tmp_path)
    msg = str(err.value)
    assert "input cmd[4] = nan is not finite" in msg  # the FMU's own message, from its log
    assert len(err.value.result.t) == 51 and err.value.result.t[-1] == pytest.approx(0.01)
    assert ("component actuator: fmi3GetContinuousStateDerivatives returned error at "
            "t = 0.01 s") in msg


# -- algebraic loops ------------------------------------------------------------------


def gain_ring(fmu_dir, k1: float, c1: float, k2: float, c2: float, loops: str = "iterate",
              tolerance: float = 1e-10, max_iterations: int = 50) -> Execution:
    """Two gains in a ring, g1.y -> g2.u and g2.y -> g1.u: an algebraic loop."""
    text = f"""
connections = ["g1.y -> g2.u", "g2.y -> g1.u"]

[experiment]
stop = 0.01
step = 0.001
algebraic_loops = "{loops}"
loop_tolerance = {tolerance!r}
loop_max_iterations = {max_iterations}
record = ["g1.y", "g2.y"]

[components.g1]
fmu = "{fmu_dir / 'CGain.fmu'}"
parameters = {{ k = {k1!r}, c = {c1!r} }}

[components.g2]
fmu = "{fmu_dir / 'CGain.fmu'}"
parameters = {{ k = {k2!r}, c = {c2!r} }}
"""
    sc = load_scenario(text=text)
    return Execution(sc.components, sc.connections, sc.settings)


def test_gain_ring_is_refused_as_an_algebraic_loop_naming_both_outputs(fmu_dir):
    with pytest.raises(AlgebraicLoopError, match=r'algebraic_loops = "iterate"') as err:
        gain_ring(fmu_dir, 0.5, 1.0, -0.8, 2.0, loops="error")
    assert [sorted(loop) for loop in err.value.loops] == [["g1.y", "g2.y"]]
    assert "g1.y -> g2.y -> g1.y" in str(err.value)


@pytest.mark.parametrize("tolerance", [1e-4, 1e-12])
def test_contracting_gain_ring_is_solved_to_its_fixed_point(fmu_dir, tolerance):
    """y1 = k1 y2 + c1, y2 = k2 y1 + c2 with k1 k2 = -0.4: the fixed point is
    y1* = (c1 + k1 c2) / (1 - k1 k2) = 10/7, y2* = k2 y1* + c2 = 6/7.  A
    Gauss-Seidel sweep multiplies the error by rho = k1 k2, so once a sweep
    moves the outputs by at most tol (1 + max |y|), the master's stopping
    rule, the error left is at most |rho| / (1 - |rho|) times that."""
    k1, c1, k2, c2 = 0.5, 1.0, -0.8, 2.0
    rho = k1 * k2
    y1_star = (c1 + k1 * c2) / (1 - k1 * k2)
    y2_star = k2 * y1_star + c2
    res = gain_ring(fmu_dir, k1, c1, k2, c2, tolerance=tolerance).run()
    assert len(res.t) == 11
    bound = abs(rho) / (1 - abs(rho)) * tolerance * (1 + max(abs(y1_star), abs(y2_star)))
    bound += 4 * np.finfo(float).eps * max(abs(y1_star), abs(y2_star))  # rounding
    assert np.max(np.abs(res["g1.y"] - y1_star)) <= bound
    assert np.max(np.abs(res["g2.y"] - y2_star)) <= bound
    # the outputs satisfy both gain equations, not only the closed form
    assert np.max(np.abs(res["g1.y"] - (k1 * res["g2.y"] + c1))) <= 2 * bound


def test_loose_loop_tolerance_stops_the_iteration_early(fmu_dir):
    """At t = 0 the loop starts from y = 0, and the error shrinks by 0.4 a
    sweep: rounding is about 40 sweeps away.  With tol = 1e-4 the master
    stops at the first sweep that moves y by less than 2.4e-4 and leaves an
    error of order 1e-5 (measured 7.2e-6), so the bound of the test above is
    met by stopping on the tolerance, not by iterating to rounding."""
    k1, c1, k2, c2 = 0.5, 1.0, -0.8, 2.0
    y1_star = (c1 + k1 * c2) / (1 - k1 * k2)
    res = gain_ring(fmu_dir, k1, c1, k2, c2, tolerance=1e-4).run()
    assert abs(res["g1.y"][0] - y1_star) > 1e-9


def test_expanding_gain_ring_fails_saying_the_loop_did_not_converge(fmu_dir):
    """k1 k2 = -3: every sweep triples the distance to the fixed point."""
    with pytest.raises(SimulationError,
                       match=r"algebraic loop over g1, g2 did not converge in 20 fixed-point "
                             r"iterations"):
        gain_ring(fmu_dir, 2.0, 1.0, -1.5, 2.0, max_iterations=20).run()
