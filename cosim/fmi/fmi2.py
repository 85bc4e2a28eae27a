"""FMI 2.0 components: co-simulation, and model exchange stepped by this
project's integrators."""
from __future__ import annotations

import ctypes
import functools
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from plant.integrators import rk_step, tableau
from plant.jit import py_func

from .component import Component, ComponentError, RealBuffer
from .status import ERROR, WARNING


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
        # fmpy's native logger proxy (which would format printf arguments) keeps
        # one logger per process in a global that any later fmpy user replaces,
        # and a replaced logger that is freed makes every FMU log call crash:
        # messages are taken as the FMU formats them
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

    def free(self) -> None:
        _FMI2_LOG_TARGETS.pop(getattr(self, "_env", None), None)
        super().free()  # type: ignore[misc]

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

    INTERFACE = "coSimulation"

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

    INTERFACE = "modelExchange"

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
