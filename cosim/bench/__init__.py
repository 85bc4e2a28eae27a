"""Benchmarks: the monolithic reference, the master against a hand-written loop, and the exported system in other SSP tools."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def write_json(figures: dict[str, Any], path: str | Path | None) -> None:
    """Write a benchmark's or study's figures as JSON at ``path`` (its folder
    made), and say so; nothing when ``path`` is None."""
    if path is None:
        return
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(figures, indent=2))
    print(f"  written to {path}")
