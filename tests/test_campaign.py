"""Claims of the Monte-Carlo campaign: failures recorded, resume, Dask = local pool."""
import json

import pytest

from cosim.studies.campaign import Campaign, CampaignError, RunSpec, parse_seeds, run_one, summarize

T_END = 0.2
VOLATILE = {"pid", "wall_time", "sim_wall_time"}


def _specs(seeds, **kw):
    return [RunSpec(seed=s, t_end=T_END, **kw) for s in seeds]


def test_failed_run_is_recorded_with_its_error_and_the_campaign_goes_on(tmp_path):
    specs = [RunSpec(0, t_end=T_END), RunSpec(1, t_end=T_END, overrides={"controller.a": -1.0}),
             RunSpec(2, t_end=T_END)]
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
    Campaign(tmp_path, _specs([0])).run(workers=1)
    with pytest.raises(CampaignError, match="seed-000000"):
        Campaign(tmp_path, [RunSpec(0, t_end=2 * T_END)]).run(workers=1)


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


def test_run_one_never_raises():
    row = run_one(RunSpec(0, t_end=T_END, Ts=3e-4))  # 0.2 s is not a whole number of 0.3 ms
    assert row["status"] == "failed" and "t_end" in row["error"]
