"""``auv-cosim ssp``: export a scenario as SSP 1.0, check and run ``.ssp`` files.

    auv-cosim ssp export scenarios/TEST3.toml TEST3.ssp
    auv-cosim ssp validate TEST3.ssp
    auv-cosim ssp run TEST3.ssp --stop 1 --out results/TEST3-ssp
    auv-cosim ssp benchmark --stop 2 --json results/side_by_side.json
    auv-cosim ssp tracking --stop 20 --json results/tracking.json
"""
from __future__ import annotations

import argparse
import sys
import zipfile
from pathlib import Path
from typing import Sequence
from xml.etree import ElementTree

from ..errors import CosimError
from ..ssp import NS, SSD_NAME, SSPError, export_ssp, load_ssp, validate_ssp
from ..system import SystemStructureError
from .options import (
    Parser, add_experiment_options, add_progress_option, experiment_flags, json_file, output_folder,
    run_execution, say_if_kernels_compile, with_progress,
)


#: the help's description: the module docstring without its markup
DESCRIPTION = """Export a scenario's system as an SSP 1.0 archive, check .ssp / .ssd / .ssv
files against the SSP 1.0 schemas and their FMUs, run an .ssp, and time the
exported TEST 3 in this master and in the SSP tools installed (libcosim,
Ecos, fmpy's simulate_ssp and container, fmu-manipulation-toolbox), and
compare how it tracks in each.

    auv-cosim ssp export scenarios/TEST3.toml TEST3.ssp
    auv-cosim ssp validate TEST3.ssp
    auv-cosim ssp run TEST3.ssp --stop 1 --out results/TEST3-ssp
    auv-cosim ssp run TEST3.ssp --set controller.feedthrough=false   # the tools' exchange
    auv-cosim ssp benchmark --stop 2 --json results/side_by_side.json
    auv-cosim ssp tracking --stop 20 --json results/tracking.json
"""


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="auv-cosim ssp", description=DESCRIPTION,
               formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("export", help="write a scenario's system as an .ssp archive",
                       description="Write the system of a scenario file as an SSP 1.0 archive: "
                       "SystemStructure.ssd (components, connectors, one connection per "
                       "scalar), a parameter set (.ssv) with the parameter and start values, "
                       "and the FMUs under resources/.")
    e.add_argument("scenario", help="scenario file (TOML)")
    e.add_argument("ssp", help="archive to write (*.ssp)")
    e.add_argument("--set", action="append", default=[], metavar="COMP.PARAM=VALUE",
                   help="override before export, as in 'auv-cosim run'")
    v = sub.add_parser("validate", help="check an .ssp / .ssd / .ssv against the SSP 1.0 schemas "
                       "and, for an .ssp or .ssd, against its FMUs",
                       description="Check an .ssp, .ssd or .ssv file against the SSP 1.0 XML "
                       "schemas and, for an .ssp or .ssd, that its connectors, connections "
                       "and parameters match the FMUs it names.  Exit status 2 if it does not.")
    v.add_argument("path", help="the .ssp, .ssd or .ssv file")
    r = sub.add_parser("run", help="co-simulate an .ssp archive or an .ssd file",
                       description="Co-simulate the system of an .ssp archive (or an .ssd "
                       "beside its FMUs) with this master; write result.npz and result.csv.")
    r.add_argument("path", help="the .ssp archive or .ssd file")
    add_experiment_options(r, "the .ssd's")
    r.add_argument("--out", help="output folder (default results/<name>)")
    add_progress_option(r)
    b = sub.add_parser("benchmark", help="the exported TEST 3 side by side: monolithic, this "
                       "master, the hand loop and the SSP tools, each in a fresh process "
                       "(prints, writes JSON); the same as 'auv-cosim benchmark --side-by-side'",
                       description="Export TEST 3 as an .ssp and run it, each in a fresh process "
                       "timed from loading to the end of the run, in this master, libcosim, "
                       "Ecos, fmpy's simulate_ssp, fmpy's container and "
                       "fmu-manipulation-toolbox's container (a tool not installed is skipped, "
                       "and the output says so), beside the monolithic reference and the "
                       "hand-written loop; print the best of --repeat alternating rounds as "
                       "ratios to the monolithic run, write them as JSON.")
    b.add_argument("--stop", type=float, default=2.0, help="simulated time (s), default 2")
    b.add_argument("--repeat", type=int, default=3,
                   help="alternating rounds (the best of each run is kept), default 3")
    b.add_argument("--json", default="results/side_by_side.json",
                   help="JSON output file (default results/side_by_side.json)")
    t = sub.add_parser("tracking", help="the exported TEST 3 in this master (both exchanges) "
                       "and in libcosim, Ecos, simulate_ssp and fmpy's container, against "
                       "the monolithic model (prints, writes JSON)",
                       description="Export TEST 3 at the paper's settings and run it, each in "
                       "a fresh process, in this master with the feedthrough honoured and "
                       "with every output held for a step (feedthrough = false), and in the "
                       "SSP tools installed; print for each the steady max |r - r_d| (from "
                       "half the run on), max |tau - tau_mono| and max |r - r_mono| against "
                       "the monolithic model, and, for a tool that holds every output, "
                       "max |r - r_hold| against this master with feedthrough = false.")
    t.add_argument("--stop", type=float, default=20.0, help="simulated time (s), default 20")
    t.add_argument("--json", default="results/tracking.json",
                   help="JSON output file (default results/tracking.json)")
    t.add_argument("--fmi3", action="store_true",
                   help="export the FMI 3.0 versions of the FMUs (NAME-fmi3.fmu, array ports) "
                        "and run the tools that load FMI 3.0 (Ecos)")
    return p


def _scalar_connections(ssp: Path) -> int:
    """Connections in the archive's .ssd: SSP connects scalars, so a vector
    port connection is written once per element."""
    with zipfile.ZipFile(ssp) as zf:
        root = ElementTree.fromstring(zf.read(SSD_NAME))
    return len(root.findall(".//ssd:Connection", NS))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input, 1 for a failed run)."""
    try:
        args = build_parser().parse_args(argv)
        return _COMMANDS[args.command](args)
    except CosimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _export(args: argparse.Namespace) -> int:
    from ..scenario import apply_overrides, load_scenario, parse_sets
    from ..scenario.files import located

    sets = parse_sets(args.set)
    sc = apply_overrides(load_scenario(args.scenario), sets)
    output_folder(Path(args.ssp).parent, "the .ssp's folder")
    try:
        out = export_ssp(sc, args.ssp)
    except SSPError as exc:
        # the export's own check of the system, with the key of what is wrong
        if isinstance(exc.__context__, SystemStructureError):
            raise located(exc.__context__, sc.path, sets) from None
        raise
    print(f"{out}: {len(sc.components)} components, {len(sc.connections)} port "
          f"connections, {_scalar_connections(out)} scalar connections in the .ssd")
    return 0


def _validate(args: argparse.Namespace) -> int:
    bad = {k: v for k, v in validate_ssp(args.path).items() if v}
    for member, errors in bad.items():
        for e in errors:
            print(f"{args.path}: {member}: {e}", file=sys.stderr)
    if bad:
        return 2
    if not args.path.endswith(".ssv"):
        load_ssp(args.path)
    print(f"{args.path}: valid SSP 1.0, consistent with its FMUs")
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    from ..bench.side_by_side import main as bench

    bench(stop=args.stop, repeat=args.repeat, json_path=json_file(args.json))
    return 0


def _tracking(args: argparse.Namespace) -> int:
    from ..bench.exchange import main as tracking

    if not (0 < args.stop < float("inf")):
        raise CosimError(f"--stop {args.stop:g}: the simulated time must be > 0 s "
                         f"(the paper's TEST 3 is 20 s)")
    tracking(stop=args.stop, json_path=json_file(args.json), fmi3=args.fmi3)
    return 0


def _run(args: argparse.Namespace) -> int:
    from ..master import Execution
    from ..scenario import apply_overrides, parse_sets
    from ..scenario.files import located

    sets = parse_sets(args.set)
    flags = experiment_flags(args, sets)
    out = output_folder(args.out or f"results/{Path(args.path).stem}")
    sc = load_ssp(args.path)
    sc = apply_overrides(sc, sets, flags)
    sc = with_progress(sc, args.progress)
    try:
        ex = Execution.from_scenario(sc, out_dir=out,
                                     metadata={"ssp": str(args.path), "set": sets})
    except SystemStructureError as exc:
        raise located(exc, None, sets, flags) from None
    say_if_kernels_compile()
    res, failed, refused = run_execution(ex, str(args.path), sets, out)
    if refused:
        return 2
    if failed:
        print(f"error: {failed}", file=sys.stderr)
        print(f"  the results up to the failure are in {out}", file=sys.stderr)
        return 1
    print(f"{args.path}: {res.stats['steps']} steps of {sc.settings.step:g} s in "
          f"{res.wall_time:.2f} s; results in {out}")
    return 0


#: ``auv-cosim ssp COMMAND`` -> its function
_COMMANDS = {"export": _export, "validate": _validate, "run": _run, "benchmark": _benchmark,
             "tracking": _tracking}

if __name__ == "__main__":
    sys.exit(main())
