"""Base class of the project's FMUs: ports as a flat value store, fast access.

pythonfmu's default ``get_real``/``set_real`` call one Python getter or setter
per variable.  Here every Real variable owns one slot of a numpy array
``self.v`` indexed by its value reference; a vector port (``tau[1..6]``) is
registered contiguously and used by the kernels as a view of that array, so
``set_real``/``get_real`` are a loop over the value references and no copy
is made between the FMI side and the physics.

Errors follow what the pythonfmu wrapper can report: a Python exception
becomes ``fmi2Fatal`` and the wrapper then releases the instance's objects
while still holding them (a crash later, often at exit).  So no exception
leaves an entry point: invalid parameters, unknown value references and
non-finite inputs are *logged* with ``fmi2Error`` status and refused (a
refused step leaves the state as it was before the step), an unexpected
exception is logged with category ``internal`` (the instance then goes to
the error state) and a ``KeyboardInterrupt`` with category ``interrupt``
(the host gets it back when the call returns).  The build's status shim
(``fmus/shim/``, ``log.c``) turns an ``fmi2Error`` log into the
``fmi2Error`` return status of the call that logged it and checks the FMI
call sequence before a call gets here.

The shim also serves the hot calls without Python (``fmus/fastpath.py``):
``self.v``, the time and the flags (``self.ctx``) and the input and output
derivatives (``self.din``, ``self.dout``) are arrays it reads and writes in
place, and each slave names compiled kernels for its step and its outputs
(:meth:`PortSlave.fast_kernels`).  This class stays the reference: every call
the shim does not serve, and every call a kernel declines, comes here and
sees the same arrays.

Model exchange.  A slave with continuous states (:meth:`PortSlave.continuous_states`)
declares, after its other variables, the derivative ``der(x)`` of each state
``x`` (a local Real): the states are a contiguous block of ``v`` and so are
their derivatives.  The shim's model-exchange calls (``fmus/shim/me.c``) set
the time and the states in ``ctx`` and ``v`` and take the derivatives from
the compiled right-hand side the steppers integrate
(:func:`plant.ckernels.state_derivatives`); where that kernel is off or
declines, from ``fmi2GetReal`` of the ``der(x)`` variables, which this class
computes on every read with the same right-hand side (:meth:`PortSlave.rhs`).

Input derivatives (``fmi2SetRealInputDerivatives``, written by the shim into
``din[k-1, vr]``) hold for the next step only: a step that succeeds clears
them, so an input whose derivatives are not set again is held.  Output
derivatives (``fmi2GetRealOutputDerivatives``) are computed on demand from
the current state and inputs (:meth:`PortSlave.output_derivatives`).
"""
from __future__ import annotations

import ctypes
import json
from typing import Any, Dict, List, NamedTuple, Optional

import numpy as np
from numpy.typing import NDArray
from pythonfmu import (Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer,
                       Real, String)
from pythonfmu.enums import Fmi2Status

from fmus import fastpath
from fmus.fastpath import (BOOLEAN, DER_IN, DER_OUT, DSTALE, ENABLED, INTEGER, MAX_ORDER, ORDER,
                           REAL, SETTABLE, STRING)
from plant import ckernels
from plant.jit import kernel_notes

Vec = NDArray[np.float64]

PARAMETER, INPUT, OUTPUT, LOCAL = "parameter", "input", "output", "local"
#: log categories the status shim acts on (it forwards them as logStatusError)
INTERNAL, INTERRUPT = "internal", "interrupt"
#: the keys of a state saved by ``fmi2GetFMUstate`` besides ``STATE``
STATE_KEYS = ("v", "others", "time", "error", "initialized", "stale", "din")


class ArrayPort(NamedTuple):
    """A port whose elements are registered one by one (FMI 2.0 ``tau[1]``
    ... ``tau[6]``, ``M[1,1]`` ... ``M[6,6]``) and that FMI 3.0 declares as
    one array variable: its first value reference, its shape (row-major, as
    the elements are registered), its description without the element
    labels, and those labels (or None)."""

    first: int
    shape: tuple[int, ...]
    description: str
    labels: Optional[List[str]]

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


_CAUSALITY = {
    PARAMETER: Fmi2Causality.parameter,
    INPUT: Fmi2Causality.input,
    OUTPUT: Fmi2Causality.output,
    LOCAL: Fmi2Causality.local,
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
    of ``t_k`` are set.  One whose outputs do not depend on time also sets
    ``HOLD = True``: a step does not recompute them.

    Metadata for the build (units, dependencies) is kept in :attr:`units`
    and :attr:`depends_on`.
    """

    #: names of attributes (numpy arrays restored in place, or plain values)
    #: that, with ``self.v`` and the Integer/String parameters, are the whole
    #: internal state saved by ``fmi2GetFMUstate``.
    STATE: tuple[str, ...] = ()
    #: numpy arrays that :meth:`step` advances in place: copied before each
    #: step and put back when the step is refused
    RESTORE: tuple[str, ...] = ()
    LAZY = False
    #: a ``LAZY`` slave whose outputs do not depend on time (a sampled
    #: component): a step leaves them as they are, held until an input is
    #: set, as a sampled controller holds ``cmd_k`` for the coming step
    HOLD = False
    #: the highest order of input derivatives the slave interpolates (0: none;
    #: FMI 2.0 ``canInterpolateInputs``), and of the output derivatives it
    #: serves (``maxOutputDerivativeOrder``)
    INPUT_DERIVATIVES = 0
    OUTPUT_DERIVATIVES = 0
    #: model exchange: the system whose right-hand side the state
    #: derivatives are (:data:`plant.stepping.PLANT` or ``ACTUATOR``, the
    #: ``system`` of :func:`plant.ckernels.state_derivatives`); None for a
    #: slave without continuous states
    SYSTEM: Optional[int] = None

    def __init__(self, **kwargs: Any) -> None:
        self.ctx = np.zeros(fastpath.N_CTX)  # time and flags, shared with the shim
        super().__init__(**kwargs)
        self._start: Dict[int, float] = {}
        self._settable: set[int] = set()  # before initialization
        self._inputs: set[int] = set()  # settable after initialization
        self._others: Dict[int, Any] = {}  # Integer and String values by value reference
        self.units: Dict[str, str] = {}
        self.depends_on: Dict[str, List[str]] = {}
        self.limits: Dict[str, tuple[Optional[float], Optional[float]]] = {}
        self.vr: Dict[str, int] = {}
        self.arrays: Dict[str, ArrayPort] = {}  # the ports FMI 3.0 declares as arrays
        self.derivative_outputs: List[int] = []  # value references
        #: model exchange: the states' and their derivatives' slices of ``v``
        self.states = self.state_derivatives = slice(0, 0)
        self.derivative_of: Dict[str, str] = {}  # "der(x)" -> "x", for the build
        self.nominals: Dict[str, float] = {}  # of the states, by name
        self._nominal = np.zeros(0)
        self._fast: Optional[fastpath.FastTable] = None
        self._announced = False
        self.time = 0.0
        self.initialized = False
        self.stale = True  # LAZY outputs not computed from the current values
        self.error: Optional[str] = None  # why the instance refuses to step
        self._log_kernel_notes()

    @property
    def time(self) -> float:
        return float(self.ctx[fastpath.TIME])

    @time.setter
    def time(self, t: float) -> None:
        self.ctx[fastpath.TIME] = t

    @property
    def stale(self) -> bool:
        """Whether the LAZY outputs (and the output derivatives) are not computed
        from the current values."""
        return bool(self.ctx[fastpath.STALE] != 0.0)

    @stale.setter
    def stale(self, value: bool) -> None:
        self.ctx[fastpath.STALE] = 1.0 if value else 0.0
        if value:
            self.ctx[DSTALE] = 1.0

    # -- registration -------------------------------------------------------

    def real(self, name: str, causality: str, unit: str = "", description: str = "",
             start: float = 0.0, initial: Optional[str] = None, min: Optional[float] = None,
             max: Optional[float] = None) -> int:
        """Register the Real variable ``name``; returns its value reference.
        ``min``/``max`` are the limits the modelDescription declares (the
        parameter sets check them again at initialization)."""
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
        if min is not None or max is not None:
            self.limits[name] = (min, max)
        self.vr[name] = vr
        return vr

    def reals(self, name: str, n: int, causality: str, unit: str | List[str] = "",
              description: str = "", start: Any = 0.0, initial: Optional[str] = None,
              labels: Optional[List[str]] = None, min: Optional[float] = None,
              max: Optional[float] = None) -> slice:
        """Register ``name[1]..name[n]`` contiguously; returns their slice of ``self.v``."""
        starts = np.broadcast_to(np.asarray(start, dtype=float), (n,))
        units = [unit] * n if isinstance(unit, str) else list(unit)
        first = len(self.vars)
        for i in range(n):
            label = f" ({labels[i]})" if labels else ""
            self.real(f"{name}[{i + 1}]", causality, units[i], f"{description}{label}",
                      float(starts[i]), initial, min, max)
        self.array(name, first, (n,), description, labels)
        return slice(first, first + n)

    def array(self, name: str, first: int, shape: tuple[int, ...], description: str,
              labels: Optional[List[str]] = None) -> None:
        """Declare the Real variables registered from ``first`` on, in
        row-major order, as the FMI 3.0 array ``name`` of ``shape``."""
        self.arrays[name] = ArrayPort(first, tuple(shape), description, labels)

    def integer(self, name: str, start: int, description: str, min: Optional[int] = None,
                max: Optional[int] = None) -> int:
        """Register a fixed Integer parameter."""
        if min is not None or max is not None:
            self.limits[name] = (min, max)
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

    def continuous_states(self, states: slice, units: List[str],
                          nominal: float | List[float]) -> slice:
        """Declare ``v[states]`` (registered already, contiguous) the
        continuous states of model exchange, with their ``nominal`` values,
        and register their derivatives ``der(x)`` (local Reals of ``units``)
        after them; returns the derivatives' slice of ``v``.  Their values
        are :meth:`rhs` of the current time, states and inputs."""
        n = states.stop - states.start
        nominals = np.broadcast_to(np.asarray(nominal, dtype=float), (n,))
        first = len(self.vars)
        for k, vr in enumerate(range(states.start, states.stop)):
            name = self.vars[vr].name
            self.real(f"der({name})", LOCAL, units[k], f"time derivative of {name}")
            self.derivative_of[f"der({name})"] = name
            self.nominals[name] = float(nominals[k])
        for name, port in list(self.arrays.items()):  # der(r) beside r in FMI 3.0
            if states.start <= port.first and port.first + port.size <= states.stop:
                self.array(f"der({name})", first + port.first - states.start, port.shape,
                           f"time derivative of {name}")
        self.states, self.state_derivatives = states, slice(first, first + n)
        self._nominal = np.array(nominals, dtype=float)
        return self.state_derivatives

    def ports_done(self) -> None:
        """Allocate the value store once every variable is registered."""
        self.v = np.zeros(len(self.vars))
        for vr, s in self._start.items():
            self.v[vr] = s
        self._settable_frozen = frozenset(self._settable)
        self._kinds = {vr: type(var) for vr, var in self.vars.items()}
        self._reals = frozenset(vr for vr, kind in self._kinds.items() if kind is Real)
        self._backups: Optional[list[tuple[Vec, Vec]]] = None
        self._parameters = np.array(sorted(vr for vr in self._reals if
                                           self.vars[vr].causality == Fmi2Causality.parameter),
                                    dtype=np.intp)
        self._built_from: Optional[tuple[Vec, Dict[int, Any]]] = None
        n = len(self.vars)
        self.din = np.zeros((MAX_ORDER, n))
        self.dout = np.zeros((MAX_ORDER, n))
        self._flags = np.zeros(n, dtype=np.uint8)
        computed = set(range(self.state_derivatives.start, self.state_derivatives.stop))
        for vr in self._reals - computed:  # der(x) is computed on read, by the slave
            self._flags[vr] |= REAL
        for vr in self._inputs:
            self._flags[vr] |= SETTABLE | (DER_IN if self.INPUT_DERIVATIVES else 0)
        for vr in self.derivative_outputs:
            self._flags[vr] |= DER_OUT
        for vr, kind in self._kinds.items():
            self._flags[vr] |= {Integer: INTEGER, String: STRING, Boolean: BOOLEAN}.get(kind, 0)
        self._sizes = np.ones(n, dtype=np.uint32)  # a scalar is a port of one element
        for port in self.arrays.values():
            self._sizes[port.first:port.first + port.size] = 0
            self._sizes[port.first] = port.size
        f = fastpath.FastTable()
        f.version, f.n = fastpath.VERSION, n
        f.v, f.ctx, f.flags = self.v.ctypes.data, self.ctx.ctypes.data, self._flags.ctypes.data
        f.din, f.dout = self.din.ctypes.data, self.dout.ctypes.data
        f.sizes = self._sizes.ctypes.data
        f.lazy = (fastpath.LAZY_HOLD if self.HOLD else fastpath.LAZY_READ) if self.LAZY else 0
        f.in_order, f.out_order = self.INPUT_DERIVATIVES, self.OUTPUT_DERIVATIVES
        f.nx = self.states.stop - self.states.start
        f.x0, f.dx0 = self.states.start, self.state_derivatives.start
        f.nominal = self._nominal.ctypes.data
        self._fast = f
        self._fast_keep: Any = None
        self._announce()

    def _log_kernel_notes(self) -> None:
        """Log (once a process) why shipped kernels were not used
        (``plant.native``, ``plant.jit``), with status OK: the call's result
        is right (compiling only costs time), and a strict host (fmusim) ends
        the run on a call that returns a warning."""
        for note in kernel_notes():
            self.log(f"{self.modelName} '{self.instance_name}': {note}", Fmi2Status.ok,
                     "logStatusWarning")

    def _announce(self) -> None:
        """Hand the shim the address of the fast table (a log message of
        category ``fastpath``, which the shim keeps to itself)."""
        if self._fast is not None:
            self._announced = True
            self.log(f"{ctypes.addressof(self._fast):x}", Fmi2Status.ok, "fastpath")

    def _fast_update(self) -> None:
        """Point the fast table at the kernels of the parameter sets just
        built, and allow the shim to serve calls when the instance is
        initialized and not in error."""
        f = self._fast
        if f is None:
            return
        kernels = self.fast_kernels() if fastpath.enabled() else None
        if kernels is None:
            f.step = f.refresh = f.derivatives = f.rhs = f.table = 0
            self._fast_keep = None
        else:
            step, refresh, derivatives, table = kernels
            rhs = self._rhs_section(table)
            array = table.array()
            f.step, f.refresh = fastpath.address(step), fastpath.address(refresh)
            f.derivatives, f.rhs = fastpath.address(derivatives), fastpath.address(rhs)
            f.table = array.ctypes.data
            self._fast_keep = table  # the arrays stay alive while the shim may use them
        self._sync_fast()

    def _sync_fast(self) -> None:
        """The shim may serve get/set/step only while this holds."""
        on = self.initialized and self.error is None and fastpath.enabled()
        self.ctx[ENABLED] = 1.0 if on else 0.0

    def fast_kernels(self) -> Optional[tuple[Any, Any, Any, "fastpath.Table"]]:
        """``(step, refresh, derivatives, table)``: the compiled kernels (see
        ``fmus/fastpath.py``; None for a call that goes through Python) and
        their argument table, built after :meth:`initialize`; None keeps
        every call in Python."""
        return None

    def _rhs_section(self, table: "fastpath.Table") -> Any:
        """The state-derivatives kernel with its section written into
        ``table`` (:func:`plant.ckernels.state_derivatives`: ``[system, y,
        u, p, der(y)]``, the arrays :meth:`rhs` uses), or None."""
        if self.SYSTEM is None or ckernels.state_derivatives is None:
            return None
        table.section(fastpath.RHS).int(self.SYSTEM).vec(self.y).vec(self.u).vec(self.p)
        table.vec(self.v[self.state_derivatives])
        return ckernels.state_derivatives

    def rhs(self) -> None:
        """``der(x)`` into ``v``: the right-hand side the slave's stepper
        integrates, at the current time, states and inputs (model exchange)."""
        raise NotImplementedError

    def _compute_state_derivatives(self) -> None:
        """``der(x)`` for a read of them; before initialization with the
        parameter sets built from the current values.  A non-finite state or
        input, or parameters that do not build, are logged as an error and
        leave the values as they were."""
        where = (f"fmi2GetReal of the state derivatives: {self.modelName} "
                 f"'{self.instance_name}' at t = {self.time:.9g} s")
        if self.error is not None:
            self.log(f"{where}: {self.error}", Fmi2Status.error)
            return
        if not self.initialized:
            try:
                self.initialize()
            except ValueError as exc:
                self.log(f"{where}: invalid parameter: {exc}; nothing was computed",
                         Fmi2Status.error)
                return
        why = self._not_finite()
        if why is not None:
            self.log(f"{where}: {why}; the derivatives were not computed (set finite states "
                     f"and inputs)", Fmi2Status.error)
            return
        if not self._native(fastpath.RHS):
            self.rhs()

    def _not_finite(self) -> Optional[str]:
        """The first non-finite state or input :meth:`rhs` reads, or None."""
        bad = self.first_non_finite(self.states)
        if bad is not None:
            return f"state {bad} is not finite"
        for block in self.input_blocks():
            bad = self.first_non_finite(block)
            if bad is not None:
                return f"input {bad} is not finite"
        return None

    def input_blocks(self) -> tuple[slice, ...]:
        """The slices of ``v`` of the inputs :meth:`rhs` reads."""
        return ()

    def output_derivatives(self) -> None:
        """Fill ``self.dout[k-1, vr]`` for the outputs of
        :attr:`derivative_outputs` and ``k = 1..OUTPUT_DERIVATIVES`` from the
        current state and inputs."""

    def clear_input_derivatives(self) -> None:
        """After a step: the input derivatives set before it are used up."""
        order = int(self.ctx[ORDER])
        if order:
            self.din[:order] = 0.0
            self.ctx[ORDER] = 0.0

    @property
    def input_order(self) -> int:
        """The highest input-derivative order set for the coming step."""
        return int(self.ctx[ORDER])

    def value(self, name: str) -> Any:
        """The current value of the variable ``name`` (any type)."""
        vr = self.vr[name]
        return self._others[vr] if vr in self._others else float(self.v[vr])

    # -- FMI entry points called by the pythonfmu wrapper ---------------------
    # Each catches every exception (see the module docstring): the wrapper
    # must only ever see a normal return.

    def get_real(self, vrs: List[int]) -> List[float]:
        try:
            if not self._announced:
                self._announce()
            if not self._reals.issuperset(vrs):
                return self._refuse_get("fmi2GetReal", vrs, Real, float("nan"))
            if self.stale and self.LAZY:
                self.refresh()
            if self.ctx[DSTALE] and self.OUTPUT_DERIVATIVES and self.initialized:
                if not self._native(fastpath.DERIVATIVES):
                    self.output_derivatives()
                self.ctx[DSTALE] = 0.0
            d = self.state_derivatives
            if d.stop > d.start and any(d.start <= vr < d.stop for vr in vrs):
                self._compute_state_derivatives()
            v = self.v
            return [v[i] for i in vrs]
        except BaseException as exc:  # noqa: BLE001 - see above
            return self.caught("fmi2GetReal", exc, [float("nan")] * len(vrs))

    def get_integer(self, vrs: List[int]) -> List[int]:
        return self._get_other("fmi2GetInteger", vrs, Integer, 0)

    def get_boolean(self, vrs: List[int]) -> List[bool]:
        return self._get_other("fmi2GetBoolean", vrs, Boolean, False)

    def get_string(self, vrs: List[int]) -> List[str]:
        return self._get_other("fmi2GetString", vrs, String, "")

    def _get_other(self, call: str, vrs: List[int], kind: type, default: Any) -> List[Any]:
        try:
            if any(self._kinds.get(vr) is not kind for vr in vrs):
                return self._refuse_get(call, vrs, kind, default)
            return [self._others[vr] for vr in vrs]
        except BaseException as exc:  # noqa: BLE001
            return self.caught(call, exc, [default] * len(vrs))

    def _refuse_get(self, call: str, vrs: List[int], kind: type, default: Any) -> List[Any]:
        bad = next(vr for vr in vrs if self._kinds.get(vr) is not kind)
        what = (f"is {self.vars[bad].name!r}, a {self._kinds[bad].__name__}"
                if bad in self.vars else f"is not a variable (0..{len(self.vars) - 1})")
        self.log(f"{call}: {self.modelName} '{self.instance_name}': value reference {bad} "
                 f"{what}, not a {kind.__name__}; no value was read", Fmi2Status.error)
        return [default] * len(vrs)

    def set_real(self, vrs: List[int], values: List[float]) -> None:
        try:
            if not self._settable_frozen.issuperset(vrs):
                bad = [i for i in vrs if i not in self._settable_frozen][0]
                self.log(self._not_settable("fmi2SetReal", bad), Fmi2Status.error)
                return
            v = self.v
            for i, x in zip(vrs, values):
                v[i] = x
            self.stale = True
        except BaseException as exc:  # noqa: BLE001
            self.caught("fmi2SetReal", exc, None)

    def set_integer(self, vrs: List[int], values: List[int]) -> None:
        self._set_other("fmi2SetInteger", vrs, values, Integer)

    def set_boolean(self, vrs: List[int], values: List[bool]) -> None:
        self._set_other("fmi2SetBoolean", vrs, values, Boolean)

    def set_string(self, vrs: List[int], values: List[str]) -> None:
        self._set_other("fmi2SetString", vrs, values, String)

    def _set_other(self, call: str, vrs: List[int], values: List[Any], kind: type) -> None:
        try:
            for vr in vrs:
                if self.initialized or self._kinds.get(vr) is not kind:
                    self.log(self._not_settable(call, vr), Fmi2Status.error)
                    return
            for vr, x in zip(vrs, values):
                self.vars[vr].setter(x)
            self.stale = True
        except BaseException as exc:  # noqa: BLE001
            self.caught(call, exc, None)

    def _not_settable(self, call: str, vr: int) -> str:
        """Why the variable ``vr`` cannot be set now (the call is ignored)."""
        where = f"{call}: {self.modelName} '{self.instance_name}'"
        if vr not in self.vars:
            return (f"{where}: no variable with value reference {vr} "
                    f"(0..{len(self.vars) - 1}); the values were not set")
        var = self.vars[vr]
        kind = self._kinds[vr].__name__
        if call != f"fmi2Set{kind}":
            return (f"{where}: variable {var.name!r} (value reference {vr}) is a {kind}; "
                    f"set it with fmi2Set{kind} (the values were not set)")
        if var.causality == Fmi2Causality.parameter and self.initialized:
            return (f"{where}: parameter {var.name!r} is fixed after initialization; "
                    f"set it before exitInitializationMode (the values were not set)")
        return (f"{where}: variable {var.name!r} (value reference {vr}) cannot be set "
                f"here (only inputs and, before initialization, parameters and initial "
                f"states); the values were not set")

    def setup_experiment(self, start_time: float, stop_time: Optional[float] = None,
                         tolerance: Optional[float] = None) -> None:
        try:
            self.time = float(start_time)
        except BaseException as exc:  # noqa: BLE001
            self.caught("fmi2SetupExperiment", exc, None)

    def enter_initialization_mode(self) -> None:
        pass

    def exit_initialization_mode(self) -> None:
        try:
            try:
                self._build()
            except ValueError as exc:  # ParameterError and the integrator's ValueError
                self.fail("fmi2ExitInitializationMode", f"invalid parameter: {exc}; set a valid "
                          f"value (after fmi2Reset) and initialize again")
                return
            self.initialized = True
            self.stale = True
            self._settable_frozen = frozenset(self._inputs)
            self._sync_fast()
            self._log_kernel_notes()
        except BaseException as exc:  # noqa: BLE001
            self.caught("fmi2ExitInitializationMode", exc, None)

    def terminate(self) -> None:
        pass

    def do_step(self, current_time: float, step_size: float) -> bool:
        saved = False
        try:
            if self.error is not None:
                self.log(f"fmi2DoStep: {self.modelName} '{self.instance_name}' cannot step: "
                         f"{self.error}", Fmi2Status.error)
                return False
            if self.stale and self.LAZY:
                self.refresh()
            saved = self._save()
            self.time = current_time
            ok = self.step(current_time, step_size)
            if ok:
                self.time = current_time + step_size
                if self.HOLD:
                    self.ctx[DSTALE] = 1.0
                else:
                    self.stale = True
                self.clear_input_derivatives()
            elif saved:
                self._restore()
            return ok
        except BaseException as exc:  # noqa: BLE001
            if saved:
                self._restore()
            self.time = current_time
            return self.caught("fmi2DoStep", exc, False)

    def _build(self) -> None:
        """:meth:`initialize`, remembering the parameter values it used."""
        self.initialize()
        self._built_from = (self.v[self._parameters].copy(), dict(self._others))
        self._fast_update()

    def _built_for_current_parameters(self) -> bool:
        """Whether the parameter sets were built from the current values (after
        a state of another instance was restored they may not be)."""
        if self._built_from is None:
            return False
        values, others = self._built_from
        return np.array_equal(values, self.v[self._parameters]) and others == self._others

    def _save(self) -> bool:
        """Copy the arrays of ``RESTORE``; False if there are none."""
        if not self.RESTORE:
            return False
        if self._backups is None:
            self._backups = [(a, a.copy()) for a in (getattr(self, n) for n in self.RESTORE)]
        for a, b in self._backups:
            np.copyto(b, a)
        return True

    def _restore(self) -> None:
        for a, b in self._backups or ():
            np.copyto(a, b)

    def refresh(self) -> None:
        """Compute the LAZY outputs; before initialization with the parameter
        sets built from the current values (an invalid value is reported by
        ``exitInitializationMode``, the outputs then stay as they are)."""
        if not self.initialized:
            try:
                self.initialize()
            except ValueError:
                return
        if not self._native(fastpath.REFRESH):
            self.outputs()
        self.stale = False

    def _native(self, section: int) -> bool:
        """What the native library's kernel of ``section`` (``REFRESH``: the
        outputs; ``DERIVATIVES``: the output derivatives; ``RHS``: the state
        derivatives) computes, with this slave's
        arrays as they stand: the call the shim makes once the instance is
        initialized (and, for the state derivatives, for model exchange);
        False (nothing done) where that kernel is not native or declines.
        Its machine code is that of the compiled functions :meth:`outputs`
        :meth:`output_derivatives` and :meth:`rhs` call, so the values are
        the same bit for bit; those would import numba for the reads the
        shim leaves to Python (initialization, ``der(...)`` by
        ``fmi2GetReal``)."""
        kernels = self.fast_kernels() if fastpath.enabled() else None
        if kernels is None:
            return False
        table = kernels[3]
        kernel = (kernels[1] if section == fastpath.REFRESH else
                  kernels[2] if section == fastpath.DERIVATIVES else self._rhs_section(table))
        if not isinstance(kernel, ckernels.NativeKernel):
            return False
        return fastpath.KERNEL(kernel.address)(self.time, 0.0, table.array().ctypes.data) == 0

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

    def fail(self, call: str, message: str) -> None:
        """Log ``message`` as an error of ``call`` and refuse every later step."""
        self.error = message
        self._sync_fast()
        self.log(f"{call}: {self.modelName} '{self.instance_name}': {message}", Fmi2Status.error)

    def refuse(self, message: str) -> bool:
        """Log ``message`` as an error of this step; returns ``False`` for ``do_step``
        (which then puts back the state of before the step)."""
        self.log(f"fmi2DoStep: {self.modelName} '{self.instance_name}' at t = {self.time:.9g} s: "
                 f"{message}", Fmi2Status.error)
        return False

    def caught(self, call: str, exc: BaseException, result: Any) -> Any:
        """Log an exception that reached the entry point ``call``; returns
        ``result`` for the wrapper.  An interrupt goes back to the host (the
        shim re-raises it there); anything else is an internal error that
        leaves the instance in the error state."""
        where = f"{call}: {self.modelName} '{self.instance_name}' at t = {self.time:.9g} s"
        if isinstance(exc, KeyboardInterrupt):
            self.log(f"{where}: interrupted; the call was abandoned (a step is not taken)",
                     Fmi2Status.error, INTERRUPT)
        else:
            self.ctx[ENABLED] = 0.0  # the shim puts the instance in the error state
            self.log(f"{where}: internal error ({type(exc).__name__}: {exc}); the instance is "
                     f"now in the error state: restore a saved state (fmi2SetFMUstate), reset "
                     f"or free it, and report the error with this message",
                     Fmi2Status.error, INTERNAL)
        return result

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

    def _get_fmu_state(self) -> Optional[Dict[str, Any]]:
        try:
            state: Dict[str, Any] = {"v": self.v.tolist(), "others": dict(self._others),
                                     "time": self.time, "error": self.error,
                                     "initialized": self.initialized, "stale": self.stale,
                                     "din": self.din.tolist(), "order": self.input_order}
            for name in self.STATE:
                x = getattr(self, name)
                state[name] = x.tolist() if isinstance(x, np.ndarray) else x
            return state
        except BaseException as exc:  # noqa: BLE001
            return self.caught("fmi2GetFMUstate", exc, None)

    def _set_fmu_state(self, state: Any) -> None:
        try:
            why = self._not_a_state(state)
            if why is not None:
                self.log(f"fmi2SetFMUstate: {self.modelName} '{self.instance_name}': {why}; "
                         f"nothing was changed", Fmi2Status.error)
                return
            self.v[:] = state["v"]
            self._others.update({int(k): x for k, x in state["others"].items()})
            self.time = state["time"]
            self.error = state["error"]
            self.initialized = state["initialized"]
            self._settable_frozen = frozenset(self._inputs if self.initialized
                                              else self._settable)
            for name in self.STATE:
                cur = getattr(self, name)
                if isinstance(cur, np.ndarray):
                    cur[...] = state[name]
                else:
                    setattr(self, name, state[name])
            self.din[...] = state["din"]
            self.ctx[ORDER] = state.get("order", 0)
            self.stale = state["stale"]
            self.ctx[DSTALE] = 1.0
            if self.initialized and not self._built_for_current_parameters():
                self._build()
            self._sync_fast()
        except BaseException as exc:  # noqa: BLE001
            self.caught("fmi2SetFMUstate", exc, None)

    def _not_a_state(self, state: Any) -> Optional[str]:
        """Why ``state`` is not a state of this FMU (None if it is one)."""
        if not isinstance(state, dict):
            return "the state is not one saved by this FMU"
        if "invalid" in state:
            return state["invalid"]
        missing = [k for k in STATE_KEYS + self.STATE if k not in state]
        if missing:
            return f"the state has no {', '.join(missing)}: it is not one saved by {self.modelName}"
        if len(state["v"]) != len(self.v):
            return (f"the state has {len(state['v'])} values, {self.modelName} has "
                    f"{len(self.v)}: it is the state of another FMU")
        if np.shape(state["din"]) != self.din.shape:
            return f"the state's input derivatives have shape {np.shape(state['din'])}"
        for name in self.STATE:
            cur = getattr(self, name)
            if isinstance(cur, np.ndarray) and np.shape(state[name]) != cur.shape:
                return f"the state's {name} has shape {np.shape(state[name])}, not {cur.shape}"
        return None

    @staticmethod
    def _fmu_state_to_bytes(state: Dict[str, Any]) -> bytes:
        # JSON, not pickle: a host may hand back any bytes; float repr round-trips exactly
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> Dict[str, Any]:
        try:
            loaded = json.loads(state.decode("utf-8"))
        except BaseException as exc:  # noqa: BLE001 - see "FMI entry points"
            return {"invalid": f"the serialized state is not readable ({type(exc).__name__})"}
        return loaded if isinstance(loaded, dict) else {"invalid": "the state is not a mapping"}
