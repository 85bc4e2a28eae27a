"""Names of FMUs a scenario may use instead of paths: the project's own five,
built into ``build/fmus`` on first use.

A scenario reader asks a *resolver* (``name -> Path | None``) before it
takes ``fmu = "..."`` as a path; this is the only place that knows the
project's FMU names and calls their build.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Callable

PROJECT_FMUS = ("AUVPlant", "Actuator", "SMController", "Trajectory", "Disturbance")

#: ``resolve(reference) -> path``, or None when the reference is not a name it knows
Resolver = Callable[[str], "Path | None"]

_ROOT = Path(__file__).resolve().parents[2]


def project_fmu_dir() -> Path:
    """Where the project's FMUs are built: ``$AUV_FMU_DIR`` or ``build/fmus``
    in the project folder."""
    env = os.environ.get("AUV_FMU_DIR")
    return Path(env) if env else _ROOT / "build" / "fmus"


def ensure_project_fmus(out_dir: Path | None = None) -> Path:
    """Build the project's FMUs if any is missing or older than the code it
    bundles; returns their folder."""
    d = out_dir or project_fmu_dir()
    fmus = [d / f"{n}.fmu" for n in PROJECT_FMUS]
    sources = [f for pkg in ("plant", "controller", "fmus") for f in (_ROOT / pkg).glob("*.py")]
    newest = max((f.stat().st_mtime for f in sources), default=0.0)
    if not all(f.exists() and f.stat().st_mtime >= newest for f in fmus):
        from fmus.build import build

        print(f"building the project's FMUs into {d} (first use, or their sources changed)...",
              file=sys.stderr, flush=True)
        build(d)
    return d


def project_resolver(fmu_dir: Path | None = None) -> Resolver:
    """The resolver of the project's FMU names (``"AUVPlant"`` ...)."""

    def resolve(ref: str) -> Path | None:
        if ref in PROJECT_FMUS:
            return ensure_project_fmus(fmu_dir) / f"{ref}.fmu"
        return None

    resolve.names = PROJECT_FMUS  # type: ignore[attr-defined]
    return resolve
