"""Experiments: the paper's TESTs 1-4 and user variants of them.

An :class:`Experiment` gathers every parameter set and the numerical
settings of one closed-loop run.  :func:`experiment` builds a TEST by name
with overrides, e.g. ``experiment("TEST3", Ts=1e-4, **{"controller.a": 1500})``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

import numpy as np

from controller.parameters import ControllerParameters, TrajectoryParameters
from plant.integrators import TABLEAUS
from plant.parameters import (
    ActuatorParameters,
    DisturbanceParameters,
    ParameterError,
    VehicleParameters,
    with_changes,
)


@dataclass(frozen=True, eq=False)
class Experiment:
    """One closed-loop run: parameters, sampling and integration settings.

    ``Ts`` is the controller's sampling period (ZOH on ``cmd``); the plant and
    actuator are integrated together with ``integrator`` in ``substeps``
    equal steps per ``Ts`` (or, for ``adaptive``, with error control at
    ``rtol``/``atol`` inside every ``Ts``).  ``seed`` (TEST 4) perturbs
    ``vehicle`` by :meth:`VehicleParameters.perturbed`.
    """

    name: str = "custom"
    vehicle: VehicleParameters = field(default_factory=VehicleParameters)
    actuator: ActuatorParameters = field(default_factory=ActuatorParameters)
    controller: ControllerParameters = field(default_factory=ControllerParameters)
    trajectory: TrajectoryParameters = field(default_factory=TrajectoryParameters)
    disturbance: DisturbanceParameters = field(default_factory=DisturbanceParameters)
    Ts: float = 2e-4  # controller sampling period (s)
    t_end: float = 20.0  # run length (s)
    integrator: str = "dopri5"
    substeps: int = 1
    rtol: float = 1e-10
    atol: float = 1e-12
    output_interval: float | None = None  # recording interval (s); None: every Ts
    seed: int | None = None  # TEST 4 perturbation seed
    spread: float = 0.3  # TEST 4 perturbation: factors in [1 - spread, 1 + spread]
    buoyancy: str = "joint"  # TEST 4: one factor for W and B ("joint") or one each

    def __post_init__(self) -> None:
        if self.integrator not in TABLEAUS:
            raise ParameterError(
                f"integrator: {self.integrator!r} is unknown (choose one of: {', '.join(TABLEAUS)})"
            )
        for name in ("Ts", "t_end", "rtol", "atol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ParameterError(f"{name}: must be a finite number > 0, got {v!r}")
        if self.buoyancy not in ("joint", "independent"):
            raise ParameterError(
                f"buoyancy: {self.buoyancy!r} is unknown (choose 'joint' or 'independent')"
            )
        if not (isinstance(self.substeps, (int, np.integer)) and self.substeps >= 1):
            raise ParameterError(f"substeps: must be an integer >= 1, got {self.substeps!r}")
        n = self.t_end / self.Ts
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise ParameterError(
                f"t_end: {self.t_end} is not a whole number of sampling periods Ts = {self.Ts}"
            )
        if self.output_interval is not None:
            m = self.output_interval / self.Ts
            if self.output_interval <= 0 or abs(m - round(m)) > 1e-6 * max(1.0, m) or round(m) < 1:
                raise ParameterError(
                    f"output_interval: {self.output_interval} must be a positive whole "
                    f"multiple of Ts = {self.Ts}"
                )

    @property
    def n_steps(self) -> int:
        return int(round(self.t_end / self.Ts))

    @property
    def record_every(self) -> int:
        if self.output_interval is None:
            return 1
        return int(round(self.output_interval / self.Ts))

    def plant_vehicle(self) -> tuple[VehicleParameters, dict[str, Any] | None]:
        """The vehicle actually simulated, and the TEST-4 factors if any."""
        if self.seed is None:
            return self.vehicle, None
        return self.vehicle.perturbed(self.seed, self.spread, self.buoyancy)

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            d[f.name] = v.as_dict() if hasattr(v, "as_dict") else v
        return d


_TEST1_TRAJ = TrajectoryParameters(
    profile="constant", axis=(0.0, 0.0, 1.0), theta=1.5 * np.pi, r=(0.0, 0.0, 0.0)
)

#: The paper's TESTs (docs/design.md section 3).  TEST3B is the ramp stress
#: variant B of TEST 3.
TESTS: dict[str, Experiment] = {
    "TEST1": Experiment(
        name="TEST1", trajectory=_TEST1_TRAJ,
        controller=ControllerParameters(attitude_reference="fossen"),
    ),
    "TEST2": Experiment(name="TEST2", trajectory=_TEST1_TRAJ),
    "TEST3": Experiment(name="TEST3"),
    "TEST3B": Experiment(
        name="TEST3B",
        trajectory=TrajectoryParameters(profile="B", theta=np.deg2rad(15.0), r=(0.2, 0.3, 0.4)),
    ),
    "TEST4": Experiment(name="TEST4", seed=0),
}

_GROUPS = ("vehicle", "actuator", "controller", "trajectory", "disturbance")


def experiment(base: str | Experiment = "TEST3", overrides: Mapping[str, Any] | None = None,
               **kw: Any) -> Experiment:
    """The TEST called ``base`` (or a given experiment) with overrides.

    Keys are top-level fields (``Ts``, ``t_end``, ``integrator``, ``seed``...)
    or ``group.field`` for a parameter set (``controller.a``, ``vehicle.W``,
    ``trajectory.profile``...).  Unknown names raise :class:`ParameterError`
    with the list of valid ones.
    """
    if isinstance(base, Experiment):
        exp = base
    else:
        key = str(base).upper().replace(" ", "").replace("_", "")
        if key not in TESTS:
            raise ParameterError(f"TEST {base!r} is unknown (choose one of: {', '.join(TESTS)})")
        exp = TESTS[key]
    changes = dict(overrides or {})
    changes.update(kw)
    top: dict[str, Any] = {}
    grouped: dict[str, dict[str, Any]] = {}
    for k, v in changes.items():
        if "." in k:
            g, name = k.split(".", 1)
            if g not in _GROUPS:
                raise ParameterError(
                    f"{k}: no parameter group {g!r} (groups: {', '.join(_GROUPS)})"
                )
            grouped.setdefault(g, {})[name] = v
        else:
            top[k] = v
    names = {f.name for f in fields(Experiment)}
    for k in top:
        if k not in names:
            raise ParameterError(
                f"{k}: Experiment has no such setting (settings: {', '.join(sorted(names))}; "
                f"parameters as group.field, groups: {', '.join(_GROUPS)})"
            )
    for g, ch in grouped.items():
        top[g] = with_changes(getattr(exp, g), **ch)
    return replace(exp, **top)
