"""The FMI 3.0 version of each FMU, made from its FMI 2.0 one.

One build makes both (:func:`fmus.build.build`): ``<Model>.fmu`` (FMI 2.0,
the name every scenario, SSP file and host has used) and
``<Model>-fmi3.fmu`` (FMI 3.0; :func:`fmi3_name`).  The FMI 3.0 archive
holds the same files (the slave, ``plant/``, ``controller/``, the kernels,
pythonfmu's binary behind the status shim, which serves both versions:
``fmus/shim/fmi3.c``), the binaries under FMI 3.0's platform folders
(``binaries/x86_64-linux``, ``binaries/x86_64-windows``), and a
``modelDescription.xml`` generated here from the completed FMI 2.0 one and
the slave's :attr:`fmus.slave.PortSlave.arrays`: what a model writes about
its ports (names, causality, units, descriptions, start values, limits,
dependencies) is written once, in its slave, and both descriptions come
from it.

Arrays.  A port the slave registers as a vector or matrix (``tau[1..6]``,
``M[i,j]``) is one FMI 3.0 ``Float64`` array (``tau`` of ``Dimension
start="6"``, ``M`` 6 x 6, row-major), whose value reference is that of its
first FMI 2.0 element; the shim maps it onto the elements.  FMI 3.0 gives
an array one unit: where the elements have different ones (``tau``: N on
the forces, N.m on the torques) the array declares none and its
description says which element has which.  Dependencies are those of the
elements, by array.

Model exchange.  Where the FMI 2.0 description declares ``ModelExchange``
(AUVPlant, Actuator), so does the FMI 3.0 one, served by the same binary:
the states are the arrays (``r``, ``quat``, ``nu``; ``tau``) with their
``nominal``; each ``der(x)`` array (``PortSlave.continuous_states``
declares it beside its state array) has ``derivative=`` the state's value
reference and is a ``ContinuousStateDerivative`` and an ``InitialUnknown``
with the dependencies of its elements; the model has no event indicators.

Not in FMI 3.0: input derivatives (FMI 2.0 ``canInterpolateInputs``; FMI
3.0 replaced them by intermediate update, which these FMUs do not
provide), so the FMI 3.0 plant holds its inputs over a step.  Output
derivatives are ``fmi3GetOutputDerivatives`` (``maxOutputDerivativeOrder``).
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

#: ``<Model>`` + this is the file name of the FMI 3.0 version
SUFFIX = "-fmi3"
#: FMI 2.0 platform folders and the FMI 3.0 ones
PLATFORMS = {"linux64": "x86_64-linux", "win64": "x86_64-windows"}
#: children of fmiModelDescription in the order of the FMI 3.0 schema
SCHEMA_ORDER = ["ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories",
                "DefaultExperiment", "ModelVariables", "ModelStructure"]
_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


def fmi3_name(model: str) -> str:
    """The FMU name (and file stem) of the FMI 3.0 version of ``model``."""
    return model + SUFFIX


def model_of(name: str) -> str:
    """The model a project FMU name is a version of (``AUVPlant-fmi3`` -> ``AUVPlant``)."""
    return name[:-len(SUFFIX)] if name.endswith(SUFFIX) else name


def _runs(units: list[str]) -> str:
    """``N [1..3], N.m [4..6]``: which elements have which unit."""
    out, start = [], 0
    for i in range(1, len(units) + 1):
        if i == len(units) or units[i] != units[start]:
            where = f"[{start + 1}]" if i - start == 1 else f"[{start + 1}..{i}]"
            out.append(f"{units[start]} {where}")
            start = i
    return ", ".join(out)


def _same(values: list[Any]) -> Any:
    """The value all of ``values`` share, or None."""
    return values[0] if values and all(v == values[0] for v in values) else None


def model_description(fmi2_xml: bytes, slave) -> bytes:
    """The FMI 3.0 ``modelDescription.xml`` of the FMU whose completed FMI
    2.0 description is ``fmi2_xml`` and whose slave is ``slave``."""
    src = ET.fromstring(fmi2_xml)
    scalars = src.find("ModelVariables").findall("ScalarVariable")
    by_vr = {int(sv.get("valueReference")): sv for sv in scalars}
    index_vr = {i: int(sv.get("valueReference")) for i, sv in enumerate(scalars, start=1)}
    port_of: dict[int, int] = {}  # FMI 2.0 value reference -> FMI 3.0 one
    arrays = {port.first: (name, port) for name, port in slave.arrays.items()}
    for first, (_, port) in arrays.items():
        for k in range(port.size):
            port_of[first + k] = first
    for vr in by_vr:
        port_of.setdefault(vr, vr)
    # model exchange: der(x) -> the FMI 3.0 variable of its state x
    derivative_of = {vr: port_of[index_vr[int(next(iter(sv)).get("derivative"))]]
                     for vr, sv in by_vr.items() if next(iter(sv)).get("derivative")}

    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": src.get("modelName"),
        "instantiationToken": "{" + src.get("guid") + "}",
        "description": src.get("description", ""), "version": src.get("version", ""),
        "generationTool": src.get("generationTool", "")})
    cs2 = src.find("CoSimulation")
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": cs2.get("modelIdentifier"),
        "canHandleVariableCommunicationStepSize": "true",
        "canGetAndSetFMUState": cs2.get("canGetAndSetFMUstate", "false"),
        "canSerializeFMUState": cs2.get("canSerializeFMUstate", "false"),
        "needsExecutionTool": cs2.get("needsExecutionTool", "false"),
        "hasEventMode": "false"})
    if cs2.get("maxOutputDerivativeOrder"):
        cs.set("maxOutputDerivativeOrder", cs2.get("maxOutputDerivativeOrder"))
    me2 = src.find("ModelExchange")
    if me2 is not None:  # the same binary serves both (fmus/shim/fmi3.c over me.c)
        ET.SubElement(root, "ModelExchange", {
            "modelIdentifier": me2.get("modelIdentifier"),
            "needsExecutionTool": me2.get("needsExecutionTool", "false"),
            "canGetAndSetFMUState": me2.get("canGetAndSetFMUstate", "false"),
            "canSerializeFMUState": me2.get("canSerializeFMUstate", "false"),
            "needsCompletedIntegratorStep": "false"})
    for tag in ("UnitDefinitions", "DefaultExperiment"):
        if src.find(tag) is not None:
            root.append(src.find(tag))
    cats = ET.SubElement(root, "LogCategories")
    for c in src.find("LogCategories") if src.find("LogCategories") is not None else ():
        ET.SubElement(cats, "Category", {"name": c.get("name"), "description":
                                         c.get("description", "").replace("fmi2", "fmi3")})

    variables = ET.SubElement(root, "ModelVariables")
    # FMI 3.0 declares the independent variable; its value reference is the
    # one after the slave's last, which the shim serves (fmus/shim/fmi3.c)
    ET.SubElement(variables, "Float64", {"name": "time", "valueReference": str(len(slave.vars)),
                                         "causality": "independent",
                                         "variability": "continuous",
                                         "description": "simulation time"})
    for vr in sorted(by_vr):
        if port_of[vr] != vr:
            continue  # an element inside an array, declared with its first
        sv = by_vr[vr]
        typed = next(iter(sv))
        kind = _TYPES[typed.tag]
        attrs = {"name": sv.get("name"), "valueReference": str(vr),
                 "causality": sv.get("causality", "local"),
                 "variability": sv.get("variability", "continuous")}
        description = sv.get("description", "")
        start = typed.get("start")
        dimensions: tuple[int, ...] = ()
        if vr in arrays:
            name, port = arrays[vr]
            members = [by_vr[vr + k] for k in range(port.size)]
            elements = [next(iter(m)) for m in members]
            attrs["name"] = name
            dimensions = port.shape
            description = port.description
            if port.labels:
                description += f" ({', '.join(port.labels)})"
            units = [e.get("unit", "") for e in elements]
            if _same(units) is None and len(port.shape) == 1:
                description += f"; units: {_runs(units)}"
            starts = [e.get("start") for e in elements]
            start = " ".join(starts) if all(s is not None for s in starts) else None
            for attr in ("unit", "min", "max", "nominal"):
                shared = _same([e.get(attr) for e in elements])
                if shared is None:
                    typed.attrib.pop(attr, None)
                else:
                    typed.set(attr, shared)
        if description:
            attrs["description"] = description
        if sv.get("initial"):
            attrs["initial"] = sv.get("initial")
        for attr in ("unit", "min", "max", "nominal"):
            if typed.get(attr) is not None:
                attrs[attr] = typed.get(attr)
        if vr in derivative_of:
            attrs["derivative"] = str(derivative_of[vr])
        if start is not None and kind != "String":
            attrs["start"] = "true" if kind == "Boolean" and start == "true" else start
        var = ET.SubElement(variables, kind, attrs)
        if start is not None and kind == "String":
            ET.SubElement(var, "Start", value=start)
        for n in dimensions:
            ET.SubElement(var, "Dimension", start=str(n))

    structure = ET.SubElement(root, "ModelStructure")
    for tag, tag3 in (("Outputs", "Output"), ("Derivatives", "ContinuousStateDerivative"),
                      ("InitialUnknowns", "InitialUnknown")):
        listed = src.find(f"ModelStructure/{tag}")
        if listed is None:
            continue
        deps: dict[int, set[int] | None] = {}
        for u in listed.findall("Unknown"):
            port = port_of[index_vr[int(u.get("index"))]]
            text = u.get("dependencies")
            if text is None or deps.get(port, set()) is None:
                deps[port] = None
            else:
                deps.setdefault(port, set()).update(port_of[index_vr[int(i)]]
                                                    for i in text.split())
        for port in sorted(deps):
            attrs = {"valueReference": str(port)}
            if deps[port] is not None:
                attrs["dependencies"] = " ".join(map(str, sorted(deps[port])))
            ET.SubElement(structure, tag3, attrs)
    root[:] = sorted(root, key=lambda e: SCHEMA_ORDER.index(e.tag))
    for el in root.iter():
        el.tail = el.text = None if el.text is None or not el.text.strip() else el.text
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(encoding="UTF-8")


def write_fmu(fmi2_fmu: Path, slave, dest: Path) -> None:
    """Write to ``dest`` the FMI 3.0 version of the FMI 2.0 FMU ``fmi2_fmu``
    (its files, the binaries in FMI 3.0's platform folders, the FMI 3.0
    model description and the documentation page made from them)."""
    from .documentation import index_html
    from .standalone import RECORD

    description, binaries, runtime = b"", {}, None
    with zipfile.ZipFile(fmi2_fmu) as src, zipfile.ZipFile(dest, "x", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            name = item.filename
            data = src.read(name)
            if name == "modelDescription.xml":
                data = description = model_description(data, slave)
            elif name.startswith("binaries/"):
                parts = name.split("/")
                if len(parts) > 1 and parts[1] in PLATFORMS:
                    parts[1] = PLATFORMS[parts[1]]
                name = "/".join(parts)
                if not name.endswith("/"):
                    binaries[name] = data
            elif name == RECORD:
                runtime = data.decode()
            if name != "documentation/index.html":
                dst.writestr(name, data)
        dst.writestr("documentation/index.html", index_html(description, binaries, runtime))
