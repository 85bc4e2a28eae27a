"""Rows of floats as CSV text (each value ``%.12g``), by the compiled
formatter (``csv.c``, in the library of :mod:`.build`) where the compiled
code can run, else by Python's ``%``: the same bytes either way.  The
recorder writes a run's CSV with it and the monolithic reference its own;
this module needs neither FMI nor the rest of the master."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from plant.env import flag

from . import build
from .build import ENV

#: bytes of CSV text per value at most: the longest %.12g (19) and a separator
TEXT_PER_VALUE = 20


def native_csv_rows() -> Callable[..., int] | None:
    """The compiled formatter of CSV rows, ``format_csv_rows(rows, n, m,
    out, cap)`` (:mod:`.build`), or None when the compiled code is
    off (``$AUV_NATIVE_LOOP = 0``) or cannot be built: rows are then
    formatted in Python, to the same bytes."""
    if not flag(ENV):
        return None
    lib = build.library()
    return None if lib is None else lib.format_csv_rows


class CsvText:
    """Rows of floats as CSV lines (each value ``%.12g``): by the compiled
    formatter when there is one; by Python's ``%`` without it, or when it
    declines (a locale whose decimal point is not ``.``).  The same bytes
    either way; the output buffer is kept from call to call."""

    def __init__(self) -> None:
        self._format_rows = native_csv_rows()
        self._text = np.empty(0, np.uint8)

    def __call__(self, rows: np.ndarray) -> bytes | memoryview:
        """``rows`` (2-D) as CSV lines; a view valid until the next call."""
        if self._format_rows is not None:
            rows = np.ascontiguousarray(rows, dtype=np.float64)
            need = rows.size * TEXT_PER_VALUE + 1
            if len(self._text) < need:
                self._text = np.empty(need, np.uint8)
            n = self._format_rows(rows.ctypes.data, rows.shape[0], rows.shape[1],
                                  self._text.ctypes.data, len(self._text))
            if n >= 0:
                return memoryview(self._text)[:n]
        fmt = ",".join(["%.12g"] * rows.shape[1]) + "\n"
        return "".join([fmt % tuple(r) for r in rows.tolist()]).encode()


def write_csv(path: str | Path, names: Sequence[str], rows: np.ndarray,
              chunk: int = 4096) -> Path:
    """A whole table as CSV: the header ``names``, then ``rows`` as the
    recorder writes them (:class:`CsvText`), ``chunk`` rows at a time."""
    text = CsvText()
    path = Path(path)
    with open(path, "wb") as f:
        f.write((",".join(names) + "\n").encode())
        for i in range(0, len(rows), chunk):
            f.write(text(rows[i:i + chunk]))
    return path
