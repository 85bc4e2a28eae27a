"""Command line of the project: ``auv-cosim --help``."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

from plant.parameters import ParameterError


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _parse_sets(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ParameterError(
                f"--set {item!r}: expected name=value, e.g. controller.a=1500 or Ts=1e-4"
            )
        k, v = item.split("=", 1)
        out[k.strip()] = _parse_value(v.strip())
    return out


def _cmd_reference(args: argparse.Namespace) -> int:
    from .experiments import experiment
    from .monolithic import simulate

    overrides = _parse_sets(args.set)
    ex = experiment(args.test, overrides)  # validates before any work
    res = simulate(ex)
    out = Path(args.out or f"results/{ex.name}-reference")
    paths = res.save(out)
    summary = res.summary()
    print(f"{ex.name}: {res.stats['steps']} steps of Ts = {ex.Ts:g} s with {ex.integrator} "
          f"in {res.wall_time:.2f} s (real-time factor {ex.t_end / res.wall_time:.1f})")
    if summary["steady_position_error_norm_max"] is not None:
        print(f"  steady state (t >= 10 s): max |r - r_d| = "
              f"{summary['steady_position_error_norm_max']:.3g} m, "
              f"max 1 - |eta~| = {summary['steady_one_minus_abs_eta_max']:.3g}")
    print(f"  final attitude error {summary['final_attitude_error_rad']:.3g} rad")
    print(f"  results: {paths['npz']}, {paths['csv']}, {paths['summary']}")
    if not args.no_plots:
        from .plots import plot_result

        pngs = plot_result(res, out, title=ex.name)
        print(f"  plots: {', '.join(str(p) for p in pngs)}")
    if res.failure:
        print(f"error: {ex.name}: {res.failure}", file=sys.stderr)
        return 1
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from .benchmark import main as bench

    bench(t_end=args.t_end, repeat=args.repeat, json_path=args.json)
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from .experiments import TESTS

    for name, ex in TESTS.items():
        print(f"{name:7s} trajectory {ex.trajectory.profile}, attitude reference "
              f"{ex.controller.attitude_reference}" + (f", perturbed (seed {ex.seed})"
                                                       if ex.seed is not None else ""))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="auv-cosim",
        description="Second-order sliding-mode AUV tracking (Bartolini & Pisano): "
        "monolithic reference, benchmarks.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("reference", help="run a TEST with the monolithic reference (no FMI)",
                       description="Run one of the paper's TESTs with the monolithic "
                       "reference; write result.npz, result.csv, summary.json and plots.")
    r.add_argument("test", help="TEST1, TEST2, TEST3, TEST3B or TEST4")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a setting (Ts, t_end, integrator, substeps, seed, "
                   "output_interval, ...) or a parameter as group.field (controller.a, "
                   "vehicle.W, trajectory.profile, disturbance.amplitude=[0,0,0,0,0,0], ...)")
    r.add_argument("--out", help="output folder (default results/<TEST>-reference)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG panels")
    r.set_defaults(func=_cmd_reference)

    b = sub.add_parser("benchmark", help="time the monolithic reference (prints, writes JSON)")
    b.add_argument("--t-end", type=float, default=20.0, help="simulated time (s), default 20")
    b.add_argument("--repeat", type=int, default=3, help="timed repetitions (best is kept)")
    b.add_argument("--json", default="results/benchmark-reference.json",
                   help="JSON output file")
    b.set_defaults(func=_cmd_benchmark)

    ls = sub.add_parser("list", help="list the TESTs")
    ls.set_defaults(func=_cmd_list)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
