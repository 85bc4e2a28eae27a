"""Command line of the project: ``auv-cosim --help``.

Each command imports what it needs when it runs (see :mod:`.options`)."""
from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import Any, Sequence

from ..errors import CosimError
from .options import (
    Parser, UsageError, add_experiment_options, add_progress_option, experiment_flags,
    json_file, output_folder, run_execution, say_if_kernels_compile, with_progress,
)


def _cmd_reference(args: argparse.Namespace) -> int:
    # the processes that draw the panels get ready while the reference runs
    with painters_for(args) as painters:
        return _reference(args, painters)


def _reference(args: argparse.Namespace, painters: Any) -> int:
    from plant.parameters import ParameterError

    from ..master.native.csvtext import write_csv
    from ..reference.experiments import experiment, recorded_as_the_scenarios
    from ..reference.monolithic import simulate
    from ..scenario import parse_sets

    overrides = parse_sets(args.set)
    try:
        ex = recorded_as_the_scenarios(experiment(args.test, overrides))  # validates first
    except ParameterError as exc:
        raise ParameterError(_set_that_gave(str(exc), overrides) + str(exc)) from None
    out = output_folder(args.out or f"results/{ex.name}-reference")
    say_if_kernels_compile()
    res = simulate(ex)
    paths = res.save(out, write_csv)
    summary = res.summary()
    print(f"{ex.name}: {res.stats['steps']} steps of Ts = {ex.Ts:g} s with {ex.integrator} "
          f"in {res.wall_time:.2f} s (real-time factor {ex.t_end / res.wall_time:.1f})")
    if summary["steady_position_error_norm_max"] is not None:
        print(f"  steady state (t >= 10 s): max |r - r_d| = "
              f"{summary['steady_position_error_norm_max']:.3g} m, "
              f"max 1 - |eta~| = {summary['steady_one_minus_abs_eta_max']:.3g}")
    print(f"  final attitude error {summary['final_attitude_error_rad']:.3g} rad")
    print(f"  results: {paths['npz']}, {paths['csv']}, {paths['summary']}", flush=True)
    if painters is not None:
        pngs = painters.draw(res, out, title=ex.name, saved=paths["npz"])
        print(f"  plots: {', '.join(str(p) for p in pngs)}")
    if res.failure:
        print(f"error: {ex.name}: {res.failure}", file=sys.stderr)
        return 1
    return 0


def painters_for(args: argparse.Namespace) -> Any:
    """The processes that will draw the command's panels, started now (as
    a context manager; none with ``--no-plots``, which imports no plotting)."""
    if args.no_plots:
        return contextlib.nullcontext()
    from ..studies.plots import Painters

    return Painters.start()


def _set_that_gave(message: str, overrides: dict[str, Any]) -> str:
    """``--set controller.a=-5: `` when the message is about that override
    (it starts with its name, ``controller.a:`` or ``a:``), else nothing."""
    from ..system.structure import shown

    for key, value in overrides.items():
        if message.startswith((f"{key}:", f"{key.rpartition('.')[2]}:")):
            return f"--set {key}={shown(value)}: "
    return ""


def _cmd_benchmark(args: argparse.Namespace) -> int:
    if args.against and not args.commands:
        raise UsageError(f"--against {args.against}: another checkout is timed only with "
                         f"--commands (auv-cosim benchmark --commands --against "
                         f"{args.against})")
    if args.commands:
        from ..bench.commands import main as commands

        commands(repeat=args.repeat, json_path=json_file(args.json or "results/commands.json"),
                 against=args.against)
        return 0
    t_end = args.t_end if args.t_end is not None else (2.0 if args.side_by_side else 20.0)
    if args.side_by_side:
        from ..bench.side_by_side import main as side_by_side

        side_by_side(stop=t_end, repeat=args.repeat,
                     json_path=json_file(args.json or "results/side_by_side.json"))
        return 0
    from ..bench.reference import main as bench

    if args.me_scenario and not args.no_cosim:  # a user's case, checked before the work
        from ..bench.model_exchange import model_exchange_components

        model_exchange_components(args.me_scenario)
    bench(t_end=t_end, repeat=args.repeat,
          json_path=json_file(args.json or "results/benchmark.json"),
          cosim=not args.no_cosim, me_scenario=args.me_scenario)
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    # the processes that draw the panels get ready while the FMUs load and step
    with painters_for(args) as painters:
        return _run(args, painters)


def _run(args: argparse.Namespace, painters: Any) -> int:
    from ..master import Execution
    from ..scenario import apply_overrides, load_scenario, parse_sets
    from ..scenario.files import located
    from ..system import SystemStructureError

    sc = load_scenario(args.scenario)
    sets = parse_sets(args.set)
    flags = experiment_flags(args, sets)
    sc = apply_overrides(sc, sets, flags)
    sc = with_progress(sc, args.progress)
    name = Path(args.scenario).stem
    out = output_folder(args.out or f"results/{name}")
    st = sc.settings
    try:
        ex = Execution.from_scenario(sc, out_dir=out,
                                     metadata={"scenario": str(args.scenario), "set": sets})
    except SystemStructureError as exc:
        raise located(exc, sc.path, sets, flags) from None
    say_if_kernels_compile()
    print(f"{name}: {len(sc.components)} components, {st.n_steps} steps of {st.step:g} s, "
          f"{st.algorithm}")
    res, failed, refused = run_execution(ex, str(args.scenario), sets, out)
    if refused:
        return 2
    _report_run(res, st)
    if painters is not None and len(res.t) > 1:  # a run that failed is drawn too
        failed = failed or _plot_run(painters, res, sc.plot, out, name)
    if failed:
        print(f"error: {failed}", file=sys.stderr)
        print(f"  the results up to the failure are in {out}", file=sys.stderr)
        return 1
    return 0


def _report_run(res: Any, st: Any) -> None:
    """The run's lines: its stepping time, files, early end and the TESTs'
    steady-state figures."""
    steps = res.stats.get("steps", 0)
    loop = res.stats.get("loop_s") or res.wall_time
    rtf = steps * st.step / loop if loop > 0 else float("nan")
    print(f"  {steps} steps in {loop:.2f} s of stepping (real-time factor {rtf:.1f}), "
          f"{res.wall_time:.2f} s with loading and initialization")
    if res.paths:
        print(f"  results: {', '.join(str(p) for p in res.paths.values())}")
    if res.stats.get("terminated"):
        print(f"  ended before stop = {st.stop:g} s: {res.stats['terminated']}")
    steady = res.t >= st.start + 10.0 - 1e-9  # the TESTs settle within 10 s of the start
    if steady.any() and {"controller.e_r[1]", "controller.eta_tilde"} <= set(res.names):
        import numpy as np

        pos = np.max(np.linalg.norm(res["controller.e_r"][steady], axis=1))
        eta = np.max(1.0 - np.abs(res["controller.eta_tilde"][steady]))
        print(f"  steady state (t >= {st.start + 10.0:g} s): max |r - r_d| = {pos:.3g} m, "
              f"max 1 - |eta~| = {eta:.3g}")


def _plot_run(painters: Any, res: Any, plot: Any, out: Path, name: str) -> str | None:
    """Draw the paper's panels of a run into ``out`` by ``painters``; what
    failed, or None."""
    from ..studies.plots import PaperSignals

    signals = PaperSignals.from_result(res, plot)
    if signals.missing:
        print(f"  no paper panels: not recorded: {', '.join(signals.missing)}")
        return None
    try:
        pngs = painters.draw(signals, out, title=name, saved=res.paths.get("npz"), mapping=plot)
    except OSError as exc:  # a full disk or a folder gone: the results stand
        return f"cannot write the plots into {out}: {exc.strerror or exc}"
    print(f"  plots: {', '.join(str(p) for p in pngs)}")
    return None


def plant_parameters_toml(seed: int, buoyancy: str = "joint") -> str:
    """The TEST-4 plant parameters of ``seed`` as a scenario table."""
    from plant.parameters import VehicleParameters

    v, _ = VehicleParameters().perturbed(seed, buoyancy=buoyancy)

    def fmt(a: Any) -> str:
        if hasattr(a, "ndim") and a.ndim == 2:
            return "[" + ", ".join(fmt(row) for row in a) + "]"
        if hasattr(a, "ndim"):
            return "[" + ", ".join(repr(float(x)) for x in a) + "]"
        return repr(float(a))

    lines = [f"# TEST 4 plant, seed {seed}: every parameter times a factor in [0.7, 1.3]",
             f"# (auv-cosim perturb --seed {seed})", "[components.plant.parameters]"]
    for name in ("M", "DL", "DQ", "rG", "rB", "W", "B"):
        lines.append(f"{name} = {fmt(getattr(v, name))}")
    return "\n".join(lines) + "\n"


def _cmd_perturb(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: a seed is a whole number >= 0 (numpy's "
                         f"generators take no negative seed), as in a campaign's --seeds")
    print(plant_parameters_toml(args.seed, args.buoyancy), end="")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from ..studies.plots import load_run, plot_comparison

    runs = [load_run(p) for p in args.runs]
    labels = args.labels or [str(p) for p in args.runs]
    if len(labels) != len(runs):
        raise UsageError(f"--labels: {len(labels)} labels for {len(runs)} runs")
    path = plot_comparison(runs, labels, args.out)
    print(f"overlay of {len(runs)} runs: {path}")
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from ..reference.experiments import TESTS

    for name, ex in TESTS.items():
        print(f"{name:7s} trajectory {ex.trajectory.profile}, attitude reference "
              f"{ex.controller.attitude_reference}" + (f", perturbed (seed {ex.seed})"
                                                       if ex.seed is not None else ""))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="auv-cosim",
        description="Second-order sliding-mode AUV tracking (Bartolini & Pisano) as FMI "
        "co-simulation components: run scenarios of FMUs, the monolithic reference, "
        "benchmarks, and build the FMUs.",
        epilog="Scenarios: scenarios/TEST1-4.toml (the paper's TESTs).  Design: docs/design.md.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("reference", help="run a TEST with the monolithic reference (no FMI)",
                       description="Run one of the paper's TESTs with the monolithic "
                       "reference; write result.npz, result.csv, summary.json and plots.  "
                       "Rows are recorded every 1 ms, as scenarios/TEST3.toml records them "
                       "(every Ts when 1 ms is not a multiple of it); --set "
                       "output_interval=2e-4 records every sample of the TESTs' Ts.")
    r.add_argument("test", help="TEST1, TEST2, TEST3, TEST3B or TEST4")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a setting (Ts, t_end, integrator, substeps, seed, "
                   "output_interval, ...) or a parameter as group.field (controller.a, "
                   "vehicle.W, trajectory.profile, disturbance.amplitude=[0,0,0,0,0,0], ...)")
    r.add_argument("--out", help="output folder (default results/<TEST>-reference)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG panels")
    r.set_defaults(func=_cmd_reference)

    b = sub.add_parser("benchmark", help="time the monolithic reference and the co-simulation "
                       "master against a hand-written loop, or everything side by side "
                       "(prints, writes JSON)",
                       description="Time TEST 3 (Ts = 0.2 ms, dopri5) with the monolithic "
                       "reference: in this process, in a fresh process loading the cached "
                       "kernels, with every integrator, and uncompiled; then (unless "
                       "--no-cosim) the co-simulation master on the project's FMUs against a "
                       "hand-written loop making the same FMI calls, and a scenario with "
                       "model-exchange components (--me-scenario) integrated by the master "
                       "beside the same FMUs as co-simulation.  With --side-by-side: "
                       "the monolithic reference, this master on the exported .ssp, the hand "
                       "loop and the SSP tools installed (libcosim, Ecos, fmpy's simulate_ssp "
                       "and container, fmu-manipulation-toolbox's container), each in a fresh "
                       "process timed from loading to the end of the run, best of --repeat "
                       "alternating rounds, as ratios to the monolithic run.  Prints the "
                       "figures and writes them as JSON.")
    b.add_argument("--t-end", type=float,
                   help="simulated time (s), default 20 (2 with --side-by-side)")
    b.add_argument("--repeat", type=int, default=3, help="timed repetitions (best is kept)")
    b.add_argument("--json", help="JSON output file (default results/benchmark.json, "
                   "results/side_by_side.json with --side-by-side, results/commands.json "
                   "with --commands)")
    b.add_argument("--no-cosim", action="store_true",
                   help="only the monolithic reference (skip the co-simulation part)")
    b.add_argument("--me-scenario", metavar="FILE",
                   help="the model-exchange case: a scenario whose model-exchange components "
                   "the master integrates, timed in the compiled and the Python loop and "
                   "beside the same FMUs as co-simulation (default "
                   "examples/TEST3-CActuator.toml, the C actuator)")
    b.add_argument("--side-by-side", action="store_true",
                   help="monolithic, this master, the hand loop and the SSP tools on the "
                   "exported TEST 3, each in a fresh process")
    b.add_argument("--commands", action="store_true",
                   help="whole-process wall time of run, reference (with and without plots) "
                   "and --help, each in a fresh process, against the computation they report")
    b.add_argument("--against", metavar="CHECKOUT",
                   help="with --commands: time the same commands in another checkout of the "
                   "project too (e.g. 'git worktree add ../before HEAD~3'), round by round")
    b.set_defaults(func=_cmd_benchmark)

    ls = sub.add_parser("list", help="list the TESTs",
                        description="List the paper's TESTs the reference command runs, with "
                        "their trajectory and attitude reference.")
    ls.set_defaults(func=_cmd_list)

    run = sub.add_parser("run", help="co-simulate a scenario file (TOML)",
                         description="Co-simulate the system of FMUs a scenario file describes; "
                         "write result.npz, result.csv (written as it runs) and the paper's "
                         "plots.  Scenarios of the paper's TESTs are in scenarios/.")
    run.add_argument("scenario", help="scenario file, or the name of a shipped one: TEST1, "
                     "TEST2, TEST3, TEST4 (the paper's TESTs)")
    add_experiment_options(run, "the scenario's")
    run.add_argument("--out", help="output folder (default results/<scenario>)")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG panels")
    add_progress_option(run)
    run.set_defaults(func=_cmd_run)

    cmp_ = sub.add_parser("compare", help="overlay the errors and forces of saved runs (PNG)",
                          description="Overlay position error, attitude error angle and force "
                          "of two or more runs (result.npz files or their folders, from run "
                          "or reference).")
    cmp_.add_argument("runs", nargs="+", help="result.npz files or result folders")
    cmp_.add_argument("--labels", nargs="+", help="legend labels, one per run")
    cmp_.add_argument("--out", default="results/comparison.png", help="PNG file")
    cmp_.set_defaults(func=_cmd_compare)

    pt = sub.add_parser("perturb", help="print the TEST-4 plant parameters of a seed (TOML)",
                        description="Print the perturbed plant parameters of TEST 4 for a "
                        "seed as a scenario table, to append to a scenario that extends "
                        "TEST3.toml (see scenarios/TEST4.toml).")
    pt.add_argument("--seed", type=int, default=0, help="seed of the perturbation (default 0)")
    pt.add_argument("--buoyancy", choices=["joint", "independent"], default="joint",
                    help="joint: weight W and buoyancy B get the same factor; independent: "
                    "one each (default joint)")
    pt.set_defaults(func=_cmd_perturb)

    for name, help_ in _DELEGATED.items():
        sub.add_parser(name, help=help_, add_help=False)
    return p


#: subcommands that hand their arguments to a module's own main()
_DELEGATED = {
    "build-fmus": "build the project's FMUs into build/fmus (see build-fmus --help)",
    "fmu-benchmark": "call cost of each FMU through fmpy (see fmu-benchmark --help)",
    "hostenv": "environment that preloads this Python into a non-Python FMI host (optional)",
    "study": "step-size / integrator / coupling studies with orders and plots (see study --help)",
    "sweep": "sweep any scenario over a grid of settings against a reference: errors, orders, "
             "work-precision plots, in parallel or on Dask (see sweep --help)",
    "compare-laws": "2-SM vs first-order and boundary-layer SMC on a TEST (see compare-laws --help)",
    "campaign": "Monte-Carlo campaigns of TEST 4 or of any scenario's parameters, in parallel or "
                "on Dask, resumable (see campaign --help)",
    "ssp": "SSP 1.0: export a scenario as .ssp, validate, run an .ssp, benchmark against fmpy "
           "(see ssp --help)",
}


def _delegate(name: str, rest: Sequence[str]) -> int:
    if name == "build-fmus":
        from fmus.build import main as m
    elif name == "fmu-benchmark":
        from fmus.benchmark import main as m
    elif name == "study":
        from ..studies.study import main as m
    elif name == "sweep":
        from ..studies.sweep import main as m
    elif name == "compare-laws":
        from ..studies.controllers import main as m
    elif name == "campaign":
        from ..studies.campaign import main as m
    elif name == "ssp":
        from .ssp import main as m
    else:
        from fmus.hostenv import main as m
    return int(m(list(rest)) or 0)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command ``argv`` (default: this process's command line, in
    which case the process ends without its teardown, :func:`end_quickly`)."""
    if argv is None:
        end_quickly()
        # (None where the stream was closed before the start: print() writes nothing)
        sys.stdout, sys.stderr = (None if s is None else ReaderMayGo(s)
                                  for s in (sys.stdout, sys.stderr))
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] in _DELEGATED:
            return _exited_with(_delegate(argv[0], argv[1:]))
        args = build_parser().parse_args(argv)
        return _exited_with(args.func(args))
    except SystemExit as exc:  # --help, or a delegated command's own exit
        _exited_with(exc.code)
        raise
    except KeyboardInterrupt:  # Ctrl-C where no command's work took it (loading, parsing)
        print("error: interrupted", file=sys.stderr)
        return _exited_with(130)
    except Exception as exc:
        if not _is_bad_input(exc):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return _exited_with(2)


#: the status the process ends with when :func:`end_quickly` ends it (1 unless
#: the command returned or exited: an uncaught exception)
_status = 1


def _exited_with(code: Any) -> Any:
    global _status
    _status = 0 if code is None else code if isinstance(code, int) else 1
    return code


def end_quickly() -> None:
    """End this process after the exit handlers (``atexit``: the extracted
    FMUs removed, temporary folders, logging) without the interpreter's
    teardown of every module and object: with numba's compiler loaded that
    is 0.2-0.3 s of a command's wall time for nothing (the operating system
    frees the memory).  Registered first, the handler runs after every
    handler registered after it, i.e. all that the command's imports set
    up; the command's files are closed by then (the recorder, the JSON
    writers and the plots close what they write)."""
    import atexit

    def end() -> None:
        import os

        status = _status
        for stream in (sys.stdout, sys.stderr):
            try:
                if stream is not None:
                    stream.flush()
            except (OSError, ValueError):  # a stream that cannot be written: as Python reports it
                status = 120
        os._exit(status)

    atexit.register(end)


class ReaderMayGo:
    """This process's ``sys.stdout`` (or ``stderr``) where whoever reads it
    may stop before the command ends (``auv-cosim run TEST3 | head -3``):
    once a write finds the pipe closed, the rest of what the command prints
    goes to ``os.devnull`` and the command goes on, so that its results and
    plots are written whole and it ends with its own status, not a
    traceback of the print that found the pipe closed."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._reader_gone()
            return len(text)

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._reader_gone()

    def _reader_gone(self) -> None:
        import os

        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
        except OSError:  # no descriptor left: each later write fails and is dropped alike
            return
        try:
            os.dup2(devnull, self._stream.fileno())  # what is still buffered goes there too
        finally:
            os.close(devnull)

    def __getattr__(self, name: str) -> Any:  # isatty, fileno, buffer, encoding, ...
        return getattr(self._stream, name)


def _is_bad_input(exc: Exception) -> bool:
    """A :class:`CosimError`, the physics' ``ParameterError`` or a missing
    file: the user's input, not a bug.  ``ParameterError`` is looked up only
    where its module was loaded (a command that did not load it cannot have
    raised it), so that the parser stays free of numpy."""
    parameters = sys.modules.get("plant.parameters")
    kinds = (CosimError, FileNotFoundError) + ((parameters.ParameterError,) if parameters
                                               else ())
    return isinstance(exc, kinds)


if __name__ == "__main__":
    sys.exit(main())
