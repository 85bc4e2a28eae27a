"""The documents name what exists.

Every repository path and Python name that the README and the design
document mention (in backticks, links or code blocks) is in the repository,
and every reference to the design document points to a file of the
repository and to one of its numbered sections.
"""
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = ("README.md", "docs/design.md")

#: what a run writes: the documents name these folders, the repository does not hold them
OUTPUTS = ("results/", "build/")
#: paths that live elsewhere: inside an FMU or .ssp archive, inside the installed
#: fmpy, or a placeholder for the folder a command is given
ELSEWHERE = ("resources/", "documentation/", "fmpy/", "OUT/")

#: the project's top-level folders: a path that starts with one is checked even
#: after the folder is gone
PROJECT = ("plant", "controller", "cosim", "fmus", "tests", "scenarios", "docs")

_PATH = re.compile(r"^[\w.*-]+(/[\w.*-]+)*/?$")
_FILE = re.compile(r"\.[A-Za-z]\w*$")
_SEPARATORS = re.compile(r"[\s\"'`=,;:()\[\]{}<>|]+")
_NAME = re.compile(r"^(cosim|fmus|plant|controller)(\.\w+)+$")
_DESIGN_REF = re.compile(
    r"([\w./-]*design\.md)\W{0,2}\s*(?:(?:section|sections|sec\.)\s+(\d+)"
    r"(?:\s*(?:-|and|,)\s*(\d+))?)?", re.IGNORECASE)
_SCANNED = ("*.py", "*.toml", "*.md")
_NOT_SCANNED = {"build", "results", ".git", ".pytest_cache", "auv_2sm_cosim.egg-info"}


def mentions(text: str) -> list[str]:
    """Tokens of the inline code spans, link targets and code blocks of a Markdown text."""
    blocks = re.findall(r"^```.*?^```", text, flags=re.S | re.M)
    prose = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    spans = re.findall(r"`([^`]+)`", prose)
    links = [t for t in re.findall(r"\]\(([^)\s]+)\)", prose) if "://" not in t]
    tokens = []
    for piece in spans + links + blocks:
        tokens += [t for t in _SEPARATORS.split(piece) if t]
    return tokens


def repository_paths(text: str) -> list[str]:
    """The tokens that name a path of this repository: relative paths that
    start with a top-level folder of the project or end in a file name
    (``1/2`` and ``m/s`` are not paths); outputs and archive members left out."""
    top = set(PROJECT) | {p.name for p in ROOT.iterdir()}
    out = []
    for t in mentions(text):
        if "/" not in t or t.startswith(("/", "~", "$", ".")) or not _PATH.match(t):
            continue
        if t.startswith(OUTPUTS + ELSEWHERE):
            continue
        if t.split("/", 1)[0] in top or _FILE.search(t):
            out.append(t)
    return out


def exists(path: str) -> bool:
    if "*" in path:
        return any(ROOT.glob(path))
    p = ROOT / path
    return p.is_dir() if path.endswith("/") else p.exists()


def python_name_resolves(name: str) -> bool:
    """``cosim.ssp.export_ssp``: the longest importable module, then attributes.
    ``plant.r`` and ``controller.a`` are scenario signals, not Python names."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:n]))
        except ImportError:
            continue
        rest = parts[n:]
        try:
            for attr in rest:
                obj = getattr(obj, attr)
        except AttributeError:
            return n == 1 and len(rest) == 1 and parts[0] in ("plant", "controller")
        return True
    return False


def design_references() -> list[tuple[str, int, str, list[int]]]:
    """``(file, line, referenced path, section numbers)`` of every reference to
    a design document in the project's .py, .toml and .md files (this file,
    which spells the pattern out, excepted)."""
    refs = []
    for pattern in _SCANNED:
        for f in sorted(ROOT.rglob(pattern)):
            rel = f.relative_to(ROOT)
            if _NOT_SCANNED & set(rel.parts) or f == Path(__file__).resolve():
                continue
            for lineno, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
                for m in _DESIGN_REF.finditer(line):
                    sections = [int(g) for g in m.groups()[1:] if g]
                    refs.append((str(rel), lineno, m.group(1), sections))
    return refs


def numbered_sections(path: Path) -> set[int]:
    return {int(n) for n in re.findall(r"^## (\d+)\.", path.read_text(encoding="utf-8"), re.M)}


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_every_repository_path_a_document_names_exists(doc):
    paths = repository_paths((ROOT / doc).read_text(encoding="utf-8"))
    assert len(paths) >= 10, f"{doc}: only {paths} recognised as paths"
    missing = sorted({p for p in paths if not exists(p)})
    assert not missing, f"{doc} names paths that do not exist: {missing}"


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_every_python_name_a_document_gives_resolves(doc):
    names = [t for t in mentions((ROOT / doc).read_text(encoding="utf-8")) if _NAME.match(t)]
    assert names, f"{doc}: no Python names recognised"
    unresolved = sorted({n for n in names if not python_name_resolves(n)})
    assert not unresolved, f"{doc} names modules or objects that do not exist: {unresolved}"


def test_every_reference_to_the_design_document_points_to_a_file_and_section_of_the_repository():
    refs = design_references()
    assert any(path == "docs/design.md" for _, _, path, _ in refs)
    bad = []
    for where, line, path, sections in refs:
        target = (ROOT / path).resolve()
        if not target.is_relative_to(ROOT) or not target.is_file():
            bad.append(f"{where}:{line}: {path} is not a file of the repository")
            continue
        missing = [s for s in sections if s not in numbered_sections(target)]
        if missing:
            bad.append(f"{where}:{line}: {path} has no section {missing}")
    assert not bad, "\n".join(bad)


def test_path_check_refuses_a_path_that_does_not_exist():
    text = "See `cosim/master/execution.py` and `cosim/master/no_such_module.py`."
    assert repository_paths(text) == ["cosim/master/execution.py", "cosim/master/no_such_module.py"]
    assert [exists(p) for p in repository_paths(text)] == [True, False]
