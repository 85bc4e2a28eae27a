"""What a co-simulation returns, and the errors that carry it when the run
stopped on a fault or a signal."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CosimError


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
        if name in self.names:
            return self.data[:, self.names.index(name)]
        cols = [i for i, n in enumerate(self.names) if n.startswith(name + "[")]
        if not cols:
            raise KeyError(f"{name!r} was not recorded (recorded: {', '.join(self.names[1:])})")
        return self.data[:, cols]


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
