"""The 2-SM tracking controller as plain, FMI-free Python: trajectories,
reference velocities, the sliding vector and the control law."""
from .parameters import ControllerParameters, TrajectoryParameters

__all__ = ["ControllerParameters", "TrajectoryParameters"]
