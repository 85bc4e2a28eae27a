"""Disturbance FMU: ``delta_i(t) = amplitude_i (1 - cos(omega_i t))``,
:func:`plant.dynamics.disturbance` evaluated at the communication points
(``t0`` after initialization, ``t + h`` after a step).
"""
from __future__ import annotations

from pathlib import Path

from fmus._runtime import provide_packages

provide_packages(str(Path(__file__).resolve().parent))

from fmus.slave import OUTPUT, PARAMETER, PortSlave  # noqa: E402
from plant.dynamics import disturbance  # noqa: E402
from plant.parameters import DisturbanceParameters  # noqa: E402

FORCE_UNITS = ["N"] * 3 + ["N.m"] * 3
DOF = ["surge", "sway", "heave", "roll", "pitch", "yaw"]


class Disturbance(PortSlave):
    """Force/torque disturbance source (docs/design.md section 3, reproducing Fig. 1)."""

    description = "Force/torque disturbance delta_i(t) = A_i (1 - cos(omega_i t))"
    LAZY = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.delta = self.reals("delta", 6, OUTPUT, FORCE_UNITS, "disturbance force/torque",
                                initial="calculated", labels=DOF)
        for name in self.vr:
            self.depends_on[name] = []
        d = DisturbanceParameters()
        self.amplitude = self.reals("amplitude", 6, PARAMETER, FORCE_UNITS, "amplitude A_i",
                                    d.amplitude, labels=DOF)
        self.omega = self.reals("omega", 6, PARAMETER, "rad/s", "angular frequency omega_i",
                                d.omega, labels=DOF)
        self.ports_done()

    def initialize(self) -> None:
        v = self.v
        self.d = DisturbanceParameters(amplitude=v[self.amplitude], omega=v[self.omega]).packed()

    def outputs(self) -> None:
        self.v[self.delta] = disturbance(self.time, self.d)

    def step(self, t: float, h: float) -> bool:
        return True  # the outputs at t + h are computed when read
