"""The command line runs a TEST end to end, draws the paper's panels, and
reports bad input plainly."""
import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.studies.campaign import TOLERANCE
from cosim.studies.plots import figure_summary

from conftest import PANELS, assert_readable

def test_reference_command_writes_results_and_plots(tmp_path, capsys, written_figures):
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
    assert sorted(written_figures) == sorted(f"{n}.png" for n in PANELS)
    assert all((out / name).stat().st_size > 10_000 for name in written_figures)
    for fig in written_figures.values():
        assert_readable(fig)
        assert figure_summary(fig)["axes"][0]["title"].startswith("TEST3: ")
    # the errors on log axes against the bounds they are judged by, labelled
    fig = written_figures["position_error.png"]
    pos, att = figure_summary(fig)["axes"][1:]
    assert pos["yscale"] == att["yscale"] == "log"
    norm, bound = (line.get_ydata() for line in fig.axes[1].get_lines())
    assert norm == pytest.approx(np.linalg.norm(data["e_r"], axis=1))
    assert bound[0] == TOLERANCE and any("5e-4 m: the paper's" in x for x in pos["legend"])
    assert any("the TESTs' steady bound" in x for x in att["legend"])
    assert "whole run" in pos["title"]  # 1 s: no sample in the steady window t >= 10 s
    # sigma: three components per row, and |sigma| of each part on a log axis
    lin, ang, mag = figure_summary(written_figures["sliding_vector.png"])["axes"]
    sigma = data["sigma"][:, :3]
    assert lin["data_range"] == pytest.approx((sigma.min(), sigma.max()))
    assert mag["yscale"] == "log" and mag["lines"] == 2 and mag["ylabel"].endswith("(m/s, rad/s)")
    assert "real-time factor" in capsys.readouterr().out


def test_test1_desired_yaw_is_drawn_at_the_attitude_the_vehicle_reaches(tmp_path,
                                                                        written_figures):
    """Fossen's reference turns TEST 1 the long way, to +270 deg; the desired
    -90 deg is the same attitude and is drawn at +270 deg, within 180 deg of
    the actual yaw at every sample."""
    assert main(["reference", "TEST1", "--set", "t_end=8", "--out", str(tmp_path)]) == 0
    yaw = written_figures["attitude.png"].axes[2]
    actual, desired = (line.get_ydata() for line in yaw.get_lines())
    assert actual[-1] == pytest.approx(270.0, abs=0.5)
    assert desired[-1] == pytest.approx(actual[-1], abs=0.5)
    assert desired[0] == pytest.approx(-90.0, abs=1e-9)
    gap = np.abs(desired - actual)
    assert np.nanmax(gap) <= 180.0 and np.isnan(desired).sum() == 1  # one break, at the switch


def test_bad_override_is_a_plain_error_with_exit_code_2(tmp_path, capsys):
    rc = main(["reference", "TEST3", "--set", "controller.b=2000", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "a > b" in err and "b = 2000" in err
    assert not (tmp_path / "result.npz").exists()
    assert main(["reference", "TEST3", "--set", "nonsense"]) == 2
    assert "expected name=value" in capsys.readouterr().err


def test_the_reference_records_what_the_scenarios_record_in_the_recorders_text(tmp_path):
    """Unless told, ``reference`` writes a row every 1 ms as scenarios/TEST3.toml
    does (every Ts when 1 ms is no multiple of Ts); its CSV is the recorder's
    ``%.12g`` of the ``.npz`` arrays, byte for byte."""
    out = tmp_path / "t3"
    assert main(["reference", "TEST3", "--set", "t_end=1.0", "--no-plots", "--out",
                 str(out)]) == 0
    data = np.load(out / "result.npz")
    assert data["t"].shape == (1001,) and data["t"][1] == pytest.approx(1e-3, rel=1e-12)
    assert json.loads((out / "summary.json").read_text())["metadata"]["experiment"][
        "output_interval"] == 1e-3
    header, body = (out / "result.csv").read_bytes().split(b"\n", 1)
    rows = np.hstack([data[k].reshape(1001, -1) for k in ("t", "r", "quat", "nu", "tau", "cmd",
                                                          "sigma", "e_r", "eta_tilde", "r_d",
                                                          "q_d")])
    fmt = ",".join(["%.12g"] * rows.shape[1]) + "\n"
    assert body == "".join(fmt % tuple(r) for r in rows.tolist()).encode()
    assert len(header.split(b",")) == rows.shape[1]
    odd = tmp_path / "ts3"
    assert main(["reference", "TEST3", "--set", "t_end=0.3", "--set", "Ts=3e-4", "--no-plots",
                 "--out", str(odd)]) == 0
    assert np.load(odd / "result.npz")["t"].shape == (1001,)  # every Ts = 0.3 ms
