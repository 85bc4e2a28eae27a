"""Compiled where numba is there, and numba imported only when compiled code
is first used.

The integrators are inlined into the compiled kernels that call them.  An
inlined function is never compiled on its own, only as part of its callers
(the plant's kernels), which :mod:`plant.jit` compiles and caches on disk;
the cache is keyed on the sources of this package too
(:data:`plant.sources.PACKAGES`), so an edited integrator is never served
stale.  Without numba (or with ``NUMBA_DISABLE_JIT=1``) the plain functions
run.

Deferred compilation.  ``import numba`` costs a quarter of a second, and a
process that runs the FMUs' native kernels (:mod:`plant.native`) or only
reads results never calls a compiled function.  So a function decorated
here, or by :func:`plant.jit.njit`, is a :class:`Deferred` until one of them
is first called (or asked for an attribute of numba's, such as
``signatures``): then numba is imported, every deferred function is made at
once (making a dispatcher compiles nothing: numba compiles, or loads from
its cache, at the first call of each signature), and the modules and
closures that hold them are given the compiled functions themselves, so
numba resolves compiled callees where it compiles a caller and Python
calls go straight to numba.  A decoration after that point returns the
compiled function at once.
"""
from __future__ import annotations

import functools
import importlib.util
import os
import sys
import threading
from typing import Any, Callable, List, Optional


def jit_disabled() -> bool:
    """Whether compiled code is turned off (``NUMBA_DISABLE_JIT``, read as
    numba reads it, without importing it)."""
    numba = sys.modules.get("numba")
    if numba is not None and hasattr(numba, "config"):
        return bool(getattr(numba.config, "DISABLE_JIT", False))
    try:
        return bool(int(os.environ.get("NUMBA_DISABLE_JIT", "0") or 0))
    except ValueError:
        return False  # numba reads a value it cannot parse as its default


def _numba_wanted() -> bool:
    """Whether numba is installed and not turned off (``NUMBA_DISABLE_JIT``),
    found without importing it (one that is installed but does not import
    is found out when it is first used: :func:`load_numba` gives None)."""
    try:
        if "numba" not in sys.modules and importlib.util.find_spec("numba") is None:
            return False
    except (ImportError, ValueError):
        return False
    return not jit_disabled()


#: numba installed and in use (found without importing it)
HAVE_NUMBA = _numba_wanted()

_MADE = threading.Event()
_LOCK = threading.RLock()
_DEFERRED: List["Deferred"] = []
#: called with numba once it is imported, before the deferred functions are made
_ON_IMPORT: List[Callable[[Any], None]] = []
_NUMBA: List[Any] = []
_READY: List[bool] = []


def load_numba() -> Optional[Any]:
    """numba, imported now if it was not (None without it, or when it cannot
    be imported: the plain functions run).  The hooks of ``_ON_IMPORT`` run
    once, before any other thread is given numba; one that asks for numba
    again is given it."""
    if _READY:
        return _NUMBA[0]
    with _LOCK:
        if not _NUMBA:
            try:
                import numba
            except ImportError:
                numba = None
            _NUMBA.append(numba)
            if numba is not None:
                try:
                    for hook in _ON_IMPORT:
                        hook(numba)
                except BaseException:  # not ready: the next call runs the hooks again
                    _NUMBA.clear()
                    raise
            _READY.append(True)
        return _NUMBA[0]


class Deferred:
    """A function to compile with numba, made when any deferred function is
    first used (see the module's docstring).  ``py_func`` is the plain
    function; calling it calls the compiled one."""

    def __init__(self, f: Callable, make: Callable[[Any, Callable], Any]) -> None:
        functools.update_wrapper(self, f)
        self.py_func = f
        self._make = make
        self.compiled: Any = None

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return made(self)(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # numba's attributes, once made
        if name.startswith("__") or name in ("py_func", "_make", "compiled"):
            raise AttributeError(name)
        return getattr(made(self), name)

    def __repr__(self) -> str:
        return f"<deferred compiled function {self.__qualname__}>"

    def __reduce__(self) -> Any:  # pickled as what its module holds, as numba's functions are
        return _by_name, (self.__module__, self.__qualname__)


def _by_name(module: str, qualname: str) -> Any:
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def deferred(f: Callable, make: Callable[[Any, Callable], Any]) -> Any:
    """``f`` compiled by ``make(numba, f)``: deferred until compiled code is
    first used, at once after that; ``f`` itself without numba."""
    if not HAVE_NUMBA:
        return f
    with _LOCK:
        if _MADE.is_set():
            numba = load_numba()
            return f if numba is None else make(numba, f)
        d = Deferred(f, make)
        _DEFERRED.append(d)
        return d


def made(d: "Deferred") -> Any:
    """The compiled function of ``d`` (making every deferred one first)."""
    if d.compiled is None:
        make_all()
    return d.compiled


def make_all() -> None:
    """Import numba and make every deferred function; hand the compiled
    functions to the modules and closures that hold the deferred ones."""
    with _LOCK:
        numba = load_numba()
        todo = [d for d in _DEFERRED if d.compiled is None]
        compiled = {id(d): d.py_func if numba is None else d._make(numba, d.py_func)
                    for d in todo}
        if todo:
            _hand_over(compiled)
        # published last: another thread that finds ``compiled`` set (made()
        # reads it without the lock) calls a function whose callees were
        # handed over, never one that would meet a Deferred global
        for d in todo:
            d.compiled = compiled[id(d)]
        _MADE.set()


def _hand_over(compiled: dict) -> None:
    """Replace every :class:`Deferred` held by a module, by the globals of a
    deferred function (a module not in ``sys.modules``) or by its closure
    with its compiled function (``compiled`` by ``id`` of those made now,
    else the one made before)."""

    def ready(value: "Deferred") -> Any:
        return compiled.get(id(value), value.compiled)

    spaces = {}
    for m in list(sys.modules.values()):
        if type(m).__name__ == "_LazyModule":  # importlib's lazy loading: not loaded here
            continue
        try:
            space = object.__getattribute__(m, "__dict__")
        except Exception:  # noqa: BLE001 - a module object of its own kind: not ours
            continue
        if isinstance(space, dict):
            spaces[id(space)] = space
    for d in _DEFERRED:
        spaces.setdefault(id(d.py_func.__globals__), d.py_func.__globals__)
    for space in spaces.values():
        for name, value in list(space.items()):
            if type(value) is Deferred and ready(value) is not None:
                space[name] = ready(value)
    for d in _DEFERRED:
        for cell in d.py_func.__closure__ or ():
            try:
                value = cell.cell_contents
            except ValueError:  # an empty cell
                continue
            if type(value) is Deferred and ready(value) is not None:
                cell.cell_contents = ready(value)


def inline(f: Callable) -> Any:
    """``f`` inlined into its compiled callers (numba's ``inline="always"``):
    the right-hand side it takes as an argument is resolved at compile
    time, and the caller stays cacheable (numba cannot cache a function
    that passes another compiled function around as a value)."""
    return deferred(f, lambda numba, g: numba.njit(inline="always")(g))


def py_func(f: Any) -> Callable:
    """The plain Python function behind a (possibly) compiled one."""
    return getattr(f, "py_func", f)
