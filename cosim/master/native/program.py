"""The program of a macro step as a flat op program, run by the compiled loop.

:class:`NativeLoop` reads the actions the algorithm lists for each phase
of the period ``lcm(rates)`` (:meth:`~cosim.master.algorithm.Algorithm.actions`,
the same list the Python loop runs) and writes them as the ops of
``loop.c``: seven ints each, the kind first; connections and events are copies
and assignments between offsets of the system's value array, FMI calls name
a function pointer (from the component's public function table,
:meth:`~cosim.fmi.Component.function_table`), an instance, a range of value
references and where the values are.  An FMI 3.0 component's values move in
the calls its Python side makes (:meth:`~cosim.fmi.Component.float64_transfers`),
each with its own nValues: whole arrays in order straight from the value
array, a part of an array or values out of order copied element by element
through the array the Python side keeps for them.  So the
FMUs see the same calls in the same order with the same values as from the
Python loop, without the interpreter between them.

A derivative link served by its source (:class:`~cosim.master.derivatives.
DerivativeLink`, mode ``fmu``) is the ops of its calls: the source's output
derivatives into the link's buffer, the re-centring on the target's step
start with its ``fmi2SetReal`` (when the source's outputs belong to another
time), the target's input derivatives; the ops point at the link's own
arrays of value references, orders and derivatives (the table ``arrays``).
Derivatives extrapolated from past samples run in the Python loop.
"""
from __future__ import annotations

import ctypes
from typing import Any, NamedTuple, Protocol, Sequence

import numpy as np

from plant.env import flag

from ...fmi import Component, ComponentError, FunctionTable
from ...fmi.events import TerminationRequested
from ...system.settings import Settings
from ..algorithm import Action, Algorithm, Op
from ..derivatives import DerivativeLink
from ..observers import Observer
from ..slot import CALLED, Slot
from . import build
from .build import ENV
from .me import MEStepper

OP_WIDTH = 7
(COPY, SET_VALUE, ADD_VALUE, FMI2_SET_REAL, FMI2_GET_REAL, FMI2_DO_STEP,
 FMI3_SET_FLOAT64, FMI3_GET_FLOAT64, FMI3_DO_STEP, SHIFT, FMI2_GET_DERIVATIVES,
 FMI3_GET_DERIVATIVES, LINK_SET_REAL, FMI2_SET_DERIVATIVES, STAGE, UNSTAGE) = range(16)
#: why a chunk ended (``enum end_reason`` of loop.c)
(DONE, STOPPED, ROWS_FULL, BUDGET, FAILED, NON_FINITE, TERMINATE) = range(7)
#: the op kinds of ``write``, ``read`` and ``step`` by FMI version
FMI_KINDS = {2: (FMI2_SET_REAL, FMI2_GET_REAL, FMI2_DO_STEP),
             3: (FMI3_SET_FLOAT64, FMI3_GET_FLOAT64, FMI3_DO_STEP)}


class _Loop(ctypes.Structure):
    """``loop_t`` of loop.c."""

    _fields_ = [
        ("ops", ctypes.c_void_p), ("phase_start", ctypes.c_void_p), ("period", ctypes.c_int64),
        ("record_ops", ctypes.c_void_p), ("n_record_ops", ctypes.c_int64),
        ("record_index", ctypes.c_void_p), ("n_record", ctypes.c_int64),
        ("functions", ctypes.c_void_p), ("instances", ctypes.c_void_p),
        ("vrs", ctypes.c_void_p), ("arrays", ctypes.c_void_p), ("constants", ctypes.c_void_p), ("values", ctypes.c_void_p),
        ("times", ctypes.c_void_p),
        ("n_outputs", ctypes.c_int64), ("t0", ctypes.c_double), ("h", ctypes.c_double),
        ("k", ctypes.c_int64), ("k_end", ctypes.c_int64), ("n_steps", ctypes.c_int64),
        ("record_every", ctypes.c_int64), ("rows", ctypes.c_void_p),
        ("rows_room", ctypes.c_int64), ("stop", ctypes.c_void_p), ("budget_s", ctypes.c_double),
        ("call_seconds", ctypes.c_void_p), ("calls", ctypes.c_void_p),
        ("op_calls", ctypes.c_void_p),
        ("rows_written", ctypes.c_int64), ("failed_op", ctypes.c_int64),
        ("status", ctypes.c_int64),
    ]


def fmi_version(comp: Component) -> int | None:
    """2 or 3 for a component the compiled loop calls (it has a function
    table), else None."""
    table = comp.function_table()
    return table.version if table is not None else None


def python_loop_reason(slots: Sequence[Slot], algorithm: Algorithm,
                       observers: Sequence[Observer]) -> str | None:
    """Why this system runs in the Python loop (None: the compiled loop runs it)."""
    if not flag(ENV):
        return f"${ENV} = 0"
    wrapping = [type(ob).__name__ for ob in observers
                if ob.wrap_call is not None and ob.watches_calls is None]
    if wrapping:
        return f"an observer wraps the FMU calls ({', '.join(wrapping)})"
    if algorithm.loops:
        return "algebraic loops are iterated (algebraic_loops = \"iterate\")"
    extrapolated = [f"{link.src.name} -> {link.dst.name}"
                    for links in getattr(algorithm, "derivatives", {}).values()
                    for link in links if link.mode != "fmu"]
    if extrapolated:
        return ("input derivatives are extrapolated from past samples "
                f"({', '.join(extrapolated)})")
    for s in slots:
        if fmi_version(s.comp) is None:
            return (f"component {s.name} is a {type(s.comp).__name__}, which the compiled loop "
                    f"does not call")
        if s.comp.float64_transfers(s.in_names, "Set") is None \
                or s.comp.float64_transfers(s.out_names, "Get") is None:
            return f"component {s.name} exchanges values other than Float64 (FMI 2.0: Real)"
    return build.unavailable()


class _LinkCall(NamedTuple):
    """Where a derivative link's op comes from: the link, which of its calls
    (:meth:`~cosim.master.derivatives.DerivativeLink.failure`) and the delta."""

    link: DerivativeLink
    call: str
    delta: float


class _Call(NamedTuple):
    """One set or get call of a slot: where its value references start in
    the loop's table, how many, how many values (FMI 3.0's nValues), and
    for a staged call its staging array with the value array's offsets and
    the staging array's places, element by element (None: in place at
    ``offset``)."""

    vr: int
    nvr: int
    n_values: int
    offset: int
    staging: tuple[Any, np.ndarray, np.ndarray] | None


class _Entry(NamedTuple):
    """A slot's FMI ops: their kinds, the indices of its functions and its
    instance in the loop's tables (the step's own: a model-exchange
    component's step calls its stepper, :mod:`.me`), where its value
    references start (``vr_in``: the one call of an FMI 2.0 slot's inputs)
    and the calls that write its inputs and read its outputs."""

    set_kind: int
    get_kind: int
    step_kind: int
    f_set: int
    f_get: int
    f_step: int
    instance: int
    step_instance: int
    vr_in: int
    f_get_der: int
    f_set_der: int
    writes: tuple[_Call, ...]
    reads: tuple[_Call, ...]


def _address(fn: Any) -> int:
    return ctypes.cast(fn, ctypes.c_void_p).value


def _array(values: Sequence[Any], dtype: Any) -> np.ndarray:
    return np.ascontiguousarray(np.array(values, dtype=dtype))


class Recording(Protocol):
    """What the compiled loop reads of the recording
    (:class:`~cosim.master.recorder.RecordingObserver`, which imports this
    package for its CSV formatter): the value array's offsets of a row,
    every how many steps a row is taken, and the slots whose inputs are
    gathered first."""

    index: np.ndarray
    every: int
    input_slots: Sequence[Slot]


class NativeLoop:
    """The compiled loop over one execution's slots and value array."""

    #: a chunk returns after this much wall time (s), so that a signal sent to
    #: a process whose FMUs run no Python, and the CSV's flush every second,
    #: are not held up
    BUDGET_S = 0.05

    def __init__(self, slots: Sequence[Slot], algorithm: Algorithm, values: Any, n_outputs: int,
                 recording: Recording, settings: Settings, stop: ctypes.c_int32,
                 watchers: Sequence[Observer] = ()) -> None:
        """``stop``: set to a signal's number, ends the chunk at the next
        step.  ``watchers``: the observers that watch the calls
        (:attr:`~cosim.master.observers.Observer.watches_calls`), told of
        each chunk's calls by FMI function and, for ``"time"``, of the wall
        time inside them (the clock read around each call): what they would
        see of the Python loop's calls."""
        lib = build.library()
        if lib is None:
            raise ComponentError(f"the compiled loop is not available: {build.unavailable()}")
        self._run = lib.run_steps
        self.slots, self.algorithm, self.recording = list(slots), algorithm, recording
        self.settings = settings
        self._functions: list[int] = []  # addresses of FMI functions
        self._instances: list[int] = []
        self._vrs: list[int] = []
        self._entries: dict[str, _Entry] = {}
        #: the C integrators of the model-exchange components, by slot
        self.steppers: dict[str, MEStepper] = {}
        for s in self.slots:
            table = s.comp.function_table()
            # a model-exchange component steps by the master's integrator, in
            # C (.me): me_do_step has the shape of fmi2DoStep, its stepper for
            # the instance
            stepper = None
            if table.do_step is None:
                stepper = self.steppers[s.name] = MEStepper(s.comp, lib)
            self._entries[s.name] = self._entry(table, stepper, s)
        self._tables = (_array(self._functions, np.uintp), _array(self._instances, np.uintp),
                        _array(self._vrs or [0], np.uint32),
                        _array(recording.index if len(recording.index) else [0], np.int64))
        L = self._loop = _Loop()
        L.functions, L.instances, L.vrs, L.record_index = (a.ctypes.data for a in self._tables)
        L.n_record = len(recording.index)
        L.values = self._values = ctypes.addressof(values)
        # the co-simulation components' times, kept as their step() keeps
        # them: what a message of a call between chunks names
        self._times = np.zeros(max(len(self._instances), 1))
        L.times = self._times.ctypes.data
        self._stepping = [(s.comp, self._entries[s.name].instance) for s in self.slots
                          if s.name not in self.steppers]
        L.n_outputs = n_outputs
        L.t0, L.h = settings.start, settings.step
        L.n_steps, L.record_every = settings.n_steps, recording.every
        L.stop = ctypes.addressof(stop)
        L.budget_s = self.BUDGET_S
        self.watchers = list(watchers)
        # loop.c adds the time and the number of the calls it times here; the
        # counts per op (op_calls) give the number by FMI function
        self._call_seconds, self._calls = ctypes.c_double(0.0), ctypes.c_int64(0)
        if any(ob.watches_calls == "time" for ob in self.watchers):
            L.call_seconds = ctypes.addressof(self._call_seconds)
            L.calls = ctypes.addressof(self._calls)
        self.translate()

    def _entry(self, table: FunctionTable, stepper: MEStepper | None, s: Slot) -> _Entry:
        """A slot's entry: its functions, instances and value references
        added to the tables (a model-exchange component's step: its
        stepper's)."""
        writes = self._calls(s, s.in_names, "Set", s.in_offset)
        reads = self._calls(s, s.out_names, "Get", s.out_offset)
        self._instances.append(table.instance)
        instance = len(self._instances) - 1
        set_kind, get_kind, step_kind = FMI_KINDS[table.version]
        if stepper is None:
            f_step = self._function(table.do_step)
        else:
            step_kind, f_step = FMI2_DO_STEP, self._function(stepper.function)
            self._instances.append(stepper.address)
        return _Entry(set_kind, get_kind, step_kind, self._function(table.set_real),
                      self._function(table.get_real), f_step, instance,
                      len(self._instances) - 1, writes[0].vr if writes else 0,
                      *(self._function(f) if f is not None else -1
                        for f in (table.get_output_derivatives, table.set_input_derivatives)),
                      writes, reads)

    def _calls(self, s: Slot, names: list[str], verb: str, offset: int) -> tuple[_Call, ...]:
        """The calls that move ``names`` (at ``offset`` in the value array),
        their value references added to the table."""
        calls = []
        for x in s.comp.float64_transfers(names, verb):
            staging = None
            if x.staging is not None:
                staging = (x.staging, _array(np.add(x.slots, offset), np.int32),
                           _array(x.at, np.int32))
            calls.append(_Call(len(self._vrs), len(x.vrs), x.n_values, offset, staging))
            self._vrs += x.vrs
        return tuple(calls)

    def _function(self, fn: Any) -> int:
        """The index of ``fn`` (a ctypes function or an address) in the
        table of functions (added once)."""
        a = fn if isinstance(fn, int) else _address(fn)
        if a not in self._functions:
            self._functions.append(a)
        return self._functions.index(a)

    # -- the program ------------------------------------------------------------

    def translate(self) -> None:
        """The op program of every phase, from the algorithm's current actions
        (again after an event changed an input)."""
        ops: list[tuple[int, ...]] = []
        self._where: list[Op | _LinkCall | None] = []  # the action of each op (FMI ops)
        self._constants: list[float] = []
        self._arrays: list[int] = []  # addresses of the derivative links' arrays
        self._kept: list[Any] = []  # the arrays made here, alive while the program is
        self._uncounted: set[int] = set()  # FMI ops after the first of one action
        starts = [0]
        for p in range(min(self.algorithm.period, self.settings.n_steps)):
            for op in self.algorithm.actions(p):
                self._emit(op, ops)
            starts.append(len(ops))
        record: list[tuple[int, ...]] = []
        for s in self.recording.input_slots:
            self._emit(Op("gather", s, True), record)
        del self._where[len(ops):]  # the recording's gathers cannot fail
        self._program = (_array(ops or [(0,) * OP_WIDTH], np.int32),
                         _array(starts, np.int64),
                         _array(record or [(0,) * OP_WIDTH], np.int32),
                         _array(self._constants or [0.0], np.float64),
                         _array(self._arrays or [0], np.uintp))
        self._op_calls = np.zeros(max(len(ops), 1), dtype=np.int64)
        L = self._loop
        L.ops, L.phase_start, L.record_ops, L.constants, L.arrays = (
            a.ctypes.data for a in self._program)
        L.period, L.n_record_ops = len(starts) - 1, len(record)
        L.op_calls = self._op_calls.ctypes.data if self.watchers else None

    def _constant(self, x: float) -> int:
        self._constants.append(float(x))
        return len(self._constants) - 1

    def _pointers(self, *arrays: Any) -> int:
        """The index in the table ``arrays`` of the first of ``arrays``
        (ctypes or numpy arrays, or addresses), added in order."""
        self._arrays += [a if isinstance(a, int) else
                         a.ctypes.data if isinstance(a, np.ndarray) else ctypes.addressof(a)
                         for a in arrays]
        self._kept += arrays
        return len(self._arrays) - len(arrays)

    def _emit(self, op: Action, out: list[tuple[int, ...]]) -> None:
        """Append the ops of one action to ``out``."""
        if op.kind == "iterate":
            raise ValueError("an algebraic loop's fixed point has no op in the compiled loop")
        s, e = op.slot, self._entries[op.slot.name]
        if op.kind == "derive":
            self._emit_derive(op.link, op.delta, out)
        elif op.kind == "gather":
            for dst, src, n in _copies(s):
                self._add(out, None, COPY, dst, src, n)
            for i, v in s.override_set.items():
                self._add(out, None, SET_VALUE, s.in_offset + i, self._constant(v))
            for i, v in s.override_add.items():
                self._add(out, None, ADD_VALUE, s.in_offset + i, self._constant(v))
        elif op.kind == "write":
            self._emit_calls(op, e.set_kind, e.f_set, e.instance, e.writes, out)
        elif op.kind == "read":
            self._emit_calls(op, e.get_kind, e.f_get, e.instance, e.reads, out)
        elif op.kind == "step":
            self._add(out, op, e.step_kind, e.f_step, e.step_instance, self._constant(op.h))
        else:
            raise ValueError(f"action {op.kind!r} of {s.name} has no op in the compiled loop")

    def _emit_calls(self, op: Op, kind: int, f: int, instance: int, calls: Sequence[_Call],
                    out: list[tuple[int, ...]]) -> None:
        """The ops of a write or read: each call, a staged one between the
        copies into and out of its staging array.  The action is one call to
        the observers that count calls, as the Python loop's wrapper sees it."""
        for i, x in enumerate(calls):
            if kind in (FMI2_SET_REAL, FMI2_GET_REAL):
                fields = (kind, f, instance, x.vr, x.nvr, x.offset)
            elif x.staging is None:
                fields = (kind, f, instance, x.vr, x.nvr, self._pointers(
                    self._values + ctypes.sizeof(ctypes.c_double) * x.offset), x.n_values)
            else:
                fields = (kind, f, instance, x.vr, x.nvr, self._pointers(*x.staging), x.n_values)
            staged = x.staging is not None
            if staged and kind == FMI3_SET_FLOAT64:
                self._add(out, None, STAGE, fields[5], len(x.staging[1]))
            if i:
                self._uncounted.add(len(out))
            self._add(out, op, *fields)
            if staged and kind == FMI3_GET_FLOAT64:
                self._add(out, None, UNSTAGE, fields[5], len(x.staging[1]))

    def _emit_derive(self, link: DerivativeLink, delta: float,
                     out: list[tuple[int, ...]]) -> None:
        """The ops of ``link(t, delta)``: its calls and arithmetic in its order."""
        if link.mode != "fmu":
            raise ValueError(f"derivative link {link.describe()}: extrapolated derivatives "
                             f"have no ops in the compiled loop")
        src, dst = self._entries[link.src.name], self._entries[link.dst.name]
        if fmi_version(link.dst.comp) != 2 or src.f_get_der < 0 or dst.f_set_der < 0:
            # only FMI 2.0 co-simulation takes input derivatives (derivative_links)
            raise ValueError(f"derivative link {link.describe()}: its target has no "
                             f"fmi2SetRealInputDerivatives for the compiled loop")
        ob, ib = link.outbuf, link.inbuf
        get = FMI3_GET_DERIVATIVES if fmi_version(link.src.comp) == 3 else FMI2_GET_DERIVATIVES
        self._add(out, _LinkCall(link, "read", delta), get, src.f_get_der, src.instance,
                  self._pointers(ob.c_vr, ob.c_orders, ob.c_values), ob.nvr, ob.count)
        derivatives = ob.c_values
        if delta != 0.0:
            c = len(self._constants)
            self._constants += link.shift(delta).ravel().tolist()
            s, d = link.src, link.dst
            srcs = np.atleast_1d(np.arange(len(s.out_names))[link.si]) + s.out_offset
            dsts = np.atleast_1d(np.arange(len(d.in_names))[link.di]) + d.in_offset
            self._add(out, None, SHIFT, c, link.order, ib.n,
                      self._pointers(_array(srcs, np.int32), _array(dsts, np.int32),
                                     ob.c_values, ib.c_values))
            self._add(out, _LinkCall(link, "rewrite", delta), LINK_SET_REAL, dst.f_set,
                      dst.instance, dst.vr_in, len(d.in_names), d.in_offset)
            derivatives = ib.c_values
        self._add(out, _LinkCall(link, "write", delta), FMI2_SET_DERIVATIVES, dst.f_set_der,
                  dst.instance, self._pointers(ib.c_vr, ib.c_orders, derivatives), ib.count)

    def _add(self, out: list[tuple[int, ...]], where: Op | _LinkCall | None,
             *fields: int) -> None:
        out.append(tuple(fields) + (0,) * (OP_WIDTH - len(fields)))
        self._where.append(where)

    # -- running ----------------------------------------------------------------

    def run(self, k: int, k_end: int, rows: np.ndarray) -> tuple[int, int, int]:
        """Steps ``k .. k_end - 1`` (fewer if the chunk ends early), rows into
        ``rows`` (the recorder's free rows): ``(steps completed, rows
        written, why it ended)``."""
        L = self._loop
        L.k, L.k_end = k, k_end
        L.rows, L.rows_room = rows.ctypes.data, len(rows)
        for stepper in self.steppers.values():
            stepper.load()
        for comp, i in self._stepping:
            self._times[i] = comp.time
        end = self._run(ctypes.byref(L))
        for stepper in self.steppers.values():
            stepper.store()
        for comp, i in self._stepping:
            comp.time = float(self._times[i])
        if self.watchers:
            by_function = self._calls_by_function()
            for ob in self.watchers:
                ob.calls_made(by_function, self._call_seconds.value)
            self._call_seconds.value, self._calls.value = 0.0, 0
        return L.k, L.rows_written, end

    def _calls_by_function(self) -> dict[str, int]:
        """The chunk's calls by FMI function (the links' calls are not
        counted: the Python loop makes them outside the wrappers too)."""
        out: dict[str, int] = {}
        for i in np.flatnonzero(self._op_calls).tolist():
            if i in self._uncounted:
                continue
            op = self._where[i]
            function = op.slot.comp.call_name(CALLED[op.kind])
            out[function] = out.get(function, 0) + int(self._op_calls[i])
        self._op_calls[:] = 0
        return out

    def check(self, end: int, k: int) -> None:
        """Raise the error of a chunk that ended on a failed call at step ``k``,
        as the Python loop words it."""
        if end not in (FAILED, TERMINATE):
            return
        L = self._loop
        op = self._where[L.failed_op]
        t = L.t0 + k * L.h
        if isinstance(op, _LinkCall):
            raise op.link.failure(op.call, int(L.status), t, op.delta)
        if op.kind == "step" and op.slot.name in self.steppers:
            raise self.steppers[op.slot.name].failure()
        if end == TERMINATE:
            raise TerminationRequested(f"component {op.slot.name}: the FMU requested "
                                       f"termination at t = {t + op.h:.9g} s")
        op.slot.check(int(L.status), CALLED[op.kind], L.t0 + (k + 1) * L.h if op.at_end else t)


def _copies(s: Slot) -> list[tuple[int, int, int]]:
    """The connections into ``s`` as ``(dst, src, n)`` runs of consecutive
    offsets in the value array."""
    pairs = []
    for src, si, di in s.links:
        srcs = np.arange(len(src.out_names))[si] + src.out_offset
        dsts = np.arange(len(s.in_names))[di] + s.in_offset
        pairs += zip(dsts.tolist(), srcs.tolist())
    runs: list[list[int]] = []
    for d, a in pairs:
        if runs and runs[-1][0] + runs[-1][2] == d and runs[-1][1] + runs[-1][2] == a:
            runs[-1][2] += 1
        else:
            runs.append([d, a, 1])
    return [tuple(r) for r in runs]
