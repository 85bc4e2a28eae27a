"""The fingerprint of the physics' sources.

Two caches are keyed on it (``numerics/`` counts: its integrators are
inlined into the kernels): numba's compiled kernels (:mod:`plant.jit`) and
the copy of the packages an FMU imports from (``fmus/_runtime.py``).  The
FMU loads this file by its path, before ``plant`` can be imported, so it
imports nothing of the project.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Sequence

#: the packages whose compiled functions call one another across files (the
#: plant's kernels inline the integrators of numerics); an FMU bundles them
PACKAGES = ("numerics", "plant", "controller")


def source_hash(root: Path, packages: Sequence[str] = PACKAGES) -> str:
    """SHA-256 (first 16 hex digits) over the names and contents of the
    ``.py`` files of ``packages`` under ``root``."""
    h = hashlib.sha256()
    for pkg in packages:
        for f in sorted((Path(root) / pkg).glob("*.py")):
            h.update(f"{pkg}/{f.name}\n".encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]
