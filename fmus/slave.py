"""Base class of the project's FMUs: ports as a flat value store, fast access.

pythonfmu's default ``get_real``/``set_real`` call one Python getter or setter
per variable.  Here every Real variable owns one slot of a numpy array
``self.v`` indexed by its value reference; a vector port (``tau[1..6]``) is
registered contiguously and used by the kernels as a view of that array, so
``set_real``/``get_real`` are a loop over the value references and no copy
is made between the FMI side and the physics.

Errors follow what the pythonfmu wrapper can report: a Python exception
becomes ``fmi2Fatal`` and kills the instance, so invalid parameters and
non-finite inputs are *logged* with ``fmi2Error`` status and refused
(``do_step`` returns ``False``); the build's status shim
(``fmus/shim/status_shim.c``) turns an ``fmi2Error`` log into the ``fmi2Error`` return
status of the call that logged it.
"""
from __future__ import annotations

import json
from typing import Any, Dict, List, Optional

import numpy as np
from numpy.typing import NDArray
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

Vec = NDArray[np.float64]

PARAMETER, INPUT, OUTPUT = "parameter", "input", "output"
_CAUSALITY = {
    PARAMETER: Fmi2Causality.parameter,
    INPUT: Fmi2Causality.input,
    OUTPUT: Fmi2Causality.output,
}


class PortSlave(Fmi2Slave):
    """An FMU whose Real variables live in ``self.v`` (by value reference).

    Subclasses register their variables in ``__init__`` with :meth:`real`,
    :meth:`reals`, :meth:`integer`, :meth:`string`, then call
    :meth:`ports_done`; they implement :meth:`initialize` (build and
    validate the parameter sets), :meth:`step` and name the attributes that
    make up their internal state in ``STATE``.  A subclass whose outputs are
    a function of its inputs, parameters or time (not a state) sets
    ``LAZY = True`` and implements :meth:`outputs`: they are computed on the
    first read after anything they depend on changed, so they are right in
    initialization mode and, for direct feedthrough, right after the inputs
    of ``t_k`` are set.

    Metadata for the build (units, dependencies) is kept in :attr:`units`
    and :attr:`depends_on`.
    """

    #: names of attributes (numpy arrays restored in place, or plain values)
    #: that, with ``self.v`` and the Integer/String parameters, are the whole
    #: internal state saved by ``fmi2GetFMUstate``.
    STATE: tuple[str, ...] = ()
    LAZY = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._start: Dict[int, float] = {}
        self._settable: set[int] = set()  # before initialization
        self._inputs: set[int] = set()  # settable after initialization
        self._others: Dict[int, Any] = {}  # Integer and String values by value reference
        self.units: Dict[str, str] = {}
        self.depends_on: Dict[str, List[str]] = {}
        self.vr: Dict[str, int] = {}
        self.time = 0.0
        self.initialized = False
        self.stale = True  # LAZY outputs not computed from the current values
        self.error: Optional[str] = None  # why the instance refuses to step

    # -- registration -------------------------------------------------------

    def real(self, name: str, causality: str, unit: str = "", description: str = "",
             start: float = 0.0, initial: Optional[str] = None) -> int:
        """Register the Real variable ``name``; returns its value reference."""
        vr = len(self.vars)
        kw: Dict[str, Any] = {"causality": _CAUSALITY[causality], "description": description}
        if causality == PARAMETER:
            kw["variability"] = Fmi2Variability.fixed
        else:
            kw["variability"] = Fmi2Variability.continuous
        if initial is not None:
            kw["initial"] = Fmi2Initial[initial]
        var = Real(name, getter=lambda: float(self.v[vr]), setter=None, **kw)
        self.register_variable(var, nested=False)
        self._start[vr] = float(start)
        if causality in (PARAMETER, INPUT) or initial == "exact":
            self._settable.add(vr)
        if causality == INPUT:
            self._inputs.add(vr)
        if unit:
            self.units[name] = unit
        self.vr[name] = vr
        return vr

    def reals(self, name: str, n: int, causality: str, unit: str | List[str] = "",
              description: str = "", start: Any = 0.0, initial: Optional[str] = None,
              labels: Optional[List[str]] = None) -> slice:
        """Register ``name[1]..name[n]`` contiguously; returns their slice of ``self.v``."""
        starts = np.broadcast_to(np.asarray(start, dtype=float), (n,))
        units = [unit] * n if isinstance(unit, str) else list(unit)
        first = len(self.vars)
        for i in range(n):
            label = f" ({labels[i]})" if labels else ""
            self.real(f"{name}[{i + 1}]", causality, units[i], f"{description}{label}",
                      float(starts[i]), initial)
        return slice(first, first + n)

    def integer(self, name: str, start: int, description: str) -> int:
        """Register a fixed Integer parameter."""
        return self._fixed_parameter(Integer, int, name, start, description)

    def string(self, name: str, start: str, description: str) -> int:
        """Register a fixed String parameter."""
        return self._fixed_parameter(String, str, name, start, description)

    def _fixed_parameter(self, kind: type, convert: Any, name: str, start: Any,
                         description: str) -> int:
        vr = len(self.vars)
        self._others[vr] = convert(start)
        self.register_variable(kind(
            name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            description=description, getter=lambda: self._others[vr],
            setter=lambda value: self._others.__setitem__(vr, convert(value))), nested=False)
        self.vr[name] = vr
        return vr

    def ports_done(self) -> None:
        """Allocate the value store once every variable is registered."""
        self.v = np.zeros(len(self.vars))
        for vr, s in self._start.items():
            self.v[vr] = s
        self._settable_frozen = frozenset(self._settable)

    def value(self, name: str) -> Any:
        """The current value of the variable ``name`` (any type)."""
        vr = self.vr[name]
        return self._others[vr] if vr in self._others else float(self.v[vr])

    # -- FMI entry points called by the pythonfmu wrapper ---------------------

    def get_real(self, vrs: List[int]) -> List[float]:
        if self.stale and self.LAZY:
            self.refresh()
        v = self.v
        return [v[i] for i in vrs]

    def set_real(self, vrs: List[int], values: List[float]) -> None:
        if not self._settable_frozen.issuperset(vrs):
            bad = [i for i in vrs if i not in self._settable_frozen][0]
            self.log(self._not_settable(bad), Fmi2Status.error)
            return
        v = self.v
        for i, x in zip(vrs, values):
            v[i] = x
        self.stale = True

    def set_integer(self, vrs: List[int], values: List[int]) -> None:
        if self._others_settable(vrs, Integer):
            super().set_integer(vrs, values)
            self.stale = True

    def set_string(self, vrs: List[int], values: List[str]) -> None:
        if self._others_settable(vrs, String):
            super().set_string(vrs, values)
            self.stale = True

    def _others_settable(self, vrs: List[int], kind: type) -> bool:
        for vr in vrs:
            if self.initialized or not isinstance(self.vars.get(vr), kind):
                self.log(self._not_settable(vr), Fmi2Status.error)
                return False
        return True

    def _not_settable(self, vr: int) -> str:
        """Why the variable ``vr`` cannot be set now (the call is ignored)."""
        where = f"{self.modelName} '{self.instance_name}'"
        if vr not in self.vars:
            return (f"{where}: no variable with value reference {vr} "
                    f"(0..{len(self.vars) - 1}); the values were not set")
        var = self.vars[vr]
        if var.causality == Fmi2Causality.parameter and self.initialized:
            return (f"{where}: parameter {var.name!r} is fixed after initialization; "
                    f"set it before exitInitializationMode (the values were not set)")
        return (f"{where}: variable {var.name!r} (value reference {vr}) cannot be set "
                f"here (only inputs and, before initialization, parameters and initial "
                f"states); the values were not set")

    def setup_experiment(self, start_time: float, stop_time: Optional[float] = None,
                         tolerance: Optional[float] = None) -> None:
        self.time = float(start_time)

    def exit_initialization_mode(self) -> None:
        try:
            self.initialize()
        except ValueError as exc:  # ParameterError and the integrator's ValueError
            self.fail(f"invalid parameter: {exc}; set a valid value and instantiate again")
            return
        self.initialized = True
        self.stale = True
        self._settable_frozen = frozenset(self._inputs)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.error is not None:
            self.log(f"{self.modelName} '{self.instance_name}' cannot step: {self.error}",
                     Fmi2Status.error)
            return False
        if self.stale and self.LAZY:
            self.refresh()
        self.time = current_time
        ok = self.step(current_time, step_size)
        if ok:
            self.time = current_time + step_size
            self.stale = True
        return ok

    def refresh(self) -> None:
        """Compute the LAZY outputs; before initialization with the parameter
        sets built from the current values (an invalid value is reported by
        ``exitInitializationMode``, the outputs then stay as they are)."""
        if not self.initialized:
            try:
                self.initialize()
            except ValueError:
                return
        self.outputs()
        self.stale = False

    def outputs(self) -> None:
        """Compute the outputs of a ``LAZY`` slave from ``self.v`` and ``self.time``."""

    def initialize(self) -> None:
        """Build the parameter sets from the parameter values (raises
        ``ValueError`` naming the parameter and its value)."""
        raise NotImplementedError

    def step(self, t: float, h: float) -> bool:
        """Advance over ``[t, t + h]``; ``False`` (after :meth:`refuse`) on error."""
        raise NotImplementedError

    # -- errors ---------------------------------------------------------------

    def fail(self, message: str) -> None:
        """Log ``message`` as an error and refuse every later step."""
        self.error = message
        self.log(f"{self.modelName} '{self.instance_name}': {message}", Fmi2Status.error)

    def refuse(self, message: str) -> bool:
        """Log ``message`` as an error of this step; returns ``False`` for ``do_step``."""
        self.log(f"{self.modelName} '{self.instance_name}' at t = {self.time:.9g} s: {message}",
                 Fmi2Status.error)
        return False

    def first_non_finite(self, sl: slice) -> Optional[str]:
        """``"name = value"`` of the first non-finite entry of ``self.v[sl]``, or None."""
        block = self.v[sl]
        if np.isfinite(block).all():
            return None
        i = int(np.flatnonzero(~np.isfinite(block))[0])
        vr = sl.start + i
        return f"{self.vars[vr].name} = {block[i]}"

    def check_inputs(self, *blocks: slice) -> Optional[str]:
        """An error message naming the first non-finite input, or None."""
        for sl in blocks:
            bad = self.first_non_finite(sl)
            if bad is not None:
                return (f"input {bad} is not finite; the step is refused "
                        f"(set a finite value and step again)")
        return None

    # -- state ------------------------------------------------------------------

    def _get_fmu_state(self) -> Dict[str, Any]:
        state: Dict[str, Any] = {"v": self.v.tolist(), "others": dict(self._others),
                                 "time": self.time, "error": self.error,
                                 "initialized": self.initialized, "stale": self.stale}
        for name in self.STATE:
            x = getattr(self, name)
            state[name] = x.tolist() if isinstance(x, np.ndarray) else x
        return state

    def _set_fmu_state(self, state: Dict[str, Any]) -> None:
        self.v[:] = state["v"]
        self._others.update({int(k): x for k, x in state["others"].items()})
        self.time = state["time"]
        self.error = state["error"]
        self.initialized = state["initialized"]
        for name in self.STATE:
            cur = getattr(self, name)
            if isinstance(cur, np.ndarray):
                cur[...] = state[name]
            else:
                setattr(self, name, state[name])
        self.stale = state["stale"]

    @staticmethod
    def _fmu_state_to_bytes(state: Dict[str, Any]) -> bytes:
        # JSON, not pickle: a host may hand back any bytes; float repr round-trips exactly
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> Dict[str, Any]:
        return json.loads(state.decode("utf-8"))
