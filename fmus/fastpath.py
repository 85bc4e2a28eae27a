"""The FMUs' compiled hot path: what the status shim serves without Python.

A :class:`fmus.slave.PortSlave` keeps every Real variable in one array
``v`` (by value reference).  It hands the shim (``fmus/shim/status_shim.c``)
a :class:`FastTable`: the addresses of ``v``, of a small context array (time,
flags) and of per-variable flags, and C function pointers of the compiled
kernels below with the addresses of the arrays they work on.  The shim then
serves ``fmi2GetReal``/``fmi2SetReal`` by reading and writing ``v`` and
``fmi2DoStep`` (and the derivative calls) by calling a kernel: no Python, no
interpreter lock, logging on or off.  Anything else (an error to report, a
state to save or restore, a refused call, numba absent) goes through the Python
slave, the reference implementation, which reads the same arrays.

The kernels live beside the physics they call (``plant/ckernels.py``,
``controller/ckernels.py``), so that their compiled code is cached with it
(an FMU's own files are extracted to a new folder by every host run).  Each
is ``int32 kernel(double t, double h, const int64 *table)``: ``table`` lists,
in the order the kernel reads them, array addresses with their shapes and
integers (:class:`Table` writes it); 0 is success, anything else "take the
Python path" (a kernel that fails has changed nothing, so the Python slave
does the same call again and reports what went wrong).  The kernels call the
same compiled functions as the Python slaves, in the same order, so both
paths give bit-identical results.
"""
from __future__ import annotations

import ctypes
from typing import Any, Optional

from plant.ckernels import (DERIVATIVES, DSTALE, ENABLED, N_CTX, ORDER, REFRESH, STALE, STEP,
                             TIME, Table)
from plant.env import flag
from plant.jit import HAVE_NUMBA

__all__ = ["DERIVATIVES", "DSTALE", "ENABLED", "N_CTX", "ORDER", "REFRESH", "STALE", "STEP",
           "TIME", "FastTable", "Table", "address", "enabled"]

#: layout version of :class:`FastTable` (the shim refuses another)
VERSION = 1
#: bits of the per-variable flags
REAL, SETTABLE, DER_IN, DER_OUT = 1, 2, 4, 8
#: :attr:`FastTable.lazy`: outputs computed on read, and also held across a step
LAZY_READ, LAZY_HOLD = 1, 2
#: the highest derivative order the project's FMUs serve or accept
MAX_ORDER = 3


def enabled() -> bool:
    """Whether the compiled path is on: numba present and ``AUV_FMU_FAST``
    not ``0`` (set it to ``0`` to run every call through Python)."""
    return HAVE_NUMBA and flag("AUV_FMU_FAST")


class FastTable(ctypes.Structure):
    """What the shim reads (``Fast`` in ``status_shim.c``; same layout)."""

    _fields_ = [
        ("version", ctypes.c_int64),
        ("n", ctypes.c_int64),
        ("v", ctypes.c_void_p),
        ("ctx", ctypes.c_void_p),
        ("flags", ctypes.c_void_p),
        ("step", ctypes.c_void_p),
        ("refresh", ctypes.c_void_p),
        ("derivatives", ctypes.c_void_p),
        ("table", ctypes.c_void_p),
        ("lazy", ctypes.c_int64),
        ("in_order", ctypes.c_int64),
        ("out_order", ctypes.c_int64),
        ("din", ctypes.c_void_p),
        ("dout", ctypes.c_void_p),
    ]


def address(kernel: Optional[Any]) -> int:
    """The C function pointer of ``kernel`` (0 for none)."""
    return 0 if kernel is None else int(kernel.address)
