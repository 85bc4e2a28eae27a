"""The FMUs' C kernels from a shipped native library, without numba.

The build links the C callbacks the status shim calls (``plant/cfuncs.py``,
``controller/cfuncs.py``, named by :mod:`plant.ckernels`) into
``native/libauv2sm_kernels.so`` of each
FMU's shipped kernels folder (``fmus/kernels.py``: numba's object code of
each, and a C runtime of the numba functions they call,
``fmus/kernel_runtime.c``).  :func:`use_native` registers the library of a
folder if its manifest fits this process (the sources, the OS and machine,
the Python implementation and version) and its SHA-256 is the manifest's;
:func:`native_address` gives the C address of a kernel by its public name
(``plant.stepper_step``).  A library shipped in several folders (every FMU
carries one, and a host extracts each) is loaded once.  Loading it costs a
``dlopen``, where numba's cached cfuncs cost importing numba and its
runtime first.

This module imports only the standard library, numpy and :mod:`plant.jit`
(which imports numba only when compiled code is first used), so that
loading the kernels never imports numba.
``AUV_NATIVE_KERNELS=0`` turns the library off, and so does
``NUMBA_DISABLE_JIT=1`` (which runs the kernels uncompiled).
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import platform
import threading
from pathlib import Path
from typing import Dict, List, Optional

from numerics.compiled import jit_disabled

from .env import flag
from .jit import MANIFEST, PYTHON, SOURCES, note

_LOCK = threading.Lock()

#: loaded libraries by SHA-256
_LOADED: Dict[str, ctypes.CDLL] = {}
#: the registered library: its C entry addresses by kernel name
_ADDRESSES: Dict[str, int] = {}
_REGISTERED: List[str] = []


def fit() -> Dict[str, str]:
    """What a native library must have been built for to run here (the
    build records this process's, :func:`fmus.kernels.native_library`)."""
    return {"sources": SOURCES, "system": platform.system(), "machine": platform.machine(),
            "python": PYTHON}


def use_native(folder: str | os.PathLike) -> Optional[str]:
    """Register the native library of the shipped kernels ``folder``.
    Returns None if it is in use (this one, or the same library registered
    before), else why not, in one line (also noted for
    :func:`plant.jit.kernel_notes`, unless the folder ships none or
    ``AUV_NATIVE_KERNELS=0`` turned it off: that was asked for)."""
    folder = Path(folder)
    if not flag("AUV_NATIVE_KERNELS"):
        why = "AUV_NATIVE_KERNELS is off"
    elif jit_disabled():
        why = "NUMBA_DISABLE_JIT is set (the kernels run uncompiled)"
    else:
        with _LOCK:
            try:
                why = _register(folder)
            except Exception as exc:  # noqa: BLE001 - a hostile manifest: refused, never raised
                why = f"its {MANIFEST} is unusable ({type(exc).__name__}: {exc})"
    if why not in (None, "the folder ships no native library", "AUV_NATIVE_KERNELS is off"):
        served = ("the kernels come from the library in use" if _REGISTERED else
                  "the kernels come from numba, or run in Python without it")
        note(f"native kernels in {folder} not used: {why}; {served}")
    return why


def _register(folder: Path) -> Optional[str]:
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
        native = manifest.get("native")
        if native is None:
            return "the folder ships no native library"
        library, digest = native["library"], native["sha256"]
        symbols, built_for = dict(native["symbols"]), dict(native["fits"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return f"its {MANIFEST} is unreadable ({type(exc).__name__}: {exc})"
    for key, value in fit().items():
        if built_for.get(key) != value:
            return f"built for {key} {built_for.get(key)!r}, this process needs {value!r}"
    if not isinstance(library, str) or Path(library).is_absolute() or ".." in Path(library).parts:
        return f"its {MANIFEST} names {library!r} as the library, not a file inside the folder"
    path = folder / library
    try:
        data = path.read_bytes()
    except OSError as exc:
        return f"{path} is unreadable ({exc})"
    if hashlib.sha256(data).hexdigest() != digest:
        return f"{path} is damaged (its SHA-256 is not the manifest's)"
    if _REGISTERED:  # the same library from another FMU: loaded once
        if _REGISTERED[0] == digest:
            return None
        return (f"another native library of these sources is in use already "
                f"(SHA-256 {_REGISTERED[0][:12]}...)")
    try:
        lib = _LOADED.get(digest) or ctypes.CDLL(str(path))
        addresses = {name: ctypes.cast(lib[symbol], ctypes.c_void_p).value
                     for name, symbol in symbols.items()}
        if lib.auv2sm_kernels_init() != 0:  # the kernels' environment (numba sets it on load)
            return f"{path} did not start (no memory for its environment)"
    except (OSError, AttributeError) as exc:
        return f"{path} does not load ({exc})"
    _LOADED[digest] = lib
    _ADDRESSES.update(addresses)
    _REGISTERED.append(digest)
    return None


def native_address(name: str) -> Optional[int]:
    """The C address of kernel ``name`` (``"plant.stepper_step"``,
    ``"controller.trajectory_refresh"``: package and function) in the
    registered native library; None if no library is registered or it has
    no such kernel."""
    return _ADDRESSES.get(name)


def native_library() -> Optional[ctypes.CDLL]:
    """The registered native library (its runtime's ``auv2sm_nrt_live()``
    counts the blocks its kernels hold), or None."""
    return _LOADED.get(_REGISTERED[0]) if _REGISTERED else None
