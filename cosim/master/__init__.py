"""The co-simulation master: the execution owns time and the loop; an
algorithm (Jacobi, Gauss-Seidel) describes how the components step and
exchange their values over a macro step, once, as a program both loops run;
manipulators apply timed events; observers record, show progress and count
calls."""
from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_names

#: each public name and the module that defines it, imported when the name is
#: first used: a submodule (the CSV writer the
#: monolithic reference shares) imports without FMI and the rest of the master
_WHERE = {
    "Algorithm": ".algorithm",
    "ALGORITHMS": ".execution", "Execution": ".execution",
    "GaussSeidel": ".gauss_seidel",
    "Jacobi": ".jacobi",
    "Manipulator": ".manipulators", "TimedEvents": ".manipulators",
    "CallCounter": ".observers", "CallTimer": ".observers", "Observer": ".observers",
    "Progress": ".observers",
    "Recorder": ".recorder", "RecordingError": ".recorder", "RecordingObserver": ".recorder",
    "CosimResult": ".result", "Interrupted": ".result", "SimulationError": ".result",
}
__all__ = list(_WHERE)

if TYPE_CHECKING:  # the same names, for readers, checkers and the API pages
    from .algorithm import Algorithm
    from .execution import ALGORITHMS, Execution
    from .gauss_seidel import GaussSeidel
    from .jacobi import Jacobi
    from .manipulators import Manipulator, TimedEvents
    from .observers import CallCounter, CallTimer, Observer, Progress
    from .recorder import Recorder, RecordingError, RecordingObserver
    from .result import CosimResult, Interrupted, SimulationError

__getattr__, __dir__ = lazy_names(globals(), _WHERE)
