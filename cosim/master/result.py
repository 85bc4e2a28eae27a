"""What a co-simulation returns, and the errors that carry it when the run
stopped on a fault or a signal."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CosimError


def _index(suffix: str) -> tuple[int, ...] | None:
    """``(1,)`` of ``"[1]"``, ``(2, 3)`` of ``"[2,3]"``; None for anything else."""
    if not (suffix.startswith("[") and suffix.endswith("]")):
        return None
    try:
        return tuple(int(x) for x in suffix[1:-1].split(","))
    except ValueError:
        return None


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

    def unit(self, name: str) -> str:
        """The unit of a recorded signal (``""`` when the FMU declares none)."""
        return self.units[self.names.index(name)]

    def __getitem__(self, name: str) -> np.ndarray:
        """One signal (``"plant.r[1]"``) or a vector (``"plant.r"``, rows x elements)."""
        if not isinstance(name, str):
            raise KeyError(f"{name!r}: a signal is named by a string (\"plant.r\", "
                           f"\"plant.r[1]\")")
        if name in self.names:
            return self.data[:, self.names.index(name)]
        cols = sorted((_index(n[len(name):]), i) for i, n in enumerate(self.names)
                      if n.startswith(name + "[") and _index(n[len(name):]) is not None)
        if not cols:
            raise KeyError(f"{name!r} was not recorded (recorded: {', '.join(self.names[1:])})")
        return self.data[:, [i for _, i in cols]]


class SimulationError(CosimError):
    """The run stopped on a fault; ``result`` holds what was computed."""

    def __init__(self, message: str, result: CosimResult) -> None:
        super().__init__(message)
        self.result = result


class Interrupted(SimulationError):
    """The run was stopped by a signal (Ctrl-C, SIGTERM, SIGHUP) between two
    steps; ``signum`` is the signal, so a caller that runs many simulations
    can stop instead of going on to the next."""

    def __init__(self, message: str, result: CosimResult, signum: int) -> None:
        super().__init__(message, result)
        self.signum = signum
