"""Parameter sets of the 2-SM controller and the reference trajectory.

Defaults are the paper's (docs/design.md section 3); validation happens here, once,
with a message naming the field and the value.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.layout import Layout
from plant.parameters import ParameterError, checked_array, checked_scalar

Vec = NDArray[np.float64]

ATTITUDE_REFERENCES = ("proposed", "fossen")
PROFILES = ("constant", "A", "B")

#: The packed controller parameters (attitude_reference as its index in ATTITUDE_REFERENCES).
CONTROLLER_LAYOUT = Layout([("a", 1), ("b", 1), ("lam", 1), ("k", 1), ("Kp", 1),
                            ("attitude_reference", 1)])
#: The packed trajectory parameters (profile as its index in PROFILES).
TRAJECTORY_LAYOUT = Layout([("profile", 1), ("axis", 3), ("theta", 1), ("r", 3), ("T", 1)])


@dataclass(frozen=True, eq=False)
class ControllerParameters:
    """2-SM law (55) with references (57), (58) or (27).

    ``cmd = -a sign(sigma) - b sign(sigma_k - sigma_{k-1})`` needs
    ``b > Phi`` and ``a > b + Phi`` (56); only ``a > b > 0`` can be checked
    without knowing the drift bound ``Phi``.
    """

    a: float = 1200.0  # twisting gain on sign(sigma) (N/s, N m/s)
    b: float = 1000.0  # gain on sign(sigma_dot) (N/s, N m/s)
    lam: float = 2.0  # position error rate lambda in (57) (1/s)
    k: float = 2.0  # attitude error rate k in (58) (1/s)
    Kp: float = 2.0  # Fossen's gain in (27) (1/s)
    attitude_reference: str = "proposed"  # "proposed" (58) or "fossen" (27)

    def __post_init__(self) -> None:
        for name in ("a", "b", "lam", "k", "Kp"):
            v = checked_scalar(name, getattr(self, name))
            if v <= 0:
                raise ParameterError(f"{name}: gain must be > 0, got {v}")
            object.__setattr__(self, name, v)
        if self.a <= self.b:
            raise ParameterError(
                f"a: the 2-SM law needs a > b (56), got a = {self.a} <= b = {self.b}"
            )
        if self.attitude_reference not in ATTITUDE_REFERENCES:
            raise ParameterError(
                f"attitude_reference: {self.attitude_reference!r} is unknown "
                f"(choose one of: {', '.join(ATTITUDE_REFERENCES)})"
            )

    def packed(self) -> Vec:
        return CONTROLLER_LAYOUT.pack(
            a=self.a, b=self.b, lam=self.lam, k=self.k, Kp=self.Kp,
            attitude_reference=float(ATTITUDE_REFERENCES.index(self.attitude_reference)))

    def as_dict(self) -> dict[str, Any]:
        return {
            "a": self.a, "b": self.b, "lam": self.lam, "k": self.k, "Kp": self.Kp,
            "attitude_reference": self.attitude_reference,
        }


@dataclass(frozen=True, eq=False)
class TrajectoryParameters:
    """Desired position ``r_d(t)`` and attitude ``q_d(t)`` about a fixed axis.

    - ``constant``: ``r_d = r``, ``theta_d = theta`` (TESTs 1, 2);
    - ``A``: ``r_d = r s(t/T)``, ``theta_d = theta s(t/T)`` with the smooth
      step ``s(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7`` clipped to ``[0, 1]``
      (TEST 3); ``r`` and ``theta`` are the final values;
    - ``B``: ramps ``r_d = r t``, ``theta_d = theta t``; ``r`` and ``theta``
      are rates.
    """

    profile: str = "A"
    axis: Vec = field(default=(1.0, 1.0, 1.0))  # rotation axis n_d, normalised here
    theta: float = np.deg2rad(150.0)  # final angle (rad) or rate (rad/s) for B
    r: Vec = field(default=(2.0, 3.0, 4.0))  # final position (m) or rate (m/s) for B
    T: float = 10.0  # duration of profile A (s)

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ParameterError(
                f"profile: {self.profile!r} is unknown (choose one of: {', '.join(PROFILES)})"
            )
        n = checked_array("axis", self.axis, (3,))
        norm = float(np.linalg.norm(n))
        if norm == 0.0:
            raise ParameterError(f"axis: must be a nonzero vector, got {n.tolist()}")
        n = n / norm
        n.flags.writeable = False
        object.__setattr__(self, "axis", n)
        object.__setattr__(self, "theta", checked_scalar("theta", self.theta))
        object.__setattr__(self, "r", checked_array("r", self.r, (3,)))
        T = checked_scalar("T", self.T)
        if T <= 0:
            raise ParameterError(f"T: profile duration must be > 0, got {T}")
        object.__setattr__(self, "T", T)

    def packed(self) -> Vec:
        return TRAJECTORY_LAYOUT.pack(profile=float(PROFILES.index(self.profile)), axis=self.axis,
                                      theta=self.theta, r=self.r, T=self.T)

    def as_dict(self) -> dict[str, Any]:
        return {
            "profile": self.profile, "axis": self.axis.tolist(), "theta": self.theta,
            "r": self.r.tolist(), "T": self.T,
        }
