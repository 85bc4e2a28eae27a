"""Jacobi: every component steps on the values of ``t_k``.

Inputs of ``t_k`` are written to every component that steps now (with
their derivatives, on connections that carry them), all step,
the outputs of those that reach ``t_k + h`` are read, then the feedthrough
components are evaluated in dependency order on those outputs.
"""
from __future__ import annotations

from .algorithm import Action, Algorithm, Op


class Jacobi(Algorithm):
    name = "jacobi"

    def program(self, p: int) -> list[Action]:
        due = [s for s in self.slots if p % s.rate == 0]
        plain = [s for s in due if not s.ft]  # a feedthrough one's inputs are set in the settle
        acts: list[Action] = [Op(kind, s) for s in plain for kind in ("gather", "write")]
        acts += [d for s in plain for d in self.derive(s, p, set())]
        acts += [Op("step", s, False, self.h * s.rate) for s in due]
        acts += [Op("read", s, True) for s in self.slots
                 if (p + 1) % s.rate == 0 and not s.ft]
        return acts + self.settle(self.sampling(p + 1))
