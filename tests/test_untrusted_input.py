"""Inputs that would make a result silently wrong are refused, with the
reason: a model description whose ports share a value, a time grid that
floating point cannot represent; a signal recorded twice is recorded once,
and ``res[...]`` has the variable's shape and order."""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import SCENARIOS, run
from cosim import CosimError
from cosim.system.settings import Settings
from cosim.system.structure import SystemStructureError


def _with_shared_value_reference(src: Path, dst: Path) -> Path:
    """A copy of the C actuator whose input cmd[2] has cmd[1]'s value reference."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                vr1 = re.search(r'name="cmd\[1\]" valueReference="(\d+)"', text)[1]
                text, n = re.subn(r'(name="cmd\[2\]" valueReference=")\d+', rf"\g<1>{vr1}", text)
                assert n == 1
                data = text.encode()
            zout.writestr(info, data)
    return dst


def test_two_inputs_with_one_value_reference_are_refused(fmu_dir, tmp_path):
    """Setting cmd[2] would overwrite cmd[1]: the run was thousands of
    newtons off and exited 0; now the FMU is refused, naming both inputs."""
    bad = _with_shared_value_reference(fmu_dir / "CActuator.fmu", tmp_path / "CActuator.fmu")
    extra = f'[components.actuator]\nfmu = "{bad}"\ninterface = "co-simulation"\n'
    with pytest.raises(CosimError, match=r"input 'cmd\[1\]' and input 'cmd\[2\]' the same value "
                       r"reference \d+ \(Real\): setting one would set the other"):
        run(fmu_dir, extra, stop=0.01)
    good = f'[components.actuator]\nfmu = "{fmu_dir / "CActuator.fmu"}"\n' \
           f'interface = "co-simulation"\n'
    assert run(fmu_dir, good, stop=0.01).stats["steps"] == 50  # the unedited FMU runs


@pytest.mark.parametrize("start, stop, step, key", [
    (1e15, 1e15 + 1.0, 2e-4, "stop"),      # doubles 0.125 s apart there
    (-1e12, -1e12 + 1.0, 1e-6, "start"),   # 1.2e-4 s apart
])
def test_a_time_grid_that_floating_point_cannot_hold_is_refused(start, stop, step, key):
    with pytest.raises(SystemStructureError, match=rf"experiment.{key}: .* floating point "
                       r"resolves times there only to .* more than a thousandth of the step"):
        Settings(start=start, stop=stop, step=step, max_steps=10**12)


def test_a_late_start_that_floating_point_holds_is_accepted():
    s = Settings(start=1e6, stop=1e6 + 0.01, step=2e-4)  # 1.2e-10 s apart: fine
    assert s.n_steps == 50


def test_a_signal_named_twice_is_recorded_once_and_vectors_keep_their_order(fmu_dir):
    res = run(fmu_dir, stop=0.01, record=["plant.r[3]", "plant.r", "plant.r", "plant.r[1]",
                                          "controller.cmd"])
    assert res.names[1:4] == ["plant.r[3]", "plant.r[1]", "plant.r[2]"]
    assert len(res.names) == len(set(res.names)) == 1 + 3 + 6
    r = res["plant.r"]
    assert r.shape == (len(res.t), 3)
    for i in range(3):
        assert np.array_equal(r[:, i], res[f"plant.r[{i + 1}]"])
    assert not np.array_equal(r[:, 0], r[:, 2])
    with pytest.raises(KeyError, match="a signal is named by a string"):
        res[3]


def test_a_run_refused_at_initialization_leaves_the_earlier_results(fmu_dir, tmp_path,
                                                                     monkeypatch, capsys):
    """A parameter the FMU rejects at initialization (``plant.W = -5``) used
    to replace a good result by an empty one; the folder is now taken over
    only when the run has started, and the message says what it holds."""
    from cosim.cli import main

    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    out = tmp_path / "out"
    base = ["run", str(SCENARIOS / "TEST3.toml"), "--stop", "0.01", "--out", str(out)]
    assert main([*base, "--no-plots"]) == 0
    (out / "attitude.png").write_bytes(b"a plot of the good run")
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"}
    assert {"result.csv", "result.npz"} <= set(before)
    capsys.readouterr()
    assert main([*base, "--set", "plant.W=-5"]) == 2
    err = capsys.readouterr().err
    assert "invalid parameter: W: must be > 0, got -5.0" in err
    assert f"{out} is as it was (it holds the earlier result.csv, result.npz)" in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"} == before
    assert main([*base, "--no-plots", "--set", "controller.a=1500"]) == 0  # a good rerun
    assert not (out / "attitude.png").exists()  # replaces the earlier run's plots


@pytest.mark.parametrize("argv, says", [
    (["sweep", "TEST3", "--grid", "plant.solver=rk4,dopri5", "--set", "plant.solver=euler"],
     "error: --set plant.solver: the grid also sweeps plant.solver"),
    (["sweep", "TEST3", "--grid", "plant.solver=rk4,dopri5", "--error-floor", "nan"],
     "error: --error-floor nan: must be a finite number >= 0"),
    (["sweep", "TEST3", "--grid", "plant.solver=rk4,dopri5", "--error-floor", "-1"],
     "error: --error-floor -1.0: must be a finite number >= 0"),
    (["campaign", "run", "--scenario", "TEST3", "--set", "experiment.stop=0.02", "--param",
      "plant.W=normal:0.05", "--metric", "late=max:controller.e_r:30:40", "--seeds", "0:2"],
     "error: metric late: window [30, 40] s lies outside the run (0 to 0.02 s)"),
])
def test_study_options_that_could_give_no_value_are_refused(fmu_dir, tmp_path, monkeypatch,
                                                            capsys, argv, says):
    """A --set the grid overrides was silently ignored, a NaN floor left the
    order column empty, a metric window outside the run gave no values; all
    exited 0.  Now refused before any run, nothing written."""
    from cosim.cli import main

    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(says) and err.count("\n") == 1, err
    assert not (out / "runs").exists()


# -- the Python API given anything ---------------------------------------------------------

import os  # noqa: E402

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

EXAMPLES = int(os.environ.get("AUV_FUZZ_EXAMPLES", "150"))
_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                     st.floats(allow_nan=True), st.text(max_size=8), st.binary(max_size=4))
_values = st.one_of(_scalars, st.lists(_scalars, max_size=3),
                    st.dictionaries(st.text(max_size=4), _scalars, max_size=2))
_keys = st.one_of(st.sampled_from(["experiment.stop", "experiment.step", "controller.a",
                                   "plant.solver", "experiment.record", "plant.nope",
                                   "controller.feedthrough", "components.plant.rate",
                                   "experiment.output_interval", "nodot"]),
                  st.text(max_size=12), st.integers())
_settings = st.dictionaries(st.sampled_from(["stop", "step", "algorithm", "record",
                                            "output_interval", "progress", "start",
                                            "max_steps", "bogus"]), _values, max_size=3)


@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(scenario=st.one_of(st.sampled_from(["TEST3", "TEST1.toml", "test4"]), _scalars),
       overrides=st.one_of(st.none(), st.dictionaries(_keys, _values, max_size=3), _values),
       kwargs=_settings,
       out_dir=st.one_of(st.none(), st.integers(), st.lists(st.text(max_size=2), max_size=1)),
       observers=st.one_of(st.just(()), st.lists(_scalars, max_size=1), _scalars))
def test_the_api_given_anything_runs_or_raises_the_packages_error(fmu_dir, scenario, overrides,
                                                                  kwargs, out_dir, observers):
    """``cosim.simulate`` either runs or raises a ``CosimError`` (of which
    ``ArgumentError`` is also a ``TypeError``): never a raw ``TypeError``,
    ``ValueError`` or ``AttributeError`` from inside the package."""
    import cosim

    kwargs = {"stop": 0.002, "max_steps": 100, **kwargs}
    try:
        res = cosim.simulate(scenario, overrides, out_dir=out_dir, fmu_dir=fmu_dir,
                             observers=observers, **kwargs)
    except CosimError:
        return
    assert res.stats["steps"] >= 1 and res.t[-1] == pytest.approx(res.t[0] + res.stats["steps"]
                                                                  * res.stats["step"])


# -- paths, files and environment variables ------------------------------------------------

def _cli(argv, capsys, monkeypatch, fmu_dir):
    from cosim.cli import main

    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_a_name_longer_than_the_file_system_takes_is_refused_in_one_line(fmu_dir, tmp_path,
                                                                        capsys, monkeypatch):
    long = tmp_path / ("x" * 300)
    rc, _, err = _cli(["run", "TEST3", "--stop", "0.01", "--no-plots", "--out", str(long)],
                      capsys, monkeypatch, fmu_dir)
    assert rc == 2 and err.count("\n") == 1
    assert "(3" in err and "a name in it is longer than the file system allows" in err


def test_links_that_lead_nowhere_are_named_for_what_they_are(fmu_dir, tmp_path, capsys,
                                                             monkeypatch):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    (tmp_path / "d").symlink_to(tmp_path / "missing.toml")
    rc, _, err = _cli(["run", str(tmp_path / "a")], capsys, monkeypatch, fmu_dir)
    assert rc == 2 and "is a loop of symbolic links" in err
    rc, _, err = _cli(["run", str(tmp_path / "d")], capsys, monkeypatch, fmu_dir)
    assert rc == 2 and f"is a symbolic link to {tmp_path / 'missing.toml'}, which does not " \
                       f"exist" in err


def _npz_cases(tmp_path, good: Path) -> dict[str, Path]:
    cases = {}
    (tmp_path / "text.npz").write_text("not an archive")
    cases["text.npz"] = tmp_path / "text.npz"
    (tmp_path / "cut.npz").write_bytes(good.read_bytes()[:200])
    cases["cut.npz"] = tmp_path / "cut.npz"
    np.savez(tmp_path / "objects.npz", names=np.array([object()], dtype=object))
    cases["objects.npz"] = tmp_path / "objects.npz"
    with np.load(good) as z:
        np.savez(tmp_path / "edited.npz", names=z["names"][:-1], units=z["units"], data=z["data"])
    cases["edited.npz"] = tmp_path / "edited.npz"
    return cases


def test_compare_given_damaged_or_edited_results_says_so(fmu_dir, tmp_path, capsys,
                                                         monkeypatch):
    """A damaged ``.npz`` was a traceback (a text file: "pickled data")."""
    rc, _, _ = _cli(["run", "TEST3", "--stop", "0.01", "--no-plots", "--out",
                     str(tmp_path / "good")], capsys, monkeypatch, fmu_dir)
    good = tmp_path / "good" / "result.npz"
    assert rc == 0
    says = {"text.npz": "it is not an .npz archive", "cut.npz": "not a readable result",
            "objects.npz": "Object arrays cannot be loaded",
            "edited.npz": "do not match its"}
    for name, path in _npz_cases(tmp_path, good).items():
        rc, _, err = _cli(["compare", str(good), str(path), "--out", str(tmp_path / "c.png")],
                          capsys, monkeypatch, fmu_dir)
        assert rc == 2 and err.startswith(f"error: {path}: ") and says[name] in err, err
        assert err.count("\n") == 1
    assert not (tmp_path / "c.png").exists()


def test_an_fmu_folder_variable_naming_a_file_is_refused(tmp_path, capsys, monkeypatch):
    from cosim.cli import main

    f = tmp_path / "file"
    f.write_text("")
    monkeypatch.setenv("AUV_FMU_DIR", str(f))
    assert main(["run", "TEST3", "--stop", "0.01", "--no-plots", "--out",
                 str(tmp_path / "o")]) == 2
    assert f"$AUV_FMU_DIR = {f} is a file, not a folder" in capsys.readouterr().err


@pytest.mark.parametrize("raw, on", [("0", False), ("false", False), (" Off ", False),
                                     ("NO", False), ("1", True), ("yes", True), ("", True),
                                     ("True", True)])
def test_switch_variables_take_the_usual_spellings(monkeypatch, raw, on):
    from plant.env import flag

    monkeypatch.setenv("AUV_TEST_SWITCH", raw)
    assert flag("AUV_TEST_SWITCH") is on


def test_a_switch_variable_with_another_value_keeps_its_default_and_says_so(monkeypatch,
                                                                            capsys):
    from plant import env

    monkeypatch.setattr(env, "_warned", set())
    monkeypatch.setenv("AUV_TEST_SWITCH", "maybe")
    assert env.flag("AUV_TEST_SWITCH") is True and env.flag("AUV_TEST_SWITCH", False) is False
    err = capsys.readouterr().err
    assert err.count("AUV_TEST_SWITCH='maybe' is not a switch") == 1


def test_the_native_loop_switch_reads_false_as_off(fmu_dir, monkeypatch):
    monkeypatch.setenv("AUV_NATIVE_LOOP", "false")
    assert run(fmu_dir, stop=0.01).stats["loop"] == "python"
    monkeypatch.setenv("AUV_NATIVE_LOOP", "on")
    assert run(fmu_dir, stop=0.01).stats["loop"] == "native"


def test_a_chain_of_extends_deeper_than_the_limit_is_refused(tmp_path):
    """Two thousand files deep was a RecursionError traceback."""
    from cosim.scenario import ScenarioError, load_scenario
    from cosim.scenario.files import MAX_EXTENDS

    (tmp_path / "s0.toml").write_text('extends = "TEST3"\n')
    for i in range(1, MAX_EXTENDS + 5):
        (tmp_path / f"s{i}.toml").write_text(f'extends = "s{i - 1}.toml"\n')
    assert load_scenario(tmp_path / f"s{MAX_EXTENDS - 2}.toml").settings.stop == 20.0
    with pytest.raises(ScenarioError, match=rf"the chain of extends is deeper than {MAX_EXTENDS} "
                       r"files; merge some of them"):
        load_scenario(tmp_path / f"s{MAX_EXTENDS + 4}.toml")


def test_perturb_refuses_a_negative_seed(capsys):
    from cosim.cli import main

    assert main(["perturb", "--seed", "-1"]) == 2
    assert "error: --seed -1: a seed is a whole number >= 0" in capsys.readouterr().err


def test_a_scenario_file_of_megabytes_is_refused_at_once(tmp_path):
    """15 MB asking for a million recorded signals took 80 s to fail."""
    from cosim.scenario import ScenarioError, load_scenario

    big = tmp_path / "big.toml"
    big.write_text('extends = "TEST3"\n[experiment]\nrecord = ['
                   + ", ".join(['"plant.r"'] * 600_000) + "]\n")
    with pytest.raises(ScenarioError, match=r"big.toml is \d+\.\d MiB: a scenario is text of a "
                       r"few kilobytes"):
        load_scenario(big)


def test_a_recording_larger_than_half_the_memory_is_refused_before_any_work(fmu_dir, tmp_path,
                                                                            monkeypatch):
    from cosim.master import recorder

    with pytest.raises(SystemStructureError, match=r"1000000 signals x 20001 rows would take "
                       r"149 GiB of memory"):
        recorder.check_recording_size(10**6, 20001)
    recorder.check_recording_size(100, 100001)  # 80 MB: fine
    monkeypatch.setattr(recorder, "memory_bytes", lambda: 64 << 10)  # a 64 KiB machine
    with pytest.raises(SystemStructureError, match=r"experiment.record: 16 signals x 502 rows"):
        run(fmu_dir, stop=0.1, output_interval=2e-4, out_dir=tmp_path / "o",
            record=["plant.r", "plant.nu", "controller.cmd", "controller.eta_tilde"])
    assert not (tmp_path / "o").exists()


def test_a_truncated_ssp_is_named_cut_short_not_described_by_an_fmu_inside_it(fmu_dir,
                                                                              tmp_path):
    """Cut inside its last FMU, an .ssp used to be reported by the members
    of that FMU ("no SystemStructure.ssd ... members: resources/plant/...")."""
    from cosim.scenario import apply_overrides, load_scenario
    from cosim.ssp import export_ssp, load_ssp

    sc = apply_overrides(load_scenario(SCENARIOS / "TEST3.toml", fmu_dir=fmu_dir),
                         {"experiment.stop": 0.01})
    whole = export_ssp(sc, tmp_path / "t.ssp")
    data = whole.read_bytes()
    assert load_ssp(whole).settings.stop == 0.01
    for cut in (len(data) // 4, len(data) // 2, len(data) - 100):
        part = tmp_path / f"cut{cut}.ssp"
        part.write_bytes(data[:cut])
        with pytest.raises(CosimError) as err:
            load_ssp(part)
        assert "resources/plant" not in str(err.value)
        assert str(part) in str(err.value)


def test_a_multi_line_failure_stays_one_row_of_the_markdown_table(tmp_path):
    """An FMU's log in a failed run's error used to break the sweep's table."""
    from cosim.studies.outputs import write_table

    rows = [{"key": "a", "status": "failed", "error": "initialization failed\n  FMU log:\n"
             "    [error] W: must be > 0 | got -5"}, {"key": "b", "status": "ok", "error": None}]
    write_table(rows, tmp_path / "t.csv", tmp_path / "t.md")
    lines = (tmp_path / "t.md").read_text().splitlines()
    assert len(lines) == 4 and all(line.count(" | ") == 2 for line in (lines[0], lines[3]))
    assert lines[2] == ("| a | failed | initialization failed FMU log: [error] W: must be > 0 "
                        "\\| got -5 |")
    import csv
    with open(tmp_path / "t.csv", newline="") as fh:
        assert next(csv.DictReader(fh))["error"] == rows[0]["error"]  # the CSV keeps it whole


def _edited_md(src: Path, dst: Path, edit) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(info, data)
    return dst


@pytest.mark.parametrize("edit, says", [
    (lambda t: t.replace('fmiVersion="2.0"', 'fmiVersion="3.0"'),
     r'says fmiVersion="3.0" but its variables are written as FMI 2.0 declares them'),
    (lambda t: re.sub(r'guid="[^"]*"', 'guid="{00000000-0000-0000-0000-000000000000}"', t),
     r"fmi2Instantiate returned error\n  FMU log:\n.*does not match this binary's.*\n  \(the FMU "
     r"made no instance: most often its modelDescription.xml guid '\{0{8}-"),
], ids=["wrong FMI version", "GUID of another build"])
def test_an_fmu_whose_description_does_not_fit_its_binary_is_named(fmu_dir, tmp_path, edit,
                                                                   says):
    """A mislabelled version gave "KeyError: 'ScalarVariable'", a foreign GUID
    fmpy's bare "Failed to instantiate model" traceback."""
    bad = _edited_md(fmu_dir / "CActuator.fmu", tmp_path / "CActuator.fmu", edit)
    extra = f'[components.actuator]\nfmu = "{bad}"\ninterface = "co-simulation"\n'
    with pytest.raises(CosimError, match=says):
        run(fmu_dir, extra, stop=0.01)


# -- a step that cannot finish ----------------------------------------------------------------

def test_a_step_of_a_billion_substeps_is_refused_at_initialization(fmu_dir):
    """``plant.substeps = 1e9`` used to run for hours, deaf to SIGTERM."""
    with pytest.raises(CosimError, match=r"substeps: 1000000000 is more than max_substeps = "
                       r"100000, the most integrator steps one communication step may take"):
        run(fmu_dir, stop=0.01, extra='[components.plant.parameters]\nsubsteps = 1000000000\n')
    res = run(fmu_dir, stop=0.0004, output_interval=2e-4,
              extra='[components.plant.parameters]\nsubsteps = 200000\n'
              'max_substeps = 200000\n')  # raised on purpose: allowed
    assert res.stats["steps"] == 2


@pytest.mark.parametrize("fast", ["1", "0"], ids=["compiled", "python"])
def test_an_adaptive_step_that_cannot_meet_its_tolerance_is_refused(fmu_dir, monkeypatch, fast):
    """``rtol = atol = 1e-300`` asked for steps of 1e-14 s, 2e10 of them a
    step; the solver now gives up after max_substeps and the step is refused
    with the reason, the state as before it."""
    monkeypatch.setenv("AUV_FMU_FAST", fast)
    extra = ('[components.plant.parameters]\nsolver = "adaptive"\nrtol = 1e-300\n'
             'atol = 1e-300\nmax_substeps = 2000\n')
    from cosim.master import SimulationError

    with pytest.raises(SimulationError, match=r"the adaptive solver took max_substeps = 2000 "
                       r"steps without reaching t \+ h") as err:
        run(fmu_dir, stop=0.01, extra=extra)
    res = err.value.result
    assert len(res.t) == 1 and res.t[0] == 0.0  # the start is kept, the failed step is not


def test_the_stepper_refuses_more_substeps_than_its_limit():
    from plant.stepping import PLANT, Stepper

    with pytest.raises(ValueError, match="substeps: 11 is more than max_substeps = 10"):
        Stepper(PLANT, 13, "rk4", substeps=11, max_substeps=10)
    assert Stepper(PLANT, 13, "adaptive", substeps=11, max_substeps=10).max_substeps == 10


def test_compare_laws_refuses_a_run_too_short_for_its_windows(capsys):
    """``--t-end 5`` ended in a traceback (an empty steady window)."""
    from cosim.cli import main

    assert main(["compare-laws", "--t-end", "5"]) == 2
    assert "error: --t-end 5: the comparison takes its steady figures from 10 s on; give --t-end 10.05" in \
        capsys.readouterr().err


def test_an_edited_unpacked_copy_of_the_fmu_sources_is_unpacked_again(tmp_path, monkeypatch,
                                                                      capsys):
    """The folder an FMU imports its physics from was used unchecked: an
    edit there changed the results.  Now its sources are hashed against its
    name; an edited copy is replaced, with one line."""
    import importlib.util
    import shutil

    from fmus import _runtime

    root = Path(__file__).resolve().parents[1]
    resources = tmp_path / "resources"
    for pkg in _runtime.PACKAGES:
        shutil.copytree(root / pkg, resources / pkg,
                        ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    first = _runtime._stable_copy(resources)
    assert first.parent == tmp_path / "cache" / "auv2sm-fmus"
    assert _runtime._stable_copy(resources) == first and capsys.readouterr().err == ""
    dyn = first / "plant" / "dynamics.py"
    dyn.write_text(dyn.read_text().replace("def ", "def _edited_", 1))
    again = _runtime._stable_copy(resources)
    assert again == first and "do not match their digest (edited or damaged)" in \
        capsys.readouterr().err
    assert dyn.read_bytes() == (resources / "plant" / "dynamics.py").read_bytes()
    assert _runtime.source_hash(again) == again.name


def test_a_home_that_cannot_be_written_still_compiles_and_caches_for_the_process(tmp_path):
    """HOME a file (read-only, missing: the same to the caches): numba could
    not cache and the command could not start ("no locator available").
    Now the kernels' cache goes to a temporary folder, removed at exit, with
    one line saying so."""
    import subprocess
    import sys

    home = tmp_path / "home"
    home.write_text("not a folder")
    env = {k: v for k, v in os.environ.items()
           if k not in ("XDG_CACHE_HOME", "AUV_NUMBA_CACHE", "AUV_NATIVE_CACHE")}
    env.update(HOME=str(home))
    code = ("from plant import jit\n"
            "def f(x):\n    return 2 * x + 1\n"
            "print(jit.njit(f)(20), jit._CACHE_DIR)\n")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    value, folder = proc.stdout.split()
    assert value == "41" and "auv2sm-numba-" in folder and not Path(folder).exists()
    assert proc.stderr.count("the compiled kernels cannot be cached in") == 1


def test_a_damaged_kernel_cache_is_compiled_again_with_one_line(tmp_path):
    """A truncated entry of numba's cache was "Failed to instantiate model"
    (an UnpicklingError inside); now it is compiled again, saying so once."""
    import subprocess
    import sys

    env = dict(os.environ, AUV_NUMBA_CACHE=str(tmp_path))
    code = ("import numpy as np\nfrom plant.quaternion import cross\n"
            "print(cross(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))[2])\n")

    def once():
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip() == "1.0"
        return proc.stderr

    assert "damaged" not in once()
    entries = list(tmp_path.glob("*/plant/quaternion.cross-*.nbc"))
    assert entries, sorted(p.name for p in tmp_path.rglob("*"))
    for f in entries:
        f.write_bytes(f.read_bytes()[:50])
    err = once()
    assert err.count("warning: the cached kernel quaternion.cross") == 1 and "damaged" in err
    assert "damaged" not in once()  # compiled again into the cache


@pytest.mark.parametrize("argv", [["ssp", "tracking", "--stop", "0.01"],
                                  ["benchmark", "--t-end", "0.01", "--repeat", "1"]])
def test_a_json_path_that_cannot_be_written_is_refused_before_the_work(tmp_path, capsys, argv):
    """``--json`` under a file: refused at once (it was a traceback after
    the whole study, its figures lost)."""
    from cosim.cli import main

    f = tmp_path / "file"
    f.write_text("")
    assert main([*argv, "--json", str(f / "out.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --json {f}: {f} is a file, not a folder") and \
        err.count("\n") == 1


def test_write_json_says_what_it_could_not_write(tmp_path):
    from cosim.bench import write_json

    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(CosimError, match=r"cannot write the figures to .*out.json: .*\(they are "
                       r"printed above\)"):
        write_json({"a": 1}, f / "out.json")


def test_a_bad_component_setting_is_named_as_it_was_given(fmu_dir):
    from cosim.scenario import apply_overrides, load_scenario

    sc = load_scenario(SCENARIOS / "TEST3.toml", fmu_dir=fmu_dir)
    with pytest.raises(CosimError, match=r'^--set components.plant.rate="x": '
                       r"components.plant.rate: must be a whole number >= 1"):
        apply_overrides(sc, {"components.plant.rate": "x"})
