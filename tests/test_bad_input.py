"""Bad input is refused plainly: a malformed value in any field of a scenario
file, or in any flag of ``auv-cosim run`` / ``reference`` / ``ssp run`` /
``ssp export``, gives exit code 2 and one ``error:`` line that names the
file and line (or the option), the key and what is allowed; never a
traceback, nothing written outside the output folder, nothing left in the
temporary folder.

The table-driven cases are the ones found by hand (each gave a traceback, ran
silently on with something else than was written, or reported a misleading
error).  The property-based tests replace one field of TEST 3, or one flag,
by a value drawn from wrong types and out-of-range values, and check the
outcome only: refused with one ``error:`` line, or accepted, and accepted
only when the value has the form the field needs.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cosim.cli import main

from conftest import SCENARIOS

TEST3_TEXT = (SCENARIOS / "TEST3.toml").read_text()
#: every co-simulation here runs 10 macro steps of 0.2 ms
SHORT = ["--set", "experiment.stop=0.002"]
#: examples of each property-based test; more for a longer search:
#: AUV_FUZZ_EXAMPLES=5000 python -m pytest tests/test_bad_input.py -k any_
EXAMPLES = int(os.environ.get("AUV_FUZZ_EXAMPLES", "150"))
#: and in the property-based tests at most 2000 (a drawn start of -500 s
#: would take 2.5 million): a longer run is refused as the setting says
CAPPED = ["--set", "experiment.max_steps=2000"]


# -- running the command line in this process ------------------------------------------


@pytest.fixture(scope="module")
def sandbox(fmu_dir, tmp_path_factory):
    """The project's FMUs from the session's build, a working folder and a
    temporary folder of the tests' own, so that anything a command leaves
    outside its output folder is seen."""
    root = tmp_path_factory.mktemp("bad_input")
    cwd, tmp, cases = root / "cwd", root / "tmp", root / "cases"
    for d in (cwd, tmp, cases):
        d.mkdir()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("AUV_FMU_DIR", str(fmu_dir))
        mp.setattr(tempfile, "tempdir", str(tmp))
        mp.chdir(cwd)
        yield {"cwd": cwd, "tmp": tmp, "cases": cases}


def _extracted_fmus() -> set[Path]:
    """Folders this process keeps its extracted FMUs in (removed at exit)."""
    from cosim.fmi import component

    return {Path(p) for p in component._EXTRACTED.values()}


def invoke(sandbox: dict, argv: list[str]) -> tuple[int, str, str]:
    """``auv-cosim argv`` in this process: ``(exit code, stdout, stderr)``,
    after checking that it created nothing in the working folder and left
    nothing in the temporary folder but the process's own FMU cache."""
    tmp_before = set(sandbox["tmp"].iterdir())
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    left = set(sandbox["tmp"].iterdir()) - tmp_before - _extracted_fmus()
    assert not left, f"left in the temporary folder: {sorted(map(str, left))}"
    assert not list(sandbox["cwd"].iterdir()), "wrote into the working folder"
    return rc, out.getvalue(), err.getvalue()


def assert_refused(rc: int, err: str) -> str:
    """Exit code 2 and one ``error:`` line, no traceback; returns that line."""
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, err
    return lines[0]


def case_dir(sandbox: dict) -> Path:
    return Path(tempfile.mkdtemp(dir=sandbox["cases"]))


def write(folder: Path, text: str | bytes, name: str = "s.toml") -> Path:
    p = folder / name
    p.write_bytes(text) if isinstance(text, bytes) else p.write_text(text)
    return p


def run_scenario(sandbox: dict, text: str | bytes, *flags: str) -> tuple[int, str, Path]:
    """``auv-cosim run`` on ``text`` (10 steps); ``(exit code, stderr, file)``,
    with nothing written beside the file but the output folder."""
    d = case_dir(sandbox)
    p = write(d, text)
    rc, _, err = invoke(sandbox, ["run", str(p), "--out", str(d / "out"), "--no-plots",
                                  *SHORT, *flags])
    assert {x.name for x in d.iterdir()} <= {"s.toml", "out"}
    return rc, err, p


def line_of(text: str, needle: str, nth: int = 0) -> int:
    """1-based line of the ``nth`` line of ``text`` (not a comment) that
    contains ``needle``."""
    hits = [i for i, line in enumerate(text.splitlines(), 1)
            if needle in line and not line.lstrip().startswith("#")]
    return hits[nth]


# -- the cases found by hand -------------------------------------------------------------

_EVENT = "\n[[events]]\ntime = {time}\n{action} = {{ {target} = {value} }}\n"


def _event(time: str = "0.001", action: str = "add", target: str = '"plant.tau[1]"',
           value: str = "1.0") -> str:
    return TEST3_TEXT + _EVENT.format(time=time, action=action, target=target, value=value)


def _in_table(table: str, line: str) -> str:
    """TEST 3 with ``line`` added at the top of ``[table]``."""
    head = f"[{table}]\n"
    assert head in TEST3_TEXT
    return TEST3_TEXT.replace(head, head + line + "\n", 1)


#: (case, scenario text, extra flags, the line the error points at (a text
#: on it), what the message must say)
FILE_CASES = [
    ("start = nan", TEST3_TEXT.replace("start = 0.0", "start = nan"), (), "start = nan",
     ["experiment.start: must be a finite number of seconds, got nan"]),
    ("output_interval a string", TEST3_TEXT.replace("output_interval = 1e-3",
                                                    'output_interval = "abc"'), (),
     "output_interval", ['experiment.output_interval: must be a number of seconds > 0',
                         'a whole multiple of the step 0.0002 s', 'got "abc" (a string)']),
    ("output_interval NaN", TEST3_TEXT.replace("output_interval = 1e-3", "output_interval = nan"),
     (), "output_interval", ["experiment.output_interval: must be a number", "got nan"]),
    ("output_interval longer than the run", TEST3_TEXT.replace("output_interval = 1e-3",
                                                               "output_interval = 1.0"), (),
     "output_interval", ["1.0 s is longer than the run (0.002 s)", "choose at most 0.002 s",
                         "leave it out to record every step"]),
    ("step of 1e-12 s in the file", TEST3_TEXT.replace("step = 2e-4", "step = 1e-12"), (),
     "step = 1e-12", ["experiment.step: 1e-12 s from start = 0.0 s to stop = 20.0 s is 2e+13 macro "
                      "steps",
                      "more than max_steps = 1e+08", "choose a larger step",
                      "experiment.max_steps = 20000000000000"]),
    ("substeps = 1.5", _in_table("components.plant", "substeps = 1.5"), (), "substeps = 1.5",
     ["components.plant.substeps: must be a whole number >= 1, got 1.5"]),
    ("true as a number (stop)", TEST3_TEXT.replace("stop = 20.0", "stop = true"), (),
     "stop = true", ["experiment.stop: must be a finite number of seconds, got true (a boolean)"]),
    ("true as a number (rate)", _in_table("components.actuator", "rate = true"), (),
     "rate = true", ["components.actuator.rate: must be a whole number >= 1, got true"]),
    ("true as a number (parameter)", TEST3_TEXT.replace("a = 1200.0", "a = true"), (),
     "a = true", ["parameter controller.a: a is Real: give a number, got true (a boolean)"]),
    ("true as a number (Integer parameter)", TEST3_TEXT.replace("substeps = 1 }",
                                                                "substeps = true }"), (),
     "substeps = true", ["parameter plant.substeps: substeps is Integer: give a whole number"]),
    ("start value on an output", _in_table("components.disturbance",
                                           "start = { delta = [1, 1, 1, 1, 1, 1] }"), (),
     "start = { delta", ["start value disturbance.delta: delta[1] is an output that the FMU "
                         "calculates (initial = calculated): it takes no start value"]),
    ("a vector shorter than the FMU's", TEST3_TEXT.replace("H = [-2.0, -2.0, -2.0, -2.0, -2.0, "
                                                           "-2.0]", "H = [-1.0, -3.0]"), (),
     "H = [-1.0", ["parameter actuator.H: 2 values given, but H is a vector of 6 elements "
                   "(H[1]..H[6])", 'set single elements by name ("H[1]" = ...)']),
    ("a ragged matrix", TEST3_TEXT.replace("substeps = 1 }", "substeps = 1, M = [[215.0, 80.0], "
                                           "[80.0, 265.0, 70.0]] }"), (), "M = [[",
     ["parameter plant.M: a ragged matrix: its rows have 2, 3 elements"]),
    ("rate = 0", _in_table("components.trajectory", "rate = 0"), (), "rate = 0",
     ["components.trajectory.rate: must be a whole number >= 1, got 0"]),
    ("rate < 0", _in_table("components.trajectory", "rate = -2"), (), "rate = -2",
     ["must be a whole number >= 1, got -2"]),
    ("rate a fraction", _in_table("components.trajectory", "rate = 2.5"), (), "rate = 2.5",
     ["must be a whole number >= 1, got 2.5"]),
    ('interface = "foo"', _in_table("components.plant", 'interface = "foo"'), (),
     'interface = "foo"',
     ['components.plant.interface: must be "co-simulation" or "model-exchange"', 'got "foo"']),
    ('integrator = "bogus"', _in_table("components.plant", 'integrator = "bogus"'), (),
     'integrator = "bogus"', ['components.plant.integrator: must be one of "euler", "heun", "rk4", '
                    '"dopri5"']),
    ("unknown algorithm", TEST3_TEXT.replace('algorithm = "jacobi"', 'algorithm = "newton"'), (),
     "algorithm =", ['experiment.algorithm: "newton" is unknown (choose "jacobi" or '
                     '"gauss-seidel")']),
    ("order not a list", _in_table("experiment", 'order = "plant"'), (), "order =",
     ["experiment.order: must be a list of component names", 'got "plant" (a string)']),
    ("record not a list of strings", TEST3_TEXT.replace('"plant.r", "plant.quat"',
                                                        '1, "plant.quat"'), (), "record = [",
     ['experiment.record: must be a list of "component.variable" strings']),
    ("a connection that is no string", TEST3_TEXT.replace('"plant.r -> controller.r",', "7,"), (),
     "connections = [", ["connection 7: expected 'component.variable -> component.variable'"]),
    ("a number for the parameter table", _in_table("components.disturbance", "parameters = 3"),
     (), "parameters = 3", ["components.disturbance.parameters: must be a table of variable = "
                            "value, got 3 (an integer)"]),
    ("a number for the events",
     TEST3_TEXT.replace("connections = [", "events = 3\nconnections = ["), (), "events = 3",
     ["events: must be [[events]] tables", "got 3 (an integer)"]),
    ("an event with set and add", TEST3_TEXT + '\n[[events]]\ntime = 0.001\nadd = { "plant.tau[1]" '
     '= 1.0 }\nset = { "plant.tau[2]" = 1.0 }\n', (), "[[events]]",
     ["events[0]: has both set and add; write one [[events]] table for each, with the same time"]),
    ("an event value that is a string", _event(action="set", value='"x"'), (), "[[events]]",
     ['event events[0] set plant.tau[1] at t = 0.001 s: plant.tau[1] is Real: give a number, '
      'got "x" (a string)']),
    ("an event before the start", _event(time="-1.0"), (), "[[events]]",
     ["at t = -1 s: the time is before the start (0 s)"]),
    ("an event after the stop", _event(time="12.0"), (), "[[events]]",
     ["at t = 12 s: the run never gets there", "the last starts at 0.0018 s (stop = 0.002 s)"]),
    ("an event at t = nan", _event(time="nan"), (), "[[events]]",
     ["events[0] add plant.tau[1]: time must be a finite number of seconds, got nan"]),
    ("an event on a String parameter with a number",
     _event(time="0.0", action="set", target='"controller.attitude_reference"', value="3"), (),
     "[[events]]", ["controller.attitude_reference is String: give a string in quotes, got 3"]),
    ("an unknown parameter", TEST3_TEXT.replace("lambda = 2.0", "lamda = 2.0"), (), "lamda",
     ["parameter controller.lamda: component controller (SMController) has no variable 'lamda'",
      "(parameters: a, b, lambda, k, Kp, attitude_reference)"]),
    ("a connection to a parameter", TEST3_TEXT.replace('"plant.r -> controller.r",',
                                                       '"plant.r -> trajectory.r",'), (),
     '"plant.r -> trajectory.r"',
     ["trajectory.r[1] is parameter, not an input: a parameter is set in "
      "[components.trajectory.parameters], not connected"]),
]


@pytest.mark.parametrize("text, flags, at, says", [c[1:] for c in FILE_CASES],
                         ids=[c[0] for c in FILE_CASES])
def test_a_malformed_value_in_the_file_is_refused_at_its_line(sandbox, text, flags, at, says):
    rc, err, path = run_scenario(sandbox, text, *flags)
    line = assert_refused(rc, err)
    assert line.startswith(f"error: {path}:{line_of(text, at)}: "), line
    for part in says:
        assert part in line, line
    assert not (path.parent / "out").exists()  # refused before anything was written


#: (case, flags, what the message must say, starting with the option)
FLAG_CASES = [
    ("--set an output interval that is no number", ["--set", "experiment.output_interval=abc"],
     ['--set experiment.output_interval="abc": experiment.output_interval: must be a number']),
    ("--step of 1e-12 s", ["--step", "1e-12"],
     ["--step 1e-12: experiment.step: 1e-12 s from start = 0.0 s to stop = 0.002 s is "
      "2e+09 macro steps, more "
      "than max_steps = 1e+08", "--set experiment.max_steps=2000000000"]),
    ("--step that is no number", ["--step", "abc"],
     ["auv-cosim run: argument --step: invalid float value: 'abc'"]),
    ("--step nan", ["--step", "nan"], ["--step nan: experiment.step: must be a finite number"]),
    ("--stop before the start", ["--stop", "-1"],
     ["--stop -1.0: experiment.stop: -1.0 s must be after start = 0.0 s"]),
    ("--set a vector shorter than the FMU's", ["--set", "actuator.H=[-1,-3]"],
     ["--set actuator.H=[-1, -3]: parameter actuator.H: 2 values given, but H is a vector of 6 "
      "elements"]),
    ("--set a ragged matrix", ["--set", "plant.M=" + json.dumps([[215.0] * 6] * 5 + [[1.0] * 5])],
     ["parameter plant.M: a ragged matrix: its rows have 6, 6, 6, 6, 6, 5 elements"]),
    ("--set true for a number", ["--set", "experiment.start=true"],
     ["--set experiment.start=true: experiment.start: must be a finite number of seconds, got "
      "true (a boolean)"]),
    ("--set a parameter the FMU refuses at initialization", ["--set", "controller.b=1300"],
     ["with --set controller.b=1300, components.controller.parameters.a = 1200.0: "
      "initialization failed: component controller", "a > b"]),
]


@pytest.mark.parametrize("flags, says", [c[1:] for c in FLAG_CASES],
                         ids=[c[0] for c in FLAG_CASES])
def test_a_malformed_flag_is_refused_naming_the_option(sandbox, flags, says):
    rc, err, path = run_scenario(sandbox, TEST3_TEXT, *flags)
    line = assert_refused(rc, err)
    assert says[0] in line, line
    for part in says[1:]:  # the same line, or the FMU's log under it
        assert part in err, err


def test_max_steps_is_the_explicit_permission_for_a_long_run(sandbox):
    rc, err, _ = run_scenario(sandbox, TEST3_TEXT, "--set", "experiment.max_steps=9")
    assert "is 10 macro steps, more than max_steps = 9" in assert_refused(rc, err)
    rc, err, path = run_scenario(sandbox, TEST3_TEXT, "--set", "experiment.max_steps=10")
    assert rc == 0, err
    assert (path.parent / "out" / "result.npz").exists()


def test_an_error_in_a_parent_file_points_at_the_parent(sandbox):
    d = case_dir(sandbox)
    parent = write(d, TEST3_TEXT.replace("start = 0.0", "start = nan"), "parent.toml")
    child = write(d, 'extends = "parent.toml"\n[experiment]\nstep = 2e-4\n')
    rc, _, err = invoke(sandbox, ["run", str(child), "--out", str(d / "out"), "--no-plots"])
    line = assert_refused(rc, err)
    assert line.startswith(f"error: {parent}:{line_of(parent.read_text(), 'start = nan')}: "
                           f"experiment.start: must be a finite number"), line


@pytest.mark.parametrize("content, says", [
    (b"\x00\xff\xfe\x80 binary", "not UTF-8 text (byte 0xff at byte 1); a scenario is a TOML "
                                 "text file: save it as UTF-8"),
    ('description = "caf\xe9"\n'.encode("latin-1"), "not UTF-8 text (byte 0xe9 at byte 18)"),
    (b"[experiment\nstop = 1\n", "TOML syntax error"),
], ids=["binary", "latin-1", "not TOML"])
def test_a_file_that_is_not_utf8_toml_is_refused_by_what_it_is(sandbox, content, says):
    rc, err, path = run_scenario(sandbox, content)
    line = assert_refused(rc, err)
    assert line.startswith(f"error: {path}") and says in line, line


def test_a_scenario_path_that_is_a_folder_or_a_fifo_is_refused(sandbox):
    d = case_dir(sandbox)
    rc, _, err = invoke(sandbox, ["run", str(d), "--out", str(d / "out")])
    assert f"scenario file {d} is a directory; give the .toml file" in assert_refused(rc, err)
    fifo = d / "s.toml"
    os.mkfifo(fifo)
    rc, _, err = invoke(sandbox, ["run", str(fifo), "--out", str(d / "out")])
    assert "is not a regular file (a device, FIFO or socket)" in assert_refused(rc, err)


def test_an_output_folder_that_is_a_file_is_refused_before_the_work(sandbox):
    d = case_dir(sandbox)
    p, blocker = write(d, TEST3_TEXT), write(d, "x", "blocker")
    for out in (blocker, blocker / "sub"):
        rc, _, err = invoke(sandbox, ["run", str(p), "--out", str(out), "--no-plots", *SHORT])
        assert f"--out {out}: {blocker} is a file, not a folder" in assert_refused(rc, err)


@pytest.mark.parametrize("sets, says", [
    (["actuator.H=[-1,-3]"], "--set actuator.H=[-1, -3]: actuator.H: 2 values given, but H has "
                             "6 elements: give all of them"),
    (["vehicle.M=[[1,0],[0,1,2]]"], "vehicle.M: a ragged matrix, its rows have 2, 3 elements; M "
                                    "is a 6 x 6 matrix"),
    (["controller.a=true"], "--set controller.a=true: controller.a: must be a number, got True"),
    (["output_interval=abc"], "output_interval: must be a number of seconds > 0"),
    (["Ts=1e-12"], "Ts: 1e-12 s over t_end = 20.0 s is 2e+13 steps, more than max_steps"),
    (["substeps=1.5"], "substeps: must be a whole number from 1 to 2**63 - 1, got 1.5"),
    # a whole float beyond 64 bits once passed and then broke numpy's isfinite
    (["seed=1e300"], "seed: must be a whole number from 0 to 2**63 - 1, got 1e+300"),
    (["trajectory.profile=3"], "trajectory.profile: must be a string, got 3"),
    (["vehicle=3"], "vehicle: is a parameter set; change its fields as vehicle.FIELD"),
], ids=["short vector", "ragged matrix", "true", "output interval", "tiny Ts", "substeps",
        "huge seed", "number for a string", "a group replaced"])
def test_reference_overrides_are_checked_before_any_work(sandbox, sets, says):
    d = case_dir(sandbox)
    argv = ["reference", "TEST3", "--out", str(d / "out"), "--no-plots"]
    rc, _, err = invoke(sandbox, argv + [x for s in sets for x in ("--set", s)])
    assert says in assert_refused(rc, err)
    assert not (d / "out").exists()


@pytest.fixture(scope="module")
def test3_ssp(sandbox):
    d = case_dir(sandbox)
    rc, _, err = invoke(sandbox, ["ssp", "export", str(write(d, TEST3_TEXT)), str(d / "t3.ssp"),
                                  "--set", "experiment.stop=0.002"])
    assert rc == 0, err
    return d / "t3.ssp"


@pytest.mark.parametrize("argv, says", [
    (["--set", "actuator.H=[-1]"], "--set actuator.H=[-1]: parameter actuator.H: 1 value given"),
    (["--step", "-1"], "--step -1.0: experiment.step: must be > 0 s"),
    (["--stop", "abc"], "auv-cosim ssp run: argument --stop: invalid float value: 'abc'"),
    (["--set", "experiment.record=3"], "experiment.record: must be a list of"),
], ids=["short vector", "negative step", "stop no number", "record a number"])
def test_ssp_run_flags_are_refused_like_those_of_run(sandbox, test3_ssp, argv, says):
    d = case_dir(sandbox)
    rc, _, err = invoke(sandbox, ["ssp", "run", str(test3_ssp), "--out", str(d / "out"), *argv])
    assert says in assert_refused(rc, err)


def test_ssp_export_names_the_option_and_writes_no_archive(sandbox):
    d = case_dir(sandbox)
    p = write(d, TEST3_TEXT)
    rc, _, err = invoke(sandbox, ["ssp", "export", str(p), str(d / "x.ssp"),
                                  "--set", "plant.M=[[1,2],[3]]"])
    assert "--set plant.M=[[1, 2], [3]]: parameter plant.M: a ragged matrix" in \
        assert_refused(rc, err)
    assert sorted(x.name for x in d.iterdir()) == ["s.toml"]


# -- the property: any field, any wrong value ------------------------------------------


class Form:
    """What a field accepts, to judge an accepted value (exit code 0): of the
    field's form; its range is not judged here."""

    def __init__(self, kind: str, choices: tuple = (), shape: tuple[int, ...] | None = None,
                 item: "Form | None" = None, optional: bool = False) -> None:
        self.kind, self.choices, self.shape, self.item = kind, choices, shape, item
        self.optional = optional  # None (JSON null, from --set) means the default

    def fits(self, v: Any) -> bool:
        if v is None:
            return self.optional
        number = isinstance(v, (int, float)) and not isinstance(v, bool)
        if self.kind == "number":
            return number and not math.isnan(v)
        if self.kind == "fault":  # a number, NaN allowed: an event may inject a fault
            return number
        if self.kind == "bool":
            return isinstance(v, bool)
        if self.kind == "text":
            return isinstance(v, str)
        if self.kind == "choice":
            return isinstance(v, str) and v in self.choices
        if self.kind == "table":
            return isinstance(v, dict)
        if self.kind == "list":
            return isinstance(v, list) and all(self.item.fits(x) for x in v)
        if self.kind == "array":  # a vector or matrix of numbers of exactly this shape
            if len(self.shape) == 2:
                return (isinstance(v, list) and len(v) == self.shape[0]
                        and all(Form("array", shape=self.shape[1:]).fits(r) for r in v))
            return (isinstance(v, list) and len(v) == self.shape[0]
                    and all(Form("number").fits(x) for x in v))
        return False  # "never"


NUMBER, BOOL, TABLE, NEVER = Form("number"), Form("bool"), Form("table"), Form("never")


def choice(*values: str) -> Form:
    return Form("choice", values)


def array(*shape: int) -> Form:
    return Form("array", shape=shape)


_BASE = tomllib.loads(TEST3_TEXT)
_BASE["events"] = [{"time": 0.001, "add": {"plant.tau[1]": 1.0}}]
_COMPONENT_KEYS = {"fmu": None, "rate": NUMBER, "interface": choice("co-simulation"),
                   "integrator": choice("euler", "heun", "rk4", "dopri5"),
                   "substeps": NUMBER, "feedthrough": BOOL, "parameters": TABLE, "start": TABLE}
_PARAMETERS = {
    ("trajectory", "profile"): choice("constant", "A", "B"), ("trajectory", "axis"): array(3),
    ("trajectory", "theta"): NUMBER, ("trajectory", "r"): array(3), ("trajectory", "T"): NUMBER,
    ("controller", "a"): NUMBER, ("controller", "b"): NUMBER, ("controller", "lambda"): NUMBER,
    ("controller", "k"): NUMBER, ("controller", "attitude_reference"): choice("proposed", "fossen"),
    ("actuator", "H"): array(6), ("plant", "solver"): choice("euler", "heun", "rk4", "dopri5",
                                                              "adaptive"),
    ("plant", "substeps"): NUMBER, ("plant", "M"): array(6, 6), ("plant", "W"): NUMBER,
    ("disturbance", "amplitude"): array(6),
}
#: every key of [experiment], every component key, parameters, events,
#: connections and record: the path of keys in the document -> its form
FIELDS: dict[tuple, Form] = {
    ("experiment", "start"): NUMBER, ("experiment", "stop"): NUMBER,
    ("experiment", "step"): NUMBER, ("experiment", "algorithm"): choice("jacobi", "gauss-seidel"),
    ("experiment", "output_interval"): Form("number", optional=True),
    ("experiment", "record"): Form("list", item=choice(*_BASE["experiment"]["record"])),
    ("experiment", "record", 0): choice(*_BASE["experiment"]["record"]),
    # an order lists the five components, which no drawn value does
    ("experiment", "order"): Form("never", optional=True),
    ("experiment", "algebraic_loops"): choice("error", "iterate"),
    ("experiment", "loop_tolerance"): NUMBER, ("experiment", "loop_max_iterations"): NUMBER,
    ("experiment", "progress"): BOOL, ("experiment", "max_steps"): NUMBER,
    ("connections",): Form("list", item=choice(*_BASE["connections"])),
    ("connections", 4): choice(_BASE["connections"][4]),
    ("events",): Form("list", item=NEVER), ("events", 0, "time"): NUMBER,
    ("events", 0, "add"): TABLE, ("events", 0, "add", "plant.tau[1]"): Form("fault"),
    ("events", 0, "set"): NEVER,  # beside add
    ("description",): Form("text"), ("plot",): TABLE,
    **{("components", c, k): (f or choice(_BASE["components"][c]["fmu"]))
       for c in _BASE["components"] for k, f in _COMPONENT_KEYS.items()},
    **{("components", c, "parameters", p): f for (c, p), f in _PARAMETERS.items()},
}

_NUMBERS = [math.nan, math.inf, -math.inf, 0, 0.0, -1, -1e-3, 1.5, 3, 7, 2**31, 2**63 - 1,
            1e300, -1e300, 1e-300, 5e-4, 0.0021]
_TEXTS = ["", "abc", "nan", "true", "1e-3", "plant.r", "plant.r -> controller.r", "jacobi",
          "rk7", "co-simulation", "A", "fossen", "ünïcode", "a\nb"]
_SCALARS = st.one_of(st.sampled_from(_NUMBERS), st.booleans(), st.sampled_from(_TEXTS),
                     st.integers(-3, 12), st.floats(-1e3, 1e3))
WRONG_VALUES = st.one_of(
    _SCALARS,
    st.lists(st.one_of(st.sampled_from(_NUMBERS), st.integers(-3, 3)), max_size=8),
    st.lists(st.lists(st.integers(-3, 3), max_size=7), min_size=1, max_size=7),
    st.lists(st.sampled_from(_TEXTS + ["plant.quat", "controller.cmd"]), max_size=3),
    st.lists(_SCALARS, max_size=3),
    st.dictionaries(st.sampled_from(["a", "x", "plant.tau[2]", "1"]), _SCALARS, max_size=2),
)


def _key(k: Any) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", str(k)) else json.dumps(k)


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"


def toml_text(doc: dict) -> str:
    """``doc`` as a scenario file: values first, then tables, then arrays of tables."""
    lines: list[str] = []

    def table(prefix: str, t: dict) -> None:
        arrays = {k: v for k, v in t.items()
                  if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}
        tables = {k: v for k, v in t.items() if isinstance(v, dict)}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in t.items():
            if k not in arrays and k not in tables:
                lines.append(f"{_key(k)} = {toml_value(v)}")
        for k, v in tables.items():
            table(f"{prefix}.{_key(k)}" if prefix else _key(k), v)
        for k, items in arrays.items():
            for item in items:
                lines.append(f"[[{prefix + '.' if prefix else ''}{_key(k)}]]")
                lines.extend(f"{_key(a)} = {toml_value(b)}" for a, b in item.items())

    table("", doc)
    return "\n".join(lines) + "\n"


def replaced(path: tuple, value: Any) -> dict:
    doc = json.loads(json.dumps(_BASE))
    node = doc
    for k in path[:-1]:
        node = node[k] if isinstance(k, int) else node.setdefault(k, {})
    node[path[-1]] = value
    return doc


def test_the_written_scenario_is_test3():
    assert tomllib.loads(toml_text(_BASE)) == _BASE
    assert toml_text(replaced(("experiment", "start"), math.nan)).count("start = nan") == 1


#: a field that another of the base scenario needs, and what the refusal of
#: the other says instead of naming the field: the base's event adds a bias
#: to plant.tau[1], which only a connected input takes
NEEDED_BY = {"connections": "plant.tau[1] is not connected"}
#: how a message names one entry of a table of variables (``parameter controller.a: ...``,
#: ``start value plant.r[1]: ...``): naming the entry names the field
ENTRY = {"parameters": r"^error: .*\bparameter \w+\.\S+: ",
         "start": r"^error: .*\bstart value \w+\.\S+: "}


def judge(rc: int, err: str, form: Form, value: Any, name: str) -> None:
    """Refused with one ``error:`` line; accepted only when the value is of the
    field's form; a run that started may fail (exit code 1) only as a run
    does: an FMU's error or a non-finite signal, at a time, results kept.
    A value of the field's form that is refused is out of the field's range,
    and the message says so by naming the field ``name``."""
    if rc == 0:
        assert form.fits(value), f"accepted {value!r}"
    elif rc == 1:
        assert form.fits(value), f"ran with {value!r}: {err}"
        assert re.search(r"^error: (component \w+: \w+ returned \w+|signal \S+ is \S+) at t = ",
                         err, re.M), err
        assert "the results up to the failure are in" in err and "Traceback" not in err
    else:
        line = assert_refused(rc, err)
        if form.fits(value):
            assert (name in err or (name in NEEDED_BY and NEEDED_BY[name] in err)
                    or (name in ENTRY and re.search(ENTRY[name], err, re.M))), \
                f"{value!r} of the form of {name} refused without naming it: {line}"


def field_name(path: tuple) -> str:
    """The name a message about the field at ``path`` gives it: its last key."""
    return str([k for k in path if isinstance(k, str)][-1])


#: values in range of fields of each form: each runs (exit code 0), so a
#: checker that refused a valid value fails here, not only one that let a
#: wrong one through
VALID = [("experiment", "step", 1e-4), ("experiment", "algorithm", "gauss-seidel"),
         ("experiment", "output_interval", 4e-4), ("experiment", "loop_tolerance", 1e-8),
         ("experiment", "max_steps", 200_000), ("components", "controller", "rate", 2),
         ("components", "plant", "parameters", "solver", "rk4"),
         ("components", "actuator", "parameters", "H", [-2.0] * 6),
         ("components", "controller", "parameters", "a", 1500),
         ("components", "trajectory", "parameters", "profile", "A")]


@pytest.mark.parametrize("case", VALID, ids=lambda c: ".".join(map(str, c[:-1])))
def test_a_field_with_a_value_in_its_range_runs(sandbox, case):
    *path, value = case
    assert FIELDS[tuple(path)].fits(value)
    rc, err, _ = run_scenario(sandbox, toml_text(replaced(tuple(path), value)), *CAPPED)
    assert rc == 0, err


def test_a_refusal_of_a_value_of_the_fields_form_names_the_field():
    """The judge of the property-based tests: exit 2 passes for a value of
    the wrong form, and for one of the right form only if the message names
    the field (its range), never a silent refusal of a valid value."""
    refused = "error: experiment.step: must be > 0 s, got -1.0\n"
    judge(2, refused, NUMBER, -1.0, "step")
    judge(2, "error: bad\n", NUMBER, "abc", "step")
    with pytest.raises(AssertionError, match="refused without naming it"):
        judge(2, "error: something else\n", NUMBER, 1e-4, "step")
    table = FIELDS[("components", "controller", "parameters")]
    judge(2, "error: s.toml:24: parameter controller.a: a is Real: NaN is no value to set "
             "(give a number)\n", table, {"a": math.nan}, "parameters")
    with pytest.raises(AssertionError, match="refused without naming it"):
        judge(2, "error: s.toml:24: a is Real: NaN is no value\n", table, {"a": math.nan},
              "parameters")


@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(path=st.sampled_from(sorted(FIELDS, key=repr)), value=WRONG_VALUES)
# a start value the FMU refuses at initialization: the message names the scenario's field
@example(path=("components", "controller", "start"), value={"a": math.inf})
# a parameter the master refuses before the run: the message names the entry of the table
@example(path=("components", "controller", "parameters"), value={"a": math.nan})
def test_any_field_of_a_scenario_with_a_wrong_value(sandbox, path, value):
    text = toml_text(replaced(path, value))
    rc, err, _ = run_scenario(sandbox, text, *CAPPED)
    judge(rc, err, FIELDS[path], value, field_name(path))


#: flags and the form of their value (``--set`` of a parameter: that of the field)
FLAGS = {"--step": NUMBER, "--stop": NUMBER, "--algorithm": choice("jacobi", "gauss-seidel"),
         **{f"--set experiment.{path[1]}": f for path, f in FIELDS.items()
            if path[0] == "experiment" and len(path) == 2 and path[1] != "stop"},
         **{f"--set {c}.{p}": f for (c, p), f in _PARAMETERS.items()}}
_RAW = st.one_of(st.sampled_from(["nan", "inf", "-inf", "-1", "0", "abc", "", "true", "null",
                                  "1e-12", "1e300", "1.5", "0.0021", '"rk4"', '"A"', "[1, 2]",
                                  "[[1], [2, 3]]", '{"a": 1}', "[-2,-2,-2,-2,-2,-2]",
                                  "[1,1,1]", "2e-4", "gauss-seidel"]),
                 WRONG_VALUES.map(json.dumps))


@settings(max_examples=EXAMPLES // 2, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(flag=st.sampled_from(sorted(FLAGS)), raw=_RAW)
def test_any_flag_of_run_with_a_wrong_value(sandbox, flag, raw):
    option, _, key = flag.partition(" ")
    argv = [option, f"{key}={raw}"] if key else [option, raw]
    rc, err, _ = run_scenario(sandbox, TEST3_TEXT, *CAPPED, *argv)
    try:
        value = float(raw) if not key else json.loads(raw)
    except ValueError:
        value = raw
    if option == "--algorithm":
        value = raw
    judge(rc, err, FLAGS[flag], value, (key or option.lstrip("-")).rpartition(".")[2])


#: ``auv-cosim reference --set``: settings and parameters -> the form of their value
REFERENCE_SETS = {
    "Ts": NUMBER, "integrator": choice("euler", "heun", "rk4", "dopri5", "adaptive"),
    "substeps": NUMBER, "rtol": NUMBER, "atol": NUMBER, "output_interval": Form("number",
                                                                              optional=True),
    "seed": Form("number", optional=True), "spread": NUMBER,
    "buoyancy": choice("joint", "independent"), "max_steps": NUMBER, "name": Form("text"),
    "vehicle.M": array(6, 6), "vehicle.DL": array(6), "vehicle.W": NUMBER,
    "actuator.H": array(6), "controller.a": NUMBER, "controller.lam": NUMBER,
    "controller.attitude_reference": choice("proposed", "fossen"),
    "trajectory.profile": choice("constant", "A", "B"), "trajectory.axis": array(3),
    "disturbance.amplitude": array(6), "vehicle": NEVER,
}


@settings(max_examples=EXAMPLES // 3, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(key=st.sampled_from(sorted(REFERENCE_SETS)), raw=_RAW)
def test_any_override_of_reference_with_a_wrong_value(sandbox, key, raw):
    d = case_dir(sandbox)
    rc, _, err = invoke(sandbox, ["reference", "TEST3", "--out", str(d / "out"), "--no-plots",
                                  "--set", "t_end=0.002", "--set", "max_steps=2000",
                                  "--set", f"{key}={raw}"])
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    if rc == 0:
        assert REFERENCE_SETS[key].fits(value), f"accepted {key}={raw}"
    elif rc == 1:  # the run failed as a run does, its results kept
        assert REFERENCE_SETS[key].fits(value) and "Traceback" not in err, err
    else:
        assert_refused(rc, err)
        assert not (d / "out").exists()
