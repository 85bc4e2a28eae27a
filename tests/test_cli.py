"""The command line runs a TEST end to end and reports bad input plainly."""
import json

import numpy as np

from cosim.cli import main


def test_reference_command_writes_results_and_plots(tmp_path, capsys):
    out = tmp_path / "t3"
    rc = main(["reference", "TEST3", "--set", "t_end=1.0", "--set", "output_interval=0.001",
               "--out", str(out)])
    assert rc == 0
    data = np.load(out / "result.npz")
    assert data["t"].shape == (1001,) and data["t"][-1] == 1.0
    header = (out / "result.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["t", "r[1]", "r[2]", "r[3]"] and "eta_tilde" in header
    summary = json.loads((out / "summary.json").read_text())
    assert summary["metadata"]["experiment"]["output_interval"] == 0.001
    for name in ("attitude", "velocities", "quaternion", "position_error", "forces"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    assert "real-time factor" in capsys.readouterr().out


def test_bad_override_is_a_plain_error_with_exit_code_2(tmp_path, capsys):
    rc = main(["reference", "TEST3", "--set", "controller.b=2000", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "a > b" in err and "b = 2000" in err
    assert not (tmp_path / "result.npz").exists()
    assert main(["reference", "TEST3", "--set", "nonsense"]) == 2
    assert "expected name=value" in capsys.readouterr().err
