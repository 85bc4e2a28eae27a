"""The master's integrator of a model-exchange component in the compiled loop.

:class:`MEStepper` sets up ``me.c``'s stepper (``me_t``) over a
:class:`~cosim.fmi.fmi2.FMI2ModelExchange` or
:class:`~cosim.fmi.fmi3.FMI3ModelExchange`: the FMU's model-exchange
functions, the component's tableau and its arrays (states, stage storage,
the indicators' domains), shared, so that the states the C stepper leaves
are the component's.  ``me_do_step`` has the calling shape of
``fmi2DoStep``, so the op program calls it as it calls a co-simulation
FMU: the step op names ``me_do_step`` and the stepper (:meth:`step_call`).
A failed step returns fmi2Error with what failed in the stepper;
:meth:`MEStepper.failure` is the error the Python loop raises for it.
"""
from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from ...fmi import ComponentError
from ...fmi.events import MAX_LOCATE_ITERATIONS, TIME_TOLERANCE_EPS
from ...fmi.fmi2 import FMI2ModelExchange

_p, _i64, _f64 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double

#: ``enum me_failure`` of me.c
(NONE, CALL, TERMINATE, NON_FINITE, CHATTER, NO_CONVERGENCE) = range(6)
#: ``enum me_function`` of me.c: the component's name of each function
#: (``GET_DERIVATIVES`` ...), or the FMI function's suffix
FUNCTIONS = ("GET_DERIVATIVES", "SET_STATES", "GET_INDICATORS", "EnterEventMode",
             "UPDATE_DISCRETE_STATES", "EnterContinuousTimeMode", "GetContinuousStates",
             "CompletedIntegratorStep")
#: the FMU's functions the stepper calls, by FMI version (``me_t``'s order)
CALLS = {2: ("fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives",
             "fmi2GetEventIndicators", "fmi2GetContinuousStates", "fmi2EnterEventMode",
             "fmi2EnterContinuousTimeMode", "fmi2NewDiscreteStates",
             "fmi2CompletedIntegratorStep"),
         3: ("fmi3SetTime", "fmi3SetContinuousStates", "fmi3GetContinuousStateDerivatives",
             "fmi3GetEventIndicators", "fmi3GetContinuousStates", "fmi3EnterEventMode",
             "fmi3EnterContinuousTimeMode", "fmi3UpdateDiscreteStates",
             "fmi3CompletedIntegratorStep")}


class Stepper(ctypes.Structure):
    """``me_t`` of me.c (:func:`layout_problem` checks it field by field)."""

    _fields_ = [
        ("fmi_version", _i64), ("instance", _p),
        ("set_time", _p), ("set_states", _p), ("get_derivatives", _p),
        ("get_indicators", _p), ("get_states", _p), ("enter_event_mode", _p),
        ("enter_continuous_time_mode", _p), ("update_discrete_states", _p),
        ("completed_integrator_step", _p), ("needs_completed_step", _i64),
        ("nx", _i64), ("nz", _i64), ("n_stages", _i64), ("substeps", _i64),
        ("A", _p), ("B", _p), ("C", _p),
        ("max_events_per_step", _i64), ("max_event_iterations", _i64),
        ("max_locate_iterations", _i64), ("time_tolerance_eps", _f64),
        ("x", _p), ("dx", _p), ("K", _p), ("y", _p), ("y_new", _p), ("y_try", _p),
        ("z", _p), ("z_ref", _p), ("z_lo", _p), ("z_hi", _p), ("z_c", _p),
        ("time", _f64), ("next_event_defined", _i64), ("next_event_time", _f64),
        ("failure", _i64), ("function", _i64), ("status", _i64),
        ("t_failed", _f64), ("t_a", _f64), ("t_b", _f64),
    ]


def layout_problem(lib: ctypes.CDLL) -> str | None:
    """Where :class:`Stepper` and ``me_t`` differ (None: field for field the same)."""
    names = [f[0] for f in Stepper._fields_]
    offsets = (ctypes.c_int64 * (len(names) + 1))()
    count = lib.me_layout(offsets, len(names) + 1)
    if count != len(names) + 1:
        return f"me_t has {count - 1} fields, the Stepper {len(names)}"
    for name, offset in zip(names, offsets):
        if getattr(Stepper, name).offset != offset:
            return f"field {name} is at {offset} in me_t, at {getattr(Stepper, name).offset} here"
    if ctypes.sizeof(Stepper) != offsets[len(names)]:
        return f"me_t is {offsets[len(names)]} bytes, the Stepper {ctypes.sizeof(Stepper)}"
    return None


def _data(a: Any) -> int:
    return a.ctypes.data if isinstance(a, np.ndarray) else ctypes.addressof(a)


class MEStepper:
    """The C stepper of one model-exchange component, over its arrays."""

    def __init__(self, comp: FMI2ModelExchange, lib: ctypes.CDLL) -> None:
        self.comp = comp
        version = comp.function_table().version
        tab = comp.tab
        # the tableau as me.c reads it, kept alive with the stepper
        self._tableau = [np.ascontiguousarray(a, dtype=np.float64) for a in (tab.A, tab.B, tab.C)]
        nz = max(comp.nz, 1)
        self._bracket = [np.zeros(nz) for _ in range(3)]  # z_lo, z_hi, z_c of the root finder
        S = self.struct = Stepper()
        S.fmi_version, S.instance = version, comp._c
        functions = comp.fmu._functions
        (S.set_time, S.set_states, S.get_derivatives, S.get_indicators, S.get_states,
         S.enter_event_mode, S.enter_continuous_time_mode, S.update_discrete_states,
         S.completed_integrator_step) = (ctypes.cast(functions[f], ctypes.c_void_p).value
                                         for f in CALLS[version])
        S.needs_completed_step = comp._needs_completed_step
        S.nx, S.nz, S.n_stages, S.substeps = comp.nx, comp.nz, tab.n_stages, comp.substeps
        S.A, S.B, S.C = (a.ctypes.data for a in self._tableau)
        S.max_events_per_step = comp.MAX_EVENTS_PER_STEP
        S.max_event_iterations = comp.MAX_EVENT_ITERATIONS
        S.max_locate_iterations = MAX_LOCATE_ITERATIONS
        S.time_tolerance_eps = TIME_TOLERANCE_EPS
        (S.x, S.dx, S.K, S.y, S.y_new, S.y_try, S.z, S.z_ref) = (
            _data(a) for a in (comp._x, comp._dx, comp._K, comp._y, comp._y_new, comp._y_try,
                               comp._z, comp._z_ref))
        S.z_lo, S.z_hi, S.z_c = (a.ctypes.data for a in self._bracket)
        self.function = ctypes.cast(lib.me_do_step, ctypes.c_void_p).value

    @property
    def address(self) -> int:
        """What the step op passes ``me_do_step`` as its instance."""
        return ctypes.addressof(self.struct)

    def load(self) -> None:
        """The component's time and next time event into the stepper (before a chunk)."""
        S, comp = self.struct, self.comp
        S.time = comp.time
        S.next_event_defined = comp.next_event_time is not None
        S.next_event_time = comp.next_event_time if comp.next_event_time is not None else 0.0

    def store(self) -> None:
        """The stepper's time and next time event into the component (after a chunk)."""
        S, comp = self.struct, self.comp
        comp.time = S.time
        comp.next_event_time = S.next_event_time if S.next_event_defined else None

    def failure(self) -> ComponentError:
        """The error of the failed step, as the Python loop words it."""
        S, comp = self.struct, self.comp
        t = S.t_failed
        if S.failure == CALL:
            name = FUNCTIONS[S.function]
            function = (getattr(comp, name) if name.isupper()
                        else comp.call_name(name))
            return comp.fail(function, int(S.status), t)
        if S.failure == TERMINATE:
            return comp._termination(t)
        if S.failure == NON_FINITE:
            return comp.non_finite(t)
        if S.failure == CHATTER:
            return comp.chatter(S.t_a, S.t_b, t)
        if S.failure == NO_CONVERGENCE:
            return comp.no_convergence(t)
        return ComponentError(f"component {comp.name}: the compiled model-exchange step failed "
                              f"without saying why (failure {S.failure})")
