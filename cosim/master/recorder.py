"""Recording: signals at the output interval, written as they come.

Rows are kept in chunks, so memory grows with the number of recorded points
(never with the number of steps); rows are appended to the CSV file as each
chunk fills and at least every second, so a crash or Ctrl-C keeps what was
computed.  The rows' text (each value ``%.12g``) is made by the compiled
formatter (``native/csv.c``, an eighth of Python's time) where the compiled
code can run, else by Python's ``%``: the same bytes either way.
``close()`` writes the binary result (``.npz`` with names, units
and metadata) from everything recorded.

An output folder has one writer at a time: the recorder holds an exclusive
lock on ``<folder>/.lock`` (holding its pid) from opening the folder to
``close()``, and a second run on the folder is refused by name.  The OS
drops the lock of a process that dies, so a killed run never blocks the
next.  Under the lock, opening clears the earlier run's results (its
``.npz`` and the plots written after its CSV), so the folder never mixes two
runs.  The CSV is written in place, not to a temporary moved at the end,
because a run that is killed must still leave its rows under the CSV's own
name; the ``.npz`` is written to ``<stem>.npz.part`` and moved into place, so
it is whole or absent.

A write that fails (a full disk, an I/O error, no permission) stops the CSV
at its last whole row and raises :class:`RecordingError` naming the file and
the time; the rows stay in memory and ``close()`` still writes the ``.npz``
if it can (``close_failures`` says what could not be written).
"""
from __future__ import annotations

import contextlib
import json
import errno
import os
import time
from pathlib import Path
from typing import IO, Any, Sequence

import numpy as np

from ..errors import CosimError
from ..system.structure import SystemStructureError, vector_elements
from .native.csvtext import CsvText
from .observers import Observer
from .slot import Slot

try:
    import fcntl
except ImportError:  # Windows: no advisory lock, the folder is not guarded
    fcntl = None


class RecordingError(CosimError):
    """The results cannot be written: a busy output folder, a full disk, an
    I/O error or no permission."""


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def lock_folder(folder: Path) -> IO[str]:
    """An exclusive lock on ``folder/.lock`` holding this process's pid;
    closing the returned file releases it.  Refuses a folder another live
    process holds, naming that process."""
    f = open(folder / ".lock", "a+", encoding="utf-8")
    if fcntl is None:
        return f
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        pid = f.read().strip() or "unknown"
        f.close()
        raise RecordingError(
            f"output folder {folder} is in use by another run (pid {pid}): wait for it "
            f"to end, or choose another output folder") from None
    f.truncate(0)
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f


class Recorder:
    """Rows of ``[t, signal values...]``, grown chunk by chunk."""

    def __init__(self, names: Sequence[str], units: Sequence[str | None],
                 out_dir: str | Path | None = None, chunk: int = 2048,
                 stem: str = "result") -> None:
        self.names = ["time"] + list(names)
        self.units = ["s"] + [u or "" for u in units]
        # a chunk of at most about 32 MiB however wide the rows are
        self.chunk = max(16, min(int(chunk), (32 << 20) // (8 * len(self.names))))
        self._chunks: list[np.ndarray] = []
        self._cur = np.empty((self.chunk, len(self.names)))
        self._n = 0  # rows in the current chunk
        self._written = 0  # of which already in the CSV
        self._csv_text: CsvText | None = None
        self.flush_every = 1.0  # s of wall time between CSV flushes
        self._last_flush = time.monotonic()
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.csv_path = self.npz_path = None
        self.close_failures: list[str] = []
        self._csv: IO[bytes] | None = None
        self._lock: IO[str] | None = None
        self._csv_size = 0  # bytes of whole rows in the CSV
        self._csv_t: float | None = None  # time of its last row
        self._pending = False  # the folder is taken over with the first row
        if self.out_dir is not None:
            self.csv_path = self.out_dir / f"{stem}.csv"
            self.npz_path = self.out_dir / f"{stem}.npz"
            self._csv_text = CsvText()
            self._claim()
            self._pending = True

    def _claim(self) -> None:
        """Make and lock the folder (refusing one another run holds) before
        any work.  Its results are taken over (:meth:`_take_over`) only with
        the first row: after the run has started, so a run that fails to
        initialize leaves an earlier result as it was."""
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self._lock = lock_folder(self.out_dir)
        except FileExistsError:
            raise RecordingError(f"output folder {self.out_dir} is a file: choose a folder "
                                 f"for the results") from None
        except OSError as exc:
            raise RecordingError(f"cannot write results into {self.out_dir}: "
                                 f"{_reason(exc)}") from None

    def _take_over(self) -> None:
        """Replace the earlier run's results by this run's CSV (its header)."""
        try:
            self._clear_earlier_run()
            self._csv = open(self.csv_path, "wb", buffering=0)
        except OSError as exc:
            self._unlock()
            raise RecordingError(f"cannot write {exc.filename or self.csv_path}: "
                                 f"{_reason(exc)}") from None
        try:
            self._append((",".join(self.names) + "\n").encode(), None)
        except RecordingError:
            self._unlock()
            raise

    def _clear_earlier_run(self) -> None:
        """Remove the earlier run's ``.npz`` and the plots written after its
        CSV (a user's own older images stay)."""
        csv, npz = self.csv_path, self.npz_path
        earlier = csv.stat().st_mtime_ns if csv.exists() else None
        npz.unlink(missing_ok=True)
        npz.with_name(npz.name + ".part").unlink(missing_ok=True)
        if earlier is not None:
            for png in self.out_dir.glob("*.png"):
                if png.stat().st_mtime_ns >= earlier:
                    png.unlink()

    @property
    def row(self) -> np.ndarray:
        """The next row to fill; call :meth:`commit` when it is filled."""
        return self._cur[self._n]

    def commit(self) -> None:
        self.commit_rows(1)

    def free_rows(self) -> np.ndarray:
        """The rows of the current chunk not yet filled (a view): a caller
        that fills several at once (the compiled loop) writes into them,
        then calls :meth:`commit_rows`."""
        return self._cur[self._n:]

    def commit_rows(self, m: int) -> None:
        """The next ``m`` rows of :meth:`free_rows` are filled."""
        if m <= 0:
            return
        if self._pending:
            self._pending = False
            self._take_over()
        self._n += m
        if self._n == self.chunk:
            full, written = self._cur, self._written
            self._chunks.append(full)
            self._cur = np.empty((self.chunk, len(self.names)))
            self._n = self._written = 0
            self._write_csv(full[written:])
        elif self._csv is not None and time.monotonic() - self._last_flush > self.flush_every:
            # a slow run (or one killed outright) keeps its rows up to a second ago
            rows = self._cur[self._written:self._n]
            self._written = self._n
            self._write_csv(rows)

    def _write_csv(self, rows: np.ndarray) -> None:
        if self._csv is not None and len(rows):
            self._append(self._csv_text(rows), float(rows[-1, 0]))
        self._last_flush = time.monotonic()

    def _append(self, data: bytes | memoryview, t: float | None) -> None:
        """Write whole rows (one system call unless the kernel takes less);
        on failure cut the file back to its last whole row, close it and
        raise, naming the file and the time."""
        fd = self._csv.fileno()
        view = memoryview(data)
        try:
            while view:
                written = os.write(fd, view)
                if written == 0:  # no room and no error: as a full disk
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                view = view[written:]
        except OSError as exc:
            try:
                os.ftruncate(fd, self._csv_size)
                kept = (f"it keeps the rows up to t = {self._csv_t:.9g} s"
                        if self._csv_t is not None else "it holds the header only")
            except OSError:
                kept = "its last row may be cut"
            self._close_csv()
            when = f" at t = {t:.9g} s" if t is not None else ""
            raise RecordingError(f"cannot write {self.csv_path}{when}: {_reason(exc)} "
                                 f"({kept})") from None
        self._csv_size += len(data)
        if t is not None:
            self._csv_t = t

    def _close_csv(self) -> None:
        if self._csv is not None:
            with contextlib.suppress(OSError):  # nothing is buffered: rows went out with os.write
                self._csv.close()
            self._csv = None

    def _unlock(self) -> None:
        self._close_csv()
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    @property
    def n_rows(self) -> int:
        return len(self._chunks) * self.chunk + self._n

    def data(self) -> np.ndarray:
        return np.concatenate(self._chunks + [self._cur[: self._n]], axis=0)

    @property
    def paths(self) -> dict[str, Path]:
        """The files that hold results (the ``.npz`` once it is written);
        none before the first row (the folder is not taken over)."""
        if self.csv_path is None or self._pending:
            return {}
        out = {"csv": self.csv_path}
        if self.npz_path.exists():
            out["npz"] = self.npz_path
        return out

    def close(self, metadata: dict[str, Any] | None = None) -> np.ndarray:
        """Flush the CSV, write the ``.npz``, release the folder; returns all
        rows.  What cannot be written is listed in ``close_failures``, not
        raised: the rows in memory are what the caller still has."""
        data = self.data()
        if self._pending:  # the run never started: the folder keeps what it held
            self._pending = False
            self._unlock()
        if self._lock is None:
            return data
        metadata = dict(metadata or {})
        if self._csv is not None:
            try:
                self._write_csv(self._cur[self._written:self._n])
            except RecordingError as exc:
                self.close_failures.append(str(exc))
                metadata["write_failure"] = str(exc)
        self._close_csv()
        part = self.npz_path.with_name(self.npz_path.name + ".part")
        try:
            with open(part, "wb") as f:
                np.savez(f, data=data, names=np.array(self.names),
                         units=np.array(self.units), metadata=json.dumps(metadata))
            os.replace(part, self.npz_path)
        except OSError as exc:
            with contextlib.suppress(OSError):
                part.unlink(missing_ok=True)
            self.close_failures.append(f"cannot write {self.npz_path}: {_reason(exc)}")
        self._unlock()
        return data


def recorded_signals(texts: Sequence[str], slots: dict[str, Slot]) -> list[tuple[str, str]]:
    """``experiment.record`` as ``(component, variable)`` pairs, vectors
    expanded; every entry checked against the FMUs' declarations.  A signal
    named twice (``plant.r`` and ``plant.r[1]``) is recorded once, where it
    is first named."""
    out: list[tuple[str, str]] = []
    for text in texts:
        if "." not in text:
            raise SystemStructureError(f"experiment.record: {text!r} is not component.variable")
        c, v = text.split(".", 1)
        if c not in slots:
            raise SystemStructureError(
                f"experiment.record: {text!r}: no component {c!r} (components: {', '.join(slots)})")
        comp = slots[c].comp
        elems = vector_elements(comp, v)
        if not elems:
            raise SystemStructureError(f"experiment.record: {text!r}: "
                                       + comp.unknown_variable_message(v))
        for e in elems:
            var = comp.variables[e]
            problem = comp.exchange_problem(e)
            if problem:
                raise SystemStructureError(f"experiment.record: {c}.{e} {problem}")
            if var.causality not in ("input", "output"):
                raise SystemStructureError(
                    f"experiment.record: {c}.{e} is a {var.causality}; inputs and outputs are "
                    f"recorded (a parameter's value is in the scenario)")
            out.append((c, e))
    return list(dict.fromkeys(out))


def memory_bytes() -> int | None:
    """This machine's physical memory (None where it cannot be read)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def check_recording_size(n_signals: int, n_rows: int) -> None:
    """Refuse a recording that would take more than half of this machine's
    memory (the rows are kept in memory for the result), before any work."""
    need = (n_signals + 1) * n_rows * 8
    total = memory_bytes()
    if total is not None and need > total // 2:
        raise SystemStructureError(
            f"experiment.record: {n_signals} signals x {n_rows} rows would take "
            f"{need / 2**30:.3g} GiB of memory, more than half of this machine's "
            f"{total / 2**30:.3g} GiB; record fewer signals or a longer "
            f"experiment.output_interval", ("experiment", "record"))


class RecordingObserver(Observer):
    """Rows of the recorded signals at the start, every ``record_every``-th
    step and at the end, into a :class:`Recorder`.

    Every recorded signal sits in the system's value array (the execution
    puts recorded outputs among the values it reads, and gives recorded
    inputs that nothing drives a place holding their start value), so a row
    is one gather from that array (``index``).  Recorded inputs are taken as
    they stand at ``t`` (the connected outputs and the events' values), not
    as last written: the slots in ``input_slots`` gather first.  The
    compiled loop takes rows the same way (:mod:`cosim.master.native`)."""

    def __init__(self, signals: Sequence[tuple[str, str]], slots: dict[str, Slot],
                 values: np.ndarray, out_dir: str | Path | None, every: int, n: int) -> None:
        self.every, self.n = every, n
        check_recording_size(len(signals), n // every + 2)
        units = [slots[c].comp.variables[v].unit for c, v in signals]
        self.recorder = Recorder([f"{c}.{v}" for c, v in signals], units, out_dir)
        self._values = values
        self.index = np.array([slots[c].offset(v) for c, v in signals], dtype=np.intp)
        self.input_slots = [slots[c] for c in dict.fromkeys(
            c for c, v in signals
            if slots[c].comp.variables[v].causality == "input" and v in slots[c].in_names)]

    def record(self, t: float) -> None:
        row = self.recorder.row
        row[0] = t
        for s in self.input_slots:
            s.gather()
        row[1:] = self._values[self.index]
        self.recorder.commit()

    def started(self, ex: Any, t: float) -> None:
        self.record(t)

    def step_complete(self, k: int, t: float) -> None:
        if k % self.every == 0 or k == self.n:
            self.record(t)

    def close(self, metadata: dict[str, Any]) -> np.ndarray:
        """All rows; the CSV flushed and the ``.npz`` written."""
        return self.recorder.close(metadata=metadata)
