"""A scenario's system written as an ``.ssp`` archive that other FMI tools
load (OMSimulator, libcosim, Ecos, ``fmpy.ssp``); the layout is in
:mod:`cosim.ssp.format`."""
from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

from lxml import etree

from ..fmi import Component, Variable
from ..system.description import Scenario
from ..system.graph import evaluation_order
from ..system.settings import Settings
from ..system.structure import (
    ComponentSpec, Connection, SystemStructureError, expand_connections, expand_values,
)
from .format import (
    ANNOTATION_TYPE, COSIM_NS, FMU_MIME, NS, OSP_ANNOTATION_TYPE, OSP_NS, PARAMETER_SET,
    SSD_NAME, SSV_MIME, SSPError, _INTERFACE_TO_SSP, _declarations, _q, schema_errors,
    ssv_member,
)


def _xs_double(x: float) -> str:
    """``repr`` (the shortest string that reads back as the same double) in
    XML Schema's spelling of the special values."""
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    return repr(float(x))


def _type_element(parent: etree._Element, prefix: str, var: Variable,
                  value: Any | None = None) -> None:
    """``<ssc:Real unit="m"/>`` for a connector, ``<ssv:Real value=".."/>`` for a parameter."""
    tag = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean"}.get(var.type, "String")
    el = etree.SubElement(parent, _q(prefix, tag))
    if value is not None:
        if tag == "Real":
            el.set("value", _xs_double(float(value)))
        elif tag == "Integer":
            el.set("value", str(int(value)))
        elif tag == "Boolean":
            el.set("value", "true" if bool(value) else "false")
        else:
            el.set("value", str(value))
    if tag == "Real" and var.unit:
        el.set("unit", var.unit)


def _units_element(parent: etree._Element, units: Mapping[str, Any]) -> None:
    """``<ssc:Unit name=".."><ssc:BaseUnit kg=".." .../></ssc:Unit>`` for each unit."""
    if not units:
        return
    box = etree.SubElement(parent, f"{{{etree.QName(parent).namespace}}}Units")
    for name, base in sorted(units.items()):
        u = etree.SubElement(box, _q("ssc", "Unit"), name=name)
        b = etree.SubElement(u, _q("ssc", "BaseUnit"))
        for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            if getattr(base, k, 0):
                b.set(k, str(int(getattr(base, k))))
        if getattr(base, "factor", 1.0) != 1.0:
            b.set("factor", _xs_double(base.factor))
        if getattr(base, "offset", 0.0) != 0.0:
            b.set("offset", _xs_double(base.offset))


def _annotation(parent: etree._Element, tag: str, attrs: Mapping[str, str]) -> etree._Element:
    """``<Annotations><ssc:Annotation type=ANNOTATION_TYPE><cosim:tag .../>`` under ``parent``
    (``Annotations`` is in the parent's namespace, and made once)."""
    ns = etree.QName(parent).namespace
    box = parent.find(f"{{{ns}}}Annotations")
    if box is None:
        box = etree.SubElement(parent, f"{{{ns}}}Annotations")
    ann = etree.SubElement(box, _q("ssc", "Annotation"), type=ANNOTATION_TYPE)
    return etree.SubElement(ann, _q("cosim", tag), dict(attrs))


def _osp_step(experiment: etree._Element, step: float) -> None:
    """The macro step as libcosim reads it: ``<ssc:Annotation
    type="com.opensimulationplatform"><osp:Algorithm><osp:FixedStepAlgorithm
    baseStepSize=".."/>``.  libcosim walks the children of ``osp:Algorithm``
    as algorithms, attributes included, so ``xmlns:osp`` is declared on the
    root element, never on ``osp:Algorithm`` ("Unknown algorithm")."""
    box = etree.SubElement(experiment, _q("ssd", "Annotations"))
    ann = etree.SubElement(box, _q("ssc", "Annotation"), type=OSP_ANNOTATION_TYPE)
    algorithm = etree.SubElement(ann, _q("osp", "Algorithm"))
    etree.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), baseStepSize=_xs_double(step))


def _settings_attrs(st: Settings) -> tuple[dict[str, str], dict[str, list[str]]]:
    scalars, lists = {}, {}
    for f in fields(Settings):
        v = getattr(st, f.name)
        if v is None or f.name in ("start", "stop"):  # DefaultExperiment has them
            continue
        if isinstance(v, list):
            lists[f.name] = [str(x) for x in v]
        elif isinstance(v, bool):
            scalars[f.name] = "true" if v else "false"
        elif isinstance(v, float):
            scalars[f.name] = _xs_double(v)
        elif isinstance(v, dict):  # {component: order}, as "a=1,b=2"
            scalars[f.name] = ",".join(f"{k}={x}" for k, x in v.items())
        else:
            scalars[f.name] = str(v)
    return scalars, lists


@dataclass
class SystemStructure:
    """The documents and files of an SSP archive, before they are zipped."""

    ssd: bytes
    ssvs: dict[str, bytes] = field(default_factory=dict)  # archive member -> parameter set
    fmus: dict[str, Path] = field(default_factory=dict)  # archive member -> file


#: a parameter or start value of one component: (name in the component, variable, value)
_Value = tuple[str, Variable, Any]


def _fmu_members(specs: Sequence[ComponentSpec]) -> tuple[dict[str, Path], dict[str, str]]:
    """Archive members of the distinct FMUs, and each component's member."""
    members: dict[str, Path] = {}
    source_of: dict[str, str] = {}
    for s in specs:
        fmu = Path(s.fmu).resolve()
        known = next((m for m, f in members.items() if f == fmu), None)
        if known is None:
            stem, n = fmu.stem, 1
            known = f"resources/{fmu.name}"
            while known in members:
                n += 1
                known = f"resources/{stem}_{n}{fmu.suffix}"
            members[known] = fmu
        source_of[s.name] = known
    return members, source_of


def dependency_order(specs: Sequence[ComponentSpec], comps: Mapping[str, Component],
                     conns: Sequence[Connection]) -> list[Connection]:
    """The connections, those out of direct-feedthrough components after
    every connection into them (in the master's evaluation order).  A tool
    that copies connections in the file's order after each step (fmpy's
    container) then sees each feedthrough output computed from the inputs
    of the same step, as this master does."""
    declared = {s.name: s.feedthrough for s in specs}
    deps: dict[str, dict[str, list[str]]] = {}
    for name, comp in comps.items():
        d = comp.outputs_depending_on_inputs()
        if declared[name] is not None:
            ins = [k for k, v in comp.variables.items() if v.causality == "input"]
            d = {o: (list(ins) if declared[name] else []) for o in d}
        deps[name] = d
    order, _ = evaluation_order(conns, deps, allow_loops=True)
    rank = {name: i + 1 for i, name in enumerate(order)}
    return sorted(conns, key=lambda c: rank.get(c.src, 0))


def array_connections(conns: Sequence[Connection],
                      comps: Mapping[str, Component]) -> list[Connection]:
    """The element connections with every run that joins all of one FMI 3.0
    array to all of another, element by element in order, written as one
    connection of the two arrays (the connectors :func:`_component` writes),
    at the place of its first element."""
    def array_of(comp: str, var: str) -> tuple[str | None, int]:
        v = comps[comp].variables[var]
        return v.array, v.index

    groups: dict[tuple[str, str, str, str], list[Connection]] = {}
    for c in conns:
        (a, i), (b, j) = array_of(c.src, c.src_var), array_of(c.dst, c.dst_var)
        if a is not None and b is not None and i == j:
            groups.setdefault((c.src, a, c.dst, b), []).append(c)
    whole = {key for key, members in groups.items()
             if len(members) == len(comps[key[0]].arrays[key[1]][1])
             == len(comps[key[2]].arrays[key[3]][1])}
    out: list[Connection] = []
    for c in conns:
        a, i = array_of(c.src, c.src_var)
        b, _ = array_of(c.dst, c.dst_var)
        key = (c.src, a, c.dst, b)
        if key in whole:
            if i == 0:
                out.append(Connection(c.src, a, c.dst, b, c.text))
        else:
            out.append(c)
    return out


def _connector_units(comp: Component) -> dict[str, Any]:
    """The FMU's unit definitions that have SI base units, by name."""
    return {u.name: u.baseUnit for u in comp.md.unitDefinitions if u.baseUnit is not None}


def _component(elements: etree._Element, s: ComponentSpec, comp: Component, source: str,
               values: Sequence[_Value], units: dict[str, Any]) -> None:
    """``<ssd:Component>`` with its connectors, its parameter binding (when it
    has values) and this master's settings for it; adds the units it uses."""
    el = etree.SubElement(elements, _q("ssd", "Component"), name=s.name, type=FMU_MIME,
                          source=source, implementation=_INTERFACE_TO_SSP.get(s.interface, "any"))
    box = etree.SubElement(el, _q("ssd", "Connectors"))
    defs = _connector_units(comp)
    for v in comp.variables.values():
        if v.causality not in ("input", "output") or v.index > 0:
            continue
        # an FMI 3.0 array is one connector, named as the FMU names it, so that
        # an FMI 3.0 tool finds it (its elements are no variables of the FMU)
        c = etree.SubElement(box, _q("ssd", "Connector"), name=v.array or v.name,
                             kind=v.causality)
        if v.description:
            c.set("description", v.description)
        _type_element(c, "ssc", v)
        if v.type == "Real" and v.unit and v.unit in defs:
            units[v.unit] = defs[v.unit]
    for _, var, _ in values:
        if var.type == "Real" and var.unit and var.unit in defs:
            units.setdefault(var.unit, defs[var.unit])
    if values:
        bindings = etree.SubElement(el, _q("ssd", "ParameterBindings"))
        etree.SubElement(bindings, _q("ssd", "ParameterBinding"), type=SSV_MIME,
                         source=ssv_member(s.name))
    _annotation(el, "Component", {
        "rate": str(int(s.rate)), "integrator": s.integrator, "substeps": str(int(s.substeps)),
        **({"feedthrough": "true" if s.feedthrough else "false"}
           if s.feedthrough is not None else {})})


def _component_values(s: ComponentSpec, comp: Component) -> list[_Value]:
    """A component's parameters and start values, vectors element by element."""
    out: list[_Value] = []
    for values, what in ((s.parameters, "parameter"), (s.start, "start value")):
        for n, v in expand_values(comp, values, what).items():
            out.append((n, comp.variables[n], v))
    return out


def _experiment(root: etree._Element, sc: Scenario) -> None:
    """``<ssd:DefaultExperiment>`` with libcosim's step annotation and this
    master's settings, recorded signals, plot panels and events."""
    scalars, lists = _settings_attrs(sc.settings)
    exp = etree.SubElement(root, _q("ssd", "DefaultExperiment"),
                           startTime=_xs_double(sc.settings.start),
                           stopTime=_xs_double(sc.settings.stop))
    _osp_step(exp, sc.settings.step)
    x = _annotation(exp, "Experiment", scalars)
    for key, tag, attr in (("record", "Record", "signal"), ("order", "Order", "component")):
        for v in lists.get(key, []):
            etree.SubElement(x, _q("cosim", tag), {attr: v})
    for panel, signal in sc.plot.items():
        etree.SubElement(x, _q("cosim", "Plot"), panel=panel, signal=signal)
    for ev in sc.events:
        etree.SubElement(x, _q("cosim", "Event"), time=_xs_double(ev.time),
                         component=ev.component, variable=ev.variable,
                         value=_xs_double(float(ev.value)), action=ev.action, text=ev.text)


def system_structure(sc: Scenario, name: str = "system") -> SystemStructure:
    """The SSD and the components' SSVs of a scenario's system (checked
    against its FMUs: the same checks the master makes before it runs)."""
    comps = {s.name: _declarations(s.name, s.fmu) for s in sc.components}
    conns = dependency_order(sc.components, comps, expand_connections(sc.connections, comps))
    members, source_of = _fmu_members(sc.components)
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap={
        "ssd": NS["ssd"], "ssc": NS["ssc"], "ssv": NS["ssv"], "cosim": COSIM_NS, "osp": OSP_NS},
        version="1.0", name=name, generationTool="auv2sm cosim.ssp")
    system = etree.SubElement(root, _q("ssd", "System"), name=name)
    if sc.description:
        system.set("description", sc.description)
    elements = etree.SubElement(system, _q("ssd", "Elements"))
    units: dict[str, Any] = {}
    ssvs: dict[str, bytes] = {}
    for s in sc.components:
        values = _component_values(s, comps[s.name])
        _component(elements, s, comps[s.name], source_of[s.name], values, units)
        if values:
            ssvs[ssv_member(s.name)] = _parameter_set(values, _connector_units(comps[s.name]))
    box = etree.SubElement(system, _q("ssd", "Connections"))
    for c in array_connections(conns, comps):
        etree.SubElement(box, _q("ssd", "Connection"), startElement=c.src,
                         startConnector=c.src_var, endElement=c.dst, endConnector=c.dst_var)
    _units_element(root, units)
    _experiment(root, sc)
    ssd = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return SystemStructure(ssd=ssd, ssvs=ssvs, fmus=members)


def _parameter_set(values: Sequence[_Value], units: Mapping[str, Any]) -> bytes:
    """One component's ``<ssv:ParameterSet name=PARAMETER_SET>``, names
    relative to the component."""
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]},
                         version="1.0", name=PARAMETER_SET, generationTool="auv2sm cosim.ssp")
    box = etree.SubElement(root, _q("ssv", "Parameters"))
    used = {}
    for pname, var, value in values:
        p = etree.SubElement(box, _q("ssv", "Parameter"), name=pname)
        _type_element(p, "ssv", var, value)
        if var.type == "Real" and var.unit in units:
            used[var.unit] = units[var.unit]
    _units_element(root, used)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def export_ssp(sc: Scenario, path: str | Path, name: str | None = None) -> Path:
    """Write the scenario's system as an SSP 1.0 archive at ``path``; the
    written SSD and SSVs are checked against the schemas first."""
    out = Path(path)
    if out.suffix != ".ssp":
        raise SSPError(f"export to {out}: an SSP archive is named *.ssp")
    try:
        st = system_structure(sc, name or (sc.path.stem if sc.path else out.stem))
    except SystemStructureError as exc:
        raise SSPError(f"export to {out}: {exc}") from None
    documents = {SSD_NAME: st.ssd, **st.ssvs}
    for member, data in documents.items():
        errors = schema_errors(etree.ElementTree(etree.fromstring(data)),
                               "ssd" if member == SSD_NAME else "ssv")
        if errors:
            raise SSPError(f"export to {out}: the generated {member} is not valid SSP 1.0 "
                           f"({'; '.join(errors[:3])}); this is a bug in cosim.ssp")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".ssp.part")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for member, data in documents.items():
            zf.writestr(member, data)
        for member, fmu in st.fmus.items():
            zf.write(fmu, member, compress_type=zipfile.ZIP_STORED)
    tmp.replace(out)
    return out
