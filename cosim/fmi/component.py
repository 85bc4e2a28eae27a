"""Components: one FMU instance behind one small interface.

The master talks to every component the same way, whatever its FMI version
or interface: FMI 2.0 / 3.0 co-simulation (the FMU steps itself), or FMI 2.0
/ 3.0 model exchange (the FMU gives derivatives, this project's integrators
step it); ``fmi2.py`` and ``fmi3.py`` implement the calls, ``load.py``
picks the class for an FMU file.  Values move through :class:`RealBuffer`s: a ctypes array of value
references and a ctypes value array viewed as a NumPy array, created once, so
a step allocates nothing and calls the FMU's C functions directly.
"""
from __future__ import annotations

import atexit
import ctypes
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
from typing import Any, Callable, Sequence

import fmpy
import numpy as np
from fmpy import read_model_description

from ..errors import CosimError
from . import status as fmi_status
from .archive import ArchiveError, extract_checked, member_names, regular_file
from .status import OK, WARNING


class ComponentError(CosimError):
    """An FMU failed, or refused what it was given."""


@dataclass(frozen=True)
class Variable:
    """What the master needs to know of one FMU variable."""

    name: str
    vr: int
    type: str  # "Real" (FMI 3: Float64 / Float32 are mapped to it), "Integer", "Boolean", "String"
    causality: str
    variability: str
    unit: str | None
    start: Any
    description: str = ""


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


def remove_stale_extractions(tmp: Path) -> list[Path]:
    """Remove the extraction folders in ``tmp`` whose owner process is gone
    and that are older than :data:`STALE_AFTER_S`; returns them."""
    removed = []
    now = time.time()
    for entry in tmp.glob(EXTRACT_PREFIX + "*"):
        m = re.match(re.escape(EXTRACT_PREFIX) + r"(\d+)-", entry.name)
        if m is None or int(m.group(1)) == os.getpid() or _alive(int(m.group(1))):
            continue
        try:
            st = entry.lstat()
        except OSError:
            continue
        if stat.S_ISDIR(st.st_mode) and now - st.st_mtime >= STALE_AFTER_S:
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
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
    """The folder this process extracted the FMU at ``path`` to (made once,
    after the checks of :mod:`.archive`).  ``binaries``: the members of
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
        folder = _extract(path)
        _EXTRACTED[key] = folder
    elif binaries and not any((folder / b).is_file() for b in binaries):
        raise _no_binary(path, member_names(path, "FMU"), binaries)
    return folder


@atexit.register
def _remove_extracted() -> None:
    for folder in _EXTRACTED.values():
        shutil.rmtree(folder, ignore_errors=True)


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
        raise ComponentError(
            f"component {name}: {path} is not a readable FMU ({type(exc).__name__}: {exc})"
        ) from None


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
        for v in self.md.modelVariables:
            self.variables[v.name] = Variable(
                name=v.name, vr=int(v.valueReference), type=_type_of(v), causality=v.causality,
                variability=v.variability or "continuous", unit=_unit_of(v), start=v.start,
                description=v.description or "",
            )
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

    # -- model structure ------------------------------------------------------

    def outputs_depending_on_inputs(self) -> dict[str, list[str]]:
        """Direct feedthrough from ModelStructure: output -> the inputs it
        depends on.  An output without a dependency list depends on every
        input (FMI 2.0 section 3.1.3, FMI 3.0 section 2.4.8)."""
        inputs = [n for n, v in self.variables.items() if v.causality == "input"]
        deps: dict[str, list[str]] = {}
        for u in self.md.outputs:
            if u.dependencies is None:
                deps[u.variable.name] = list(inputs)
            else:
                deps[u.variable.name] = [d.name for d in u.dependencies
                                         if self.variables[d.name].causality == "input"]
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

    def buffer(self, names: Sequence[str], storage: tuple[Any, int] | None = None) -> RealBuffer:
        vrs = []
        for n in names:
            v = self.variable(n)
            if v.type != "Real":
                raise ComponentError(f"{self.name}.{n}: is {v.type}, only Real signals are exchanged")
            vrs.append(v.vr)
        return RealBuffer(vrs, names, storage)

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

    def _call(self, fn: Callable[[], Any], t: float | None = None) -> Any:
        from fmpy.fmi1 import FMICallException

        try:
            return fn()
        except FMICallException as exc:
            raise self.fail(exc.function, exc.status, t) from None

    def set_value(self, name: str, value: Any) -> None:
        v = self.variable(name)
        convert = {"Real": float, "Integer": int, "Boolean": bool}.get(v.type, str)
        try:
            x = convert(value)
        except (TypeError, ValueError):
            raise ComponentError(
                f"component {self.name}: {name} is {v.type}, got {value!r}") from None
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
    """``tau[1]..tau[6], delta[1]..delta[6]`` for structured names."""
    groups: dict[str, list[int]] = {}
    plain: list[str] = []
    for n in names:
        if n.endswith("]") and "[" in n:
            base, idx = n[:-1].rsplit("[", 1)
            if idx.isdigit():
                groups.setdefault(base, []).append(int(idx))
                continue
        plain.append(n)
    parts = [f"{b}[{min(i)}]..{b}[{max(i)}]" if len(i) > 1 else f"{b}[{i[0]}]"
             for b, i in groups.items()] + plain
    if len(parts) > limit:
        parts = parts[:limit] + [f"... {len(parts) - limit} more"]
    return ", ".join(parts) or "none"
