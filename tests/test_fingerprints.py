"""The fingerprints that show a redesign changed nothing must see a change."""
from __future__ import annotations

import numpy as np

from cosim.bench import fingerprints as fp


def test_npz_digest_sees_one_ulp_and_ignores_metadata(tmp_path):
    data = np.linspace(0.0, 1.0, 12).reshape(4, 3)
    a, b, c = tmp_path / "a.npz", tmp_path / "b.npz", tmp_path / "c.npz"
    np.savez(a, data=data, names=np.array(["t", "x", "y"]), metadata=np.array("/here"))
    np.savez(b, data=data, names=np.array(["t", "x", "y"]), metadata=np.array("/there"))
    moved = data.copy()
    moved[2, 1] = np.nextafter(moved[2, 1], 2.0)
    np.savez(c, data=moved, names=np.array(["t", "x", "y"]), metadata=np.array("/here"))
    assert fp.npz_digest(a) == fp.npz_digest(b)
    assert fp.npz_digest(a) != fp.npz_digest(c)


def test_table_digest_ignores_only_the_volatile_columns():
    base = "key,wall_time,pid,max_error[plant.r]\nrun-1,0.5,11,1e-06\n"
    assert fp.table_digest(base) == fp.table_digest(base.replace("0.5,11", "0.7,12"))
    assert fp.table_digest(base) != fp.table_digest(base.replace("1e-06", "1.1e-06"))


def test_rows_digest_ignores_times_not_results(tmp_path):
    row = tmp_path / "seed-000000.json"
    row.write_text('{"key": "seed-000000", "sim_wall_time": 0.1, "steady_error_max": 2e-7}')
    first = fp.rows_digest([row])
    row.write_text('{"key": "seed-000000", "sim_wall_time": 0.3, "steady_error_max": 2e-7}')
    assert fp.rows_digest([row]) == first
    row.write_text('{"key": "seed-000000", "sim_wall_time": 0.3, "steady_error_max": 3e-7}')
    assert fp.rows_digest([row]) != first


def test_the_cases_cover_what_a_redesign_must_keep():
    names = " | ".join(fp.cases())
    for what in ("TEST1", "TEST2", "TEST3", "TEST4", "gauss-seidel", "multi-rate",
                 "timed events jacobi", "timed events gauss-seidel", "input derivatives",
                 "monolithic TEST1", "monolithic TEST4", "campaign rows", "sweep table"):
        assert what in names


def test_one_case_runs_and_is_repeatable(tmp_path):
    run = fp.cases()["monolithic TEST3"]
    (tmp_path / "1").mkdir()
    (tmp_path / "2").mkdir()
    assert run(tmp_path / "1") == run(tmp_path / "2")
