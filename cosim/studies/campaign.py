"""Monte-Carlo TEST 4 campaigns: many seeds of the +-30 % plant perturbation,
in parallel, resumable, stored in one Parquet file.

Every run is independent: :func:`run_one` simulates one seed with the
monolithic reference and returns a flat row (seed, the perturbation factors
and the plant parameters as JSON, the metrics of :mod:`cosim.studies.metrics`, wall
time, status).  It never raises: a failed run is a row with
``status = "failed"`` and its error.

A :class:`Campaign` keeps one JSON file per finished run under
``OUT/runs/`` (written atomically as each run ends), so an interrupted
campaign resumes with the runs that have no file; ``OUT/campaign.json``
holds its settings, and resuming with different settings is refused.  Runs
execute on all local cores (``concurrent.futures.ProcessPoolExecutor``) or
on a Dask cluster (``dask.distributed``: a scheduler address, or a local
cluster).  Each worker loads the compiled kernels once, from numba's on-disk
cache, before its first run.  The results are collected into
``OUT/campaign.parquet``, summarised (distribution of the steady-state
position error, fraction of runs within the paper's 5e-4 m) and plotted.

Run ``auv-cosim campaign --help``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..scenario import parse_sets
from ..errors import CosimError

#: the paper's TEST-4 accuracy claim (Fig. 6 zoom): steady |e_r_i| within 5e-4 m
TOLERANCE = 5e-4
STEADY_FROM = 10.0


class CampaignError(CosimError):
    """A campaign that cannot run as asked."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: a TEST with a seed and overrides."""

    seed: int
    test: str = "TEST4"
    t_end: float = 20.0
    Ts: float = 2e-4
    overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"seed-{self.seed:06d}"


def warm() -> None:
    """Load the compiled monolithic kernel in this process (from numba's cache)."""
    from ..reference.monolithic import simulate

    simulate("TEST3", t_end=2 * 2e-4)


def run_one(spec: RunSpec | dict[str, Any]) -> dict[str, Any]:
    """Simulate one seed and return its row; never raises."""
    if isinstance(spec, dict):
        spec = RunSpec(**spec)
    row: dict[str, Any] = {"key": spec.key, "seed": spec.seed, "test": spec.test,
                           "t_end": spec.t_end, "Ts": spec.Ts,
                           "overrides": json.dumps(spec.overrides, sort_keys=True),
                           "status": "ok", "error": None, "pid": os.getpid()}
    t0 = time.perf_counter()
    try:
        from .metrics import run_metrics
        from ..reference.monolithic import simulate

        res = simulate(spec.test, spec.overrides, seed=spec.seed, t_end=spec.t_end, Ts=spec.Ts,
                       output_interval=spec.Ts * max(1, round(1e-3 / spec.Ts)))
        summ = res.summary(STEADY_FROM)
        m = run_metrics(res, steady=(STEADY_FROM, max(spec.t_end, STEADY_FROM)))
        row.update({
            "steady_error_max": summ["steady_position_error_max"],
            "steady_error_norm_max": summ["steady_position_error_norm_max"],
            "steady_one_minus_eta_max": summ["steady_one_minus_abs_eta_max"],
            "final_attitude_error": summ["final_attitude_error_rad"],
            "pos_rms_steady": m["pos_rms_steady"], "pos_peak_transient": m["pos_peak_transient"],
            "sliding_accuracy_steady": m["sliding_accuracy_steady"],
            "reaching_time": m["reaching_time"], "tv_tau_total": m["tv_tau_total"],
            "control_effort": m["control_effort"], "sim_wall_time": res.wall_time,
            "perturbation": json.dumps(res.perturbation), "vehicle": json.dumps(res.vehicle),
        })
        if res.perturbation is not None:
            row["factor_W"] = float(res.perturbation["W"])
            row["factor_B"] = float(res.perturbation["B"])
        if summ["steady_position_error_max"] is not None:
            row["within_tolerance"] = bool(summ["steady_position_error_max"] <= TOLERANCE)
        if res.failure:
            row.update(status="failed", error=res.failure)
    except Exception as exc:  # a failed run is a result, not the end of the campaign
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                   traceback="".join(traceback.format_exception(exc))[-2000:])
    row["wall_time"] = time.perf_counter() - t0
    return row


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=float))
    os.replace(tmp, path)


class Campaign:
    """A set of runs with its folder: ``runs/<key>.json``, ``campaign.json``,
    ``campaign.parquet``."""

    def __init__(self, out_dir: str | Path, specs: Sequence[RunSpec]) -> None:
        self.out = Path(out_dir)
        self.specs = list(specs)
        keys = [s.key for s in self.specs]
        if len(set(keys)) != len(keys):
            dup = sorted({k for k in keys if keys.count(k) > 1})
            raise CampaignError(f"campaign: seeds repeated ({', '.join(dup)}); give each once")
        self.runs_dir = self.out / "runs"

    def _manifest(self) -> dict[str, Any]:
        return {"runs": {s.key: asdict(s) for s in self.specs}}

    def prepare(self) -> None:
        """Create the folder; refuse to resume runs that were made with other settings."""
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        path = self.out / "campaign.json"
        mine = self._manifest()
        if path.exists():
            old = json.loads(path.read_text())
            for key, spec in mine["runs"].items():
                prev = old.get("runs", {}).get(key)
                if prev is not None and prev != json.loads(json.dumps(spec)):
                    raise CampaignError(
                        f"campaign {self.out}: run {key} was made with {prev}, now asked with "
                        f"{spec}; use another --out folder or --fresh to start over")
            mine["runs"] = {**old.get("runs", {}), **mine["runs"]}
        _write_json(path, mine)

    def done(self, retry_failed: bool = False) -> dict[str, dict[str, Any]]:
        """Rows of the finished runs of this campaign, by key."""
        out = {}
        for s in self.specs:
            p = self.runs_dir / f"{s.key}.json"
            if p.exists():
                row = json.loads(p.read_text())
                if retry_failed and row.get("status") != "ok":
                    continue
                out[s.key] = row
        return out

    def pending(self, retry_failed: bool = False) -> list[RunSpec]:
        finished = self.done(retry_failed)
        return [s for s in self.specs if s.key not in finished]

    def record(self, row: dict[str, Any]) -> None:
        _write_json(self.runs_dir / f"{row['key']}.json", row)

    def run(self, workers: int | None = None, dask: str | None = None,
            retry_failed: bool = False,
            progress: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
        """Execute the pending runs (``dask``: a scheduler address, ``"local"``
        for a local Dask cluster, None for the local process pool) and return
        every row of the campaign, in seed order."""
        self.prepare()
        todo = self.pending(retry_failed)
        if todo:
            if dask is None:
                run_local(todo, workers, self._on_row(progress))
            else:
                run_dask(todo, dask, workers, self._on_row(progress))
        rows = self.done()
        return [rows[s.key] for s in self.specs if s.key in rows]

    def _on_row(self, progress: Callable[[dict[str, Any]], None] | None
                ) -> Callable[[dict[str, Any]], None]:
        def on_row(row: dict[str, Any]) -> None:
            self.record(row)
            if progress is not None:
                progress(row)
        return on_row

    def write_parquet(self, rows: Sequence[dict[str, Any]]) -> Path:
        """All rows as one Parquet file (columns: the union of the rows' keys)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols: list[str] = []
        for r in rows:
            cols += [k for k in r if k not in cols]
        table = pa.Table.from_pylist([{c: r.get(c) for c in cols} for r in rows])
        path = self.out / "campaign.parquet"
        pq.write_table(table, path)
        return path


def run_local(specs: Sequence[RunSpec], workers: int | None,
              on_row: Callable[[dict[str, Any]], None]) -> None:
    """Run ``specs`` on a local process pool (default: all cores); ``on_row``
    gets each row as it finishes."""
    n = workers or os.cpu_count() or 1
    with ProcessPoolExecutor(max_workers=n, initializer=warm) as pool:
        futures = [pool.submit(run_one, s) for s in specs]
        for f in as_completed(futures):
            on_row(f.result())


def dask_client(address: str, workers: int | None = None) -> Any:
    """A Dask client for ``address`` (``"local"``: a local cluster with
    ``workers`` single-threaded worker processes)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise CampaignError("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    if address == "local":
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None)
        return Client(cluster)
    return Client(address)


def run_dask(specs: Sequence[RunSpec], address: str, workers: int | None,
             on_row: Callable[[dict[str, Any]], None]) -> None:
    """Run ``specs`` on a Dask cluster; ``on_row`` gets each row as it finishes."""
    from dask.distributed import as_completed as dask_completed

    client = dask_client(address, workers)
    try:
        client.run(warm)
        futures = client.map(run_one, [asdict(s) for s in specs], pure=False)
        for f in dask_completed(futures):
            on_row(f.result())
    finally:
        cluster = client.cluster if address == "local" else None
        client.close()
        if cluster is not None:
            cluster.close()


# -- summary and plots -----------------------------------------------------


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Distribution of the steady position error ``max_i |e_r_i|`` (m) over
    the successful runs, and the fraction within :data:`TOLERANCE`."""
    ok = [r for r in rows if r.get("status") == "ok"]
    e = np.array([r["steady_error_max"] for r in ok if r.get("steady_error_max") is not None])
    out: dict[str, Any] = {"runs": len(rows), "ok": len(ok), "failed": len(rows) - len(ok),
                           "with_steady_window": len(e), "tolerance_m": TOLERANCE}
    if len(e):
        out.update({
            "steady_error_min": float(e.min()), "steady_error_median": float(np.median(e)),
            "steady_error_p95": float(np.quantile(e, 0.95)), "steady_error_max": float(e.max()),
            "steady_error_mean": float(e.mean()),
            "fraction_within_tolerance": float(np.mean(e <= TOLERANCE)),
        })
    out["failures"] = {r["key"]: r.get("error") for r in rows if r.get("status") != "ok"}
    return out


def plot_campaign(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Histogram of the steady position error (log scale) with the 5e-4 m line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e = np.array([r["steady_error_max"] for r in rows
                  if r.get("status") == "ok" and r.get("steady_error_max")])
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    if len(e):
        bins = np.logspace(np.log10(e.min()) - 0.1, np.log10(max(e.max(), TOLERANCE)) + 0.1, 30)
        ax.hist(e, bins=bins)
    ax.axvline(TOLERANCE, color="r", ls="--", label="5e-4 m (paper)")
    ax.set_xscale("log")
    ax.set_xlabel("steady-state max |e_r,i|, 10-20 s (m)")
    ax.set_ylabel("runs")
    ax.set_title(f"TEST 4 Monte Carlo, {len(e)} runs")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- benchmark -------------------------------------------------------------


def _barrier(x: float) -> float:
    time.sleep(x)
    return x


def benchmark(runs: int = 8, workers: Sequence[int] = (1, 2), t_end: float = 20.0
              ) -> dict[str, Any]:
    """Wall time of ``runs`` TEST-4 seeds on local pools of each size: *warm*
    (pool started and every worker's kernel loaded before the clock starts)
    and *cold* (clock from creating the pool)."""
    specs = [RunSpec(seed=s, t_end=t_end) for s in range(runs)]
    out: dict[str, Any] = {"runs": runs, "t_end": t_end, "cores": os.cpu_count(), "pools": {}}
    for n in workers:
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=n, initializer=warm) as pool:
            # one sleeping task per worker: every worker is started and warm after it
            list(pool.map(_barrier, [0.3] * n))
            t1 = time.perf_counter()
            rows = list(pool.map(run_one, specs))
            t2 = time.perf_counter()
        bad = [r["key"] for r in rows if r["status"] != "ok"]
        if bad:
            raise CampaignError(f"benchmark runs failed: {bad}")
        out["pools"][n] = {"warm_s": t2 - t1, "cold_s": t2 - t0 - 0.3,
                           "sum_run_s": sum(r["wall_time"] for r in rows)}
    base = out["pools"][workers[0]]
    for n in workers:
        p = out["pools"][n]
        p["speedup_warm"] = base["warm_s"] / p["warm_s"]
        p["speedup_cold"] = base["cold_s"] / p["cold_s"]
    return out


# -- command line ----------------------------------------------------------


def parse_seeds(text: str) -> list[int]:
    """``"0:100"`` (a range), ``"1,5,9"`` or a mix ``"0:10,42"``."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            if ":" in part:
                a, b = part.split(":", 1)
                seeds += list(range(int(a), int(b)))
            elif part.strip():
                seeds.append(int(part))
    except ValueError:
        raise CampaignError(f"--seeds {text!r}: expected a range 0:100 or a list 1,5,9") from None
    if not seeds:
        raise CampaignError(f"--seeds {text!r}: no seeds")
    return seeds


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="auv-cosim campaign",
        description="Monte-Carlo TEST 4: N seeds of the +-30 % plant perturbation in parallel "
        "(local cores or Dask), resumable; results in OUT/campaign.parquet, a summary and plots.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run (or resume) a campaign",
                       description="Run the seeds of a campaign with the monolithic reference, "
                       "one JSON file per finished run in OUT/runs/.  Run again with the same "
                       "--out, only the seeds that have no file yet run (with --retry-failed, "
                       "the failed ones too); --fresh starts over.")
    r.add_argument("--seeds", default="0:32", help="seeds: 0:100, 1,5,9 (default 0:32)")
    r.add_argument("--test", default="TEST4",
                   help="the TEST each seed perturbs (default TEST4)")
    r.add_argument("--t-end", type=float, default=20.0,
                   help="simulated time of each run (s), default 20")
    r.add_argument("--Ts", type=float, default=2e-4,
                   help="sampling period of the controller (s), default 2e-4")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override for every run, e.g. controller.a=1500")
    r.add_argument("--workers", type=int, default=None, help="processes (default all cores)")
    r.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on a Dask cluster: a scheduler address (tcp://host:8786) or 'local'")
    r.add_argument("--retry-failed", action="store_true", help="run failed runs again")
    r.add_argument("--fresh", action="store_true", help="discard earlier results in OUT")
    r.add_argument("--out", type=Path, default=Path("results/campaign"),
                   help="campaign folder (default results/campaign)")
    b = sub.add_parser("bench", help="speed-up of the local pool (warm and cold)",
                       description="Time the same TEST-4 seeds on local process pools of "
                       "each size: warm (every worker started and its kernels loaded before "
                       "the clock starts) and cold (clock from creating the pool).")
    b.add_argument("--runs", type=int, default=8, help="seeds timed on each pool (default 8)")
    b.add_argument("--workers", default="1,2", help="pool sizes, default 1,2")
    b.add_argument("--t-end", type=float, default=20.0,
                   help="simulated time of each run (s), default 20")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "bench":
            sizes = [int(x) for x in args.workers.split(",")]
            r = benchmark(args.runs, sizes, args.t_end)
            print(f"{r['runs']} TEST-4 runs of {r['t_end']:g} s on {r['cores']} cores")
            for n, p in r["pools"].items():
                print(f"  {n} worker(s): warm {p['warm_s']:.2f} s (speed-up {p['speedup_warm']:.2f}), "
                      f"cold {p['cold_s']:.2f} s (speed-up {p['speedup_cold']:.2f}), "
                      f"sum of run times {p['sum_run_s']:.2f} s")
            return 0
        seeds = parse_seeds(args.seeds)
        overrides = parse_sets(args.set)
        specs = [RunSpec(seed=s, test=args.test, t_end=args.t_end, Ts=args.Ts,
                         overrides=overrides) for s in seeds]
        if args.fresh and args.out.exists():
            import shutil

            shutil.rmtree(args.out)
        camp = Campaign(args.out, specs)
        finished = camp.done()
        left = len(camp.pending(args.retry_failed))
        failed = sum(r.get("status") != "ok" for r in finished.values())
        where = (f"Dask {args.dask}" if args.dask
                 else f"{args.workers or os.cpu_count()} local process(es)")
        print(f"campaign {args.out}: {len(specs)} runs asked, {len(finished)} finished earlier, "
              f"{left} left" + (f" to run on {where}" if left else ""), flush=True)
        if failed:
            print(f"  {failed} of the earlier runs failed: "
                  + ("they run again (--retry-failed)" if args.retry_failed
                     else "kept as failed (--retry-failed runs them again)"), flush=True)
        if not left:
            print(f"  nothing left to run: the results below are those of the earlier runs in "
                  f"{camp.runs_dir}; to run them again use --fresh (discards {args.out}) or "
                  f"another --out folder", flush=True)
        t0 = time.perf_counter()

        def progress(row: dict[str, Any]) -> None:
            e = row.get("steady_error_max")
            print(f"  {row['key']}: {row['status']}" + (f", steady error {e:.3g} m" if e else "")
                  + (f" ({row['error']})" if row.get("error") else ""), flush=True)

        rows = camp.run(args.workers, args.dask, args.retry_failed, progress)
        path = camp.write_parquet(rows)
        summ = summarize(rows)
        (args.out / "summary.json").write_text(json.dumps(summ, indent=2))
        plot_campaign(rows, args.out / "steady_error.png")
        print((f"done in {time.perf_counter() - t0:.1f} s: " if left else "earlier runs: ")
              + f"{summ['ok']} ok, {summ['failed']} failed")
        if summ["with_steady_window"]:
            print(f"  steady max|e_r,i|: median {summ['steady_error_median']:.3g} m, 95 % "
                  f"{summ['steady_error_p95']:.3g} m, max {summ['steady_error_max']:.3g} m; "
                  f"within 5e-4 m: {100 * summ['fraction_within_tolerance']:.1f} %")
        print(f"  results: {path}, {args.out / 'summary.json'}, {args.out / 'steady_error.png'}")
        return 0 if summ["failed"] == 0 else 1
    except CampaignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
