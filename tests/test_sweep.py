"""Claims of the sweeps: a grid of any settings of any scenario through the
master and its FMUs, each run measured against its reference at the common
times; orders along numeric axes; resumable; bad input refused plainly; and
the study's closed-loop figures are the sweep's."""
import contextlib
import math
import io
import json
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.studies.metrics import common_times
from cosim.studies.sweep import (Reference, Sweep, SweepError, error_metrics, fit_orders,
                                 grid_points, parse_grid, parse_reference, split_values)
from cosim.studies.systems import (MonolithicSystem, ScenarioSystem, localized,
                                   problem_settings)

from conftest import SCENARIOS

ROOT = Path(__file__).resolve().parents[1]
TEST3 = SCENARIOS / "TEST3.toml"


def example(name: str, fmu_dir: Path, folder: Path) -> Path:
    """``examples/<name>`` with its paths pointing at this session's FMUs."""
    text = (ROOT / "examples" / name).read_text()
    text = text.replace('"../scenarios/TEST3.toml"', f'"{TEST3}"')
    text = text.replace("../build/cfmus/", f"{fmu_dir}/")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(text)
    return folder / name


def cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(argv))
    return rc, out.getvalue(), err.getvalue()


# -- the grid, the times, the errors and the orders ---------------------------------


def test_grid_values_split_at_commas_outside_brackets_and_parse_as_set_values():
    assert split_values("[1, 2],[3, 4], 5") == ["[1, 2]", "[3, 4]", "5"]
    axes = parse_grid(["experiment.step=2e-4,1e-4", "plant.solver=rk4,dopri5",
                       "actuator.H=[-2,-2,-2,-2,-2,-2],[-3,-3,-3,-3,-3,-3]"])
    assert axes["experiment.step"] == [2e-4, 1e-4]
    assert axes["plant.solver"] == ["rk4", "dopri5"]
    assert axes["actuator.H"][1] == [-3] * 6
    points = grid_points(axes)
    assert len(points) == 8 and points[1] == {"experiment.step": 2e-4, "plant.solver": "rk4",
                                              "actuator.H": [-3] * 6}


def test_common_times_match_the_same_instants_computed_as_k_h_in_two_runs():
    ta = np.arange(0, 101) * 8e-4  # every 0.8 ms
    tb = np.array([k * 2e-4 for k in range(0, 401)])  # every 0.2 ms, summed otherwise
    ia, ib = common_times(ta, tb)
    assert len(ia) == 101 and np.allclose(ta[ia], tb[ib], rtol=0, atol=1e-15)
    assert np.array_equal(ib, 4 * np.arange(101))
    ia, _ = common_times(ta + 1e-4, tb)  # half-way between samples: none shared
    assert len(ia) == 0


def test_the_error_metrics_are_of_the_norm_of_the_difference_at_the_common_times():
    t = np.linspace(0.0, 1.0, 11)
    x = np.zeros((11, 3))
    ref = np.zeros((21, 3))
    t_ref = np.linspace(0.0, 1.0, 21)
    ref[:, 0], ref[:, 1] = 3.0, 4.0  # |x - ref| = 5 everywhere
    ref[10, 2] = 12.0  # at t = 0.5, a common time: |(3, 4, 12)| = 13
    ref[11, 2] = 1e3  # at t = 0.55, not a time of x: not compared
    top, rms = (m.value(t, x, (t_ref, ref)) for m in error_metrics("c.x"))
    assert len(common_times(t, t_ref)[0]) == 11 and top == pytest.approx(13.0, rel=1e-15)
    # |e| = 5 but for the peak of 13 at 0.5 s, which the trapezoidal rule weighs 0.1 s of 1 s
    assert rms == pytest.approx(math.sqrt(0.9 * 25.0 + 0.1 * 169.0), rel=1e-12)


def test_orders_are_fitted_per_series_along_a_numeric_axis_above_the_floor():
    axes = ["experiment.step", "plant.solver"]
    rows = [{"point": {"experiment.step": h, "plant.solver": solver},
             "max_error[plant.r]": c * h ** p}
            for solver, c, p in (("euler", 3.0, 1.0), ("rk4", 5.0, 4.0))
            for h in (0.04, 0.02, 0.01)]
    fits = {f["series"]: f for f in fit_orders(rows, axes, "experiment.step", "plant.r")}
    assert fits["euler"]["order"] == pytest.approx(1.0, abs=1e-12)
    assert fits["rk4"]["order"] == pytest.approx(4.0, abs=1e-12)
    assert fits["rk4"]["points"] == 3 and fits["rk4"]["error_min"] == 5.0 * 0.01 ** 4
    floored = fit_orders(rows, axes, "experiment.step", "plant.r", floor=1e-6)
    rk4 = next(f for f in floored if f["series"] == "rk4")  # 1.28e-5 above, 8e-7 and 5e-8 not
    assert rk4["order"] is None and rk4["above_floor"] == 1


def test_shipped_fmus_are_written_once_by_content_and_the_scenario_points_at_them(
        fmu_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)
    system = ScenarioSystem(TEST3, fmu_dir=fmu_dir)
    files = system.fmu_files()
    assert set(files) == {c.fmu for c in system.scenario.components}
    sc = localized(system.scenario, files)
    for before, after in zip(system.scenario.components, sc.components):
        assert Path(after.fmu).parent == tmp_path / "auv-cosim-shipped-fmus"
        assert Path(after.fmu).read_bytes() == Path(before.fmu).read_bytes()
    stamp = Path(sc.components[0].fmu).stat().st_mtime_ns
    again = localized(system.scenario, files)
    assert again.components[0].fmu == sc.components[0].fmu
    assert Path(again.components[0].fmu).stat().st_mtime_ns == stamp


# -- the study's closed loop is a sweep -----------------------------------------------


def test_a_sweep_of_test3_over_step_and_plant_solver_gives_the_studys_closed_loop_figures(
        fmu_dir):
    """``auv-cosim sweep scenarios/TEST3.toml --grid experiment.step=... --grid
    plant.solver=... --reference monolithic`` and the study's closed-loop part
    give the same error of every run, bit for bit, and both equal the error
    computed by hand as the study did before it ran on the sweep."""
    import copy

    from cosim.master import Execution
    from cosim.reference.monolithic import simulate
    from cosim.scenario import apply_overrides, load_scenario
    from cosim.studies.metrics import run_metrics
    from cosim.studies.study import CLOSED_RECORD, closed_loop_study, sweep_cases

    steps, solvers, t_end = (8e-4, 4e-4), ("euler", "rk4"), 0.4
    system = ScenarioSystem(TEST3, {"experiment.stop": t_end}, fmu_dir)
    sweep = Sweep.grid(system, {"experiment.step": list(steps), "plant.solver": list(solvers)},
                       parse_reference(["monolithic"], system), ["plant.r", "plant.quat"])
    res = sweep.run(inline=True)
    assert [r["point"] for r in res.rows] == [{"experiment.step": h, "plant.solver": s}
                                             for h in steps for s in solvers]
    assert len(res.references) == 2  # one monolithic adaptive reference per step
    cases = sweep_cases(steps, solvers, (1,), ("jacobi",), monolithic=False)
    study = closed_loop_study(TEST3, "TEST3", fmu_dir, cases, t_end=t_end,
                              output_interval=8e-4)
    for c, row, r in zip(cases, study, res.rows):
        assert (c.h, c.solver) == (r["point"]["experiment.step"], r["point"]["plant.solver"])
        assert row["ref_position_error_max"] == r["max_error[plant.r]"]
        assert row["steps"] == r["steps"] and row["fmu_calls"] == r["fmu_calls"]
    # the first case as the study computed it before: one Execution, the reference by hand
    base = load_scenario(TEST3, fmu_dir=fmu_dir)
    sc = apply_overrides(copy.deepcopy(base), {
        "experiment.step": 8e-4, "experiment.stop": t_end, "experiment.algorithm": "jacobi",
        "experiment.output_interval": 8e-4, "experiment.record": CLOSED_RECORD,
        "plant.solver": "euler", "plant.substeps": 1})
    direct = Execution(sc.components, sc.connections, sc.settings, sc.events).run()
    ref = simulate("TEST3", Ts=8e-4, t_end=t_end, integrator="adaptive", output_interval=8e-4)
    by_hand = run_metrics(direct, ref)
    assert study[0]["ref_position_error_max"] == by_hand["ref_position_error_max"]
    assert study[0]["ref_attitude_error_max"] == by_hand["ref_attitude_error_max"]
    assert study[0]["pos_rms_transient"] == by_hand["pos_rms_transient"]
    assert 1e-6 < by_hand["ref_position_error_max"] < 1e-3


# -- a scenario with a third-party FMU swapped in ------------------------------------


@pytest.mark.parametrize("name", ["TEST3-CActuator.toml", "TEST3-CActuator3.toml"])
def test_a_sweep_of_a_scenario_with_a_c_fmu_writes_its_tables_and_plots_and_resumes(
        fmu_dir, tmp_path, monkeypatch, name, written_figures):
    """The examples' swapped actuators (FMI 2.0 model exchange, FMI 3.0
    co-simulation) swept over step x plant solver on two processes against
    the smallest step with the adaptive solver: every run has its cost and
    errors, the reference that is a grid setting is not run twice, the
    same command again runs nothing, another --set is refused."""
    import pyarrow.parquet as pq

    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    scenario = example(name, fmu_dir, tmp_path / "ex")
    out = tmp_path / "sweep"
    argv = ["sweep", str(scenario), "--grid", "experiment.step=8e-4,4e-4",
            "--grid", "plant.solver=rk4,dopri5", "--reference", "experiment.step=4e-4",
            "--reference", "plant.solver=dopri5", "--signals", "plant.r,actuator.tau",
            "--set", "experiment.stop=0.2", "--workers", "2", "--out", str(out)]
    rc, text, err = cli(*argv)
    assert rc == 0, err
    assert "4 runs and 0 reference run(s)" in text  # the reference is the grid point
    rows = pq.read_table(out / "sweep.parquet").to_pylist()
    assert [r["plant.solver"] for r in rows] == ["rk4", "dopri5", "rk4", "dopri5"]
    assert all(r["status"] == "ok" and r["fmu_calls"] >= 5 * r["steps"] for r in rows)
    own = next(r for r in rows if r["experiment.step"] == 4e-4 and r["plant.solver"] == "dopri5")
    assert own["max_error[plant.r]"] == 0.0 and own["max_error[actuator.tau]"] == 0.0
    coarse = [r for r in rows if r["experiment.step"] == 8e-4]
    assert all(1e-9 < r["max_error[plant.r]"] < 1e-3 for r in coarse)
    assert all(0 < r["rms_error[actuator.tau]"] <= r["max_error[actuator.tau]"] for r in coarse)
    assert all(r["common_samples"] == 251 for r in rows)  # every 0.8 ms (the largest step)
    for f in ("sweep.csv", "sweep.md", "orders.csv", "orders.md", "summary.json"):
        assert (out / f).stat().st_size > 0
    assert {"error_vs_step.png", "work_precision.png"} <= set(written_figures)
    wp = written_figures["work_precision.png"]
    assert [a.get_xlabel() for a in wp.axes] == ["wall time (s)", "FMU calls"]
    assert wp.axes[0].get_ylabel().endswith("(m)")
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    rc, text, _ = cli(*argv)
    assert rc == 0 and "4 finished earlier, 0 left" in text
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")} == stamps
    rc, _, err = cli(*argv[:-4], "--set", "experiment.stop=0.4", "--workers", "1",
                     "--out", str(out))
    assert rc == 2 and err.count("error: ") == 1 and "Traceback" not in err
    assert "experiment.stop" in err and "--fresh" in err and "--out" in err


def test_a_reference_of_another_scenario_file_runs_with_the_runs_settings(fmu_dir, tmp_path):
    """The swapped actuator (model exchange, dopri5 with enough substeps of
    its own) against TEST 3 with the project's Actuator: the same system,
    so the difference is the actuator's integration only."""
    scenario = example("TEST3-CActuator.toml", fmu_dir, tmp_path)
    system = ScenarioSystem(scenario, {"experiment.stop": 0.1}, fmu_dir)
    ref = parse_reference([str(TEST3)], system, fmu_dir)
    sweep = Sweep.grid(system, {"experiment.step": [4e-4, 2e-4]}, ref, ["actuator.tau"])
    res = sweep.run(inline=True)
    assert [r["reference"] != r["key"] for r in res.rows] == [True, True]
    assert len(res.references) == 2 and all(r["system"] == "TEST3" for r in res.references)
    errs = [r["max_error[actuator.tau]"] for r in res.rows]
    assert all(0 < e < 1e-2 for e in errs) and errs[1] < errs[0]


def test_a_sweep_of_the_monolithic_model_takes_the_same_settings_by_their_scenario_names():
    """The study's monolithic Euler series: each run against the adaptive
    solver at its own step, first order over 2 s."""
    system = MonolithicSystem("TEST3", {"experiment.stop": 2.0})
    sweep = Sweep.grid(system, {"experiment.step": [8e-4, 4e-4], "plant.solver": ["euler"]},
                       Reference(None, {"plant.solver": "adaptive"}), ["plant.r"])
    res = sweep.run(inline=True)
    assert [r["steps"] for r in res.rows] == [2500, 5000]
    assert res.rows[0]["max_error[plant.r]"] > res.rows[1]["max_error[plant.r]"] > 0
    fits = res.orders()
    assert len(fits) == 1 and abs(fits[0]["order"] - 1.0) < 0.2  # Euler, first order


def test_a_monolithic_reference_takes_the_problem_not_how_a_component_is_integrated():
    """A grid over a model-exchange component's integrator (``auv-cosim sweep
    examples/TEST3-ME.toml --grid components.plant.integrator=...``) is
    compared with one monolithic run: the component settings are the
    co-simulation's method, the parameters its problem."""
    run = {"components.plant.integrator": "rk4", "components.actuator.substeps": 2,
           "components.plant.interface": "model-exchange", "plant.W": 1840.0,
           "plant.solver": "rk4", "experiment.stop": 2.0}
    sets = problem_settings(run)
    assert sets == {"plant.W": 1840.0, "experiment.stop": 2.0}
    assert MonolithicSystem("TEST3").experiment(sets).vehicle.W == 1840.0


# -- metrics -----------------------------------------------------------------------------


def test_a_statistic_of_ones_own_is_a_sweeps_metric_from_the_command_line(tmp_path, monkeypatch):
    """docs/changing-the-code.md adds a statistic to ``STATS``; ``--metric``
    takes it by name on a sweep, as a campaign does, beside a built-in one:
    each a column whose value is that statistic of the run's own signal."""
    import pyarrow.parquet as pq

    from cosim.studies.metrics import STATS, Statistic

    monkeypatch.setitem(STATS, "span", Statistic("largest minus smallest |x(t)|",
                                                 lambda t, n, x: float(n.max() - n.min())))
    out = tmp_path / "sweep"
    rc, _, err = cli("sweep", "monolithic:TEST3", "--grid", "experiment.step=8e-4,4e-4",
                     "--signals", "plant.r", "--metric", "travel=span:controller.e_r",
                     "--metric", "late=max:controller.e_r:0.1:0.2", "--set", "experiment.stop=0.2",
                     "--workers", "1", "--no-plots", "--out", str(out))
    assert rc == 0, err
    rows = pq.read_table(out / "sweep.parquet").to_pylist()
    assert "| travel | late |" in (out / "sweep.md").read_text()
    system = MonolithicSystem("TEST3", {"experiment.stop": 0.2,
                                        "experiment.output_interval": 8e-4})
    for r in rows:
        run = system.simulate({"experiment.step": r["experiment.step"]})
        n = np.linalg.norm(run.signal("controller.e_r"), axis=1)
        late = (run.t >= 0.1 - 1e-9) & (run.t <= 0.2 + 1e-9)
        assert r["travel"] == n.max() - n.min() > 0
        assert r["late"] == n[late].max() > 0
    assert rows[0]["travel"] != rows[1]["travel"]  # each run's own
    rc, _, err = cli("sweep", "monolithic:TEST3", "--grid", "experiment.step=8e-4",
                     "--metric", "x=top:controller.e_r", "--out", str(tmp_path / "bad"))
    assert rc == 2 and "statistic 'top' is unknown (choose: max, absmax" in err and "span" in err


# -- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize("argv, says", [
    (["--grid", "experiment.step"], "--grid 'experiment.step': expected KEY=V1,V2"),
    (["--grid", "experiment.stepp=1e-4"], "experiment.stepp is unknown"),
    (["--grid", "experiment.step=3e-4"], "not a whole number of steps of 0.0003"),
    (["--grid", "plant.solverr=rk4"], "plant.solverr"),
    (["--grid", "experiment.step=2e-4,2e-4"], "value 0.0002 given twice"),
    (["--grid", "experiment.step=8e-4,3e-4", "--set", "experiment.stop=0.0024"],
     "--set experiment.output_interval="),
    (["--grid", "experiment.step=2e-4", "--reference", "monolithic:TEST9"], "TEST9"),
    (["--grid", "experiment.step=2e-4", "--reference", "monolithic", "--signals",
      "disturbance.delta"], "disturbance.delta: not a signal of the monolithic model"),
    (["--grid", "experiment.step=2e-4", "--reference", "nothing"], "expected KEY=VALUE"),
    (["--grid", "experiment.step=2e-4", "--workers", "0"], "--workers 0: give a number"),
    (["--grid", "experiment.step=2e-4", "--shared-fmus"], "--shared-fmus: only with --dask"),
    ([], "no --grid"),
])
def test_bad_sweep_input_is_one_error_line_naming_the_thing_and_the_remedy(
        fmu_dir, tmp_path, monkeypatch, argv, says):
    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    out = tmp_path / "out"
    rc, _, err = cli("sweep", str(TEST3), "--set", "experiment.stop=0.002", *argv,
                     "--out", str(out))
    assert rc == 2, err
    lines = [x for x in err.splitlines() if x.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert says in lines[0], lines[0]
    assert not out.exists()


def test_a_scenario_not_named_after_a_test_needs_the_test_named(fmu_dir, tmp_path):
    scenario = example("TEST3-CActuator3.toml", fmu_dir, tmp_path)
    with pytest.raises(SweepError, match=r"--reference monolithic:TEST3"):
        parse_reference(["monolithic"], ScenarioSystem(scenario, fmu_dir=fmu_dir))
    ref = parse_reference(["monolithic:TEST3"], ScenarioSystem(scenario, fmu_dir=fmu_dir))
    assert ref.system.test == "TEST3" and ref.label().startswith("monolithic TEST3")
    assert json.loads(json.dumps(ref.describe()))["system"]["kind"] == "monolithic"
