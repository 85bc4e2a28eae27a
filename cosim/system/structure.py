"""System structure: components, connections, and their checks.

A connection ``"plant.r -> controller.r"`` joins an output to an input; when
``r`` is a vector port (``r[1]``, ``r[2]``, ... in FMI structured naming) it
stands for all its elements, in order.  Checks are made against the FMUs'
own declarations: the component and variable exist, an output drives an
input, types match, vector sizes match, units agree, no input is driven
twice.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from ..errors import CosimError
from ..fmi import Component, summarise


class SystemStructureError(CosimError):
    """The system description is inconsistent with the FMUs."""




@dataclass
class ComponentSpec:
    """One component of a system, as the scenario describes it."""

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
    m = _CONN.match(text)
    if not m:
        raise SystemStructureError(
            f"connection {text!r}: expected 'component.variable -> component.variable', "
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
            raise SystemStructureError(
                f"connection {text!r}: {b}.{d} is {vd.causality}, not an input: an output "
                f"cannot be driven (inputs of {b}: "
                f"{summarise([n for n, v in cb.variables.items() if v.causality == 'input'])})"
            )
        if vs.type != vd.type:
            raise SystemStructureError(f"connection {text!r}: type mismatch, {a}.{s} is {vs.type} and "
                               f"{b}.{d} is {vd.type}")
        if vs.type != "Real":
            raise SystemStructureError(f"connection {text!r}: {a}.{s} is {vs.type}; only Real signals "
                               f"are exchanged")
        if vs.unit and vd.unit and vs.unit != vd.unit:
            raise SystemStructureError(f"connection {text!r}: unit mismatch, {a}.{s} is in {vs.unit} "
                               f"and {b}.{d} in {vd.unit}")
        out.append(Connection(a, s, b, d, text))
    return out


def expand_connections(texts: Sequence[str], comps: Mapping[str, Component]) -> list[Connection]:
    conns: list[Connection] = []
    driven: dict[tuple[str, str], Connection] = {}
    for text in texts:
        for c in expand_connection(text, comps):
            key = (c.dst, c.dst_var)
            if key in driven:
                raise SystemStructureError(
                    f"connection {text!r}: {c.dst}.{c.dst_var} is already driven by "
                    f"{driven[key].src}.{driven[key].src_var} ({driven[key].text!r})"
                )
            driven[key] = c
            conns.append(c)
    return conns


def expand_values(comp: Component, values: Mapping[str, Any], what: str) -> dict[str, Any]:
    """Parameters or start values by variable name; a list sets a vector
    (``H = [-2, ...]`` -> ``H[1]``...), a list of lists a matrix (``M[i,j]``)."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        if isinstance(value, (list, tuple)):
            flat: list[tuple[str, Any]] = []
            if value and isinstance(value[0], (list, tuple)):
                for i, row in enumerate(value, 1):
                    for j, x in enumerate(row, 1):
                        flat.append((f"{name}[{i},{j}]", x))
            else:
                flat = [(f"{name}[{i}]", x) for i, x in enumerate(value, 1)]
            for n, x in flat:
                if n not in comp.variables:
                    elems = vector_elements(comp, name)
                    raise SystemStructureError(
                        f"{what} {comp.name}.{name}: {len(value)} values given, but "
                        + (f"{name} has {len(elems)} elements" if elems
                           else comp.unknown_variable_message(name))
                    )
                out[n] = x
        else:
            if name not in comp.variables:
                raise SystemStructureError(f"{what} {comp.name}.{name}: "
                                   + comp.unknown_variable_message(name, "parameter"
                                                                   if what == "parameter" else None))
            out[name] = value
    for n in out:
        v = comp.variables[n]
        if what == "parameter" and v.causality not in ("parameter", "calculatedParameter", "input"):
            raise SystemStructureError(f"{what} {comp.name}.{n}: is {v.causality}, not a parameter")
    return out
