"""Parameter sets of the vehicle, the actuator and the disturbance.

Defaults are the paper's values, eqs. (77)-(82); see docs/design.md section 3.
Each set validates itself once, where it is built, and raises
:class:`ParameterError` naming the field and the value; the numerical
kernels receive them packed into flat float arrays (``packed()``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .layout import Layout

Vec = NDArray[np.float64]

PAPER_M = (
    (215.0, 80.0, 100.0, 30.0, 25.0, 20.0),
    (80.0, 265.0, 70.0, 20.0, 10.0, 30.0),
    (100.0, 70.0, 265.0, 15.0, 10.0, 20.0),
    (30.0, 20.0, 15.0, 40.0, 30.0, 35.0),
    (25.0, 10.0, 10.0, 30.0, 80.0, 40.0),
    (20.0, 30.0, 20.0, 35.0, 40.0, 80.0),
)


class ParameterError(ValueError):
    """A parameter value that the model cannot be built with."""


def checked_array(name: str, value: Any, shape: tuple[int, ...]) -> Vec:
    """``value`` as a read-only float array of ``shape`` with finite entries,
    or a :class:`ParameterError` naming the field ``name``."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name}: {value!r} is not numeric ({exc})") from None
    if a.shape != shape:
        raise ParameterError(f"{name}: expected shape {shape}, got {a.shape} ({value!r})")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name}: all entries must be finite, got {a.tolist()}")
    a.flags.writeable = False
    return a


def checked_scalar(name: str, value: Any) -> float:
    """``value`` as a finite float, or a :class:`ParameterError` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: {value!r} is not a number") from None
    if not np.isfinite(v):
        raise ParameterError(f"{name}: must be finite, got {v}")
    return v


@dataclass(frozen=True, eq=False)
class VehicleParameters:
    """Rigid body, hydrodynamics and restoring forces of the AUV, eqs. (10)-(17).

    Fields (SNAME/Fossen symbols, SI units):
    """

    M: Vec = field(default=PAPER_M)  # 6x6 inertia incl. added mass (kg, kg m, kg m^2)
    DL: Vec = field(default=(70.0, 100.0, 100.0, 30.0, 50.0, 50.0))  # linear damping (N s/m, N m s)
    DQ: Vec = field(default=(100.0, 200.0, 200.0, 50.0, 100.0, 100.0))  # quadratic damping (N s^2/m^2, N m s^2)
    rG: Vec = field(default=(0.2, 0.2, 0.2))  # centre of gravity in body frame (m)
    rB: Vec = field(default=(0.15, 0.15, 0.15))  # centre of buoyancy in body frame (m)
    W: float = 1850.0  # weight (N)
    B: float = 1800.0  # buoyancy (N)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("M", checked_array("M", self.M, (6, 6)))
        set_("DL", checked_array("DL", self.DL, (6,)))
        set_("DQ", checked_array("DQ", self.DQ, (6,)))
        set_("rG", checked_array("rG", self.rG, (3,)))
        set_("rB", checked_array("rB", self.rB, (3,)))
        set_("W", checked_scalar("W", self.W))
        set_("B", checked_scalar("B", self.B))
        M = self.M
        asym = np.max(np.abs(M - M.T))
        if asym > 1e-9 * np.max(np.abs(M)):
            i, j = np.unravel_index(np.argmax(np.abs(M - M.T)), M.shape)
            raise ParameterError(
                f"M: must be symmetric, but M[{i + 1},{j + 1}] = {M[i, j]} "
                f"and M[{j + 1},{i + 1}] = {M[j, i]}"
            )
        eig = np.linalg.eigvalsh(M)
        if eig[0] <= 0.0:
            raise ParameterError(
                f"M: must be positive definite, smallest eigenvalue is {eig[0]:.6g} "
                f"(eigenvalues {np.round(eig, 6).tolist()})"
            )
        for name in ("DL", "DQ"):
            v = getattr(self, name)
            if np.any(v < 0):
                i = int(np.argmin(v))
                raise ParameterError(f"{name}[{i + 1}]: damping must be >= 0, got {v[i]}")
        for name in ("W", "B"):
            if getattr(self, name) <= 0:
                raise ParameterError(f"{name}: must be > 0, got {getattr(self, name)}")

    @property
    def Minv(self) -> Vec:
        return np.linalg.inv(self.M)

    def packed(self) -> Vec:
        """Flat array for the kernels; layout in :data:`VEHICLE_LAYOUT`."""
        return VEHICLE_LAYOUT.pack(M=self.M, Minv=self.Minv, DL=self.DL, DQ=self.DQ, rG=self.rG,
                                   rB=self.rB, W=self.W, B=self.B)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in fields(self)}

    def perturbed(self, seed: int, spread: float = 0.3,
                  buoyancy: str = "joint") -> tuple["VehicleParameters", dict[str, Any]]:
        """TEST 4: every plant parameter times a factor uniform in
        ``[1 - spread, 1 + spread]`` (docs/design.md section 3).

        One factor per independent entry of M (symmetric pairs share it; the
        whole M is redrawn until it is positive definite), one per DL_i, DQ_i,
        per component of rG and rB.  ``buoyancy="joint"`` draws one factor
        for W and B together, so the net buoyancy ``W - B`` is perturbed by
        the same +-30 % as every other parameter; ``"independent"`` draws one
        each, which moves ``W - B`` (nominally 50 N) anywhere in about
        -1000..+1100 N: a load whose steady actuator effort ``|H tau|`` exceeds
        the gain ``a`` of the paper's controller, so the TEST-4 accuracy claim
        cannot hold there.  Returns the new parameters and the factors drawn.
        """
        if not 0 <= spread < 1:
            raise ParameterError(f"spread: must be in [0, 1), got {spread}")
        if buoyancy not in ("joint", "independent"):
            raise ParameterError(
                f"buoyancy: {buoyancy!r} is unknown (choose 'joint' or 'independent')"
            )
        rng = np.random.default_rng(int(seed))
        lo, hi = 1 - spread, 1 + spread
        iu = np.triu_indices(6)
        for _ in range(1000):
            f = np.empty((6, 6))
            f[iu] = rng.uniform(lo, hi, size=len(iu[0]))
            f.T[iu] = f[iu]
            M = self.M * f
            if np.linalg.eigvalsh(M)[0] > 0:
                break
        else:  # pragma: no cover - the paper's M never gets here
            raise ParameterError(f"M: no positive definite perturbation found for seed {seed}")
        factors = {
            "M": f,
            "DL": rng.uniform(lo, hi, 6),
            "DQ": rng.uniform(lo, hi, 6),
            "rG": rng.uniform(lo, hi, 3),
            "rB": rng.uniform(lo, hi, 3),
            "W": rng.uniform(lo, hi),
        }
        factors["B"] = factors["W"] if buoyancy == "joint" else rng.uniform(lo, hi)
        new = VehicleParameters(
            M=M,
            DL=self.DL * factors["DL"],
            DQ=self.DQ * factors["DQ"],
            rG=self.rG * factors["rG"],
            rB=self.rB * factors["rB"],
            W=self.W * factors["W"],
            B=self.B * factors["B"],
        )
        return new, {k: np.asarray(v).tolist() for k, v in factors.items()}


#: The packed vehicle parameter array (M and its inverse row by row).
VEHICLE_LAYOUT = Layout([("M", 36), ("Minv", 36), ("DL", 6), ("DQ", 6), ("rG", 3), ("rB", 3),
                         ("W", 1), ("B", 1)])
#: The packed actuator parameters: the diagonal of H.
ACTUATOR_LAYOUT = Layout([("H", 6)])
#: The packed disturbance parameters.
DISTURBANCE_LAYOUT = Layout([("amplitude", 6), ("omega", 6)])


@dataclass(frozen=True, eq=False)
class ActuatorParameters:
    """Actuator dynamics (18), ``tau_dot = H tau + cmd`` with diagonal ``H``.

    The paper prints ``H = 2I``; the only Hurwitz reading is ``H = -2 I``
    (time constant 0.5 s, docs/design.md section 3).
    """

    H: Vec = field(default=(-2.0,) * 6)  # diagonal of H (1/s), all < 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "H", checked_array("H", self.H, (6,)))
        if np.any(self.H >= 0):
            i = int(np.argmax(self.H))
            raise ParameterError(
                f"H[{i + 1}]: H must be Hurwitz (every diagonal entry < 0), got {self.H[i]}"
            )

    def packed(self) -> Vec:
        return ACTUATOR_LAYOUT.pack(H=self.H)

    def as_dict(self) -> dict[str, Any]:
        return {"H": self.H.tolist()}


@dataclass(frozen=True, eq=False)
class DisturbanceParameters:
    """Force/torque disturbance ``delta_i(t) = amplitude_i (1 - cos(omega_i t))``.

    The paper only plots it (Fig. 1); the defaults reproduce that figure
    (docs/design.md section 3, [A]): 25 N at 0.5 pi rad/s on the forces, 40 N m at
    0.4 pi rad/s on the torques.
    """

    amplitude: Vec = field(default=(25.0, 25.0, 25.0, 40.0, 40.0, 40.0))  # (N, N m)
    omega: Vec = field(default=(0.5 * np.pi,) * 3 + (0.4 * np.pi,) * 3)  # (rad/s)

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", checked_array("amplitude", self.amplitude, (6,)))
        object.__setattr__(self, "omega", checked_array("omega", self.omega, (6,)))

    def packed(self) -> Vec:
        return DISTURBANCE_LAYOUT.pack(amplitude=self.amplitude, omega=self.omega)

    def as_dict(self) -> dict[str, Any]:
        return {"amplitude": self.amplitude.tolist(), "omega": self.omega.tolist()}

    @classmethod
    def none(cls) -> "DisturbanceParameters":
        return cls(amplitude=np.zeros(6))


def with_changes(params: Any, **changes: Any) -> Any:
    """``dataclasses.replace`` that reports an unknown field by name."""
    names = {f.name for f in fields(params)}
    for k in changes:
        if k not in names:
            raise ParameterError(
                f"{type(params).__name__} has no field {k!r} (fields: {', '.join(sorted(names))})"
            )
    return replace(params, **changes)
