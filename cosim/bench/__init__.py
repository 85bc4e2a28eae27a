"""Benchmarks: the monolithic reference, the master against a hand-written loop, and the exported system in other SSP tools."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import CosimError, path_problem


def write_json(figures: dict[str, Any], path: str | Path | None) -> None:
    """Write a benchmark's or study's figures as JSON at ``path`` (its folder
    made), and say so; nothing when ``path`` is None."""
    if path is None:
        return
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(figures, indent=2))
    except OSError as exc:
        raise CosimError(f"cannot write the figures to {path}: {path_problem(exc)} (they are "
                         f"printed above)") from None
    print(f"  written to {path}")
