"""Optional compilation with numba.

Every numerical kernel of the project is written in the subset of Python and
NumPy that numba compiles.  ``njit`` compiles it (with an on-disk cache keyed
on the kernels' sources, so a second process does not pay the compile time
again and an edited source is never served stale) when numba is importable
and leaves the plain Python function otherwise; ``NUMBA_DISABLE_JIT=1`` gives
the plain functions even where numba is installed.  The plain function is
always reachable as ``py_func(f)``.

Shipped kernels.  numba keeps one function's compiled code in a folder of
its own: here ``<cache>/<package>/``, stamped with the hash of all the
sources (not the file's path or time), so the folder can be moved.  An FMU
carries such a folder compiled when it was built, for the portable CPU
target (``NUMBA_CPU_NAME=generic``: code any CPU of the architecture runs)
and a manifest of what it fits (:func:`kernel_target`) with the SHA-256 of
every file.  :func:`use_kernels` adds it to where compiled code is looked
for: first this machine's cache (code for this CPU, as compiled here), then
the shipped folders.  A shipped folder that does not fit (other sources,
Python, numba, llvmlite, NumPy, architecture or options) is not used, nor is
a file whose hash differs; the function is compiled here as it would be
without it, and :func:`kernel_notes` says why, once.  ``AUV_SHIPPED_KERNELS=0``
turns the shipped folders off.
"""
from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import pickle
import sys
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional

from numerics import compiled as _compiled
from numerics.compiled import load_numba, py_func  # noqa: F401 - the kernels' callers take them here

from .env import cache_folder, cache_home
from .sources import source_hash

#: numba, its cache classes and its runtime: set when numba is first imported
#: (:func:`numerics.compiled.load_numba`; see there why not before)
_numba: Any = None
_caching: Any = None
_sigutils: Any = None
_CFunc: Any = None
_rtsys: Any = None

HAVE_NUMBA = _compiled.HAVE_NUMBA

#: the hash of the sources: the name of the cache folder and the stamp of every entry
SOURCES = source_hash(Path(__file__).resolve().parent.parent)
#: the interpreter compiled code is made for (its implementation, version and C API)
PYTHON = (f"{sys.implementation.name}-{sys.version_info[0]}.{sys.version_info[1]}"
          f"{getattr(sys, 'abiflags', '')}")


@functools.lru_cache(maxsize=None)  # one folder a process (a temporary one made once)
def kernel_cache_dir() -> str:
    """Where the compiled kernels are cached: a folder named by a hash of the
    sources of :data:`plant.sources.PACKAGES`.

    numba checks only the file of the function it loads: a kernel inlining
    ``plant.dynamics`` would load stale machine code after that file changed.
    Keying the whole cache on the sources rules that out.  ``$AUV_NUMBA_CACHE``
    (else ``$XDG_CACHE_HOME`` or ``~/.cache``) holds the folders.  Where none
    can be written (a read-only or missing HOME), a private temporary folder,
    removed at exit, with one line on standard error: the kernels then load
    from the FMU's shipped ones or compile for this process only, and an
    installation that cannot be written to still runs.
    """
    base = Path(os.environ.get("AUV_NUMBA_CACHE") or cache_home() / "auv2sm-numba")
    return str(cache_folder(base / SOURCES, "the compiled kernels", "AUV_NUMBA_CACHE"))


#: :func:`kernel_cache_dir`, once numba is imported (None until then, and without numba)
_CACHE_DIR: Optional[str] = None

#: the file of a shipped folder that says what it fits and what it holds
MANIFEST = "manifest.json"
#: the CPU a shipped folder is compiled for (numba's ``NUMBA_CPU_NAME``)
PORTABLE_CPU = "generic"
_SHIPPED: List["_Shipped"] = []
_NOTES: List[str] = []
_NOTED: set = set()


def note(message: str) -> None:
    """Keep ``message`` for :func:`kernel_notes` (once a process)."""
    if message not in _NOTED:
        _NOTED.add(message)
        _NOTES.append(message)


def kernel_notes() -> List[str]:
    """Why shipped kernels (numba's, the native library) were not used
    since the last call (each reason once)."""
    notes = _NOTES[:]
    del _NOTES[:]
    return notes


def kernel_target() -> Dict[str, Any]:
    """What compiled code depends on besides its own function: the sources,
    the interpreter, numba, llvmlite, NumPy, the target triple and the
    options that change the generated code.  A shipped folder records it."""
    import llvmlite
    import llvmlite.binding as ll
    import numpy

    numba = load_numba()
    return {
        "format": 1,
        "sources": SOURCES,
        "python": PYTHON,
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
        "numpy": numpy.__version__,
        "triple": ll.get_process_triple(),
        "cpu": PORTABLE_CPU,
        "opt": str(numba.config.OPT),
        "boundscheck": str(numba.config.BOUNDSCHECK),
    }


class _Shipped:
    """A folder of compiled kernels that came with an FMU (read only)."""

    def __init__(self, folder: Path, files: Dict[str, str]) -> None:
        self.folder = folder
        self.files = files

    def read(self, name: str) -> Optional[bytes]:
        """The bytes of ``name`` if the manifest lists it and they hash to
        what it records; None (and a note) otherwise."""
        digest = self.files.get(name)
        if digest is None:
            return None
        try:
            data = (self.folder / name).read_bytes()
        except OSError as exc:
            note(f"shipped kernels: {self.folder / name} is unreadable ({exc}); "
                 f"compiling it here instead")
            return None
        if hashlib.sha256(data).hexdigest() != digest:
            note(f"shipped kernels: {self.folder / name} is damaged (its SHA-256 is not "
                 f"the manifest's); compiling it here instead")
            return None
        return data

    def load(self, package: str, base: str, key: Any) -> Any:
        """numba's saved entry ``key`` of the function whose files are named
        ``base`` in ``package``, or None."""
        index = self.read(f"{package}/{base}.nbi")
        name = index_entries(index).get(key) if index is not None else None
        data = self.read(f"{package}/{name}") if name is not None else None
        return pickle.loads(data) if data is not None else None


def index_entries(index: bytes) -> Dict[Any, str]:
    """The entries (key -> data file name) of numba's index file ``index``
    if it was written by this numba for these sources, else none."""
    f = io.BytesIO(index)
    if pickle.load(f) != load_numba().__version__:
        return {}
    stamp, overloads = pickle.loads(f.read())
    return overloads if stamp == SOURCES else {}


def use_kernels(folder: str | os.PathLike) -> Optional[str]:
    """Look for compiled kernels in the shipped ``folder`` too (after this
    machine's cache).  Returns None if it is used, else why not (also
    noted for :func:`kernel_notes`).  Before numba is imported the folder
    is checked when it is (what it must fit is numba's): a process that
    never calls a compiled function never imports numba for it."""
    folder = Path(folder)
    if not HAVE_NUMBA:
        return "numba is not in use"
    with _compiled._LOCK:  # the lock numba's import hooks run under (_on_numba)
        if _numba is None:
            _PENDING.append(folder)
            return None
    why = "AUV_SHIPPED_KERNELS=0 is set" if os.environ.get("AUV_SHIPPED_KERNELS") == "0" \
        else _refusal(folder)
    if why is not None:
        note(f"shipped kernels in {folder} not used: {why}; the kernels are compiled here")
        return why
    files = dict(json.loads((folder / MANIFEST).read_text())["files"])
    for shipped in _SHIPPED:
        if shipped.files == files:  # the same kernels again (a host extracts each FMU anew):
            shipped.folder = folder  # read them from the newest copy
            return None
    _SHIPPED.append(_Shipped(folder, files))
    return None


#: shipped folders handed to :func:`use_kernels` before numba was imported
_PENDING: List[Path] = []
#: called once, before numba first compiles a kernel in this process (:func:`on_compile`)
_ON_COMPILE: List[Callable[[], None]] = []


def on_compile(hook: Callable[[], None]) -> None:
    """Call ``hook()`` once, when numba is about to compile a kernel that
    neither its cache nor a shipped folder holds (not for one that loads)."""
    _ON_COMPILE.append(hook)


def _compiling() -> None:
    hooks = _ON_COMPILE[:]
    del _ON_COMPILE[:]
    for hook in hooks:
        hook()


def _refusal(folder: Path) -> Optional[str]:
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
        target, files = manifest["target"], manifest["files"]
        if not (isinstance(target, dict) and isinstance(files, dict)):
            raise ValueError("not a manifest")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"its {MANIFEST} is unreadable ({type(exc).__name__}: {exc})"
    here = kernel_target()
    for key, value in here.items():
        if target.get(key) != value:
            return f"built for {key} {target.get(key)!r}, this process needs {value!r}"
    return None


def _portable(magic: tuple) -> tuple:
    """numba's description of the code generator (triple, CPU, features),
    for the portable CPU of this triple."""
    return (magic[0], PORTABLE_CPU, "")


def _on_numba(numba: Any) -> None:
    """numba is imported: its cache classes, the cache folder, then the
    shipped folders handed over before."""
    global _numba, _caching, _sigutils, _CFunc, _rtsys, _CACHE_DIR, _KernelCache
    from numba.core import caching, sigutils
    from numba.core.ccallback import CFunc
    from numba.core.runtime import rtsys

    _caching, _sigutils, _CFunc, _rtsys = caching, sigutils, CFunc, rtsys
    _KernelCache = _kernel_cache_class(caching)
    _numba = numba
    if HAVE_NUMBA:
        _CACHE_DIR = kernel_cache_dir()
    pending = _PENDING[:]
    del _PENDING[:]
    for folder in pending:
        use_kernels(folder)


_KernelCache: Any = None


def _kernel_cache_class(_caching: Any) -> type:
    """numba's cache of a function with :data:`_CACHE_DIR` and the shipped folders."""
    class _KernelLocator(_caching._CacheLocator):
        """``<cache>/<package>/``, stamped with :data:`SOURCES`."""

        def __init__(self, py_func: Callable, py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._path = os.path.join(_CACHE_DIR, Path(py_file).parent.name)

        def get_cache_path(self) -> str:
            return self._path

        def get_source_stamp(self) -> str:
            return SOURCES

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func: Callable, py_file: str) -> Any:
            if _CACHE_DIR is None:
                return None
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    class _KernelCacheImpl(_caching.CompileResultCacheImpl):
        _locator_classes = [_KernelLocator, *_caching.CompileResultCacheImpl._locator_classes]

    class _KernelCache(_caching.FunctionCache):
        """numba's cache of one function, then the shipped folders."""

        _impl_class = _KernelCacheImpl

        def load_overload(self, sig: Any, target_context: Any) -> Any:
            """numba's cached entry of ``sig``, then the shipped folders.

            numba refreshes the target first (``refresh``: it imports and
            installs every lowering implementation, 0.2 s), which only
            compiling needs, and every compile refreshes by itself; loaded
            code needs just numba's runtime, which is started here."""
            _rtsys.initialize(target_context)
            try:
                with self._guard_against_spurious_io_errors():
                    data = self._load_overload(sig, target_context)
            except Exception as exc:  # noqa: BLE001 - a damaged entry: never worse than compiling
                message = (f"the cached kernel {self._impl.filename_base} in "
                           f"{self._impl.locator.get_cache_path()} is damaged "
                           f"({type(exc).__name__}: {exc}); compiling it again")
                if message not in _NOTED:
                    import sys
                    print(f"warning: {message}", file=sys.stderr)
                note(message)
                data = None
            if data is None and _SHIPPED:
                data = self._load_shipped(sig, target_context)
            if data is None:
                _compiling()
            return data

        def _load_shipped(self, sig: Any, target_context: Any) -> Any:
            sig_, magic, code = self._index_key(sig, target_context.codegen())
            key = (sig_, _portable(magic), code)
            package = Path(self._impl.locator._py_file).parent.name
            for shipped in _SHIPPED:
                try:
                    payload = shipped.load(package, self._impl.filename_base, key)
                    if payload is not None:
                        return self._impl.rebuild(target_context, payload)
                except Exception as exc:  # noqa: BLE001 - never worse than compiling
                    note(f"shipped kernels: {self._impl.filename_base} in {shipped.folder} "
                         f"failed to load ({type(exc).__name__}: {exc}); compiling it here")
            return None

    return _KernelCache


_compiled._ON_IMPORT.append(_on_numba)


def njit(fn: Callable | None = None, *, inline: bool = False) -> Any:
    """Compile ``fn`` with numba (cached) if available, else return it as is.

    ``inline=True`` inlines the function into its compiled callers.  It is
    used for the integrator step, which takes the right-hand side as an
    argument: inlined, the right-hand side is resolved at compile time and the
    caller stays cacheable (numba cannot cache a function that passes another
    compiled function around as a value).  numba is imported when a compiled
    function is first used (:mod:`numerics.compiled`), not here.
    """
    kw: dict[str, Any] = {"inline": "always"} if inline else {}

    def make(numba: Any, f: Callable) -> Any:  # (only where HAVE_NUMBA: deferred() says)
        dispatcher = numba.njit(**kw)(f)
        dispatcher._cache = _KernelCache(f)  # what cache=True does, with the cache above
        return dispatcher

    def wrap(f: Callable) -> Any:
        return _compiled.deferred(f, make)

    return wrap(fn) if fn is not None else wrap


def cfunc(signature: Any) -> Callable[[Callable], Any]:
    """Compile ``fn`` as a C callback of ``signature`` (cached like :func:`njit`),
    now: numba is imported, and the deferred functions made, first; the
    decorated object's ``address`` is the C function pointer.  Without
    numba the decorator returns None: the caller keeps its Python path."""
    def wrap(f: Callable) -> Any:
        if not HAVE_NUMBA:
            return None
        _compiled.make_all()
        if _numba is None:  # numba could not be imported
            return None
        # numba.cfunc(signature, cache=True), with the cache above
        kernel = _CFunc(f, _sigutils.normalize_signature(signature), locals={},
                        options={})
        kernel._cache = _KernelCache(f)
        kernel.compile()
        return kernel

    return wrap
