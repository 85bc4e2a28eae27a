"""An ``.ssp`` (or an unpacked ``.ssd`` next to its FMUs) read back as the
:class:`~cosim.system.Scenario` the master runs.

Reading checks the files against the SSP 1.0 schemas shipped with fmpy and
then against the FMUs; every error names the file, the line and the element.
Parameter sets are read wherever SSP binds them: to the system (names
``component.variable``, the form this project exported before) or to a
component (names relative to it, the form it exports now).  The macro step
comes from this master's annotation, else from the OSP ``FixedStepAlgorithm``
annotation libcosim reads.
An archive is extracted member by member into a fresh temporary folder after
its whole member list was checked (:mod:`cosim.fmi.archive`): a regular file,
every name staying inside the folder and occurring once, the declared sizes
within the limits ``AUV_MAX_EXTRACT_BYTES`` (2 GiB) and
``AUV_MAX_EXTRACT_RATIO`` (200 for members over 1 MiB).
"""
from __future__ import annotations

import re
import shutil
import stat
import tempfile
import weakref
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path, PurePosixPath
from typing import Any, Iterable, Mapping, Sequence

from lxml import etree

from ..fmi import Component, Variable
from ..fmi.archive import ArchiveError, extract_checked, open_zip
from ..system.description import Scenario
from ..system.settings import Event, Settings
from ..system.structure import ComponentSpec, SystemStructureError
from .format import (
    ANNOTATION_TYPE, COSIM_NS, FMU_MIME, NS, OSP_ANNOTATION_TYPE, OSP_NS, SSD_NAME, SSV_MIME,
    SSPError, _COMPONENT_NAME, _INTERFACE_FROM_SSP, _at, _declarations, _parse, _q, archive_checks,
    regular_document, schema_errors,
)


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
    after checking that none would land outside it, none occurs twice and the
    sizes are within the limits; returns the files.  On any error nothing of
    the archive is left in ``dest``."""
    archive, dest = Path(archive), Path(dest).resolve()
    with archive_checks():
        zf = open_zip(archive, "SSP archive")
    with zf:
        for info in zf.infolist():
            _member_target(dest, info, archive)
    before = set(dest.rglob("*"))
    try:
        return extract_checked(archive, dest, "SSP archive")
    except ArchiveError as exc:
        for made in sorted(set(dest.rglob("*")) - before, reverse=True):  # files before folders
            if made.is_dir() and not made.is_symlink():
                made.rmdir()
            else:
                made.unlink()
        raise SSPError(str(exc)) from None


# --------------------------------------------------------------------- import


def _connector_variable(comp: Component, name: str | None) -> Variable | None:
    """The variable a connector names: a scalar, an element, or an FMI 3.0
    array as a whole (then its first element, which has its causality)."""
    if name in comp.arrays:
        return comp.variables[comp.arrays[name][1][0]]
    return comp.variables.get(name)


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
            spec, comps[el.get("name")], declared[el.get("name")] = self._component(el, comps)
            specs.append(spec)
            bindings += self._bindings(el, spec.name + ".")
        if not specs:
            raise SSPError(f"{_at(f, system)}: the system has no components")
        connections = [self._connection(c, comps, declared)
                       for c in system.findall("ssd:Connections/ssd:Connection", NS)]
        self._apply_parameters(bindings, specs, comps)
        settings, events, plot = self._experiment(root)
        return Scenario(path=None, components=specs, connections=connections, settings=settings,
                        events=events, plot=plot, description=system.get("description", ""))

    # -- pieces -------------------------------------------------------------

    def _component(self, el: etree._Element, comps: Mapping[str, Component]
                   ) -> tuple[ComponentSpec, Component, dict[str, etree._Element]]:
        """An ``ssd:Component``: its spec, its FMU's declarations and its
        connectors by name, each checked against the FMU."""
        f, name = self.ssd_file, el.get("name")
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
        declared: dict[str, etree._Element] = {}
        for c in el.findall("ssd:Connectors/ssd:Connector", NS):
            var = _connector_variable(comp, c.get("name"))
            if var is None:
                raise SSPError(f"{_at(f, c)}: component {name}: "
                               + comp.unknown_variable_message(c.get("name")))
            kind = c.get("kind")
            if kind in ("input", "output") and var.causality != kind:
                raise SSPError(f"{_at(f, c)}: declared {kind}, but {name}.{var.name} is "
                               f"{var.causality} in {fmu.name}")
            declared[c.get("name")] = c
        opts = self._component_options(el)
        impl = el.get("implementation", "any")
        spec = ComponentSpec(
            name=name, fmu=str(fmu), interface=_INTERFACE_FROM_SSP[impl],
            rate=opts.get("rate", 1), integrator=opts.get("integrator", "rk4"),
            substeps=opts.get("substeps", 1), feedthrough=opts.get("feedthrough"),
            line=el.sourceline)
        return spec, comp, declared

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
                hint = ("it is not declared in its <ssd:Connectors>"
                        if _connector_variable(comps[el], conn) is not None
                        else comps[el].unknown_variable_message(conn))
                raise SSPError(f"{at}: dangling connection: {el}.{conn}: {hint}")
            ends.append((el, conn, _connector_variable(comps[el], conn).causality))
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
        osp = exp.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION_TYPE}']/"
                       f"{{{OSP_NS}}}Algorithm/{{{OSP_NS}}}FixedStepAlgorithm", NS)
        if osp is not None and osp.get("baseStepSize") is not None:
            kw["step"] = _number(osp.get("baseStepSize"), self.ssd_file, osp)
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


def _number(text: str, file: str, el: etree._Element) -> float:
    try:
        return float(text)
    except ValueError:
        raise SSPError(f"{_at(file, el)}: {text!r} is not a number") from None


def _detached(el: etree._Element) -> etree._Element:
    """A copy of an embedded element as its own document (for validation)."""
    return etree.fromstring(etree.tostring(el))


def _convert(text: str, type_: str) -> Any:
    """An annotation attribute to the Settings field's type (its annotation string)."""
    if type_.startswith("bool"):
        return text in ("true", "1")
    if type_.startswith("int | dict"):  # a number, or {component: order} as "a=1,b=2"
        if "=" not in text:
            return int(text)
        pairs = (item.partition("=") for item in text.split(",") if item)
        return {k.strip(): int(x) for k, _, x in pairs}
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
    if p.suffix == ".ssd" or (p.is_dir() and p.suffix != ".ssp"):
        ssd = p / SSD_NAME if p.is_dir() else p
        if p.is_dir() and not ssd.exists():
            raise SSPError(f"{p}: no {SSD_NAME} in the folder")
        regular_document(ssd)
        root = ssd.parent.resolve()
        members = [f.relative_to(root).as_posix() for f in root.rglob("*") if f.is_file()]
        sc = _Reader(ssd.resolve(), root, f"{ssd.parent}/", members).read()
        sc.path = ssd
        return sc
    folder = Path(extract_to) if extract_to is not None else Path(
        tempfile.mkdtemp(prefix=f"ssp-{p.stem}-"))
    folder.mkdir(parents=True, exist_ok=True)
    try:
        root = folder.resolve()
        members = [f.relative_to(root).as_posix() for f in safe_extract(p, folder)]
        if SSD_NAME not in members:
            raise SSPError(f"{p}: no {SSD_NAME} at the root of the archive (members: "
                           f"{', '.join(members[:8]) or 'none'}); an SSP names its default "
                           f"system structure {SSD_NAME}")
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
