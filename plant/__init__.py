"""The AUV as plain, FMI-free Python: quaternion algebra, kinematics and
dynamics, the actuator, parameter sets, and their stepping with the shared
integrators of :mod:`numerics.integrators`."""
from .parameters import (
    ActuatorParameters,
    DisturbanceParameters,
    ParameterError,
    VehicleParameters,
)

__all__ = ["ActuatorParameters", "DisturbanceParameters", "ParameterError", "VehicleParameters"]
