"""Components: one FMU instance behind one small interface.

The master talks to every component the same way, whatever its FMI version
or interface: FMI 2.0 / 3.0 co-simulation (the FMU steps itself), or FMI 2.0
/ 3.0 model exchange (the FMU gives derivatives, this project's integrators
step it); ``fmi2.py`` and ``fmi3.py`` implement the calls, ``load.py``
picks the class for an FMU file.  Values move through :class:`RealBuffer`s: a ctypes array of value
references and a ctypes value array viewed as a NumPy array, created once, so
a step allocates nothing and calls the FMU's C functions directly.

An FMI 3.0 array variable ``u`` of n elements is seen as the project's own
vector ports are: as the variables ``u[1]`` .. ``u[n]`` (``A[1,1]`` ..
``A[r,c]`` for a matrix, row-major), which connect, record and take
parameters one by one or as a whole; the FMU is still called once for the
whole array.  The values of every FMI 3.0 number type (and Boolean) are
exchanged as Float64, which holds each of them exactly up to 2^53: a
connection is accepted only when every value of its source type is a value
of its target type (:func:`conversion_problem`).
"""
from __future__ import annotations

import atexit
import ctypes
import hashlib
import itertools
import math
import numbers
import os
import re
import shutil
import stat
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import fmpy
import numpy as np
from fmpy import read_model_description

from ..errors import CosimError
from . import status as fmi_status
from .archive import ArchiveError, extract_checked, member_names, regular_file
from .status import ERROR, OK, WARNING


class ComponentError(CosimError):
    """An FMU failed, or refused what it was given."""


@dataclass(frozen=True)
class Variable:
    """What the master needs to know of one FMU variable: a scalar, or one
    element of an FMI 3.0 array (``array`` names the array, ``index`` is
    the element's place in it, row-major from 0; ``vr`` is the array's)."""

    name: str
    vr: int
    type: str  # the kind of value: "Real" (FMI 3: Float64, Float32), "Integer" (Int8..UInt64,
    #            Enumeration), "Boolean", "String" (and "Binary", "Clock")
    causality: str
    variability: str
    unit: str | None
    start: Any  # parsed: a float, int, bool or str (None when the FMU declares none)
    description: str = ""
    fmi_type: str = ""  # as the FMU declares it: "Float32", "Int64", ... (FMI 2.0: "Real", ...)
    initial: str | None = None
    array: str | None = None
    index: int = 0


@dataclass(frozen=True)
class ValueType:
    """A type whose values the master exchanges (as Float64): its FMI 3.0
    name, its C type, and which values it holds."""

    name: str
    ctype: Any
    kind: str  # "float", "int" or "bool"
    bits: int = 0  # a float's significand bits
    low: int = 0  # an integer's range
    high: int = 0


#: FMI 3.0 types the master exchanges, by name (FMI 3.0 "Variable Types")
EXCHANGE_TYPES: dict[str, ValueType] = {t.name: t for t in (
    ValueType("Float32", ctypes.c_float, "float", bits=24),
    ValueType("Float64", ctypes.c_double, "float", bits=53),
    ValueType("Int8", ctypes.c_int8, "int", low=-2**7, high=2**7 - 1),
    ValueType("UInt8", ctypes.c_uint8, "int", high=2**8 - 1),
    ValueType("Int16", ctypes.c_int16, "int", low=-2**15, high=2**15 - 1),
    ValueType("UInt16", ctypes.c_uint16, "int", high=2**16 - 1),
    ValueType("Int32", ctypes.c_int32, "int", low=-2**31, high=2**31 - 1),
    ValueType("UInt32", ctypes.c_uint32, "int", high=2**32 - 1),
    ValueType("Int64", ctypes.c_int64, "int", low=-2**63, high=2**63 - 1),
    ValueType("UInt64", ctypes.c_uint64, "int", high=2**64 - 1),
    ValueType("Boolean", ctypes.c_bool, "bool", high=1),
)}
#: FMI 2.0 types by the FMI 3.0 type of the same values; an FMI 3.0
#: Enumeration is accessed as Int64
SAME_VALUES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "Enumeration": "Int64"}
#: whole numbers up to this size have an exact Float64 (the master's exchange)
EXACT_IN_FLOAT64 = 2**53


def value_type(fmi_type: str) -> ValueType | None:
    """The values of FMI type ``fmi_type`` (either version), None for
    String, Binary, Clock."""
    return EXCHANGE_TYPES.get(SAME_VALUES.get(fmi_type, fmi_type))


def conversion_problem(src: str, dst: str) -> str | None:
    """Why a value of FMI type ``src`` cannot go into an input of type
    ``dst`` unchanged, or None when every value of ``src`` is a value of
    ``dst`` (Float32 into Float64, Int16 into Float32, UInt32 into Int64,
    Real of FMI 2.0 into Float64 ...): the only conversions the master
    makes, because they lose nothing."""
    s, d = value_type(src), value_type(dst)
    if s is None or d is None:
        return f"{src if s is None else dst} values are not exchanged"
    if "bool" in (s.kind, d.kind):
        return None if s.kind == d.kind else "FMI defines no conversion between Boolean and numbers"
    if s.kind == "float":
        if d.kind == "int":
            return f"{src} values are not whole numbers in general"
        if s.bits > d.bits:
            return (f"{src} values have {s.bits} significant bits and {dst} {d.bits}: rounding "
                    f"would lose digits")
        return None
    if d.kind == "float":
        if max(-s.low, s.high) > 2**d.bits:
            return (f"{src} ranges over {s.low}..{s.high}, and {dst} holds whole numbers exactly "
                    f"only up to 2^{d.bits}")
        return None
    if s.low < d.low or s.high > d.high:
        return f"{src} ranges over {s.low}..{s.high} and {dst} over {d.low}..{d.high}"
    return None


def _parsed(text: str, kind: str) -> Any:
    """One start value of the modelDescription as a Python value (the text
    itself when it is not one of its kind)."""
    try:
        if kind == "Real":
            return float(text)
        if kind == "Integer":
            return int(text)
    except ValueError:
        return text
    if kind == "Boolean":
        return {"true": True, "1": True, "false": False, "0": False}.get(text.strip(), text)
    return text


def _unit_of(v: Any) -> str | None:
    if getattr(v, "unit", None):
        return v.unit
    dt = getattr(v, "declaredType", None)
    return getattr(dt, "unit", None) if dt is not None else None


def _type_of(v: Any) -> str:
    t = v.type
    if t in ("Float64", "Float32", "Real"):
        return "Real"
    if t.startswith("Int") or t.startswith("UInt") or t in ("Integer", "Enumeration"):
        return "Integer"
    return t


class RealBuffer:
    """A batch of Real variables of one component, read or written in one call."""

    def __init__(self, vrs: Sequence[int], names: Sequence[str],
                 storage: tuple[Any, int] | None = None) -> None:
        """``storage = (ctypes double array, offset)`` places the values inside
        a larger array (so all outputs of a system can be checked at once)."""
        n = len(vrs)
        self.n = n
        self.names = list(names)
        self.c_vr = (ctypes.c_uint32 * max(n, 1))(*vrs)
        if storage is None or n == 0:
            self.c_values = (ctypes.c_double * max(n, 1))()
        else:
            big, offset = storage
            self.c_values = (ctypes.c_double * n).from_buffer(big, offset * ctypes.sizeof(ctypes.c_double))
        self.values = np.ctypeslib.as_array(self.c_values)[:n]


class DerivativeBuffer:
    """The time derivatives of orders ``1..k`` of a batch of Real variables,
    read or written in one call: the value references repeat once per order
    (``orders`` = ``1 .. 1, 2 .. 2, ...``) and ``values`` is ``(k, n)``, of
    ``count`` values."""

    def __init__(self, vrs: Sequence[int], names: Sequence[str], k: int) -> None:
        n = len(vrs)
        self.n, self.k = n, k
        self.names = list(names)
        self.count = n * k
        self.c_values = (ctypes.c_double * max(self.count, 1))()
        self.values = np.ctypeslib.as_array(self.c_values)[:self.count].reshape(k, n)
        self.call_with(vrs)

    def call_with(self, vrs: Sequence[int]) -> None:
        """Make the call with the value references ``vrs``, each repeated per
        order: one a value, or (FMI 3.0) one an array whose elements are the
        buffer's names in their order.  ``nvr`` is their number."""
        k = self.k
        self.nvr = len(vrs) * k
        self.c_vr = (ctypes.c_uint32 * max(self.nvr, 1))(*(list(vrs) * k))
        self.c_orders = (ctypes.c_int32 * max(self.nvr, 1))(
            *[j for j in range(1, k + 1) for _ in range(len(vrs))])


#: FMUs extracted in this process, by (resolved path, size, mtime).  Every
#: instance of one FMU file shares its folder and therefore its loaded binary:
#: a fresh copy per instance would load one more copy of the binary each time
#: (a pythonfmu binary brings its own interpreter-state thread and static
#: destructors), which a long-lived process such as a test session or a
#: campaign worker pays for in memory and, at exit, in teardown.
_EXTRACTED: dict[tuple[str, int, int], Path] = {}


#: an extraction folder is ``<temporary folder>/auv2sm-fmu-<pid>-<FMU>-<random>``
#: (``.part`` while it is written): the owner's pid in the name lets a later
#: process remove the folders of a run that was killed before its atexit
EXTRACT_PREFIX = "auv2sm-fmu-"
#: a dead owner's folder is removed only once it is this old (seconds): the
#: pid test cannot see a process of another pid namespace (a container
#: sharing the temporary folder), and the age spares one it is writing now
STALE_AFTER_S = 10.0
#: temporary folders already swept for stale extractions by this process
_SWEPT: set[str] = set()
#: two threads loading one FMU share one folder (a second one would be lost
#: to the cleanup at exit)
_EXTRACT_LOCK = threading.Lock()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except (OverflowError, ValueError):  # not a pid this system can have
        return False
    return True


def remove_stale_extractions(tmp: Path, age: float | None = None) -> list[Path]:
    """Remove the extraction folders in ``tmp`` whose owner process is gone
    and that are older than ``age`` (default :data:`STALE_AFTER_S`), and
    what a removal cut short left (``.trash-*``); returns them."""
    def gone(entry: Path) -> bool:
        m = re.match(re.escape(EXTRACT_PREFIX) + r"(\d+)-", entry.name)
        return m is not None and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1)))

    age = STALE_AFTER_S if age is None else age
    return (_remove_old_folders(filter(gone, tmp.glob(EXTRACT_PREFIX + "*")), age)
            + _remove_old_folders(tmp.glob(f"{TRASH}*"), age))


#: the name a folder is renamed to before it is removed: a removal cut short
#: (a killed process, a file that will not go) leaves no half folder in use
TRASH = ".trash-"


def _remove_old_folders(entries: Any, age: float) -> list[Path]:
    """Remove the folders among ``entries`` (not links) untouched for ``age``
    seconds, each renamed out of the way first; returns them."""
    removed = []
    now = time.time()
    for entry in entries:
        try:
            st = entry.lstat()
            if not (stat.S_ISDIR(st.st_mode) and now - st.st_mtime >= age):
                continue
            if not entry.name.startswith(TRASH):
                trash = entry.with_name(f"{TRASH}{os.getpid()}-{entry.name}")
                os.rename(entry, trash)
                entry, removed_as = trash, entry
            else:
                removed_as = entry
        except OSError:  # gone, or taken by another process: left to it
            continue
        shutil.rmtree(entry, ignore_errors=True)
        removed.append(removed_as)
    return removed


def _extract(path: Path) -> Path:
    """A fresh folder holding the FMU at ``path``; it appears under its final
    name only once whole, and a failed extraction leaves nothing behind."""
    tmp = Path(tempfile.gettempdir())
    if str(tmp) not in _SWEPT:
        _SWEPT.add(str(tmp))
        remove_stale_extractions(tmp)
    stem = re.sub(r"[^A-Za-z0-9_.]", "_", path.stem)[:40]
    work = Path(tempfile.mkdtemp(prefix=f"{EXTRACT_PREFIX}{os.getpid()}-{stem}-", suffix=".part",
                                 dir=tmp))
    try:
        extract_checked(path, work, "FMU")
        folder = work.with_name(work.name.removesuffix(".part"))
        os.rename(work, folder)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return folder


def _no_binary(path: Path, names: Sequence[str], binaries: Sequence[str]) -> ComponentError:
    here = binaries[0].split("/")[1]
    found: dict[str, list[str]] = {}
    for n in names:
        parts = n.split("/")
        if len(parts) >= 3 and parts[0] == "binaries" and parts[-1]:
            found.setdefault(parts[1], []).append(parts[-1])
    has = ", ".join(f"{p} ({', '.join(f)})" if p == here else p for p, f in sorted(found.items()))
    sources = any(n.startswith("sources/") for n in names)
    remedy = (f"it ships its C sources (sources/): compile them for {here} first"
              if sources else f"ask its supplier for a {here} build")
    return ComponentError(
        f"{path}: the FMU has no binary for this platform ({' or '.join(binaries)}); "
        f"{'it has binaries for ' + has if has else 'it has no binaries at all'}: {remedy}")


def extracted(path: Path, binaries: Sequence[str] = (), component: str | None = None) -> Path:
    """The folder the FMU at ``path`` is extracted to (made once, after the
    checks of :mod:`.archive`): for the project's FMUs the shared one of
    :func:`_cached_extraction`, kept for later runs; for others, one of
    this process's own, removed at exit.  ``binaries``: the members of
    which one must exist, this platform's shared library for the interfaces
    the caller may run; an FMU without one is refused before extraction.
    ``component`` names the component in the messages."""
    try:
        with _EXTRACT_LOCK:
            return _extracted(path, binaries)
    except (ArchiveError, ComponentError) as exc:
        raise ComponentError(f"component {component}: {exc}" if component else str(exc)) from None


def _extracted(path: Path, binaries: Sequence[str]) -> Path:
    st = regular_file(path, "FMU")
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    folder = _EXTRACTED.get(key)
    if folder is None or not folder.is_dir():
        names = member_names(path, "FMU")
        if binaries and not set(binaries) & set(names):
            raise _no_binary(path, names, binaries)
        folder = _cached_extraction(path, names)
        if folder is None:
            folder = _extract(path)
            _PRIVATE.add(folder)
        _EXTRACTED[key] = folder
    elif binaries and not any((folder / b).is_file() for b in binaries):
        raise _no_binary(path, member_names(path, "FMU"), binaries)
    return folder


#: the folders of :data:`_EXTRACTED` that are this process's own (the cached
#: ones stay for the next process)
_PRIVATE: set[Path] = set()


@atexit.register
def _remove_extracted() -> None:
    for folder in _PRIVATE:
        shutil.rmtree(folder, ignore_errors=True)


#: the folder of the extracted project FMUs kept from run to run:
#: ``$AUV_FMU_EXTRACT_CACHE``, else ``~/.cache/auv2sm/fmu-extracted``
#: (``$XDG_CACHE_HOME`` first); ``off`` (or 0/false/no) extracts every run
EXTRACT_CACHE_VAR = "AUV_FMU_EXTRACT_CACHE"
#: a cached extraction not used for this long is removed when another is made
UNUSED_FOR_S = 7 * 24 * 3600.0
#: a cache's unfinished extraction of a process that looks gone is removed
#: once it is this old (seconds): a cache in a home shared by several hosts
#: holds other hosts' extractions, whose pids mean nothing here
CACHE_STALE_AFTER_S = 3600.0
#: the file a cached extraction holds once it is whole (its FMU's SHA-256)
COMPLETE = ".auv2sm-extracted"
#: the name of a cached extraction: the FMU's name and 32 hex digits of its SHA-256
CACHED_NAME = re.compile(r"[A-Za-z0-9_.]{1,40}-[0-9a-f]{32}")


def extraction_cache() -> Path | None:
    """The folder of the cached extractions (see :data:`EXTRACT_CACHE_VAR`),
    or None when it is turned off."""
    value = os.environ.get(EXTRACT_CACHE_VAR, "").strip()
    if value.lower() in ("0", "false", "no", "off"):
        return None
    if value:
        return Path(value)
    from fmus.location import user_cache

    return user_cache() / "fmu-extracted"


def _cached_extraction(path: Path, names: Sequence[str]) -> Path | None:
    """The shared, content-addressed extraction of the project's FMU at
    ``path`` (made if missing); None for any other FMU, or where the cache
    is off or cannot be written (the caller extracts for this process).

    Only the project's FMUs (those that record their sources): what runs in
    them was read for what it writes, and it writes nothing into the
    extracted folder but the bytecode of the modules imported from
    ``resources/`` (written by Python to a file of its own and renamed,
    safe for processes sharing the folder).  Another FMU may write into its
    resources folder (logs, state) and find it there in the next run.

    The folder is named by the SHA-256 of the file's bytes, read from the
    file that is then extracted: a rebuilt or changed FMU gets a folder of
    its own.  It is written as ``auv2sm-fmu-<pid>-...part`` in the cache,
    checked as :func:`extract_checked` checks, marked whole (:data:`COMPLETE`)
    and renamed into place; the first of two processes to rename wins and
    the other uses its folder.  A folder without the mark is not used (it is
    moved aside and made again); one left by a killed process is removed by
    a later one (:func:`remove_stale_extractions`).  A cache that cannot be
    written (full, read-only) leaves the extraction to the caller."""
    from fmus.build import SOURCES_MEMBER

    root = extraction_cache()
    if root is None or SOURCES_MEMBER not in names:
        return None
    try:
        root.mkdir(parents=True, exist_ok=True)
        if not os.access(root, os.W_OK):
            return None
    except OSError:
        return None
    with open(path, "rb") as fh:
        digest = hashlib.file_digest(fh, "sha256").hexdigest()
        stem = re.sub(r"[^A-Za-z0-9_.]", "_", path.stem)[:40]
        folder = root / f"{stem}-{digest[:32]}"
        try:
            os.utime(folder)  # used now: kept by the sweep of unused ones
            if (folder / COMPLETE).is_file():
                return folder
            _remove_old_folders([folder], 0.0)  # not whole: made again below
        except FileNotFoundError:
            pass
        except OSError:
            return None
        if str(root) not in _SWEPT:
            _SWEPT.add(str(root))
            remove_stale_extractions(root, CACHE_STALE_AFTER_S)
            remove_unused_extractions(root)
        fh.seek(0)
        try:
            work = Path(tempfile.mkdtemp(prefix=f"{EXTRACT_PREFIX}{os.getpid()}-{stem}-",
                                         suffix=".part", dir=root))
        except OSError:
            return None
        try:
            try:
                extract_checked(path, work, "FMU", fh)
                (work / COMPLETE).write_text(digest + "\n")
            except (ArchiveError, OSError):
                if _writes_fail(work):  # the cache is full or read-only: extract privately
                    shutil.rmtree(work, ignore_errors=True)
                    return None
                raise
            try:
                os.rename(work, folder)
            except OSError:
                if not (folder / COMPLETE).is_file():  # not one another process made first
                    raise
                shutil.rmtree(work, ignore_errors=True)
        except BaseException:
            shutil.rmtree(work, ignore_errors=True)
            raise
    return folder


def _writes_fail(folder: Path) -> bool:
    """Whether a small file can no longer be written into ``folder``."""
    probe = folder / ".auv2sm-probe"
    try:
        probe.write_bytes(b"x" * 4096)
        probe.unlink()
        return False
    except OSError:
        return True


def remove_unused_extractions(root: Path) -> list[Path]:
    """Remove the cached extractions in ``root`` not used for
    :data:`UNUSED_FOR_S`; returns them.  Only folders named and marked as
    cached extractions are removed: ``$AUV_FMU_EXTRACT_CACHE`` may name a
    folder that holds other things."""
    return _remove_old_folders((e for e in root.iterdir() if CACHED_NAME.fullmatch(e.name)
                                and (e / COMPLETE).is_file()), UNUSED_FOR_S)


def model_description(name: str, path: Path) -> Any:
    """fmpy's model description of the FMU at ``path`` (component ``name``),
    read once the file was found a regular file and a zip whose members pass
    the checks of :mod:`.archive`."""
    try:
        member_names(path, "FMU")
    except ArchiveError as exc:
        raise ComponentError(f"component {name}: {exc}") from None
    try:
        return read_model_description(str(path), validate=False)
    except Exception as exc:  # a broken archive or XML surfaces as many types
        why = _mislabelled(path) or f"{type(exc).__name__}: {exc}"
        raise ComponentError(f"component {name}: {path} is not a readable FMU ({why})") from None


def _mislabelled(path: Path) -> str | None:
    """Why the model description's ``fmiVersion`` does not fit the way it is
    written (FMI 2.0 ``ScalarVariable`` elements, FMI 3.0 typed ones), or None."""
    import zipfile
    from xml.etree import ElementTree

    try:
        with zipfile.ZipFile(path) as zf:
            root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    except Exception:  # noqa: BLE001 - unreadable: the caller's reason stands
        return None
    version = root.get("fmiVersion") or ""
    variables = root.find("ModelVariables")
    tags = {child.tag for child in variables} if variables is not None else set()
    written = "2.0" if "ScalarVariable" in tags else "3.0" if tags else None
    if written is None or version.startswith(written[0]):
        return None
    return (f"its modelDescription.xml says fmiVersion=\"{version}\" but its variables are "
            f"written as FMI {written} declares them; the version attribute is wrong, or the "
            f"file is not the FMU's own")


class FunctionTable(NamedTuple):
    """The C functions behind a component's raw calls, for a loop that
    calls them itself (the master's compiled loop): the FMI version (2 or 3),
    the instance handle every call takes first, the Real (FMI 3.0: Float64)
    setter and getter, the step (None for model exchange, which the master's
    integrator steps), and the output and input derivative calls (None where
    the version has none)."""

    version: int
    instance: int
    set_real: Any
    get_real: Any
    do_step: Any
    get_output_derivatives: Any | None
    set_input_derivatives: Any | None


class Transfer(NamedTuple):
    """One Real (FMI 3.0: Float64) get or set call that moves values of a
    buffer, as a loop that calls the FMU itself makes it: value references
    ``vrs`` and ``n_values`` values (FMI 3.0's nValues: an array counts all
    its elements).  ``staging`` None: the values are the buffer's, in
    place and in order; otherwise the call moves the ctypes array
    ``staging``, in which buffer place ``slots[i]`` is element ``at[i]``."""

    vrs: list[int]
    n_values: int
    staging: Any = None
    slots: Sequence[int] = ()
    at: Sequence[int] = ()


class Component:
    """One instance of an FMU.  Subclasses implement the FMI-specific calls."""

    def __init__(self, name: str, path: str | Path, unzip_dir: str | Path | None = None,
                 md: Any = None) -> None:
        self.name = name
        self.path = Path(path)
        self.md = md if md is not None else model_description(name, self.path)
        self.unzip_dir = (Path(unzip_dir) if unzip_dir
                          else extracted(self.path, self.binaries(), name))
        self.fmi_version = self.md.fmiVersion
        self.variables: dict[str, Variable] = {}
        #: FMI 3.0 arrays: name -> (shape, names of the elements in row-major order)
        self.arrays: dict[str, tuple[tuple[int, ...], list[str]]] = {}
        #: structural parameters that size arrays -> those arrays
        self.sizes: dict[str, list[str]] = {}
        for v in self.md.modelVariables:
            self._declare(v)
        self._check_value_references()
        self.log: deque[str] = deque(maxlen=200)
        self.time = 0.0
        self.fmu: Any = None

    #: the interface a subclass runs (``"coSimulation"`` or ``"modelExchange"``);
    #: None accepts a binary of any interface the FMU declares
    INTERFACE: str | None = None

    def binaries(self) -> list[str]:
        """The archive members one of which the FMU needs to run here: this
        platform's shared library of each interface this class may run."""
        platform = fmpy.platform_tuple if self.md.fmiVersion.startswith("3") else fmpy.platform
        kinds = (self.INTERFACE,) if self.INTERFACE else ("coSimulation", "modelExchange")
        idents = [getattr(self.md, k).modelIdentifier for k in kinds
                  if getattr(self.md, k, None) is not None]
        ext = fmpy.sharedLibraryExtension
        return [f"binaries/{platform}/{i}{ext}" for i in dict.fromkeys(idents)]

    # -- variables and model structure ----------------------------------------------

    def _declare(self, v: Any) -> None:
        """Add the FMU's variable ``v`` to :attr:`variables`: itself, or one
        variable per element of an FMI 3.0 array."""
        kind = _type_of(v)
        common = dict(vr=int(v.valueReference), type=kind, causality=v.causality,
                      variability=v.variability or "continuous", unit=_unit_of(v),
                      description=v.description or "", fmi_type=v.type, initial=v.initial)
        dims = getattr(v, "dimensions", None) or []
        if not dims:
            start = _parsed(v.start, kind) if isinstance(v.start, str) else v.start
            self._add(Variable(name=v.name, start=start, **common))
            return
        shape = tuple(self._extent(v, k, d) for k, d in enumerate(dims, 1))
        names = [f"{v.name}[{','.join(map(str, i))}]"
                 for i in itertools.product(*(range(1, n + 1) for n in shape))]
        for i, (n, start) in enumerate(zip(names, self._array_start(v, kind, shape))):
            self._add(Variable(name=n, start=start, array=v.name, index=i, **common))
        self.arrays[v.name] = (shape, names)

    def _check_value_references(self) -> None:
        """Variables that share a value reference share one value (FMI 2.0
        aliases, within a type; FMI 3.0 gives every variable its own).  Two
        inputs, or an input and an output, of one value cannot be right:
        setting one sets the other, and the run would be silently wrong."""
        shared: dict[tuple[int, str | None], list[Any]] = {}
        v2 = self.md.fmiVersion.startswith("2")
        for v in self.md.modelVariables:
            shared.setdefault((int(v.valueReference), v.type if v2 else None), []).append(v)
        for (vr, kind), group in shared.items():
            ports = [v for v in group if v.causality in ("input", "output")]
            if len(ports) > 1 and any(v.causality == "input" for v in ports):
                names = " and ".join(f"{v.causality} {v.name!r}" for v in ports[:2])
                raise ComponentError(
                    f"component {self.name}: {self.path.name} gives {names} the same value "
                    f"reference {vr}{f' ({kind})' if kind else ''}: setting one would set the "
                    f"other; its modelDescription.xml is wrong (give each its own "
                    f"valueReference)")

    def _add(self, var: Variable) -> None:
        if var.name in self.variables:
            array = var.array or self.variables[var.name].array
            raise ComponentError(
                f"component {self.name}: {self.path.name} declares {var.name!r} twice (as a "
                f"variable and as an element of the array {array!r}); the master cannot tell "
                f"them apart")
        self.variables[var.name] = var

    def _extent(self, v: Any, k: int, d: Any) -> int:
        """The size of dimension ``k`` of array ``v``: its ``start``, or the
        start value of the structural parameter it refers to."""
        if d.start is not None:
            return int(d.start)
        param = d.variable or next((p for p in self.md.modelVariables
                                    if int(p.valueReference) == int(d.valueReference)), None)
        try:
            size = int(param.start)
        except (AttributeError, TypeError, ValueError):
            raise ComponentError(
                f"component {self.name}: dimension {k} of array {v.name} refers to value "
                f"reference {d.valueReference}, which is no structural parameter with a start "
                f"value; the master needs the array's size at load") from None
        sized = self.sizes.setdefault(param.name, [])
        if v.name not in sized:
            sized.append(v.name)
        return size

    def _array_start(self, v: Any, kind: str, shape: tuple[int, ...]) -> list[Any]:
        """The start values of the elements of array ``v``: one per element,
        or one for all; none: zero (false, empty)."""
        n = math.prod(shape)
        texts = v.start if isinstance(v.start, list) else (v.start or "").split()
        if not texts:
            return [{"Real": 0.0, "Integer": 0, "Boolean": False}.get(kind, "")] * n
        if len(texts) not in (1, n):
            raise ComponentError(
                f"component {self.name}: array {v.name} has {n} elements "
                f"({' x '.join(map(str, shape))}) but {len(texts)} start values; the "
                f"modelDescription must give one for each, or one for all")
        values = [_parsed(x, kind) for x in texts]
        return values * n if len(values) == 1 else values

    def elements(self, name: str) -> list[str]:
        """The master's variables for the FMU's variable ``name``: itself,
        or the elements of an array."""
        return self.arrays[name][1] if name in self.arrays else [name]

    def outputs_depending_on_inputs(self) -> dict[str, list[str]]:
        """Direct feedthrough from ModelStructure: output -> the inputs it
        depends on.  An output without a dependency list depends on every
        input (FMI 2.0 section 3.1.3, FMI 3.0 section 2.4.8); every element
        of an array output depends on every element of an array it names."""
        inputs = [n for n, v in self.variables.items() if v.causality == "input"]
        deps: dict[str, list[str]] = {}
        for u in self.md.outputs:
            if u.dependencies is None:
                on = list(inputs)
            else:
                on = [e for d in u.dependencies for e in self.elements(d.name)
                      if self.variables[e].causality == "input"]
            for e in self.elements(u.variable.name):
                deps[e] = list(on)
        return deps

    def variable(self, name: str) -> Variable:
        try:
            return self.variables[name]
        except KeyError:
            raise ComponentError(self.unknown_variable_message(name)) from None

    def unknown_variable_message(self, name: str, causality: str | None = None) -> str:
        cands = [n for n, v in self.variables.items()
                 if causality is None or v.causality == causality]
        return (f"component {self.name} ({self.md.modelName}) has no variable {name!r}"
                f" ({causality + 's' if causality else 'variables'}: {summarise(cands)})")

    #: the FMI types whose values the master exchanges, by FMI major version
    EXCHANGED: dict[str, tuple[str, ...]] = {"2": ("Real", "Integer", "Boolean"),
                                             "3": tuple(EXCHANGE_TYPES)}

    def exchange_problem(self, name: str) -> str | None:
        """Why variable ``name`` cannot be exchanged (connected, recorded),
        as the end of a sentence that starts with ``component.variable``; or
        None when it can."""
        v = self.variable(name)
        exchanged = self.EXCHANGED.get(self.fmi_version.split(".")[0], ())
        if v.fmi_type in exchanged:
            return None
        if exchanged[0] == "Real":
            return (f"is {v.fmi_type}, and the master exchanges Real, Integer and Boolean "
                    f"signals of FMI 2.0 components ({v.fmi_type} variables take parameters "
                    f"and start values)")
        return (f"is {v.fmi_type}, and the master exchanges numbers (Float32, Float64, "
                f"Int8..UInt64) and Booleans only ({v.fmi_type} variables take parameters and "
                f"start values)")

    def buffer(self, names: Sequence[str], storage: tuple[Any, int] | None = None) -> RealBuffer:
        """The values of ``names`` (which this class exchanges), as Float64."""
        vrs = []
        for n in names:
            problem = self.exchange_problem(n)
            if problem:
                raise ComponentError(f"{self.name}.{n} {problem}")
            vrs.append(self.variables[n].vr)
        return RealBuffer(vrs, names, storage)

    def scalar_exchange(self, names: Sequence[str]) -> bool:
        """Whether the values of ``names`` move in one call of the FMU's Real
        (Float64) getter or setter, one value reference for each; FMI 3.0
        arrays and other types need the calls of :meth:`raw_reader` and
        :meth:`raw_writer` (:meth:`float64_transfers`)."""
        return all(self.variables[n].array is None and self.variables[n].fmi_type in
                   ("Real", "Float64") for n in names)

    def float64_transfers(self, names: Sequence[str], verb: str) -> list[Transfer] | None:
        """The calls of :meth:`raw_reader` (``verb`` "Get") or :meth:`raw_writer`
        ("Set") for the values of ``names``, when every one is a Real call
        (FMI 2.0: one, a value reference for each value); None when some
        value needs a call of another type."""
        if not self.scalar_exchange(names):
            return None
        return [Transfer([self.variables[n].vr for n in names], len(names))]

    def converted(self, name: str, value: Any) -> Any:
        """``value`` as the FMU's variable ``name`` holds it (an int for an
        integer type, within its range; a float; a bool; a str), or a
        ComponentError saying why it cannot be one."""
        v = self.variable(name)
        t = value_type(v.fmi_type)

        def bad(why: str) -> ComponentError:
            return ComponentError(f"component {self.name}: {name} is {v.fmi_type}: {why}, "
                                  f"got {value!r}")

        if t is None or t.kind == "bool":
            convert = {"Real": float, "Integer": int, "Boolean": bool}.get(v.type, str)
            try:
                return convert(value)
            except (TypeError, ValueError):
                raise bad(f"give {'a string' if convert is str else 'a ' + v.type}") from None
        if t.kind == "float":
            try:
                x = float(value)
            except (TypeError, ValueError, OverflowError):
                raise bad("give a number") from None
            if t.bits < 53 and math.isfinite(x) and not math.isfinite(ctypes.c_float(x).value):
                raise bad(f"beyond the largest {v.fmi_type} (3.4e38)")
            return x
        if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                or not math.isfinite(value) or value != int(value):
            raise bad("give a whole number")
        if not t.low <= int(value) <= t.high:
            raise bad(f"give a whole number from {t.low} to {t.high}")
        return int(value)

    # -- logging ----------------------------------------------------------------

    def _log_message(self, status: int, category: bytes | None, message: bytes | None) -> None:
        # a printf format without arguments: '%%' stands for '%'
        text = (message or b"").decode("utf-8", "replace").replace("%%", "%")
        cat = (category or b"").decode("utf-8", "replace")
        label = fmi_status.name(status)
        self.log.append(f"[{label}] {cat}: {text}" if cat else f"[{label}] {text}")

    def fail(self, function: str, status: int, t: float | None = None) -> ComponentError:
        label = fmi_status.name(status)
        when = f" at t = {t:.9g} s" if t is not None else ""
        log = "\n    ".join(list(self.log)[-10:]) or "(the FMU logged nothing)"
        return ComponentError(
            f"component {self.name}: {function} returned {label}{when}\n  FMU log:\n    {log}"
        )

    # -- scalar access (set-up) ------------------------------------------------

    #: fmpy's setter and getter for each variable type, per FMI version
    ACCESSORS: dict[str, tuple[str, str]] = {}

    def _instantiate(self, fn: Callable[[], Any], function: str) -> None:
        """``fn`` instantiates; fmpy raises a bare ``Exception`` when the FMU
        returns no instance, which becomes the FMU's log and the usual causes."""
        try:
            self._call(fn)
        except ComponentError:
            raise
        except Exception as exc:  # noqa: BLE001 - fmpy: Exception("Failed to instantiate model")
            if "instantiate" not in str(exc):
                raise
            token = "instantiationToken" if function.startswith("fmi3") else "guid"
            raise ComponentError(
                f"{self.fail(function, ERROR)}\n  (the FMU made no instance: most often its "
                f"modelDescription.xml {token} {getattr(self.md, token, None)!r} is not the one "
                f"its binary was built with, or a file under resources/ is missing)") from None

    def _call(self, fn: Callable[[], Any], t: float | None = None) -> Any:
        from fmpy.fmi1 import FMICallException

        try:
            return fn()
        except FMICallException as exc:
            raise self.fail(exc.function, exc.status, t) from None

    def set_value(self, name: str, value: Any) -> None:
        v = self.variable(name)
        x = self.converted(name, value)
        setter = getattr(self.fmu, self.ACCESSORS[v.type][0])
        self._call(lambda: setter([v.vr], [x]), self.time)

    def get_value(self, name: str) -> Any:
        v = self.variable(name)
        getter = getattr(self.fmu, self.ACCESSORS[v.type][1])
        x = self._call(lambda: getter([v.vr]), self.time)[0]
        return x.decode() if isinstance(x, bytes) else x

    # -- raw calls for the master's loop ------------------------------------------

    def call_name(self, what: str) -> str:
        """``fmi2DoStep`` / ``fmi3DoStep`` ... for messages (``SetReal`` is
        ``SetFloat64`` in FMI 3)."""
        if self.fmi_version.startswith("3"):
            return "fmi3" + what.replace("Real", "Float64")
        return "fmi2" + what

    def raw_reader(self, buf: RealBuffer) -> Callable[[], int]:
        """A call without arguments that reads ``buf`` and returns the FMI status."""
        raise NotImplementedError

    def raw_writer(self, buf: RealBuffer) -> Callable[[], int]:
        """A call without arguments that writes ``buf`` and returns the FMI status."""
        raise NotImplementedError

    def read(self, buf: RealBuffer) -> None:
        st = self.raw_reader(buf)()
        if st > WARNING:
            raise self.fail(self.call_name("GetReal"), st, self.time)

    def write(self, buf: RealBuffer) -> None:
        st = self.raw_writer(buf)()
        if st > WARNING:
            raise self.fail(self.call_name("SetReal"), st, self.time)

    @property
    def output_derivative_order(self) -> int:
        """The highest order of output derivatives the FMU serves (FMI
        ``maxOutputDerivativeOrder`` of co-simulation; 0 otherwise)."""
        return 0

    @property
    def interpolates_inputs(self) -> bool:
        """Whether the FMU takes input derivatives (FMI 2.0 co-simulation
        ``canInterpolateInputs``)."""
        return False

    def raw_derivative_reader(self, buf: DerivativeBuffer) -> Callable[[], int]:
        """A call that reads the output derivatives of ``buf``, returning the status."""
        raise ComponentError(f"component {self.name}: {self.path.name} serves no output "
                             f"derivatives")

    def raw_derivative_writer(self, buf: DerivativeBuffer) -> Callable[[], int]:
        """A call that writes the input derivatives of ``buf``, returning the status."""
        raise ComponentError(f"component {self.name}: {self.path.name} does not interpolate "
                             f"its inputs")

    def read_derivatives(self, buf: DerivativeBuffer) -> None:
        st = self.raw_derivative_reader(buf)()
        if st > WARNING:
            raise self.fail("fmi3GetOutputDerivatives" if self.fmi_version.startswith("3")
                            else "fmi2GetRealOutputDerivatives", st, self.time)

    def write_derivatives(self, buf: DerivativeBuffer) -> None:
        st = self.raw_derivative_writer(buf)()
        if st > WARNING:
            raise self.fail("fmi2SetRealInputDerivatives", st, self.time)

    def function_table(self) -> FunctionTable | None:
        """The C functions of the raw calls, once instantiated (None: the
        calls are Python's, as the master's integrator of a model-exchange
        FMU)."""
        return None

    def raw_stepper(self) -> Callable[[float, float, int], int]:
        """``step(t, h, 1)`` returning the FMI status (errors may also raise);
        the third argument is FMI's noSetFMUStatePriorToCurrentPoint."""
        def step(t: float, h: float, no_rollback: int = 1) -> int:
            self.step(t, h)
            return OK
        return step

    # -- to implement ------------------------------------------------------------

    def instantiate(self, logging: bool = True) -> None: ...
    def setup(self, t0: float, t_end: float) -> None: ...
    def enter_initialization(self) -> None: ...
    def exit_initialization(self) -> None: ...
    def step(self, t: float, h: float) -> None: ...

    def terminate(self) -> None:
        if self.fmu is not None:
            try:
                self.fmu.terminate()
            except Exception:  # noqa: BLE001 - a failed FMU may refuse; freeing still must happen
                pass

    def free(self) -> None:
        if self.fmu is not None:
            try:
                self.fmu.freeInstance()
            except Exception:  # noqa: BLE001
                pass
            self.fmu = None


def summarise(names: Sequence[str], limit: int = 12) -> str:
    """``tau[1]..tau[6], delta[1]..delta[6], M[1,1]..M[6,6]`` for structured names."""
    groups: dict[str, list[tuple[int, ...]]] = {}
    plain: list[str] = []
    for n in names:
        if n.endswith("]") and "[" in n:
            base, idx = n[:-1].rsplit("[", 1)
            if re.fullmatch(r"\d+(,\d+)*", idx):
                groups.setdefault(base, []).append(tuple(map(int, idx.split(","))))
                continue
        plain.append(n)

    def at(i: tuple[int, ...]) -> str:
        return ",".join(map(str, i))

    parts = [f"{b}[{at(min(i))}]..{b}[{at(max(i))}]" if len(i) > 1 else f"{b}[{at(i[0])}]"
             for b, i in groups.items()] + plain
    if len(parts) > limit:
        parts = parts[:limit] + [f"... {len(parts) - limit} more"]
    return ", ".join(parts) or "none"
