"""Compiling the master's loop (``loop.c``) on first use.

The shared library also holds the recorder's CSV formatting (``csv.c``).
It is cached in a folder named by a hash of what went into it (the sources
and the compiler command), so an edited source is compiled again and
checkouts of other versions share the cache without mixing.
``$AUV_NATIVE_CACHE`` holds the folders (else ``$XDG_CACHE_HOME/auv2sm-native``,
else ``~/.cache/auv2sm-native``; a private temporary folder when none of them
can be written).  Two processes compiling at once take turns on a lock in
the folder; the library is written under a temporary name and renamed into
place, so a reader sees it whole or not at all.

Beside the library its SHA-256 (``loop.so.sha256``) is kept; a library that
does not match it (truncated, overwritten, its checksum lost) is never
loaded: it is removed and compiled again, with one line on standard error
saying so.

When it cannot be built (no ``gcc``, a compiler error, no platform support)
:func:`library` returns None with the reason in :func:`unavailable`, the
master runs its Python loop and the recorder formats its rows in Python.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

from plant.env import cache_folder, cache_home

try:
    import fcntl
except ImportError:  # Windows: no advisory lock; concurrent compiles each rename whole files
    fcntl = None

SOURCE = Path(__file__).resolve().parent / "loop.c"
#: everything compiled into the library: the loop, the master's integrator of
#: model-exchange FMUs (me.c) and the CSV rows' text
SOURCES = (SOURCE, SOURCE.with_name("me.c"), SOURCE.with_name("csv.c"))
#: the compiler command without its file arguments; -ffp-contract=off keeps
#: ``t0 + k h`` the two roundings Python makes (no fused multiply-add)
CFLAGS = ["-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-Wall"]
CACHE_ENV = "AUV_NATIVE_CACHE"
#: setting ``AUV_NATIVE_LOOP=0`` runs every co-simulation in the Python loop (and
#: formats the CSV rows in Python)
ENV = "AUV_NATIVE_LOOP"
LIBRARY_NAME = "loop.so"

_state: dict[str, object] = {}


def cache_root() -> Path:
    """Where the compiled loops are cached (see the module's docstring)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    return cache_home() / "auv2sm-native"


def command(sources: Sequence[Path], out: Path) -> list[str]:
    return ["gcc", *CFLAGS, "-o", str(out), *map(str, sources)]


def digest() -> str:
    """Hash of the sources, the compiler flags and the platform."""
    h = hashlib.sha256(" ".join(CFLAGS).encode())
    for source in SOURCES:
        h.update(b"\n" + source.read_bytes())
    h.update(sys.platform.encode())
    return h.hexdigest()[:20]


@contextmanager
def _locked(folder: Path) -> Iterator[None]:
    with open(folder / ".lock", "a") as fh:
        if fcntl is not None:
            fcntl.flock(fh, fcntl.LOCK_EX)
        yield


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _intact(lib: Path) -> bool | None:
    """Whether the cached ``lib`` matches its checksum (None: no library)."""
    if not lib.is_file():
        return None
    try:
        return lib.with_name(lib.name + ".sha256").read_text().strip() == _sha256(lib)
    except OSError:
        return False


def compile_loop(folder: Path) -> Path:
    """``folder/loop.so``, compiled unless it is there and intact (under the
    folder's lock); a damaged one is compiled again.  Raises OSError or
    CalledProcessError."""
    folder.mkdir(parents=True, exist_ok=True)
    lib = folder / LIBRARY_NAME
    if _intact(lib):
        return lib
    with _locked(folder):
        state = _intact(lib)
        if state:  # another process compiled it while this one waited
            return lib
        if state is False:
            print(f"auv-cosim: the cached compiled loop {lib} does not match its checksum "
                  f"(damaged); compiling it again", file=sys.stderr)
            lib.unlink(missing_ok=True)
        part = folder / f"{LIBRARY_NAME}.{os.getpid()}.part"
        check = folder / f"{LIBRARY_NAME}.sha256.{os.getpid()}.part"
        try:
            subprocess.run(command(SOURCES, part), check=True, capture_output=True, text=True)
            check.write_text(_sha256(part) + "\n")
            os.replace(check, lib.with_name(lib.name + ".sha256"))
            os.replace(part, lib)
        finally:
            part.unlink(missing_ok=True)
            check.unlink(missing_ok=True)
    return lib


def _folder(key: str) -> Path:
    """The cache folder for ``key``, or a private temporary one when the
    cache cannot be written."""
    return cache_folder(cache_root() / key, "the compiled loops", f"${CACHE_ENV}")


def _load() -> ctypes.CDLL:
    if shutil.which("gcc") is None:
        raise FileNotFoundError("gcc")
    lib = ctypes.CDLL(str(compile_loop(_folder(digest()))))
    lib.run_steps.restype = ctypes.c_int
    lib.run_steps.argtypes = [ctypes.c_void_p]
    lib.me_layout.restype = ctypes.c_int64
    lib.me_layout.argtypes = [ctypes.c_void_p, ctypes.c_int64]
    lib.format_csv_rows.restype = ctypes.c_long
    lib.format_csv_rows.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long,
                                    ctypes.c_void_p, ctypes.c_long]
    return lib


def library() -> ctypes.CDLL | None:
    """The compiled loop, built on first use (None if it cannot be: see
    :func:`unavailable`).  Loaded once per process."""
    if "lib" not in _state:
        try:
            _state["lib"], _state["why"] = _load(), None
        except FileNotFoundError:
            _state["lib"], _state["why"] = None, "no C compiler: gcc was not found"
        except subprocess.CalledProcessError as exc:
            names = " and ".join(s.name for s in SOURCES)
            _state["lib"], _state["why"] = None, f"compiling {names} failed: {exc.stderr.strip()}"
        except OSError as exc:
            _state["lib"], _state["why"] = None, f"the compiled loop cannot be made or loaded: {exc}"
    return _state["lib"]  # type: ignore[return-value]


def unavailable() -> str | None:
    """Why :func:`library` is None (None when it is not)."""
    library()
    return _state["why"]  # type: ignore[return-value]
