"""The execution: owns time and the loop of a co-simulation.

It loads the components, lays out their exchange buffers, initializes them
in dependency order, and then, for every macro step: applies the timed
events that are due (manipulators), lets the algorithm step the system
(``jacobi.py``, ``gauss_seidel.py``), advances time, checks that every
exchanged signal is finite, and tells the observers (recording, progress,
call counting).  The steps run in the compiled loop (``native/``) where it
can, in chunks between which events, observers and signals are handled as
here, and in Python otherwise (docs/design.md section 5 says when).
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
from .manipulators import TimedEvents
from .native import NativeLoop, python_loop_reason
from .native.program import NON_FINITE
from .observers import CallCounter, CallTimer, Observer, Progress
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

    def add_observer(self, observer: Observer) -> Observer:
        self.observers.append(observer)
        return observer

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
        self._exchange_all()
        for s in self.slots.values():
            s.comp.exit_initialization()
        self._exchange_all()

    def _exchange_all(self) -> None:
        """Outputs out, feedthrough evaluated, inputs in: every component."""
        t = self.settings.start
        calls = self.algorithm.calls
        for s in self.slots.values():
            c = calls[s.name]
            if not s.ft and c.read is not None:
                s.check(c.read(), "GetReal", t)
        self.algorithm.propagate(0, t)
        for s in self.slots.values():
            c = calls[s.name]
            if not s.ft:
                if c.gather is not None:
                    c.gather()
                if c.write is not None:
                    s.check(c.write(), "SetReal", t)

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

    # -- the loop -------------------------------------------------------------------

    def _check_finite(self, t: float) -> None:
        for s in self.slots.values():
            vals = s.outbuf.values
            if s.outbuf.n and not math.isfinite(vals.sum()):
                bad = [n for n, x in zip(s.out_names, vals) if not math.isfinite(x)]
                if bad:
                    raise ComponentError(
                        f"signal {s.name}.{bad[0]} is {vals[s.out_names.index(bad[0])]} at "
                        f"t = {t:.9g} s" + (f" (also {', '.join(bad[1:4])})" if len(bad) > 1 else ""))

    def run(self) -> CosimResult:
        """Initialize, step to ``stop``, terminate; always writes what was recorded."""
        st = self.settings
        h, t0, n = st.step, st.start, st.n_steps
        observers = [self.recording] + self.observers
        if st.progress and not any(isinstance(ob, Progress) for ob in observers):
            observers.append(Progress())
        failure: str | None = None
        terminated: str | None = None  # why an FMU ended the run before stop
        stopped_by: int | None = None
        loop_kind: str | None = None  # "native" or "python" once the steps start
        python_reason: str | None = None
        self._k = 0
        started: list[Observer] = []
        loop0 = None
        wall0 = time.perf_counter()
        # a non-finite signal is reported by name (_check_finite), not warned about
        saved_err = np.seterr(invalid="ignore", over="ignore")
        saved_handlers = self._catch_interrupts()
        try:
            wrap = self._wrapper()
            try:
                self.initialize(wrap)
            except ComponentError as exc:
                raise ComponentError(f"initialization failed: {exc}") from None
            events, algorithm = self.events, self.algorithm
            if events.apply(t0)[0]:
                algorithm.plan(wrap)
            if events.events:
                self._exchange_all()
            self._check_finite(t0)
            for ob in observers:
                ob.started(self, t0)
                started.append(ob)
            python_reason = ("Execution(native=False)" if not self.native else
                             python_loop_reason(list(self.slots.values()), algorithm,
                                                self.observers))
            loop0 = time.perf_counter()
            if python_reason is None:
                loop_kind = "native"
                compiled = NativeLoop(
                    list(self.slots.values()), algorithm, self._values_c, len(self._outputs),
                    self.recording, st, self._stop,
                    timers=[ob for ob in self.observers if type(ob) is CallTimer],
                    counters=[ob for ob in self.observers if type(ob) is CallCounter])
                self._native_loop(compiled, events, observers, wrap, t0, h, n)
            else:
                loop_kind = "python"
                self._loop(algorithm, events, observers, wrap, t0, h, n)
            if self.interrupted:  # arrived during the last step
                raise KeyboardInterrupt
        except TerminationRequested as exc:  # an FMU ended the run: a normal end
            terminated = str(exc)
        except (ComponentError, RecordingError) as exc:
            failure = str(exc)
        except KeyboardInterrupt:
            stopped_by = self.interrupted or signal.SIGINT
            t = f"t = {t0 + self._k * h:.9g} s"
            failure = (f"interrupted at {t}" if stopped_by == signal.SIGINT else
                       f"terminated by {signal.Signals(stopped_by).name} at {t}")
        finally:
            k = self._k
            np.seterr(**saved_err)
            end = time.perf_counter()
            wall = end - wall0
            loop = end - loop0 if loop0 is not None else 0.0
            try:
                for s in self.slots.values():
                    s.comp.terminate()
                for ob in started[1:]:
                    ob.ended(self, k, failure)
                data = self.recording.close({**self.metadata, "failure": failure,
                                             "terminated": terminated,
                                             "steps_completed": k})
            finally:
                for sig, handler in saved_handlers.items():
                    signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
                self.close()
        rec = self.recording.recorder
        if rec.close_failures:
            failure = "; ".join(([failure] if failure else []) + rec.close_failures)
        res = CosimResult(
            names=rec.names, units=rec.units, data=data, wall_time=wall,
            stats={"steps": k, "algorithm": st.algorithm, "step": h, "loop_s": loop,
                   "loop": loop_kind,
                   "python_loop_reason": python_reason,
                   "initialization_s": wall - loop,
                   "terminated": terminated,
                   "feedthrough_order": [s.name for s in self.ft_order]},
            failure=failure, metadata=self.metadata,
            paths=rec.paths,
        )
        if stopped_by is not None:
            raise Interrupted(failure, res, stopped_by)
        if failure is not None:
            raise SimulationError(failure, res)
        return res

    def _loop(self, algorithm: Algorithm, events: TimedEvents, observers: list[Observer],
              wrap: Callable | None, t0: float, h: float, n: int) -> None:
        """The macro steps in Python; ``self._k`` counts those completed."""
        step = algorithm.step
        outputs = self._outputs
        isfinite = math.isfinite
        done = [ob.step_complete for ob in observers]
        next_event = events.next_time
        for k in range(n):
            t = t0 + k * h
            if self.interrupted:
                raise KeyboardInterrupt
            if t >= next_event - 1e-9 * h:
                inputs, feedthrough = events.apply(t)
                if inputs:
                    algorithm.plan(wrap)
                if feedthrough:
                    algorithm.propagate(k, t)
                next_event = events.next_time
            t1 = t0 + (k + 1) * h
            step(k, t, h, t1)
            if not isfinite(outputs.sum()):
                self._check_finite(t1)
            self._k = k + 1
            for cb in done:
                cb(k + 1, t1)

    def _native_loop(self, compiled: NativeLoop, events: TimedEvents, observers: list[Observer],
                     wrap: Callable | None, t0: float, h: float, n: int) -> None:
        """The macro steps of :meth:`_loop` in chunks of the compiled loop,
        which records as it goes; between chunks what :meth:`_loop` does
        between steps: signals, events, the observers' ``step_complete``
        (at their ``step_interval``), errors.  A chunk ends before the step
        an event is due at, at the observers' steps, when the recorder's
        chunk is full, after ``NativeLoop.BUDGET_S`` of wall time, or on a
        signal or a fault."""
        algorithm, recorder = self.algorithm, self.recording.recorder
        watching = [ob for ob in observers[1:]
                    if type(ob).step_complete is not Observer.step_complete]
        next_event = events.next_time
        k = 0
        while k < n:
            if self.interrupted:
                raise KeyboardInterrupt
            t = t0 + k * h
            if t >= next_event - 1e-9 * h:
                inputs, feedthrough = events.apply(t)
                if inputs:
                    algorithm.plan(wrap)
                    compiled.translate()
                if feedthrough:
                    algorithm.propagate(k, t)
                next_event = events.next_time
            k_end = min([first_step_at(next_event, k, t0, h, n)]
                        + [(k // ob.step_interval + 1) * ob.step_interval for ob in watching])
            before = k
            k, rows, end = compiled.run(k, min(k_end, n), recorder.free_rows())
            self._k = k
            recorder.commit_rows(rows)
            compiled.check(end, k)
            if end == NON_FINITE:
                self._check_finite(t0 + (k + 1) * h)  # names the signal and raises
                raise ComponentError(f"the compiled loop found a non-finite output at t = "
                                     f"{t0 + (k + 1) * h:.9g} s")  # if it did not
            if k > before:
                for ob in watching:
                    if k % ob.step_interval == 0 or k == n:
                        ob.step_complete(k, t0 + k * h)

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
