"""What a ``--standalone`` FMU carries: this interpreter's runtime.

``auv-cosim build-fmus --standalone`` puts under ``resources/python/`` the
shared libpython of the interpreter that builds, its standard library
(without its tests, IDLE, tkinter, ensurepip, lib2to3 and the static
library) and the packages the slaves import (numpy, numba, llvmlite, with
the libraries their wheels bundle), and :data:`RECORD` says where they are.
The status shim (``fmus/shim/runtime.c``) loads that runtime before any
other, so the FMU runs on a Linux x86-64 machine (with the C library its
binaries need) where no Python is installed.  A Python host still runs it in
its own interpreter.
"""
from __future__ import annotations

import importlib.util
import sys
import sysconfig
from pathlib import Path
from typing import Iterator

from fmus.hostenv import libpython

#: the FMU member that names the runtime inside (read by fmus/shim/runtime.c)
RECORD = "resources/auv2sm-runtime.txt"
#: where the runtime goes in the FMU
HOME = "resources/python"
#: the packages the slaves import, beyond the standard library
PACKAGES = ("numpy", "numba", "llvmlite")
#: parts of the standard library no slave needs
LEFT_OUT = {"test", "idlelib", "tkinter", "turtledemo", "ensurepip", "lib2to3",
            "site-packages", "dist-packages"}


def _tree(folder: Path, arc: str) -> Iterator[tuple[Path, str]]:
    for f in sorted(folder.rglob("*")):
        if f.is_file() and not f.name.endswith((".opt-1.pyc", ".opt-2.pyc")):
            yield f, f"{arc}/{f.relative_to(folder).as_posix()}"


def _package_folders(name: str) -> list[Path]:
    """The folder of package ``name`` with its wheel's bundled libraries
    (``numpy.libs``) and metadata (``*.dist-info``)."""
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit(f"fmus.build --standalone: this Python ({sys.executable}) has no "
                         f"{name}; install it (pip install {name}) or build without "
                         f"--standalone")
    folder = Path(next(iter(spec.submodule_search_locations))).resolve()
    site = folder.parent
    extra = [site / f"{name}.libs"] + sorted(site.glob(f"{name}-*.dist-info"))
    return [folder] + [p for p in extra if p.exists()]


def runtime_members() -> Iterator[tuple[Path, str]]:
    """(file, member name) of everything the runtime takes."""
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    lib = libpython()
    yield lib, f"{HOME}/lib/{lib.name}"
    stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
    for f in sorted(stdlib.iterdir()):
        if f.name in LEFT_OUT or f.name.startswith("config-"):
            continue
        arc = f"{HOME}/lib/{version}/{f.name}"
        if f.is_dir():
            yield from _tree(f, arc)
        elif f.is_file():
            yield f, arc
    site = f"{HOME}/lib/{version}/site-packages"
    for name in PACKAGES:
        for folder in _package_folders(name):
            yield from _tree(folder, f"{site}/{folder.name}")


def record() -> str:
    """The text of :data:`RECORD`: paths relative to :data:`HOME`."""
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    return (f"libpython lib/{libpython().name}\n"
            f"path lib/{version}/site-packages\n"
            f"version {sys.version.split()[0]}\n")
