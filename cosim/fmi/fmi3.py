"""FMI 3.0 components: co-simulation (no event mode, no early return), and
model exchange stepped by this project's integrators."""
from __future__ import annotations

import ctypes
import functools
from typing import Callable

from .component import Component, ComponentError, RealBuffer
from .fmi2 import FMI2ModelExchange
from .status import ERROR, WARNING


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

    INTERFACE = "coSimulation"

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
