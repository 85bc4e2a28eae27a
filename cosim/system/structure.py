"""System structure: components, connections, and their checks.

A connection ``"plant.r -> controller.r"`` joins an output to an input; when
``r`` is a vector port (``r[1]``, ``r[2]``, ... in FMI structured naming) it
stands for all its elements, in order; an FMI 3.0 array ``r`` is such a
port too.  Checks are made against the FMUs' own declarations: the
component and variable exist, an output drives an input, every value of
the output's type is a value of the input's (Float32 into Float64, Int32
into Float64, Int8 into Int16 ...; never Float64 into Float32 or an
integer), vector sizes match, units agree, no input is driven twice.
"""
from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

from numerics.integrators import FIXED_STEP

from ..errors import CosimError
from ..fmi import Component, summarise
from ..fmi.component import EXCHANGE_TYPES, Variable, conversion_problem


class SystemStructureError(CosimError):
    """The system description is inconsistent with the FMUs.

    ``key`` says which entry of the description is wrong, as the path of
    keys in a scenario file (``("components", "actuator", "parameters",
    "H")``, ``("connections", "plant.r -> controller.r")``, ``("events",
    2)``), so that a reader of the file can add where it is written."""

    def __init__(self, message: str, key: tuple[Any, ...] | None = None) -> None:
        super().__init__(message)
        self.key = key


def shown(value: Any, limit: int = 60) -> str:
    """``value`` as a scenario file writes it (``true``, ``"abc"``, ``nan``,
    ``[1, 2]``, ``{ a = 1 }``), cut to about ``limit`` characters."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    elif isinstance(value, float):
        text = repr(value) if math.isfinite(value) else str(value)
    elif isinstance(value, Mapping):
        text = "{ " + ", ".join(f"{k} = {shown(v, limit)}" for k, v in value.items()) + " }"
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(shown(v, limit) for v in value) + "]"
    else:
        text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def kind_of(value: Any) -> str:
    """What a value is, in the words of a scenario file."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, numbers.Integral):
        return "an integer"
    if isinstance(value, numbers.Real):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (list, tuple)):
        return "a list"
    return type(value).__name__


def got(value: Any) -> str:
    """``got "abc" (a string)``: the end of a message about a wrong value."""
    return f"got {shown(value)} ({kind_of(value)})"


def is_number(value: Any) -> bool:
    """A real number, and not a boolean (``true`` is an ``int`` in Python)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def is_whole(value: Any, minimum: int) -> bool:
    """An integer ``>= minimum``, or a float that is one (``2.0``); never
    ``1.5`` or ``true``."""
    return (is_number(value) and math.isfinite(value) and float(value).is_integer()
            and value >= minimum)


#: ``interface`` of a component
INTERFACES = ("co-simulation", "model-exchange")


@dataclass
class ComponentSpec:
    """One component of a system, as the scenario describes it; the types
    and ranges of its settings are checked here, its parameters and start
    values against the FMU by :func:`expand_values`."""

    name: str
    fmu: str  # path to the .fmu
    parameters: dict[str, Any] = field(default_factory=dict)
    start: dict[str, Any] = field(default_factory=dict)
    rate: int = 1  # steps every `rate`-th macro step
    interface: str | None = None  # "co-simulation" | "model-exchange"; default: what the FMU has
    integrator: str = "rk4"  # for model exchange
    substeps: int = 1  # for model exchange
    feedthrough: bool | None = None  # declared, for FMUs whose ModelStructure does not say
    line: int | None = None

    def __post_init__(self) -> None:
        key = f"components.{self.name}"

        def bad(k: str, allowed: str, value: Any) -> SystemStructureError:
            return SystemStructureError(f"{key}.{k}: must be {allowed}, {got(value)}",
                                        ("components", self.name, k))

        if not (isinstance(self.name, str) and re.fullmatch(r"[A-Za-z_]\w*", self.name)):
            raise SystemStructureError(
                f"components.{self.name}: a component name is letters, digits and _, not "
                f"starting with a digit (it is written component.variable in connections)",
                ("components", self.name))
        if not isinstance(self.fmu, str) or not self.fmu:
            raise bad("fmu", 'a path or an FMU name in quotes ("AUVPlant", "my.fmu")', self.fmu)
        for k in ("parameters", "start"):
            if not isinstance(getattr(self, k), Mapping):
                raise bad(k, "a table of variable = value", getattr(self, k))
        for k in ("rate", "substeps"):
            if not is_whole(getattr(self, k), 1):
                raise bad(k, "a whole number >= 1", getattr(self, k))
            setattr(self, k, int(getattr(self, k)))
        if self.interface is not None and self.interface not in INTERFACES:
            raise bad("interface", " or ".join(f'"{i}"' for i in INTERFACES)
                      + " (or left out: what the FMU has)", self.interface)
        if self.integrator not in FIXED_STEP:
            raise bad("integrator", "one of " + ", ".join(f'"{m}"' for m in FIXED_STEP)
                      + " (fixed-step methods, for model exchange)", self.integrator)
        if self.feedthrough is not None and not isinstance(self.feedthrough, bool):
            raise bad("feedthrough", "true or false", self.feedthrough)


@dataclass(frozen=True)
class Connection:
    src: str  # component
    src_var: str
    dst: str
    dst_var: str
    text: str = ""  # as written, for messages

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


_CONN = re.compile(r"^\s*([A-Za-z_][\w]*)\.(\S+)\s*->\s*([A-Za-z_][\w]*)\.(\S+)\s*$")


def parse_connection(text: str) -> tuple[str, str, str, str]:
    """``"a.x -> b.y"`` as ``(a, x, b, y)``."""
    m = _CONN.match(text) if isinstance(text, str) else None
    if not m:
        written = repr(text) if isinstance(text, str) else shown(text)
        raise SystemStructureError(
            f"connection {written}: expected 'component.variable -> component.variable', "
            f"e.g. 'plant.r -> controller.r'"
        )
    return m.group(1), m.group(2), m.group(3), m.group(4)


def vector_elements(comp: Component, name: str) -> list[str]:
    """``name`` itself if it is a variable, else its elements ``name[1]``,
    ``name[2]``, ... (or ``name[1,1]``, ... for a matrix) in order."""
    if name in comp.variables:
        return [name]
    prefix = name + "["
    elems = [n for n in comp.variables if n.startswith(prefix) and n.endswith("]")]

    def key(n: str) -> tuple[int, ...]:
        return tuple(int(i) for i in n[len(prefix):-1].split(","))

    try:
        return sorted(elems, key=key)
    except ValueError:
        return sorted(elems)


def expand_connection(text: str, comps: Mapping[str, Component]) -> list[Connection]:
    """Resolve and check one connection, expanding vector shorthand."""
    a, av, b, bv = parse_connection(text)
    for c in (a, b):
        if c not in comps:
            raise SystemStructureError(
                f"connection {text!r}: no component {c!r} (components: {', '.join(comps)})"
            )
    ca, cb = comps[a], comps[b]
    src = vector_elements(ca, av)
    dst = vector_elements(cb, bv)
    if not src:
        raise SystemStructureError(f"connection {text!r}: "
                           + ca.unknown_variable_message(av, "output"))
    if not dst:
        raise SystemStructureError(f"connection {text!r}: "
                           + cb.unknown_variable_message(bv, "input"))
    if len(src) != len(dst):
        raise SystemStructureError(
            f"connection {text!r}: size mismatch, {a}.{av} has {len(src)} elements and "
            f"{b}.{bv} has {len(dst)}"
        )
    out = []
    for s, d in zip(src, dst):
        vs, vd = ca.variables[s], cb.variables[d]
        if vs.causality != "output":
            raise SystemStructureError(
                f"connection {text!r}: {a}.{s} is {vs.causality}, not an output "
                f"(outputs of {a}: {summarise([n for n, v in ca.variables.items() if v.causality == 'output'])})"
            )
        if vd.causality != "input":
            why = (f"a parameter is set in [components.{b}.parameters], not connected"
                   if vd.causality == "parameter" else f"an {vd.causality} cannot be driven"
                   if vd.causality[0] in "aeiou" else f"a {vd.causality} cannot be driven")
            raise SystemStructureError(
                f"connection {text!r}: {b}.{d} is {vd.causality}, not an input: {why} "
                f"(inputs of {b}: "
                f"{summarise([n for n, v in cb.variables.items() if v.causality == 'input'])})"
            )
        for comp, var in ((ca, s), (cb, d)):
            problem = comp.exchange_problem(var)
            if problem:
                raise SystemStructureError(f"connection {text!r}: {comp.name}.{var} {problem}")
        why = conversion_problem(vs.fmi_type, vd.fmi_type)
        if why:
            raise SystemStructureError(f"connection {text!r}: " + _conversion_refused(
                f"{a}.{s}", vs.fmi_type, f"{b}.{d}", vd.fmi_type, why))
        if vs.unit and vd.unit and vs.unit != vd.unit:
            raise SystemStructureError(f"connection {text!r}: unit mismatch, {a}.{s} is in {vs.unit} "
                               f"and {b}.{d} in {vd.unit}")
        out.append(Connection(a, s, b, d, text))
    return out


def _conversion_refused(src: str, src_type: str, dst: str, dst_type: str, why: str) -> str:
    """The message for a connection whose values would not arrive unchanged,
    with the types that would do on either end."""
    into = [t for t in EXCHANGE_TYPES if not conversion_problem(src_type, t)]
    out_of = [t for t in EXCHANGE_TYPES if not conversion_problem(t, dst_type)]
    return (f"{src} is {src_type} and {dst} is {dst_type}, and {why}; the master converts "
            f"only where every value arrives unchanged: connect {src} to an input of type "
            f"{' or '.join(into)}, or {dst} to an output of type {' or '.join(out_of)} (or "
            f"convert in a component between them)")


def expand_connections(texts: Sequence[str], comps: Mapping[str, Component]) -> list[Connection]:
    conns: list[Connection] = []
    driven: dict[tuple[str, str], Connection] = {}
    for text in texts:
        try:
            expanded = expand_connection(text, comps)
        except SystemStructureError as exc:
            exc.key = exc.key or ("connections", text)
            raise
        for c in expanded:
            key = (c.dst, c.dst_var)
            if key in driven:
                raise SystemStructureError(
                    f"connection {text!r}: {c.dst}.{c.dst_var} is already driven by "
                    f"{driven[key].src}.{driven[key].src_var} ({driven[key].text!r})",
                    ("connections", text))
            driven[key] = c
            conns.append(c)
    return conns


def _shape(value: list | tuple) -> tuple[int, ...]:
    """``(n,)`` for a list of values, ``(rows, columns)`` for a list of equal
    rows; anything else (ragged rows, rows mixed with values, deeper lists,
    empty) is refused by what it is."""
    if not value:
        raise ValueError("an empty list sets nothing")
    rows = [isinstance(x, (list, tuple)) for x in value]
    if not any(rows):
        return (len(value),)
    if not all(rows):
        raise ValueError("a list that mixes values and lists (a vector is [x, y, ...], "
                         "a matrix [[row 1], [row 2], ...])")
    lengths = [len(r) for r in value]
    if any(isinstance(x, (list, tuple)) for r in value for x in r):
        raise ValueError("a list nested more than two deep "
                         "(a matrix is [[row 1], [row 2], ...])")
    if len(set(lengths)) > 1:
        raise ValueError(f"a ragged matrix: its rows have {', '.join(map(str, lengths))} "
                         f"elements; every row needs the same number")
    if lengths[0] == 0:
        raise ValueError("a matrix of empty rows sets nothing")
    return (len(value), lengths[0])


def declared_shape(comp: Component, name: str) -> tuple[int, ...] | None:
    """The shape of the vector or matrix port ``name`` of ``comp`` from its
    elements' names (``H[1]``..``H[6]`` -> ``(6,)``, ``M[1,1]``..``M[6,6]``
    -> ``(6, 6)``); ``()`` for a scalar variable, None for no variable."""
    if name in comp.variables:
        return ()
    elems = vector_elements(comp, name)
    if not elems:
        return None
    try:
        idx = [tuple(int(i) for i in e[len(name) + 1:-1].split(",")) for e in elems]
    except ValueError:
        return (len(elems),)
    return tuple(max(i[d] for i in idx) for d in range(len(idx[0])))


#: causalities that take a value before initialization (others: by their ``initial``)
_SETTABLE = ("parameter", "structuralParameter", "input")
#: values of each FMI type: (test, what is allowed)
VALUE_TYPES: dict[str, tuple[Any, str]] = {
    "Real": (is_number, "a number"),
    "Integer": (lambda v: is_whole(v, -2**31) and v < 2**31, "a whole number (32 bits)"),
    "Boolean": (lambda v: isinstance(v, bool), "true or false"),
    "String": (lambda v: isinstance(v, str), "a string in quotes"),
}


def expand_values(comp: Component, values: Mapping[str, Any], what: str) -> dict[str, Any]:
    """Parameters or start values by variable name; a list sets a vector
    (``H = [-2, ...]`` -> ``H[1]``...), a list of lists a matrix (``M[i,j]``).

    Every value is checked against the FMU's declaration: a vector or matrix
    gets all its elements (a shorter list would leave the rest at the FMU's
    defaults unnoticed; single elements are set by name, ``"H[3]" = -1``),
    each value has the variable's type (no ``true`` for a number, no number
    for a string, no NaN), and only what can be set before initialization
    is set: parameters and inputs, and for start values the outputs and
    states the FMU declares with an exact or approximate start.  Structural
    parameters come first, in the order they are to be set."""
    section = "parameters" if what == "parameter" else "start"
    if not isinstance(values, Mapping):
        raise SystemStructureError(
            f"components.{comp.name}.{section}: must be a table of variable = value, "
            f"{got(values)}", ("components", comp.name, section))
    initial = {n: v.initial for n, v in comp.variables.items()}
    out: dict[str, Any] = {}
    for name, value in values.items():
        key = ("components", comp.name, section, name)

        def bad(message: str) -> SystemStructureError:
            return SystemStructureError(f"{what} {comp.name}.{name}: {message}", key)

        shape = declared_shape(comp, name)
        if shape is None:
            raise bad(comp.unknown_variable_message(
                name, "parameter" if what == "parameter" else None))
        if isinstance(value, Mapping):
            raise bad(f"{got(value)}; a value is a number, a string, true or false, a list "
                      f"(a vector) or a list of lists (a matrix)")
        flat = _elements(comp, name, value, shape, bad)
        for n, x in flat:
            out[n] = _checked_value(comp, n, x, what, initial.get(n), bad)
    # structural parameters first: an FMU may reset what depends on them when they are set
    first = [n for n in out if comp.variables[n].causality == "structuralParameter"]
    return {n: out[n] for n in first + [n for n in out if n not in first]}


def _elements(comp: Component, name: str, value: Any, shape: tuple[int, ...],
              bad: Callable[[str], SystemStructureError]) -> list[tuple[str, Any]]:
    """``(element name, value)`` of a value for the variable ``name`` of that
    declared shape: a list for a vector, a list of lists for a matrix, else
    one value for a scalar."""
    if isinstance(value, (list, tuple)):
        if not shape:
            raise bad(_shape_mismatch(comp, name, shape, ()))
        try:
            given = _shape(value)
        except ValueError as exc:
            raise bad(f"{exc}, got {shown(value)}") from None
        if given != shape:
            raise bad(_shape_mismatch(comp, name, shape, given))
        if len(given) == 1:
            flat = [(f"{name}[{i}]", x) for i, x in enumerate(value, 1)]
        else:
            flat = [(f"{name}[{i},{j}]", x) for i, row in enumerate(value, 1)
                    for j, x in enumerate(row, 1)]
        if any(n not in comp.variables for n, _ in flat):  # gaps in the numbering
            missing = next(n for n, _ in flat if n not in comp.variables)
            raise bad(f"{comp.name} has no variable {missing!r}; set the elements by name")
        return flat
    if shape:
        n = math.prod(shape)
        form = "a list" if len(shape) == 1 else f"a {shape[0]}x{shape[1]} list of lists"
        raise bad(f"{got(value)}, but {name} has {n} elements "
                  f"({summarise(vector_elements(comp, name), 4)}): give {form}, or "
                  f"set one element by name (\"{vector_elements(comp, name)[0]}\" = ...)")
    return [(name, value)]


def _shape_mismatch(comp: Component, name: str, shape: tuple[int, ...],
                    given: tuple[int, ...]) -> str:
    elems = vector_elements(comp, name)
    if not shape:
        return f"{name} is a single value, not a vector: give one value"
    size = " x ".join(map(str, given))
    declared = (f"a vector of {shape[0]} elements" if len(shape) == 1
                else f"a {shape[0]} x {shape[1]} matrix")
    gave = (f"{given[0]} value{'s' if given[0] != 1 else ''} given" if len(given) == 1
            else f"a {size} matrix given")
    return (f"{gave}, but {name} is {declared} ({summarise(elems, 4)}): give all of them, "
            f"or set single elements by name (\"{elems[0]}\" = ...)")


def _checked_value(comp: Component, name: str, value: Any, what: str, initial: str | None,
                   bad: Any) -> Any:
    """``value`` for variable ``name`` (whose FMI ``initial`` is given),
    converted to its type (``2.0`` for an Integer is 2), after the checks of
    type and causality."""
    v = comp.variables[name]
    if v.variability == "constant":
        raise bad(f"{name} is a constant of the FMU; it cannot be set")
    settable = v.causality in _SETTABLE or (what == "start value"
                                             and initial in ("exact", "approx"))
    if not settable:
        if what == "parameter":
            hint = ("computed by the FMU from its parameters" if v.causality ==
                    "calculatedParameter" else f"{v.causality}, not a parameter")
            if initial in ("exact", "approx"):
                port = re.sub(r"\[[\d,]+\]$", "", v.name)
                hint += f"; its initial value is a start value (start = {{ {port} = ... }})"
            params = [n for n, x in comp.variables.items() if x.causality == "parameter"]
            raise bad(f"{name} is {hint} (parameters of {comp.name}: {summarise(params)})")
        raise bad(f"{name} is {'an' if v.causality[0] in 'aeiou' else 'a'} {v.causality} "
                  f"that the FMU calculates (initial = {initial or 'calculated'}): it takes "
                  f"no start value")
    label, test, allowed = value_rule(v)
    if isinstance(value, (list, tuple, Mapping)) or not test(value):
        raise bad(f"{name} is {label}: give {allowed}, {got(value)}")
    if v.type == "Real" and math.isnan(value):
        raise bad(f"{name} is {label}: NaN is no value to set (give a number)")
    if name in comp.sizes and value != v.start:
        arrays = comp.sizes[name]
        raise bad(f"{name} sizes {', '.join(arrays)}, which the master lays out "
                  f"as the FMU's modelDescription declares them ({name} = {v.start}): it cannot "
                  f"be changed here (leave it at {v.start}, or use an FMU built for the size "
                  f"you need)")
    return int(value) if v.type == "Integer" else value


#: the largest finite Float32
FLOAT32_MAX = 3.4028234663852886e38


def value_rule(v: Variable) -> tuple[str, Callable[[Any], bool], str]:
    """``(type, test, what to give)`` for the values of variable ``v``: by
    its FMI 3.0 type (an Int8 takes -128..127, a Float32 a number up to
    3.4e38), else by its kind (:data:`VALUE_TYPES`)."""
    t = EXCHANGE_TYPES.get(v.fmi_type)
    if t is None or t.kind == "bool":
        test, allowed = VALUE_TYPES.get(v.type, (lambda x: True, ""))
        return v.type if t is None else v.fmi_type, test, allowed
    if t.kind == "float":
        if t.bits == 53:
            return v.fmi_type, is_number, "a number"
        return (v.fmi_type, lambda x: is_number(x) and not (math.isfinite(x)
                                                            and abs(x) > FLOAT32_MAX),
                f"a number within +-{FLOAT32_MAX:.7g} (or an infinity)")
    return (v.fmi_type, lambda x: is_whole(x, t.low) and x <= t.high,
            f"a whole number from {t.low} to {t.high}")

