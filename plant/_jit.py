"""Optional compilation with numba.

Every numerical kernel of the project is written in the subset of Python and
NumPy that numba compiles.  ``njit`` compiles it (with an on-disk cache, so a
second process does not pay the compile time again) when numba is importable
and leaves the plain Python function otherwise; ``NUMBA_DISABLE_JIT=1`` gives
the plain functions even where numba is installed.  The plain function is
always reachable as ``py_func(f)``.
"""
from __future__ import annotations

from typing import Any, Callable

try:
    import numba as _numba
except ImportError:  # numba is optional: the same functions run uncompiled
    _numba = None

HAVE_NUMBA = _numba is not None and not getattr(_numba.config, "DISABLE_JIT", False)


def njit(fn: Callable | None = None, *, inline: bool = False) -> Any:
    """Compile ``fn`` with numba (cached) if available, else return it as is.

    ``inline=True`` inlines the function into its compiled callers.  It is
    used for the integrator step, which takes the right-hand side as an
    argument: inlined, the right-hand side is resolved at compile time and the
    caller stays cacheable (numba cannot cache a function that passes another
    compiled function around as a value).
    """

    def wrap(f: Callable) -> Any:
        if _numba is None:
            return f
        kw: dict[str, Any] = {"cache": True}
        if inline:
            kw["inline"] = "always"
        return _numba.njit(**kw)(f)

    return wrap(fn) if fn is not None else wrap


def py_func(f: Any) -> Callable:
    """The plain Python function behind a (possibly) compiled one."""
    return getattr(f, "py_func", f)
