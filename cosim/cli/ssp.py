"""``auv-cosim ssp``: export a scenario as SSP 1.0, check and run ``.ssp`` files.

    auv-cosim ssp export scenarios/TEST3.toml TEST3.ssp
    auv-cosim ssp validate TEST3.ssp
    auv-cosim ssp run TEST3.ssp --stop 1 --out results/TEST3-ssp
    auv-cosim ssp benchmark --stop 2 --json results/ssp_benchmark.json
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from ..errors import CosimError
from ..ssp import export_ssp, load_ssp, validate_ssp


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="auv-cosim ssp", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("export", help="write a scenario's system as an .ssp archive")
    e.add_argument("scenario", help="scenario file (TOML)")
    e.add_argument("ssp", help="archive to write (*.ssp)")
    e.add_argument("--set", action="append", default=[], metavar="COMP.PARAM=VALUE",
                   help="override before export, as in 'auv-cosim run'")
    v = sub.add_parser("validate", help="check an .ssp / .ssd / .ssv against the SSP 1.0 schemas "
                       "and, for an .ssp or .ssd, against its FMUs")
    v.add_argument("path")
    r = sub.add_parser("run", help="co-simulate an .ssp archive or an .ssd file")
    r.add_argument("path")
    r.add_argument("--set", action="append", default=[], metavar="COMP.PARAM=VALUE")
    r.add_argument("--step", type=float)
    r.add_argument("--stop", type=float)
    r.add_argument("--algorithm", choices=["jacobi", "gauss-seidel"])
    r.add_argument("--out", help="output folder (default results/<name>)")
    b = sub.add_parser("benchmark", help="time this master against fmpy's simulate_ssp on "
                       "the exported TEST 3 .ssp (prints, writes JSON)")
    b.add_argument("--stop", type=float, default=2.0, help="simulated time (s), default 2")
    b.add_argument("--step", type=float, default=2e-4, help="macro step (s), default 2e-4")
    b.add_argument("--repeat", type=int, default=1)
    b.add_argument("--json", default="results/ssp_benchmark.json")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input, 1 for a failed run)."""
    from ..scenario import parse_sets
    from ..master import Execution, SimulationError
    from ..scenario import apply_overrides, load_scenario

    args = build_parser().parse_args(argv)
    try:
        if args.command == "export":
            sc = apply_overrides(load_scenario(args.scenario), parse_sets(args.set))
            out = export_ssp(sc, args.ssp)
            print(f"{out}: {len(sc.components)} components, {len(sc.connections)} connections")
            return 0
        if args.command == "validate":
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
        if args.command == "benchmark":
            from ..bench.ssp import main as bench

            bench(stop=args.stop, step=args.step, json_path=args.json, repeat=args.repeat)
            return 0
        sc = load_ssp(args.path)
        sets = parse_sets(args.set)
        for key in ("step", "stop", "algorithm"):
            if getattr(args, key) is not None:
                sets[f"experiment.{key}"] = getattr(args, key)
        sc = apply_overrides(sc, sets)
        out = Path(args.out or f"results/{Path(args.path).stem}")
        ex = Execution(sc.components, sc.connections, sc.settings, sc.events, out_dir=out,
                       metadata={"ssp": str(args.path), "set": sets})
        try:
            res = ex.run()
        except SimulationError as exc:
            print(f"error: {exc}", file=sys.stderr)
            print(f"  the results up to the failure are in {out}", file=sys.stderr)
            return 1
        print(f"{args.path}: {res.stats['steps']} steps of {sc.settings.step:g} s in "
              f"{res.wall_time:.2f} s; results in {out}")
        return 0
    except CosimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
