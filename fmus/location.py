"""Where the project's FMUs are built by default (no heavy imports: the
command line asks at start-up)."""
from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def running_from_checkout() -> bool:
    """Whether the packages run from the project's source tree (an editable
    install or ``PYTHONPATH``), not from an installed wheel."""
    return (ROOT / "pyproject.toml").is_file() and (ROOT / "scenarios").is_dir()


def user_cache() -> Path:
    """``$XDG_CACHE_HOME/auv2sm`` (else ``~/.cache/auv2sm``)."""
    from plant.env import cache_home  # here: this module is read at start-up, plant loads numpy

    return cache_home() / "auv2sm"


def default_fmu_dir() -> Path:
    """``$AUV_FMU_DIR``; else ``build/fmus`` of the checkout the packages run
    from; else, for an installed package, the user cache
    (``~/.cache/auv2sm/fmus``), never site-packages; ``build/fmus`` of the
    working folder if the cache cannot be written."""
    env = os.environ.get("AUV_FMU_DIR")
    if env:
        return Path(env)
    if running_from_checkout():
        return ROOT / "build" / "fmus"
    cache = user_cache() / "fmus"
    try:
        cache.mkdir(parents=True, exist_ok=True)
        if os.access(cache, os.W_OK):
            return cache
    except OSError:
        pass
    return Path.cwd() / "build" / "fmus"
