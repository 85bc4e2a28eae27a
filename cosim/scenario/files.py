"""Scenario files (TOML): a system of FMUs, the experiment and timed events.

An annotated example is ``scenarios/TEST3.toml``; the format is documented
in docs/scenarios.md.  Loading checks everything it can before
any FMU is stepped and reports problems with the file's line.
"""
from __future__ import annotations

import errno
import os
import re
import tomllib
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

from fmus.fmi3 import model_of

from ..errors import path_problem, short_path
from ..ssp.format import SSPError
from ..ssp.reader import ssp_document
from ..system.description import Scenario
from ..system.settings import Event, Settings
from ..system.structure import ComponentSpec, SystemStructureError, got, parse_connection, shown
from .overrides import ScenarioError
from .resolver import PROJECT_FMUS, SCENARIO_NAMES, Resolver, project_resolver, shipped_scenario


_SETTINGS = {f.name for f in fields(Settings)}
_COMPONENT_KEYS = {"fmu", "parameters", "start", "rate", "interface", "integrator", "substeps",
                   "feedthrough", "replace"}
#: component settings a ``--set`` changes as ``components.C.KEY``; ``feedthrough``
#: (the exchange) also as ``C.feedthrough``; an FMU parameter of one of these
#: names is ``components.C.parameters.NAME``
COMPONENT_SETTINGS = ("rate", "interface", "integrator", "substeps", "feedthrough")
#: the deepest chain of ``extends`` a scenario may have
MAX_EXTENDS = 64
#: the largest scenario file read (TOML is parsed in Python: 15 MB take 15 s)
MAX_SCENARIO_BYTES = 4 << 20
_TOP_KEYS = {"description", "connections", "experiment", "components", "events", "plot"}
_EVENT_KEYS = ("time", "set", "add")


def _line_of(text: str, pattern: str) -> int | None:
    m = re.search(pattern, text, flags=re.MULTILINE)
    return text.count("\n", 0, m.start()) + 1 if m else None


def _where(path: Path | None, line: int | None) -> str:
    loc = str(path) if path else "scenario"
    return f"{loc}:{line}" if line else loc


_HEADER = re.compile(r"^\s*\[\[?\s*([^\]\[]*?)\s*\]\]?\s*(#.*)?$")


class _Locator:
    """Where a key of a scenario is written: the file of the ``extends``
    chain that sets it (the file itself first, then its parents) and the
    line.  A key is the path of names in the document, as
    :class:`SystemStructureError` carries it."""

    def __init__(self) -> None:
        self.sources: list[tuple[Path | None, list[str]]] = []

    def add(self, path: Path | None, text: str) -> None:
        self.sources.append((path, text.splitlines()))

    def where(self, key: Sequence[Any] | None) -> str:
        """``file:line`` of ``key``: the first file that writes it, else the
        first with the table around it, else the file alone."""
        _, path, line = self.find(key)
        return _where(path, line)

    def find(self, key: Sequence[Any] | None) -> tuple[int, Path | None, int | None]:
        """``(index of the file in the chain, its path, the line)`` of
        ``key``, as :meth:`where` picks them."""
        found = [(path, _find(lines, tuple(key or ()))) for path, lines in self.sources]
        for pick in (0, 1):
            for i, (path, lines) in enumerate(found):
                if lines[pick] is not None:
                    return i, path, lines[pick]
        return 0, self.sources[0][0] if self.sources else None, None


def _sections(lines: list[str]) -> list[tuple[str, int, int, bool]]:
    """``(table name, first line index, end index, is an array table)``; the
    top level is ``""``."""
    heads = [(0, "", False)]
    for i, text in enumerate(lines):
        m = _HEADER.match(text)
        if m and not text.lstrip().startswith("#"):
            name = re.sub(r'\s*\.\s*', ".", m.group(1)).replace('"', "").replace("'", "")
            heads.append((i, name, text.lstrip().startswith("[[")))
    out = []
    for k, (i, name, array) in enumerate(heads):
        end = heads[k + 1][0] if k + 1 < len(heads) else len(lines)
        out.append((name, i, end, array))
    return out


def _key_line(lines: list[str], lo: int, hi: int, key: str,
              inside: str | None = None) -> int | None:
    """The line (1-based) in ``lines[lo:hi]`` that assigns ``key`` (bare or
    quoted); with ``inside``, the line assigning ``inside = { ... key = ... }``."""
    k = re.escape(str(key))
    assign = re.compile(rf"""^\s*(?:{k}|"{k}"|'{k}')\s*=""")
    inline = re.compile(rf"""[{{,]\s*(?:{k}|"{k}"|'{k}')\s*=""")
    for i in range(lo, hi):
        text = lines[i]
        if inside is None and assign.match(text):
            return i + 1
        if inside is not None and re.match(rf"^\s*{re.escape(inside)}\s*=", text) \
                and inline.search(text):
            return i + 1
    return None


def _find(lines: list[str], key: tuple[Any, ...]) -> tuple[int | None, int | None]:
    """``(the line that writes key, the line of the table around it)`` in a
    file's ``lines``, each None when the file has none."""
    secs = _sections(lines)

    def section(name: str) -> tuple[int, int] | None:
        return next(((lo, hi) for n, lo, hi, _ in secs if n == name), None)

    def header(name: str) -> int | None:
        s = section(name)
        return s[0] + 1 if s and name else None

    def assign(table: str, k: Any, inside: str | None = None) -> int | None:
        s = section(table)
        return _key_line(lines, *s, k, inside) if s else None

    if not key:
        return None, None
    head = str(key[0])
    if head == "events" and len(key) > 1 and isinstance(key[1], int):
        arrays = [lo for n, lo, _, array in secs if n == "events" and array]
        return (arrays[key[1]] + 1 if key[1] < len(arrays) else None), assign("", "events")
    if head == "connections" and len(key) > 1:
        text = next((i + 1 for i, line in enumerate(lines)
                     if (f'"{key[1]}"' in line or f"'{key[1]}'" in line)
                     and not line.lstrip().startswith("#")), None)
        return text, assign("", "connections")
    if head == "components" and len(key) >= 2:
        comp = f"components.{key[1]}"
        if len(key) >= 4:  # a parameter or start value
            return (assign(f"{comp}.{key[2]}", key[3]) or assign(comp, key[3], inside=key[2]),
                    assign(comp, key[2]) or header(f"{comp}.{key[2]}") or header(comp))
        if len(key) == 3:
            return assign(comp, key[2]) or header(f"{comp}.{key[2]}"), header(comp)
        return header(comp) or assign("components", key[1]), header("components")
    if len(key) >= 2:
        return assign(head, key[1]), header(head)
    return assign("", head) or header(head), None


def _read(path: Path, what: str = "scenario file") -> str:
    """The text of a scenario file; anything but a regular UTF-8 text file is
    refused by what it is."""
    try:
        os.stat(path)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENAMETOOLONG):
            raise ScenarioError(f"{what} {short_path(path)}: {path_problem(exc)}; give the "
                                f".toml file") from None
        if path.is_symlink():
            raise ScenarioError(f"{what} {path} is a symbolic link to {os.readlink(path)}, "
                                f"which does not exist") from None
        raise ScenarioError(f"{what} {path} does not exist") from None
    if path.is_dir():
        raise ScenarioError(f"{what} {path} is a directory; give the .toml file")
    if not path.is_file():
        raise ScenarioError(f"{what} {path} is not a regular file (a device, FIFO or "
                            f"socket); give a .toml file")
    size = path.stat().st_size
    if size > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{what} {path} is {size / 2**20:.1f} MiB: a scenario is text of a "
                            f"few kilobytes (at most {MAX_SCENARIO_BYTES >> 20} MiB are read); "
                            f"is it the right file?")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{what} {path} cannot be read: {exc.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(
            f"{_where(path, line)}: not UTF-8 text (byte 0x{data[exc.start]:02x} at byte "
            f"{exc.start}); a scenario is a TOML text file: save it as UTF-8") from None


def scenario_file(ref: str | Path) -> Path:
    """The file a scenario reference names: the path itself if it exists,
    else the shipped scenario of that name (``TEST3``, ``TEST3.toml``); a
    path that is neither is returned as it is (and refused when read)."""
    p = Path(ref)
    try:
        if p.exists() or p.is_symlink():
            return p
    except OSError:  # a name too long: refused by what it is when read
        return p
    return shipped_scenario(ref) or p


def load_scenario(path: str | Path | None = None, text: str | None = None,
                  fmu_dir: Path | None = None, resolver: Resolver | None = None) -> Scenario:
    """Read a scenario from ``path`` (a file, or the name of a shipped
    scenario: ``"TEST3"``; or from ``text``, FMU paths then relative to the
    working directory).  ``fmu = "NAME"`` is first offered
    to ``resolver`` (default: the project's FMUs, built into ``fmu_dir``).

    Every value is checked here, before an FMU is opened, except what only
    the FMUs can tell (variable names, vector sizes, types); those checks
    are made when the system is built, with the same key, which
    :func:`where_from` turns into the file and line."""
    resolver = resolver or project_resolver(fmu_dir)
    p = scenario_file(path) if path is not None else None
    if text is None:
        if p is None:
            raise ScenarioError("no scenario: give a file or its text")
        try:
            text = _read(p)
        except ScenarioError as exc:
            if str(exc) == f"scenario file {p} does not exist":
                raise ScenarioError(f"{exc} (the shipped scenarios, by name: "
                                    f"{', '.join(SCENARIO_NAMES)})") from None
            raise
    at = _Locator()
    at.add(p, text)
    doc = _parse_toml(text, p)
    base = p.parent if p is not None else Path.cwd()
    doc = _resolve_extends(doc, base, p, text, seen=set(), names=getattr(resolver, "names", ()),
                           at=at)
    if "ssp" in doc:
        if not isinstance(doc["ssp"], str):
            raise ScenarioError(f"{at.where(('ssp',))}: ssp must be the path of an .ssp "
                                f"archive in quotes, {got(doc['ssp'])}")
        try:
            parent = ssp_document(base / str(doc.pop("ssp")))
            doc = _over(parent, doc, base, getattr(resolver, "names", ()))
        except SSPError as exc:
            line = _line_of(text, r"^\s*ssp\s*=")
            raise ScenarioError(f"{_where(p, line)}: {exc}") from None
    try:
        sc = _scenario(doc, p)
    except SystemStructureError as exc:
        raise ScenarioError(f"{at.where(exc.key)}: {exc}") from None
    for spec in sc.components:  # last: a project FMU may have to be built
        spec.line = _line_of(text, r"^\s*\[components\." + re.escape(spec.name) + r"\]")
        spec.fmu = str(resolve_fmu(spec.fmu, base, resolver,
                                   at.where(("components", spec.name, "fmu"))))
    return sc


def _table(value: Any, key: tuple[Any, ...], allowed: str,
           label: str | None = None) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise SystemStructureError(f"{label or '.'.join(map(str, key))}: must be {allowed}, "
                                   f"{got(value)}", key)
    return value


def _scenario(doc: Mapping[str, Any], p: Path | None) -> Scenario:
    """The scenario a parsed document describes, every value checked;
    ``fmu`` stays as written (resolved by the caller)."""
    for k in doc:
        if k not in _TOP_KEYS:
            raise SystemStructureError(f"unknown key {k!r} (known: {', '.join(sorted(_TOP_KEYS))}"
                                       f", extends, ssp)", (k,))
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise SystemStructureError(f"description: must be a string, {got(description)}",
                                   ("description",))
    exp = _table(doc.get("experiment", {}), ("experiment",), "a table ([experiment])")
    for k in exp:
        if k not in _SETTINGS:
            raise SystemStructureError(f"experiment.{k} is unknown "
                                       f"(settings: {', '.join(sorted(_SETTINGS))})",
                                       ("experiment", k))
    settings = Settings(**exp)
    comps_doc = _table(doc.get("components", {}), ("components",),
                       "tables [components.NAME]")
    if not comps_doc:
        raise SystemStructureError("no [components.NAME] tables", ("components",))
    comps = [_component(name, c) for name, c in comps_doc.items()]
    conns = doc.get("connections", [])
    if not isinstance(conns, list):
        raise SystemStructureError(f"connections: must be a list of 'a.x -> b.y' strings, "
                                   f"{got(conns)}", ("connections",))
    for text in conns:
        try:
            parse_connection(text)
        except SystemStructureError as exc:
            raise SystemStructureError(str(exc), ("connections", text)
                                       if isinstance(text, str) else ("connections",)) from None
    events = _events(doc.get("events", []))
    plot = _table(doc.get("plot", {}), ("plot",), 'a table of panel = "component.variable"')
    for panel, signal in plot.items():
        if not isinstance(signal, str):
            raise SystemStructureError(f"plot.{panel}: must be a recorded signal in quotes "
                                       f"(\"plant.r\"), {got(signal)}", ("plot", panel))
    return Scenario(path=p, components=comps, connections=list(conns), settings=settings,
                    events=events, plot=dict(plot), description=description)


def _component(name: str, c: Any) -> ComponentSpec:
    """The ``[components.NAME]`` table ``c``, its keys checked."""
    c = _table(c, ("components", name), f"a table [components.{name}] with fmu = ...")
    for k in c:
        if k not in _COMPONENT_KEYS:
            raise SystemStructureError(f"components.{name}.{k} is unknown "
                                       f"(keys: {', '.join(sorted(_COMPONENT_KEYS))})",
                                       ("components", name))
    if "fmu" not in c:
        raise SystemStructureError(f"components.{name} needs fmu = \"path.fmu\" (or the "
                                   f"name of a project FMU)", ("components", name))
    if not isinstance(c.get("replace", False), bool):
        raise SystemStructureError(
            f"components.{name}.replace: must be true (this table replaces the inherited "
            f"component whole) or false (it is merged into it key by key), "
            f"{got(c['replace'])}", ("components", name, "replace"))
    spec = ComponentSpec(
        name=name, fmu=c["fmu"],
        parameters=c.get("parameters", {}), start=c.get("start", {}),
        rate=c.get("rate", 1), interface=c.get("interface"),
        integrator=c.get("integrator", "rk4"), substeps=c.get("substeps", 1),
        feedthrough=c.get("feedthrough"))
    spec.parameters, spec.start = dict(spec.parameters), dict(spec.start)
    return spec


def _events(doc_events: Any) -> list[Event]:
    """``[[events]]`` tables as :class:`Event` s: one per changed variable."""
    if not isinstance(doc_events, list):
        raise SystemStructureError(
            f"events: must be [[events]] tables (time = ..., then set = {{ ... }} or "
            f"add = {{ ... }}), {got(doc_events)}", ("events",))
    events = []
    for i, ev in enumerate(doc_events):
        key = ("events", i)
        ev = _table(ev, key, "a table [[events]] with time and set or add", f"events[{i}]")
        extra = set(ev) - set(_EVENT_KEYS)
        if extra:
            raise SystemStructureError(f"events[{i}]: unknown keys {sorted(extra)} "
                                       f"(time, set, add)", key)
        if "time" not in ev:
            raise SystemStructureError(f"events[{i}] needs a time (s)", key)
        actions = [a for a in ("set", "add") if a in ev]
        if len(actions) != 1:
            raise SystemStructureError(
                f"events[{i}]: " + ("has both set and add; write one [[events]] table for "
                                    "each, with the same time" if actions else
                                    "changes nothing: give set = { ... } or add = { ... }"),
                key)
        action = actions[0]
        changes = _table(ev[action], key, f'a table of "component.variable" = value '
                                          f'({action} = {{ "plant.tau[1]" = 20.0 }})',
                         f"events[{i}].{action}")
        if not changes:
            raise SystemStructureError(f"events[{i}].{action}: is empty; name what changes "
                                       f'({action} = {{ "plant.tau[1]" = 20.0 }})', key)
        for target, value in changes.items():
            cname, dot, var = target.partition(".")
            if not (cname and dot and var):
                raise SystemStructureError(f"events[{i}].{action}: {target!r} is not "
                                           f"component.variable", key)
            events.append(Event(time=ev["time"], component=cname, variable=var,
                                value=value, action=action,
                                text=f"events[{i}] {action} {target}", index=i))
    return events


def _parse_toml(text: str, path: Path | None) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{_where(path, None)}: TOML syntax error: {exc}") from None


def _resolve_extends(doc: dict[str, Any], base: Path, p: Path | None, text: str,
                     seen: set[Path], names: Sequence[str] = (),
                     at: _Locator | None = None) -> dict[str, Any]:
    """Merge the chain of ``extends = "other.toml"`` (relative to the file);
    ``names`` are FMU names (not paths) that the resolver knows; ``at``
    collects the files for messages."""
    if "extends" not in doc:
        return doc
    line = _line_of(text, r"^\s*extends")
    ref = doc.pop("extends")
    if not isinstance(ref, str):
        raise ScenarioError(f"{_where(p, line)}: extends must be the path of a scenario "
                            f"file in quotes, {got(ref)}")
    if len(seen) >= MAX_EXTENDS:
        raise ScenarioError(f"{_where(p, line)}: extends {ref}: the chain of extends is "
                            f"deeper than {MAX_EXTENDS} files; merge some of them")
    parent_path = (base / ref).resolve()
    if not parent_path.exists() and shipped_scenario(ref) is not None:
        parent_path = shipped_scenario(ref).resolve()  # extends = "TEST3" from anywhere
    if parent_path in seen:
        raise ScenarioError(f"{_where(p, line)}: extends {parent_path} again (a cycle)")
    if not parent_path.exists():
        raise ScenarioError(f"{_where(p, line)}: extends {parent_path}, which does not exist")
    try:
        ptext = _read(parent_path, "the scenario it extends,")
    except ScenarioError as exc:
        raise ScenarioError(f"{_where(p, line)}: {exc}") from None
    if at is not None:
        at.add(parent_path, ptext)
    parent = _parse_toml(ptext, parent_path)
    parent = _resolve_extends(parent, parent_path.parent, parent_path, ptext,
                              seen | {parent_path}, names, at)
    if isinstance(parent.get("ssp"), str):  # relative to the parent's folder
        parent["ssp"] = str(parent_path.parent / parent["ssp"])
    comps = parent.get("components", {})
    for comp in comps.values() if isinstance(comps, Mapping) else ():
        # an FMU path in the parent is relative to the parent's folder
        ref = comp.get("fmu") if isinstance(comp, Mapping) else None
        if isinstance(ref, str) and ref not in names and \
                not Path(os.path.expandvars(ref)).is_absolute():
            comp["fmu"] = str(parent_path.parent / ref)
    return _over(parent, doc, base, names)


def _over(parent: dict[str, Any], child: Mapping[str, Any], base: Path,
          names: Sequence[str]) -> dict[str, Any]:
    """The document ``child`` (of a file in ``base``) over the one it
    extends: tables merge key by key (:func:`_merge`), except a component
    table that replaces the inherited one (:func:`_components_over`)."""
    merged = _merge(parent, {k: v for k, v in child.items() if k != "components"})
    comps = parent.get("components")
    if isinstance(comps, Mapping) and isinstance(child.get("components"), Mapping):
        merged["components"] = _components_over(comps, child["components"], base, names)
    elif "components" in child:
        merged["components"] = child["components"]
    return merged


def _merge(parent: dict[str, Any], child: Mapping[str, Any]) -> dict[str, Any]:
    """``child`` over ``parent``: tables merge key by key, anything else replaces."""
    out = dict(parent)
    for k, v in child.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(dict(out[k]), v)
        else:
            out[k] = v
    return out


def _fmu_key(ref: Any, base: Path, names: Sequence[str]) -> str | None:
    """What ``fmu = ref`` names, to compare two tables: a project FMU's
    model (its FMI 2.0 and FMI 3.0 versions, ``AUVPlant`` and
    ``AUVPlant-fmi3``, have the same ports and parameters, so a table that
    only changes the version is merged into the inherited one), or the
    file's absolute path (``ref`` relative to ``base``, the folder of the
    file that writes it); None for a value that is neither."""
    if not isinstance(ref, str):
        return None
    if ref in names:
        return model_of(ref)
    return str((base / os.path.expandvars(ref)).resolve())


def _replaces(table: Mapping[str, Any], inherited_fmu: str | None, base: Path,
              names: Sequence[str]) -> bool:
    """Whether a ``[components.NAME]`` table of a file that extends another
    replaces the inherited component whole: as its ``replace = true/false``
    says, else when it names another FMU than the inherited one (whose
    parameters, start values and settings were written for that FMU)."""
    flag = table.get("replace")
    if isinstance(flag, bool):
        return flag
    return "fmu" in table and _fmu_key(table["fmu"], base, names) != inherited_fmu


def _components_over(parent: Mapping[str, Any], child: Mapping[str, Any], base: Path,
                     names: Sequence[str]) -> dict[str, Any]:
    """The child's ``[components.NAME]`` tables over the parent's: a table
    that replaces the inherited component (:func:`_replaces`) stands alone,
    any other is merged into it key by key (``parameters`` too)."""
    out = dict(parent)
    for name, table in child.items():
        inherited = out.get(name)
        if isinstance(table, Mapping) and isinstance(inherited, Mapping) and not _replaces(
                table, _fmu_key(inherited.get("fmu"), base, names), base, names):
            out[name] = _merge(dict(inherited), table)
        else:
            out[name] = table
    return out


def resolve_fmu(ref: str, base: Path, resolver: Resolver, where: str = "scenario") -> Path:
    """A name the resolver knows, or a path relative to the scenario's folder;
    ``where`` (``file:line``) starts the message when it is neither."""
    named = resolver(ref)
    if named is not None:
        return named
    path = Path(os.path.expandvars(ref))
    if not path.is_absolute():
        path = base / path
    if not path.exists():
        names = getattr(resolver, "names", ())
        hint = f"; the project's own FMUs are named {', '.join(names)}" if names else ""
        raise ScenarioError(f"{where}: FMU file {path} does not exist (a path is "
                            f"relative to the scenario's folder{hint})")
    if not path.is_file():
        raise ScenarioError(f"{where}: FMU {path} is not a file ("
                            + ("a directory" if path.is_dir() else "a device, FIFO or socket")
                            + "); give the .fmu archive")
    return path


def _dotted(key: Sequence[Any]) -> str | None:
    """The ``--set`` name of a key: ``experiment.stop``, ``controller.a``."""
    if len(key) == 2 and key[0] == "experiment":
        return f"experiment.{key[1]}"
    if len(key) == 4 and key[0] == "components" and key[2] == "parameters":
        return f"{key[1]}.{key[3]}"
    return None


def _chain(path: Path) -> list[tuple[Path, str, Mapping[str, Any]]]:
    """``(path, text, document)`` of each file of the ``extends`` chain of
    ``path``, the file itself first, as far as they can be read (they were
    read once already; a file that no longer parses has an empty document)."""
    out: list[tuple[Path, str, Mapping[str, Any]]] = []
    p, seen = Path(path), set()
    while p not in seen and len(out) < MAX_EXTENDS + 1:
        seen.add(p)
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            break  # without it the message has no line
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            doc = {}
        out.append((p, text, doc))
        if not isinstance(doc.get("extends"), str):
            break
        p = (p.parent / doc["extends"]).resolve()
    return out


def _locator(chain: Sequence[tuple[Path, str, Any]]) -> _Locator:
    at = _Locator()
    for p, text, _ in chain:
        at.add(p, text)
    return at


def where_in(path: Path, text: str, key: Sequence[Any]) -> str:
    """``file:line`` of ``key`` in ``text``, the TOML file ``path`` (the
    line that writes it, else the header of its table)."""
    at = _Locator()
    at.add(path, text)
    return at.where(key)


def where_from(path: Path | None, key: Sequence[Any] | None,
               sets: Mapping[str, Any] | None = None,
               flags: Mapping[str, str] | None = None) -> str:
    """Where the value at ``key`` was given: the option (``--step 1e-12``,
    ``--set actuator.H=[-1, -3]``) when one set it, else the scenario file
    and line (the file of the ``extends`` chain that sets it)."""
    name = _dotted(key) if key else None
    if name is not None and name in (sets or {}):
        return (flags or {}).get(name) or f"--set {name}={shown(sets[name])}"
    at = _locator(_chain(path) if path is not None else [])
    return at.where(key) if at.sources else _where(path, None)


def _replaced(chain: Sequence[tuple[Path, str, Mapping[str, Any]]],
              names: Sequence[str]) -> dict[str, int]:
    """The components that a file of ``chain`` (:func:`_chain`) replaces
    whole (:func:`_replaces`), each with the index of the last file that does."""
    fmus: dict[str, str | None] = {}
    out: dict[str, int] = {}
    for i in range(len(chain) - 1, -1, -1):  # from the first parent down to the file
        path, _, doc = chain[i]
        comps = doc.get("components")
        for name, table in comps.items() if isinstance(comps, Mapping) else ():
            if not isinstance(table, Mapping):
                continue
            if name in fmus and _replaces(table, fmus[name], path.parent, names):
                out[name] = i
            if "fmu" in table:
                fmus[name] = _fmu_key(table["fmu"], path.parent, names)
    return out


#: for an inherited value that names a replaced component: what it is, and what to do
_INHERITED = {
    "connections": ("connection", "write the connections in full in {file} (a connections "
                                  "list there replaces the inherited one)"),
    "experiment": ("setting", "give experiment.{name} in {file}, naming the new FMU's "
                              "variables (it replaces the inherited value)"),
    "events": ("event", "write the [[events]] in full in {file} (they replace the "
                        "inherited ones)"),
}


def _replacement_note(exc: SystemStructureError, key: Sequence[Any] | None,
                      path: Path | None) -> str:
    """For an error about a value inherited from a parent file that names a
    component the chain replaced whole after it (a connection, a recorded
    signal, an event written for the FMU before): where the component was
    replaced and what to write instead; "" for any other error."""
    if path is None or not key or key[0] not in _INHERITED:
        return ""
    chain = _chain(path)
    replaced = _replaced(chain, PROJECT_FMUS)
    written = _locator(chain).find(key)[0]
    if key[0] == "connections":
        try:
            a, _, b, _ = parse_connection(key[1])
        except (SystemStructureError, IndexError):
            return ""
        named = [a, b]
    else:
        named = [c for c in replaced if re.search(rf"\b{c}\.|\bcomponent {c}\b", str(exc))]
    for comp in named:
        if comp in replaced and written > replaced[comp]:
            file, text, doc = chain[replaced[comp]]
            since = _locator([(file, text, doc)]).where(("components", comp, "fmu"))
            what, todo = _INHERITED[key[0]]
            return (f"; {since} replaces component {comp} whole (fmu = "
                    f"{shown(doc['components'][comp].get('fmu'))}), and this {what} is "
                    f"inherited from {chain[written][0]}: "
                    + todo.format(file=file, name=key[1] if len(key) > 1 else ""))
    return ""


def located(exc: SystemStructureError, path: Path | None,
            sets: Mapping[str, Any] | None = None,
            flags: Mapping[str, str] | None = None) -> ScenarioError:
    """``exc`` (raised while the system was built from a scenario) with
    where its value was given in front: see :func:`where_from`.  Without a
    key, a message about ``experiment.NAME`` or ``component NAME`` is put at
    that setting or component.  A value inherited for a component that the
    scenario replaced says so, and what to write instead."""
    key = exc.key
    if key is None:
        m = re.match(r"experiment\.(\w+)|component (\w+)\b", str(exc))
        key = (("experiment", m.group(1)) if m and m.group(1) else
               ("components", m.group(2)) if m else None)
    return ScenarioError(f"{where_from(path, key, sets, flags)}: {exc}"
                         f"{_replacement_note(exc, key, path)}")


def apply_overrides(sc: Scenario, sets: Mapping[str, Any],
                    flags: Mapping[str, str] | None = None) -> Scenario:
    """``--set`` values: ``experiment.stop=5``, ``plant.solver=rk4``,
    ``controller.a=1500`` (a component parameter), ``controller.feedthrough=false``
    (the exchange), or the whole path of the file's key
    (``components.controller.parameters.a=1500``, ``components.plant.rate=2``:
    the settings of :data:`COMPONENT_SETTINGS`).  ``flags``
    names the option that gave a value when it was not ``--set``
    (``{"experiment.step": "--step 1e-12"}``), for messages."""
    names = {c.name: c for c in sc.components}
    exp_changes: dict[str, Any] = {}
    settings: dict[str, dict[str, Any]] = {}
    for key, value in sets.items():
        if "." not in key:
            raise ScenarioError(f"--set {key}: expected component.parameter or experiment.setting")
        head, rest = key.split(".", 1)
        if head == "components":
            head, _, rest = rest.partition(".")
            if head in names and rest.startswith("parameters.") and len(rest) > 11:
                rest = rest[11:]
            elif head in names and rest not in COMPONENT_SETTINGS:
                raise ScenarioError(
                    f"--set {key}: components.{head}.{rest} is not a setting a --set can change "
                    f"(components.{head}.parameters.NAME, or one of "
                    f"{', '.join(COMPONENT_SETTINGS)})")
            elif head in names:
                settings.setdefault(head, {})[rest] = (key, value)
                continue
        if head == "experiment":
            if rest not in _SETTINGS:
                raise ScenarioError(f"--set {key}: experiment.{rest} is unknown "
                                    f"(settings: {', '.join(sorted(_SETTINGS))})")
            exp_changes[rest] = value
        elif head in names and rest == "feedthrough" and not key.startswith("components."):
            settings.setdefault(head, {})[rest] = (key, value)
        elif head in names:
            names[head].parameters[rest] = value
        else:
            raise ScenarioError(f"--set {key}: no component {head!r} (components: "
                                f"{', '.join(names)}, or experiment)")
    for name, changes in settings.items():
        try:
            new = replace(names[name], **{k: v for k, (_, v) in changes.items()})
        except SystemStructureError as exc:
            given = ", ".join(f"--set {key}={shown(v)}" for key, v in changes.values())
            raise ScenarioError(f"{given}: {exc}") from None
        sc.components[sc.components.index(names[name])] = names[name] = new
    if exp_changes:
        sc.settings = _changed_settings(sc, exp_changes, flags)
    return sc


def _changed_settings(sc: Scenario, changes: Mapping[str, Any],
                      flags: Mapping[str, str] | None) -> Settings:
    """The scenario's settings with ``changes`` (``experiment.NAME`` values),
    checked as a whole: a refusal names the file's line or the option."""
    cur = {f.name: getattr(sc.settings, f.name) for f in fields(Settings)}
    cur.update(changes)
    try:
        return Settings(**cur)
    except SystemStructureError as exc:
        changed = {f"experiment.{k}": v for k, v in changes.items()}
        where = where_from(sc.path, exc.key, changed, flags)
        if exc.key is not None and _dotted(exc.key) in changed:
            raise ScenarioError(f"{where}: {exc}") from None
        # a setting of the file that no longer fits those given on the command line
        given = [(flags or {}).get(k) or f"--set {k}={shown(v)}" for k, v in changed.items()]
        raise ScenarioError(f"{where}: {exc} (with {', '.join(given)})") from None
