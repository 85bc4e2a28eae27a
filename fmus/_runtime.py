"""Where an FMU takes its ``plant`` and ``controller`` packages from.

Every FMU bundles both packages under ``resources/``.  Imported from there
they would work, but a host extracts an FMU to a fresh temporary folder each
time, and numba caches its compiled kernels next to the source: every
extraction would recompile (about 13 s for the plant on a 2-core machine).
So the bundled packages are copied once to a folder named by the hash of
their sources (``$XDG_CACHE_HOME/auv2sm-fmus/<hash>/``, else
``~/.cache/...``) and imported from there; the numba cache then survives
across extractions and processes.  If the host process has already imported
``plant`` and ``controller`` (a Python master that uses them too), the FMU
uses those: all pythonfmu FMUs share one interpreter and ``sys.modules``.

The kernels compiled when the FMU was built (``resources/auv2sm-kernels/``,
``fmus/kernels.py``) are handed to ``plant.jit.use_kernels`` before the
slave imports them: a host with an empty cache loads them instead of
compiling, unless they do not fit (the FMU then compiles as without them).
The native library of the C kernels in that folder is handed to
``plant.native.use_native`` first (it imports no numba).
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import sys
from pathlib import Path

#: the bundled packages: ``plant.sources.PACKAGES`` (which this file cannot
#: import before they are on the path; tests/test_registries.py compares them)
PACKAGES = ("numerics", "plant", "controller")
#: the folder of ``resources/`` with the kernels compiled at build (``fmus/kernels.py``)
KERNELS = "auv2sm-kernels"


def source_hash(root: Path) -> str:
    """``plant.sources.source_hash`` of the packages under ``root``, loaded
    from its file there (``plant`` is not importable yet)."""
    spec = importlib.util.spec_from_file_location("_auv2sm_sources", root / "plant" / "sources.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.source_hash(root, PACKAGES)


def cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "auv2sm-fmus"


def _stable_copy(resources: Path) -> Path:
    """The content-addressed copy of the bundled packages (made if missing,
    made again if its sources no longer hash to its name: an edited or
    damaged copy is never imported); ``resources`` itself if the cache
    folder cannot be written."""
    digest = source_hash(resources)
    target = cache_root() / digest
    if all((target / pkg / "__init__.py").is_file() for pkg in PACKAGES):
        try:
            intact = source_hash(target) == digest
        except OSError:
            intact = False
        if intact:
            return target
        print(f"auv2sm FMU: the unpacked sources in {target} do not match their digest "
              f"(edited or damaged); unpacking them again", file=sys.stderr)
        trash = target.with_name(f"{target.name}.damaged{os.getpid()}")
        try:
            target.rename(trash)
            shutil.rmtree(trash, ignore_errors=True)
        except OSError:  # another process replaced it first, or it cannot be moved
            return resources
    try:
        staging = target.with_name(f"{target.name}.tmp{os.getpid()}")
        for pkg in PACKAGES:
            shutil.copytree(resources / pkg, staging / pkg, dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns("__pycache__"))
        try:
            staging.rename(target)
        except OSError:  # another process made it first
            shutil.rmtree(staging, ignore_errors=True)
        return target
    except OSError:
        return resources


def provide_packages(resources: str | None) -> str:
    """Make ``import plant`` and ``import controller`` resolve for an FMU whose
    bundle is at ``resources``; returns where they come from."""
    if all(pkg in sys.modules for pkg in PACKAGES):
        _use_kernels(resources)
        return str(Path(sys.modules["plant"].__file__).parent.parent)
    if resources is None or not (Path(resources) / "plant").is_dir():
        return "sys.path"
    root = str(_stable_copy(Path(resources)))
    if root in sys.path:
        sys.path.remove(root)
    sys.path.insert(0, root)
    _use_kernels(resources)
    return root


def _use_kernels(resources: str | None) -> None:
    """Offer the FMU's shipped kernels to ``plant.native`` and ``plant.jit``
    (which check they fit)."""
    if resources is None or not (Path(resources) / KERNELS).is_dir():
        return
    try:
        native = importlib.import_module("plant.native")
    except ImportError:  # a host's own plant of an earlier version
        native = None
    if native is not None:
        native.use_native(Path(resources) / KERNELS)
    jit = importlib.import_module("plant.jit")
    use = getattr(jit, "use_kernels", None)
    if use is not None:
        use(Path(resources) / KERNELS)
