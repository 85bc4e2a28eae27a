"""What the studies write: JSON, arrays and Parquet whole or not at all,
tables as CSV and Markdown, and matplotlib without a display."""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..errors import CosimError


class OutputError(CosimError):
    """A result that cannot be written."""


def jsonable(obj: Any) -> Any:
    """``json.dumps``'s ``default``: numpy arrays and scalars as lists and numbers."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return float(obj)


def _atomic(path: Path, tmp: Path, write: Callable[[Path], None], kept: str) -> None:
    """``write(tmp)``, renamed to ``path``; a failure names it, ``path`` untouched."""
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc}); {kept}free "
                          f"space or fix the permissions and run the same command again to "
                          f"resume") from None


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` to ``path`` whole or not at all (a temporary, then a rename)."""
    _atomic(path, path.with_suffix(path.suffix + ".tmp"),
            lambda tmp: tmp.write_text(json.dumps(obj, indent=1, default=jsonable)),
            "what was recorded before is kept: ")


def write_arrays(path: Path, arrays: Mapping[str, Any]) -> None:
    """``arrays`` as an ``.npz`` at ``path``, whole or not at all."""
    _atomic(path, path.with_name(path.name + ".tmp.npz"),
            lambda tmp: np.savez(tmp, **{k: np.asarray(v) for k, v in arrays.items()}), "")


def column_union(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """The union of the rows' keys, in the order they first appear."""
    return list(dict.fromkeys(k for r in rows for k in r))


def write_parquet(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """``rows`` as a Parquet file; columns are the union of the rows' keys."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = column_union(rows)
    pq.write_table(pa.Table.from_pylist([{c: r.get(c) for c in cols} for r in rows]), path)
    return path


def _fmt(v: Any) -> str:
    """A Markdown table cell, on one line and without a bare ``|``."""
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return " ".join(str(v).split()).replace("|", "\\|")


def write_table(rows: Iterable[Mapping[str, Any]], csv_path: str | Path,
                md_path: str | Path | None = None, columns: Sequence[str] | None = None,
                title: str | None = None, note: str | None = None) -> list[Path]:
    """``rows`` as CSV (every column) and a Markdown table of ``columns``."""
    rows = list(rows)
    cols = column_union(rows)
    csv_path = Path(csv_path)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    if md_path is None:
        return [csv_path]
    md_cols = list(columns) if columns is not None else cols
    lines = [f"## {title}", ""] if title else []
    lines += [note, ""] if note else []
    lines += ["| " + " | ".join(map(_fmt, md_cols)) + " |", "|" + "---|" * len(md_cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c)) for c in md_cols) + " |" for r in rows]
    Path(md_path).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return [csv_path, Path(md_path)]


def pyplot() -> Any:
    """``matplotlib.pyplot`` drawing to files (the Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
