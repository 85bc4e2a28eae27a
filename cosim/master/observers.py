"""Observers: what watches a run without the loop knowing how.

The execution calls :meth:`Observer.started` once the system is initialized
(with the state at the start time), :meth:`Observer.step_complete` after
every macro step (or only at every ``step_interval``-th, when it says so),
and :meth:`Observer.ended` when the run stops, whatever the reason.  An
observer that defines :meth:`Observer.wrap_call` sees every FMU call the
algorithm makes (it returns the call to make instead, as FMPy's
``fmi_call_logger`` does); the steps then run in the Python loop, unless
the observer says that all it wants of the calls is their number or the
time inside them (:attr:`Observer.watches_calls`): a loop that counts and
times its own calls, as the compiled loop does, gives it those through
:meth:`Observer.calls_made` instead.  Recording (``recorder.py``), the
progress line and call counting are observers.
"""
from __future__ import annotations

import sys
import time
from typing import Any, Callable

from ..progress import progress_bar

#: the running :class:`~cosim.master.execution.Execution` (it imports this module)
Execution = Any


class Observer:
    """Base class: every hook does nothing."""

    #: :meth:`step_complete` is needed only at the steps ``k`` that are
    #: multiples of this and at the last step; the compiled loop runs the
    #: steps in between without returning to Python (1: at every step)
    step_interval: int = 1

    def started(self, ex: Execution, t: float) -> None:
        """The system is initialized at ``t`` (the start time)."""

    def step_complete(self, k: int, t: float) -> None:
        """Macro step ``k`` is done; the system stands at ``t``."""

    def ended(self, ex: Execution, steps: int, failure: str | None) -> None:
        """The run stopped after ``steps`` macro steps (``failure`` says why, if it failed)."""

    #: set to a method ``wrap_call(component, function, call) -> call`` to see FMU calls
    wrap_call: Callable[[str, str, Callable[..., int]], Callable[..., int]] | None = None

    #: what :meth:`wrap_call` takes of the calls when that is all it does:
    #: ``"count"`` (how many, by FMI function) or ``"time"`` (also the wall
    #: time inside them); a loop that makes its calls without the wrappers
    #: reports them to :meth:`calls_made`.  None: it needs the calls themselves.
    watches_calls: str | None = None

    def calls_made(self, by_function: dict[str, int], seconds: float) -> None:
        """Calls made without :meth:`wrap_call`: their number by FMI
        function, and the wall time inside them (0 unless
        :attr:`watches_calls` is ``"time"``)."""


class Progress(Observer):
    """The run's progress line on stderr (:func:`cosim.progress.progress_bar`):
    macro steps done and left, the rate and the time left, refreshed at
    every percent.

    A stream that stops taking writes (the terminal was closed: EIO, a
    closed pipe) ends the bar, not the run."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream or sys.stderr
        self.bar: Any = None

    def started(self, ex: Execution, t: float) -> None:
        self.n = ex.settings.n_steps
        self.step_interval = max(1, self.n // 100)
        self.done = 0
        self._write(lambda: setattr(self, "bar", progress_bar(
            self.n, "co-simulation", "step", self.stream, show=True, unit_scale=True)))

    def step_complete(self, k: int, t: float) -> None:
        if self.bar is not None and (k % self.step_interval == 0 or k == self.n):
            self._write(lambda: self.bar.update(k - self.done))
            self.done = k

    def ended(self, ex: Execution, steps: int, failure: str | None) -> None:
        if self.bar is not None:
            self._write(self.bar.close)
            self.bar = None

    def _write(self, write: Callable[[], Any]) -> None:
        try:
            write()
        except (OSError, ValueError):  # ValueError: the stream was closed
            if self.bar is not None:
                self.bar.disable = True  # tqdm writes nothing more, not even at exit
            self.bar = None


class CallCounter(Observer):
    """Counts the FMU calls of a run (one batched set, get or step is one
    call); ``by_function`` splits the count by FMI function."""

    watches_calls = "count"

    def __init__(self) -> None:
        self.count = 0
        self.by_function: dict[str, int] = {}

    def calls_made(self, by_function: dict[str, int], seconds: float) -> None:
        for function, n in by_function.items():
            self.count += n
            self.by_function[function] = self.by_function.get(function, 0) + n

    def wrap_call(self, component: str, function: str,
                  call: Callable[..., int]) -> Callable[..., int]:
        self.by_function.setdefault(function, 0)

        def counted(*args: Any) -> int:
            self.count += 1
            self.by_function[function] += 1
            return call(*args)
        return counted


class CallTimer(Observer):
    """Wall time spent inside FMU calls, and how many calls."""

    watches_calls = "time"

    def __init__(self) -> None:
        self.seconds = 0.0
        self.calls = 0

    def calls_made(self, by_function: dict[str, int], seconds: float) -> None:
        self.seconds += seconds
        self.calls += sum(by_function.values())

    def wrap_call(self, component: str, function: str,
                  call: Callable[..., int]) -> Callable[..., int]:
        clock = time.perf_counter

        def timed(*args: Any) -> int:
            t = clock()
            try:
                return call(*args)
            finally:
                self.seconds += clock() - t
                self.calls += 1
        return timed
