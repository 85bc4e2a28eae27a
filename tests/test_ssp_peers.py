"""The exported system in real SSP tools: libcosim, Ecos, fmpy's container
FMU and fmpy's simulate_ssp load an archive exported with non-default Real
and String parameters, apply them, and reproduce this master's run in the
exchange they make (cosim.bench.ssp) to 1e-9.  Each tool runs in a fresh
process, as the side-by-side benchmark runs it.

libcosimpy and ecospy are test dependencies (``pip install -e '.[test]'``;
ecospy also needs Debian's libtbb12): a tool that does not import fails its
test with how to install it."""
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from cosim.bench.side_by_side import PYTHON_FMUS, PYTHON_SUFFIX, run_fresh, unavailable
from cosim.bench.ssp import PEERS, Job, fmpy_parameter_set, prepared_job, run_master
from cosim.scenario import apply_overrides, load_scenario
from cosim.ssp import NS, SSD_NAME, export_ssp

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
STOP, STEP = 0.3, 2e-4
#: non-default values: a Real and two Strings (FMU defaults 1200, "proposed", "dopri5")
SETS = {"controller.a": 1500.0, "controller.attitude_reference": "fossen",
        "plant.solver": "rk4"}
READ = {"controller.a": "Real", "controller.attitude_reference": "String",
        "plant.solver": "String"}
SIGNALS = ([f"plant.r[{i}]" for i in range(1, 4)] + [f"plant.quat[{i}]" for i in range(1, 5)]
           + [f"plant.nu[{i}]" for i in range(1, 7)] + [f"actuator.tau[{i}]" for i in range(1, 7)])
#: each parameter whose effect over STOP is far above 1e-9 at its FMU default
#: (plant.solver is not one: rk4 and dopri5 agree to 1e-13 at this step)
DEFAULTS = {"controller.a": 1200.0, "controller.attitude_reference": "proposed"}


def _export(fmu_dir, path, sets, reverse=False):
    sc = load_scenario(SCENARIOS / "TEST3.toml", fmu_dir=fmu_dir)
    sc = apply_overrides(sc, {"experiment.stop": STOP, **sets})
    if reverse:
        sc.connections = list(reversed(sc.connections))
    return export_ssp(sc, path)


def _job(ssp, **kw):
    return Job(ssp=str(ssp), stop=STOP, step=STEP, signals=SIGNALS, **kw)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("peers")


@pytest.fixture(scope="module")
def archive(fmu_dir, work):
    return _export(fmu_dir, work / "TEST3.ssp", SETS)


@pytest.fixture(scope="module")
def masters(fmu_dir, work, archive):
    """This master on the archive in both exchanges (feedthrough honoured:
    True, zero-order hold: False), and on archives where one parameter is
    left at its FMU default (to show that a tool applied each)."""
    runs = {}
    for ft in (True, False):
        forced = None if ft else False
        runs[ft] = run_master(_job(archive, feedthrough=forced))
        for name, default in DEFAULTS.items():
            other = _export(fmu_dir, work / f"{name}-{ft}.ssp", {**SETS, name: default})
            runs[ft, name] = run_master(_job(other, feedthrough=forced))
    return runs


def _require(name):
    why = unavailable(PEERS[name])
    if why:
        pytest.fail(f"{why}; it is a test dependency: pip install -e '.[test]'")


def deviation(a, b):
    """Largest difference of the recorded signals at the times both have."""
    ka, kb = (np.round(r.t / STEP).astype(int) for r in (a, b))
    common, ia, ib = np.intersect1d(ka, kb, return_indices=True)
    assert len(common) >= round(STOP / STEP), (len(common), len(a.t), len(b.t))
    return float(np.max(np.abs(a.values[ia] - b.values[ib])))


@pytest.mark.parametrize("name", ["libcosim", "ecos", "fmpy-container"])
def test_peer_applies_the_parameters_and_matches_the_master(name, archive, masters, work):
    """libcosim and Ecos hold every output for a step (zero-order hold):
    they match this master with no feedthrough; fmpy's container copies the
    connections in the .ssd's dependency order: it matches the master's
    feedthrough exchange.  A parameter left out would put the run 1e-4 or
    more away (the runs with each parameter at its default)."""
    _require(name)
    peer = PEERS[name]
    rec, _ = run_fresh(name, prepared_job(peer, _job(archive, parameters=READ), work), work)
    assert deviation(rec, masters[peer.feedthrough]) < 1e-9
    for parameter in DEFAULTS:
        assert deviation(rec, masters[peer.feedthrough, parameter]) > 1e-4, parameter
    if name in ("libcosim", "ecos"):  # both read any variable back
        assert rec.readback == SETS
    assert np.max(np.abs(rec.values[:, SIGNALS.index("actuator.tau[1]")])) > 10.0


def test_fmpy_container_follows_the_export_order_not_the_scenarios(fmu_dir, masters, work):
    """With the scenario's connections reversed the export still writes the
    connections into the controller before those out of it, and the
    container reproduces the feedthrough exchange; with cmd copied first
    (the scenario's reversed order written as it is) it does not."""
    _require("fmpy-container")
    peer = PEERS["fmpy-container"]
    ssp = _export(fmu_dir, work / "reversed.ssp", SETS, reverse=True)
    rec, _ = run_fresh(peer.name, prepared_job(peer, _job(ssp), work), work)
    assert deviation(rec, masters[True]) < 1e-9
    cmd_first = _cmd_connections_first(ssp, work / "cmd_first.ssp")
    late, _ = run_fresh(peer.name, prepared_job(peer, _job(cmd_first), work), work)
    assert deviation(late, masters[True]) > 1.0


def _cmd_connections_first(src, dst):
    """A copy of the archive with the controller's outgoing connections
    moved to the front of <ssd:Connections>."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == SSD_NAME:
                root = etree.fromstring(data)
                box = root.find("ssd:System/ssd:Connections", NS)
                out = [c for c in box if c.get("startElement") == "controller"]
                for c in reversed(out):
                    box.remove(c)
                    box.insert(0, c)
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            zout.writestr(info, data)
    return dst


def test_simulate_ssp_sets_the_real_parameters_and_refuses_other_strings(fmu_dir, archive,
                                                                          work):
    """simulate_ssp reads no binding and cannot set a String: it is given
    the Real, Integer and Boolean values, and an archive whose Strings are
    not the FMUs' defaults is refused rather than run as another system."""
    _require("simulate_ssp")
    with pytest.raises(ValueError, match=r"controller.attitude_reference = 'fossen': fmpy.ssp "
                       r"cannot set String parameters and the FMU's default is 'proposed'"):
        fmpy_parameter_set(archive)
    reals = _export(fmu_dir, work / "reals.ssp", {"controller.a": 1500.0})
    rec, _ = run_fresh("simulate_ssp", _job(reals, parameters=READ), work)
    assert rec.readback["controller.a"] == 1500.0 and rec.readback["plant.solver"] is None
    ref = run_master(_job(reals, feedthrough=False))
    assert deviation(rec, ref) < 1e-9
    defaults = _export(fmu_dir, work / "defaults.ssp", {})
    assert deviation(rec, run_master(_job(defaults, feedthrough=False))) > 1e-4  # a applied


def test_side_by_side_benchmark_runs_everything_and_writes_consistent_json(fmu_dir, tmp_path,
                                                                           monkeypatch, capsys):
    """``auv-cosim benchmark --side-by-side`` in its short form: every run or
    a reason it was skipped, the best of the rounds, ratios to the
    monolithic run, the rows each run recorded.  Figures, not speed."""
    import json

    from cosim.cli.main import main

    for name in ("libcosim", "ecos", "simulate_ssp", "fmpy-container"):
        _require(name)
    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    out = tmp_path / "side.json"
    stop = 0.01
    assert main(["benchmark", "--side-by-side", "--t-end", str(stop), "--repeat", "1",
                 "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    r = json.loads(out.read_text())
    steps = round(stop / STEP)
    assert (r["stop_s"], r["step_s"], r["steps"], r["repeat"]) == (stop, STEP, steps, 1)
    entries, skipped = r["entries"], r["skipped"]
    assert set(entries) | set(skipped) == {"monolithic", "master", "hand-loop", *PEERS,
                                            *(n + PYTHON_SUFFIX for n in PYTHON_FMUS)}
    assert {"monolithic", "master", "hand-loop", "libcosim", "ecos", "simulate_ssp",
            "fmpy-container"} <= set(entries)
    for name, why in skipped.items():
        assert f"install: {PEERS[name].install}" in why and f"skipped {why}" in printed
    mono = entries["monolithic"]
    for name, e in entries.items():
        assert e["wall_s"] == min(e["wall_all_s"]) > 0 and len(e["wall_all_s"]) == 1
        assert e["process_s"] > e["wall_s"]
        assert e["wall_over_monolithic"] == pytest.approx(e["wall_s"] / mono["wall_s"], rel=1e-12)
        if e["stepping_s"] is not None:
            assert 0 < e["stepping_s"] <= e["wall_s"]
            assert e["stepping_over_monolithic"] == pytest.approx(
                e["stepping_s"] / mono["stepping_s"], rel=1e-12)
        recorded = name not in ("monolithic", "hand-loop")
        assert e["rows"] in ((steps, steps + 1) if recorded else (0,)), name
        if name in PEERS:
            assert e["exchange"] == ("feedthrough" if PEERS[name].feedthrough
                                     else "zero-order hold")
        assert name in printed
    assert f"written to {out}" in printed


#: TEST 3 at the paper's settings, long enough for the position error of the
#: held law to settle: from 2 s on it stays below 2e-6 m (1.5e-6 m measured;
#: 1.05e-6 m from 10 s on over 20 s, `auv-cosim ssp tracking`).  The law
#: without its b term, what these tools ran before the controller held its
#: outputs, is 2.1e-3 m off in the same window.
TRACK_STOP, TRACK_FROM = 3.0, 2.0


@pytest.fixture(scope="module")
def tracking(fmu_dir, work):
    """The paper's TEST 3 exported as it is, and this master on it holding
    every output for a step (``feedthrough = false``)."""
    from cosim.bench.exchange import SIGNALS as TRACKED

    sc = apply_overrides(load_scenario(SCENARIOS / "TEST3.toml", fmu_dir=fmu_dir),
                         {"experiment.stop": TRACK_STOP})
    ssp = export_ssp(sc, work / "TEST3-paper.ssp")
    job = Job(ssp=str(ssp), stop=TRACK_STOP, step=STEP, signals=TRACKED)
    return job, run_master(Job(**{**job.as_dict(), "feedthrough": False}))


@pytest.mark.parametrize("name", ["libcosim", "ecos", "simulate_ssp"])
def test_exported_test3_tracks_in_a_tool_that_holds_every_output(name, tracking, work):
    """A tool that reads every output after the step and applies it at the
    next gets the controller's cmd_k held over the step: the 2-SM law one
    sample late, which tracks to the paper's accuracy.  This master with
    ``feedthrough = false`` reproduces the tool to 1e-12 m in r (measured:
    1.2e-14 m; tau to 1.2e-11 N of 200 N).  Not bit for bit: the tools' time
    grids (libcosim's integer nanoseconds, Ecos's and simulate_ssp's sums of
    steps, 3e-13 s off k h at 3 s) give the trajectory's t a few ulp apart."""
    from cosim.bench.exchange import _by_step

    _require(name)
    job, hold = tracking
    rec, _ = run_fresh(name, prepared_job(PEERS[name], job, work), work)
    n = round(TRACK_STOP / STEP)
    v = _by_step(rec, STEP, n)
    t = np.arange(n + 1) * STEP
    steady = ~np.isnan(v[:, 0]) & (t >= TRACK_FROM - 1e-9)
    assert steady.sum() >= round((TRACK_STOP - TRACK_FROM) / STEP)
    assert np.max(np.abs(v[steady, 0:3] - v[steady, 3:6])) <= 2e-6
    h = _by_step(hold, STEP, n)
    both = ~np.isnan(v[:, 0])
    assert both.sum() == n
    assert np.max(np.abs(v[both, 0:3] - h[both, 0:3])) <= 1e-12  # r, m
    assert np.max(np.abs(v[both, 6:12] - h[both, 6:12])) <= 1e-9  # tau, N


def test_ssp_run_chooses_the_exchange(archive, masters, tmp_path):
    """``auv-cosim ssp run --set controller.feedthrough=false`` runs the
    exchange of the tools that hold every output; without it the
    feedthrough is honoured.  The two differ (by the one-sample delay)."""
    from cosim.cli.main import main

    got = {}
    for ft, sets in ((True, []), (False, ["--set", "controller.feedthrough=false"])):
        out = tmp_path / str(ft)
        assert main(["ssp", "run", str(archive), "--stop", str(STOP), "--step", str(STEP),
                     "--set", f"experiment.output_interval={STEP}", "--set",
                     f"experiment.record={SIGNALS!r}".replace("'", '"'), *sets,
                     "--out", str(out)]) == 0
        with np.load(out / "result.npz") as z:
            names = list(z["names"])
            got[ft] = z["data"][:, [names.index(s) for s in SIGNALS]]
        ref = masters[ft]
        k = np.round(ref.t / STEP).astype(int)
        assert np.array_equal(got[ft][k], ref.values)
    assert np.max(np.abs(got[True] - got[False])) > 1e-3
