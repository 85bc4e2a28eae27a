"""Many independent runs (:class:`Task`) in parallel and resumable, under
sweeps and campaigns: one file per finished run, in this process, on a
local process pool or on Dask (docs/reliability.md says what survives)."""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..errors import CosimError
from ..master.execution import STOP_SIGNALS
from ..master.recorder import RecordingError, lock_folder
from ..progress import above, progress_bar
from .outputs import jsonable, write_arrays, write_json, write_parquet

#: seconds the runs in progress get to finish after a stop is asked, before
#: their workers are stopped (a second Ctrl-C stops them at once)
STOP_GRACE = 2.0
#: a run in progress when its pool broke this many times, with no worker's
#: exit code to blame, is recorded failed rather than tried again
MAX_POOL_BREAKS = 3
#: how long a Dask scheduler address may take to answer
DASK_CONNECT_TIMEOUT = "5s"
#: the row field under which a run function returns arrays to store beside its row
ARRAYS = "_arrays"


class BatchError(CosimError):
    """A batch of runs that cannot run as asked."""


class BatchInterrupted(KeyboardInterrupt):
    """A signal stopped the batch; the runs that finished are recorded (a
    KeyboardInterrupt: a caller who knows nothing of batches stops as on Ctrl-C)."""

    def __init__(self, signum: int, what: str = "campaign") -> None:
        self.signum = signum
        self.signame = signal.Signals(signum).name
        super().__init__(f"{what} stopped by {self.signame}")


@dataclass(frozen=True)
class Task:
    """One run of a batch: ``key`` names its files, ``fields`` start its row,
    ``made_with`` is its manifest; ``plan.fill(task, row, shared)`` computes
    it (a campaign's plan draws with ``seed``, a sweep's runs at ``point``)."""

    key: str
    plan: Any
    fields: dict[str, Any] = field(default_factory=dict)
    made_with: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    point: dict[str, Any] = field(default_factory=dict)

    def manifest(self) -> dict[str, Any]:
        return self.made_with

    def base_row(self, status: str = "ok", error: str | None = None,
                 pid: int | None = None) -> dict[str, Any]:
        return {"key": self.key, **self.fields, "status": status, "error": error, "pid": pid}


RunFunction = Callable[..., dict[str, Any]]


def run_task(task: Task, shared: Any = None) -> dict[str, Any]:
    """The row of one run, filled by its plan; a run that fails is a row
    with its error (only Ctrl-C raises).  ``shared``: what the batch sent
    every worker (the FMU files)."""
    row = task.base_row(pid=os.getpid())
    t0 = time.perf_counter()
    try:
        task.plan.fill(task, row, shared)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # a failed run is a result, not the end of the batch
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                   traceback="".join(traceback.format_exception(exc))[-2000:])
    row.setdefault("wall_time", time.perf_counter() - t0)
    return row


def json_problem(exc: Exception) -> str:
    """Why a JSON file could not be read, for messages."""
    if isinstance(exc, json.JSONDecodeError):
        return (f"not valid JSON, cut short or garbled ({exc.msg}: line {exc.lineno}, "
                f"column {exc.colno})")
    if isinstance(exc, UnicodeDecodeError):
        return f"not text ({exc.reason} at byte {exc.start})"
    if isinstance(exc, OSError):
        return f"cannot be read ({exc.strerror or exc})"
    return str(exc)


#: output folders this process holds, by resolved path (held until it exits)
_HELD: dict[str, Any] = {}


def hold(out: Path, what: str) -> None:
    """Hold ``out`` for this process (``out/.lock``): a second process is refused."""
    key = str(out.resolve())
    if key in _HELD:
        return
    try:
        _HELD[key] = lock_folder(out)
    except RecordingError:
        raise BatchError(f"{what} folder {out} is in use by another process: wait for it "
                         f"to end, or choose another --out folder") from None
    except OSError as exc:
        raise BatchError(f"{what} folder {out}: cannot be locked ({exc.strerror or exc}); "
                         f"give --out a folder you can write") from None


def release(out: Path) -> None:
    """Let another process have ``out`` (after a batch's runs)."""
    f = _HELD.pop(str(out.resolve()), None)
    if f is not None:
        f.close()


def _differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """The fields of two JSON values that differ, as ``name: old -> new``."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in list(old) + [k for k in new if k not in old]:
            out += _differences(old.get(k), new.get(k), f"{prefix}.{k}" if prefix else str(k))
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [d for i, (a, b) in enumerate(zip(old, new))
                for d in _differences(a, b, f"{prefix}[{i}]")]
    if old == new:
        return []
    shown = [json.dumps(v)[:80] for v in (old, new)]
    return [f"{prefix or 'value'}: {shown[0]} then, {shown[1]} now"]


def _as_json(obj: Any) -> Any:
    """``obj`` as it reads back from its JSON file."""
    return json.loads(json.dumps(obj, default=jsonable))


class Batch:
    """A set of runs with its folder: ``runs/<key>.json`` (``.npz`` beside it
    for a row with arrays), ``<what>.json`` (``settings``, what every run
    shares, and the runs' manifests) and ``<what>.parquet``; ``what`` names
    the batch in messages.  Each run file is read once."""

    def __init__(self, out_dir: str | Path, specs: Sequence[Task], what: str = "campaign",
                 settings: Mapping[str, Any] | None = None) -> None:
        self.out = Path(out_dir)
        self.specs = list(specs)
        self.what = what
        self.settings = _as_json(dict(settings or {}))
        keys = [s.key for s in self.specs]
        if len(set(keys)) != len(keys):
            dup = sorted({k for k in keys if keys.count(k) > 1})
            raise BatchError(f"{what}: runs repeated ({', '.join(dup)}); give each once")
        self.runs_dir = self.out / "runs"
        #: run files found damaged by :meth:`done`, with why: their runs go again
        self.unreadable: dict[Path, str] = {}
        self._finished: dict[str, dict[str, Any]] | None = None
        self._prepared = False

    @property
    def manifest_path(self) -> Path:
        return self.out / f"{self.what}.json"

    def prepare(self) -> None:
        """Create and hold the folder; refuse to resume runs made with other
        settings, or with unknown ones (no manifest)."""
        if self._prepared:
            return
        try:
            self.runs_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BatchError(f"{self.what} folder {self.runs_dir}: cannot be made "
                             f"({exc.strerror or exc}); give --out a folder you can "
                             f"write") from None
        hold(self.out, self.what)
        try:
            self._write_manifest()
        except BaseException:  # a refused batch lets the folder go (its lock file closed)
            release(self.out)
            raise
        self._prepared = True

    def _write_manifest(self) -> None:
        """The manifest of these runs and of the earlier ones; runs made with
        other settings, or with unknown ones, refused."""
        path = self.manifest_path
        mine: dict[str, Any] = {"runs": _as_json({s.key: s.manifest() for s in self.specs})}
        if self.settings:
            mine["settings"] = self.settings
        if not path.exists() and any(self.runs_dir.glob("*.json")):
            raise BatchError(f"{self.what} {self.out}: runs/ holds runs but there is no "
                             f"{path.name} to say what settings made them (a --fresh cut "
                             f"short, or the file removed); use --fresh to start over or "
                             f"another --out folder")
        if path.exists():
            mine["runs"] = {**self._same_settings(self._read_manifest(path), mine),
                            **mine["runs"]}
        write_json(path, mine)

    def _same_settings(self, old: dict[str, Any], mine: dict[str, Any]) -> dict[str, Any]:
        """The runs of manifest ``old``; settings or runs unlike ``mine`` refused."""
        remedy = "use another --out folder or --fresh to start over"
        changed = _differences(old.get("settings", {}), mine.get("settings", {}))
        if changed and old["runs"]:
            raise BatchError(f"{self.what} {self.out}: its runs were made with other "
                             f"settings ({'; '.join(changed[:4])}); {remedy}")
        for key, spec in mine["runs"].items():
            prev = old["runs"].get(key)
            if prev is not None and prev != spec:
                raise BatchError(f"{self.what} {self.out}: run {key} was made with {prev}, "
                                 f"now asked with {spec}; {remedy}")
        return old["runs"]

    def start_over(self) -> None:
        """``--fresh``: empty the folder of an earlier batch (and only of one)."""
        out = self.out
        if not out.exists():
            return
        if not out.is_dir():
            raise BatchError(f"--out {out} is a file, not a folder; give the {self.what} a "
                             f"folder of its own")
        if not ((out / self.manifest_path.name).exists() or self.runs_dir.is_dir()):
            raise BatchError(f"--fresh: {out} holds no earlier {self.what} "
                             f"({self.manifest_path.name}, runs/), so nothing was removed; "
                             f"give --out the {self.what}'s own folder")
        hold(out, self.what)
        for child in out.iterdir():
            if child.name == ".lock":
                continue
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
        self._finished, self._prepared = None, False

    def _read_manifest(self, path: Path) -> dict[str, Any]:
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            why = json_problem(exc)
        else:
            if isinstance(old, dict) and isinstance(old.get("runs", {}), dict):
                return {**old, "runs": old.get("runs", {})}
            why = f'JSON, but not a {self.what} manifest (an object with "runs")'
        # without it nothing tells whether the runs on disk were made with these settings
        raise BatchError(f"{path}: {why}; it records the settings the runs in "
                         f"{self.runs_dir} were made with, so the {self.what} is refused: "
                         f"restore the file, or start over with --fresh (discards "
                         f"{self.out}) or another --out folder")

    def _read_run(self, key: str) -> dict[str, Any] | None:
        """The row of run ``key``; None without a whole file (and arrays)."""
        path = self.runs_dir / f"{key}.json"
        if not path.exists():
            return None
        try:
            row = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            self.unreadable[path] = json_problem(exc)
            return None
        if not (isinstance(row, dict) and row.get("key") == key
                and row.get("status") in ("ok", "failed")):
            self.unreadable[path] = f"JSON, but not the record of run {key}"
            return None
        if row.get("arrays") and not (self.runs_dir / row["arrays"]).exists():
            self.unreadable[path] = f"its signals {row['arrays']} are missing"
            return None
        return row

    def done(self, retry_failed: bool = False) -> dict[str, dict[str, Any]]:
        """Rows of the finished runs by key (a damaged file is not finished)."""
        if self._finished is None:
            rows = {s.key: self._read_run(s.key) for s in self.specs}
            self._finished = {k: r for k, r in rows.items() if r is not None}
        return {k: r for k, r in self._finished.items()
                if not (retry_failed and r.get("status") != "ok")}

    def pending(self, retry_failed: bool = False) -> list[Task]:
        finished = self.done(retry_failed)
        return [s for s in self.specs if s.key not in finished]

    def record(self, row: dict[str, Any]) -> None:
        """Store a finished run: its arrays, then the row that makes it finished."""
        arrays = row.pop(ARRAYS, None)
        if arrays:
            name = f"{row['key']}.npz"
            write_arrays(self.runs_dir / name, arrays)
            row["arrays"] = name
        path = self.runs_dir / f"{row['key']}.json"
        write_json(path, row)
        self.unreadable.pop(path, None)
        if self._finished is not None:
            self._finished[row["key"]] = _as_json(row)

    def arrays(self, row: Mapping[str, Any]) -> dict[str, np.ndarray]:
        if not row.get("arrays"):
            return {}
        path = self.runs_dir / row["arrays"]
        try:
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:
            raise BatchError(f"{path}: cannot be read ({exc}); delete it and "
                             f"{path.with_suffix('.json').name} to run it again") from None

    def rows(self) -> list[dict[str, Any]]:
        done = self.done()
        return [done[s.key] for s in self.specs if s.key in done]

    def run(self, workers: int | None = None, dask: str | None = None,
            retry_failed: bool = False,
            progress: Callable[[dict[str, Any]], None] | None = None,
            run: RunFunction = run_task, warm: Callable[[], None] | None = None,
            shared: Any = None, inline: bool = False) -> list[dict[str, Any]]:
        """Execute the pending runs and return every row, in order: in this
        process (``inline``), on Dask (``dask``: a scheduler address or
        ``"local"``) or on the local pool.  ``warm`` (default: the plan's)
        prepares each worker; ``shared`` (Dask) reaches ``run`` as
        ``shared=``.  A signal raises :class:`BatchInterrupted`, the
        finished runs recorded."""
        self.prepare()
        if warm is None and self.specs:
            warm = getattr(self.specs[0].plan, "warm", None)
        try:
            todo = self.pending(retry_failed)
            if todo:
                with progress_bar(len(todo), self.what, "run") as bar:
                    on_row = self._on_row(progress, bar)
                    if inline:
                        for task in todo:
                            on_row(run(task))
                    elif dask is None:
                        run_local(todo, workers, on_row, run, warm, self.what)
                    else:
                        run_dask(todo, dask, workers, on_row, run, warm, shared, self.what)
            return self.rows()
        finally:
            release(self.out)
            self._prepared = False

    def _on_row(self, progress: Callable[[dict[str, Any]], None] | None,
                bar: Any) -> Callable[[dict[str, Any]], None]:
        """Record a row, show it with ``progress`` above the bar, count it."""
        def on_row(row: dict[str, Any]) -> None:
            self.record(row)
            if progress is not None:
                with above(bar):
                    progress(row)
            bar.update()
        return on_row

    def write_parquet(self, rows: Sequence[dict[str, Any]], name: str | None = None) -> Path:
        return write_parquet(rows, self.out / (name or f"{self.what}.parquet"))


# -- the command line of a batch ---------------------------------------------


def names(text: str) -> list[str]:
    """A comma-separated option's values, ``"rk4, dopri5"`` -> ``["rk4", "dopri5"]``."""
    return [x.strip() for x in text.split(",") if x.strip()]


def add_system_options(p: argparse.ArgumentParser) -> None:
    """The settings every run of a batch shares, and where its FMUs are."""
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting of every run, e.g. experiment.stop=2 or controller.a=1500")
    p.add_argument("--fmu-dir", type=Path, default=None,
                   help="folder of the project's FMUs (default $AUV_FMU_DIR or build/fmus)")


def add_batch_options(p: argparse.ArgumentParser, out_help: str) -> None:
    """The options of a command that runs a batch: where it runs and its folder."""
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default all cores)")
    p.add_argument("--dask", "--scheduler", dest="dask", default=None, metavar="ADDRESS",
                   help="run on a Dask cluster: a scheduler address (tcp://host:8786) or "
                   "'local' for a local cluster of --workers processes")
    p.add_argument("--shared-fmus", action="store_true",
                   help="with --dask: the workers read the FMU files at their paths here (a "
                   "shared file system) instead of being sent them")
    p.add_argument("--retry-failed", action="store_true", help="run failed runs again")
    p.add_argument("--fresh", action="store_true", help="discard earlier results in --out")
    p.add_argument("--out", type=Path, default=None, help=out_help)


def check_batch_options(args: argparse.Namespace, ships_fmus: bool = True) -> None:
    """Refuse ``--workers`` or ``--shared-fmus`` given wrong, before anything runs."""
    if args.workers is not None:
        pool_size(args.workers)
    if ships_fmus and args.shared_fmus and args.dask is None:
        raise BatchError("--shared-fmus: only with --dask (local workers read the files here)")


def resume(batch: Batch, args: argparse.Namespace) -> tuple[dict[str, dict[str, Any]], int, str]:
    """``--fresh``, the folder prepared, damaged run files warned of: the
    finished rows, how many are left and a phrase saying both and where."""
    if args.fresh:
        batch.start_over()
    batch.prepare()
    finished = batch.done()
    for path, why in batch.unreadable.items():
        print(f"warning: {path}: {why}; ignored, its run goes again", file=sys.stderr)
    left = len(batch.pending(args.retry_failed))
    where = (f"Dask {args.dask}" if args.dask
             else f"{args.workers or os.cpu_count()} local process(es)")
    return finished, left, (f"{len(finished)} finished earlier, {left} left"
                            + (f" to run on {where}" if left else ""))


def command(run: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """``run(args)`` as an exit code: a user's mistake one ``error:`` line and 2."""
    from plant.parameters import ParameterError

    try:
        return run(args)
    except (CosimError, ParameterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # outside the runs: nothing of theirs is lost
        print("error: interrupted", file=sys.stderr)
        return 130
    finally:  # the command's folders are free for the next command of this process
        for held in list(_HELD):
            release(Path(held))


# -- execution -------------------------------------------------------------


class _StopRequest:
    """Ctrl-C, SIGTERM and SIGHUP while runs execute: the first asks to stop,
    a second not to wait (set in the main thread only; an ignored one stays so)."""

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


def pool_size(workers: int | None) -> int:
    """The number of worker processes ``--workers`` asks for (None: every core)."""
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise BatchError(f"--workers {workers}: give a number of processes >= 1 (leave it "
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
#: event set when the batch stops (queued runs are then skipped)
_STARTED: Any = None
_SKIP: Any = None


def _die_with(parent: int) -> None:
    """On Linux, die with ``parent`` (even by SIGKILL): no orphan computes on."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the request was made
        os._exit(1)


def _init_worker(parent: int, started: Any, skip: Any,
                 warm: Callable[[], None] | None) -> None:
    """Start a pool worker; Ctrl-C and hang-ups are the parent's to handle."""
    global _STARTED, _SKIP
    _die_with(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    _STARTED, _SKIP = started, skip
    if warm is not None:
        try:
            warm()
        except Exception:  # noqa: BLE001 - what cannot load fails each run with its message
            pass


def _in_worker(run: RunFunction, spec: Task) -> dict[str, Any] | None:
    if _SKIP.is_set():
        return None
    # one write below PIPE_BUF: whole even if the worker dies right after
    _STARTED.send_bytes(f"{os.getpid()} {spec.key}".encode())
    return run(spec)


class _PoolRound:
    """One local process pool over some runs, until they finished, a worker
    died (the rest go on in a new pool) or a stop was asked."""

    def __init__(self, specs: Sequence[Task], size: int, run: RunFunction,
                 on_row: Callable[[dict[str, Any]], None], stop: _StopRequest,
                 breaks: dict[str | None, int], warm: Callable[[], None] | None,
                 what: str) -> None:
        ctx = multiprocessing.get_context()
        self._reader, self._writer = ctx.Pipe(duplex=False)
        self._skip = ctx.Event()
        self.pool = ProcessPoolExecutor(size, mp_context=ctx, initializer=_init_worker,
                                        initargs=(os.getpid(), self._writer, self._skip, warm))
        self.futures: dict[Future, Task] = {self.pool.submit(_in_worker, run, s): s
                                            for s in specs}
        self.on_row, self.stop, self.breaks, self.what = on_row, stop, breaks, what
        self.recorded: set[str] = set()
        self.started: dict[int, str] = {}  # worker pid -> key of the run it started last
        self.workers: dict[int, Any] = {}  # worker pid -> its multiprocessing.Process

    def run(self) -> list[Task]:
        """Run the pool; returns the runs to try again in a new pool."""
        pending = set(self.futures)
        try:
            while pending:
                if self.stop.signum is not None:
                    self._stop(pending)
                    raise BatchInterrupted(self.stop.signum, self.what)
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
        row = (f.result() if exc is None
               else spec.base_row("failed", f"{type(exc).__name__}: {exc}"))
        if row is not None and spec.key not in self.recorded:  # None: skipped while stopping
            self.recorded.add(spec.key)
            self.on_row(row)
        return False

    def _failed(self, spec: Task, error: str) -> None:
        self.recorded.add(spec.key)
        self.on_row(spec.base_row("failed", error))

    def _after_break(self) -> list[Task]:
        self.pool.shutdown(wait=True)  # the pool joins its workers: exit codes are final
        if self.stop.signum is not None:  # the signal that stops us reached the workers too
            raise BatchInterrupted(self.stop.signum, self.what)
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
                raise BatchError(
                    f"the local worker processes die before they run anything (exit codes: "
                    f"{', '.join(_death(c) for c in codes.values() if c is not None)}); "
                    f"the messages above say why")
            self._failed(unfinished.pop(key), f"worker process died while this run was in "
                         f"progress, {MAX_POOL_BREAKS} times (BrokenProcessPool; exit codes: "
                         f"{', '.join(_death(c) for c in codes.values() if c is not None)})")
        return list(unfinished.values())

    def _stop(self, pending: set[Future]) -> None:
        """Cancel the queued runs, give the others STOP_GRACE s, stop the workers."""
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


def run_local(specs: Sequence[Task], workers: int | None,
              on_row: Callable[[dict[str, Any]], None], run: RunFunction,
              warm: Callable[[], None] | None = None, what: str = "campaign") -> None:
    """Run ``specs`` on local process pools, ``on_row`` getting each row;
    a dead worker's run is a failed row."""
    size = pool_size(workers)
    breaks: dict[str | None, int] = {}
    todo = list(specs)
    with _StopRequest() as stop:
        while todo:
            todo = _PoolRound(todo, min(size, len(todo)), run, on_row, stop, breaks, warm,
                              what).run()


def dask_client(address: str, workers: int | None = None) -> Any:
    """A Dask client for ``address`` (``"local"``: ``workers`` local processes)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise BatchError("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    if address == "local":
        cluster = LocalCluster(n_workers=pool_size(workers), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        return Client(cluster)
    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT)
    except ValueError as exc:
        raise BatchError(f"--dask {address}: not a scheduler address ({exc}); give "
                         f"tcp://HOST:PORT or 'local'") from None
    except OSError as exc:  # TimeoutError is one
        raise BatchError(f"--dask {address}: no Dask scheduler answered within "
                         f"{DASK_CONNECT_TIMEOUT} ({exc}); check the address and that "
                         f"'dask scheduler' runs there, or use --dask local") from None


def run_dask(specs: Sequence[Task], address: str, workers: int | None,
             on_row: Callable[[dict[str, Any]], None], run: RunFunction,
             warm: Callable[[], None] | None = None, shared: Any = None,
             what: str = "campaign") -> None:
    """Run ``specs`` on Dask, ``on_row`` getting each row; ``shared`` is
    broadcast once; a task Dask gives up on (``KilledWorker``) is a failed row."""
    from dask.distributed import TimeoutError as DaskTimeout, wait as dask_wait

    client = dask_client(address, workers)
    try:
        with _StopRequest() as stop:
            if warm is not None:
                try:
                    client.run(warm)
                except Exception:  # noqa: BLE001 - what cannot load fails each run, saying why
                    pass
            extra = {}
            if shared is not None:
                extra["shared"] = client.scatter(shared, broadcast=True, hash=False)
            futures = client.map(run, list(specs), pure=False, **extra)
            spec_of = {f.key: s for f, s in zip(futures, specs)}
            pending = set(futures)
            while pending:
                if stop.signum is not None:
                    client.cancel(list(pending))
                    raise BatchInterrupted(stop.signum, what)
                try:
                    done, pending = dask_wait(pending, timeout=0.25, return_when="FIRST_COMPLETED")
                except DaskTimeout:
                    continue
                for f in done:
                    if f.status == "finished":
                        on_row(f.result())
                        continue
                    exc = f.exception() if f.status == "error" else None
                    on_row(spec_of[f.key].base_row(
                        "failed", f"{type(exc).__name__}: {exc}" if exc is not None
                        else f"the Dask task was {f.status}"))
    finally:
        cluster = client.cluster if address == "local" else None
        client.close()
        if cluster is not None:
            cluster.close()
