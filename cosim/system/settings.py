"""Experiment settings and timed events of a co-simulation: what a scenario
file's ``[experiment]`` table and ``[[events]]`` say, checked once, where
they are made."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .structure import SystemStructureError, got, is_number, is_whole, shown

#: the coupling algorithms' names (their classes: :data:`cosim.master.ALGORITHMS`,
#: a layer above, keyed by these)
ALGORITHMS = ("jacobi", "gauss-seidel")
LOOP_HANDLING = ("error", "iterate")

#: macro steps a run may take unless ``max_steps`` is raised: 1e8 steps of a
#: small system take hours and a recording of every step gigabytes, which
#: is rarely what a mistyped step (1e-12 s for 1e-2 s) meant
MAX_STEPS = 100_000_000
#: the highest input-derivative order the master passes
MAX_DERIVATIVE_ORDER = 3


def _bad(name: str, message: str) -> SystemStructureError:
    return SystemStructureError(f"experiment.{name}: {message}", ("experiment", name))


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
    max_steps: int = MAX_STEPS  # a longer run is refused (raise it to mean one)
    #: input derivatives passed on each connection whose source serves output
    #: derivatives and whose target interpolates its inputs, up to this order
    #: (and the lower of the two FMUs' orders); 0 passes values only
    derivative_order: int = 0
    #: for sources that serve no derivatives: estimate them from the source's
    #: last samples, up to this order (0: none; 1 or 2), never above
    #: derivative_order; a table {component = order} sets it per source
    extrapolation: int | dict[str, int] = 0
    fmu_logging: bool = False  # instantiate the FMUs with debug logging on (slower)

    def __post_init__(self) -> None:
        for name in ("start", "stop", "step"):
            v = getattr(self, name)
            if not (is_number(v) and math.isfinite(v)):
                raise _bad(name, f"must be a finite number of seconds, {got(v)}")
            setattr(self, name, float(v))
        if self.step <= 0:
            raise _bad("step", f"must be > 0 s, got {shown(self.step)}")
        if self.stop <= self.start:
            raise _bad("stop", f"{shown(self.stop)} s must be after start = "
                               f"{shown(self.start)} s")
        if not is_whole(self.max_steps, 1):
            raise _bad("max_steps", f"must be a whole number >= 1, {got(self.max_steps)}")
        self.max_steps = int(self.max_steps)
        self._check_steps()
        self._check_recording()
        self._check_coupling()
        if not isinstance(self.progress, bool):
            raise _bad("progress", f"must be true or false, {got(self.progress)}")
        if not isinstance(self.fmu_logging, bool):
            raise _bad("fmu_logging", f"must be true or false, {got(self.fmu_logging)}")
        if not is_whole(self.derivative_order, 0) or self.derivative_order > MAX_DERIVATIVE_ORDER:
            raise _bad("derivative_order", f"must be a whole number from 0 to "
                                           f"{MAX_DERIVATIVE_ORDER} (0: values only), "
                                           f"{got(self.derivative_order)}")
        self.derivative_order = int(self.derivative_order)
        self._check_extrapolation()

    def _check_recording(self) -> None:
        if self.output_interval is not None:
            self._check_output_interval()
        if not (isinstance(self.record, (list, tuple))
                and all(isinstance(x, str) for x in self.record)):
            raise _bad("record", f'must be a list of "component.variable" strings '
                                 f'(["plant.r", "controller.cmd"]), {got(self.record)}')
        self.record = list(self.record)
        for text in self.record:
            comp, dot, var = text.partition(".")
            if not (comp and dot and var):
                raise _bad("record", f"{shown(text)} is not component.variable "
                                     f'(e.g. "plant.r")')

    def _check_coupling(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise _bad("algorithm", f"{shown(self.algorithm)} is unknown (choose "
                                    f"{' or '.join(map(shown, ALGORITHMS))})")
        if self.order is not None:
            if not (isinstance(self.order, (list, tuple))
                    and all(isinstance(x, str) for x in self.order)):
                raise _bad("order", f"must be a list of component names, in the order "
                                    f"Gauss-Seidel steps them, {got(self.order)}")
            self.order = list(self.order)
            twice = sorted({n for n in self.order if self.order.count(n) > 1})
            if twice:
                raise _bad("order", f"lists {', '.join(twice)} more than once; "
                                    f"name every component once")
        if self.algebraic_loops not in LOOP_HANDLING:
            raise _bad("algebraic_loops", f"{shown(self.algebraic_loops)} is unknown "
                                          f"(choose {' or '.join(map(shown, LOOP_HANDLING))})")
        if not (is_number(self.loop_tolerance) and math.isfinite(self.loop_tolerance)
                and self.loop_tolerance > 0):
            raise _bad("loop_tolerance", f"must be a finite number > 0, "
                                         f"{got(self.loop_tolerance)}")
        if not is_whole(self.loop_max_iterations, 1):
            raise _bad("loop_max_iterations", f"must be a whole number >= 1, "
                                              f"{got(self.loop_max_iterations)}")
        self.loop_max_iterations = int(self.loop_max_iterations)

    def _check_extrapolation(self) -> None:
        x = self.extrapolation
        table = x if isinstance(x, dict) else {"": x}
        for comp, order in table.items():
            name = f"extrapolation.{comp}" if comp else "extrapolation"
            if not isinstance(comp, str) or not is_whole(order, 0) or order > 2:
                raise _bad(name, f"must be 0, 1 or 2 (the order of the derivatives estimated "
                                 f"from past samples), or a table {{component = order}}, "
                                 f"{got(order)}")
        self.extrapolation = ({k: int(v) for k, v in x.items()} if isinstance(x, dict)
                              else int(x))

    def extrapolation_of(self, component: str) -> int:
        """The extrapolation order for connections from ``component``."""
        x = self.extrapolation
        return min(x.get(component, 0) if isinstance(x, dict) else x, self.derivative_order)

    def _check_steps(self) -> None:
        """The run is a whole number of steps, at least one and at most
        ``max_steps``; the estimate is printed when it is too long.  The
        times of the grid must be representable: where floating point
        resolves less than a thousandth of the step, ``start + k h`` would lose
        the grid to rounding (at 1e15 s the spacing of doubles is 0.125 s)."""
        span = self.stop - self.start
        n = span / self.step
        if not n <= self.max_steps:  # also an overflow to inf
            allow = (f", or if you mean it set experiment.max_steps = {math.ceil(n)} "
                     f"(--set experiment.max_steps={math.ceil(n)})" if n < 2**53 else "")
            raise _bad("step", f"{shown(self.step)} s from start = {shown(self.start)} s to "
                               f"stop = {shown(self.stop)} s is {n:.3g} macro steps, more than "
                               f"max_steps = {self.max_steps:.3g}; choose a larger step or a "
                               f"shorter run{allow}")
        if round(n) < 1:
            raise _bad("step", f"{shown(self.step)} s is longer than the run "
                               f"({shown(span)} s from start to stop); choose a step of at "
                               f"most {shown(span)} s")
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise _bad("stop", f"{shown(span)} s from start to stop is not a whole number "
                               f"of steps of {shown(self.step)} s ({n:.6g}); choose a stop "
                               f"time of {shown(self.start + round(n) * self.step)} s or a "
                               f"step that divides the run")
        far = max(abs(self.start), abs(self.stop))
        resolution = math.ulp(far)
        if resolution > 1e-3 * self.step:
            key = "start" if abs(self.start) >= abs(self.stop) else "stop"
            raise _bad(key, f"{shown(getattr(self, key))} s: floating point resolves times "
                            f"there only to {resolution:.3g} s, more than a thousandth of the "
                            f"step {shown(self.step)} s, so the time grid would be lost to "
                            f"rounding; move the time origin (start at 0) or choose a step of "
                            f"at least {resolution * 1e3:.3g} s")

    def _check_output_interval(self) -> None:
        v = self.output_interval
        if not (is_number(v) and math.isfinite(v) and v > 0):
            raise _bad("output_interval", f"must be a number of seconds > 0, a whole multiple "
                                          f"of the step {shown(self.step)} s (or left out: "
                                          f"every step), {got(v)}")
        self.output_interval = float(v)
        span = self.stop - self.start
        if v > span * (1 + 1e-9):
            raise _bad("output_interval", f"{shown(v)} s is longer than the run ({shown(span)} "
                                          f"s): only the start and the end would be recorded; "
                                          f"choose at most {shown(span)} s, or leave it out to "
                                          f"record every step")
        m = v / self.step
        if abs(m - round(m)) > 1e-6 * max(1.0, m) or round(m) < 1:
            raise _bad("output_interval", f"{shown(v)} s must be a whole multiple of the "
                                          f"step {shown(self.step)} s")

    @property
    def n_steps(self) -> int:
        return int(round((self.stop - self.start) / self.step))

    @property
    def record_every(self) -> int:
        return 1 if self.output_interval is None else int(round(self.output_interval / self.step))


#: what an event does to its variable
ACTIONS = ("set", "add")


@dataclass
class Event:
    """At ``time``, set (or add to) a parameter or an input.  Checked here on
    its own; against the FMUs and the experiment by the execution's
    manipulator (:mod:`cosim.master.manipulators`)."""

    time: float
    component: str
    variable: str
    value: Any  # of the variable's type: a number for Real (NaN allowed, to inject a fault)
    action: str = "set"  # "set" or "add" (inputs only: a bias on the connected value)
    text: str = ""
    index: int | None = None  # position among the scenario's [[events]], for messages

    def __post_init__(self) -> None:
        where = self.text or f"event at t = {shown(self.time)}"
        key = ("events", self.index) if self.index is not None else None
        if not (is_number(self.time) and math.isfinite(self.time)):
            raise SystemStructureError(
                f"{where}: time must be a finite number of seconds, {got(self.time)}", key)
        self.time = float(self.time)
        if self.action not in ACTIONS:
            raise SystemStructureError(
                f"{where}: action {shown(self.action)} is unknown (set or add)", key)
        if not (isinstance(self.value, (str, bool)) or is_number(self.value)):
            raise SystemStructureError(
                f"{where}: the value must be a number, a string or true/false (one "
                f"variable per entry: \"plant.tau[1]\" = 20.0), {got(self.value)}", key)
        if self.action == "add" and not is_number(self.value):
            raise SystemStructureError(
                f"{where}: add takes a number (a bias on the input), {got(self.value)}", key)
