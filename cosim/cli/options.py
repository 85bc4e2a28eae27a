"""What several subcommands share: the parser that reports a bad command line
as one ``error:`` line, the output folder check, the progress option and the
first-use notice.

Building the parsers imports nothing but the standard library and
:mod:`cosim.errors`, so that ``auv-cosim --help`` and a mistyped command
answer at once: what a command needs (numpy, fmpy, numba, matplotlib) is
imported by the command when it runs."""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from ..errors import CosimError, path_problem, short_path

if TYPE_CHECKING:
    from ..system import Scenario

#: :data:`cosim.system.settings.ALGORITHMS`, which the parser cannot import
#: without loading the FMI layer (tests/test_cli_help.py checks they agree)
ALGORITHMS = ("jacobi", "gauss-seidel")


class UsageError(CosimError):
    """A command line that does not parse."""


class Parser(argparse.ArgumentParser):
    """``argparse`` whose errors (an unknown option, ``--step abc``) are a
    :class:`UsageError`: the command prints it as its one ``error:`` line and
    exits with 2, as for any other bad input.  Subcommand parsers are made
    of the same class."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: {message} (options: {self.prog} --help)")


def output_folder(path: str | Path, option: str = "--out") -> Path:
    """``path`` as the folder a command writes into: refused up front when
    it exists and is not a folder, instead of failing after the work."""
    out = Path(path)
    try:
        for folder in (out, *out.parents):
            if folder.exists():
                if not folder.is_dir():
                    raise UsageError(f"{option} {out}: {folder} is a file, not a folder; give "
                                     f"a folder to write the results into")
                break
    except OSError as exc:  # a name longer than the file system takes, a loop of links
        raise UsageError(f"{option} {short_path(out)}: {path_problem(exc)}; give another "
                         f"folder") from None
    return out


def json_file(path: str | Path) -> str | Path:
    """``--json PATH`` checked before the work: its folder must be one (the
    figures are written at the end)."""
    output_folder(Path(path).parent, "--json")
    return path


def add_experiment_options(parser: argparse.ArgumentParser, source: str) -> None:
    """--set, --step, --stop and --algorithm, whose defaults come from ``source``
    (``"the scenario's"``, ``"the .ssd's"``)."""
    parser.add_argument("--set", action="append", default=[], metavar="COMP.PARAM=VALUE",
                        help="set a component parameter (controller.a=1500, "
                             "plant.solver=\"rk4\") or an experiment setting (experiment.stop=5)")
    parser.add_argument("--step", type=float, help=f"macro step (s); default: {source}")
    parser.add_argument("--stop", type=float, help=f"stop time (s); default: {source}")
    parser.add_argument("--algorithm", choices=list(ALGORITHMS),
                        help="coupling: every component steps on the previous outputs (jacobi) "
                             "or in order on the newest ones (gauss-seidel); default: "
                             f"{source}, else jacobi")


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar on stderr (default: shown when stderr is a terminal)")


def with_progress(sc: Scenario, flag: bool | None) -> Scenario:
    """Without --progress/--no-progress the bar is on at a terminal, else as the
    scenario says.  Kept out of the run's recorded settings: it changes what
    is shown, not the result."""
    from ..scenario import apply_overrides

    progress = sc.settings.progress or sys.stderr.isatty() if flag is None else flag
    if progress != sc.settings.progress:
        sc = apply_overrides(sc, {"experiment.progress": progress})
    return sc


def say_if_kernels_compile() -> None:
    """Say on stderr, once, that numba is about to compile a kernel, when
    this process is about to (none in its on-disk cache or shipped for the
    current sources: the first run, or the first after the physics
    changed): 10-60 s without output otherwise.  Nothing is said where the
    kernels load (the FMUs' native library, numba's cache)."""
    from plant.jit import kernel_cache_dir, on_compile

    def say() -> None:
        print(f"compiling the numerical kernels on first use (numba; up to a minute, once; "
              f"cached in {kernel_cache_dir()})...", file=sys.stderr, flush=True)

    on_compile(say)


def experiment_flags(args: argparse.Namespace,
                     sets: dict[str, Any]) -> dict[str, str]:
    """``--step``, ``--stop``, ``--algorithm`` into ``sets`` as the experiment
    settings they are; returns how each was given, for messages."""
    flags = {}
    for key in ("step", "stop", "algorithm"):
        value = getattr(args, key, None)
        if value is not None:
            sets[f"experiment.{key}"] = value
            flags[f"experiment.{key}"] = f"--{key} {value}"
    return flags


def refused_at_start(exc: Exception, source: str, sets: dict[str, Any],
                     out: Path | None = None, specs: Any = ()) -> str | None:
    """For a run that failed before its first row and was not stopped by a
    signal, the ``error:`` text: an FMU refused what it was given (a
    parameter, a start value) or could not be instantiated.  That is bad
    input (exit code 2), not a failed run; the ``--set`` values of the
    component it names, and the scenario's ``parameters`` and ``start``
    values of that component that the message names as ``name:`` (as a
    :class:`~plant.parameters.ParameterError` does; ``specs`` are the
    components), are shown with the scenario, and what the output folder
    ``out`` still holds.  None for a run that failed later."""
    from ..master.result import Interrupted
    from ..system.structure import shown

    if isinstance(exc, Interrupted) or len(exc.result.t) > 0:
        return None
    text = str(exc)
    comp = re.search(r"component (\w+)", text)
    given = [f"--set {k}={shown(v)}" for k, v in sets.items()
             if comp and k.startswith(comp.group(1) + ".")]
    for spec in specs:
        if comp and spec.name == comp.group(1):
            given += [f"components.{spec.name}.{table}.{k} = {shown(v)}"
                      for table in ("parameters", "start")
                      for k, v in getattr(spec, table).items()
                      if re.search(rf"(?<![\w.]){re.escape(k.split('[')[0])}:", text)
                      and not {f"{spec.name}.{k}", f"{spec.name}.{table}.{k}"} & set(sets)]
    return (f"{source}{' with ' + ', '.join(given) if given else ''}: {exc}"
            f"{kept_note(out)}")


def run_execution(ex: Any, source: str, sets: dict[str, Any],
                  out: Path) -> tuple[Any, str | None, bool]:
    """Run the execution ``ex`` of ``source``: ``(result, error, refused)``.
    A failed run gives what it computed and its error; a run that an FMU
    refused before its first row is bad input (exit code 2): its ``error:``
    line is printed and ``refused`` is true."""
    from ..master import SimulationError

    try:
        return ex.run(), None, False
    except SimulationError as exc:
        refused = refused_at_start(exc, source, sets, out, getattr(ex, "specs", ()))
        if refused:
            print(f"error: {refused}", file=sys.stderr)
            return exc.result, str(exc), True
        return exc.result, str(exc), False


def kept_note(out: Any) -> str:
    """What a folder holds after a run that never started: whatever it held."""
    if out is None:
        return ""
    held = sorted(p.name for p in Path(out).glob("result.*")) if Path(out).is_dir() else []
    return (f"\n  {out} is as it was (it holds the earlier {', '.join(held)})" if held
            else "")
