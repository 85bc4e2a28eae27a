"""Experiment settings and timed events of a co-simulation: what a scenario
file's ``[experiment]`` table and ``[[events]]`` say, checked once, where
they are made."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .structure import SystemStructureError

ALGORITHMS = ("jacobi", "gauss-seidel")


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
