"""The environment that preloads this interpreter into a non-Python FMI host:
``python -m fmus.hostenv [--shell]``.

A pythonfmu binary calls the Python C API but does not link libpython
(docs/design.md section 7).  The FMUs' status shim finds and loads a Python
runtime itself (``fmus/shim/runtime.c``: ``AUV2SM_PYTHON``, the build's
interpreter, ``python3`` on the PATH), so a C host (fmusim, OMSimulator,
Simulink, Dymola...) needs no setup.  This environment is the other way, for
a host that must use this very interpreter or an FMU of another build:

- ``LD_PRELOAD`` names this interpreter's shared libpython (the shim then
  finds Python in the process and changes nothing),
- ``PYTHONHOME`` names its prefix (the standard library), and
- ``PYTHONPATH`` names the site-packages holding numpy (and numba).
"""
from __future__ import annotations

import argparse
import os
import sys
import sysconfig
from pathlib import Path
from typing import Sequence


def libpython() -> Path:
    """The shared libpython of this interpreter (raises if it was built static)."""
    libdir = Path(sysconfig.get_config_var("LIBDIR") or "")
    ldlib = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    for candidate in (libdir / ldlib, libdir / str(sysconfig.get_config_var("LDLIBRARY"))):
        if candidate.suffix != ".a" and candidate.exists():
            return candidate
    raise RuntimeError(
        f"this Python ({sys.executable}) has no shared libpython in {libdir}; a non-Python "
        f"host needs one: use an interpreter built with --enable-shared")


def site_packages() -> list[str]:
    """Where numpy, numba and the editable install of this project are found."""
    import numpy

    paths = [str(Path(numpy.__file__).resolve().parent.parent)]
    for p in sys.path:  # editable installs and .pth-added folders
        if p and Path(p).is_dir() and p not in paths and "site-packages" in p:
            paths.append(p)
    return paths


def host_environment() -> dict[str, str]:
    """``LD_PRELOAD``, ``PYTHONHOME``, ``PYTHONPATH`` for this installation."""
    return {
        "LD_PRELOAD": str(libpython()),
        "PYTHONHOME": sys.base_prefix,
        "PYTHONPATH": os.pathsep.join(site_packages()),
    }


def build_parser(prog: str = "auv-cosim hostenv") -> argparse.ArgumentParser:
    """The command line of :func:`main`; ``prog`` is how the help names it."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Print the environment that makes a non-Python FMI host (fmusim, "
        "OMSimulator, Simulink, ...) run these FMUs in this interpreter: LD_PRELOAD (its "
        "libpython), PYTHONHOME and PYTHONPATH (where numpy and numba are). Not needed: "
        "without it the FMUs find a Python themselves (AUV2SM_PYTHON, the interpreter they "
        "were built with, python3 on the PATH).")
    parser.add_argument("--shell", action="store_true",
                        help="print 'export NAME=value' lines (eval \"$(%(prog)s --shell)\")")
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "auv-cosim hostenv") -> int:
    args = build_parser(prog).parse_args(argv)
    for k, v in host_environment().items():
        print(f"export {k}={v!r}" if args.shell else f"{k}={v}")
    return 0


if __name__ == "__main__":
    sys.exit(main(prog="python -m fmus.hostenv"))
