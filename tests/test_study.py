"""Claims of the metrics, the step-size studies and the controller comparison."""
import math

import numpy as np
import pytest

from cosim.studies.metrics import (
    Signals, reaching_time, rotation_angle, run_metrics, total_variation, window_stats,
    write_table,
)
from cosim.studies.study import EXPECTED_ORDER, observed_order, orders_by, plant_order_study, \
    splitting_study


def test_window_stats_of_a_constant_error_are_exact():
    t = np.linspace(0.0, 20.0, 2001)
    e = np.full_like(t, 0.1)
    e[t > 10] = 0.2
    st = window_stats(t, e, (0.0, 5.0))
    assert st["rms"] == pytest.approx(0.1, rel=1e-12)
    assert st["iae"] == pytest.approx(0.5, rel=1e-12)
    assert window_stats(t, e, (12.0, 20.0))["peak"] == pytest.approx(0.2)
    assert math.isnan(window_stats(t, e, (30.0, 40.0))["rms"])


def test_reaching_time_is_the_last_exit_from_the_band():
    t = np.arange(10.0)
    s = np.zeros((10, 6))
    s[[0, 3, 4], 2] = 1.0  # below tol at t = 1, 2, but leaves it again at 3, 4
    assert reaching_time(t, s, 0.5) == 5.0
    s[-1, 0] = 1.0
    assert math.isnan(reaching_time(t, s, 0.5))


def test_chattering_is_the_total_variation_of_the_force():
    tau = np.zeros((5, 6))
    tau[:, 0] = [0, 2, -2, 2, -2]  # a switching channel: 2 + 4 + 4 + 4
    assert total_variation(tau)[0] == 14.0
    assert total_variation(tau)[1] == 0.0


def test_rotation_angle_is_accurate_for_small_angles():
    a = 1e-9
    q1 = np.array([[1.0, 0, 0, 0]])
    q2 = np.array([[np.cos(a / 2), 0, 0, np.sin(a / 2)]])
    assert rotation_angle(q1, -q2)[0] == pytest.approx(a, rel=1e-6)


def test_metrics_table_has_every_metric_and_writes_csv_and_markdown(tmp_path):
    t = np.linspace(0, 20, 401)
    sig = Signals(t=t, r=np.zeros((401, 3)), quat=np.tile([1.0, 0, 0, 0], (401, 1)),
                  tau=np.ones((401, 6)), sigma=np.zeros((401, 6)), e_r=np.zeros((401, 3)),
                  eta_tilde=np.ones(401), wall_time=1.0)
    row = run_metrics(sig, reference=sig)
    for k in ("pos_rms_transient", "att_peak_steady", "reaching_time", "sliding_accuracy",
              "control_effort", "tv_tau1", "ref_position_error_max", "wall_time", "fmu_calls"):
        assert k in row
    assert row["control_effort"] == pytest.approx(6 * 20.0)
    csv_p, md_p = write_table([row], tmp_path / "m.csv", tmp_path / "m.md")
    assert csv_p.read_text().startswith("kind,")
    assert "| kind |" in md_p.read_text()


def test_observed_order_recovers_a_known_slope():
    h = np.array([0.1, 0.05, 0.025])
    assert observed_order(h, 3.0 * h ** 4) == pytest.approx(4.0, abs=1e-12)


def test_plant_fmu_solvers_converge_at_their_orders(fmu_dir):
    rows = plant_order_study(fmu_dir)
    orders = orders_by(rows, "solver")
    for solver, p in orders.items():
        assert abs(p - EXPECTED_ORDER[solver]) < 0.3, (solver, p)


def test_open_loop_splitting_error_is_first_order_in_the_macro_step(fmu_dir):
    rows = splitting_study(fmu_dir, steps=(0.02, 0.01, 0.005))
    orders = orders_by(rows, "algorithm")
    assert abs(orders["jacobi"] - 1.0) < 0.1
    assert abs(orders["gauss-seidel"] - 1.0) < 0.1
    assert all(r["fmu_calls"] >= 4 * r["steps"] for r in rows)


def test_metrics_read_a_cosimulation_and_compare_it_with_the_monolithic_reference(fmu_dir):
    import copy

    from cosim.reference.monolithic import simulate
    from cosim.scenario import apply_overrides, load_scenario
    from cosim.studies.study import CLOSED_RECORD, ROOT, run_counted
    from cosim.master import Execution

    sc = load_scenario(ROOT / "scenarios" / "TEST3.toml", fmu_dir=fmu_dir)
    sc = apply_overrides(copy.deepcopy(sc), {"experiment.stop": 0.4,
                                             "experiment.output_interval": 1e-3,
                                             "experiment.record": CLOSED_RECORD})
    res = run_counted(Execution(sc.components, sc.connections, sc.settings, sc.events))
    ref = simulate("TEST3", t_end=0.4, integrator="adaptive", output_interval=1e-3)
    m = run_metrics(res, ref)
    assert m["kind"] == "co-simulation"
    assert m["fmu_calls"] >= 5 * 2000  # five FMUs stepped 2000 times
    # the co-simulation holds tau over each macro step: close to, not equal to, the reference
    assert 0 < m["ref_position_error_max"] < 1e-4
    mono = run_metrics(simulate("TEST3", t_end=0.4, output_interval=1e-3), ref)
    assert mono["ref_position_error_max"] < 1e-9


def test_2sm_force_is_continuous_and_first_order_smc_force_switches():
    from cosim.reference.laws import simulate_law

    Ts = 2e-4
    two = run_metrics(simulate_law("2sm", "TEST3", t_end=1.0, Ts=Ts))
    first = run_metrics(simulate_law("first-order", "TEST3", K=400.0, t_end=1.0, Ts=Ts))
    bl = run_metrics(simulate_law("boundary-layer", "TEST3", K=400.0, phi=0.01, t_end=1.0, Ts=Ts))
    # |tau(t_k+1) - tau(t_k)| <= (a + b + |H tau|) Ts for the 2-SM law
    assert two["tau_jump_max"] < (1200 + 1000 + 2 * 500) * Ts
    assert first["tau_jump_max"] == pytest.approx(800.0)
    assert bl["tau_jump_max"] < 800.0
    assert first["tv_tau_total"] > 100 * two["tv_tau_total"]


def test_2sm_sliding_accuracy_is_second_order_in_Ts():
    from cosim.reference.monolithic import simulate

    win = (10.0, 12.0)  # the reference is at rest from 10 s; the disturbance goes on
    s = [run_metrics(simulate("TEST3", Ts=ts, t_end=12.0), steady=win)["sliding_accuracy_steady"]
         for ts in (4e-4, 2e-4)]
    assert abs(observed_order([4e-4, 2e-4], s) - 2.0) < 0.3
