"""The co-simulation master: scenarios, algorithms, events, faults, swaps of
third-party (C) FMUs, algebraic loops."""
import math

import numpy as np
import pytest

from cosim.cli import main as cli
from cosim.fmi import ComponentError
from cosim.fmi.fmi2 import FMI2CoSimulation, FMI2ModelExchange
from cosim.fmi.fmi3 import FMI3CoSimulation, FMI3ModelExchange
from cosim.master import Execution, SimulationError
from cosim.system import AlgebraicLoopError
from cosim.reference.monolithic import simulate
from cosim.scenario import ScenarioError, load_scenario
from cosim.system import SystemStructureError

from conftest import PANELS, assert_readable, SCENARIOS, run, scenario
from cosim.studies.plots import figure_summary


def steady(res, t_from=10.0):
    w = res.t >= t_from - 1e-9
    pos = np.max(np.linalg.norm(res["controller.e_r"][w], axis=1))
    eta = np.max(1 - np.abs(res["controller.eta_tilde"][w]))
    return pos, eta


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_test3_through_the_fmus_matches_the_monolithic_reference(fmu_dir, algorithm):
    """Co-simulation holds tau and delta over a macro step, the monolithic
    model integrates them with the plant: an O(h) coupling error.  Measured
    over 0.3 s at Ts = 0.2 ms, Jacobi (Gauss-Seidel): |r| 9.5e-6 (5.5e-6) m,
    |quat| 5.7e-5 (3.9e-5), |nu| 1.0e-3 (9.2e-4), |tau| 9.1 (7.1) N, tau
    identical for the first 73 (192) rows, until the 2-SM sign of
    sigma_k - sigma_{k-1} flips differently once sigma chatters.  The bounds
    are about twice the Jacobi figures; a wrong sign or a swapped port is off
    by orders of magnitude."""
    res = run(fmu_dir, stop=0.3, output_interval=2e-4, algorithm=algorithm)
    ref = simulate("TEST3", t_end=0.3)
    assert np.array_equal(res.t, ref.t) and len(res.t) == 1501
    assert np.max(np.abs(res["plant.r"] - ref.r)) < 2e-5
    assert np.max(np.abs(res["plant.quat"] - ref.quat)) < 1.2e-4
    assert np.max(np.abs(res["plant.nu"] - ref.nu)) < 2e-3
    assert np.max(np.abs(res["actuator.tau"] - ref.tau)) < 20.0
    assert np.array_equal(res["actuator.tau"][:73], ref.tau[:73])
    # the first samples coincide: the loop is wired the right way round
    assert np.max(np.abs(res["controller.cmd"][:3] - ref.cmd[:3])) == 0.0
    assert np.max(np.abs(ref.nu)) > 0.05  # the comparison is not between two rests


def test_test1_and_test2_through_the_fmus_turn_the_long_and_the_short_way(fmu_dir):
    from plant.quaternion import euler_from_quat

    for base, final_yaw, sign in (("TEST1.toml", 270.0, 1.0), ("TEST2.toml", -90.0, -1.0)):
        res = run(fmu_dir, base=base, stop=10.0)
        yaw = np.rad2deg(np.unwrap(euler_from_quat(res["plant.quat"])[:, 2]))
        assert yaw[-1] == pytest.approx(final_yaw, abs=0.1)
        assert (yaw.min() > -1.0) if sign > 0 else (yaw.max() < 1.0)
        eta = res["controller.eta_tilde"][-1]
        assert sign * eta > 0 and 2 * math.acos(min(1.0, abs(eta))) < 1e-3


@pytest.mark.parametrize("base", ["TEST3.toml", "TEST4.toml"])
def test_test3_and_test4_through_the_fmus_keep_the_steady_state_bounds(fmu_dir, base):
    res = run(fmu_dir, base=base, stop=12.0)
    pos, eta = steady(res)
    assert pos < 5e-4 and eta < 1e-3


@pytest.fixture(scope="module")
def test3_short(fmu_dir):
    """TEST 3 over 0.3 s with the pythonfmu Actuator, recorded at every step."""
    return run(fmu_dir, stop=0.3, output_interval=2e-4)


@pytest.mark.parametrize("fmu, interface, component", [
    ("CActuator.fmu", "co-simulation", FMI2CoSimulation),
    ("CActuator.fmu", "model-exchange", FMI2ModelExchange),
    ("CActuator3.fmu", "co-simulation", FMI3CoSimulation),
    ("CActuator3.fmu", "model-exchange", FMI3ModelExchange),
])
def test_third_party_actuator_fmus_swap_in(fmu_dir, test3_short, fmu, interface, component):
    """The C actuators integrate exactly (co-simulation) or with the master's
    dopri5 (model exchange); the pythonfmu one with dopri5.  Over 0.3 s no
    switching instant of the 2-SM law moves, so the runs differ only by
    rounding and ODE5's truncation (|H h|^6 / 720 relative): bounds of
    1e-9 N on tau and 1e-12 on the vehicle state would catch a wrong port,
    unit, sign, state or derivative at once."""
    extra = (f'[components.actuator]\nfmu = "{fmu_dir / fmu}"\ninterface = "{interface}"\n'
             'integrator = "dopri5"\n')
    sc = scenario(fmu_dir, extra, stop=0.3, output_interval=2e-4)
    execution = Execution(sc.components, sc.connections, sc.settings)
    assert type(execution.comps["actuator"]) is component
    res, base = execution.run(), test3_short
    assert np.array_equal(res.t, base.t) and len(res.t) == 1501
    assert np.max(np.abs(res["actuator.tau"] - base["actuator.tau"])) < 1e-9
    assert np.max(np.abs(res["plant.r"] - base["plant.r"])) < 1e-12
    assert np.max(np.abs(res["plant.nu"] - base["plant.nu"])) < 1e-12
    assert np.max(np.abs(base["actuator.tau"][-1])) > 10.0  # the actuator did work


def test_timed_event_adds_a_thruster_bias_from_its_time_on(fmu_dir):
    base = run(fmu_dir, stop=0.2, output_interval=2e-4)
    extra = '[[events]]\ntime = 0.1\nadd = { "plant.tau[1]" = 50.0 }\n'
    res = run(fmu_dir, extra, stop=0.2, output_interval=2e-4)
    before, after = res.t <= 0.1 + 1e-9, res.t > 0.1 + 1e-9
    assert np.array_equal(res["plant.nu"][before], base["plant.nu"][before])
    assert np.max(np.abs(res["plant.nu"][after, 0] - base["plant.nu"][after, 0])) > 1e-3


def test_recorded_points_follow_the_output_interval(fmu_dir, tmp_path):
    res = run(fmu_dir, stop=0.2, output_interval=1e-3, out_dir=tmp_path)
    assert res.data.shape[0] == 201
    npz = np.load(tmp_path / "result.npz")
    assert list(npz["names"][:3]) == ["time", "plant.r[1]", "plant.r[2]"]
    assert npz["units"][1] == "m"
    csv = np.loadtxt(tmp_path / "result.csv", delimiter=",", skiprows=1)
    assert np.allclose(csv, res.data, rtol=1e-11, atol=1e-300)


# -- bad input and faults -------------------------------------------------------


def test_scenario_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[experiment]\nstop = 1.0\nstep = = 2\n')
    with pytest.raises(ScenarioError, match=r"bad.toml: TOML syntax error.*line 3"):
        load_scenario(p)


@pytest.mark.parametrize("connection, message", [
    ("plant.r -> nobody.r", r"no component 'nobody' \(components: trajectory"),
    ("plant.x -> controller.r", r"AUVPlant\) has no variable 'x' \(outputs: r\[1\]..r\[3\], quat"),
    ("plant.nu -> actuator.tau", r"actuator.tau\[1\] is output, not an input: an output cannot be driven"),
    ("plant.r -> controller.nu", r"size mismatch, plant.r has 3 elements and controller.nu has 6"),
    ("plant.nu[1] -> controller.r[1]", r"unit mismatch, plant.nu\[1\] is in m/s and controller.r\[1\] in m"),
    ("disturbance.delta -> plant.tau", r"plant.tau\[1\] is already driven by actuator.tau\[1\]"),
])
def test_bad_connection_is_refused_at_load_time(fmu_dir, connection, message):
    sc = scenario(fmu_dir)
    with pytest.raises(SystemStructureError, match=message):
        Execution(sc.components, sc.connections + [connection], sc.settings)


def test_unknown_setting_and_component_key_name_the_line(fmu_dir, tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(f'extends = "{SCENARIOS / "TEST3.toml"}"\n[experiment]\nsteps = 3\n')
    with pytest.raises(ScenarioError, match=r"s.toml:3: experiment.steps is unknown"):
        load_scenario(p, fmu_dir=fmu_dir)
    p.write_text('[components.plant]\nfmu = "AUVPlant"\nsolver = "rk4"\n')
    with pytest.raises(ScenarioError, match=r"s.toml:1: components.plant.solver is unknown"):
        load_scenario(p, fmu_dir=fmu_dir)
    with pytest.raises(ScenarioError, match=r"FMU file .*missing.fmu does not exist"):
        load_scenario(text='[components.p]\nfmu = "missing.fmu"\n')


def test_algebraic_loop_is_reported_by_its_variables(fmu_dir):
    extra = '[components.controller2]\nfmu = "SMController"\n'
    sc = scenario(fmu_dir, extra)
    conns = [c for c in sc.connections if not c.startswith("plant.r ")]
    conns += ["controller.e_r[1] -> controller2.r[1]", "controller2.e_r[1] -> controller.r[1]",
              "plant.r[2] -> controller.r[2]", "plant.r[3] -> controller.r[3]"]
    with pytest.raises(AlgebraicLoopError,
                       match=r"algebraic loop: .*controller.e_r\[1\] -> .*controller2.e_r\[1\]"):
        Execution(sc.components, conns, sc.settings)


def test_corrupt_fmu_is_a_plain_error(tmp_path, fmu_dir):
    bad = tmp_path / "Broken.fmu"
    bad.write_bytes(b"this is not a zip archive")
    sc = scenario(fmu_dir, f'[components.actuator]\nfmu = "{bad}"\n')
    with pytest.raises(ComponentError, match=r"component actuator: .*Broken.fmu is not a readable FMU"):
        Execution(sc.components, sc.connections, sc.settings)


def test_parameter_the_fmu_rejects_fails_initialization_with_its_log(fmu_dir, tmp_path):
    with pytest.raises(SimulationError) as err:
        run(fmu_dir, "[components.controller.parameters]\na = 900.0\n", stop=0.1,
            out_dir=tmp_path)
    msg = str(err.value)
    assert "initialization failed: component controller" in msg
    assert "a = 900" in msg and "b = 1000" in msg  # the FMU's own message, from its log
    assert len(err.value.result.t) == 0
    # the run never started: the folder is not taken over, no empty result written
    assert not (tmp_path / "result.csv").exists() and not (tmp_path / "result.npz").exists()


def test_fmu_error_during_the_run_stops_with_component_time_and_log(fmu_dir, tmp_path):
    extra = '[[events]]\ntime = 0.01\nset = { "actuator.cmd[4]" = nan }\n'
    with pytest.raises(SimulationError) as err:
        run(fmu_dir, extra, stop=0.1, output_interval=2e-4, out_dir=tmp_path)
    msg = str(err.value)
    assert "component actuator: fmi2DoStep returned error at t = 0.01 s" in msg
    assert "cmd[4]" in msg
    res = err.value.result
    assert res.t[-1] == pytest.approx(0.01) and len(res.t) == 51
    assert np.load(tmp_path / "result.npz")["data"].shape[0] == 51
    assert len((tmp_path / "result.csv").read_text().splitlines()) == 52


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


def test_non_finite_exchanged_signal_stops_naming_signal_and_time(fmu_dir, tmp_path):
    """A ramp r_d = r t with r = 1.79e308 m/s: the controller's reference
    velocity r_d_dot + lambda (r_d - r) = r (1 + 2 t) overflows once
    1 + 2 t > 1.7977 / 1.79, first at t = 0.0022 s, and sigma = nu - nu_r
    becomes -inf.  The master stops there, naming it, with the rows so far."""
    extra = '[components.trajectory.parameters]\nprofile = "B"\nr = [1.79e308, 0.0, 0.0]\n'
    with pytest.raises(SimulationError,
                       match=r"signal controller.sigma\[1\] is -inf at t = 0.0022 s"):
        run(fmu_dir, extra, stop=0.1, output_interval=2e-4, out_dir=tmp_path)
    data = np.load(tmp_path / "result.npz")["data"]
    assert data.shape[0] == 11 and np.all(np.isfinite(data))
    assert data[-1, 0] == pytest.approx(0.002)


def test_cli_run_writes_results_and_plots_and_fails_plainly(fmu_dir, tmp_path, monkeypatch, capsys,
                                                           written_figures):
    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    out = tmp_path / "ok"
    assert cli(["run", str(SCENARIOS / "TEST3.toml"), "--stop", "0.5", "--out", str(out)]) == 0
    assert sorted(written_figures) == sorted(f"{n}.png" for n in PANELS)
    for name, fig in written_figures.items():
        assert (out / name).stat().st_size > 10_000
        assert_readable(fig)
    res = np.load(out / "result.npz")
    sigma = res["data"][:, [list(res["names"]).index(f"controller.sigma[{i}]") for i in (1, 2, 3)]]
    lin = written_figures["sliding_vector.png"].axes[0].get_lines()
    assert np.column_stack([line.get_ydata() for line in lin[:3]]) == pytest.approx(sigma)
    ref = tmp_path / "ref"
    assert cli(["reference", "TEST3", "--set", "t_end=0.5", "--out", str(ref), "--no-plots"]) == 0
    png = tmp_path / "cmp.png"
    written_figures.clear()
    assert cli(["compare", str(out), str(ref), "--labels", "cosim", "monolithic",
                "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000
    cmp = figure_summary(written_figures["cmp.png"])
    assert cmp["axes"][0]["title"] == "cosim vs monolithic: tracking errors and force"
    assert cmp["axes"][0]["legend"] == ["cosim", "monolithic"]
    assert [a["yscale"] for a in cmp["axes"]] == ["log", "log", "linear"]
    assert [a["lines"] for a in cmp["axes"]] == [2, 2, 2]
    assert_readable(written_figures["cmp.png"])
    bad = tmp_path / "bad"
    rc = cli(["run", str(SCENARIOS / "TEST3.toml"), "--stop", "0.1", "--set", "controller.b=1300",
              "--out", str(bad)])
    assert rc == 2  # a parameter the FMU refuses is bad input, not a failed run
    assert "component controller" in capsys.readouterr().err
    assert not (bad / "result.npz").exists()  # refused before it started: nothing written
    assert cli(["run", str(SCENARIOS / "TEST3.toml"), "--set", "nobody.x=1"]) == 2
    assert "no component 'nobody'" in capsys.readouterr().err


def test_ctrl_c_stops_the_run_and_keeps_what_was_computed(fmu_dir, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "interrupted"
    env = dict(os.environ, AUV_FMU_DIR=str(fmu_dir))
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(SCENARIOS / "TEST3.toml"),
                             "--out", str(out), "--no-plots"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv = out / "result.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # wait until rows are on disk (a chunk is 2048 rows)
        if csv.exists() and len(csv.read_text().splitlines()) > 2048:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "interrupted at t = " in err
    data = np.load(out / "result.npz")["data"]
    assert 2048 < data.shape[0] < 20001 and np.all(np.isfinite(data))
    assert len(csv.read_text().splitlines()) == data.shape[0] + 1


# -- multi-rate, events and recording details ---------------------------------------


def test_multirate_source_is_read_when_the_master_reaches_its_time(fmu_dir):
    """Trajectory at rate 5 steps over [t_k, t_k + 5h]; its output is taken
    when the master gets to t_k + 5h and held: the row at t holds
    r_d(floor(t / 5h) 5h), never a value from ahead of t."""
    from controller.trajectory import trajectory
    from cosim.reference.experiments import TESTS

    h = 2e-4
    res = run(fmu_dir, "[components.trajectory]\nrate = 5\n", stop=0.1, output_interval=h)
    packed = TESTS["TEST3"].trajectory.packed()
    for t, r_d in zip(res.t, res["trajectory.r_d"]):
        t_held = np.floor(t / (5 * h) + 1e-9) * 5 * h
        assert np.allclose(r_d, trajectory(t_held, packed)[0], rtol=1e-12, atol=1e-300)


def test_multirate_controller_holds_its_command_between_samples(fmu_dir):
    res = run(fmu_dir, "[components.controller]\nrate = 5\n", stop=0.2, output_interval=2e-4)
    cmd = res["controller.cmd"]
    changes = np.flatnonzero(np.any(np.diff(cmd, axis=0) != 0, axis=1)) + 1
    assert len(changes) > 10 and np.all(changes % 5 == 0)


def test_rate_must_divide_the_run(fmu_dir):
    sc = scenario(fmu_dir, "[components.trajectory]\nrate = 3\n", stop=0.01)
    with pytest.raises(SystemStructureError, match=r"rate 3 does not divide the 50 macro steps"):
        Execution(sc.components, sc.connections, sc.settings)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_an_event_that_changes_nothing_leaves_the_run_bit_identical(fmu_dir, algorithm):
    """An event re-plans the algorithm and puts an override on the input it
    biases; adding 0.0 to plant.tau[1] changes no number, so every recorded
    value must equal the run without the event, bit for bit.  (Adding 1e-9 N
    instead changes plant.nu, by up to 2e-13 m/s, in all 150 rows after the
    event.)"""
    base = run(fmu_dir, stop=0.05, output_interval=2e-4, algorithm=algorithm)
    extra = '[[events]]\ntime = 0.02\nadd = { "plant.tau[1]" = 0.0 }\n'
    res = run(fmu_dir, extra, stop=0.05, output_interval=2e-4, algorithm=algorithm)
    assert res.data.shape == base.data.shape == (251, base.data.shape[1])
    assert np.array_equal(res.data, base.data)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_multirate_with_every_rate_declared_1_is_the_single_rate_run(fmu_dir, algorithm):
    """rate = 1 for each of the five components is what the master does when
    no rate is given: the same plan, the same numbers bit for bit.  (An
    actuator at rate 5 instead changes 249 of the 251 rows.)"""
    base = run(fmu_dir, stop=0.05, output_interval=2e-4, algorithm=algorithm)
    extra = "".join(f"[components.{name}]\nrate = 1\n"
                    for name in ("trajectory", "disturbance", "controller", "actuator", "plant"))
    sc = scenario(fmu_dir, extra, stop=0.05, output_interval=2e-4, algorithm=algorithm)
    assert [c.rate for c in sc.components] == [1] * 5
    res = Execution(sc.components, sc.connections, sc.settings, sc.events).run()
    assert res.data.shape == base.data.shape == (251, base.data.shape[1])
    assert np.array_equal(res.data, base.data)


def test_recorded_inputs_are_the_values_at_the_row_time(fmu_dir):
    text = '[experiment]\nrecord = ["actuator.tau", "plant.tau"]\n'
    res = run(fmu_dir, text, stop=0.05, output_interval=2e-4)
    assert np.array_equal(res["plant.tau"], res["actuator.tau"])
    assert np.max(np.abs(res["plant.tau"])) > 1.0


def test_events_on_fixed_parameters_and_unconnected_inputs_are_refused_at_load(fmu_dir):
    sc = scenario(fmu_dir, '[[events]]\ntime = 0.01\nset = { "controller.a" = 1500.0 }\n')
    with pytest.raises(SystemStructureError,
                       match=r"controller.a is a fixed parameter.*only before initialization"):
        Execution(sc.components, sc.connections, sc.settings, sc.events)
    conns = [c for c in sc.connections if not c.startswith("disturbance")]
    sc2 = scenario(fmu_dir, '[[events]]\ntime = 0.01\nadd = { "plant.delta[1]" = 10.0 }\n')
    with pytest.raises(SystemStructureError, match=r"plant.delta\[1\] is not connected; use set"):
        Execution(sc2.components, conns, sc2.settings, sc2.events)


def test_parameter_event_at_the_start_is_set_before_initialization(fmu_dir):
    res = run(fmu_dir, '[[events]]\ntime = 0.0\nset = { "controller.a" = 1500.0 }\n',
              stop=0.01, output_interval=2e-4)
    assert np.max(np.abs(res["controller.cmd"])) == pytest.approx(2500.0)  # a + b


def test_a_failure_reports_the_steps_done(fmu_dir):
    extra = '[[events]]\ntime = 0.01\nset = { "actuator.cmd[4]" = nan }\n'
    with pytest.raises(SimulationError) as err:
        run(fmu_dir, extra, stop=0.1, output_interval=2e-4)
    assert err.value.result.stats["steps"] == 50


# -- algebraic loops of direct-feedthrough gains (CGain, y = k u + c) ------------------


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
    rho = abs(k1 * k2)
    y1_star = (c1 + k1 * c2) / (1 - k1 * k2)
    y2_star = k2 * y1_star + c2

    def error(tolerance):
        return abs(gain_ring(fmu_dir, k1, c1, k2, c2, tolerance=tolerance).run()["g1.y"][0]
                   - y1_star)

    err = error(1e-4)
    # within the bound the tolerance promises (the test above) ...
    assert err <= rho / (1 - rho) * 1e-4 * (1 + max(abs(y1_star), abs(y2_star)))
    # ... and far from rounding: it stopped on the tolerance
    assert err > 1e-6
    # a looser tolerance stops sooner, a tight one iterates to rounding
    assert error(1e-3) > 4 * err and error(1e-10) < 1e-10


def test_expanding_gain_ring_fails_saying_the_loop_did_not_converge(fmu_dir):
    """k1 k2 = -3: every sweep triples the distance to the fixed point."""
    with pytest.raises(SimulationError,
                       match=r"algebraic loop over g1, g2 did not converge in 20 fixed-point "
                             r"iterations"):
        gain_ring(fmu_dir, 2.0, 1.0, -1.5, 2.0, max_iterations=20).run()
