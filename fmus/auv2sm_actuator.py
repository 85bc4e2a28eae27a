"""Actuator FMU: ``tau_dot = H tau + cmd``, eq. (18), diagonal Hurwitz ``H``.

``cmd[1..6]`` is held over a communication step; ``tau`` is the state
(no direct feedthrough), advanced by :class:`plant.stepping.Stepper`.  The
output derivatives (``fmi2GetRealOutputDerivatives``, up to order 3) are
exact for the coming step once ``cmd`` is set: ``tau' = H tau + cmd``,
``tau^(k) = H tau^(k-1)``.

Model exchange: the state ``tau``, its derivative ``der(tau[i])`` is
:func:`plant.dynamics.actuator_rhs`, the right-hand side the co-simulation
stepper integrates, with ``cmd`` as it stands.
"""
from __future__ import annotations

from pathlib import Path

from fmus._runtime import provide_packages

provide_packages(str(Path(__file__).resolve().parent))

from fmus.fastpath import DERIVATIVES, STEP, Table  # noqa: E402
from fmus.slave import INPUT, MAX_ORDER, OUTPUT, PARAMETER, PortSlave  # noqa: E402
from plant import ckernels  # noqa: E402
from plant.dynamics import actuator_output_derivatives, actuator_rhs  # noqa: E402
from numerics.integrators import FIXED_STEP  # noqa: E402
from plant.parameters import ActuatorParameters, ParameterError  # noqa: E402
from plant.stepping import ACTUATOR, Stepper  # noqa: E402

FORCE_UNITS = ["N"] * 3 + ["N.m"] * 3
DOF = ["surge", "sway", "heave", "roll", "pitch", "yaw"]
#: nominal value of the state tau (N, N m; TEST 3: |tau| < 240)
NOMINAL = 100.0


class Actuator(PortSlave):
    """First-order actuator (18) between the controller's ``cmd`` and ``tau``."""

    description = "Actuator dynamics tau_dot = H tau + cmd (Bartolini & Pisano, eq. 18)"

    RESTORE = ("y",)
    OUTPUT_DERIVATIVES = MAX_ORDER
    SYSTEM = ACTUATOR

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.cmd = self.reals("cmd", 6, INPUT, ["N/s"] * 3 + ["N.m/s"] * 3,
                              "controller command (rate of the force/torque)", labels=DOF)
        self.tau = self.reals("tau", 6, OUTPUT, FORCE_UNITS, "force/torque applied to the vehicle",
                              initial="exact", labels=DOF)
        self.H = self.reals("H", 6, PARAMETER, "1/s", "diagonal of H (Hurwitz: every entry < 0)",
                            ActuatorParameters().H, labels=DOF, max=0.0)
        self.string("solver", "dopri5", "fixed-step integrator per communication step: "
                    + ", ".join(FIXED_STEP))
        self.derivative_outputs = list(range(self.tau.start, self.tau.stop))
        der = self.continuous_states(self.tau, ["N/s"] * 3 + ["N.m/s"] * 3, NOMINAL)
        for i, vr in enumerate(range(der.start, der.stop), 1):  # H diagonal: (18) row by row
            self.depends_on[self.vars[vr].name] = [f"tau[{i}]", f"cmd[{i}]"]
        self.ports_done()
        self.y = self.v[self.tau]
        self.u = self.v[self.cmd]

    def initialize(self) -> None:
        self.actuator = ActuatorParameters(H=self.v[self.H])
        solver = self.value("solver")
        if solver not in FIXED_STEP:
            raise ParameterError(
                f"solver: {solver!r} is unknown (choose one of: {', '.join(FIXED_STEP)})")
        bad = self.first_non_finite(self.tau)
        if bad is not None:
            raise ParameterError(f"initial state {bad} is not finite")
        self.p = self.actuator.packed()
        self.stepper = Stepper(ACTUATOR, 6, solver, 1)

    def step(self, t: float, h: float) -> bool:
        if not self.stepper.advance(self.y, t, h, self.u, self.p):
            bad = self.check_inputs(self.cmd)
            return self.refuse(bad or "the state became non-finite; it is left as before the "
                               "step: step again with a smaller step")
        return True

    def rhs(self) -> None:
        actuator_rhs(self.time, self.y, self.u, self.p, self.v[self.state_derivatives])

    def input_blocks(self) -> tuple[slice, ...]:
        return (self.cmd,)

    def output_derivatives(self) -> None:
        actuator_output_derivatives(self.y, self.u, self.p, self.OUTPUT_DERIVATIVES,
                                    self.dout[:, self.tau])

    def fast_kernels(self):
        if ckernels.stepper_step is None:
            return None
        table = Table().section(STEP)
        self.stepper.kernel_section(table, self.y, self.u, self.p, self.ctx, self.din,
                                    self.cmd.start)
        table.section(DERIVATIVES).vec(self.y).vec(self.u).vec(self.p).mat(self.dout)
        table.int(self.tau.start).int(self.OUTPUT_DERIVATIVES)
        return ckernels.stepper_step, None, ckernels.actuator_derivatives, table
