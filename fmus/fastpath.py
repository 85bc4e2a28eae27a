"""The FMUs' compiled hot path: what the status shim serves without Python.

A :class:`fmus.slave.PortSlave` keeps every Real variable in one array
``v`` (by value reference).  It hands the shim (``fmus/shim/``) a
:class:`FastTable`: the addresses of ``v``, of a small context array (time,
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

The layout the shim shares with Python (the table, the context slots, the
flag bits, the lazy kinds, the kernel signature) is written once, here and
in ``plant/ckernels.py``: :func:`c_header` prints it as the C header the
shim is compiled with (``fast_layout.h``, made by ``fmus/build.py``).
"""
from __future__ import annotations

import ctypes
from typing import Any, Optional

from plant.ckernels import (DERIVATIVES, DSTALE, ENABLED, N_CTX, ORDER, REFRESH, RHS, STALE,
                             STEP, TIME, Table)
from plant import native
from plant.env import flag
from plant.jit import HAVE_NUMBA

__all__ = ["DERIVATIVES", "DSTALE", "ENABLED", "N_CTX", "ORDER", "REFRESH", "RHS", "STALE", "STEP",
           "TIME", "FastTable", "KERNEL", "LAYOUT", "Table", "address", "c_constants", "c_header",
           "enabled"]

#: layout version of :class:`FastTable` (the shim refuses another)
VERSION = 3
#: bits of the per-variable flags
REAL, SETTABLE, DER_IN, DER_OUT = 1, 2, 4, 8
#: more bits: the variable's type where it is not Real (the FMI 3.0 front checks the
#: type of each value reference before it reaches the slave)
INTEGER, STRING, BOOLEAN = 16, 32, 64
#: :attr:`FastTable.lazy`: outputs computed on read, and also held across a step
LAZY_READ, LAZY_HOLD = 1, 2
#: the highest derivative order the project's FMUs serve or accept
MAX_ORDER = 3


def enabled() -> bool:
    """Whether the compiled path is on: the native kernels (:mod:`plant.native`)
    or numba present, and ``AUV_FMU_FAST`` not ``0`` (set it to ``0`` to
    run every call through Python)."""
    return (HAVE_NUMBA or native.native_library() is not None) and flag("AUV_FMU_FAST")


#: a kernel's C signature (``Kernel`` of :func:`c_header`), for a call from Python
KERNEL = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_double, ctypes.c_double, ctypes.c_void_p)


#: the fields of :class:`FastTable`: name, type in C, type in ctypes, comment
LAYOUT = [
    ("version", "int64_t", ctypes.c_int64, "FAST_VERSION"),
    ("n", "int64_t", ctypes.c_int64, "value references 0..n-1"),
    ("v", "double *", ctypes.c_void_p, "the Real values, by value reference"),
    ("ctx", "double *", ctypes.c_void_p, "CTX_*"),
    ("flags", "const uint8_t *", ctypes.c_void_p, "F_* by value reference"),
    ("step", "Kernel", ctypes.c_void_p, "NULL: Python"),
    ("refresh", "Kernel", ctypes.c_void_p, "NULL: Python"),
    ("derivatives", "Kernel", ctypes.c_void_p, "NULL: Python"),
    ("table", "const int64_t *", ctypes.c_void_p, "the kernels' argument table"),
    ("lazy", "int64_t", ctypes.c_int64, "0, LAZY_READ or LAZY_HOLD"),
    ("in_order", "int64_t", ctypes.c_int64, "input derivatives accepted up to this order"),
    ("out_order", "int64_t", ctypes.c_int64, "output derivatives served up to this order"),
    ("din", "double *", ctypes.c_void_p, "din[(k-1)*n + vr]"),
    ("dout", "double *", ctypes.c_void_p, "dout[(k-1)*n + vr]"),
    # model exchange: the continuous states are v[x0 .. x0+nx-1], their
    # derivatives v[dx0 .. dx0+nx-1] (computed by rhs, else by the slave on read)
    ("nx", "int64_t", ctypes.c_int64, "continuous states (0: no model exchange)"),
    ("x0", "int64_t", ctypes.c_int64, "value reference of the first state"),
    ("dx0", "int64_t", ctypes.c_int64, "value reference of the first state derivative"),
    ("nominal", "const double *", ctypes.c_void_p, "nominal[nx] of the states"),
    ("rhs", "Kernel", ctypes.c_void_p, "the state derivatives; NULL: Python"),
    ("sizes", "const uint32_t *", ctypes.c_void_p,
     "elements of the port that starts at each value reference, 0 inside one (FMI 3.0)"),
]


class FastTable(ctypes.Structure):
    """What the shim reads (``Fast`` in ``fast_layout.h``, from :data:`LAYOUT`)."""

    _fields_ = [(name, ctype) for name, _, ctype, _ in LAYOUT]


def c_constants() -> dict[str, int]:
    """Every constant the shim shares with Python, by its C name."""
    return {
        "FAST_VERSION": VERSION,
        "CTX_TIME": TIME, "CTX_STALE": STALE, "CTX_ENABLED": ENABLED, "CTX_ORDER": ORDER,
        "CTX_DSTALE": DSTALE, "N_CTX": N_CTX,
        "F_REAL": REAL, "F_SETTABLE": SETTABLE, "F_DER_IN": DER_IN, "F_DER_OUT": DER_OUT,
        "F_INTEGER": INTEGER, "F_STRING": STRING, "F_BOOLEAN": BOOLEAN,
        "LAZY_READ": LAZY_READ, "LAZY_HOLD": LAZY_HOLD, "MAX_ORDER": MAX_ORDER,
    }


def c_header() -> str:
    """The C header of the layout above (``fast_layout.h``), as the shim includes it."""
    lines = ["/* Generated by fmus/fastpath.py c_header() from fmus/fastpath.py and",
             " * plant/ckernels.py: edit those, not this file. */",
             "#ifndef AUV2SM_FAST_LAYOUT_H", "#define AUV2SM_FAST_LAYOUT_H", "",
             "#include <stdint.h>", ""]
    lines += [f"#define {name} {value}" for name, value in c_constants().items()]
    lines += ["", "/* plant/ckernels.py SIGNATURE; 0 is success, else take the Python path */",
              "typedef int32_t (*Kernel)(double t, double h, const int64_t *table);", "",
              "typedef struct {"]
    lines += [f"    {ctype}{'' if ctype.endswith('*') else ' '}{name};  /* {comment} */"
              for name, ctype, _, comment in LAYOUT]
    lines += ["} Fast;", "", "#endif", ""]
    return "\n".join(lines)


def address(kernel: Optional[Any]) -> int:
    """The C function pointer of ``kernel`` (0 for none)."""
    return 0 if kernel is None else int(kernel.address)
