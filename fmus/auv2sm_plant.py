"""AUVPlant FMU: the vehicle (10)-(17) with its kinematics (5)-(9).

Inputs ``tau[1..6]`` (actuator force/torque) and ``delta[1..6]``
(disturbance) are held over a communication step or, with their time
derivatives set (``fmi2SetRealInputDerivatives``, up to order 3), follow
their Taylor polynomial at every stage of the integrator; the state
``[r, quat, nu]`` is advanced by :class:`plant.stepping.Stepper` with the
``solver`` and ``substeps`` parameters.  No direct feedthrough: the outputs
are the state.  The initial state is the outputs' start values (settable
before initialization, FMI 2.0 ``initial="exact"``).

Model exchange: the same 13 states, their derivatives ``der(r[1])`` ...
``der(nu[6])`` are :func:`plant.dynamics.plant_rhs`, the right-hand side the
co-simulation solvers integrate, with ``tau`` and ``delta`` as they stand.
"""
from __future__ import annotations

from pathlib import Path

from fmus._runtime import provide_packages

provide_packages(str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from fmus.fastpath import STEP, Table  # noqa: E402
from fmus.slave import INPUT, MAX_ORDER, OUTPUT, PARAMETER, PortSlave  # noqa: E402
from plant import ckernels  # noqa: E402
from plant.dynamics import plant_rhs  # noqa: E402
from numerics.integrators import TABLEAUS  # noqa: E402
from plant.parameters import PAPER_M, ParameterError, VehicleParameters  # noqa: E402
from plant.stepping import MAX_SUBSTEPS, PLANT, WORK_LIMIT, Stepper  # noqa: E402

FORCE_UNITS = ["N"] * 3 + ["N.m"] * 3
VELOCITY_UNITS = ["m/s"] * 3 + ["rad/s"] * 3
#: units of der(r), der(quat), der(nu)
RATE_UNITS = ["m/s"] * 3 + ["1/s"] * 4 + ["m/s2"] * 3 + ["rad/s2"] * 3
#: nominal values of the states r, quat, nu (TEST 3: |r| <= 4 m, |nu| < 1)
NOMINAL = 1.0
DOF = ["surge", "sway", "heave", "roll", "pitch", "yaw"]


def mass_unit(i: int, j: int) -> str:
    """Unit of ``M[i,j]`` (0-based): kg, kg m or kg m^2 by block of (13)."""
    return ("kg", "kg.m", "kg.m2")[(i >= 3) + (j >= 3)]


class AUVPlant(PortSlave):
    """The AUV, eq. (10): ``M nu_dot + C(nu) nu + D(nu) nu + g(q) = tau + delta``."""

    description = "AUV rigid body with added mass, damping and restoring forces (Bartolini & Pisano, eqs. 5-17)"
    STATE = ("y", "h_adaptive")
    RESTORE = ("y", "h_adaptive")
    INPUT_DERIVATIVES = MAX_ORDER
    SYSTEM = PLANT

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.tau = self.reals("tau", 6, INPUT, FORCE_UNITS, "actuator force/torque", labels=DOF)
        self.delta = self.reals("delta", 6, INPUT, FORCE_UNITS, "disturbance force/torque",
                                labels=DOF)
        self.r = self.reals("r", 3, OUTPUT, "m", "position in the inertial NED frame",
                            initial="exact", labels=["x", "y", "z"])
        self.quat = self.reals("quat", 4, OUTPUT, "1", "attitude quaternion, scalar first",
                               start=(1.0, 0.0, 0.0, 0.0), initial="exact",
                               labels=["eta", "eps1", "eps2", "eps3"])
        self.nu = self.reals("nu", 6, OUTPUT, VELOCITY_UNITS, "body velocity",
                             initial="exact", labels=list("uvwpqr"))
        self.M = slice(len(self.vars), len(self.vars) + 36)
        for i in range(6):
            for j in range(6):
                self.real(f"M[{i + 1},{j + 1}]", PARAMETER, mass_unit(i, j),
                          "inertia matrix incl. added mass (symmetric positive definite"
                          + (", so > 0 on the diagonal)" if i == j else ")"),
                          PAPER_M[i][j], min=0.0 if i == j else None)
        self.array("M", self.M.start, (6, 6), "inertia matrix incl. added mass (symmetric "
                   "positive definite); kg, kg.m, kg.m2 by block: M[1:3,1:3] kg, M[4:6,4:6] "
                   "kg.m2, the others kg.m")
        d = VehicleParameters()
        self.DL = self.reals("DL", 6, PARAMETER, ["N.s/m"] * 3 + ["N.m.s/rad"] * 3,
                             "linear damping (>= 0)", d.DL, labels=DOF, min=0.0)
        self.DQ = self.reals("DQ", 6, PARAMETER, ["N.s2/m2"] * 3 + ["N.m.s2/rad2"] * 3,
                             "quadratic damping (>= 0)", d.DQ, labels=DOF, min=0.0)
        self.rG = self.reals("rG", 3, PARAMETER, "m", "centre of gravity, body frame", d.rG)
        self.rB = self.reals("rB", 3, PARAMETER, "m", "centre of buoyancy, body frame", d.rB)
        self.W = self.real("W", PARAMETER, "N", "weight (> 0)", d.W, min=0.0)
        self.B = self.real("B", PARAMETER, "N", "buoyancy (> 0)", d.B, min=0.0)
        self.string("solver", "dopri5", "integrator per communication step: "
                    + ", ".join(TABLEAUS) + " (adaptive: Dormand-Prince 5(4) with error control)")
        self.integer("substeps", 1, "equal integrator steps per communication step "
                     "(fixed-step solvers, >= 1)", min=1)
        self.integer("max_substeps", MAX_SUBSTEPS, "the most integrator steps one communication "
                     "step may take (fixed-step: substeps may not exceed it; adaptive: a step "
                     "that needs more is refused); bounds the time of one step", min=1)
        self.real("rtol", PARAMETER, "1", "relative tolerance of the adaptive solver (> 0)",
                  1e-10, min=0.0)
        self.real("atol", PARAMETER, "1", "absolute tolerance of the adaptive solver (> 0)",
                  1e-12, min=0.0)
        der = self.continuous_states(slice(self.r.start, self.nu.stop), RATE_UNITS, NOMINAL)
        self.derivative_dependencies(der)
        self.ports_done()
        self.y = self.v[self.r.start:self.nu.stop]  # [r, q, nu]: contiguous, a view
        self.u = self.v[self.tau.start:self.delta.stop]  # [tau, delta]
        self.du = self.din[:, self.tau.start:self.delta.stop]  # their derivatives, a view
        self.h_adaptive = np.zeros(1)

    def derivative_dependencies(self, der: slice) -> None:
        """What each derivative depends on (ModelStructure/Derivatives):
        ``r_dot = R(q) nu1``, ``q_dot = 1/2 q (x) [0; nu2]`` (5)-(9) and
        ``nu_dot`` of (10), on ``q``, ``nu`` and both inputs through ``M^-1``."""
        names = [self.vars[vr].name for vr in range(der.start, der.stop)]
        quat = [f"quat[{i}]" for i in range(1, 5)]
        nu = [f"nu[{i}]" for i in range(1, 7)]
        forces = [f"{p}[{i}]" for p in ("tau", "delta") for i in range(1, 7)]
        for k, name in enumerate(names):
            self.depends_on[name] = (quat + nu[:3] if k < 3 else quat + nu[3:] if k < 7
                                     else quat + nu + forces)

    def initialize(self) -> None:
        v = self.v
        self.vehicle = VehicleParameters(
            M=v[self.M].reshape(6, 6), DL=v[self.DL], DQ=v[self.DQ], rG=v[self.rG],
            rB=v[self.rB], W=v[self.W], B=v[self.B])
        solver = self.value("solver")
        if solver not in TABLEAUS:
            raise ParameterError(
                f"solver: {solver!r} is unknown (choose one of: {', '.join(TABLEAUS)})")
        substeps = self.value("substeps")
        if substeps < 1:
            raise ParameterError(f"substeps: must be >= 1, got {substeps}")
        for name in ("rtol", "atol"):
            if not self.value(name) > 0:
                raise ParameterError(f"{name}: must be > 0, got {self.value(name)}")
        bad = self.first_non_finite(slice(self.r.start, self.nu.stop))
        if bad is not None:
            raise ParameterError(f"initial state {bad} is not finite")
        self.p = self.vehicle.packed()
        self.stepper = Stepper(PLANT, 13, solver, substeps, self.value("rtol"), self.value("atol"),
                               self.value("max_substeps"))
        self.stepper.h_adaptive = self.h_adaptive  # saved with the FMU state

    def step(self, t: float, h: float) -> bool:
        bad = self.check_inputs(self.tau, self.delta)
        if bad is not None:
            return self.refuse(bad)
        order = self.input_order
        du = self.du
        if order and not np.isfinite(du[:order]).all():
            return self.refuse("an input derivative is not finite; the step is refused (set "
                               "finite derivatives and step again)")
        if not self.stepper.advance(self.y, t, h, self.u, self.p, du, order):
            if self.stepper.status == WORK_LIMIT:
                return self.refuse(
                    f"the adaptive solver took max_substeps = {self.stepper.max_substeps} steps "
                    f"without reaching t + h (rtol = {self.stepper.rtol:g}, atol = "
                    f"{self.stepper.atol:g} ask more than floating point gives?); the state is "
                    f"left as before the step: loosen the tolerances or raise max_substeps")
            return self.refuse(
                "the state became non-finite; it is left as before the step: step again "
                "with a smaller step or more substeps")
        return True

    def rhs(self) -> None:
        plant_rhs(self.time, self.y, self.u, self.p, self.v[self.state_derivatives])

    def input_blocks(self) -> tuple[slice, ...]:
        return self.tau, self.delta

    def fast_kernels(self):
        if ckernels.stepper_step is None:
            return None
        table = Table().section(STEP)
        self.stepper.kernel_section(table, self.y, self.u, self.p, self.ctx, self.din,
                                    self.tau.start)
        return ckernels.stepper_step, None, None, table
