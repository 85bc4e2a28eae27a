"""System interchange with SSP 1.0 (System Structure and Parameterization).

A scenario's system is written as an ``.ssp`` archive that other FMI tools
load (OMSimulator, libcosim, ``fmpy.ssp``)::

    SystemStructure.ssd        components, connectors (type, unit), connections
    resources/<FMU>.fmu        the FMUs, one file per distinct FMU
    resources/parameters.ssv   the scenario's parameter and start values

and an ``.ssp`` (or an unpacked ``.ssd`` next to its FMUs) is read back as
the same :class:`~cosim.scenario.Scenario` the master runs.  Vector ports are
written element by element (``plant.r[1]`` ... ``plant.r[3]``): SSP connects
scalar connectors.  What SSP 1.0 has no element for (the macro step, the
coupling algorithm, recorded signals, multi-rate, model-exchange integrator,
declared feedthrough, timed events) travels in annotations of type
:data:`ANNOTATION_TYPE`, which other tools skip.

Reading checks the files against the SSP 1.0 schemas shipped with fmpy and
then against the FMUs; every error names the file, the line and the element.
An archive is extracted member by member into a fresh temporary folder after
every member name was checked to stay inside it.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import stat
import tempfile
import weakref
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path, PurePosixPath
from typing import Any, Iterable, Mapping, Sequence

from lxml import etree

from ..errors import CosimError
from ..fmi import Component, Variable
from ..system.description import Scenario
from ..system.settings import Event, Settings
from ..system.structure import ComponentSpec, SystemStructureError, expand_connections, expand_values

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}
#: annotation type and namespace of this master's experiment and component settings
ANNOTATION_TYPE = "org.auv2sm.cosim"
COSIM_NS = "urn:org.auv2sm.cosim:1"

SSD_NAME = "SystemStructure.ssd"
SSV_NAME = "resources/parameters.ssv"
FMU_MIME = "application/x-fmu-sharedlibrary"
SSV_MIME = "application/x-ssp-parameter-set"

_INTERFACE_TO_SSP = {None: "any", "co-simulation": "CoSimulation",
                     "model-exchange": "ModelExchange"}
_INTERFACE_FROM_SSP = {v: k for k, v in _INTERFACE_TO_SSP.items()}
_COMPONENT_NAME = re.compile(r"^[A-Za-z_]\w*$")
_SCHEMAS = {"ssd": "SystemStructureDescription.xsd", "ssv": "SystemStructureParameterValues.xsd"}
_schema_cache: dict[str, etree.XMLSchema] = {}


class SSPError(CosimError):
    """An SSP archive or file that cannot be used as written."""


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix] if prefix != 'cosim' else COSIM_NS}}}{tag}"


def _short(text: str) -> str:
    """lxml messages with ``ssd:``-style prefixes instead of ``{namespace}``."""
    for p, uri in NS.items():
        text = text.replace("{" + uri + "}", p + ":")
    return text.replace("{" + COSIM_NS + "}", "cosim:")


def _describe(el: etree._Element) -> str:
    """``<ssd:Connection startElement="plant" ...>`` of an element, for messages."""
    tag = etree.QName(el).localname
    prefix = next((p for p, uri in NS.items() if uri == etree.QName(el).namespace), "")
    attrs = " ".join(f'{k}="{v}"' for k, v in el.attrib.items())
    return f"<{prefix + ':' if prefix else ''}{tag}{' ' + attrs if attrs else ''}>"


def _at(file: str, el: etree._Element) -> str:
    return f"{file}:{el.sourceline}: {_describe(el)}"


# -------------------------------------------------------------------- schemas


def schema_dir() -> Path:
    """The SSP 1.0 XML schemas that fmpy ships."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "ssp" / "schema"


def _schema(kind: str) -> etree.XMLSchema:
    if kind not in _schema_cache:
        _schema_cache[kind] = etree.XMLSchema(etree.parse(str(schema_dir() / _SCHEMAS[kind])))
    return _schema_cache[kind]


def schema_errors(doc: etree._ElementTree | etree._Element, kind: str) -> list[str]:
    """Violations of the SSP 1.0 schema (``kind`` "ssd" or "ssv") as
    ``line N: message`` strings; empty when the document is valid."""
    schema = _schema(kind)
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {_short(e.message)}" for e in schema.error_log]


def _parse(data: bytes, file: str, kind: str) -> etree._ElementTree:
    """Parse and schema-check one SSD or SSV document."""
    try:
        tree = etree.ElementTree(etree.fromstring(data, etree.XMLParser(remove_blank_text=False)))
    except etree.XMLSyntaxError as exc:
        raise SSPError(f"{file}:{exc.lineno}: not well-formed XML: {exc.msg}") from None
    errors = schema_errors(tree, kind)
    if errors:
        more = f" (and {len(errors) - 3} more)" if len(errors) > 3 else ""
        raise SSPError(f"{file}: not valid against the SSP 1.0 schema {_SCHEMAS[kind]}: "
                       + "; ".join(f"{file}:{e[5:]}" for e in errors[:3]) + more)
    return tree


def validate_ssp(path: str | Path) -> dict[str, list[str]]:
    """Schema errors of the ``.ssd`` and every ``.ssv`` in an archive (or of
    one ``.ssd`` / ``.ssv`` file), by member name; all lists empty when valid."""
    p = Path(path)
    docs: dict[str, bytes] = {}
    if p.suffix == ".ssp":
        with zipfile.ZipFile(p) as zf:
            for n in zf.namelist():
                if n.endswith((".ssd", ".ssv")):
                    docs[n] = zf.read(n)
    else:
        docs[p.name] = p.read_bytes()
    out = {}
    for name, data in docs.items():
        try:
            tree = etree.ElementTree(etree.fromstring(data))
        except etree.XMLSyntaxError as exc:
            out[name] = [f"line {exc.lineno}: {exc.msg}"]
            continue
        out[name] = schema_errors(tree, "ssd" if name.endswith(".ssd") else "ssv")
    return out


# --------------------------------------------------------------------- export


def _declarations(name: str, fmu: str | Path) -> Component:
    """The FMU's variables (read from its modelDescription; nothing is extracted)."""
    return Component(name, fmu, unzip_dir=os.devnull)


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
    (``Annotations`` is in the parent's namespace)."""
    box = etree.SubElement(parent, f"{{{etree.QName(parent).namespace}}}Annotations")
    ann = etree.SubElement(box, _q("ssc", "Annotation"), type=ANNOTATION_TYPE)
    return etree.SubElement(ann, _q("cosim", tag), dict(attrs))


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
        else:
            scalars[f.name] = str(v)
    return scalars, lists


@dataclass
class SystemStructure:
    """The documents and files of an SSP archive, before they are zipped."""

    ssd: bytes
    ssv: bytes | None
    fmus: dict[str, Path] = field(default_factory=dict)  # archive member -> file


def system_structure(sc: Scenario, name: str = "system") -> SystemStructure:
    """The SSD and SSV of a scenario's system (checked against its FMUs:
    the same checks the master makes before it runs)."""
    comps = {s.name: _declarations(s.name, s.fmu) for s in sc.components}
    conns = expand_connections(sc.connections, comps)
    members: dict[str, Path] = {}
    source_of: dict[str, str] = {}
    for s in sc.components:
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

    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap={
        "ssd": NS["ssd"], "ssc": NS["ssc"], "ssv": NS["ssv"], "cosim": COSIM_NS},
        version="1.0", name=name, generationTool="auv2sm cosim.ssp")
    system = etree.SubElement(root, _q("ssd", "System"), name=name)
    if sc.description:
        system.set("description", sc.description)
    params: list[tuple[str, Variable, Any]] = []
    units: dict[str, Any] = {}
    for s in sc.components:
        comp = comps[s.name]
        for values, what in ((s.parameters, "parameter"), (s.start, "start value")):
            for n, v in expand_values(comp, values, what).items():
                params.append((f"{s.name}.{n}", comp.variables[n], v))
    elements = etree.SubElement(system, _q("ssd", "Elements"))
    for s in sc.components:
        comp = comps[s.name]
        el = etree.SubElement(elements, _q("ssd", "Component"), name=s.name, type=FMU_MIME,
                              source=source_of[s.name],
                              implementation=_INTERFACE_TO_SSP.get(s.interface, "any"))
        box = etree.SubElement(el, _q("ssd", "Connectors"))
        defs = {u.name: u.baseUnit for u in comp.md.unitDefinitions if u.baseUnit is not None}
        for v in comp.variables.values():
            if v.causality not in ("input", "output"):
                continue
            c = etree.SubElement(box, _q("ssd", "Connector"), name=v.name, kind=v.causality)
            if v.description:
                c.set("description", v.description)
            _type_element(c, "ssc", v)
            if v.type == "Real" and v.unit and v.unit in defs:
                units[v.unit] = defs[v.unit]
        for _, var, _ in params:
            if var.type == "Real" and var.unit and var.unit in defs:
                units.setdefault(var.unit, defs[var.unit])
        _annotation(el, "Component", {
            "rate": str(int(s.rate)), "integrator": s.integrator, "substeps": str(int(s.substeps)),
            **({"feedthrough": "true" if s.feedthrough else "false"}
               if s.feedthrough is not None else {})})
    box = etree.SubElement(system, _q("ssd", "Connections"))
    for c in conns:
        etree.SubElement(box, _q("ssd", "Connection"), startElement=c.src,
                         startConnector=c.src_var, endElement=c.dst, endConnector=c.dst_var)
    # ParameterBindings belongs to TElement, before Elements: move it there
    ssv = None
    if params:
        binding_box = etree.Element(_q("ssd", "ParameterBindings"))
        etree.SubElement(binding_box, _q("ssd", "ParameterBinding"), type=SSV_MIME,
                         source=SSV_NAME)
        system.insert(0, binding_box)
        ssv = _parameter_set(f"{name} parameters", params, units)
    _units_element(root, units)
    scalars, lists = _settings_attrs(sc.settings)
    exp = etree.SubElement(root, _q("ssd", "DefaultExperiment"),
                           startTime=_xs_double(sc.settings.start),
                           stopTime=_xs_double(sc.settings.stop))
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
    ssd = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return SystemStructure(ssd=ssd, ssv=ssv, fmus=members)


def _parameter_set(name: str, params: Sequence[tuple[str, Variable, Any]],
                   units: Mapping[str, Any]) -> bytes:
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]},
                         version="1.0", name=name, generationTool="auv2sm cosim.ssp")
    box = etree.SubElement(root, _q("ssv", "Parameters"))
    used = {}
    for pname, var, value in params:
        p = etree.SubElement(box, _q("ssv", "Parameter"), name=pname)
        _type_element(p, "ssv", var, value)
        if var.type == "Real" and var.unit in units:
            used[var.unit] = units[var.unit]
    _units_element(root, used)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def export_ssp(sc: Scenario, path: str | Path, name: str | None = None) -> Path:
    """Write the scenario's system as an SSP 1.0 archive at ``path``; the
    written SSD and SSV are checked against the schemas first."""
    out = Path(path)
    if out.suffix != ".ssp":
        raise SSPError(f"export to {out}: an SSP archive is named *.ssp")
    try:
        st = system_structure(sc, name or (sc.path.stem if sc.path else out.stem))
    except SystemStructureError as exc:
        raise SSPError(f"export to {out}: {exc}") from None
    for member, data, kind in ((SSD_NAME, st.ssd, "ssd"), (SSV_NAME, st.ssv, "ssv")):
        if data is None:
            continue
        errors = schema_errors(etree.ElementTree(etree.fromstring(data)), kind)
        if errors:
            raise SSPError(f"export to {out}: the generated {member} is not valid SSP 1.0 "
                           f"({'; '.join(errors[:3])}); this is a bug in cosim.ssp")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".ssp.part")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(SSD_NAME, st.ssd)
        if st.ssv is not None:
            zf.writestr(SSV_NAME, st.ssv)
        for member, fmu in st.fmus.items():
            zf.write(fmu, member, compress_type=zipfile.ZIP_STORED)
    tmp.replace(out)
    return out


# ----------------------------------------------------------------- extraction


def _member_target(dest: Path, info: zipfile.ZipInfo, archive: Path) -> Path:
    """Where ``info`` would be written inside ``dest``; refuses names that
    leave it (``../x``, ``/x``, ``C:x``, backslash tricks) and symbolic links."""
    name = info.filename
    parts = PurePosixPath(name.replace("\\", "/")).parts
    why = None
    if name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", name):
        why = "it is an absolute path"
    elif ".." in parts:
        why = "it climbs out with '..'"
    elif stat.S_ISLNK(info.external_attr >> 16):
        why = "it is a symbolic link"
    target = (dest / Path(*parts)).resolve() if parts else dest
    if why is None and not target.is_relative_to(dest):
        why = f"it resolves to {target}"
    if why:
        raise SSPError(f"{archive}: archive member {name!r} would be written outside the "
                       f"extraction folder ({why}); the archive was refused and nothing was "
                       f"extracted: rebuild it with member paths relative to its root")
    return target


def safe_extract(archive: str | Path, dest: str | Path) -> list[Path]:
    """Extract every member of ``archive`` into ``dest`` (which must exist),
    after checking that none would land outside it; returns the files."""
    archive, dest = Path(archive), Path(dest).resolve()
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise SSPError(f"{archive}: not a readable SSP archive (a zip file): {exc}") from None
    with zf:
        infos = zf.infolist()
        targets = [_member_target(dest, i, archive) for i in infos]
        written = []
        for info, target in zip(infos, targets):
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(info) as src, open(target, "xb") as dst:
                shutil.copyfileobj(src, dst)
            written.append(target)
    return written


# --------------------------------------------------------------------- import


@dataclass
class _Binding:
    prefix: str  # prepended to every parameter name ("plant." for a component binding)
    tree: etree._ElementTree
    file: str


def _parse_value(p: etree._Element, file: str) -> tuple[str, Any]:
    for tag in ("Real", "Integer", "Boolean", "String"):
        el = p.find(f"ssv:{tag}", NS)
        if el is not None:
            text = el.get("value")
            if tag == "Real":
                return tag, float(text)
            if tag == "Integer":
                return tag, int(text)
            if tag == "Boolean":
                return tag, text.strip() in ("true", "1")
            return tag, text
    raise SSPError(f"{_at(file, p)}: only Real, Integer, Boolean and String parameter values "
                   f"are supported (map an Enumeration to its Integer value)")


class _Reader:
    """Reads one SSD (with its SSVs and FMUs found under ``root``) into a Scenario."""

    def __init__(self, ssd_path: Path, root: Path, label: str, members: Iterable[str]) -> None:
        self.root = root
        self.label = label  # how files are named in messages
        self.members = sorted(members)
        self.ssd_file = f"{label}{ssd_path.relative_to(root).as_posix()}"
        self.tree = _parse(ssd_path.read_bytes(), self.ssd_file, "ssd")

    def _file(self, ref: str, el: etree._Element, what: str) -> Path:
        """A file an element refers to, relative to the SSD, inside ``root``."""
        if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", ref) or ref.startswith("/"):
            raise SSPError(f"{_at(self.ssd_file, el)}: {what} {ref!r} is an absolute URI; "
                           f"refer to files inside the package with a relative path "
                           f"(e.g. resources/Model.fmu)")
        path = (self.root / ref).resolve()
        if not path.is_relative_to(self.root.resolve()) or ".." in PurePosixPath(ref).parts:
            raise SSPError(f"{_at(self.ssd_file, el)}: {what} {ref!r} points outside the "
                           f"package; keep it under the folder of the .ssd")
        if not path.is_file():
            held = ", ".join(m for m in self.members if not m.endswith("/")) or "nothing"
            raise SSPError(f"{_at(self.ssd_file, el)}: {what} {ref!r} is not in the package "
                           f"(it holds: {held}); add the file or correct the source")
        return path

    def read(self) -> Scenario:
        root = self.tree.getroot()
        systems = root.findall("ssd:System", NS)
        system = systems[0]
        f = self.ssd_file
        for el in system.iter(_q("ssd", "System"), _q("ssd", "SignalDictionaryReference"),
                              _q("ssd", "SignalDictionaries")):
            if el is system:
                continue
            raise SSPError(f"{_at(f, el)}: nested systems and signal dictionaries are not "
                           f"supported by this master; flatten the system into one level")
        for c in system.findall("ssd:Connectors/ssd:Connector", NS):
            raise SSPError(f"{_at(f, c)}: connectors of the system itself are not supported "
                           f"(the master runs closed systems); connect the components directly")
        specs: list[ComponentSpec] = []
        comps: dict[str, Component] = {}
        declared: dict[str, dict[str, etree._Element]] = {}
        bindings: list[_Binding] = self._bindings(system, "")
        for el in system.findall("ssd:Elements/ssd:Component", NS):
            name = el.get("name")
            if not _COMPONENT_NAME.match(name):
                raise SSPError(f"{_at(f, el)}: component name {name!r} is not usable by this "
                               f"master (letters, digits and _, not starting with a digit)")
            if name in comps:
                raise SSPError(f"{_at(f, el)}: a second component named {name!r}; names must "
                               f"be unique in the system")
            mime = el.get("type", FMU_MIME)
            if mime != FMU_MIME:
                raise SSPError(f"{_at(f, el)}: component type {mime!r} is not supported "
                               f"(only FMUs, {FMU_MIME})")
            fmu = self._file(el.get("source"), el, "source")
            try:
                comp = _declarations(name, fmu)
            except Exception as exc:  # noqa: BLE001 - any unreadable FMU is reported the same way
                raise SSPError(f"{_at(f, el)}: {exc}") from None
            comps[name] = comp
            declared[name] = {}
            for c in el.findall("ssd:Connectors/ssd:Connector", NS):
                var = comp.variables.get(c.get("name"))
                if var is None:
                    raise SSPError(f"{_at(f, c)}: component {name}: "
                                   + comp.unknown_variable_message(c.get("name")))
                kind = c.get("kind")
                if kind in ("input", "output") and var.causality != kind:
                    raise SSPError(f"{_at(f, c)}: declared {kind}, but {name}.{var.name} is "
                                   f"{var.causality} in {fmu.name}")
                declared[name][c.get("name")] = c
            bindings += self._bindings(el, name + ".")
            opts = self._component_options(el)
            impl = el.get("implementation", "any")
            specs.append(ComponentSpec(
                name=name, fmu=str(fmu), interface=_INTERFACE_FROM_SSP[impl],
                rate=opts.get("rate", 1), integrator=opts.get("integrator", "rk4"),
                substeps=opts.get("substeps", 1), feedthrough=opts.get("feedthrough"),
                line=el.sourceline))
        if not specs:
            raise SSPError(f"{_at(f, system)}: the system has no components")
        connections = [self._connection(c, comps, declared)
                       for c in system.findall("ssd:Connections/ssd:Connection", NS)]
        self._apply_parameters(bindings, specs, comps)
        settings, events, plot = self._experiment(root)
        return Scenario(path=None, components=specs, connections=connections, settings=settings,
                        events=events, plot=plot, description=system.get("description", ""))

    # -- pieces -------------------------------------------------------------

    def _bindings(self, el: etree._Element, prefix: str) -> list[_Binding]:
        out = []
        for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            at = _at(self.ssd_file, b)
            if b.get("type", SSV_MIME) != SSV_MIME:
                raise SSPError(f"{at}: parameter binding type {b.get('type')!r} is not "
                               f"supported (only {SSV_MIME})")
            if b.find("ssd:ParameterMapping", NS) is not None:
                raise SSPError(f"{at}: parameter mappings (.ssm) are not supported; write the "
                               f"values under the variables' own names")
            if b.get("sourceBase", "SSD") != "SSD":
                raise SSPError(f"{at}: sourceBase=\"component\" is not supported; give the "
                               f"source relative to the .ssd")
            full = prefix + b.get("prefix", "")
            if b.get("source"):
                path = self._file(b.get("source"), b, "parameter set")
                file = f"{self.label}{path.relative_to(self.root.resolve()).as_posix()}"
                out.append(_Binding(full, _parse(path.read_bytes(), file, "ssv"), file))
            inline = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if inline is not None:
                errors = schema_errors(etree.ElementTree(_detached(inline)), "ssv")
                if errors:
                    raise SSPError(f"{at}: the inline parameter set is not valid SSP 1.0: "
                                   + "; ".join(errors[:3]))
                out.append(_Binding(full, etree.ElementTree(inline), self.ssd_file))
        return out

    def _component_options(self, el: etree._Element) -> dict[str, Any]:
        ann = el.find(f"ssd:Annotations/ssc:Annotation[@type='{ANNOTATION_TYPE}']/"
                      f"{{{COSIM_NS}}}Component", NS)
        if ann is None:
            return {}
        out: dict[str, Any] = {}
        try:
            for k, conv in (("rate", int), ("substeps", int), ("integrator", str)):
                if ann.get(k) is not None:
                    out[k] = conv(ann.get(k))
        except ValueError as exc:
            raise SSPError(f"{_at(self.ssd_file, ann)}: {exc}") from None
        if ann.get("feedthrough") is not None:
            out["feedthrough"] = ann.get("feedthrough") in ("true", "1")
        return out

    def _connection(self, c: etree._Element, comps: Mapping[str, Component],
                    declared: Mapping[str, Mapping[str, etree._Element]]) -> str:
        at = _at(self.ssd_file, c)
        for child in c:
            if etree.QName(child).localname not in ("ConnectionGeometry", "Annotations"):
                raise SSPError(f"{at}: {etree.QName(child).localname} on a connection is not "
                               f"supported; scale the signal inside an FMU")
        ends = []
        for side in ("start", "end"):
            el, conn = c.get(side + "Element"), c.get(side + "Connector")
            if el is None:
                raise SSPError(f"{at}: {side}Element is missing: connections to the system's "
                               f"own connectors are not supported")
            if el not in comps:
                raise SSPError(f"{at}: dangling connection: no component {el!r} (components: "
                               f"{', '.join(comps)})")
            if conn not in declared[el]:
                hint = ("it is not declared in its <ssd:Connectors>" if conn in comps[el].variables
                        else comps[el].unknown_variable_message(conn))
                raise SSPError(f"{at}: dangling connection: {el}.{conn}: {hint}")
            ends.append((el, conn, comps[el].variables[conn].causality))
        (a, x, ka), (b, y, kb) = ends
        if ka == "input" and kb == "output":  # SSP: start and end do not imply direction
            (a, x, ka), (b, y, kb) = (b, y, kb), (a, x, ka)
        if (ka, kb) != ("output", "input"):
            raise SSPError(f"{at}: joins {a}.{x} ({ka}) and {b}.{y} ({kb}); a connection joins "
                           f"an output to an input")
        return f"{a}.{x} -> {b}.{y}"

    def _apply_parameters(self, bindings: Sequence[_Binding], specs: Sequence[ComponentSpec],
                          comps: Mapping[str, Component]) -> None:
        by_name = {s.name: s for s in specs}
        for bnd in bindings:
            for p in bnd.tree.getroot().findall("ssv:Parameters/ssv:Parameter", NS):
                full = bnd.prefix + p.get("name")
                at = _at(bnd.file, p)
                cname, _, var = full.partition(".")
                if cname not in comps or not var:
                    raise SSPError(f"{at}: {full!r} names no component variable (components: "
                                   f"{', '.join(comps)}; a system-level name is "
                                   f"component.variable)")
                v = comps[cname].variables.get(var)
                if v is None:
                    raise SSPError(f"{at}: " + comps[cname].unknown_variable_message(var))
                kind, value = _parse_value(p, bnd.file)
                if kind != v.type:
                    raise SSPError(f"{at}: a {kind} value for {full}, which is {v.type}")
                if v.causality in ("parameter", "calculatedParameter", "structuralParameter"):
                    by_name[cname].parameters[var] = value
                else:
                    by_name[cname].start[var] = value

    def _experiment(self, root: etree._Element) -> tuple[Settings, list[Event], dict[str, str]]:
        exp = root.find("ssd:DefaultExperiment", NS)
        kw: dict[str, Any] = {}
        events: list[Event] = []
        plot: dict[str, str] = {}
        if exp is None:
            return Settings(), events, plot
        for k, attr in (("start", "startTime"), ("stop", "stopTime")):
            if exp.get(attr) is not None:
                kw[k] = float(exp.get(attr))
        ann = exp.find(f"ssd:Annotations/ssc:Annotation[@type='{ANNOTATION_TYPE}']/"
                       f"{{{COSIM_NS}}}Experiment", NS)
        if ann is not None:
            types = {f.name: str(f.type) for f in fields(Settings)}
            for k, text in ann.attrib.items():
                if k not in types:
                    raise SSPError(f"{_at(self.ssd_file, ann)}: setting {k!r} is unknown "
                                   f"(settings: {', '.join(types)})")
                kw[k] = _convert(text, types[k])
            for tag, key, attr in (("Record", "record", "signal"), ("Order", "order", "component")):
                items = [e.get(attr) for e in ann.findall(f"{{{COSIM_NS}}}{tag}")]
                if items:
                    kw[key] = items
            for e in ann.findall(f"{{{COSIM_NS}}}Plot"):
                plot[e.get("panel")] = e.get("signal")
            for e in ann.findall(f"{{{COSIM_NS}}}Event"):
                events.append(Event(time=float(e.get("time")), component=e.get("component"),
                                    variable=e.get("variable"), value=float(e.get("value")),
                                    action=e.get("action", "set"), text=e.get("text", "")))
        try:
            return Settings(**kw), events, plot
        except (TypeError, SystemStructureError) as exc:
            raise SSPError(f"{_at(self.ssd_file, exp)}: {exc}") from None


def _detached(el: etree._Element) -> etree._Element:
    """A copy of an embedded element as its own document (for validation)."""
    return etree.fromstring(etree.tostring(el))


def _convert(text: str, type_: str) -> Any:
    """An annotation attribute to the Settings field's type (its annotation string)."""
    if type_.startswith("bool"):
        return text in ("true", "1")
    if type_.startswith("int"):
        return int(text)
    if type_.startswith("float"):
        return float(text)
    return text


def _cleanup_when_gone(owner: object, folder: Path) -> None:
    weakref.finalize(owner, shutil.rmtree, str(folder), True)


def load_ssp(path: str | Path, extract_to: str | Path | None = None) -> Scenario:
    """Read an ``.ssp`` archive, or an ``.ssd`` file with its FMUs and SSVs
    beside it, as a :class:`Scenario` with its parameter set applied.

    An archive is extracted into ``extract_to`` (kept), or into a fresh
    temporary folder removed when the returned scenario is garbage collected
    (the master extracts its own copy of each FMU, so running does not need
    the folder after the :class:`~cosim.master.Execution` is built)."""
    p = Path(path)
    if not p.exists():
        raise SSPError(f"{p} does not exist (give an .ssp archive or an .ssd file)")
    if p.is_dir() or p.suffix == ".ssd":
        ssd = p / SSD_NAME if p.is_dir() else p
        if not ssd.is_file():
            raise SSPError(f"{p}: no {SSD_NAME} in the folder")
        root = ssd.parent.resolve()
        members = [f.relative_to(root).as_posix() for f in root.rglob("*") if f.is_file()]
        sc = _Reader(ssd.resolve(), root, f"{ssd.parent}/", members).read()
        sc.path = ssd
        return sc
    folder = Path(extract_to) if extract_to is not None else Path(
        tempfile.mkdtemp(prefix=f"ssp-{p.stem}-"))
    folder.mkdir(parents=True, exist_ok=True)
    try:
        safe_extract(p, folder)
        with zipfile.ZipFile(p) as zf:
            members = zf.namelist()
        if SSD_NAME not in members:
            raise SSPError(f"{p}: no {SSD_NAME} at the root of the archive (members: "
                           f"{', '.join(members[:8]) or 'none'}); an SSP names its default "
                           f"system structure {SSD_NAME}")
        root = folder.resolve()
        sc = _Reader(root / SSD_NAME, root, f"{p.name}!/", members).read()
    except BaseException:
        if extract_to is None:
            shutil.rmtree(folder, ignore_errors=True)
        raise
    sc.path = p
    if extract_to is None:
        _cleanup_when_gone(sc, folder)
    return sc


#: scenarios read by :func:`ssp_document`, kept (with their extraction
#: folders) until the interpreter exits
_DOCUMENT_SOURCES: list[Scenario] = []


def ssp_document(path: str | Path) -> dict[str, Any]:
    """An ``.ssp`` / ``.ssd`` as the tables of a scenario file, for a scenario
    that says ``ssp = "system.ssp"`` and adds its own tables on top
    (``[experiment]``, ``[components.NAME.parameters]``, ``[[events]]``)."""
    sc = load_ssp(path)
    _DOCUMENT_SOURCES.append(sc)
    st = sc.settings
    experiment = {f.name: getattr(st, f.name) for f in fields(Settings)
                  if getattr(st, f.name) is not None and f.name != "progress"}
    components = {}
    for c in sc.components:
        table: dict[str, Any] = {"fmu": c.fmu, "parameters": dict(c.parameters),
                                 "start": dict(c.start), "rate": c.rate,
                                 "integrator": c.integrator, "substeps": c.substeps}
        if c.interface is not None:
            table["interface"] = c.interface
        if c.feedthrough is not None:
            table["feedthrough"] = c.feedthrough
        components[c.name] = table
    events = [{"time": e.time, e.action: {f"{e.component}.{e.variable}": e.value}}
              for e in sc.events]
    doc: dict[str, Any] = {"connections": list(sc.connections), "experiment": experiment,
                           "components": components, "plot": dict(sc.plot)}
    if sc.description:
        doc["description"] = sc.description
    if events:
        doc["events"] = events
    return doc
