"""Components: one FMU instance behind one small interface.

The master talks to every component the same way, whatever its FMI version
or interface: FMI 2.0 / 3.0 co-simulation (the FMU steps itself), or FMI 2.0
/ 3.0 model exchange (the FMU gives derivatives, this project's integrators
step it).  Values move through :class:`RealBuffer`s: a ctypes array of value
references and a ctypes value array viewed as a NumPy array, created once, so
a step allocates nothing and calls the FMU's C functions directly.
"""
from __future__ import annotations

import atexit
import ctypes
import functools
import math
import shutil
import tempfile
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from fmpy import extract, read_model_description

from plant.integrators import rk_step, tableau
from plant.jit import py_func

from ..errors import CosimError
from . import status as fmi_status
from .status import ERROR, OK, WARNING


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


def extracted(path: Path) -> Path:
    """The folder this process extracted the FMU at ``path`` to (made once)."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    folder = _EXTRACTED.get(key)
    if folder is None or not folder.is_dir():
        folder = Path(extract(str(path), tempfile.mkdtemp(prefix=f"fmu-{path.stem}-")))
        _EXTRACTED[key] = folder
    return folder


@atexit.register
def _remove_extracted() -> None:
    for folder in _EXTRACTED.values():
        shutil.rmtree(folder, ignore_errors=True)


def model_description(name: str, path: Path) -> Any:
    """fmpy's model description of the FMU at ``path`` (component ``name``)."""
    if not path.exists():
        raise ComponentError(f"component {name}: FMU file {path} does not exist")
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
        self.unzip_dir = Path(unzip_dir) if unzip_dir else extracted(self.path)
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
        text = (message or b"").decode("utf-8", "replace")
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
        _FMI2_LOG_TARGETS.pop(getattr(self, "_env", None), None)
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


# --------------------------------------------------------------------------- FMI 2


#: FMI 2 log messages are routed to their component by the environment
#: pointer: fmpy's printf-formatting proxy keeps one logger for the process.
_FMI2_LOG_TARGETS: dict[int, "Component"] = {}
_FMI2_CALLBACKS: Any = None


def _fmi2_callbacks() -> Any:
    """One callback structure (with fmpy's formatting proxy) for all FMI 2 instances."""
    global _FMI2_CALLBACKS
    if _FMI2_CALLBACKS is None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        def logger(env, instance, status, category, message):
            target = _FMI2_LOG_TARGETS.get(env or 0)
            if target is not None:
                target._log_message(status, category, message)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(cb))
        except Exception:  # noqa: BLE001 - the proxy only formats printf arguments
            pass
        _FMI2_CALLBACKS = cb
    return _FMI2_CALLBACKS


_next_env = iter(range(1, 1 << 62))


class _FMI2Mixin:
    ACCESSORS = {"Real": ("setReal", "getReal"), "Integer": ("setInteger", "getInteger"),
                 "Boolean": ("setBoolean", "getBoolean"), "String": ("setString", "getString")}

    def _callbacks(self) -> Any:
        """A copy of the shared callbacks whose environment names this component."""
        from fmpy.fmi2 import fmi2CallbackFunctions

        shared = _fmi2_callbacks()
        cb = fmi2CallbackFunctions()
        ctypes.pointer(cb)[0] = shared
        self._env = next(_next_env)
        cb.componentEnvironment = self._env
        _FMI2_LOG_TARGETS[self._env] = self
        self._cb = cb  # the FMU keeps a pointer to it: alive as long as the instance
        return cb

    def _bind(self) -> None:
        f = self.fmu._functions
        self._c = self.fmu.component
        self._f_set = f["fmi2SetReal"]
        self._f_get = f["fmi2GetReal"]

    def raw_reader(self, buf: RealBuffer) -> Callable[[], int]:
        return functools.partial(self._f_get, self._c, buf.c_vr, buf.n, buf.c_values)

    def raw_writer(self, buf: RealBuffer) -> Callable[[], int]:
        return functools.partial(self._f_set, self._c, buf.c_vr, buf.n, buf.c_values)

    def setup(self, t0: float, t_end: float) -> None:
        self.time = t0
        self._call(lambda: self.fmu.setupExperiment(startTime=t0, stopTime=t_end), t0)

    def enter_initialization(self) -> None:
        self._call(self.fmu.enterInitializationMode, self.time)


class FMI2CoSimulation(_FMI2Mixin, Component):
    """An FMI 2.0 co-simulation FMU."""

    def instantiate(self, logging: bool = True) -> None:
        from fmpy.fmi2 import FMU2Slave

        if self.md.coSimulation is None:
            raise ComponentError(f"component {self.name}: {self.path.name} has no co-simulation "
                                 f"interface (use interface = \"model-exchange\")")
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(self.unzip_dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.name)
        self._call(lambda: self.fmu.instantiate(
            callbacks=self._callbacks(), loggingOn=logging))
        if not self.fmu.component:
            raise self.fail("fmi2Instantiate", ERROR)
        self._bind()
        self._f_step = self.fmu._functions["fmi2DoStep"]

    def exit_initialization(self) -> None:
        self._call(self.fmu.exitInitializationMode, self.time)

    def raw_stepper(self) -> Callable[[float, float, int], int]:
        return functools.partial(self._f_step, self._c)

    def step(self, t: float, h: float) -> None:
        st = self._f_step(self._c, t, h, 1)
        if st > WARNING:
            raise self.fail("fmi2DoStep", st, t)
        self.time = t + h


class FMI2ModelExchange(_FMI2Mixin, Component):
    """An FMI 2.0 model-exchange FMU stepped by one of this project's
    integrators (fixed step, ``substeps`` per communication step) with its
    inputs held over the step.  Time and state events are not handled: an FMU
    with event indicators is refused."""

    #: the FMI functions the integrator calls, for messages
    GET_DERIVATIVES = "fmi2GetDerivatives"
    SET_STATES = "fmi2SetContinuousStates"

    def __init__(self, name: str, path: str | Path, integrator: str = "rk4", substeps: int = 1,
                 unzip_dir: str | Path | None = None, md: Any = None) -> None:
        super().__init__(name, path, unzip_dir, md)
        self.tab = tableau(integrator)
        if self.tab.adaptive:
            raise ComponentError(f"component {name}: integrator 'adaptive' is not available for "
                                 f"model exchange (choose euler, heun, rk4 or dopri5)")
        self.substeps = int(substeps)
        self.nx = self.md.numberOfContinuousStates
        if self.md.numberOfEventIndicators:
            raise ComponentError(f"component {name}: {self.md.numberOfEventIndicators} event "
                                 f"indicators, but state events are not supported by this master")

    def instantiate(self, logging: bool = True) -> None:
        from fmpy.fmi2 import FMU2Model

        if self.md.modelExchange is None:
            raise ComponentError(f"component {self.name}: {self.path.name} has no model-exchange "
                                 f"interface (use interface = \"co-simulation\")")
        self.fmu = FMU2Model(guid=self.md.guid, unzipDirectory=str(self.unzip_dir),
                             modelIdentifier=self.md.modelExchange.modelIdentifier,
                             instanceName=self.name)
        self._call(lambda: self.fmu.instantiate(
            callbacks=self._callbacks(), loggingOn=logging))
        self._bind()
        f = self.fmu._functions
        self._f_time = f["fmi2SetTime"]
        self._f_setx = f["fmi2SetContinuousStates"]
        self._f_der = f["fmi2GetDerivatives"]
        self._allocate_states()

    def _allocate_states(self) -> None:
        self._x = (ctypes.c_double * max(self.nx, 1))()
        self._dx = (ctypes.c_double * max(self.nx, 1))()
        self.x = np.ctypeslib.as_array(self._x)[:self.nx]
        self._dxv = np.ctypeslib.as_array(self._dx)[:self.nx]
        self._K = np.zeros((self.tab.n_stages, self.nx))
        self._y = np.zeros(self.nx)
        self._y_new = np.zeros(self.nx)
        self._rk_step = py_func(rk_step)

    def exit_initialization(self) -> None:
        self._call(self.fmu.exitInitializationMode, self.time)
        self._call(self._settle_discrete_states, self.time)
        self._call(self.fmu.enterContinuousTimeMode, self.time)
        self._call(lambda: self.fmu.getContinuousStates(self._x, self.nx), self.time)

    def _settle_discrete_states(self) -> None:
        while True:
            need_more, terminate, *_ = self.fmu.newDiscreteStates()
            if terminate:
                raise ComponentError(f"component {self.name}: the FMU requested termination "
                                     f"at initialization")
            if not need_more:
                return

    def _set_state(self, t: float, y: np.ndarray) -> int:
        """Hand time and continuous states to the FMU; the worst status."""
        self.x[:] = y
        st = self._f_time(self._c, t)
        return st if st > WARNING else self._f_setx(self._c, self._x, self.nx)

    def _rhs(self, t: float, y: np.ndarray, u: Any, p: Any, out: np.ndarray) -> None:
        st = self._set_state(t, y)
        if st <= 1:
            st = self._f_der(self._c, self._dx, self.nx)
        if st > WARNING:
            raise self.fail(self.GET_DERIVATIVES, st, t)
        out[:] = self._dxv

    def step(self, t: float, h: float) -> None:
        tab, hs = self.tab, h / self.substeps
        y, y_new = self._y, self._y_new
        y[:] = self.x
        for k in range(self.substeps):
            self._rk_step(self._rhs, t + k * hs, y, hs, None, None, tab.A, tab.B, tab.C,
                          self._K, y_new)
            y[:] = y_new
        st = self._set_state(t + h, y)
        if st > WARNING:
            raise self.fail(self.SET_STATES, st, t + h)
        self._call(self.fmu.completedIntegratorStep, t + h)
        if not math.isfinite(float(np.sum(y))):
            raise ComponentError(f"component {self.name}: states became non-finite at t = {t + h:.9g} s")
        self.time = t + h


# --------------------------------------------------------------------------- FMI 3


class _FMI3Mixin:
    ACCESSORS = {"Real": ("setFloat64", "getFloat64"), "Integer": ("setInt32", "getInt32"),
                 "Boolean": ("setBoolean", "getBoolean"), "String": ("setString", "getString")}

    def _logger(self) -> Callable:
        def log(env, status, category, message):
            self._log_message(status, category, message)
        return log

    def _bind(self) -> None:
        f = self.fmu._functions
        self._c = self.fmu.component
        self._f_set = f["fmi3SetFloat64"]
        self._f_get = f["fmi3GetFloat64"]

    def raw_reader(self, buf: RealBuffer) -> Callable[[], int]:
        return functools.partial(self._f_get, self._c, buf.c_vr, buf.n, buf.c_values, buf.n)

    def raw_writer(self, buf: RealBuffer) -> Callable[[], int]:
        return functools.partial(self._f_set, self._c, buf.c_vr, buf.n, buf.c_values, buf.n)

    def setup(self, t0: float, t_end: float) -> None:
        self.time = t0
        self._t_end = t_end

    def enter_initialization(self) -> None:
        self._call(lambda: self.fmu.enterInitializationMode(
            startTime=self.time, stopTime=self._t_end), self.time)


class FMI3CoSimulation(_FMI3Mixin, Component):
    """An FMI 3.0 co-simulation FMU (no event mode, no early return)."""

    def instantiate(self, logging: bool = True) -> None:
        from fmpy.fmi3 import FMU3Slave

        if self.md.coSimulation is None:
            raise ComponentError(f"component {self.name}: {self.path.name} has no co-simulation "
                                 f"interface (use interface = \"model-exchange\")")
        self.fmu = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=str(self.unzip_dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.name)
        self._call(lambda: self.fmu.instantiate(
            loggingOn=logging, logMessage=self._logger()))
        if not self.fmu.component:
            raise self.fail("fmi3InstantiateCoSimulation", ERROR)
        self._bind()
        self._f_step = self.fmu._functions["fmi3DoStep"]
        self._ev, self._term = ctypes.c_bool(), ctypes.c_bool()
        self._early, self._last = ctypes.c_bool(), ctypes.c_double()
        self._refs = (ctypes.byref(self._ev), ctypes.byref(self._term),
                      ctypes.byref(self._early), ctypes.byref(self._last))

    def exit_initialization(self) -> None:
        self._call(self.fmu.exitInitializationMode, self.time)

    def step(self, t: float, h: float) -> None:
        st = self._f_step(self._c, t, h, True, *self._refs)
        if st > WARNING:
            raise self.fail("fmi3DoStep", st, t)
        if self._term.value:
            raise ComponentError(f"component {self.name}: the FMU requested termination at "
                                 f"t = {t + h:.9g} s")
        self.time = t + h


class FMI3ModelExchange(_FMI3Mixin, FMI2ModelExchange):
    """An FMI 3.0 model-exchange FMU stepped by this project's integrators."""

    GET_DERIVATIVES = "fmi3GetContinuousStateDerivatives"
    SET_STATES = "fmi3SetContinuousStates"

    def instantiate(self, logging: bool = True) -> None:
        from fmpy.fmi3 import FMU3Model

        if self.md.modelExchange is None:
            raise ComponentError(f"component {self.name}: {self.path.name} has no model-exchange "
                                 f"interface (use interface = \"co-simulation\")")
        self.fmu = FMU3Model(guid=self.md.instantiationToken, unzipDirectory=str(self.unzip_dir),
                             modelIdentifier=self.md.modelExchange.modelIdentifier,
                             instanceName=self.name)
        self._call(lambda: self.fmu.instantiate(
            loggingOn=logging, logMessage=self._logger()))
        _FMI3Mixin._bind(self)
        f = self.fmu._functions
        self._f_time = f["fmi3SetTime"]
        self._f_setx = f["fmi3SetContinuousStates"]
        self._f_der = f["fmi3GetContinuousStateDerivatives"]
        self._allocate_states()

    def _settle_discrete_states(self) -> None:
        while True:
            r = self.fmu.updateDiscreteStates()
            need_more, terminate = r[0], r[1]
            if terminate:
                raise ComponentError(f"component {self.name}: the FMU requested termination "
                                     f"at initialization")
            if not need_more:
                return


def load_component(name: str, path: str | Path, interface: str | None = None,
                   integrator: str = "rk4", substeps: int = 1) -> Component:
    """Open the FMU at ``path`` as component ``name``.  ``interface`` is
    ``"co-simulation"`` (default when the FMU has it) or ``"model-exchange"``."""
    path = Path(path)
    md = model_description(name, path)
    if interface is None:
        interface = "co-simulation" if md.coSimulation is not None else "model-exchange"
    if interface not in ("co-simulation", "model-exchange"):
        raise ComponentError(f"component {name}: interface {interface!r} is unknown "
                             f"(choose co-simulation or model-exchange)")
    major = md.fmiVersion.split(".")[0]
    if major not in ("2", "3"):
        raise ComponentError(f"component {name}: FMI {md.fmiVersion} is not supported (2.0, 3.0)")
    if interface == "co-simulation":
        cls = FMI2CoSimulation if major == "2" else FMI3CoSimulation
        return cls(name, path, md=md)
    cls = FMI2ModelExchange if major == "2" else FMI3ModelExchange
    return cls(name, path, integrator=integrator, substeps=substeps, md=md)
