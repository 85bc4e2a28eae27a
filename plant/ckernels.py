"""C-callable kernels of the plant, the actuator and the disturbance.

The FMUs' status shim calls these without Python (see ``fmus/fastpath.py``
for the table that points at them).  Each kernel is ``int32 kernel(double t,
double h, const int64 *table)``; ``table[STEP]``, ``table[REFRESH]``,
``table[DERIVATIVES]`` and ``table[RHS]`` are the offsets of the sections the
step, the refresh (outputs computed on read), the output derivatives and the
state derivatives (model exchange) kernel read, each a list of array
addresses with their shapes and integers.  0 is success; 1 declines
(the kernel changed nothing: the caller does the call in Python, which
reports why).  They call the compiled functions the Python slaves call, in
the same order, so both give bit-identical results.

Where they come from (:func:`kernel`): the native library an FMU ships
(:mod:`plant.native`: the same machine code, linked without numba, so a
process that only runs the FMUs never imports numba), else numba
(:mod:`plant.cfuncs`, compiled or loaded from its cache when first asked
for).  Without either they are None.
"""
from __future__ import annotations

import importlib
from typing import Any, List, Optional

import numpy as np

from .jit import HAVE_NUMBA, load_numba
from .native import native_address

#: indices into a slave's context array: its time, whether its lazy outputs
#: (and output derivatives) are stale, whether the shim may serve calls, the
#: highest input-derivative order set for the next step, whether the output
#: derivatives are stale
TIME, STALE, ENABLED, ORDER, DSTALE = range(5)
N_CTX = 5
#: the sections of a table
STEP, REFRESH, DERIVATIVES, RHS = range(4)

class Table:
    """The argument table of a slave's kernels.

    ``table[0..3]`` are the offsets of the sections read by the step, the
    refresh, the output derivatives and the state derivatives kernel; each
    section lists what its kernel reads, in that order.  Arrays must stay
    alive and in place while the table is in use: the table keeps a
    reference to each.
    """

    def __init__(self) -> None:
        self.items: List[int] = [0, 0, 0, 0]
        self.keep: List[Any] = []

    def section(self, kind: int) -> "Table":
        """Start the section of ``kind`` (STEP, REFRESH, DERIVATIVES or RHS)."""
        self.items[kind] = len(self.items)
        return self

    def vec(self, a: np.ndarray) -> "Table":
        """A 1-D float64 array (a contiguous view into ``v`` is fine)."""
        if not (a.dtype == np.float64 and a.ndim == 1 and a.flags.c_contiguous):
            raise ValueError(f"Table.vec: needs a contiguous 1-D float64 array, got "
                             f"{a.dtype} of shape {a.shape}")
        self.items += [a.ctypes.data, a.shape[0]]
        self.keep.append(a)
        return self

    def mat(self, a: np.ndarray) -> "Table":
        """A 2-D C-contiguous float64 array."""
        if not (a.dtype == np.float64 and a.ndim == 2 and a.flags.c_contiguous):
            raise ValueError(f"Table.mat: needs a C-contiguous 2-D float64 array, got "
                             f"{a.dtype} of shape {a.shape}")
        self.items += [a.ctypes.data, a.shape[0], a.shape[1]]
        self.keep.append(a)
        return self

    def int(self, i: int) -> "Table":
        self.items.append(int(i))
        return self

    def array(self) -> np.ndarray:
        out = np.array(self.items, dtype=np.int64)
        self.keep.append(out)
        return out


#: this package's kernels (:mod:`plant.cfuncs`), attributes of this module
KERNELS = ("noop", "stepper_step", "actuator_derivatives", "disturbance_refresh",
           "disturbance_derivative", "state_derivatives")


class NativeKernel:
    """A kernel of the native library: its C function pointer is ``address``."""

    def __init__(self, name: str, address: int) -> None:
        self.name, self.address = name, address

    def __repr__(self) -> str:
        return f"<native kernel {self.name} at {self.address:#x}>"


def kernel(package: str, name: str) -> Optional[Any]:
    """The kernel ``name`` of ``package`` (``plant`` or ``controller``): from
    the native library if one is in use, else numba's (``<package>.cfuncs``,
    which imports numba), else None."""
    address = native_address(f"{package}.{name}")
    if address:
        return NativeKernel(f"{package}.{name}", address)
    if not HAVE_NUMBA or load_numba() is None:  # none, or one that does not import
        return None
    return getattr(importlib.import_module(f"{package}.cfuncs"), name)


def __getattr__(name: str) -> Any:
    if name in KERNELS:
        return kernel("plant", name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
