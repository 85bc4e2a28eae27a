"""The execution: owns time and the co-simulation loop.

It loads the components, initializes them in dependency order, and steps
them with an *algorithm* (Jacobi or Gauss-Seidel, multi-rate), applying the
scenario's timed *events* and feeding the *recorder* (libcosim's split).
Faults (an FMU error, discard or fatal status, a non-finite exchanged signal)
stop the run with a message naming the component, the signal and the time;
what was recorded up to then is kept and written.
"""
from __future__ import annotations

import ctypes
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .component import Component, ComponentError, RealBuffer, load_component
from .graph import evaluation_order
from .recorder import Recorder
from .system import (
    ComponentSpec, Connection, SystemStructureError, expand_connections, expand_values,
    vector_elements,
)

ALGORITHMS = ("jacobi", "gauss-seidel")


class SimulationError(RuntimeError):
    """The run stopped on a fault; ``result`` holds what was computed."""

    def __init__(self, message: str, result: "CosimResult") -> None:
        super().__init__(message)
        self.result = result


@dataclass
class Settings:
    """Experiment settings of a co-simulation."""

    start: float = 0.0
    stop: float = 20.0
    step: float = 2e-4  # macro step h (s)
    algorithm: str = "jacobi"
    output_interval: float | None = None  # None: every macro step
    record: list[str] = field(default_factory=list)  # "comp.var" (vector shorthand allowed)
    order: list[str] | None = None  # Gauss-Seidel order; default: components as listed
    algebraic_loops: str = "error"  # or "iterate"
    loop_tolerance: float = 1e-10
    loop_max_iterations: int = 50
    progress: bool = False

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise SystemStructureError(
                f"experiment.algorithm: {self.algorithm!r} is unknown (choose {' or '.join(ALGORITHMS)})"
            )
        for name in ("step", "stop"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise SystemStructureError(f"experiment.{name}: must be a number, got {v!r}")
        if self.step <= 0:
            raise SystemStructureError(f"experiment.step: must be > 0, got {self.step}")
        if self.stop <= self.start:
            raise SystemStructureError(
                f"experiment.stop: {self.stop} must be after start = {self.start}")
        n = (self.stop - self.start) / self.step
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise SystemStructureError(
                f"experiment.stop: {self.stop - self.start} s is not a whole number of steps "
                f"of {self.step} s")
        if self.output_interval is not None:
            m = self.output_interval / self.step
            if abs(m - round(m)) > 1e-6 * max(1.0, m) or round(m) < 1:
                raise SystemStructureError(
                    f"experiment.output_interval: {self.output_interval} must be a positive "
                    f"whole multiple of the step {self.step}")
        if not (isinstance(self.loop_tolerance, (int, float)) and self.loop_tolerance > 0):
            raise SystemStructureError(
                f"experiment.loop_tolerance: must be > 0, got {self.loop_tolerance!r}")
        if not (isinstance(self.loop_max_iterations, int) and self.loop_max_iterations >= 1):
            raise SystemStructureError(
                f"experiment.loop_max_iterations: must be an integer >= 1, "
                f"got {self.loop_max_iterations!r}")
        if self.algebraic_loops not in ("error", "iterate"):
            raise SystemStructureError(
                f"experiment.algebraic_loops: {self.algebraic_loops!r} is unknown "
                f"(choose error or iterate)")

    @property
    def n_steps(self) -> int:
        return int(round((self.stop - self.start) / self.step))

    @property
    def record_every(self) -> int:
        return 1 if self.output_interval is None else int(round(self.output_interval / self.step))


@dataclass
class Event:
    """At ``time``, set (or add to) a parameter or an input."""

    time: float
    component: str
    variable: str
    value: float
    action: str = "set"  # "set" or "add" (inputs only: a bias on the connected value)
    text: str = ""


@dataclass
class CosimResult:
    """Recorded signals of a co-simulation: ``data[:, 0]`` is time."""

    names: list[str]
    units: list[str]
    data: np.ndarray
    wall_time: float = 0.0
    stats: dict[str, Any] = field(default_factory=dict)
    failure: str | None = None
    paths: dict[str, Path] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return self.data[:, 0]

    def __getitem__(self, name: str) -> np.ndarray:
        """One signal (``"plant.r[1]"``) or a vector (``"plant.r"``, rows x elements)."""
        if name in self.names:
            return self.data[:, self.names.index(name)]
        cols = [i for i, n in enumerate(self.names) if n.startswith(name + "[")]
        if not cols:
            raise KeyError(f"{name!r} was not recorded (recorded: {', '.join(self.names[1:])})")
        return self.data[:, cols]


class _Runtime:
    """A component with its exchange buffers and links, ready for the loop."""

    def __init__(self, comp: Component, spec: ComponentSpec) -> None:
        self.comp = comp
        self.spec = spec
        self.name = comp.name
        self.rate = int(spec.rate)
        self.in_names: list[str] = []
        self.out_names: list[str] = []
        self.inbuf: RealBuffer | None = None
        self.outbuf: RealBuffer | None = None
        self.links: list[tuple[Any, Any, Any]] = []  # (source runtime, src index, dst index)
        self.ft = False
        self.override_set: dict[int, float] = {}
        self.override_add: dict[int, float] = {}

    def gather(self) -> None:
        vals = self.inbuf.values
        for src, si, di in self.links:
            vals[di] = src.outbuf.values[si]
        if self.override_set:
            for i, v in self.override_set.items():
                vals[i] = v
        if self.override_add:
            for i, v in self.override_add.items():
                vals[i] += v

    def evaluate(self) -> None:
        """Feed the current outputs of the sources in and read the outputs
        back (a feedthrough component computes them from those inputs)."""
        self.gather()
        self.comp.write(self.inbuf)
        self.comp.read(self.outbuf)

    def plan(self) -> tuple[Any, Any, Any, Any]:
        """``(gather, write, step, read)`` as the loop calls them: ``gather``
        copies the connected outputs into the input buffer (None when there
        is nothing to copy; the generic one while overrides are active),
        the others are raw FMI calls returning the status."""
        links = [(src.outbuf.values, si, dst) for (src, si, dst) in self.links]
        vals = self.inbuf.values
        if self.override_set or self.override_add:
            gather = self.gather
        elif not links:
            gather = None
        elif len(links) == 1:
            (sv, si, di), = links

            def gather() -> None:
                vals[di] = sv[si]
        elif len(links) == 2:
            (sv1, si1, di1), (sv2, si2, di2) = links

            def gather() -> None:
                vals[di1] = sv1[si1]
                vals[di2] = sv2[si2]
        else:
            def gather() -> None:
                for sv, si, di in links:
                    vals[di] = sv[si]
        write = self.comp.raw_writer(self.inbuf) if self.inbuf.n else None
        read = self.comp.raw_reader(self.outbuf) if self.outbuf.n else None
        return gather, write, self.comp.raw_stepper(), read


def _check(st: int, r: _Runtime, what: str, t: float) -> None:
    if st > 1:
        raise r.comp.fail(r.comp.call_name(what), st, t)


def _evaluate(p: tuple, t: float) -> None:
    """:meth:`_Runtime.evaluate` over a component's raw calls (a plan)."""
    r, g, w, _, rd = p
    if g is not None:
        g()
    if w is not None:
        _check(w(), r, "SetReal", t)
    if rd is not None:
        _check(rd(), r, "GetReal", t)


def _index(idx: list[int]) -> Any:
    """A slice when the indices are contiguous (faster than fancy indexing)."""
    if idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return np.array(idx)


class Execution:
    """Runs a system of components over an experiment."""

    def __init__(self, components: Sequence[ComponentSpec], connections: Sequence[str],
                 settings: Settings, events: Sequence[Event] = (),
                 out_dir: str | Path | None = None, metadata: dict[str, Any] | None = None) -> None:
        self.specs = list(components)
        self.settings = settings
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.events = sorted(events, key=lambda e: e.time)
        self.metadata = metadata or {}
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
            self._build()
        except Exception:
            self.close()
            raise

    # -- set-up -------------------------------------------------------------

    def _build(self) -> None:
        st = self.settings
        rts = {n: _Runtime(c, s) for (n, c), s in zip(self.comps.items(), self.specs)}
        self.rt = rts
        self.parameters = {n: expand_values(rts[n].comp, s.parameters, "parameter")
                           for n, s in zip(rts, self.specs)}
        self.starts = {n: expand_values(rts[n].comp, s.start, "start value")
                       for n, s in zip(rts, self.specs)}
        # signals to record
        self.record: list[tuple[str, str]] = []
        for text in st.record:
            if "." not in text:
                raise SystemStructureError(
                    f"experiment.record: {text!r} is not component.variable")
            c, v = text.split(".", 1)
            if c not in rts:
                raise SystemStructureError(
                    f"experiment.record: {text!r}: no component {c!r} (components: {', '.join(rts)})")
            elems = vector_elements(rts[c].comp, v)
            if not elems:
                raise SystemStructureError(f"experiment.record: {text!r}: "
                                           + rts[c].comp.unknown_variable_message(v))
            for e in elems:
                var = rts[c].comp.variables[e]
                if var.type != "Real":
                    raise SystemStructureError(
                        f"experiment.record: {c}.{e} is {var.type}; only Real signals are recorded")
                self.record.append((c, e))
        # events
        for ev in self.events:
            if ev.component not in rts:
                raise SystemStructureError(
                    f"event {ev.text or ev.variable}: no component {ev.component!r} "
                    f"(components: {', '.join(rts)})")
            comp = rts[ev.component].comp
            var = comp.variables.get(ev.variable)
            if var is None:
                raise SystemStructureError(f"event at t = {ev.time}: "
                                           + comp.unknown_variable_message(ev.variable))
            if ev.action == "add" and var.causality != "input":
                raise SystemStructureError(
                    f"event at t = {ev.time}: add applies to inputs, {ev.component}."
                    f"{ev.variable} is a {var.causality}")
            if ev.action not in ("set", "add"):
                raise SystemStructureError(f"event at t = {ev.time}: action {ev.action!r} is "
                                           f"unknown (set or add)")
            if var.causality not in ("input", "parameter"):
                raise SystemStructureError(
                    f"event at t = {ev.time}: {ev.component}.{ev.variable} is a {var.causality}; "
                    f"only parameters and inputs can be changed")
            if (var.causality == "parameter" and ev.time > st.start
                    and var.variability != "tunable"):
                raise SystemStructureError(
                    f"event at t = {ev.time}: {ev.component}.{ev.variable} is a "
                    f"{var.variability} parameter, which the FMU accepts only before "
                    f"initialization (an event at t = {st.start} sets it there)")
            if ev.action == "add" and not any(
                    c.dst == ev.component and c.dst_var == ev.variable for c in self.connections):
                raise SystemStructureError(
                    f"event at t = {ev.time}: add biases a connected input, and "
                    f"{ev.component}.{ev.variable} is not connected; use set")
        # parameters set by events at the start are set before initialization
        for ev in self.events:
            var = rts[ev.component].comp.variables[ev.variable]
            if var.causality == "parameter" and ev.time <= st.start:
                self.parameters[ev.component][ev.variable] = ev.value
        self.events = [ev for ev in self.events
                       if not (ev.time <= st.start and
                               rts[ev.component].comp.variables[ev.variable].causality
                               == "parameter")]
        for r in rts.values():
            if r.rate > 1 and st.n_steps % r.rate:
                raise SystemStructureError(
                    f"component {r.name}: rate {r.rate} does not divide the {st.n_steps} macro "
                    f"steps of the run (choose a stop time that is a multiple of "
                    f"{r.rate} x {st.step} s)")
        # exchange buffers
        for c in self.connections:
            src, dst = rts[c.src], rts[c.dst]
            if c.src_var not in src.out_names:
                src.out_names.append(c.src_var)
            dst.in_names.append(c.dst_var)
        for c, v in self.record:
            if rts[c].comp.variables[v].causality == "output" and v not in rts[c].out_names:
                rts[c].out_names.append(v)
        for ev in self.events:
            var = rts[ev.component].comp.variables[ev.variable]
            if var.causality == "input" and ev.variable not in rts[ev.component].in_names:
                rts[ev.component].in_names.append(ev.variable)
        # all outputs live in one array: one finiteness check per step
        n_out = sum(len(r.out_names) for r in rts.values())
        self._outputs_c = (ctypes.c_double * max(n_out, 1))()
        self._outputs = np.ctypeslib.as_array(self._outputs_c)[:n_out]
        offset = 0
        for r in rts.values():
            r.inbuf = r.comp.buffer(r.in_names)
            r.outbuf = r.comp.buffer(r.out_names, (self._outputs_c, offset))
            r.out_offset = offset
            offset += len(r.out_names)
        for dst in rts.values():
            pairs: dict[str, tuple[list[int], list[int]]] = {}
            for c in self.connections:
                if c.dst != dst.name:
                    continue
                si, di = pairs.setdefault(c.src, ([], []))
                si.append(rts[c.src].out_names.index(c.src_var))
                di.append(dst.in_names.index(c.dst_var))
            dst.links = [(rts[s], _index(si), _index(di)) for s, (si, di) in pairs.items()]
        self._sources = {r.name: {src.name for src, _, _ in r.links} for r in rts.values()}
        # feedthrough: from ModelStructure, or as the scenario declares
        deps: dict[str, dict[str, list[str]]] = {}
        for n, r in rts.items():
            d = r.comp.outputs_depending_on_inputs()
            if r.spec.feedthrough is not None:
                ins = [k for k, v in r.comp.variables.items() if v.causality == "input"]
                d = {o: (list(ins) if r.spec.feedthrough else []) for o in d}
            deps[n] = {o: [i for i in ins if i in r.in_names] for o, ins in d.items()}
        order, loops = evaluation_order(self.connections, deps,
                                        allow_loops=st.algebraic_loops == "iterate")
        self.loops = loops
        for n in order:
            rts[n].ft = True
        self.ft_order = [rts[n] for n in order]
        if st.order is not None:
            unknown = [n for n in st.order if n not in rts]
            missing = [n for n in rts if n not in st.order]
            if unknown or missing:
                raise SystemStructureError(
                    f"experiment.order: must list every component once "
                    f"(unknown: {unknown or 'none'}, missing: {missing or 'none'})")
            self.gs_order = [rts[n] for n in st.order]
        else:
            self.gs_order = list(rts.values())
        units = [rts[c].comp.variables[v].unit for c, v in self.record]
        self.recorder = Recorder([f"{c}.{v}" for c, v in self.record], units, self.out_dir)
        self._rec_idx = None
        if all(v in rts[c].out_names for c, v in self.record):
            self._rec_idx = np.array([rts[c].out_offset + rts[c].out_names.index(v)
                                      for c, v in self.record], dtype=np.intp)
        row_src = []
        for col, (c, v) in enumerate(self.record, start=1):
            r = rts[c]
            if v in r.out_names:
                row_src.append((col, r.outbuf.values, r.out_names.index(v)))
            else:
                row_src.append((col, r.inbuf.values, r.in_names.index(v)))
        self._row_src = row_src
        self._rec_inputs = [rts[c] for c in dict.fromkeys(
            c for c, v in self.record if v not in rts[c].out_names)]

    # -- the loop -------------------------------------------------------------

    def _propagate(self, k: int = 0) -> None:
        """Evaluate the feedthrough components that sample at macro step
        ``k`` (every ``rate``-th; between their samples their outputs are
        held) in dependency order, iterating over algebraic loops when asked."""
        ft = [r for r in self.ft_order if k % r.rate == 0]
        for r in ft:
            r.evaluate()
        if self.loops:
            st = self.settings
            for _ in range(st.loop_max_iterations):
                before = np.concatenate([r.outbuf.values for r in ft])
                for r in ft:
                    r.evaluate()
                after = np.concatenate([r.outbuf.values for r in ft])
                if np.max(np.abs(after - before), initial=0.0) <= st.loop_tolerance * (
                        1.0 + np.max(np.abs(after), initial=0.0)):
                    return
            raise ComponentError(
                f"algebraic loop over {', '.join(', '.join(l) for l in self.loops)} did not "
                f"converge in {st.loop_max_iterations} fixed-point iterations")

    def _record(self, t: float) -> None:
        row = self.recorder.row
        row[0] = t
        if self._rec_idx is not None:
            row[1:] = self._outputs[self._rec_idx]
        else:
            for r in self._rec_inputs:  # inputs as they stand at t, not as last written
                r.gather()
            for col, vals, i in self._row_src:
                row[col] = vals[i]
        self.recorder.commit()

    def _check_finite(self, t: float) -> None:
        if math.isfinite(self._outputs.sum()):
            return
        for r in self.rt.values():
            vals = r.outbuf.values
            if r.outbuf.n and not math.isfinite(vals.sum()):
                bad = [n for n, x in zip(r.out_names, vals) if not math.isfinite(x)]
                if bad:
                    raise ComponentError(
                        f"signal {r.name}.{bad[0]} is {vals[r.out_names.index(bad[0])]} at "
                        f"t = {t:.9g} s" + (f" (also {', '.join(bad[1:4])})" if len(bad) > 1 else ""))

    def _apply_events(self, t: float) -> bool:
        """Apply events due at ``t``; True if a feedthrough component changed."""
        hit_ft = False
        h = self.settings.step
        while self._next_event < len(self.events) and self.events[self._next_event].time <= t + 1e-9 * h:
            ev = self.events[self._next_event]
            self._next_event += 1
            r = self.rt[ev.component]
            var = r.comp.variables[ev.variable]
            if var.causality == "input":
                i = r.in_names.index(ev.variable)
                (r.override_set if ev.action == "set" else r.override_add)[i] = float(ev.value)
            else:
                r.comp.time = ev.time
                r.comp.set_value(ev.variable, ev.value)
            hit_ft = hit_ft or r.ft
        return hit_ft

    def initialize(self) -> None:
        st = self.settings
        for r in self.rt.values():
            r.comp.instantiate(logging=True)
            r.comp.setup(st.start, st.stop)
            for n, v in {**self.parameters[r.name], **self.starts[r.name]}.items():
                r.comp.set_value(n, v)
            r.comp.enter_initialization()
        self._exchange_all()
        for r in self.rt.values():
            r.comp.exit_initialization()
        self._exchange_all()

    def _exchange_all(self) -> None:
        for r in self.rt.values():
            if not r.ft:
                r.comp.read(r.outbuf)
        self._propagate()
        for r in self.rt.values():
            if not r.ft:
                r.gather()
                r.comp.write(r.inbuf)

    def run(self) -> CosimResult:
        """Initialize, step to ``stop``, terminate; always writes what was recorded."""
        st = self.settings
        h, t0, n = st.step, st.start, st.n_steps
        every = st.record_every
        failure: str | None = None
        k = 0
        self._k = 0
        loop0 = None
        self._next_event = 0
        wall0 = time.perf_counter()
        # a non-finite signal is reported by name (_check_finite), not warned about
        saved_err = np.seterr(invalid="ignore", over="ignore")
        saved_sigint = self._catch_interrupts()
        try:
            try:
                self.initialize()
            except ComponentError as exc:
                raise ComponentError(f"initialization failed: {exc}") from None
            self._apply_events(t0)
            if self.events:
                self._exchange_all()
            self._check_finite(t0)
            self._record(t0)
            loop0 = time.perf_counter()
            rts = list(self.rt.values())
            multirate = any(r.rate > 1 for r in rts)
            gs = st.algorithm == "gauss-seidel"
            progress = _Progress(n) if st.progress else None
            if not multirate and not self.loops:
                step = self._gauss_seidel_plan() if gs else self._jacobi_plan()
                k = self._fast_loop(step, t0, h, n, every, progress)
            for k in range(k, n):
                t = t0 + k * h
                if self.interrupted:
                    raise KeyboardInterrupt
                if self.events and self._next_event < len(self.events):
                    if self._apply_events(t):
                        self._propagate(k)
                self._k = k
                if multirate:
                    # a component of rate n steps over [t_k, t_k + n h] at every
                    # n-th step; its outputs are read when the master gets there
                    due = [r for r in rts if k % r.rate == 0]
                    ready = [r for r in rts if (k + 1) % r.rate == 0]
                else:
                    due = ready = rts
                if gs:
                    self._gauss_seidel_step(due, ready, t, h, k)
                else:
                    for r in due:
                        if not r.ft:
                            r.gather()
                            r.comp.write(r.inbuf)
                    for r in due:
                        r.comp.step(t, h * r.rate)
                    for r in ready:
                        if not r.ft:
                            r.comp.read(r.outbuf)
                self._propagate(k + 1)
                t1 = t0 + (k + 1) * h
                self._check_finite(t1)
                if (k + 1) % every == 0 or k + 1 == n:
                    self._record(t1)
                if progress is not None:
                    progress.update(k + 1)
            k = n
            if progress is not None:
                progress.done()
        except ComponentError as exc:
            failure = str(exc)
            k = self._k
        except KeyboardInterrupt:
            k = self._k
            failure = f"interrupted at t = {t0 + k * h:.9g} s"
        finally:
            np.seterr(**saved_err)
            if saved_sigint is not None:
                signal.signal(signal.SIGINT, saved_sigint)
            end = time.perf_counter()
            wall = end - wall0
            loop = end - loop0 if loop0 is not None else 0.0
            for r in self.rt.values():
                r.comp.terminate()
            data = self.recorder.close(metadata={**self.metadata, "failure": failure,
                                                 "steps_completed": k})
            self.close()
        res = CosimResult(
            names=self.recorder.names, units=self.recorder.units, data=data, wall_time=wall,
            stats={"steps": k, "algorithm": st.algorithm, "step": h, "loop_s": loop,
                   "initialization_s": wall - loop,
                   "feedthrough_order": [r.name for r in self.ft_order]},
            failure=failure, metadata=self.metadata,
            paths={"csv": self.recorder.csv_path, "npz": self.recorder.npz_path}
            if self.recorder.csv_path else {},
        )
        if failure is not None:
            raise SimulationError(failure, res)
        return res

    def _catch_interrupts(self) -> Any:
        """Turn Ctrl-C into a flag the loop checks between steps.

        Raised where it arrives, the KeyboardInterrupt would often land
        inside a Python FMU's own code (pythonfmu FMUs run in this
        interpreter), which reports it as a fatal error of that FMU.  Returns
        the previous handler (None off the main thread, where signals cannot
        be caught)."""
        self.interrupted = False
        if threading.current_thread() is not threading.main_thread():
            return None

        def on_sigint(signum: int, frame: Any) -> None:
            self.interrupted = True

        return signal.signal(signal.SIGINT, on_sigint)

    def _plans(self) -> dict[str, tuple]:
        """``name -> (runtime, gather, write, step, read)`` for the fast loops."""
        return {r.name: (r, *r.plan()) for r in self.rt.values()}

    def _jacobi_plan(self) -> Callable[[float, float, float], None]:
        """One Jacobi step over raw FMI calls (every component at the macro
        rate): inputs of ``t`` in, all step, outputs of ``t + h`` out, then
        the feedthrough components in dependency order."""
        plans = self._plans()
        nonft = [plans[r.name] for r in self.rt.values() if not r.ft]
        writes = [(g, w, r) for r, g, w, _, _ in nonft]
        reads = [(rd, r) for r, _, _, _, rd in nonft if rd is not None]
        steps = [(s, r) for r, _, _, s, _ in plans.values()]
        ft = [plans[r.name] for r in self.ft_order]

        # the status checks are written out: this is the hottest loop
        def step(t: float, h: float, t1: float) -> None:
            for g, w, r in writes:
                if g is not None:
                    g()
                if w is not None:
                    st = w()
                    if st > 1:
                        _check(st, r, "SetReal", t)
            for s, r in steps:
                st = s(t, h, 1)
                if st > 1:
                    _check(st, r, "DoStep", t)
            for rd, r in reads:
                st = rd()
                if st > 1:
                    _check(st, r, "GetReal", t1)
            for r, g, w, _, rd in ft:
                if g is not None:
                    g()
                if w is not None:
                    st = w()
                    if st > 1:
                        _check(st, r, "SetReal", t1)
                if rd is not None:
                    st = rd()
                    if st > 1:
                        _check(st, r, "GetReal", t1)
        return step

    def _gauss_seidel_plan(self) -> Callable[[float, float, float], None]:
        """One Gauss-Seidel step over raw FMI calls, with the semantics of
        :meth:`_gauss_seidel_step`.  At the macro rate the feedthrough
        components to re-evaluate after each component are the same every
        step, so they are listed here once."""
        plans = self._plans()
        order = []
        stepped: list[tuple] = []
        for r in self.gs_order:
            p = plans[r.name]
            if r.ft:
                stepped.append(p)
                order.append((p, []))
                continue
            changed, again = {r.name}, []
            for f in stepped:
                if self._sources[f[0].name] & changed:
                    again.append(f)
                    changed.add(f[0].name)
            order.append((p, again))
        ft = [plans[r.name] for r in self.ft_order]

        def step(t: float, h: float, t1: float) -> None:
            for (r, g, w, s, rd), again in order:
                if r.ft:
                    _check(s(t, h, 1), r, "DoStep", t)
                    continue
                if g is not None:
                    g()
                if w is not None:
                    _check(w(), r, "SetReal", t)
                _check(s(t, h, 1), r, "DoStep", t)
                if rd is not None:
                    _check(rd(), r, "GetReal", t1)
                for f in again:
                    _evaluate(f, t1)
            for p in ft:
                _evaluate(p, t1)
        return step

    def _fast_loop(self, step: Callable[[float, float, float], None], t0: float, h: float,
                   n: int, every: int, progress: Any) -> int:
        """Macro steps with every component at the macro rate and nothing
        looked up per step.  Returns the number of steps done: it hands over
        to the generic loop at the first event."""
        outputs = self._outputs
        isfinite = math.isfinite
        next_event = (self.events[self._next_event].time
                      if self._next_event < len(self.events) else math.inf)
        for k in range(n):
            self._k = k
            t = t0 + k * h
            if t >= next_event - 1e-9 * h:
                return k
            if self.interrupted:
                raise KeyboardInterrupt
            t1 = t0 + (k + 1) * h
            step(t, h, t1)
            if not isfinite(outputs.sum()):
                self._check_finite(t1)
            if (k + 1) % every == 0 or k + 1 == n:
                self._record(t1)
            if progress is not None:
                progress.update(k + 1)
        return n

    def _gauss_seidel_step(self, due: Sequence[_Runtime], ready: Sequence[_Runtime],
                           t: float, h: float, k: int) -> None:
        """Components step in order, each on the freshest outputs.  A
        feedthrough component keeps the inputs of ``t`` for its own step (its
        outputs at ``t`` were computed from them) and is re-evaluated, once
        stepped, whenever a later component updates what it reads (directly
        or through another re-evaluated one) and it samples at ``t + h``.
        A component of rate n is read when the master reaches its time."""
        stepped_ft: list[_Runtime] = []
        sources = self._sources
        due_set = set(id(r) for r in due)
        ready_set = set(id(r) for r in ready)
        for r in self.gs_order:
            if r.ft:
                if id(r) in due_set:
                    r.comp.step(t, h * r.rate)
                if (k + 1) % r.rate == 0:
                    stepped_ft.append(r)
                continue
            if id(r) in due_set:
                r.gather()
                r.comp.write(r.inbuf)
                r.comp.step(t, h * r.rate)
            if id(r) not in ready_set:
                continue
            r.comp.read(r.outbuf)
            changed = {r.name}
            for f in stepped_ft:
                if sources[f.name] & changed:
                    f.evaluate()
                    changed.add(f.name)

    def close(self) -> None:
        for c in getattr(self, "comps", {}).values():
            c.free()
        self.comps = {}


class _Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.every = max(1, n // 100)
        self.t0 = time.perf_counter()

    def update(self, k: int) -> None:
        if k % self.every:
            return
        frac = k / self.n
        el = time.perf_counter() - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  {el:6.1f} s elapsed, {eta:6.1f} s left")
        sys.stderr.flush()

    def done(self) -> None:
        sys.stderr.write("\n")
        sys.stderr.flush()
