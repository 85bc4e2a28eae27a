"""Claims of the metrics, the step-size studies and the controller comparison."""
import math

import numpy as np
import pytest

from conftest import SCENARIOS

from cosim.studies.metrics import (
    Signals, reaching_time, rotation_angle, run_metrics, total_variation, window_stats,
)
from cosim.studies.outputs import write_table
from cosim.studies.plots import figure_summary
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
    """Signals whose metrics are known by hand: |e_r| = 5 m throughout,
    sigma inside the band from t = 2 s, tau_1 switching +-1 at each sample
    of [0, 1) s, and a position 0.3 m off the reference's."""
    t = np.linspace(0, 20, 401)  # 0.05 s apart
    tau = np.ones((401, 6))
    tau[t < 1.0, 0] = np.where(np.arange(20) % 2, -1.0, 1.0)  # then 1 again: 20 jumps of 2
    sigma = np.zeros((401, 6))
    sigma[t < 2.0, 3] = 0.5
    e_r = np.tile([3.0, 4.0, 0.0], (401, 1))
    quat = np.tile([1.0, 0, 0, 0], (401, 1))
    sig = Signals(t=t, r=np.zeros((401, 3)), quat=quat, tau=tau, sigma=sigma, e_r=e_r,
                  eta_tilde=np.ones(401), wall_time=1.0)
    ref = Signals(t=t, r=np.tile([0.0, 0.3, 0.0], (401, 1)), quat=quat)
    row = run_metrics(sig, reference=ref)
    want = {"pos_rms_transient": 5.0, "pos_peak_steady": 5.0, "pos_iae_transient": 25.0,
            "reaching_time": 2.0, "sliding_accuracy": 0.0, "sliding_accuracy_steady": 0.0,
            "tv_tau1": 40.0, "tv_tau2": 0.0, "tau_jump_max": 2.0, "tv_tau_steady": 0.0,
            "control_effort": 6 * 20.0, "ref_position_error_max": 0.3,
            "ref_position_error_final": 0.3, "ref_attitude_error_max": 0.0, "wall_time": 1.0}
    assert {k: row[k] for k in want} == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert row["fmu_calls"] is None and row["samples"] == 401 and row["t_end"] == 20.0
    csv_p, md_p = write_table([row], tmp_path / "m.csv", tmp_path / "m.md")
    import csv
    with csv_p.open(encoding="utf-8") as fh:
        (back,) = list(csv.DictReader(fh))
    assert list(back) == list(row)  # every metric a column, in order
    assert {k: float(back[k]) for k in want} == {k: row[k] for k in want}  # full precision
    assert back["fmu_calls"] == ""
    header = md_p.read_text().splitlines()[0]
    assert header.startswith("| kind |") and header.count("|") == len(row) + 1


def test_observed_order_recovers_a_known_slope():
    h = np.array([0.1, 0.05, 0.025])
    assert observed_order(h, 3.0 * h ** 4) == pytest.approx(4.0, abs=1e-12)


def test_observed_order_leaves_out_the_errors_at_the_floor():
    h = np.array([4e-4, 2e-4, 1e-4])
    err = np.array([1.6e-5, 4e-6, 3e-13])  # second order, then round-off
    assert observed_order(h, err, floor=1e-11) == pytest.approx(2.0, abs=1e-12)
    assert observed_order(h, err) > 4.0
    assert math.isnan(observed_order(h, [1e-6, 5e-12, 4e-12], floor=1e-11))


def test_closed_loop_monolithic_dopri5_repeats_the_references_steps_and_gets_no_order(fmu_dir):
    """The adaptive reference takes one Dormand-Prince step per sample at
    these steps, so monolithic dopri5 differs from it by round-off only (below
    the floor, no order), while Euler converges at first order."""
    from cosim.studies.study import ERROR_FLOOR, closed_loop_orders, closed_loop_study, \
        describe_order, sweep_cases

    cases = sweep_cases((8e-4, 4e-4), ("euler", "dopri5"), (1,), (), cosim=False)
    rows = closed_loop_study(SCENARIOS / "TEST3.toml", "TEST3", fmu_dir, cases,
                             t_end=2.0, output_interval=8e-4)
    assert all(r["ref_rejected_steps"] == 0 for r in rows)
    fits = closed_loop_orders(rows)
    euler, dopri5 = fits["monolithic euler x1"], fits["monolithic dopri5 x1"]
    assert abs(euler["order"] - 1.0) < 0.1 and euler["above_floor"] == 2
    assert not euler["same_steps_as_reference"]
    assert dopri5["order"] is None and dopri5["error_max"] < ERROR_FLOOR / 10
    assert dopri5["same_steps_as_reference"]
    line = describe_order("monolithic dopri5 x1", dopri5, ERROR_FLOOR)
    assert "no order" in line and "round-off" in line


def _sweep_rows():
    """Rows of a 12-series closed-loop sweep: errors ~ h per series, the
    monolithic rk4 and dopri5 ones at the round-off level."""
    rows = []
    for i, solver in enumerate(("euler", "heun", "rk4", "dopri5")):
        for mode, alg in (("co-simulation", "jacobi"), ("co-simulation", "gauss-seidel"),
                          ("monolithic", "-")):
            for h in (8e-4, 4e-4, 2e-4):
                small = mode == "monolithic" and i >= 2
                rows.append({"mode": mode, "algorithm": alg, "solver": solver, "substeps": 1,
                             "h": h, "failure": None, "steps": round(2.0 / h),
                             "wall_time": 1e-4 / h,
                             "ref_position_error_max": (3e-14 if small else 0.05 * h) * (i + 1)})
    return rows


def test_closed_loop_plots_give_every_series_its_own_style_and_keep_the_legend_off_the_data(
        tmp_path):
    from cosim.studies.study import closed_loop_styles, plot_orders, plot_work_precision, \
        series_label

    rows = _sweep_rows()
    styles = closed_loop_styles(rows)
    assert len(styles) == 12
    assert len({(s["color"], s["ls"], s["marker"]) for s in styles.values()}) == 12
    groups = {}
    for r in rows:
        xs, ys = groups.setdefault(series_label(r), ([], []))
        xs.append(r["h"])
        ys.append(r["ref_position_error_max"])
    fig = plot_orders(groups, tmp_path / "order.png", "Closed loop", ylabel="max |r - r_ref| (m)",
                      floor=1e-11, styles=styles)
    summ = figure_summary(fig)
    (ax,) = summ["axes"]
    assert ax["legend"] == []  # the legend is the figure's, outside the axes
    assert len(summ["legend"]) == 13  # 12 series and the floor
    assert "jacobi euler x1: order 1.00" in summ["legend"]
    assert "monolithic rk4 x1: no order (0 of 3 above floor)" in summ["legend"]
    assert ax["xscale"] == ax["yscale"] == "log"
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["2e-4", "4e-4", "8e-4"]
    assert all(not t.get_text() for t in fig.axes[0].get_xticklabels(minor=True))
    wp = figure_summary(plot_work_precision(rows, tmp_path / "wp.png", "Work-precision",
                                            floor=1e-11))
    assert len(wp["legend"]) == 13 and [a["legend"] for a in wp["axes"]] == [[], []]
    assert all(a["ylabel"].endswith("(m)") for a in wp["axes"])
    assert (tmp_path / "order.png").stat().st_size > 10_000
    assert (tmp_path / "wp.png").stat().st_size > 10_000


def test_closed_loop_series_leave_out_runs_that_failed_or_whose_reference_failed(tmp_path):
    from cosim.studies.study import closed_loop_series, errors_by_h, plot_work_precision

    rows = _sweep_rows()
    # the row of an ok run whose reference failed has no reference error (_case_row)
    no_reference = {k: v for k, v in rows[0].items() if k != "ref_position_error_max"}
    failed = {**rows[1], "failure": "SimulationError: non-finite output"}
    kept = [no_reference, failed] + rows[2:]
    series = closed_loop_series(kept)
    assert series["jacobi euler x1"] == [rows[2]]
    xy = errors_by_h(series)
    assert xy["jacobi euler x1"] == ([2e-4], [rows[2]["ref_position_error_max"]])
    assert sum(len(h) for h, _ in xy.values()) == len(rows) - 2
    wp = figure_summary(plot_work_precision(kept, tmp_path / "wp.png", "Work-precision"))
    assert len(wp["legend"]) == 12


def test_open_loop_order_plot_labels_the_steps_and_the_units(tmp_path):
    from cosim.studies.study import plot_orders

    h = [0.04, 0.02, 0.01, 0.005, 0.0025]
    groups = {"jacobi": (h, [0.04 * x for x in h]), "gauss-seidel": (h, [0.039 * x for x in h])}
    fig = plot_orders(groups, tmp_path / "s.png", "Splitting")
    ax = fig.axes[0]
    steps = ["2.5e-3", "5e-3", "1e-2", "2e-2", "4e-2"]
    assert [t.get_text() for t in ax.get_xticklabels()] == steps
    assert all(not t.get_text() for t in ax.get_xticklabels(minor=True))
    assert "(m)" in ax.get_ylabel() and "(m/s, rad/s)" in ax.get_ylabel()
    markers = [line.get_marker() for line in ax.get_lines()]
    assert len(set(markers)) == 2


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
    from cosim.studies.study import CLOSED_RECORD, run_counted
    from cosim.master import Execution

    sc = load_scenario(SCENARIOS / "TEST3.toml", fmu_dir=fmu_dir)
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
