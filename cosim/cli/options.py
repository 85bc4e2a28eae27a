"""What several subcommands share: the progress option and the first-use notice."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..scenario import apply_overrides
from ..system import Scenario


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar on stderr (default: shown when stderr is a terminal)")


def with_progress(sc: Scenario, flag: bool | None) -> Scenario:
    """Without --progress/--no-progress the bar is on at a terminal, else as the
    scenario says.  Kept out of the run's recorded settings: it changes what
    is shown, not the result."""
    progress = sc.settings.progress or sys.stderr.isatty() if flag is None else flag
    if progress != sc.settings.progress:
        sc = apply_overrides(sc, {"experiment.progress": progress})
    return sc


def say_if_kernels_compile() -> None:
    """Say on stderr that numba is about to compile the kernels, when its
    on-disk cache holds none for the current sources (the first run, or the
    first after the physics changed): 10-60 s without output otherwise."""
    from plant.jit import HAVE_NUMBA, kernel_cache_dir

    folder = kernel_cache_dir() if HAVE_NUMBA else None
    # numba makes empty subfolders when it decorates: only a file is a compiled kernel
    if folder is not None and not any(p.is_file() for p in Path(folder).rglob("*")):
        print(f"compiling the numerical kernels on first use (numba; up to a minute, once; "
              f"cached in {folder})...", file=sys.stderr, flush=True)
