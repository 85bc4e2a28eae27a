"""Gauss-Seidel: components step in order, each on the freshest outputs.

A component that is not feedthrough takes the outputs as they stand when
its turn comes (so a later one sees the values of ``t_k + h`` of an earlier
one).  A feedthrough component keeps the inputs of ``t_k`` for its own step
(its outputs at ``t_k`` were computed from them) and, once stepped, is
re-evaluated whenever a later component updates what it reads (directly or
through another re-evaluated one) and it samples at ``t_k + h``.  A
component of rate n is read when the master reaches its time.  The order is
``experiment.order``, else the components as listed.
"""
from __future__ import annotations

from .algorithm import Action, Algorithm, Op, evaluation
from .slot import Slot


class GaussSeidel(Algorithm):
    name = "gauss-seidel"

    def program(self, p: int) -> list[Action]:
        acts: list[Action] = []
        stepped_ft: list[Slot] = []  # feedthrough components that sample at t_k+1
        read_now: set[str] = set()  # read at t_k+1 earlier in this step
        for s in self.order:
            due, ready = p % s.rate == 0, (p + 1) % s.rate == 0
            if s.ft:
                acts += [Op("step", s, False, self.h * s.rate)] if due else []
                stepped_ft += [s] if ready else []
                continue
            if due:
                acts += [Op("gather", s), Op("write", s), *self.derive(s, p, read_now),
                         Op("step", s, False, self.h * s.rate)]
            if ready:
                acts.append(Op("read", s, True))
                acts += self._again(s, stepped_ft)
                read_now.add(s.name)
        return acts + self.settle(self.sampling(p + 1))

    @staticmethod
    def _again(s: Slot, stepped_ft: list[Slot]) -> list[Action]:
        """The re-evaluations after ``s`` was read: each stepped feedthrough
        component that reads ``s``, or one re-evaluated before it."""
        acts: list[Action] = []
        changed = {s.name}
        for f in stepped_ft:
            if f.sources & changed:
                acts += evaluation(f)
                changed.add(f.name)
        return acts
