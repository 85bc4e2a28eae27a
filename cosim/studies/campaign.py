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

Off the happy path: Ctrl-C, SIGTERM or SIGHUP cancel the runs not started,
give the runs in progress :data:`STOP_GRACE` seconds, stop the workers and
raise :class:`CampaignInterrupted`; the command line then writes the
summary of the finished runs and exits with 128 + the signal number.  A
worker that dies (killed, or a crash inside native code) makes its run a
failed row that says so, and the other runs go on in a new pool.  A run
file that cannot be read is ignored and its run goes again; an unreadable
``campaign.json`` is refused.

Run ``auv-cosim campaign --help``.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from plant.parameters import ParameterError

from ..scenario import parse_sets
from ..errors import CosimError

#: the paper's TEST-4 accuracy claim (Fig. 6 zoom): steady |e_r_i| within 5e-4 m
TOLERANCE = 5e-4
STEADY_FROM = 10.0
#: seconds the runs in progress get to finish after a stop is asked, before
#: their workers are stopped (a second Ctrl-C stops them at once)
STOP_GRACE = 2.0
#: a run in progress when its pool broke this many times, with no worker's
#: exit code to blame, is recorded failed rather than tried again
MAX_POOL_BREAKS = 3
#: most runs in one campaign (its manifest and the rows are held in memory)
MAX_SEEDS = 1_000_000
#: how long a Dask scheduler address may take to answer
DASK_CONNECT_TIMEOUT = "5s"
#: signals that stop a campaign the way Ctrl-C does
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, n))


class CampaignError(CosimError):
    """A campaign that cannot run as asked."""


class CampaignInterrupted(KeyboardInterrupt):
    """A signal stopped the campaign; the runs that finished are recorded.

    A KeyboardInterrupt, so that a caller who knows nothing of campaigns
    stops as on Ctrl-C."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.signame = signal.Signals(signum).name
        super().__init__(f"campaign stopped by {self.signame}")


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


def _output_interval(spec: RunSpec) -> float:
    """Recording interval of a run: the multiple of Ts nearest 1 ms."""
    return spec.Ts * max(1, round(1e-3 / spec.Ts))


def _row(spec: RunSpec, status: str = "ok", error: str | None = None,
         pid: int | None = None) -> dict[str, Any]:
    """The fields every row has, whatever became of the run."""
    return {"key": spec.key, "seed": spec.seed, "test": spec.test, "t_end": spec.t_end,
            "Ts": spec.Ts, "overrides": json.dumps(spec.overrides, sort_keys=True),
            "status": status, "error": error, "pid": pid}


def check_settings(spec: RunSpec) -> None:
    """Build the experiment of ``spec`` in this process: a setting every run
    shares (the TEST, t_end, Ts, the overrides) that cannot run fails here,
    once, instead of in every worker."""
    from ..reference.experiments import experiment

    try:
        experiment(spec.test, spec.overrides, seed=spec.seed, t_end=spec.t_end, Ts=spec.Ts,
                   output_interval=_output_interval(spec))
    except ParameterError as exc:
        raise CampaignError(f"the campaign's settings cannot run: {exc} (from --test, --t-end, "
                            f"--Ts or --set); no run was started") from None


def run_one(spec: RunSpec | dict[str, Any]) -> dict[str, Any]:
    """Simulate one seed and return its row; never raises."""
    if isinstance(spec, dict):
        spec = RunSpec(**spec)
    row = _row(spec, pid=os.getpid())
    t0 = time.perf_counter()
    try:
        from .metrics import run_metrics
        from ..reference.monolithic import simulate

        res = simulate(spec.test, spec.overrides, seed=spec.seed, t_end=spec.t_end, Ts=spec.Ts,
                       output_interval=_output_interval(spec))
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


def _json_problem(exc: Exception) -> str:
    """Why a JSON file could not be read, for messages."""
    if isinstance(exc, json.JSONDecodeError):
        return (f"not valid JSON, cut short or garbled ({exc.msg}: line {exc.lineno}, "
                f"column {exc.colno})")
    if isinstance(exc, UnicodeDecodeError):
        return f"not text ({exc.reason} at byte {exc.start})"
    if isinstance(exc, OSError):
        return f"cannot be read ({exc.strerror or exc})"
    return str(exc)


def _write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` to ``path`` whole or not at all (a temporary, then a rename)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(obj, indent=1, default=float))
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CampaignError(f"{path}: cannot be written ({exc.strerror or exc}); what was "
                            f"recorded before is kept: free space or fix the permissions and "
                            f"run the same command again to resume") from None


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
        #: run files found damaged by :meth:`done`, with why: their runs go again
        self.unreadable: dict[Path, str] = {}

    def _manifest(self) -> dict[str, Any]:
        return {"runs": {s.key: asdict(s) for s in self.specs}}

    def prepare(self) -> None:
        """Create the folder; refuse to resume runs that were made with other settings."""
        try:
            self.runs_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CampaignError(f"campaign folder {self.runs_dir}: cannot be made "
                                f"({exc.strerror or exc}); give --out a folder you can "
                                f"write") from None
        path = self.out / "campaign.json"
        mine = self._manifest()
        if path.exists():
            old = self._read_manifest(path)
            for key, spec in mine["runs"].items():
                prev = old["runs"].get(key)
                if prev is not None and prev != json.loads(json.dumps(spec)):
                    raise CampaignError(
                        f"campaign {self.out}: run {key} was made with {prev}, now asked with "
                        f"{spec}; use another --out folder or --fresh to start over")
            mine["runs"] = {**old["runs"], **mine["runs"]}
        _write_json(path, mine)

    def _read_manifest(self, path: Path) -> dict[str, Any]:
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            why = _json_problem(exc)
        else:
            if isinstance(old, dict) and isinstance(old.get("runs", {}), dict):
                return {**old, "runs": old.get("runs", {})}
            why = 'JSON, but not a campaign manifest (an object with "runs")'
        # without it nothing tells whether the runs on disk were made with these settings
        raise CampaignError(f"{path}: {why}; it records the settings the runs in "
                            f"{self.runs_dir} were made with, so the campaign is refused: "
                            f"restore the file, or start over with --fresh (discards "
                            f"{self.out}) or another --out folder")

    def _read_run(self, key: str) -> dict[str, Any] | None:
        """The row of run ``key``; None if it has no file or none that is whole."""
        path = self.runs_dir / f"{key}.json"
        if not path.exists():
            return None
        try:
            row = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            self.unreadable[path] = _json_problem(exc)
            return None
        if not (isinstance(row, dict) and row.get("key") == key
                and row.get("status") in ("ok", "failed")):
            self.unreadable[path] = f"JSON, but not the record of run {key}"
            return None
        self.unreadable.pop(path, None)
        return row

    def done(self, retry_failed: bool = False) -> dict[str, dict[str, Any]]:
        """Rows of the finished runs of this campaign, by key (a run whose
        file is damaged is not finished: see :attr:`unreadable`)."""
        out = {}
        for s in self.specs:
            row = self._read_run(s.key)
            if row is None or (retry_failed and row.get("status") != "ok"):
                continue
            out[s.key] = row
        return out

    def pending(self, retry_failed: bool = False) -> list[RunSpec]:
        finished = self.done(retry_failed)
        return [s for s in self.specs if s.key not in finished]

    def record(self, row: dict[str, Any]) -> None:
        _write_json(self.runs_dir / f"{row['key']}.json", row)

    def rows(self) -> list[dict[str, Any]]:
        """Every finished row of the campaign, in seed order."""
        done = self.done()
        return [done[s.key] for s in self.specs if s.key in done]

    def run(self, workers: int | None = None, dask: str | None = None,
            retry_failed: bool = False,
            progress: Callable[[dict[str, Any]], None] | None = None,
            run: Callable[[RunSpec], dict[str, Any]] = run_one) -> list[dict[str, Any]]:
        """Execute the pending runs (``dask``: a scheduler address, ``"local"``
        for a local Dask cluster, None for the local process pool) and return
        every row of the campaign, in seed order.  ``run`` (a module-level
        function, it is sent to the workers) computes one row.

        Raises :class:`CampaignInterrupted` on Ctrl-C, SIGTERM or SIGHUP,
        after the runs that finished were recorded."""
        self.prepare()
        todo = self.pending(retry_failed)
        if todo:
            if dask is None:
                run_local(todo, workers, self._on_row(progress), run)
            else:
                run_dask(todo, dask, workers, self._on_row(progress), run)
        return self.rows()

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


# -- execution -------------------------------------------------------------


class _StopRequest:
    """Ctrl-C, SIGTERM and SIGHUP while runs execute: the first asks the
    campaign to stop, a second to stop without waiting for the runs in
    progress.  Handlers are only set in the main thread (Python allows no
    other), and a signal ignored before (``nohup``) stays ignored."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.count = 0
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopRequest:
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                if signal.getsignal(s) is not signal.SIG_IGN:
                    self._previous[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
        self.count += 1

    def __exit__(self, *exc: Any) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def _pool_size(workers: int | None) -> int:
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise CampaignError(f"--workers {workers}: give a number of processes >= 1 (leave it "
                            f"out to use all {os.cpu_count()} cores)")
    return workers


def _death(exitcode: int) -> str:
    """A worker's exit code, as a reader wants it."""
    if exitcode < 0:
        try:
            return f"signal {-exitcode}, {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit code {exitcode}"


#: in a pool worker: the pipe on which it says which run it starts, and the
#: event set when the campaign stops (queued runs are then skipped)
_STARTED: Any = None
_SKIP: Any = None


def _die_with(parent: int) -> None:
    """On Linux, have the kernel kill this process when ``parent`` dies, even
    by SIGKILL: an orphaned worker would go on computing runs nobody records."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the request was made
        os._exit(1)


def _init_worker(parent: int, started: Any, skip: Any) -> None:
    """Start a pool worker.  Ctrl-C and a hang-up reach the whole process
    group: the parent alone decides what they do."""
    global _STARTED, _SKIP
    _die_with(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    _STARTED, _SKIP = started, skip
    try:
        warm()
    except Exception:  # noqa: BLE001 - a kernel that cannot load fails each run with its message
        pass


def _in_worker(run: Callable[[RunSpec], dict[str, Any]], spec: RunSpec
               ) -> dict[str, Any] | None:
    if _SKIP.is_set():
        return None
    # one write below PIPE_BUF: whole even if the worker dies right after
    _STARTED.send_bytes(f"{os.getpid()} {spec.key}".encode())
    return run(spec)


class _PoolRound:
    """One local process pool over some runs, until they all finished, a
    worker died (which breaks the pool: the runs not finished are returned,
    to go on in a new one) or a stop was asked."""

    def __init__(self, specs: Sequence[RunSpec], size: int,
                 run: Callable[[RunSpec], dict[str, Any]],
                 on_row: Callable[[dict[str, Any]], None], stop: _StopRequest,
                 breaks: dict[str | None, int]) -> None:
        ctx = multiprocessing.get_context()
        self._reader, self._writer = ctx.Pipe(duplex=False)
        self._skip = ctx.Event()
        self.pool = ProcessPoolExecutor(size, mp_context=ctx, initializer=_init_worker,
                                        initargs=(os.getpid(), self._writer, self._skip))
        self.futures: dict[Future, RunSpec] = {self.pool.submit(_in_worker, run, s): s
                                               for s in specs}
        self.on_row, self.stop, self.breaks = on_row, stop, breaks
        self.recorded: set[str] = set()
        self.started: dict[int, str] = {}  # worker pid -> key of the run it started last
        self.workers: dict[int, Any] = {}  # worker pid -> its multiprocessing.Process

    def run(self) -> list[RunSpec]:
        """Run the pool; returns the runs to try again in a new pool."""
        pending = set(self.futures)
        try:
            while pending:
                if self.stop.signum is not None:
                    self._stop(pending)
                    raise CampaignInterrupted(self.stop.signum)
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                self._watch()
                if [f for f in done if self._take(f)]:
                    return self._after_break()
            return []
        except BaseException:
            self._stop_workers()
            raise
        finally:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self._reader.close()
            self._writer.close()

    def _watch(self) -> None:
        # the pool keeps its worker processes only in this attribute; their
        # exit codes tell the worker that died from those the pool stopped
        self.workers.update(getattr(self.pool, "_processes", None) or {})
        while self._reader.poll():
            pid, key = self._reader.recv_bytes().decode().split()
            self.started[int(pid)] = key

    def _take(self, f: Future) -> bool:
        """Record the row ``f`` finished with; True if the pool broke under it."""
        if f.cancelled():
            return False
        exc = f.exception()
        if isinstance(exc, BrokenProcessPool):
            return True
        spec = self.futures[f]
        row = f.result() if exc is None else _row(spec, "failed", f"{type(exc).__name__}: {exc}")
        if row is not None and spec.key not in self.recorded:  # None: skipped while stopping
            self.recorded.add(spec.key)
            self.on_row(row)
        return False

    def _failed(self, spec: RunSpec, error: str) -> None:
        self.recorded.add(spec.key)
        self.on_row(_row(spec, "failed", error))

    def _after_break(self) -> list[RunSpec]:
        self.pool.shutdown(wait=True)  # the pool joins its workers: exit codes are final
        if self.stop.signum is not None:  # the signal that stops us reached the workers too
            raise CampaignInterrupted(self.stop.signum)
        for f in self.futures:  # rows that arrived before the break
            if f.done():
                self._take(f)
        self._watch()
        unfinished = {s.key: s for s in self.futures.values() if s.key not in self.recorded}
        codes = {pid: p.exitcode for pid, p in self.workers.items()}
        # the pool stops the workers that survive a death with SIGTERM
        died = {self.started.get(pid): code for pid, code in codes.items()
                if code not in (None, 0, -signal.SIGTERM)}
        blamed = [key for key in died if key in unfinished]
        for key in blamed:
            self._failed(unfinished.pop(key), f"worker process died ({_death(died[key])}) "
                         f"while this run was in progress; the other runs went on in a new pool")
        if blamed:
            return list(unfinished.values())
        # no exit code names a run (a worker stopped by someone's SIGTERM, or one that
        # died idle): the runs in progress go again, a few times at most
        in_flight = {k for k in self.started.values() if k in unfinished}
        for key in in_flight or {None}:
            self.breaks[key] = self.breaks.get(key, 0) + 1
            if self.breaks[key] < MAX_POOL_BREAKS:
                continue
            if key is None:
                raise CampaignError(
                    f"the local worker processes die before they run anything (exit codes: "
                    f"{', '.join(_death(c) for c in codes.values() if c is not None)}); "
                    f"the messages above say why")
            self._failed(unfinished.pop(key), f"worker process died while this run was in "
                         f"progress, {MAX_POOL_BREAKS} times (BrokenProcessPool; exit codes: "
                         f"{', '.join(_death(c) for c in codes.values() if c is not None)})")
        return list(unfinished.values())

    def _stop(self, pending: set[Future]) -> None:
        """Cancel the runs not started, give those in progress STOP_GRACE
        seconds, then stop the workers."""
        self._skip.set()
        for f in pending:
            f.cancel()
        deadline = time.monotonic() + STOP_GRACE
        while pending and time.monotonic() < deadline and self.stop.count < 2:
            done, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            for f in done:
                self._take(f)
        self._stop_workers()

    def _stop_workers(self) -> None:
        """SIGTERM to the workers still alive, SIGKILL to those alive 1 s later."""
        from multiprocessing.connection import wait as wait_sentinels

        self._watch()
        alive = {p.sentinel: p for p in self.workers.values() if p.exitcode is None}
        for p in alive.values():
            p.terminate()
        deadline = time.monotonic() + 1.0
        while alive and time.monotonic() < deadline:
            for s in wait_sentinels(list(alive), timeout=max(0.0, deadline - time.monotonic())):
                alive.pop(s)
        for p in alive.values():
            p.kill()


def run_local(specs: Sequence[RunSpec], workers: int | None,
              on_row: Callable[[dict[str, Any]], None],
              run: Callable[[RunSpec], dict[str, Any]] = run_one) -> None:
    """Run ``specs`` on a local process pool (default: all cores); ``on_row``
    gets each row as it finishes.  A worker that dies makes its run a failed
    row and the others go on in a new pool; Ctrl-C, SIGTERM or SIGHUP raise
    :class:`CampaignInterrupted` once the workers are stopped."""
    size = _pool_size(workers)
    breaks: dict[str | None, int] = {}
    todo = list(specs)
    with _StopRequest() as stop:
        while todo:
            todo = _PoolRound(todo, min(size, len(todo)), run, on_row, stop, breaks).run()


def dask_client(address: str, workers: int | None = None) -> Any:
    """A Dask client for ``address`` (``"local"``: a local cluster with
    ``workers`` single-threaded worker processes)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise CampaignError("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    if address == "local":
        cluster = LocalCluster(n_workers=_pool_size(workers), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        return Client(cluster)
    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT)
    except ValueError as exc:
        raise CampaignError(f"--dask {address}: not a scheduler address ({exc}); give "
                            f"tcp://HOST:PORT or 'local'") from None
    except OSError as exc:  # TimeoutError is one
        raise CampaignError(f"--dask {address}: no Dask scheduler answered within "
                            f"{DASK_CONNECT_TIMEOUT} ({exc}); check the address and that "
                            f"'dask scheduler' runs there, or use --dask local") from None


def run_dask(specs: Sequence[RunSpec], address: str, workers: int | None,
             on_row: Callable[[dict[str, Any]], None],
             run: Callable[[RunSpec], dict[str, Any]] = run_one) -> None:
    """Run ``specs`` on a Dask cluster; ``on_row`` gets each row as it
    finishes.  A run whose task fails (Dask gives up on a task whose workers
    died: ``KilledWorker``) is a failed row; Ctrl-C, SIGTERM or SIGHUP cancel
    the tasks and raise :class:`CampaignInterrupted`."""
    from dask.distributed import TimeoutError as DaskTimeout, wait as dask_wait

    client = dask_client(address, workers)
    try:
        with _StopRequest() as stop:
            try:
                client.run(warm)
            except Exception:  # noqa: BLE001 - a kernel that cannot load fails each run, saying why
                pass
            futures = client.map(run, list(specs), pure=False)
            spec_of = {f.key: s for f, s in zip(futures, specs)}
            pending = set(futures)
            while pending:
                if stop.signum is not None:
                    client.cancel(list(pending))
                    raise CampaignInterrupted(stop.signum)
                try:
                    done, pending = dask_wait(pending, timeout=0.25, return_when="FIRST_COMPLETED")
                except DaskTimeout:
                    continue
                for f in done:
                    if f.status == "finished":
                        on_row(f.result())
                        continue
                    exc = f.exception() if f.status == "error" else None
                    on_row(_row(spec_of[f.key], "failed", f"{type(exc).__name__}: {exc}"
                                if exc is not None else f"the Dask task was {f.status}"))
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
    """``"0:100"`` (a range), ``"1,5,9"`` or a mix ``"0:10,42"``: integers
    >= 0 (numpy's generators take no negative seed), at most :data:`MAX_SEEDS`."""
    parts: list[range] = []
    try:
        for part in text.split(","):
            if ":" in part:
                a, b = part.split(":", 1)
                parts.append(range(int(a), int(b)))
            elif part.strip():
                parts.append(range(int(part), int(part) + 1))
    except ValueError:
        raise CampaignError(f"--seeds {text!r}: expected a range 0:100 or a list 1,5,9") from None
    if any(len(r) and r.start < 0 for r in parts):
        raise CampaignError(f"--seeds {text!r}: seeds are integers >= 0")
    count = sum(len(r) for r in parts)
    if count > MAX_SEEDS:  # counted before a list is made: 0:10**12 would fill the memory
        raise CampaignError(f"--seeds {text!r}: {count} runs, more than {MAX_SEEDS} in one "
                            f"campaign; split it into several --out folders")
    seeds = [s for r in parts for s in r]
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


def _bench(args: argparse.Namespace) -> int:
    try:
        sizes = [_pool_size(int(x)) for x in args.workers.split(",")]
    except ValueError:
        raise CampaignError(f"--workers {args.workers!r}: expected pool sizes such as "
                            f"1,2") from None
    if args.runs < 1:
        raise CampaignError(f"--runs {args.runs}: give at least 1 run")
    r = benchmark(args.runs, sizes, args.t_end)
    print(f"{r['runs']} TEST-4 runs of {r['t_end']:g} s on {r['cores']} cores")
    for n, p in r["pools"].items():
        print(f"  {n} worker(s): warm {p['warm_s']:.2f} s (speed-up {p['speedup_warm']:.2f}), "
              f"cold {p['cold_s']:.2f} s (speed-up {p['speedup_cold']:.2f}), "
              f"sum of run times {p['sum_run_s']:.2f} s")
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.workers is not None:
        _pool_size(args.workers)
    seeds = parse_seeds(args.seeds)
    overrides = parse_sets(args.set)
    specs = [RunSpec(seed=s, test=args.test, t_end=args.t_end, Ts=args.Ts,
                     overrides=overrides) for s in seeds]
    check_settings(specs[0])
    if args.fresh and args.out.exists():
        import shutil

        shutil.rmtree(args.out)
    camp = Campaign(args.out, specs)
    camp.prepare()
    finished = camp.done()
    for path, why in camp.unreadable.items():
        print(f"warning: {path}: {why}; ignored, its run goes again", file=sys.stderr)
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

    try:
        rows = camp.run(args.workers, args.dask, args.retry_failed, progress)
    except CampaignInterrupted as stop:
        rows = camp.rows()
        summ = {**summarize(rows), "stopped_by": stop.signame, "asked": len(specs)}
        _write_json(args.out / "summary.json", summ)
        kept = [str(args.out / "summary.json")]
        if rows:
            kept.insert(0, str(camp.write_parquet(rows)))
        print(f"error: campaign stopped by {stop.signame} after {time.perf_counter() - t0:.1f} s: "
              f"{len(rows)} of {len(specs)} runs finished ({summ['ok']} ok, {summ['failed']} "
              f"failed), kept in {camp.runs_dir}; the runs not finished were not recorded; "
              f"the same command resumes with them.  Summary of the finished runs: "
              f"{', '.join(kept)}", file=sys.stderr)
        return 128 + stop.signum
    path = camp.write_parquet(rows)
    summ = summarize(rows)
    _write_json(args.out / "summary.json", summ)
    plot_campaign(rows, args.out / "steady_error.png")
    print((f"done in {time.perf_counter() - t0:.1f} s: " if left else "earlier runs: ")
          + f"{summ['ok']} ok, {summ['failed']} failed")
    if summ["with_steady_window"]:
        print(f"  steady max|e_r,i|: median {summ['steady_error_median']:.3g} m, 95 % "
              f"{summ['steady_error_p95']:.3g} m, max {summ['steady_error_max']:.3g} m; "
              f"within 5e-4 m: {100 * summ['fraction_within_tolerance']:.1f} %")
    print(f"  results: {path}, {args.out / 'summary.json'}, {args.out / 'steady_error.png'}")
    return 0 if summ["failed"] == 0 else 1


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _bench(args) if args.command == "bench" else _run(args)
    except (CosimError, ParameterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # outside the runs: nothing of theirs is lost
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
