"""The command line's help is its manual's first page: every subcommand and
sub-subcommand names itself ``auv-cosim ...``, says what it does, every
option says what it does, and no help text shows reStructuredText markup.

The commands are found by walking the parsers, so a new subcommand is
checked without being listed here.  A delegated subcommand's parser is the
one its module's ``main`` actually parses with (caught as it is used), which
also covers a module that builds its parser inside ``main``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.cli import build_parser, main
from cosim.cli.main import _DELEGATED


class _Caught(Exception):
    pass


def _delegated_parser(name: str) -> argparse.ArgumentParser:
    """The parser ``auv-cosim <name>`` hands its arguments to."""
    seen: list[argparse.ArgumentParser] = []

    def spy(self, args=None, namespace=None):
        seen.append(self)
        raise _Caught

    mp = pytest.MonkeyPatch()
    mp.setattr(argparse.ArgumentParser, "parse_args", spy)
    try:
        main([name])
    except _Caught:
        pass
    finally:
        mp.undo()
    assert seen, f"auv-cosim {name}: its main() parsed no arguments"
    return seen[0]


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return {name: p for a in parser._actions if isinstance(a, argparse._SubParsersAction)
            for name, p in a.choices.items()}


def _commands() -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """Every (argv prefix, parser) of the command line, sub-subcommands included."""
    out = [((), build_parser())]
    todo = [((name,), _delegated_parser(name) if name in _DELEGATED else p)
            for name, p in _subparsers(out[0][1]).items()]
    while todo:
        path, p = todo.pop(0)
        out.append((path, p))
        todo += [(path + (name,), q) for name, q in _subparsers(p).items()]
    return out


COMMANDS = _commands()


def _help(path: tuple[str, ...], capsys) -> str:
    with pytest.raises(SystemExit) as stop:
        main([*path, "--help"])
    assert stop.value.code == 0
    return capsys.readouterr().out


def test_the_walk_finds_the_delegated_and_nested_commands():
    paths = {p for p, _ in COMMANDS}
    assert {("build-fmus",), ("hostenv",), ("campaign", "run"), ("ssp", "export")} <= paths
    assert len(paths) >= 20


@pytest.mark.parametrize("path,parser", COMMANDS,
                         ids=[" ".join(path) or "auv-cosim" for path, _ in COMMANDS])
def test_help_names_the_command_and_every_option_says_what_it_does(path, parser, capsys):
    text = _help(path, capsys)
    usage = " ".join(("usage: auv-cosim",) + path)
    assert text.startswith(usage + " ") or text.startswith(usage + "\n"), text.splitlines()[0]
    assert "``" not in text, "reStructuredText markup in the help"
    assert (parser.description or "").strip(), "no description"
    silent = [a.option_strings[0] if a.option_strings else a.dest for a in parser._actions
              if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))
              and not (a.help or "").strip()]
    assert not silent, f"options without help: {', '.join(silent)}"


def test_top_help_says_where_the_scenarios_and_the_design_are(capsys):
    text = _help((), capsys)
    assert "scenarios/" in text and "docs/design.md" in text


def test_campaign_with_every_run_finished_says_nothing_is_left_and_how_to_start_over(
        tmp_path, capsys):
    from cosim.studies.campaign import Campaign, perturbed_run

    camp = Campaign(tmp_path, [perturbed_run(seed=s, t_end=0.2) for s in (0, 1)])
    camp.prepare()
    for s in camp.specs:  # two finished runs, as an earlier invocation leaves them
        camp.record({"key": s.key, "seed": s.seed, "status": "ok", "steady_error_max": None,
                     "wall_time": 0.1})
    rc = main(["campaign", "run", "--seeds", "0:2", "--t-end", "0.2", "--out", str(tmp_path),
               "--dask", "local"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "2 finished earlier, 0 left" in out
    assert "nothing left to run" in out and "--fresh" in out and "--out" in out
    assert json.loads((tmp_path / "summary.json").read_text())["runs"] == 2


#: what a command loads when it runs and the help must not wait for
HEAVY = ("numpy", "fmpy", "matplotlib", "numba", "lxml", "pyarrow", "pythonfmu")


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["reference", "--help"],
                                  ["no-such-command"], ["run"]])
def test_help_and_a_bad_command_line_load_none_of_the_heavy_modules(argv):
    """``auv-cosim --help`` answers at once: the parser is built from the
    standard library alone, and a command line that does not parse is
    refused before any of the numerical or FMI packages is imported."""
    root = Path(__file__).resolve().parents[1]
    code = ("import sys\nfrom cosim.cli import main\ntry:\n    code = main(sys.argv[1:])\n"
            "except SystemExit as exc:\n    code = exc.code\n"
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules), code)")
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                         env=env, cwd=root, timeout=60)
    loaded, code = out.stdout.strip().splitlines()[-1].rsplit(" ", 1)
    assert loaded == "[]", out.stderr
    assert code == ("0" if "--help" in argv else "2")


def test_the_parsers_algorithms_are_the_masters():
    from cosim.cli.options import ALGORITHMS
    from cosim.system.settings import ALGORITHMS as MASTER

    assert ALGORITHMS == MASTER


#: the co-simulation's modules, which the monolithic reference never runs
FMI_SIDE = ("fmpy", "pythonfmu", "lxml", "cosim.fmi", "cosim.master.execution",
            "cosim.master.recorder", "cosim.system", "cosim.ssp", "cosim.scenario.files")


def test_the_reference_runs_without_loading_fmi_or_the_master(tmp_path):
    """``auv-cosim reference`` runs the monolithic model only: it writes its
    results without importing anything of FMI, the master's loop or the
    scenario reader (what it shares with them, the CSV writer and the
    ``--set`` parser, imports alone)."""
    root = Path(__file__).resolve().parents[1]
    code = ("import sys\nfrom cosim.cli import main\ncode = main(sys.argv[1:])\n"
            f"print(sorted(m for m in sys.modules if m.startswith({FMI_SIDE!r})), code)")
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", code, "reference", "TEST3", "--no-plots",
                          "--set", "t_end=0.2", "--out", str(tmp_path / "ref")],
                         capture_output=True, text=True, env=env, cwd=root, timeout=300)
    loaded, code = out.stdout.strip().splitlines()[-1].rsplit(" ", 1)
    assert (loaded, code) == ("[]", "0"), out.stderr
    rows = (tmp_path / "ref" / "result.csv").read_text().count("\n")
    assert rows == 1 + 201  # the header, then t = 0, 1 ms, ..., 0.2 s


def test_an_interrupt_outside_a_run_is_one_line_not_a_traceback(monkeypatch, capsys):
    """Ctrl-C while a command loads (its imports, its scenario, its FMUs),
    before a run takes it: one line and the shell's code for an interrupt."""
    import importlib

    cli = importlib.import_module("cosim.cli.main")  # the module (cosim.cli.main is its main)

    def loading(args, painters):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_run", loading)
    assert main(["run", "TEST3", "--no-plots"]) == 130
    assert capsys.readouterr().err == "error: interrupted\n"


def test_a_reader_that_stops_early_costs_no_result_and_no_traceback(tmp_path):
    """``auv-cosim reference TEST3 | head -1``: the command's later lines
    find the pipe closed (unbuffered, each line is written when printed);
    it goes on, writes every result and panel, and ends with its own status
    (0), not a traceback of a print."""
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "ref"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "reference", "TEST3",
                             "--set", "t_end=0.2", "--out", str(out)], cwd=root,
                            env={**os.environ, "PYTHONPATH": str(root), "PYTHONUNBUFFERED": "1"},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()
    proc.stdout.close()  # the reader goes: every later line meets a closed pipe
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 0, err
    assert first.startswith("TEST3: "), first
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert {"result.csv", "result.npz", "summary.json", "position_error.png"} <= \
        {p.name for p in out.iterdir()}


def test_what_is_printed_after_the_reader_went_is_dropped_and_the_work_goes_on():
    """ReaderMayGo over a pipe whose reading end is closed: more than a pipe
    holds is written and flushed without an exception, to the end."""
    import io

    from cosim.cli.main import ReaderMayGo

    reading, writing = os.pipe()
    os.close(reading)
    stream = ReaderMayGo(io.TextIOWrapper(io.FileIO(writing, "w"), write_through=True))
    for i in range(2000):
        print(f"line {i}: " + "x" * 64, file=stream)
    stream.writelines(["and more\n"] * 10)
    stream.flush()
    assert i == 1999
    stream.close()


def test_a_command_started_without_a_stdout_runs_as_one_with_it(tmp_path):
    """Started with its standard output closed (``>&-``: Python's
    ``sys.stdout`` is None), the reference writes its results and ends 0."""
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "ref"
    done = subprocess.run([sys.executable, "-m", "cosim", "reference", "TEST3", "--no-plots",
                           "--set", "t_end=0.2", "--out", str(out)], cwd=root,
                          env={**os.environ, "PYTHONPATH": str(root)}, stderr=subprocess.PIPE,
                          text=True, timeout=300, preexec_fn=lambda: os.close(1))
    assert done.returncode == 0, done.stderr
    assert (out / "result.csv").is_file()
