"""The execution: owns time and the loop of a co-simulation.

It loads the components, lays out their exchange buffers and, as libcosim's
execution does, runs in three parts: :meth:`Execution.start` initializes the
components in dependency order, applies the manipulators (timed events)
due at the start and tells the observers; :meth:`Execution.step_chunk`
lets the algorithm's program make the macro steps up to the next event or
the next step an observer watches (``jacobi.py``, ``gauss_seidel.py``),
each checked for non-finite signals and recorded, then does what comes
between steps: the observers, a signal's stop, the manipulators due;
:meth:`Execution.finish` terminates the components and writes what was
recorded.  The steps of a
chunk run in the compiled loop (``native/``) where it can and in Python
otherwise (docs/design.md section 5 says when); the rest is the same for
both.
Faults (an FMU error, discard or fatal status, a non-finite exchanged
signal, a result file that cannot be written) and signals (Ctrl-C,
SIGTERM, SIGHUP) stop the run with a message naming the component, the
signal or the file, and the time; what was recorded up to then is kept
and written.
"""
from __future__ import annotations

import ctypes
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..fmi import Component, ComponentError, load_component
from ..fmi.events import TerminationRequested
from ..system.graph import evaluation_order
from ..system.settings import Event, Settings
from ..system.structure import (
    ComponentSpec, Connection, SystemStructureError, expand_connections, expand_values,
)
from .algorithm import Algorithm
from .gauss_seidel import GaussSeidel
from .jacobi import Jacobi
from .manipulators import Manipulator, TimedEvents
from .native import NativeLoop, python_loop_reason
from .native.program import NON_FINITE
from .observers import Observer, Progress
from .recorder import RecordingError, RecordingObserver, recorded_signals
from .result import CosimResult, Interrupted, SimulationError
from .slot import Slot, index

#: ``experiment.algorithm`` -> the algorithm's class, by the class's ``name``
#: (the names a scenario may give, checked where settings are made, are
#: :data:`cosim.system.settings.ALGORITHMS`: ``tests/test_registries.py``
#: keeps the two the same)
ALGORITHMS: dict[str, type[Algorithm]] = {a.name: a for a in (Jacobi, GaussSeidel)}

#: signals that stop a run at the next step with its results written: Ctrl-C,
#: and what ``timeout``, batch schedulers, container stops and a closed
#: terminal send
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, n))


class Execution:
    """Runs a system of components over an experiment."""

    def __init__(self, components: Sequence[ComponentSpec], connections: Sequence[str],
                 settings: Settings, events: Sequence[Event] = (),
                 out_dir: str | Path | None = None, metadata: dict[str, Any] | None = None,
                 observers: Sequence[Observer] = (), native: bool = True) -> None:
        """``native``: run the macro steps in the compiled loop where it can
        (docs/design.md section 5); False runs them in the Python loop."""
        self.specs = list(components)
        self.native = native
        self._stop = ctypes.c_int32(0)  # a signal's number, read by the compiled loop
        self.settings = settings
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.metadata = metadata or {}
        self.observers: list[Observer] = list(observers)
        names = [s.name for s in self.specs]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise SystemStructureError(f"components: duplicate instance names {dup}")
        self.comps: dict[str, Component] = {}
        try:
            for s in self.specs:
                if not (isinstance(s.rate, int) and s.rate >= 1):
                    raise SystemStructureError(
                        f"component {s.name}: rate must be an integer >= 1, got {s.rate!r}")
                self.comps[s.name] = load_component(s.name, s.fmu, s.interface, s.integrator,
                                                    s.substeps)
            self.connections: list[Connection] = expand_connections(connections, self.comps)
            self._build(events)
        except Exception:
            self.close()
            raise

    @classmethod
    def from_scenario(cls, scenario: Any, **options: Any) -> "Execution":
        """The execution of a loaded scenario
        (:func:`cosim.scenario.load_scenario`): its components,
        connections, settings and events; ``options`` as for the
        constructor (``out_dir``, ``metadata``, ``observers``, ``native``)."""
        return cls(scenario.components, scenario.connections, scenario.settings,
                   scenario.events, **options)

    def add_observer(self, observer: Observer) -> Observer:
        self.observers.append(observer)
        return observer

    def add_manipulator(self, manipulator: Manipulator) -> Manipulator:
        """Let ``manipulator`` act between steps, after the timed events.
        The inputs it changes must be in the exchange (connected, or set by
        an event)."""
        for c, v in manipulator.inputs():
            if c not in self.slots or v not in self.slots[c].in_names:
                raise SystemStructureError(
                    f"manipulator {type(manipulator).__name__}: {c}.{v} is not an input in "
                    f"the exchange; connect it, or set it by an event")
        self.manipulators.append(manipulator)
        return manipulator

    # -- set-up -------------------------------------------------------------

    def _build(self, events: Sequence[Event]) -> None:
        st = self.settings
        slots = {n: Slot(c, s) for (n, c), s in zip(self.comps.items(), self.specs)}
        self.slots = slots
        self.parameters = {n: expand_values(slots[n].comp, s.parameters, "parameter")
                           for n, s in zip(slots, self.specs)}
        self.starts = {n: expand_values(slots[n].comp, s.start, "start value")
                       for n, s in zip(slots, self.specs)}
        record = recorded_signals(st.record, slots)
        self.events = TimedEvents(events, slots, self.connections, st, self.parameters)
        self.manipulators: list[Manipulator] = [self.events]
        for s in slots.values():
            if s.rate > 1 and st.n_steps % s.rate:
                raise SystemStructureError(
                    f"component {s.name}: rate {s.rate} does not divide the {st.n_steps} macro "
                    f"steps of the run (choose a stop time that is a multiple of "
                    f"{s.rate} x {st.step} s)")
        self._layout(record)
        self.ft_order, self.loops = self._feedthrough()
        if st.order is not None:
            unknown = [n for n in st.order if n not in slots]
            missing = [n for n in slots if n not in st.order]
            if unknown or missing:
                raise SystemStructureError(
                    f"experiment.order: must list every component once "
                    f"(unknown: {unknown or 'none'}, missing: {missing or 'none'})")
            order = [slots[n] for n in st.order]
        else:
            order = list(slots.values())
        if isinstance(st.extrapolation, dict):
            unknown = sorted(n for n in st.extrapolation if n not in slots)
            if unknown:
                raise SystemStructureError(
                    f"experiment.extrapolation: {', '.join(unknown)} is not a component "
                    f"(components: {', '.join(slots)}); name the sources to extrapolate",
                    ("experiment", "extrapolation"))
        self.algorithm = ALGORITHMS[st.algorithm](list(slots.values()), self.ft_order,
                                                  self.loops, st, order)
        self.recording = RecordingObserver(record, slots, self._values, self.out_dir,
                                           st.record_every, st.n_steps)

    def _layout(self, record: list[tuple[str, str]]) -> None:
        """Exchange buffers: what each slot reads and writes, and the links
        from outputs to inputs.  Every exchanged value lives in one array,
        outputs first (one sum checks a step for non-finite values), then
        the inputs of each slot, then the recorded inputs that nothing
        drives (they hold their start value); the compiled loop addresses
        values by their offset in it."""
        slots = self.slots
        for c in self.connections:
            src, dst = slots[c.src], slots[c.dst]
            if c.src_var not in src.out_names:
                src.out_names.append(c.src_var)
            dst.in_names.append(c.dst_var)
        for c, v in record:
            if slots[c].comp.variables[v].causality == "output" and v not in slots[c].out_names:
                slots[c].out_names.append(v)
        for c, v in self.events.inputs():
            if v not in slots[c].in_names:
                slots[c].in_names.append(v)
        held = list(dict.fromkeys((c, v) for c, v in record
                                  if slots[c].comp.variables[v].causality == "input"
                                  and v not in slots[c].in_names))
        n_out = sum(len(s.out_names) for s in slots.values())
        n = n_out + sum(len(s.in_names) for s in slots.values()) + len(held)
        self._values_c = (ctypes.c_double * max(n, 1))()
        self._values = np.ctypeslib.as_array(self._values_c)[:n]
        self._outputs = self._values[:n_out]
        offset = 0
        for s in slots.values():
            s.outbuf = s.comp.buffer(s.out_names, (self._values_c, offset))
            s.out_offset = offset
            offset += len(s.out_names)
        connected = {(c.dst, c.dst_var) for c in self.connections}
        for s in slots.values():
            s.inbuf = s.comp.buffer(s.in_names, (self._values_c, offset))
            s.in_offset = offset
            offset += len(s.in_names)
            for i, v in enumerate(s.in_names):
                if (s.name, v) not in connected:  # set by events only: their start until then
                    s.inbuf.values[i] = self._input_start(s, v)
        for c, v in held:
            slots[c].held[v] = offset
            self._values[offset] = self._input_start(slots[c], v)
            offset += 1
        for dst in slots.values():
            pairs: dict[str, tuple[list[int], list[int]]] = {}
            for c in self.connections:
                if c.dst != dst.name:
                    continue
                si, di = pairs.setdefault(c.src, ([], []))
                si.append(slots[c.src].out_names.index(c.src_var))
                di.append(dst.in_names.index(c.dst_var))
            dst.links = [(slots[s], index(si), index(di)) for s, (si, di) in pairs.items()]
            dst.sources = {src.name for src, _, _ in dst.links}

    def _input_start(self, s: Slot, name: str) -> float:
        """The value input ``name`` of ``s`` holds until something sets it:
        the scenario's parameter or start value, else the FMU's start."""
        given = {**self.parameters[s.name], **self.starts[s.name]}
        value = given.get(name, s.comp.variables[name].start)
        return float(value) if value is not None else 0.0

    def _feedthrough(self) -> tuple[list[Slot], list[list[str]]]:
        """Feedthrough components in dependency order (from ModelStructure,
        or as the scenario declares), and the algebraic loops."""
        deps: dict[str, dict[str, list[str]]] = {}
        for n, s in self.slots.items():
            d = s.comp.outputs_depending_on_inputs()
            if s.spec.feedthrough is not None:
                ins = [k for k, v in s.comp.variables.items() if v.causality == "input"]
                d = {o: (list(ins) if s.spec.feedthrough else []) for o in d}
            deps[n] = {o: [i for i in ins if i in s.in_names] for o, ins in d.items()}
        order, loops = evaluation_order(self.connections, deps,
                                        allow_loops=self.settings.algebraic_loops == "iterate")
        for n in order:
            self.slots[n].ft = True
        return [self.slots[n] for n in order], loops

    # -- initialization -----------------------------------------------------------

    def initialize(self, wrap: Callable | None = None) -> None:
        """Instantiate, set parameters and start values, initialize, and
        exchange so that every input holds its source's value at the start.
        The algorithm takes its raw calls (through ``wrap``) once the FMUs
        are instantiated."""
        st = self.settings
        for s in self.slots.values():
            s.comp.instantiate(logging=st.fmu_logging)
        self.algorithm.plan(wrap)
        for s in self.slots.values():
            s.comp.setup(st.start, st.stop)
            for n, v in {**self.parameters[s.name], **self.starts[s.name]}.items():
                s.comp.set_value(n, v)
            s.comp.enter_initialization()
        self.algorithm.exchange(st.start)
        for s in self.slots.values():
            s.comp.exit_initialization()
        self.algorithm.exchange(st.start)

    def _wrapper(self) -> Callable | None:
        """The observers' ``wrap_call``s composed into one (None if none)."""
        wraps = [ob.wrap_call for ob in self.observers if ob.wrap_call is not None]
        if not wraps:
            return None

        def wrap(component: str, function: str, call: Callable[..., int]) -> Callable[..., int]:
            for w in wraps:
                call = w(component, function, call)
            return call
        return wrap

    # -- the run: start, chunks of steps, finish ------------------------------------

    def run(self) -> CosimResult:
        """Initialize, step to ``stop``, terminate; always writes what was recorded."""
        self.k, self.failure, self.terminated, self.stopped_by = 0, None, None, None
        self.loop_kind = self.python_reason = None
        self._started: list[Observer] = []
        self._compiled: NativeLoop | None = None
        self._wall0, self._loop0 = time.perf_counter(), None
        # a non-finite signal is reported by name (_check_finite), not warned about
        saved_err = np.seterr(invalid="ignore", over="ignore")
        saved_handlers = self._catch_interrupts()
        try:
            try:
                self.start()
                while self.k < self.settings.n_steps:
                    self.step_chunk()
            except TerminationRequested as exc:  # an FMU ended the run: a normal end
                self.terminated = str(exc)
            except (ComponentError, RecordingError) as exc:
                self.failure = str(exc)
            except KeyboardInterrupt:
                self._interrupted()
        finally:
            np.seterr(**saved_err)
            data = self.finish(saved_handlers)
        return self._result(data)

    def start(self) -> None:
        """Initialize, apply what is due at the start, tell the observers,
        and choose the loop of the steps."""
        st = self.settings
        self._wrap = self._wrapper()
        try:
            self.initialize(self._wrap)
        except ComponentError as exc:
            raise ComponentError(f"initialization failed: {exc}") from None
        self._apply_manipulators(st.start)
        if any(m.planned() for m in self.manipulators):
            self.algorithm.exchange(st.start)
        self._check_finite(st.start)
        self._observing = [self.recording] + self.observers
        if st.progress and not any(isinstance(ob, Progress) for ob in self._observing):
            self._observing.append(Progress())
        for ob in self._observing:
            ob.started(self, st.start)
            self._started.append(ob)
        self._watching = [ob for ob in self._observing[1:]
                          if type(ob).step_complete is not Observer.step_complete]
        self.python_reason = ("Execution(native=False)" if not self.native else
                              python_loop_reason(list(self.slots.values()), self.algorithm,
                                                 self.observers))
        self.loop_kind = "python" if self.python_reason else "native"
        self._loop0 = time.perf_counter()  # the loop's time includes its translation
        self._compiled = None if self.python_reason else NativeLoop(
            list(self.slots.values()), self.algorithm, self._values_c, len(self._outputs),
            self.recording, st, self._stop,
            watchers=[ob for ob in self.observers if ob.watches_calls is not None])

    def step_chunk(self) -> None:
        """The steps from ``k`` to the next event, the next step an
        observer watches, or the end (the compiled loop may stop sooner),
        then what comes between steps."""
        k = self.k
        if self._compiled is not None:
            self._native_steps(k, self._chunk_end(k))
        else:
            self._python_steps(k, self._chunk_end(k))
        self._between_steps(k)

    def _between_steps(self, k_before: int) -> None:
        """After the steps from ``k_before`` to ``k``, whichever loop made
        them: the observers that watch a step among them, then a signal
        stops the run, then the manipulators due at ``t_k`` act (the
        feedthrough components are evaluated again when one of them
        changed)."""
        st = self.settings
        k, t = self.k, st.start + self.k * st.step
        if k > k_before:
            for ob in self._watching:
                if k % ob.step_interval == 0 or k == st.n_steps:
                    ob.step_complete(k, t)
        if self.interrupted:
            raise KeyboardInterrupt
        if k < st.n_steps and self._apply_manipulators(t):
            self.algorithm.propagate(k, t)

    def _apply_manipulators(self, t: float) -> bool:
        """Apply what the manipulators have due at ``t``, re-planning the
        calls when an input changed; whether a feedthrough component changed."""
        inputs = feedthrough = False
        for m in self.manipulators:
            if t >= m.next_time - 1e-9 * self.settings.step:
                changed = m.apply(t)
                inputs, feedthrough = inputs or changed[0], feedthrough or changed[1]
        if inputs:
            self.algorithm.plan(self._wrap)
            if self._compiled is not None:
                self._compiled.translate()
        return feedthrough

    def _chunk_end(self, k: int) -> int:
        """The step before which the chunk from ``k`` returns: the first an
        event is due at or an observer watches, else the last."""
        st = self.settings
        t0, h, n = st.start, st.step, st.n_steps
        next_time = min((m.next_time for m in self.manipulators), default=math.inf)
        return min([n, first_step_at(next_time, k, t0, h, n)]
                   + [(k // ob.step_interval + 1) * ob.step_interval for ob in self._watching])

    def _python_steps(self, k: int, k_end: int) -> None:
        """Steps ``k .. k_end - 1`` in Python: the algorithm's program, the
        finiteness check, the recording; ``self.k`` counts those completed."""
        st = self.settings
        t0, h = st.start, st.step
        phase, outputs, record = self.algorithm.phase, self._outputs, self.recording.step_complete
        isfinite = math.isfinite
        for j in range(k, k_end):
            if self.interrupted:
                raise KeyboardInterrupt
            t1 = t0 + (j + 1) * h
            phase(j)(t0 + j * h, t1)
            if not isfinite(outputs.sum()):
                self._check_finite(t1)
            self.k = j + 1
            record(j + 1, t1)

    def _native_steps(self, k: int, k_end: int) -> None:
        """Steps ``k .. k_end - 1`` in the compiled loop, which records as it
        goes; it returns sooner when the recorder's chunk is full, after
        ``NativeLoop.BUDGET_S`` of wall time, or on a signal or a fault."""
        recorder, h, t0 = self.recording.recorder, self.settings.step, self.settings.start
        self.k, rows, end = self._compiled.run(k, k_end, recorder.free_rows())
        recorder.commit_rows(rows)
        self._compiled.check(end, self.k)
        if end == NON_FINITE:
            self._check_finite(t0 + (self.k + 1) * h)  # names the signal and raises
            raise ComponentError(f"the compiled loop found a non-finite output at t = "
                                 f"{t0 + (self.k + 1) * h:.9g} s")  # if it did not

    def _check_finite(self, t: float) -> None:
        for s in self.slots.values():
            vals = s.outbuf.values
            if s.outbuf.n and not math.isfinite(vals.sum()):
                bad = [n for n, x in zip(s.out_names, vals) if not math.isfinite(x)]
                if bad:
                    raise ComponentError(
                        f"signal {s.name}.{bad[0]} is {vals[s.out_names.index(bad[0])]} at "
                        f"t = {t:.9g} s" + (f" (also {', '.join(bad[1:4])})" if len(bad) > 1 else ""))

    def _interrupted(self) -> None:
        """The failure of a run a signal stopped."""
        self.stopped_by = self.interrupted or signal.SIGINT
        t = f"t = {self.settings.start + self.k * self.settings.step:.9g} s"
        self.failure = (f"interrupted at {t}" if self.stopped_by == signal.SIGINT else
                        f"terminated by {signal.Signals(self.stopped_by).name} at {t}")

    def finish(self, saved_handlers: dict[int, Any]) -> np.ndarray:
        """Terminate the components, tell the observers, write what was
        recorded (the signal handlers stay until it is written); the data."""
        end = time.perf_counter()
        self._wall = end - self._wall0
        self._loop_s = end - self._loop0 if self._loop0 is not None else 0.0
        try:
            for s in self.slots.values():
                s.comp.terminate()
            for ob in self._started[1:]:
                ob.ended(self, self.k, self.failure)
            return self.recording.close({**self.metadata, "failure": self.failure,
                                         "terminated": self.terminated,
                                         "steps_completed": self.k})
        finally:
            for sig, handler in saved_handlers.items():
                signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
            self.close()

    def _result(self, data: np.ndarray) -> CosimResult:
        """The run's result; raises :class:`Interrupted` or
        :class:`SimulationError` (holding it) when it did not end well."""
        rec, st = self.recording.recorder, self.settings
        failure = self.failure
        if rec.close_failures:
            failure = "; ".join(([failure] if failure else []) + rec.close_failures)
        res = CosimResult(
            names=rec.names, units=rec.units, data=data, wall_time=self._wall,
            stats={"steps": self.k, "algorithm": st.algorithm, "step": st.step,
                   "loop_s": self._loop_s, "loop": self.loop_kind,
                   "python_loop_reason": self.python_reason,
                   "initialization_s": self._wall - self._loop_s,
                   "terminated": self.terminated,
                   "feedthrough_order": [s.name for s in self.ft_order]},
            failure=failure, metadata=self.metadata, paths=rec.paths)
        if self.stopped_by is not None:
            raise Interrupted(failure, res, self.stopped_by)
        if failure is not None:
            raise SimulationError(failure, res)
        return res

    def _catch_interrupts(self) -> dict[int, Any]:
        """Turn Ctrl-C, SIGTERM and SIGHUP into a flag (the signal's number)
        the loop checks between steps.

        Raised where it arrives, the KeyboardInterrupt would often land
        inside a Python FMU's own code (pythonfmu FMUs run in this
        interpreter), which reports it as a fatal error of that FMU; the
        default SIGTERM and SIGHUP end the process at once, without the
        results and without removing the extracted FMUs.  The handlers stay
        until the results are written, so that a signal cannot cut the
        ``.npz``; one that comes after the last step leaves the run as it
        ended.  A signal the caller ignores (``nohup``, a background job)
        stays ignored.  Returns the previous handlers (none
        off the main thread, where signals cannot be caught)."""
        self.interrupted = self._stop.value = 0
        if threading.current_thread() is not threading.main_thread():
            return {}

        def on_signal(signum: int, frame: Any) -> None:
            self.interrupted = self._stop.value = signum

        return {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS
                if signal.getsignal(sig) is not signal.SIG_IGN}

    def close(self) -> None:
        for c in getattr(self, "comps", {}).values():
            c.free()
        self.comps = {}


def first_step_at(t_event: float, k: int, t0: float, h: float, n: int) -> int:
    """The first step ``j > k`` at whose start ``t0 + j h`` the event at
    ``t_event`` is due (the loop's test, within ``1e-9 h``); ``n`` if none."""
    if not math.isfinite(t_event):
        return n
    due = t_event - 1e-9 * h
    j = min(n, max(k + 1, math.ceil((due - t0) / h)))
    while j > k + 1 and t0 + (j - 1) * h >= due:
        j -= 1
    while j < n and t0 + j * h < due:
        j += 1
    return j
