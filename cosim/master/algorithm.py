"""What an algorithm is: how the slots step and exchange over one macro step.

An algorithm describes a macro step once, as a program: the list of
actions (:class:`Op`: gather, write, step, read; ``Derive`` of
:mod:`cosim.master.derivatives`: input derivatives; :class:`Iterate`: an
algebraic loop's fixed point) that :meth:`Algorithm.program` returns for the
steps ``k = p mod period``.  The compiled loop translates that program into
its ops (:mod:`cosim.master.native`); the Python loop runs the same program
turned once into straight-line Python calls (:mod:`cosim.master.interpreter`).
Multi-rate is inside the program: a component of rate n steps over
``[t_k, t_k + n h]`` at every n-th step and is read when the master reaches
``t_k + n h``; the steps of a run repeat with the period ``lcm(rates)``,
and each phase of that period is planned once, on first use.  Feedthrough
components are evaluated after the step in dependency order
(:meth:`Algorithm.settle`), iterated to a fixed point when the system has
algebraic loops and the experiment says ``iterate``.
"""
from __future__ import annotations

import abc
import math
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from ..fmi import ComponentError
from ..system.settings import Settings
from .derivatives import Derive, derivative_links
from .interpreter import python_step
from .slot import CallWrapper, Calls, Slot


class Op(NamedTuple):
    """One action of a macro step: ``kind`` is ``"gather"`` (the connected
    outputs and the events' values into the slot's inputs), ``"write"``
    (its inputs into the FMU), ``"step"`` (from ``t_k`` over ``h``) or
    ``"read"`` (its outputs); ``at_end``: the call belongs to ``t_k+1``
    (the time its error names)."""

    kind: str
    slot: Slot
    at_end: bool = False
    h: float = 0.0


class Iterate(NamedTuple):
    """The evaluation of the feedthrough ``slots`` repeated until their
    outputs settle (algebraic loops iterated; the Python loop runs it)."""

    kind: str  # "iterate"
    slots: tuple[Slot, ...]


#: what a program lists
Action = Op | Derive | Iterate


class Algorithm(abc.ABC):
    """Base of the coupling algorithms: a subclass writes :meth:`program`."""

    name = ""

    def __init__(self, slots: Sequence[Slot], ft_order: Sequence[Slot],
                 loops: Sequence[Sequence[str]], settings: Settings,
                 order: Sequence[Slot] | None = None) -> None:
        self.slots = list(slots)
        self.ft_order = list(ft_order)
        self.loops = [list(loop) for loop in loops]
        self.settings = settings
        self.order = list(order) if order is not None else list(self.slots)
        self.h = settings.step
        self.period = math.lcm(*(s.rate for s in self.slots)) if self.slots else 1
        self.calls: dict[str, Calls] = {}
        self._actions: dict[int, list[Action]] = {}
        self._phases: dict[int, Callable[[float, float], None]] = {}
        self.derivatives: dict[str, Any] | None = None

    @abc.abstractmethod
    def program(self, p: int) -> list[Action]:
        """The actions of the macro steps ``k = p mod period``, in order.
        A program may list a gather, write or read of a slot with nothing
        to move: :meth:`actions` drops it."""

    def plan(self, wrap: CallWrapper | None = None) -> None:
        """Take the raw calls of every slot (through ``wrap``) and forget the
        planned phases (again after a timed event changed an input)."""
        self.calls = {s.name: s.calls(wrap) for s in self.slots}
        if self.derivatives is None:  # once: an event re-plans, the links keep their samples
            self.derivatives = derivative_links(self.slots, self.settings)
        self._actions, self._phases = {}, {}

    def actions(self, p: int) -> list[Action]:
        """:meth:`program` of phase ``p`` without the calls that move
        nothing (both loops run this list)."""
        acts = self._actions.get(p)
        if acts is None:
            acts = self._actions[p] = [a for a in self.program(p) if self._moves(a)]
        return acts

    def _moves(self, a: Action) -> bool:
        """Whether ``a`` makes a call (an action of an unknown kind is kept,
        for the loop to refuse by name)."""
        return not isinstance(a, Op) or getattr(self.calls[a.slot.name], a.kind, a) is not None

    def phase(self, k: int) -> Callable[[float, float], None]:
        """Macro step ``k`` in Python, ``run(t_k, t_k+1)`` (made on first use)."""
        p = k % self.period
        run = self._phases.get(p)
        if run is None:
            run = self._phases[p] = python_step(self.actions(p), self)
        return run

    def run(self, actions: Sequence[Action], t: float) -> None:
        """``actions`` at ``t`` (initialization, events), in Python."""
        python_step([a for a in actions if self._moves(a)], self)(t, t)

    def fixed_point(self, it: Iterate) -> Callable[[float], None]:
        """``iterate(t)``: the evaluation of ``it.slots`` repeated until
        their outputs change by no more than the loop tolerance."""
        sweep = python_step([a for s in it.slots for a in evaluation(s) if self._moves(a)], self)
        outputs = [s.outbuf.values for s in it.slots]
        st = self.settings

        def iterate(t: float) -> None:
            for _ in range(st.loop_max_iterations):
                before = np.concatenate(outputs)
                sweep(t, t)
                after = np.concatenate(outputs)
                if np.max(np.abs(after - before), initial=0.0) <= st.loop_tolerance * (
                        1.0 + np.max(np.abs(after), initial=0.0)):
                    return
            raise ComponentError(
                f"algebraic loop over {', '.join(', '.join(loop) for loop in self.loops)} did "
                f"not converge in {st.loop_max_iterations} fixed-point iterations")
        return iterate

    # -- what the programs share ------------------------------------------------------

    def derive(self, s: Slot, p: int, read_now: set[str]) -> list[Derive]:
        """The input derivatives of ``s`` before its step at phase ``p``:
        ``delta`` is how far the source's outputs are ahead of the target's
        step start (``h`` for a source read at ``t_k+1`` earlier in this
        step, ``-j h`` for a slower source last read ``j`` steps ago)."""
        out = []
        for link in self.derivatives.get(s.name, ()):
            src = link.src
            delta = self.h if src.name in read_now else -(p % src.rate) * self.h
            out.append(Derive("derive", s, link, delta))
        return out

    def sampling(self, k: int) -> list[Slot]:
        """The feedthrough components that sample at step ``k``, in order."""
        return [s for s in self.ft_order if k % s.rate == 0]

    def settle(self, fts: Sequence[Slot]) -> list[Action]:
        """Evaluate ``fts`` in order at ``t_k+1``; iterate to a fixed point
        over algebraic loops."""
        acts: list[Action] = [a for s in fts for a in evaluation(s)]
        if self.loops and fts:
            acts.append(Iterate("iterate", tuple(fts)))
        return acts

    def propagate(self, k: int, t: float) -> None:
        """Evaluate the feedthrough components that sample at step ``k`` (after
        an event changed one of them)."""
        self.run(self.settle(self.sampling(k)), t)

    def exchange(self, t: float) -> None:
        """Outputs out, feedthrough evaluated, inputs in: every component
        (at initialization)."""
        plain = [s for s in self.slots if not s.ft]
        self.run([Op("read", s) for s in plain] + self.settle(self.sampling(0))
                 + [Op(kind, s) for s in plain for kind in ("gather", "write")], t)


def evaluation(s: Slot) -> list[Op]:
    """A feedthrough component evaluated at ``t_k+1``: inputs in, outputs out."""
    return [Op("gather", s, True), Op("write", s, True), Op("read", s, True)]
