"""FMI 2.0 components: co-simulation, and model exchange stepped by this
project's integrators."""
from __future__ import annotations

import ctypes
import functools
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from numerics.compiled import py_func
from numerics.integrators import rk_step, tableau

from .component import (Component, ComponentError, DerivativeBuffer, FunctionTable,
                        RealBuffer)
from .events import (DiscreteStatesUpdate, TerminationRequested, crossed, locate_crossing,
                     time_tolerance)
from .status import ERROR, OK, WARNING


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
        if self.scalar_exchange(buf.names):
            return functools.partial(self._f_get, self._c, buf.c_vr, buf.n, buf.c_values)
        return self._typed(buf, "Get")

    def raw_writer(self, buf: RealBuffer) -> Callable[[], int]:
        if self.scalar_exchange(buf.names):
            return functools.partial(self._f_set, self._c, buf.c_vr, buf.n, buf.c_values)
        return self._typed(buf, "Set")

    def _typed(self, buf: RealBuffer, verb: str) -> Callable[[], int]:
        """``verb`` (Get or Set) of a buffer that holds Integer or Boolean
        variables too: one fmi2<verb>Real/Integer/Boolean call per type,
        the values converted from and to the buffer's Float64 (an fmi2Integer
        and an fmi2Boolean are C ints; every one has an exact Float64)."""
        calls = []
        for kind in ("Real", "Integer", "Boolean"):
            slots = [i for i, n in enumerate(buf.names) if self.variables[n].fmi_type == kind]
            if not slots:
                continue
            ctype = ctypes.c_double if kind == "Real" else ctypes.c_int
            c_values = (ctype * len(slots))()
            vrs = (ctypes.c_uint32 * len(slots))(*(self.variables[buf.names[i]].vr
                                                   for i in slots))
            function = f"fmi2{verb}{kind}"
            calls.append((function, self.fmu._functions[function], vrs, len(slots), c_values,
                          np.ctypeslib.as_array(c_values), np.array(slots, dtype=np.intp),
                          kind == "Boolean"))
        values, c = buf.values, self._c

        def read() -> int:
            worst = OK
            for function, call, vrs, n, c_values, view, slots, boolean in calls:
                st = call(c, vrs, n, c_values)
                if st > WARNING:
                    raise self.fail(function, st, self.time)
                worst = max(worst, st)
                values[slots] = (view != 0) if boolean else view
            return worst

        def write() -> int:
            worst = OK
            for function, call, vrs, n, c_values, view, slots, boolean in calls:
                view[:] = (values[slots] != 0) if boolean else values[slots]
                st = call(c, vrs, n, c_values)
                if st > WARNING:
                    raise self.fail(function, st, self.time)
                worst = max(worst, st)
            return worst

        return read if verb == "Get" else write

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
        self._instantiate(lambda: self.fmu.instantiate(
            callbacks=self._callbacks(), loggingOn=logging), "fmi2Instantiate")
        if not self.fmu.component:
            raise self.fail("fmi2Instantiate", ERROR)
        self._bind()
        self._f_step = self.fmu._functions["fmi2DoStep"]
        self._f_get_der = self.fmu._functions["fmi2GetRealOutputDerivatives"]
        self._f_set_der = self.fmu._functions["fmi2SetRealInputDerivatives"]

    def exit_initialization(self) -> None:
        self._call(self.fmu.exitInitializationMode, self.time)

    @property
    def output_derivative_order(self) -> int:
        return int(self.md.coSimulation.maxOutputDerivativeOrder or 0)

    @property
    def interpolates_inputs(self) -> bool:
        return bool(self.md.coSimulation.canInterpolateInputs)

    def raw_derivative_reader(self, buf: DerivativeBuffer) -> Callable[[], int]:
        return functools.partial(self._f_get_der, self._c, buf.c_vr, buf.count, buf.c_orders,
                                 buf.c_values)

    def raw_derivative_writer(self, buf: DerivativeBuffer) -> Callable[[], int]:
        return functools.partial(self._f_set_der, self._c, buf.c_vr, buf.count, buf.c_orders,
                                 buf.c_values)

    def raw_stepper(self) -> Callable[[float, float, int], int]:
        return functools.partial(self._f_step, self._c)

    def function_table(self) -> FunctionTable:
        return FunctionTable(2, self._c, self._f_set, self._f_get, self._f_step,
                             self._f_get_der, self._f_set_der)

    def step(self, t: float, h: float) -> None:
        st = self._f_step(self._c, t, h, 1)
        if st > WARNING:
            raise self.fail("fmi2DoStep", st, t)
        self.time = t + h


class FMI2ModelExchange(_FMI2Mixin, Component):
    """An FMI 2.0 model-exchange FMU stepped by one of this project's
    integrators (fixed step, ``substeps`` per communication step) with its
    inputs held over the step, and its events handled as FMI 2.0 section
    3.1 describes:

    - a *state event*, an event indicator changing domain within an
      integrator step, is located (:func:`.events.locate_crossing`, the step
      re-integrated from its start to each candidate instant); the step ends
      there and the rest of the integrator step is integrated after the
      event;
    - a *time event* (``nextEventTime``) ends the step at that instant;
    - a *step event*, ``enterEventMode`` from ``fmi2CompletedIntegratorStep``
      (called after every integrator step when the FMU needs it), comes at
      the end of the step.

    At an event: ``fmi2EnterEventMode``, ``fmi2NewDiscreteStates`` until no
    new discrete states are needed, ``fmi2EnterContinuousTimeMode``, the
    states read back when their values changed and the indicators' domains
    taken anew.  ``terminateSimulation`` stops the run
    (:class:`.events.TerminationRequested`).  The steps of an FMU without
    event indicators, time events or the need of ``fmi2CompletedIntegratorStep``
    are the plain fixed steps."""

    INTERFACE = "modelExchange"

    #: the FMI functions the integrator and the event handling call, for messages
    GET_DERIVATIVES = "fmi2GetDerivatives"
    SET_STATES = "fmi2SetContinuousStates"
    GET_INDICATORS = "fmi2GetEventIndicators"
    UPDATE_DISCRETE_STATES = "fmi2NewDiscreteStates"
    #: fmpy's method for it
    UPDATE_DISCRETE_STATES_METHOD = "newDiscreteStates"
    #: more events than this within one integrator step are taken for a
    #: model that chatters (or a time event that does not advance)
    MAX_EVENTS_PER_STEP = 1000
    #: calls of the event iteration at one instant before it is a fault
    MAX_EVENT_ITERATIONS = 1000


    def function_table(self) -> FunctionTable:
        """The exchange's C functions; no step: the master's integrator steps
        the FMU (in the compiled loop, ``cosim/master/native/me.c``)."""
        return FunctionTable(int(self.fmi_version.split(".")[0]), self._c, self._f_set,
                             self._f_get, None, None, None)
    def __init__(self, name: str, path: str | Path, integrator: str = "rk4", substeps: int = 1,
                 unzip_dir: str | Path | None = None, md: Any = None) -> None:
        super().__init__(name, path, unzip_dir, md)
        self.tab = tableau(integrator)
        if self.tab.adaptive:
            raise ComponentError(f"component {name}: integrator 'adaptive' is not available for "
                                 f"model exchange (choose euler, heun, rk4 or dopri5)")
        self.substeps = int(substeps)
        self.nx = self.md.numberOfContinuousStates
        self.nz = self.md.numberOfEventIndicators or 0
        me = self.md.modelExchange
        self._needs_completed_step = bool(me is not None and me.needsCompletedIntegratorStep)
        #: the FMU's next time event (None: none defined)
        self.next_event_time: float | None = None

    def instantiate(self, logging: bool = True) -> None:
        from fmpy.fmi2 import FMU2Model

        if self.md.modelExchange is None:
            raise ComponentError(f"component {self.name}: {self.path.name} has no model-exchange "
                                 f"interface (use interface = \"co-simulation\")")
        self.fmu = FMU2Model(guid=self.md.guid, unzipDirectory=str(self.unzip_dir),
                             modelIdentifier=self.md.modelExchange.modelIdentifier,
                             instanceName=self.name)
        self._instantiate(lambda: self.fmu.instantiate(
            callbacks=self._callbacks(), loggingOn=logging), "fmi2Instantiate")
        self._bind()
        f = self.fmu._functions
        self._f_time = f["fmi2SetTime"]
        self._f_setx = f["fmi2SetContinuousStates"]
        self._f_der = f["fmi2GetDerivatives"]
        self._f_z = f["fmi2GetEventIndicators"]
        self._allocate_states()

    def _allocate_states(self) -> None:
        self._x = (ctypes.c_double * max(self.nx, 1))()
        self._dx = (ctypes.c_double * max(self.nx, 1))()
        self.x = np.ctypeslib.as_array(self._x)[:self.nx]
        self._dxv = np.ctypeslib.as_array(self._dx)[:self.nx]
        self._K = np.zeros((self.tab.n_stages, self.nx))
        self._y = np.zeros(self.nx)
        self._y_new = np.zeros(self.nx)
        self._y_try = np.zeros(self.nx)
        self._z = (ctypes.c_double * max(self.nz, 1))()
        self._zv = np.ctypeslib.as_array(self._z)[:self.nz]
        self._z_ref = np.zeros(self.nz)  # the indicators' domains the step started in
        self._rk_step = py_func(rk_step)

    def exit_initialization(self) -> None:
        t = self.time
        self._call(self.fmu.exitInitializationMode, t)
        self._event_iteration(t)  # initialization ends in Event Mode
        self._call(self.fmu.enterContinuousTimeMode, t)
        self._call(lambda: self.fmu.getContinuousStates(self._x, self.nx), t)
        if self.nz:
            self._z_ref[:] = self._indicators(t)

    # -- the event iteration ----------------------------------------------------

    def _update_discrete_states(self) -> DiscreteStatesUpdate:
        return DiscreteStatesUpdate(*getattr(self.fmu, self.UPDATE_DISCRETE_STATES_METHOD)())

    def _event_iteration(self, t: float) -> bool:
        """Update the discrete states in Event Mode until the FMU needs no
        more updates; whether the values of the continuous states changed.
        Takes the FMU's next time event."""
        changed = False
        for _ in range(self.MAX_EVENT_ITERATIONS):
            info = self._call(self._update_discrete_states, t)
            if info.terminate:
                raise self._termination(t)
            changed = changed or info.values_changed
            if not info.update_needed:
                self.next_event_time = info.next_time if info.next_time_defined else None
                return changed
        raise self.no_convergence(t)

    def no_convergence(self, t: float) -> ComponentError:
        """The event iteration at ``t`` that never ends."""
        return ComponentError(
            f"component {self.name}: the event iteration at t = {t:.9g} s does not converge: "
            f"{self.UPDATE_DISCRETE_STATES} still asks for new discrete states after "
            f"{self.MAX_EVENT_ITERATIONS} calls")

    def _termination(self, t: float) -> TerminationRequested:
        """The stop the FMU asked for, with its log (which should say why)."""
        log = "\n    ".join(list(self.log)[-10:]) or "(the FMU logged nothing)"
        return TerminationRequested(
            f"component {self.name}: the FMU requested termination at t = {t:.9g} s"
            f"\n  FMU log:\n    {log}")

    def _handle_event(self, t: float, y: np.ndarray) -> None:
        """Event Mode at ``t``: the event iteration, then back to
        Continuous-Time Mode with the states (in ``y``) and the indicators'
        domains as the event left them."""
        self._call(self.fmu.enterEventMode, t)
        changed = self._event_iteration(t)
        self._call(self.fmu.enterContinuousTimeMode, t)
        # changed nominals need nothing: the fixed-step integrators use none
        if changed:
            self._call(lambda: self.fmu.getContinuousStates(self._x, self.nx), t)
            y[:] = self.x
        if self.nz:
            self._z_ref[:] = self._indicators(t)

    # -- integration --------------------------------------------------------------

    def _set_state(self, t: float, y: np.ndarray) -> int:
        """Hand time and continuous states to the FMU; the worst status."""
        self.x[:] = y
        st = self._f_time(self._c, t)
        return st if st > WARNING else self._f_setx(self._c, self._x, self.nx)

    def _put_state(self, t: float, y: np.ndarray) -> None:
        st = self._set_state(t, y)
        if st > WARNING:
            raise self.fail(self.SET_STATES, st, t)

    def _rhs(self, t: float, y: np.ndarray, u: Any, p: Any, out: np.ndarray) -> None:
        st = self._set_state(t, y)
        if st <= 1:
            st = self._f_der(self._c, self._dx, self.nx)
        if st > WARNING:
            raise self.fail(self.GET_DERIVATIVES, st, t)
        out[:] = self._dxv

    def _integrate(self, t: float, y: np.ndarray, h: float, y_new: np.ndarray) -> None:
        """One step of the integrator from ``(t, y)`` to ``t + h`` into ``y_new``."""
        tab = self.tab
        self._rk_step(self._rhs, t, y, h, None, None, tab.A, tab.B, tab.C, self._K, y_new)

    def _indicators(self, t: float) -> np.ndarray:
        """The event indicators at the FMU's current time and states (a view,
        overwritten by the next call)."""
        st = self._f_z(self._c, self._z, self.nz)
        if st > WARNING:
            raise self.fail(self.GET_INDICATORS, st, t)
        return self._zv

    def _indicators_after(self, t0: float, y0: np.ndarray, t: float) -> np.ndarray:
        """The event indicators at ``t`` on the step from ``(t0, y0)``
        re-integrated to ``t``."""
        self._integrate(t0, y0, t - t0, self._y_try)
        self._put_state(t, self._y_try)
        return self._indicators(t).copy()

    def _completed_step(self, t: float) -> bool:
        """``fmi2CompletedIntegratorStep`` if the FMU needs it: whether it asks
        for Event Mode."""
        if not self._needs_completed_step:
            return False
        enter, terminate = self._call(self.fmu.completedIntegratorStep, t)
        if terminate:
            raise self._termination(t)
        return bool(enter)

    def step(self, t: float, h: float) -> None:
        y = self._y
        y[:] = self.x
        hs = h / self.substeps
        if self.nz or self.next_event_time is not None or self._needs_completed_step:
            for k in range(self.substeps):
                t_b = t + h if k == self.substeps - 1 else t + (k + 1) * hs
                self._advance(t + k * hs, t_b, hs, y)
        else:
            tab, y_new = self.tab, self._y_new
            for k in range(self.substeps):
                self._rk_step(self._rhs, t + k * hs, y, hs, None, None, tab.A, tab.B, tab.C,
                              self._K, y_new)
                y[:] = y_new
            self._put_state(t + h, y)
        if not math.isfinite(float(np.sum(y))):
            raise self.non_finite(t + h)
        self.time = t + h

    def non_finite(self, t: float) -> ComponentError:
        """States that became infinite or NaN by ``t``."""
        return ComponentError(f"component {self.name}: states became non-finite at t = {t:.9g} s")

    def chatter(self, t_a: float, t_b: float, t: float) -> ComponentError:
        """Too many events in the integrator step from ``t_a`` to ``t_b``, the last at ``t``."""
        return ComponentError(
            f"component {self.name}: more than {self.MAX_EVENTS_PER_STEP} events "
            f"between t = {t_a:.9g} s and {t_b:.9g} s (the last at {t:.9g} s): "
            f"the model chatters, or its next time event does not advance")

    def _advance(self, t_a: float, t_b: float, hs: float, y: np.ndarray) -> None:
        """One integrator step of size ``hs`` from ``(t_a, y)`` to ``t_b``, in
        place on ``y``, cut at every event on the way and finished after it."""
        tol = time_tolerance(t_b, hs)
        t0, events = t_a, 0
        while t0 < t_b:
            t_end, event = self._segment_end(t0, t_b, tol)
            if t_end > t0:
                h = hs if t0 == t_a and t_end == t_b else t_end - t0
                t_state = self._step_until(t0, y, t_end, h, tol)
                if t_state is not None:
                    t_end, event = t_state, True
                event = self._completed_step(t_end) or event
            if event:
                events += 1
                if events > self.MAX_EVENTS_PER_STEP:
                    raise self.chatter(t_a, t_b, t_end)
                self._handle_event(t_end, y)
            t0 = t_end

    def _segment_end(self, t0: float, t_b: float, tol: float) -> tuple[float, bool]:
        """Where the integration from ``t0`` towards ``t_b`` stops: at ``t_b``,
        or at the FMU's next time event if that comes first (``t0`` itself
        when it is due already); whether a time event is there."""
        t_next = self.next_event_time
        if t_next is None or t_next >= t_b + tol:
            return t_b, False
        if t_next <= t0 + tol:
            return t0, True
        return (t_next if t_next < t_b - tol else t_b), True

    def _step_until(self, t0: float, y: np.ndarray, t_end: float, h: float,
                    tol: float) -> float | None:
        """Integrate from ``(t0, y)`` to ``t_end`` (a step of size ``h``) in
        place on ``y``; if an event indicator changes domain on the way, only
        to the instant it does: that instant, else None."""
        y_new = self._y_new
        self._integrate(t0, y, h, y_new)
        self._put_state(t_end, y_new)
        t_event = None
        if self.nz:
            z = self._indicators(t_end)
            if crossed(self._z_ref, z):
                t_event, _ = locate_crossing(lambda t: self._indicators_after(t0, y, t),
                                             t0, self._z_ref, t_end, z.copy(), tol)
                if t_event < t_end:
                    self._integrate(t0, y, t_event - t0, y_new)
                self._put_state(t_event, y_new)  # the root finder left a trial state
            else:
                self._z_ref[:] = z
        y[:] = y_new
        return t_event
