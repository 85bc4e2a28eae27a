"""The processor time of the paper's six panels, as the painters draw them.

``python -m cosim.bench.panels [RESULT] [--repeat N] [--profile FILE]``
loads a run's ``result.npz`` (default: TEST 3 of the monolithic reference,
computed first) and warms this process as a painter warms itself while the
run steps (:func:`cosim.studies.plots.get_ready`).  Then, ``repeat`` times,
it forks a process from the warm one, as the painter forks its helpers,
that draws each panel once to a PNG; it prints the processor time (user and
system) of each panel, best and median over the forks, and their sum.  A
fork keeps nothing from the previous fork's drawings, so each drawing
starts where a painter's does.  ``--profile FILE`` writes a cProfile of
the last fork's drawings (read it with ``python -m pstats FILE``).
"""
from __future__ import annotations

import argparse
import cProfile
import multiprocessing
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from . import write_json


def panel_times(res: Any, repeat: int = 5, profile: str | None = None) -> dict[str, Any]:
    """Processor time (s) of each panel of ``res`` drawn in a process forked
    from a warm one, ``repeat`` forks."""
    from ..studies.plots import get_ready, panel_names

    names = panel_names(res)
    times: dict[str, list[float]] = {name: [] for name in names}
    get_ready()
    ctx = multiprocessing.get_context("fork")
    with tempfile.TemporaryDirectory(prefix="auv-panels-") as out:
        for k in range(repeat):
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_draw_all, args=(
                theirs, res, names, Path(out), profile if k == repeat - 1 else None))
            proc.start()
            theirs.close()
            for name, t in mine.recv().items():
                times[name].append(t)
            proc.join()
    panels = {name: {"best_s": min(t), "median_s": statistics.median(t), "all_s": t}
              for name, t in times.items()}
    return {"benchmark": f"processor time of each panel drawn in a process forked from a "
                         f"warm one, {repeat} forks",
            "panels": panels,
            "sum_best_s": sum(p["best_s"] for p in panels.values()),
            "sum_median_s": sum(p["median_s"] for p in panels.values())}


def _draw_all(conn: Any, res: Any, names: list[str], out: Path, profile: str | None) -> None:
    """A fork's work: draw each panel once, send the processor time of each."""
    from ..studies.plots import draw_panel

    prof = cProfile.Profile() if profile else None
    times = {}
    for name in names:
        if prof:
            prof.enable()
        t0 = time.process_time()
        draw_panel(name, res, "TEST3", 10.0, out / f"{name}.png")
        times[name] = time.process_time() - t0
        if prof:
            prof.disable()
    if prof:
        prof.dump_stats(profile)
    conn.send(times)


def _result(path: str | None) -> Any:
    if path is not None:
        from ..studies.plots import load_run

        return load_run(path)
    from ..reference.monolithic import simulate

    return simulate("TEST3")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="python -m cosim.bench.panels", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", nargs="?", help="a run's result.npz or its folder (default: "
                   "TEST 3 of the monolithic reference)")
    p.add_argument("--repeat", type=int, default=5, help="drawings of each panel (default 5)")
    p.add_argument("--profile", help="write a cProfile of the timed drawings to this file")
    p.add_argument("--json", help="write the figures as JSON to this file")
    args = p.parse_args(argv)
    if args.repeat < 1:
        p.error(f"--repeat {args.repeat}: give 1 or more drawings")
    res = panel_times(_result(args.result), args.repeat, args.profile)
    print(res["benchmark"])
    print(f"  {'panel':16s} {'best (s)':>9s} {'median (s)':>11s}")
    for name, r in res["panels"].items():
        print(f"  {name:16s} {r['best_s']:9.3f} {r['median_s']:11.3f}")
    print(f"  {'all six':16s} {res['sum_best_s']:9.3f} {res['sum_median_s']:11.3f}")
    write_json(res, args.json)
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
