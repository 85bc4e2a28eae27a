"""Experiments: the paper's TESTs 1-4 and user variants of them.

An :class:`Experiment` gathers every parameter set and the numerical
settings of one closed-loop run.  :func:`experiment` builds a TEST by name
with overrides, e.g. ``experiment("TEST3", Ts=1e-4, **{"controller.a": 1500})``.
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

import numpy as np

from controller.parameters import ControllerParameters, TrajectoryParameters
from numerics.integrators import TABLEAUS
from plant.parameters import (
    ActuatorParameters,
    DisturbanceParameters,
    ParameterError,
    VehicleParameters,
    with_changes,
)

_GROUP_TYPES = {"vehicle": VehicleParameters, "actuator": ActuatorParameters,
                "controller": ControllerParameters, "trajectory": TrajectoryParameters,
                "disturbance": DisturbanceParameters}
_GROUPS = tuple(_GROUP_TYPES)


def _is_number(v: Any) -> bool:
    """A real number and not a boolean (``true`` is an ``int`` in Python)."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _whole(v: Any) -> bool:
    """A whole number that fits a 64-bit integer (an ``int`` of any size is
    not given to numpy, which cannot take one beyond it)."""
    if isinstance(v, numbers.Integral):
        return -2**63 <= v < 2**63
    return bool(np.isfinite(v)) and float(v).is_integer() and abs(v) < 2**63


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
    max_steps: int = 100_000_000  # more integration steps are refused (raise it to mean them)

    def __post_init__(self) -> None:
        if not (isinstance(self.integrator, str) and self.integrator in TABLEAUS):
            raise ParameterError(
                f"integrator: {self.integrator!r} is unknown (choose one of: {', '.join(TABLEAUS)})"
            )
        for name in ("Ts", "t_end", "rtol", "atol"):
            v = getattr(self, name)
            if not (_is_number(v) and np.isfinite(v) and v > 0):
                raise ParameterError(f"{name}: must be a finite number > 0, got {v!r}")
        if not (isinstance(self.buoyancy, str) and self.buoyancy in ("joint", "independent")):
            raise ParameterError(
                f"buoyancy: {self.buoyancy!r} is unknown (choose 'joint' or 'independent')"
            )
        for name, low in (("substeps", 1), ("max_steps", 1), ("seed", 0)):
            v = getattr(self, name)
            if name == "seed" and v is None:
                continue
            if not (_is_number(v) and _whole(v) and v >= low):
                raise ParameterError(f"{name}: must be a whole number from {low} to 2**63 - 1, "
                                     f"got {v!r}")
            object.__setattr__(self, name, int(v))
        if not (_is_number(self.spread) and 0 <= self.spread < 1):
            raise ParameterError(f"spread: must be a number in [0, 1) (factors in "
                                 f"[1 - spread, 1 + spread] stay positive), got {self.spread!r}")
        if not isinstance(self.name, str):
            raise ParameterError(f"name: must be a string, got {self.name!r}")
        n = self.t_end / self.Ts
        if not n * self.substeps <= self.max_steps:
            total = n * self.substeps
            allow = (f", or if you mean it --set max_steps={int(np.ceil(total))}"
                     if total < 2**53 else "")
            what = f"{n:.3g} steps" + (f" of {self.substeps} substeps" if self.substeps > 1
                                       else "")
            raise ParameterError(
                f"Ts: {self.Ts} s over t_end = {self.t_end} s is {what}, more than "
                f"max_steps = {self.max_steps:.3g}; choose a larger Ts, fewer substeps or a "
                f"shorter t_end{allow}")
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
            raise ParameterError(
                f"t_end: {self.t_end} is not a whole number of sampling periods Ts = {self.Ts}"
            )
        if self.output_interval is not None:
            v = self.output_interval
            if not (_is_number(v) and np.isfinite(v) and v > 0):
                raise ParameterError(f"output_interval: must be a number of seconds > 0, a "
                                     f"whole multiple of Ts = {self.Ts}, got {v!r}")
            if v > self.t_end * (1 + 1e-9):
                raise ParameterError(
                    f"output_interval: {v} s is longer than the run (t_end = {self.t_end} s); "
                    f"choose at most {self.t_end} s, or leave it out to record every Ts")
            m = v / self.Ts
            if abs(m - round(m)) > 1e-6 * max(1.0, m) or round(m) < 1:
                raise ParameterError(
                    f"output_interval: {v} must be a positive whole "
                    f"multiple of Ts = {self.Ts}"
                )
        for g, cls in _GROUP_TYPES.items():
            if not isinstance(getattr(self, g), cls):
                names = ", ".join(f.name for f in fields(cls))
                raise ParameterError(f"{g}: is a parameter set; change its fields as "
                                     f"{g}.FIELD (fields: {names})")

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


#: what scenarios/TEST*.toml record (``experiment.output_interval``, s): the
#: interval ``auv-cosim reference`` writes unless given one
SCENARIO_OUTPUT_INTERVAL = 1e-3


def recorded_as_the_scenarios(ex: Experiment) -> Experiment:
    """``ex`` recording every :data:`SCENARIO_OUTPUT_INTERVAL`, as the
    co-simulation of a TEST does, when it would record every ``Ts`` and that
    interval is a whole multiple of ``Ts`` within the run; else ``ex``."""
    m = SCENARIO_OUTPUT_INTERVAL / ex.Ts
    if (ex.output_interval is not None or SCENARIO_OUTPUT_INTERVAL > ex.t_end
            or round(m) < 1 or abs(m - round(m)) > 1e-6 * m):
        return ex
    return replace(ex, output_interval=SCENARIO_OUTPUT_INTERVAL)


def _shape_of(value: Any) -> tuple[int, ...] | None:
    """The shape of nested lists (``()`` for a value), None when ragged."""
    if not isinstance(value, (list, tuple, np.ndarray)):
        return ()
    shapes = {_shape_of(x) for x in value}
    if len(shapes) > 1 or None in shapes:
        return None
    return (len(value),) + (shapes.pop() if shapes else ())


def _checked_field(params: Any, group: str, name: str, value: Any) -> None:
    """An override of ``group.name`` has the field's form: a number for a
    number, a string for a string, and for a vector or matrix every element
    (a shorter list is not padded with the defaults) and rows of one length."""
    label = f"{group}.{name}"
    current = getattr(params, name)
    if isinstance(current, np.ndarray):
        want = current.shape
        shape = _shape_of(value)
        size = (f"has {want[0]} elements" if len(want) == 1
                else f"is a {want[0]} x {want[1]} matrix")
        if shape is None:
            rows = [len(r) if isinstance(r, (list, tuple)) else "a value" for r in value]
            raise ParameterError(f"{label}: a ragged matrix, its rows have "
                                 f"{', '.join(map(str, rows))} elements; {name} {size}, "
                                 f"every row of the same length")
        if shape != want:
            given = ("a single value" if not shape else f"{shape[0]} values" if len(shape) == 1
                     else f"a {shape[0]} x {shape[1]} matrix")
            example = (f", e.g. {group}.{name}={current.tolist()}" if len(want) == 1 else "")
            raise ParameterError(f"{label}: {given} given, but {name} {size}: give all of "
                                 f"them{example}")
        bad = [x for x in np.asarray(value, dtype=object).ravel() if not _is_number(x)]
        if bad:
            raise ParameterError(f"{label}: every element must be a number, got {bad[0]!r}")
    elif isinstance(current, str) and not isinstance(value, str):
        raise ParameterError(f"{label}: must be a string, got {value!r}")
    elif _is_number(current) and not _is_number(value):
        raise ParameterError(f"{label}: must be a number, got {value!r}")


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
        params = getattr(exp, g)
        for name, value in ch.items():
            if name in {f.name for f in fields(params)}:
                _checked_field(params, g, name, value)
        top[g] = with_changes(params, **ch)
    return replace(exp, **top)
