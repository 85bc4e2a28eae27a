"""Recording observer: signals at the output interval, written as they come.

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
