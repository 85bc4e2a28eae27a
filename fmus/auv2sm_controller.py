"""SMController FMU: the 2-SM tracking law (55) with the references (57) and
(58) or (27), sampled at the communication points.

A sampled controller: ``cmd`` read after the inputs of ``t_k`` are set is
``cmd_k = -a sign(sigma_k) - b sign(sigma_k - sigma_{k-1})`` (55), (76) computed
from those inputs (lazily: on the first read, or at ``doStep`` if nobody read it),
and it is *held*: ``doStep`` only moves the memory ``sigma_{k-1} := sigma_k``
and leaves ``cmd_k`` (and ``sigma_k``, ``e_r``, ``eta_tilde``) as they are until
an input is set again.  A host that honours the direct feedthrough (this
master's default) reads ``cmd_k`` after setting the inputs of ``t_k``: the
paper's zero-delay law.  A host that reads every output after the step and
applies it at the next one (libcosim, Ecos, fmpy's ``simulate_ssp``) reads the
``cmd_k`` held over the step: the same law one sample late.  Before the first
step ``sigma_{-1} := sigma_0`` (docs/design.md section 3), as in
:mod:`cosim.reference.monolithic`.

``attitude_reference`` is a String parameter: ``proposed`` (58) or
``fossen`` (27).
"""
from __future__ import annotations

from pathlib import Path

from fmus._runtime import provide_packages

provide_packages(str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from controller.parameters import ATTITUDE_REFERENCES, ControllerParameters  # noqa: E402
from controller.smc import control_into  # noqa: E402
from controller import ckernels  # noqa: E402
from fmus.fastpath import REFRESH, STEP, Table  # noqa: E402
from fmus.slave import INPUT, OUTPUT, PARAMETER, PortSlave  # noqa: E402

DOF = ["surge", "sway", "heave", "roll", "pitch", "yaw"]
#: FMU parameter names that differ from the ControllerParameters fields
FIELD_NAMES = {"lam": "lambda"}


def _names(name: str, n: int) -> list[str]:
    return [f"{name}[{i + 1}]" for i in range(n)]


def output_dependencies() -> dict[str, list[str]]:
    """The inputs each output depends on, as :func:`controller.smc.sliding_vector`
    computes them: ``e_r = r - r_d`` component by component; ``eta~`` (28)
    from ``q`` and ``q_d``; the translational ``sigma_i = nu_i - nu1_r,i`` with
    ``nu1_r = R(q)^T (r_d_dot - lambda e_r)`` (57), the rotational
    ``sigma_{3+i} = nu_{3+i} - nu2_r,i`` with ``nu2_r`` of (58) (``omega_d,i``,
    ``q``, ``q_d``) or of (27) (all of ``omega_d``), the parameter
    ``attitude_reference`` choosing; ``cmd_i`` (55) depends on what ``sigma_i`` does."""
    quat, q_d = _names("quat", 4), _names("q_d", 4)
    deps: dict[str, list[str]] = {}
    for i in range(3):
        deps[f"e_r[{i + 1}]"] = [f"r[{i + 1}]", f"r_d[{i + 1}]"]
        deps[f"sigma[{i + 1}]"] = ([f"nu[{i + 1}]"] + _names("r", 3) + quat + _names("r_d", 3)
                                   + _names("r_d_dot", 3))
        deps[f"sigma[{i + 4}]"] = [f"nu[{i + 4}]"] + quat + q_d + _names("omega_d", 3)
    deps["eta_tilde"] = quat + q_d
    for i in range(6):
        deps[f"cmd[{i + 1}]"] = deps[f"sigma[{i + 1}]"]
    return deps


class SMController(PortSlave):
    """Second-order sliding-mode controller (Bartolini & Pisano, eqs. 48, 55-58)."""

    description = "2-SM position and attitude tracking controller (Bartolini & Pisano, eqs. 48, 55-58, 76)"
    STATE = ("sigma_prev", "has_prev")
    LAZY = True
    HOLD = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.r = self.reals("r", 3, INPUT, "m", "measured position", labels=["x", "y", "z"])
        self.quat = self.reals("quat", 4, INPUT, "1", "measured attitude quaternion",
                               start=(1.0, 0.0, 0.0, 0.0),
                               labels=["eta", "eps1", "eps2", "eps3"])
        self.nu = self.reals("nu", 6, INPUT, ["m/s"] * 3 + ["rad/s"] * 3,
                             "measured body velocity", labels=list("uvwpqr"))
        self.r_d = self.reals("r_d", 3, INPUT, "m", "desired position")
        self.r_d_dot = self.reals("r_d_dot", 3, INPUT, "m/s", "desired velocity, inertial frame")
        self.q_d = self.reals("q_d", 4, INPUT, "1", "desired attitude quaternion",
                              start=(1.0, 0.0, 0.0, 0.0))
        self.omega_d = self.reals("omega_d", 3, INPUT, "rad/s", "desired angular velocity (24)")
        self.cmd = self.reals("cmd", 6, OUTPUT, ["N/s"] * 3 + ["N.m/s"] * 3,
                              "2-SM command (55), input of the actuator", initial="calculated",
                              labels=DOF)
        self.sigma = self.reals("sigma", 6, OUTPUT, ["m/s"] * 3 + ["rad/s"] * 3,
                                "sliding vector nu - nu_r (48)", initial="calculated",
                                labels=DOF)
        self.e_r = self.reals("e_r", 3, OUTPUT, "m", "position error r - r_d",
                              initial="calculated")
        self.eta_tilde = self.real("eta_tilde", OUTPUT, "1",
                                   "scalar part of the attitude error quaternion (28)",
                                   initial="calculated")
        self.depends_on.update(output_dependencies())
        d = ControllerParameters()
        per_channel = "; N/s on cmd[1..3], N.m/s on the torque channels cmd[4..6]"
        self.a = self.real("a", PARAMETER, "N/s", "twisting gain on sign(sigma) (56), a > b > 0"
                           + per_channel, d.a, min=0.0)
        self.b = self.real("b", PARAMETER, "N/s", "gain on sign(sigma_k - sigma_{k-1}) (76), > 0"
                           + per_channel, d.b, min=0.0)
        self.lam = self.real("lambda", PARAMETER, "1/s", "position error rate (57), > 0", d.lam,
                             min=0.0)
        self.k = self.real("k", PARAMETER, "1/s",
                           "attitude error rate of the proposed reference (58), > 0", d.k, min=0.0)
        self.Kp = self.real("Kp", PARAMETER, "1/s", "gain of Fossen's reference (27), > 0", d.Kp,
                            min=0.0)
        self.string("attitude_reference", d.attitude_reference,
                    "attitude reference: " + " | ".join(ATTITUDE_REFERENCES)
                    + " (proposed: eq. 58, shorter rotation; fossen: eq. 27)")
        self.ports_done()
        self.inputs = slice(self.r.start, self.omega_d.stop)
        self.outputs_block = slice(self.cmd.start, self.eta_tilde + 1)
        assert self.sigma.start == self.cmd.stop and self.e_r.start == self.sigma.stop
        assert self.eta_tilde == self.e_r.stop  # one contiguous block for control_into
        self.sigma_prev = np.zeros(6)
        self._has_prev = np.zeros(1)  # an array: the compiled step sets it too

    @property
    def has_prev(self) -> bool:
        """Whether ``sigma_{k-1}`` exists (after the first step)."""
        return bool(self._has_prev[0])

    @has_prev.setter
    def has_prev(self, value: bool) -> None:
        self._has_prev[0] = 1.0 if value else 0.0

    def initialize(self) -> None:
        try:
            params = ControllerParameters(
                a=self.v[self.a], b=self.v[self.b], lam=self.v[self.lam], k=self.v[self.k],
                Kp=self.v[self.Kp], attitude_reference=self.value("attitude_reference"))
        except ValueError as exc:
            msg = str(exc)
            for field, name in FIELD_NAMES.items():
                if msg.startswith(f"{field}:"):
                    msg = name + msg[len(field):]
            raise ValueError(msg) from None
        self.c = params.packed()

    def outputs(self) -> None:
        """Outputs at ``t_k`` from the inputs at ``t_k``, eqs. (48), (55), (76)."""
        control_into(self.v[self.inputs], self.c, self.sigma_prev, self.has_prev,
                     self.v[self.outputs_block])

    def step(self, t: float, h: float) -> bool:
        bad = self.check_inputs(self.inputs)
        if bad is not None:
            return self.refuse(bad)
        self.sigma_prev[:] = self.v[self.sigma]  # sigma_{k-1} of the next sample
        self.has_prev = True
        return True

    def fast_kernels(self):
        if ckernels.controller_refresh is None:
            return None
        table = Table().section(REFRESH)
        table.vec(self.v[self.inputs]).vec(self.c).vec(self.sigma_prev).vec(self._has_prev)
        table.vec(self.v[self.outputs_block]).vec(self.v[self.sigma])
        table.items[STEP] = table.items[REFRESH]  # the step reads the same section
        return ckernels.controller_step, ckernels.controller_refresh, None, table
