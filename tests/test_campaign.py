"""Claims of the Monte-Carlo campaigns: failures recorded, resume, Dask = local pool; the
TEST-4 campaign is one campaign of the general kind (the same numbers); distributions of
any parameter of any scenario, drawn as asked; campaign files checked."""
import json
import re

import numpy as np
import pytest

from cosim.studies.batch import run_task
from cosim.studies.campaign import Campaign, CampaignError, parse_seeds, perturbed_run, summarize

T_END = 0.2
VOLATILE = {"pid", "wall_time", "sim_wall_time"}


def _specs(seeds, **kw):
    return [perturbed_run(seed=s, t_end=T_END, **kw) for s in seeds]


def test_failed_run_is_recorded_with_its_error_and_the_campaign_goes_on(tmp_path):
    specs = [perturbed_run(0, t_end=T_END),
             perturbed_run(1, t_end=T_END, overrides={"controller.a": -1.0}),
             perturbed_run(2, t_end=T_END)]
    rows = Campaign(tmp_path, specs).run(workers=2)
    status = {r["seed"]: r["status"] for r in rows}
    assert status == {0: "ok", 1: "failed", 2: "ok"}
    bad = next(r for r in rows if r["seed"] == 1)
    assert bad["error"].startswith("ParameterError: a: ")  # the field
    assert "got -1.0" in bad["error"]  # its value
    assert "must be > 0" in bad["error"]  # what it must be instead
    assert summarize(rows)["failed"] == 1


def test_interrupted_campaign_resumes_with_the_missing_runs_only(tmp_path):
    camp = Campaign(tmp_path, _specs(range(3)))
    camp.run(workers=1)
    (tmp_path / "runs" / "seed-000001.json").unlink()  # as if stopped before it finished
    kept = (tmp_path / "runs" / "seed-000000.json").stat().st_mtime_ns
    ran = []
    rows = Campaign(tmp_path, _specs(range(3))).run(workers=1, progress=lambda r: ran.append(r["seed"]))
    assert ran == [1]
    assert [r["seed"] for r in rows] == [0, 1, 2]
    assert (tmp_path / "runs" / "seed-000000.json").stat().st_mtime_ns == kept


def test_resuming_with_other_settings_is_refused(tmp_path):
    from cosim.master.recorder import lock_folder

    Campaign(tmp_path, _specs([0])).run(workers=1)
    with pytest.raises(CampaignError, match="seed-000000"):
        Campaign(tmp_path, [perturbed_run(0, t_end=2 * T_END)]).run(workers=1)
    # the refused campaign let its folder go: the lock can be taken again (a new
    # open file's lock conflicts with one this process still holds)
    lock_folder(tmp_path).close()


def test_parquet_stores_every_seed_with_its_parameters(tmp_path):
    import pyarrow.parquet as pq

    camp = Campaign(tmp_path, _specs([3, 4]))
    path = camp.write_parquet(camp.run(workers=2))
    table = pq.read_table(path).to_pylist()
    assert [r["seed"] for r in table] == [3, 4]
    for r in table:
        factors = json.loads(r["perturbation"])
        vehicle = json.loads(r["vehicle"])
        assert 0.7 <= factors["W"] <= 1.3
        assert vehicle["W"] == pytest.approx(1850.0 * factors["W"])


def test_dask_local_cluster_gives_the_results_of_the_local_pool(tmp_path):
    pytest.importorskip("dask.distributed")
    local = Campaign(tmp_path / "local", _specs(range(3))).run(workers=2)
    dask = Campaign(tmp_path / "dask", _specs(range(3))).run(workers=2, dask="local")
    assert len(local) == len(dask) == 3
    for a, b in zip(local, dask):
        assert {k: v for k, v in a.items() if k not in VOLATILE} == \
            {k: v for k, v in b.items() if k not in VOLATILE}


def test_seed_lists_parse():
    assert parse_seeds("0:3,7") == [0, 1, 2, 7]
    with pytest.raises(CampaignError, match="--seeds"):
        parse_seeds("a:b")


def test_a_run_never_raises():
    row = run_task(perturbed_run(0, t_end=T_END, Ts=3e-4))  # 0.2 s is not a whole number of 0.3 ms
    assert row["status"] == "failed" and "t_end" in row["error"]


# -- TEST 4 is one campaign of the general kind ----------------------------------------


@pytest.mark.parametrize("buoyancy", ["joint", "independent"])
def test_the_test4_distributions_draw_what_vehicle_perturbed_draws_for_each_seed(buoyancy):
    import numpy as np

    from cosim.studies.sampling import draw, test4_distributions
    from plant.parameters import VehicleParameters

    nominal = VehicleParameters()
    dists = test4_distributions(0.3, buoyancy)
    nominals = {d.key: np.asarray(getattr(nominal, d.key.split(".")[1])).tolist() for d in dists}
    for seed in range(20):
        values, factors = draw(dists, nominals, seed)
        vehicle, expected = nominal.perturbed(seed, 0.3, buoyancy)
        assert {k.split(".")[1]: v for k, v in factors.items()} == expected
        for name in ("M", "DL", "DQ", "rG", "rB", "W", "B"):
            assert np.array_equal(values[f"plant.{name}"], getattr(vehicle, name)), (seed, name)


def test_a_test4_run_gives_the_numbers_of_the_perturbed_test4_bit_for_bit():
    """``run_task`` draws with the general machinery and runs the unperturbed
    TEST with the draws; the row equals the one of the TEST-4 experiment that
    perturbs its own vehicle (``simulate("TEST4", seed=N)``)."""
    import numpy as np

    from cosim.reference.monolithic import simulate
    from cosim.studies.metrics import run_metrics

    for seed in (0, 7):
        row = run_task(perturbed_run(seed, t_end=T_END))
        res = simulate("TEST4", seed=seed, t_end=T_END, Ts=2e-4, output_interval=1e-3)
        summ, m = res.summary(10.0), run_metrics(res, steady=(10.0, 10.0))
        assert row["status"] == "ok"
        assert json.loads(row["perturbation"]) == res.perturbation
        assert json.loads(row["vehicle"]) == res.vehicle
        assert row["final_attitude_error"] == summ["final_attitude_error_rad"]
        assert row["pos_peak_transient"] == m["pos_peak_transient"]
        assert row["tv_tau_total"] == m["tv_tau_total"]
        assert row["control_effort"] == m["control_effort"]
        assert np.isnan(row["sliding_accuracy_steady"]) == np.isnan(m["sliding_accuracy_steady"])
        assert row["factor_W"] == row["factor_B"] == res.perturbation["W"]


# -- distributions -------------------------------------------------------------------------


def test_relative_and_absolute_draws_have_the_asked_spread():
    import numpy as np

    from cosim.studies.sampling import Distribution, draw

    dists = [Distribution("plant.W", "normal", 0.05), Distribution("plant.B", "uniform", 20.0,
                                                                     "absolute"),
             Distribution("actuator.H", "uniform", 0.5)]
    nominals = {"plant.W": 1850.0, "plant.B": 1800.0, "actuator.H": [-2.0] * 6}
    w, b, h = [], [], []
    for seed in range(2000):
        values, factors = draw(dists, nominals, seed)
        w.append(values["plant.W"])
        b.append(values["plant.B"])
        h.append(values["actuator.H"])
        assert values["plant.W"] == 1850.0 * factors["plant.W"]
    w, b, h = np.array(w), np.array(b), np.array(h)
    assert abs(w.mean() - 1850.0) < 3 * 0.05 * 1850.0 / np.sqrt(2000)
    assert abs(w.std() / (0.05 * 1850.0) - 1.0) < 0.05
    assert 1780.0 <= b.min() and b.max() <= 1820.0 and b.max() - b.min() > 39.0
    assert h.shape == (2000, 6) and np.all((h >= -3.0) & (h <= -1.0))
    assert np.corrcoef(h[:, 0], h[:, 1])[0, 1] < 0.1  # one factor per element


def test_a_symmetric_matrix_is_drawn_symmetric_and_the_constraint_redraws_it():
    import numpy as np

    from cosim.studies.sampling import Distribution, DistributionError, draw
    from plant.parameters import VehicleParameters

    M = VehicleParameters().M.tolist()
    loose = [Distribution("plant.M", "uniform", 0.9, symmetric=True)]
    tight = [Distribution("plant.M", "uniform", 0.9, symmetric=True,
                          constraint="positive-definite")]
    indefinite = 0
    for seed in range(40):
        x = np.array(draw(loose, {"plant.M": M}, seed)[0]["plant.M"])
        y = np.array(draw(tight, {"plant.M": M}, seed)[0]["plant.M"])
        assert np.array_equal(x, x.T) and np.array_equal(y, y.T)
        indefinite += np.linalg.eigvalsh(x)[0] <= 0
        assert np.linalg.eigvalsh(y)[0] > 0
    assert indefinite > 5  # the constraint had work to do
    with pytest.raises(DistributionError, match="symmetric needs a square matrix"):
        draw([Distribution("plant.DL", "uniform", 0.1, symmetric=True)],
             {"plant.DL": [1.0] * 6}, 0)


@pytest.mark.parametrize("text, says", [
    ("gauss:0.1", "expected KIND:SPREAD"),
    ("uniform:a", "the spread 'a' is not a number"),
    ("uniform:1.5", "lets the factor reach -0.5"),
    ("uniform:0.1:sideways", "'sideways' is neither a mode"),
    ("normal:-1", "spread must be a finite number >= 0"),
    ("same", "expected same:OTHER.KEY"),
])
def test_a_distribution_that_cannot_be_drawn_is_refused_by_its_text(text, says):
    from cosim.studies.sampling import DistributionError, parse_distribution

    with pytest.raises(DistributionError, match=re.escape(says)):
        parse_distribution("plant.W", text)


def test_same_as_takes_the_draw_of_a_parameter_listed_before():
    from cosim.studies.sampling import Distribution, DistributionError, check_distributions, \
        draw, parse_distribution

    dists = [parse_distribution("plant.W", "uniform:0.3"),
             parse_distribution("plant.B", "same:plant.W")]
    values, factors = draw(dists, {"plant.W": 1850.0, "plant.B": 1800.0}, 3)
    assert factors["plant.B"] == factors["plant.W"]
    assert values["plant.B"] == 1800.0 * factors["plant.W"]
    with pytest.raises(DistributionError, match="same_as plant.W names no parameter listed "
                                                "before it"):
        check_distributions([Distribution("plant.B", same_as="plant.W")],
                            {"plant.B": 1800.0})


# -- campaigns of a scenario -------------------------------------------------------------


def _example(fmu_dir, folder):
    """The examples' campaign of CActuator3 with paths to this session's FMUs."""
    from conftest import SCENARIOS

    root = SCENARIOS.parent / "examples"
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("TEST3-CActuator3.toml", "campaign-CActuator3.toml"):
        text = (root / name).read_text().replace('"../scenarios/TEST3.toml"',
                                                  f'"{SCENARIOS / "TEST3.toml"}"')
        (folder / name).write_text(text.replace("../build/cfmus/", f"{fmu_dir}/"))
    return folder / "campaign-CActuator3.toml"


def _cli(argv):
    import contextlib
    import io

    from cosim.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def test_a_16_run_cosimulated_campaign_on_dask_equals_the_local_pool_bit_for_bit(
        fmu_dir, tmp_path, monkeypatch, written_figures):
    """The examples' campaign (TEST 3 with the FMI 3.0 C actuator, the plant
    and the actuator's poles drawn), 16 seeds through the FMUs on two local
    processes and on a Dask LocalCluster that is sent the FMU files: the
    same rows, every draw and figure equal."""
    pytest.importorskip("dask.distributed")
    import pyarrow.parquet as pq

    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    campaign = _example(fmu_dir, tmp_path / "ex")
    common = ["campaign", "run", str(campaign), "--set", "experiment.stop=0.2",
              "--metric", "steady_error=absmax:controller.e_r:0.1:0.2",
              "--metric", "sliding=max:controller.sigma:0.1:0.2", "--limit", "steady_error=1e-3",
              "--workers", "2"]
    rc, text, err = _cli(common + ["--out", str(tmp_path / "local")])
    assert rc == 0, err
    assert "16 runs asked" in text and "actuator.H" in text
    rc, _, err = _cli(common + ["--dask", "local", "--out", str(tmp_path / "dask")])
    assert rc == 0, err
    local = pq.read_table(tmp_path / "local" / "campaign.parquet").to_pylist()
    dask = pq.read_table(tmp_path / "dask" / "campaign.parquet").to_pylist()
    assert [r["seed"] for r in local] == list(range(16)) and len(dask) == 16
    for a, b in zip(local, dask):
        assert {k: v for k, v in a.items() if k not in VOLATILE} == \
            {k: v for k, v in b.items() if k not in VOLATILE}
    assert len({r["draws"] for r in local}) == 16  # sixteen different systems
    assert all(r["status"] == "ok" for r in local)
    assert all(r["steady_error_within"] == (r["steady_error"] <= 1e-3) for r in local)
    # a row's figures are the statistics of its own run: seed 5 again, alone
    from cosim.studies.systems import ScenarioSystem

    row = local[5]
    out = ScenarioSystem(campaign.parent / "TEST3-CActuator3.toml",
                         {"experiment.stop": 0.2, "experiment.output_interval": 1e-3},
                         fmu_dir).simulate(json.loads(row["draws"]),
                                           ["controller.e_r", "controller.sigma"])
    w = (out.t >= 0.1 - 1e-9) & (out.t <= 0.2 + 1e-9)
    assert row["steady_error"] == np.abs(out.signal("controller.e_r")[w]).max() > 0
    assert row["sliding"] == np.linalg.norm(out.signal("controller.sigma")[w], axis=1).max() > 0
    assert all(r["fmu_calls"] >= 5 * r["steps"] for r in local)
    h = [json.loads(r["draws"])["actuator.H"] for r in local]
    assert all(len(x) == 6 and all(-3.0 < v < -1.0 for v in x) for x in h)
    summary = json.loads((tmp_path / "local" / "summary.json").read_text())
    st = summary["metrics"]["steady_error"]
    assert summary["ok"] == 16 and st["runs"] == 16 and st["limit"] == 1e-3
    assert st["fraction_within"] == sum(r["steady_error_within"] for r in local) / 16
    assert "metrics.png" in written_figures


def test_a_failed_draw_is_recorded_with_the_fmus_message_and_the_campaign_goes_on(
        fmu_dir, tmp_path):
    """Linear damping offset by up to +-60 N s/m (DL = 70, 100, 100, 30, 50,
    50): the plant FMU refuses a negative DL at initialization; that run is
    a failed row saying so, and the other seeds run."""
    from conftest import SCENARIOS

    from cosim.studies.campaign import CampaignPlan
    from cosim.studies.metrics import Metric
    from cosim.studies.sampling import parse_distribution
    from cosim.studies.systems import ScenarioSystem

    system = ScenarioSystem(SCENARIOS / "TEST3.toml", {"experiment.stop": 0.004}, fmu_dir)
    plan = CampaignPlan.make(system, [parse_distribution("plant.DL", "uniform:60:absolute")],
                             [Metric("peak", "controller.e_r")], check=False)
    rows = Campaign(tmp_path, [plan.task(s) for s in range(8)],
                    settings=plan.describe()).run(inline=True)
    failed = [r for r in rows if r["status"] == "failed"]
    ok = [r for r in rows if r["status"] == "ok"]
    assert failed and ok
    for r in failed:
        assert "damping must be >= 0" in r["error"] and "DL[" in r["error"]
        assert min(json.loads(r["draws"])["plant.DL"]) < 0
    assert all(min(json.loads(r["draws"])["plant.DL"]) >= 0 for r in ok)
    # the runs that went on have their own figures: the largest |e_r| of each run
    for r in ok:
        out = system.simulate(json.loads(r["draws"]), ["controller.e_r"])
        assert r["peak"] == np.linalg.norm(out.signal("controller.e_r"), axis=1).max() > 0


def test_resuming_a_scenario_campaign_with_another_distribution_is_refused(fmu_dir, tmp_path):
    from conftest import SCENARIOS

    from cosim.studies.campaign import CampaignPlan
    from cosim.studies.sampling import parse_distribution
    from cosim.studies.systems import ScenarioSystem

    system = ScenarioSystem(SCENARIOS / "TEST3.toml", {"experiment.stop": 0.004}, fmu_dir)

    def campaign(spread):
        plan = CampaignPlan.make(system, [parse_distribution("plant.W", f"uniform:{spread}")],
                                 check=False)
        return Campaign(tmp_path, [plan.task(0)], settings=plan.describe())

    campaign(0.1).prepare()
    campaign(0.1).prepare()  # the same: resumes
    with pytest.raises(CampaignError,
                       match=r"distributions\[0\].spread: 0.1 then, 0.2 now.*--fresh"):
        campaign(0.2).prepare()


@pytest.mark.parametrize("text, says", [
    ('scenario = "x.toml"\ntest = "TEST3"\n', ":2: give scenario"),
    ('seeds = 5\n', ":1: seeds must be text in quotes"),
    ('[parameters]\n"plant.W" = { distribution = "gauss", spread = 0.1 }\n',
     ":2: parameter plant.W: distribution 'gauss' is unknown"),
    ('[parameters]\n"plant.W" = { spred = 0.1 }\n', ":2: parameters.plant.W: unknown keys"),
    ('[metrics]\npeak = { stat = "max" }\n', ":2: metrics.peak must be a table with signal"),
    ('[metrics]\npeak = { signal = "controller.e_r", stat = "top" }\n',
     ":2: metric peak: statistic 'top' is unknown"),
    ('scenarios = "x.toml"\n', ":1: unknown key 'scenarios'"),
    # the line of the key in its table, not of the same name in the table above it
    ('[set]\n"plant.W" = 1900.0\n\n[parameters]\n"plant.W" = { distribution = "gauss" }\n',
     ":5: parameter plant.W: distribution 'gauss' is unknown"),
    ('[set]\npeak = 1\n[metrics]\npeak = { stat = "max" }\n',
     ":4: metrics.peak must be a table with signal"),
])
def test_a_bad_campaign_file_is_refused_with_its_line_and_the_key(tmp_path, text, says):
    from cosim.studies.campaign import load_campaign_file

    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(CampaignError, match=re.escape(f"{path}{says}")):
        load_campaign_file(path)


def test_metrics_take_their_statistic_over_their_window():
    import numpy as np

    from cosim.studies.metrics import Metric, parse_metric

    t = np.linspace(0.0, 2.0, 201)
    x = np.zeros((201, 3))
    x[:, 0], x[:, 1] = 3.0, -4.0  # |x| = 5, largest element 4
    x[t > 1.5, 2] = 12.0  # |x| = 13 after 1.5 s
    assert Metric("a", "c.x", "max", (0.0, 1.0)).value(t, x) == 5.0
    assert Metric("a", "c.x", "absmax", (0.0, 1.0)).value(t, x) == 4.0
    assert Metric("a", "c.x", "max").value(t, x) == 13.0
    assert Metric("a", "c.x", "final").value(t, x) == 13.0
    assert Metric("a", "c.x", "rms", (0.0, 1.0)).value(t, x) == pytest.approx(5.0, rel=1e-12)
    assert Metric("a", "c.x", "iae", (0.0, 1.0)).value(t, x) == pytest.approx(5.0, rel=1e-12)
    assert Metric("a", "c.x", "max", (5.0, 6.0)).value(t, x) is None
    assert parse_metric("steady=absmax:controller.e_r:10:20") == \
        Metric("steady", "controller.e_r", "absmax", (10.0, 20.0))
