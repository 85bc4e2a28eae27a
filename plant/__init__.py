"""The AUV as plain, FMI-free Python: quaternion algebra, kinematics and
dynamics, the actuator, parameter sets and integrators."""
from .parameters import (
    ActuatorParameters,
    DisturbanceParameters,
    ParameterError,
    VehicleParameters,
)

__all__ = ["ActuatorParameters", "DisturbanceParameters", "ParameterError", "VehicleParameters"]
