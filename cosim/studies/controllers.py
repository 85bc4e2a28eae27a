"""Controller comparison (``auv-cosim compare-laws``): the 2-SM law (55)
against a first-order and a boundary-layer SMC (:mod:`controller.laws`),
monolithic, with and without the disturbance: force jumps, chattering and
the disturbance response ``max |e_r^on - e_r^off|`` over 10-20 s."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .metrics import run_metrics
from .outputs import pyplot, write_table
from ..progress import progress_bar
from ..reference.laws import simulate_law

#: the laws compared and their gains: K in N (forces) and N m (torques), phi in m/s, rad/s
DEFAULT_LAWS = (
    ("2sm", {}),
    ("first-order", {"K": 400.0}),
    ("boundary-layer", {"K": 400.0, "phi": 0.01}),
)

COLUMNS = ["law", "gains", "disturbance", "pos_peak_transient", "pos_peak_steady",
           "att_peak_steady", "sliding_accuracy_steady", "tau_jump_max", "tv_tau_steady",
           "control_effort", "disturbance_response", "response_per_newton", "wall_time"]


def compare_laws(test: str = "TEST3", t_end: float = 20.0, Ts: float = 2e-4,
                 laws: Sequence[tuple[str, dict[str, Any]]] = DEFAULT_LAWS
                 ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The rows of every law with and without the disturbance, and its results with it."""
    rows, results = [], {}
    with progress_bar(2 * len(laws), "laws", "run") as bar:
        for law, gains in laws:
            pair, runs = {}, {}
            for dist in (True, False):
                extra = {} if dist else {"disturbance.amplitude": [0.0] * 6}
                res = simulate_law(law, test, t_end=t_end, Ts=Ts, **gains, **extra)
                bar.update()
                m = run_metrics(res)
                pair[dist] = m
                runs[dist] = res
                rows.append({"law": law, "gains": json.dumps(gains) if gains else "a=1200, b=1000",
                             "disturbance": "on" if dist else "off", "failure": res.failure, **m})
                if dist:
                    results[law] = res
            on, off = runs[True], runs[False]
            w = on.window(10.0)
            response = float(np.max(np.linalg.norm(on.e_r[w] - off.e_r[w], axis=1)))
            peak_force = float(np.max(np.abs(on.delta[:, :3])))
            for r in rows[-2:]:
                r["disturbance_response"] = response
                r["response_per_newton"] = response / peak_force
    return rows, results


def plot_forces(results: dict[str, Any], path: Path, window: tuple[float, float] = (12.0, 12.05),
                test: str = "TEST3") -> Any:
    """``tau_1`` of each law over a short steady window; writes ``path``."""
    plt = pyplot()
    fig, ax = plt.subplots(len(results), 1, figsize=(8, 2.4 * len(results)), sharex=True)
    for a, (law, res) in zip(np.atleast_1d(ax), results.items()):
        w = (res.t >= window[0]) & (res.t <= window[1])
        a.step(res.t[w], res.tau[w, 0], where="post")
        a.set_ylabel(f"{law}\ntau_1 (N)")
        a.grid(True, alpha=0.3)
    np.atleast_1d(ax)[-1].set_xlabel("t (s)")
    np.atleast_1d(ax)[0].set_title(f"Surge force in the steady state, {test}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="auv-cosim compare-laws",
        description="Compare the 2-SM law with a first-order and a boundary-layer SMC on a "
        "TEST (monolithic): accuracy, force continuity, chattering, disturbance rejection.")
    p.add_argument("--test", default="TEST3",
                   help="the TEST every law runs, with and without its disturbance "
                   "(default TEST3)")
    p.add_argument("--t-end", type=float, default=20.0,
                   help="simulated time of each run (s), default 20; the steady window is "
                   "10 s to the end")
    p.add_argument("--Ts", type=float, default=2e-4,
                   help="sampling period of every law (s), default 2e-4")
    p.add_argument("--out", type=Path, default=Path("results/controllers"),
                   help="output folder of the tables and the force plot "
                   "(default results/controllers)")
    args = p.parse_args(argv)
    if not args.t_end >= 10.05:  # also NaN
        print(f"error: --t-end {args.t_end:g}: the comparison takes its steady figures from "
              f"10 s on; give --t-end 10.05 or more (default 20)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    rows, results = compare_laws(args.test, args.t_end, args.Ts)
    write_table(rows, args.out / "controllers.csv", args.out / "controllers.md", columns=COLUMNS,
                title=f"Controller comparison, {args.test}",
                note="Windows: transient 0-5 s, steady 10-20 s; recorded every Ts.  "
                "disturbance_response = max over 10-20 s of |e_r(with) - e_r(without disturbance)| (m); "
                "per newton: divided by the peak disturbance force.")
    # 12-12.05 s, or the last 0.05 s of a shorter run
    start = min(12.0, args.t_end - 0.05)
    plot_forces(results, args.out / "forces.png", (start, start + 0.05), test=args.test)
    for r in rows:
        print(f"{r['law']:15s} dist {r['disturbance']:3s}: steady |e_r| {r['pos_peak_steady']:.3g} m, "
              f"att {r['att_peak_steady']:.3g} rad, sup|sigma| {r['sliding_accuracy_steady']:.3g}, "
              f"max jump {r['tau_jump_max']:.3g}, TV(10-20 s) {r['tv_tau_steady']:.3g}, "
              f"disturbance response {r['disturbance_response']:.3g} m")
    print(f"tables and plot in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
