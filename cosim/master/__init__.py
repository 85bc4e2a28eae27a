"""The co-simulation master: the execution owns time and the loop; an
algorithm (Jacobi, Gauss-Seidel) describes how the components step and
exchange their values over a macro step, once, as a program both loops run;
manipulators apply timed events; observers record, show progress and count
calls."""
from .algorithm import Algorithm
from .execution import ALGORITHMS, Execution
from .gauss_seidel import GaussSeidel
from .jacobi import Jacobi
from .manipulators import Manipulator, TimedEvents
from .observers import CallCounter, CallTimer, Observer, Progress
from .recorder import Recorder, RecordingError, RecordingObserver
from .result import CosimResult, Interrupted, SimulationError

__all__ = ["Algorithm", "ALGORITHMS", "Execution", "GaussSeidel", "Jacobi", "Manipulator",
           "TimedEvents", "CallCounter", "CallTimer", "Observer", "Progress", "Recorder",
           "RecordingObserver", "CosimResult", "Interrupted", "RecordingError", "SimulationError"]
