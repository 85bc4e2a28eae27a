"""Compiled where numba is there: the integrators are inlined into the
compiled kernels that call them.

An inlined function is never compiled on its own, only as part of its
callers (the plant's kernels), which :mod:`plant.jit` compiles and caches on
disk; the cache is keyed on the sources of this package too
(:data:`plant.sources.PACKAGES`), so an edited integrator is never served
stale.  Without numba (or with ``NUMBA_DISABLE_JIT=1``) the plain functions
run.
"""
from __future__ import annotations

from typing import Any, Callable

try:
    import numba as _numba
except ImportError:  # numba is optional: the same functions run uncompiled
    _numba = None


def inline(f: Callable) -> Any:
    """``f`` inlined into its compiled callers (numba's ``inline="always"``):
    the right-hand side it takes as an argument is resolved at compile
    time, and the caller stays cacheable (numba cannot cache a function
    that passes another compiled function around as a value)."""
    return f if _numba is None else _numba.njit(inline="always")(f)


def py_func(f: Any) -> Callable:
    """The plain Python function behind a (possibly) compiled one."""
    return getattr(f, "py_func", f)
