"""FMI 3.0 components: co-simulation (no event mode, no early return), and
model exchange stepped by this project's integrators.

Both read and write every number type and Boolean with the getter and
setter of its type, converted to and from the master's Float64 exchange,
and an array with one call for all its elements, in row-major order (FMI
3.0, "Getting and Setting Variable Values").  A buffer of Float64 scalars and whole Float64 arrays in order,
the common case, is one fmi3Get/SetFloat64 call straight into the buffer."""
from __future__ import annotations

import contextlib
import ctypes
import functools
from typing import Any, Callable, NamedTuple

import numpy as np

from .component import (
    EXACT_IN_FLOAT64, EXCHANGE_TYPES, Component, ComponentError, DerivativeBuffer, FunctionTable,
    RealBuffer, Transfer, ValueType, Variable,
    value_type,
)
from .events import TerminationRequested
from .fmi2 import FMI2ModelExchange
from .status import ERROR, OK, WARNING


class _Transfer(NamedTuple):
    """One FMI call that moves some values of a buffer: ``function`` (its
    name, for messages) on ``c_vr[:nvr]`` with ``c_values[:n]`` (viewed as
    ``view``); buffer place ``slots[i]`` is ``view[at[i]]``.  ``wide``: an
    Int64 or UInt64, whose values are checked to be exact in Float64."""

    function: str
    call: Any
    c_vr: Any
    nvr: int
    c_values: Any
    n: int
    view: np.ndarray
    slots: np.ndarray
    at: np.ndarray
    wide: bool


class _FMI3Mixin:
    """What FMI 3.0 co-simulation and model exchange share: logging, typed
    access to every variable, arrays, and the Configuration Mode in which
    structural parameters are set."""

    #: set once the FMU entered Initialization Mode
    _initialized = False

    def _logger(self) -> Callable:
        def log(env, status, category, message):
            self._log_message(status, category, message)
        return log

    def _bind(self) -> None:
        f = self.fmu._functions
        self._c = self.fmu.component
        self._f_set = f["fmi3SetFloat64"]
        self._f_get = f["fmi3GetFloat64"]

    def setup(self, t0: float, t_end: float) -> None:
        self.time = t0
        self._t_end = t_end

    def enter_initialization(self) -> None:
        self._call(lambda: self.fmu.enterInitializationMode(
            startTime=self.time, stopTime=self._t_end), self.time)
        self._initialized = True

    # -- the exchange ------------------------------------------------------------------

    def raw_reader(self, buf: RealBuffer) -> Callable[[], int]:
        vrs = self._float64_call(buf.names)
        if vrs is not None:
            return functools.partial(self._f_get, self._c, vrs, len(vrs), buf.c_values, buf.n)
        return self._planned(buf, "Get")

    def raw_writer(self, buf: RealBuffer) -> Callable[[], int]:
        vrs = self._float64_call(buf.names)
        if vrs is not None:
            return functools.partial(self._f_set, self._c, vrs, len(vrs), buf.c_values, buf.n)
        return self._planned(buf, "Set")

    def _float64_call(self, names: list[str]) -> Any:
        """The value references of one fmi3Get/SetFloat64 call that moves
        exactly the values of ``names``, in their order (Float64 scalars and
        whole Float64 arrays), as a ctypes array; None when they need more
        calls."""
        vrs, i = [], 0
        while i < len(names):
            v = self.variables[names[i]]
            if v.fmi_type != "Float64":
                return None
            if v.array is not None:
                elements = self.arrays[v.array][1]
                if names[i:i + len(elements)] != elements:
                    return None
                i += len(elements)
            else:
                i += 1
            vrs.append(v.vr)
        return (ctypes.c_uint32 * max(len(vrs), 1))(*vrs)

    def float64_transfers(self, names: list[str], verb: str) -> list[Transfer] | None:
        """The fmi3<verb>Float64 calls of :meth:`raw_reader` and
        :meth:`raw_writer` when every value of ``names`` is a Float64: the
        one call in place of :meth:`_float64_call`, or those of
        :meth:`_planned` through their own arrays (an array's: the one
        every call on it goes through); None for other types."""
        if any(self.variables[n].fmi_type != "Float64" for n in names):
            return None
        if not names:
            return []
        vrs = self._float64_call(names)
        if vrs is not None:
            return [Transfer(list(vrs), len(names))]
        return [Transfer(list(x.c_vr), x.n, x.c_values, x.slots.tolist(), x.at.tolist())
                for x in self._transfers(names, verb)]

    def _planned(self, buf: RealBuffer, verb: str) -> Callable[[], int]:
        """``verb`` (Get or Set) of ``buf`` as one call per type of scalars
        and one per array, each value converted between its type and the
        buffer's Float64 (exactly: the connection checks let through only
        the values of the target's type).  An array is written whole: the
        elements the buffer does not hold keep the values last set
        (:meth:`_array_values`)."""
        calls = self._transfers(buf.names, verb)
        values, c = buf.values, self._c

        def read() -> int:
            worst = OK
            for x in calls:
                st = x.call(c, x.c_vr, x.nvr, x.c_values, x.n)
                if st > WARNING:
                    raise self.fail(x.function, st, self.time)
                worst = max(worst, st)
                got = x.view[x.at]
                if x.wide:
                    self._check_exact(got, x, buf.names)
                values[x.slots] = got
            return worst

        def write() -> int:
            worst = OK
            for x in calls:
                x.view[x.at] = values[x.slots]
                st = x.call(c, x.c_vr, x.nvr, x.c_values, x.n)
                if st > WARNING:
                    raise self.fail(x.function, st, self.time)
                worst = max(worst, st)
            return worst

        return read if verb == "Get" else write

    def _transfers(self, names: list[str], verb: str) -> list[_Transfer]:
        """The calls of :meth:`_planned`: scalars grouped by type, arrays one by one."""
        groups: dict[tuple[str, str], list[int]] = {}
        for i, n in enumerate(names):
            v = self.variables[n]
            groups.setdefault(("array", v.array) if v.array else ("scalar", v.fmi_type),
                              []).append(i)
        out = []
        for (what, key), slots in groups.items():
            first = self.variables[names[slots[0]]]
            vtype = EXCHANGE_TYPES[first.fmi_type]
            if what == "array":
                c_values, view = self._array_values(key)
                vrs, at = [first.vr], [self.variables[names[i]].index for i in slots]
            else:
                c_values = (vtype.ctype * len(slots))()
                view = np.ctypeslib.as_array(c_values)
                vrs, at = [self.variables[names[i]].vr for i in slots], list(range(len(slots)))
            function = f"fmi3{verb}{first.fmi_type}"
            out.append(_Transfer(function, self.fmu._functions[function],
                                 (ctypes.c_uint32 * len(vrs))(*vrs), len(vrs), c_values,
                                 len(view), view, np.array(slots, dtype=np.intp),
                                 np.array(at, dtype=np.intp),
                                 vtype.kind == "int" and vtype.high > EXACT_IN_FLOAT64))
        return out

    def _check_exact(self, got: np.ndarray, x: _Transfer, names: list[str]) -> None:
        """An Int64 or UInt64 beyond 2^53 has no exact Float64, the type the
        master exchanges and records signals in: stop rather than round it."""
        off = got > EXACT_IN_FLOAT64
        if got.dtype.kind == "i":
            off |= got < -EXACT_IN_FLOAT64
        if off.any():
            i = int(np.flatnonzero(off)[0])
            name = names[x.slots[i]]
            raise ComponentError(
                f"component {self.name}: {name} = {int(got[i])} ({self.variables[name].fmi_type}) "
                f"at t = {self.time:.9g} s is beyond 2^53 = {EXACT_IN_FLOAT64}, where Float64 "
                f"(in which the master exchanges and records signals) has no exact value; keep it "
                f"within +-2^53, or leave {self.name}.{name} unconnected and unrecorded")

    def _array_values(self, array: str) -> tuple[Any, np.ndarray]:
        """The values of FMI 3.0 array ``array`` as the master last set or
        read them (first: its start values), a ctypes array and its NumPy
        view: every call on the array goes through it, so a partly connected
        input is written whole with its other elements as last set."""
        held = self.__dict__.setdefault("_arrays", {})
        if array not in held:
            elements = [self.variables[n] for n in self.arrays[array][1]]
            c_values = (self._array_type(array).ctype * max(len(elements), 1))()
            view = np.ctypeslib.as_array(c_values)[:len(elements)]
            view[:] = [v.start for v in elements]
            held[array] = (c_values, view)
        return held[array]

    def _array_type(self, array: str) -> ValueType:
        """The values of the elements of ``array`` (an Enumeration's: Int64)."""
        t = self.variables[self.arrays[array][1][0]].fmi_type
        vtype = value_type(t)
        if vtype is None:
            raise ComponentError(f"component {self.name}: array {array} is {t}; the master "
                                 f"sets and reads arrays of numbers, Booleans and Enumerations")
        return vtype

    # -- set-up ---------------------------------------------------------------------

    def _accessor(self, name: str) -> str:
        """The FMI 3.0 type in the name of the getter and setter of ``name``."""
        t = self.variable(name).fmi_type
        if t == "Enumeration":
            return "Int64"
        if t in EXCHANGE_TYPES or t == "String":
            return t
        raise ComponentError(f"component {self.name}: {name} is {t}; the master sets and "
                             f"reads numbers, Booleans and Strings")

    def set_value(self, name: str, value: Any) -> None:
        """Set ``name`` (a structural parameter in Configuration Mode, an
        array element with its whole array)."""
        v = self.variable(name)
        x = self.converted(name, value)
        if v.causality != "structuralParameter":
            self._set(v, x)
        elif self._initialized:
            raise ComponentError(f"component {self.name}: structural parameter {name} is set "
                                 f"before initialization only")
        else:
            self._call(self.fmu.enterConfigurationMode, self.time)
            try:
                self._set(v, x)
            except BaseException:
                with contextlib.suppress(Exception):
                    self.fmu.exitConfigurationMode()
                raise
            self._call(self.fmu.exitConfigurationMode, self.time)

    def _set(self, v: Variable, x: Any) -> None:
        accessor = self._accessor(v.name)
        if v.array is None:
            setter = getattr(self.fmu, "set" + accessor)
            self._call(lambda: setter([v.vr], [x]), self.time)
            return
        c_values, view = self._array_values(v.array)
        view[v.index] = x
        function = f"fmi3Set{accessor}"
        st = self.fmu._functions[function](self._c, (ctypes.c_uint32 * 1)(v.vr), 1, c_values,
                                           len(view))
        if st > WARNING:
            raise self.fail(function, st, self.time)

    def get_value(self, name: str) -> Any:
        """The value of ``name`` as the FMU holds it (an exact int for the
        integer types)."""
        v = self.variable(name)
        accessor = self._accessor(v.name)
        if v.array is None:
            getter = getattr(self.fmu, "get" + accessor)
            x = self._call(lambda: getter([v.vr]), self.time)[0]
            return x.decode() if isinstance(x, bytes) else x
        n = len(self.arrays[v.array][1])
        got = (self._array_type(v.array).ctype * n)()
        function = f"fmi3Get{accessor}"
        st = self.fmu._functions[function](self._c, (ctypes.c_uint32 * 1)(v.vr), 1, got, n)
        if st > WARNING:
            raise self.fail(function, st, self.time)
        return got[v.index]


class FMI3CoSimulation(_FMI3Mixin, Component):
    """An FMI 3.0 co-simulation FMU (no event mode, no early return)."""

    INTERFACE = "coSimulation"

    def instantiate(self, logging: bool = True) -> None:
        from fmpy.fmi3 import FMU3Slave

        if self.md.coSimulation is None:
            raise ComponentError(f"component {self.name}: {self.path.name} has no co-simulation "
                                 f"interface (use interface = \"model-exchange\")")
        self.fmu = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=str(self.unzip_dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.name)
        self._instantiate(lambda: self.fmu.instantiate(
            loggingOn=logging, logMessage=self._logger()), "fmi3InstantiateCoSimulation")
        if not self.fmu.component:
            raise self.fail("fmi3InstantiateCoSimulation", ERROR)
        self._bind()
        self._f_step = self.fmu._functions["fmi3DoStep"]
        self._f_get_der = self.fmu._functions["fmi3GetOutputDerivatives"]
        self._ev, self._term = ctypes.c_bool(), ctypes.c_bool()
        self._early, self._last = ctypes.c_bool(), ctypes.c_double()
        self._refs = (ctypes.byref(self._ev), ctypes.byref(self._term),
                      ctypes.byref(self._early), ctypes.byref(self._last))

    def exit_initialization(self) -> None:
        self._call(self.fmu.exitInitializationMode, self.time)

    @property
    def output_derivative_order(self) -> int:
        return int(self.md.coSimulation.maxOutputDerivativeOrder or 0)

    def raw_derivative_reader(self, buf: DerivativeBuffer) -> Callable[[], int]:
        """fmi3GetOutputDerivatives of the buffer's names: whole arrays in
        their order are read by their one value reference each (the values
        count stays one an element)."""
        vrs = self._float64_call(buf.names)
        if vrs is not None:
            buf.call_with(list(vrs))
        return functools.partial(self._f_get_der, self._c, buf.c_vr, buf.nvr, buf.c_orders,
                                 buf.c_values, buf.count)

    def function_table(self) -> FunctionTable:
        return FunctionTable(3, self._c, self._f_set, self._f_get, self._f_step,
                             self._f_get_der, None)

    def step(self, t: float, h: float) -> None:
        st = self._f_step(self._c, t, h, True, *self._refs)
        if st > WARNING:
            raise self.fail("fmi3DoStep", st, t)
        if self._term.value:
            raise TerminationRequested(f"component {self.name}: the FMU requested termination "
                                       f"at t = {t + h:.9g} s")
        self.time = t + h


class FMI3ModelExchange(_FMI3Mixin, FMI2ModelExchange):
    """An FMI 3.0 model-exchange FMU stepped by this project's integrators,
    with its state, time and step events handled as for FMI 2.0
    (:class:`.fmi2.FMI2ModelExchange`; FMI 3.0 section 3.1)."""

    GET_DERIVATIVES = "fmi3GetContinuousStateDerivatives"
    SET_STATES = "fmi3SetContinuousStates"
    GET_INDICATORS = "fmi3GetEventIndicators"
    UPDATE_DISCRETE_STATES = "fmi3UpdateDiscreteStates"
    UPDATE_DISCRETE_STATES_METHOD = "updateDiscreteStates"

    def instantiate(self, logging: bool = True) -> None:
        from fmpy.fmi3 import FMU3Model

        if self.md.modelExchange is None:
            raise ComponentError(f"component {self.name}: {self.path.name} has no model-exchange "
                                 f"interface (use interface = \"co-simulation\")")
        self.fmu = FMU3Model(guid=self.md.instantiationToken, unzipDirectory=str(self.unzip_dir),
                             modelIdentifier=self.md.modelExchange.modelIdentifier,
                             instanceName=self.name)
        self._instantiate(lambda: self.fmu.instantiate(
            loggingOn=logging, logMessage=self._logger()), "fmi3InstantiateModelExchange")
        _FMI3Mixin._bind(self)
        f = self.fmu._functions
        self._f_time = f["fmi3SetTime"]
        self._f_setx = f["fmi3SetContinuousStates"]
        self._f_der = f["fmi3GetContinuousStateDerivatives"]
        self._f_z = f["fmi3GetEventIndicators"]
        self._allocate_states()
