"""Recording: signals at the output interval, written as they come.

Rows are kept in chunks, so memory grows with the number of recorded points
(never with the number of steps); rows are appended to the CSV file as each
chunk fills and at least every second, so a crash or Ctrl-C keeps what was
computed.  ``close()``
writes the binary result (``.npz`` with names, units and metadata) from
everything recorded.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..system.structure import SystemStructureError, vector_elements
from .observers import Observer
from .slot import Slot


class Recorder:
    """Rows of ``[t, signal values...]``, grown chunk by chunk."""

    def __init__(self, names: Sequence[str], units: Sequence[str | None],
                 out_dir: str | Path | None = None, chunk: int = 2048,
                 stem: str = "result") -> None:
        self.names = ["time"] + list(names)
        self.units = ["s"] + [u or "" for u in units]
        self.chunk = int(chunk)
        self._chunks: list[np.ndarray] = []
        self._cur = np.empty((self.chunk, len(self.names)))
        self._n = 0  # rows in the current chunk
        self._written = 0  # of which already in the CSV
        self._flushed_rows = 0
        self.flush_every = 1.0  # s of wall time between CSV flushes
        self._last_flush = time.monotonic()
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.csv_path = self.npz_path = None
        self._csv = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.csv_path = self.out_dir / f"{stem}.csv"
            self.npz_path = self.out_dir / f"{stem}.npz"
            self._csv = open(self.csv_path, "w", encoding="utf-8")
            self._csv.write(",".join(self.names) + "\n")
            self._csv.flush()

    @property
    def row(self) -> np.ndarray:
        """The next row to fill; call :meth:`commit` when it is filled."""
        return self._cur[self._n]

    def commit(self) -> None:
        self._n += 1
        if self._n == self.chunk:
            self._chunks.append(self._cur)
            self._write_csv(self._cur[self._written:])
            self._cur = np.empty((self.chunk, len(self.names)))
            self._n = self._written = 0
        elif self._csv is not None and time.monotonic() - self._last_flush > self.flush_every:
            # a slow run (or one killed outright) keeps its rows up to a second ago
            self._write_csv(self._cur[self._written:self._n])
            self._written = self._n

    def _write_csv(self, rows: np.ndarray) -> None:
        if self._csv is not None and len(rows):
            np.savetxt(self._csv, rows, delimiter=",", fmt="%.12g")
            self._csv.flush()
            self._flushed_rows += len(rows)
        self._last_flush = time.monotonic()

    @property
    def n_rows(self) -> int:
        return len(self._chunks) * self.chunk + self._n

    def data(self) -> np.ndarray:
        return np.concatenate(self._chunks + [self._cur[: self._n]], axis=0)

    def close(self, metadata: dict[str, Any] | None = None) -> np.ndarray:
        """Flush the CSV, write the ``.npz``; returns all rows."""
        data = self.data()
        if self._csv is not None:
            self._write_csv(self._cur[self._written:self._n])
            self._csv.close()
            self._csv = None
            np.savez(self.npz_path, data=data, names=np.array(self.names),
                     units=np.array(self.units), metadata=json.dumps(metadata or {}))
        return data


def recorded_signals(texts: Sequence[str], slots: dict[str, Slot]) -> list[tuple[str, str]]:
    """``experiment.record`` as ``(component, variable)`` pairs, vectors
    expanded; every entry checked against the FMUs' declarations."""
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
            if var.type != "Real":
                raise SystemStructureError(
                    f"experiment.record: {c}.{e} is {var.type}; only Real signals are recorded")
            out.append((c, e))
    return out


class RecordingObserver(Observer):
    """Rows of the recorded signals at the start, every ``record_every``-th
    step and at the end, into a :class:`Recorder`.

    Recorded outputs are among the values the master reads anyway (the
    execution adds them to the output buffers), so a row is one gather
    from the system's output array; recorded inputs are taken as they stand
    at ``t`` (the connected outputs and the events' values), not as last
    written."""

    def __init__(self, signals: Sequence[tuple[str, str]], slots: dict[str, Slot],
                 outputs: np.ndarray, out_dir: str | Path | None, every: int, n: int) -> None:
        self.every, self.n = every, n
        units = [slots[c].comp.variables[v].unit for c, v in signals]
        self.recorder = Recorder([f"{c}.{v}" for c, v in signals], units, out_dir)
        self._outputs = outputs
        self._idx = None
        if all(v in slots[c].out_names for c, v in signals):
            self._idx = np.array([slots[c].out_offset + slots[c].out_names.index(v)
                                  for c, v in signals], dtype=np.intp)
        self._sources = []
        for col, (c, v) in enumerate(signals, start=1):
            s = slots[c]
            if v in s.out_names:
                self._sources.append((col, s.outbuf.values, s.out_names.index(v)))
            else:
                self._sources.append((col, s.inbuf.values, s.in_names.index(v)))
        self._inputs = [slots[c] for c in dict.fromkeys(
            c for c, v in signals if v not in slots[c].out_names)]

    def record(self, t: float) -> None:
        row = self.recorder.row
        row[0] = t
        if self._idx is not None:
            row[1:] = self._outputs[self._idx]
        else:
            for s in self._inputs:
                s.gather()
            for col, vals, i in self._sources:
                row[col] = vals[i]
        self.recorder.commit()

    def started(self, ex: Any, t: float) -> None:
        self.record(t)

    def step_complete(self, k: int, t: float) -> None:
        if k % self.every == 0 or k == self.n:
            self.record(t)

    def close(self, metadata: dict[str, Any]) -> np.ndarray:
        """All rows; the CSV flushed and the ``.npz`` written."""
        return self.recorder.close(metadata=metadata)
