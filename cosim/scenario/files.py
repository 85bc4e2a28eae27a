"""Scenario files (TOML): a system of FMUs, the experiment and timed events.

An annotated example is ``scenarios/TEST3.toml``; the format is documented
in the README ("Scenario files").  Loading checks everything it can before
any FMU is stepped and reports problems with the file's line.
"""
from __future__ import annotations

import json
import os
import re
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..errors import CosimError
from ..ssp.format import SSPError
from ..ssp.reader import ssp_document
from ..system.description import Scenario
from ..system.settings import Event, Settings
from ..system.structure import ComponentSpec, SystemStructureError
from .resolver import Resolver, project_resolver


class ScenarioError(CosimError):
    """A scenario file that cannot be used as written."""


_SETTINGS = {f.name for f in fields(Settings)}
_COMPONENT_KEYS = {"fmu", "parameters", "start", "rate", "interface", "integrator", "substeps",
                   "feedthrough"}


def _line_of(text: str, pattern: str) -> int | None:
    m = re.search(pattern, text, flags=re.MULTILINE)
    return text.count("\n", 0, m.start()) + 1 if m else None


def _where(path: Path | None, line: int | None) -> str:
    loc = str(path) if path else "scenario"
    return f"{loc}:{line}" if line else loc


def load_scenario(path: str | Path | None = None, text: str | None = None,
                  fmu_dir: Path | None = None, resolver: Resolver | None = None) -> Scenario:
    """Read a scenario from ``path`` (or from ``text``, FMU paths then
    relative to the working directory).  ``fmu = "NAME"`` is first offered
    to ``resolver`` (default: the project's FMUs, built into ``fmu_dir``)."""
    resolver = resolver or project_resolver(fmu_dir)
    p = Path(path) if path is not None else None
    if text is None:
        if p is None or not p.exists():
            raise ScenarioError(f"scenario file {p} does not exist")
        text = p.read_text(encoding="utf-8")
    doc = _parse_toml(text, p)
    base = p.parent if p is not None else Path.cwd()
    doc = _resolve_extends(doc, base, p, text, seen=set(), names=getattr(resolver, "names", ()))
    if "ssp" in doc:
        try:
            doc = _merge(ssp_document(base / str(doc.pop("ssp"))), doc)
        except SSPError as exc:
            line = _line_of(text, r"^\s*ssp\s*=")
            raise ScenarioError(f"{_where(p, line)}: {exc}") from None
    known = {"description", "connections", "experiment", "components", "events", "plot"}
    for k in doc:
        if k not in known:
            line = _line_of(text, r"^\s*\[?" + re.escape(k))
            raise ScenarioError(f"{_where(p, line)}: unknown key {k!r} "
                                f"(known: {', '.join(sorted(known))})")
    exp = doc.get("experiment", {})
    for k in exp:
        if k not in _SETTINGS:
            line = _line_of(text, r"^\s*" + re.escape(k) + r"\s*=")
            raise ScenarioError(f"{_where(p, line)}: experiment.{k} is unknown "
                                f"(settings: {', '.join(sorted(_SETTINGS))})")
    try:
        settings = Settings(**exp)
    except (TypeError, SystemStructureError) as exc:
        line = _line_of(text, r"^\s*\[experiment\]")
        raise ScenarioError(f"{_where(p, line)}: {exc}") from None
    comps_doc = doc.get("components", {})
    if not comps_doc:
        raise ScenarioError(f"{_where(p, None)}: no [components.NAME] tables")
    comps = []
    for name, c in comps_doc.items():
        line = _line_of(text, r"^\s*\[components\." + re.escape(name) + r"\]")
        for k in c:
            if k not in _COMPONENT_KEYS:
                raise ScenarioError(f"{_where(p, line)}: components.{name}.{k} is unknown "
                                    f"(keys: {', '.join(sorted(_COMPONENT_KEYS))})")
        if "fmu" not in c:
            raise ScenarioError(f"{_where(p, line)}: components.{name} needs fmu = \"path.fmu\"")
        comps.append(ComponentSpec(
            name=name, fmu=str(resolve_fmu(str(c["fmu"]), base, resolver, p, line)),
            parameters=dict(c.get("parameters", {})), start=dict(c.get("start", {})),
            rate=c.get("rate", 1), interface=c.get("interface"),
            integrator=c.get("integrator", "rk4"), substeps=c.get("substeps", 1),
            feedthrough=c.get("feedthrough"), line=line,
        ))
    conns = doc.get("connections", [])
    if not isinstance(conns, list) or not all(isinstance(x, str) for x in conns):
        line = _line_of(text, r"^\s*connections\s*=")
        raise ScenarioError(f"{_where(p, line)}: connections must be a list of "
                            f"'a.x -> b.y' strings")
    events = []
    for i, ev in enumerate(doc.get("events", [])):
        line = None
        if "time" not in ev:
            raise ScenarioError(f"{_where(p, line)}: events[{i}] needs a time")
        for action in ("set", "add"):
            for target, value in ev.get(action, {}).items():
                if "." not in target:
                    raise ScenarioError(f"{_where(p, line)}: events[{i}].{action}: {target!r} is "
                                        f"not component.variable")
                cname, var = target.split(".", 1)
                events.append(Event(time=float(ev["time"]), component=cname, variable=var,
                                    value=value, action=action,
                                    text=f"events[{i}] {action} {target}"))
        extra = set(ev) - {"time", "set", "add"}
        if extra:
            raise ScenarioError(f"{_where(p, line)}: events[{i}]: unknown keys {sorted(extra)} "
                                f"(time, set, add)")
    return Scenario(path=p, components=comps, connections=conns, settings=settings,
                    events=events, plot=dict(doc.get("plot", {})),
                    description=str(doc.get("description", "")))


def _parse_toml(text: str, path: Path | None) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{_where(path, None)}: TOML syntax error: {exc}") from None


def _resolve_extends(doc: dict[str, Any], base: Path, p: Path | None, text: str,
                     seen: set[Path], names: Sequence[str] = ()) -> dict[str, Any]:
    """Merge the chain of ``extends = "other.toml"`` (relative to the file);
    ``names`` are FMU names (not paths) that the resolver knows."""
    if "extends" not in doc:
        return doc
    parent_path = (base / str(doc.pop("extends"))).resolve()
    line = _line_of(text, r"^\s*extends")
    if parent_path in seen:
        raise ScenarioError(f"{_where(p, line)}: extends {parent_path} again (a cycle)")
    if not parent_path.exists():
        raise ScenarioError(f"{_where(p, line)}: extends {parent_path}, which does not exist")
    ptext = parent_path.read_text(encoding="utf-8")
    parent = _parse_toml(ptext, parent_path)
    parent = _resolve_extends(parent, parent_path.parent, parent_path, ptext,
                              seen | {parent_path}, names)
    if isinstance(parent.get("ssp"), str):  # relative to the parent's folder
        parent["ssp"] = str(parent_path.parent / parent["ssp"])
    for comp in parent.get("components", {}).values():
        # an FMU path in the parent is relative to the parent's folder
        ref = comp.get("fmu")
        if isinstance(ref, str) and ref not in names and not Path(ref).is_absolute():
            comp["fmu"] = str(parent_path.parent / ref)
    return _merge(parent, doc)


def _merge(parent: dict[str, Any], child: Mapping[str, Any]) -> dict[str, Any]:
    """``child`` over ``parent``: tables merge key by key, anything else replaces."""
    out = dict(parent)
    for k, v in child.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(dict(out[k]), v)
        else:
            out[k] = v
    return out


def resolve_fmu(ref: str, base: Path, resolver: Resolver, p: Path | None,
                line: int | None) -> Path:
    """A name the resolver knows, or a path relative to the scenario's folder."""
    named = resolver(ref)
    if named is not None:
        return named
    path = Path(os.path.expandvars(ref))
    if not path.is_absolute():
        path = base / path
    if not path.exists():
        names = getattr(resolver, "names", ())
        hint = f"; the project's own FMUs are named {', '.join(names)}" if names else ""
        raise ScenarioError(f"{_where(p, line)}: FMU file {path} does not exist (a path is "
                            f"relative to the scenario's folder{hint})")
    return path


def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON (numbers, lists, true/false, quoted strings), else the text."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_sets(items: Sequence[str]) -> dict[str, Any]:
    """``["controller.a=1500", "plant.solver=rk4"]`` -> ``{"controller.a": 1500, ...}``."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ScenarioError(
                f"--set {item!r}: expected name=value, e.g. controller.a=1500 or experiment.stop=5")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def apply_overrides(sc: Scenario, sets: Mapping[str, Any]) -> Scenario:
    """``--set`` values: ``experiment.stop=5``, ``plant.solver=rk4``,
    ``controller.a=1500`` (a component parameter)."""
    names = {c.name: c for c in sc.components}
    exp_changes: dict[str, Any] = {}
    for key, value in sets.items():
        if "." not in key:
            raise ScenarioError(f"--set {key}: expected component.parameter or experiment.setting")
        head, rest = key.split(".", 1)
        if head == "experiment":
            if rest not in _SETTINGS:
                raise ScenarioError(f"--set {key}: experiment.{rest} is unknown "
                                    f"(settings: {', '.join(sorted(_SETTINGS))})")
            exp_changes[rest] = value
        elif head in names:
            names[head].parameters[rest] = value
        else:
            raise ScenarioError(f"--set {key}: no component {head!r} (components: "
                                f"{', '.join(names)}, or experiment)")
    if exp_changes:
        cur = {f.name: getattr(sc.settings, f.name) for f in fields(Settings)}
        cur.update(exp_changes)
        try:
            sc.settings = Settings(**cur)
        except SystemStructureError as exc:
            raise ScenarioError(f"--set: {exc}") from None
    return sc
