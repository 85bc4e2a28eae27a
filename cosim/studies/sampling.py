"""Parameter distributions of a Monte-Carlo campaign and the draws of one run
(``numpy.random.default_rng(seed)``, in the order listed); docs/campaigns.md
describes them."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..errors import CosimError
from .metrics import is_number

KINDS = ("uniform", "normal")
MODES = ("relative", "absolute")
#: redraws a constraint may take before the campaign gives up on a seed
MAX_REDRAWS = 1000


class DistributionError(CosimError):
    """A distribution that cannot be drawn as written."""


def positive_definite(x: np.ndarray) -> bool:
    """Smallest eigenvalue of the symmetric matrix ``x`` above zero."""
    return x.ndim == 2 and x.shape[0] == x.shape[1] and bool(np.linalg.eigvalsh(x)[0] > 0)


def positive(x: np.ndarray) -> bool:
    """Every element above zero (a gain, a mass, a damping coefficient)."""
    return bool(np.all(x > 0))


#: constraints by name: ``check(value) -> bool``; a draw is repeated until it holds
CONSTRAINTS: dict[str, Callable[[np.ndarray], bool]] = {
    "positive-definite": positive_definite,
    "positive": positive,
}


@dataclass(frozen=True)
class Distribution:
    """How one parameter is drawn around its nominal ``x0``: ``relative``
    ``x = x0 f`` (``f ~ U(1 - s, 1 + s)`` or ``N(1, s^2)``) or ``absolute``
    ``x = x0 + d``, element by element."""

    key: str  # "plant.W": component.parameter
    kind: str = "uniform"  # "uniform" or "normal"
    spread: float = 0.0  # uniform: half-width; normal: standard deviation
    mode: str = "relative"  # "relative" (a factor on x0) or "absolute" (x0 + d, in x's units)
    symmetric: bool = False  # a square matrix: one draw per upper-triangle entry, mirrored
    constraint: str | None = None  # a name of CONSTRAINTS: redrawn until it holds
    same_as: str | None = None  # the key of a parameter listed before: its draw, not one's own

    def __post_init__(self) -> None:
        where = f"parameter {self.key}"
        if self.same_as is not None:
            if not isinstance(self.same_as, str) or "." not in self.same_as:
                raise DistributionError(f"{where}: same_as must name another parameter "
                                        f"(component.name), got {self.same_as!r}")
            return
        if not isinstance(self.kind, str) or self.kind not in KINDS:
            raise DistributionError(f"{where}: distribution {self.kind!r} is unknown (choose "
                                    f"{' or '.join(KINDS)})")
        if not isinstance(self.mode, str) or self.mode not in MODES:
            raise DistributionError(f"{where}: mode {self.mode!r} is unknown (choose relative: "
                                    f"a factor on the nominal, or absolute: an offset in the "
                                    f"parameter's units)")
        s = self.spread
        if not is_number(s) or s < 0:
            raise DistributionError(f"{where}: spread must be a finite number >= 0, got {s!r}")
        if self.kind == "uniform" and self.mode == "relative" and s >= 1:
            raise DistributionError(f"{where}: a relative uniform spread of {s} lets the "
                                    f"factor reach {1 - s:g}: choose a spread below 1")
        if self.constraint is not None and (not isinstance(self.constraint, str)
                                            or self.constraint not in CONSTRAINTS):
            raise DistributionError(f"{where}: constraint {self.constraint!r} is unknown "
                                    f"(constraints: {', '.join(CONSTRAINTS)})")

    def manifest(self) -> dict[str, Any]:
        return asdict(self)

    def draw_factor(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """One draw of the factor (relative) or the offset (absolute)."""
        s = self.spread
        if self.symmetric:
            if len(shape) != 2 or shape[0] != shape[1]:
                raise DistributionError(f"parameter {self.key}: symmetric needs a square "
                                        f"matrix, its nominal has shape {shape}")
            iu = np.triu_indices(shape[0])
            f = np.empty(shape)
            f[iu] = self._sample(rng, s, len(iu[0]))
            f.T[iu] = f[iu]
            return f
        return np.asarray(self._sample(rng, s, shape if shape else None), float).reshape(shape)

    def _sample(self, rng: np.random.Generator, s: float, size: Any) -> Any:
        relative = self.mode == "relative"
        if self.kind == "uniform":
            return rng.uniform(1 - s, 1 + s, size) if relative else rng.uniform(-s, s, size)
        return rng.normal(1.0, s, size) if relative else rng.normal(0.0, s, size)

    def apply(self, nominal: np.ndarray, factor: np.ndarray) -> np.ndarray:
        return nominal * factor if self.mode == "relative" else nominal + factor


def check_distributions(dists: Sequence[Distribution],
                        nominals: Mapping[str, Any]) -> None:
    """Refuse distributions that cannot be drawn: a parameter twice, a bad
    ``same_as``, a nominal that is not numbers."""
    seen: dict[str, Distribution] = {}
    for d in dists:
        if d.key in seen:
            raise DistributionError(f"parameter {d.key}: given twice; give each parameter one "
                                    f"distribution")
        x0 = nominals.get(d.key)
        try:
            arr = np.asarray(x0, float)
        except (TypeError, ValueError):
            raise DistributionError(f"parameter {d.key}: its nominal value {x0!r} is not a "
                                    f"number or a list of numbers; only numbers are "
                                    f"drawn") from None
        if d.same_as is not None:
            if d.same_as not in seen:
                raise DistributionError(f"parameter {d.key}: same_as {d.same_as} names no "
                                        f"parameter listed before it (listed: "
                                        f"{', '.join(seen) or 'none'})")
            if seen[d.same_as].same_as is not None:
                raise DistributionError(f"parameter {d.key}: same_as {d.same_as}, which takes "
                                        f"the draw of {seen[d.same_as].same_as} itself; name "
                                        f"that one")
            other = np.asarray(nominals[d.same_as], float)
            if other.shape != arr.shape:
                raise DistributionError(f"parameter {d.key}: same_as {d.same_as}, whose shape "
                                        f"{other.shape} is not {d.key}'s {arr.shape}")
        seen[d.key] = d


def draw(dists: Sequence[Distribution], nominals: Mapping[str, Any], seed: int,
         constraints: Mapping[str, Callable[[np.ndarray], bool]] | None = None
         ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The parameters of run ``seed``: ``(values, factors)`` by key (a factor,
    or the offset of an absolute draw)."""
    rules = {**CONSTRAINTS, **(constraints or {})}
    rng = np.random.default_rng(int(seed))
    values: dict[str, Any] = {}
    factors: dict[str, np.ndarray] = {}
    by_key = {d.key: d for d in dists}
    for d in dists:
        x0 = np.asarray(nominals[d.key], float)
        if d.same_as is not None:  # the other's draw, in the other's mode
            f = factors[d.same_as]
            x = by_key[d.same_as].apply(x0, f)
        else:
            check = rules[d.constraint] if d.constraint else None
            for _ in range(MAX_REDRAWS):
                f = d.draw_factor(rng, x0.shape)
                x = d.apply(x0, f)
                if check is None or check(x):
                    break
            else:
                raise DistributionError(f"parameter {d.key}: no draw of {MAX_REDRAWS} met "
                                        f"the constraint {d.constraint} for seed {seed}; "
                                        f"narrow its spread")
        factors[d.key] = f
        values[d.key] = x.tolist() if x.ndim else float(x)
    return values, {k: (v.tolist() if v.ndim else float(v)) for k, v in factors.items()}


#: the plant parameters TEST 4 perturbs, in the order it draws them
TEST4_PARAMETERS = ("M", "DL", "DQ", "rG", "rB", "W", "B")


def test4_distributions(spread: float = 0.3, buoyancy: str = "joint",
                        component: str = "plant") -> list[Distribution]:
    """The draws of :meth:`plant.parameters.VehicleParameters.perturbed`
    (docs/design.md section 3); ``W`` and ``B`` share one factor or not."""
    if buoyancy not in ("joint", "independent"):
        raise DistributionError(f"buoyancy: {buoyancy!r} is unknown (choose 'joint' or "
                                f"'independent')")
    c = component
    out = [Distribution(f"{c}.M", "uniform", spread, symmetric=True,
                        constraint="positive-definite")]
    out += [Distribution(f"{c}.{n}", "uniform", spread) for n in ("DL", "DQ", "rG", "rB", "W")]
    out.append(Distribution(f"{c}.B", same_as=f"{c}.W") if buoyancy == "joint"
               else Distribution(f"{c}.B", "uniform", spread))
    return out


def parse_distribution(key: str, text: str) -> Distribution:
    """``--param KEY=TEXT``: ``uniform:0.3``, ``normal:20:absolute``, ``same:plant.W``."""
    parts = [p.strip() for p in text.split(":")]
    form = ("KIND:SPREAD[:relative|absolute][:symmetric][:CONSTRAINT] (uniform:0.3, "
            "normal:20:absolute) or same:OTHER.KEY")
    if parts[0] == "same":
        if len(parts) != 2:
            raise DistributionError(f"--param {key}={text}: expected same:OTHER.KEY "
                                    f"(e.g. same:plant.W)")
        return Distribution(key, same_as=parts[1])
    if parts[0] not in KINDS or len(parts) < 2:
        raise DistributionError(f"--param {key}={text}: expected {form}")
    try:
        spread = float(parts[1])
    except ValueError:
        raise DistributionError(f"--param {key}={text}: the spread {parts[1]!r} is not a "
                                f"number; expected {form}") from None
    mode, symmetric, constraint = "relative", False, None
    for flag in parts[2:]:
        if flag in MODES:
            mode = flag
        elif flag == "symmetric":
            symmetric = True
        elif flag in CONSTRAINTS:
            constraint = flag
        else:
            raise DistributionError(
                f"--param {key}={text}: {flag!r} is neither a mode ({', '.join(MODES)}), "
                f"symmetric nor a constraint ({', '.join(CONSTRAINTS)})")
    return Distribution(key, parts[0], spread, mode, symmetric, constraint)


_TABLE_KEYS = {"distribution", "spread", "mode", "symmetric", "constraint", "same_as"}


def check_keys(where: str, entry: str, table: Mapping[str, Any], keys: set[str],
               error: type[Exception] = DistributionError) -> None:
    """Refuse the table ``entry`` of a campaign file with keys other than ``keys``."""
    extra = sorted(set(table) - keys)
    if extra:
        raise error(f"{where}: {entry}: unknown keys {extra} (keys: {', '.join(sorted(keys))})")


def distribution_from_table(key: str, table: Mapping[str, Any], where: str) -> Distribution:
    """A ``[parameters]`` entry of a campaign file (``where`` starts a bad one's message)."""
    if isinstance(table, str):
        try:
            return parse_distribution(key, table)
        except DistributionError as exc:
            raise DistributionError(f"{where}: {str(exc).replace('--param ', '')}") from None
    if not isinstance(table, Mapping):
        raise DistributionError(f"{where}: parameters.{key} must be a table such as "
                                f"{{ distribution = \"uniform\", spread = 0.3 }} or a text "
                                f"\"uniform:0.3\", got {table!r}")
    check_keys(where, f"parameters.{key}", table, _TABLE_KEYS)
    args = {("kind" if k == "distribution" else k): v for k, v in table.items()}
    try:
        return Distribution(key, **args)
    except DistributionError as exc:
        raise DistributionError(f"{where}: {exc}") from None
