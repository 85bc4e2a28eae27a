"""The package layout: imports go one way, and no module imports itself back.

Every import is counted, at module level or inside a function: an import
cycle hidden by a lazy import is still a cycle for a reader.
"""
import ast
from pathlib import Path

from cosim.system.graph import strongly_connected

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plant", "controller", "fmus", "cosim")

#: the layers, lowest first: a module may import from its own layer or a lower one
LAYERS = [
    ("plant",),
    ("controller",),
    ("fmus", "cosim.errors", "cosim.progress"),
    ("cosim.fmi", "cosim.reference"),
    ("cosim.system",),
    ("cosim.master", "cosim.ssp"),
    ("cosim.scenario",),
    ("cosim.api", "cosim.studies"),
    ("cosim.bench",),
    ("cosim.cli", "cosim.__main__"),
    ("cosim",),
]


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Project modules that ``name`` imports, resolved to the most specific module."""
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" for a in node.names] + [mod]
        for t in targets:
            while t and t not in modules:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
                break
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {n: _imports(n, p, modules) for n, p in modules.items()}


def _is_parent(a: str, b: str) -> bool:
    return b.startswith(a + ".")


def test_no_import_cycle_among_the_projects_modules():
    g = _graph()
    # a package's __init__ importing its own submodules is not a cycle
    edges = {n: {m for m in deps if not _is_parent(n, m)} for n, deps in g.items()}
    cycles = [sorted(c) for c in strongly_connected(edges) if len(c) > 1]
    assert cycles == []


def _layer(module: str) -> int:
    best, rank = -1, None
    for i, layer in enumerate(LAYERS):
        for prefix in layer:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), i
    assert rank is not None, f"{module} is in no layer: add it to LAYERS"
    return rank


def test_imports_go_one_way_from_the_command_line_down_to_the_physics():
    wrong = []
    for n, deps in _graph().items():
        for m in deps:
            if _is_parent(n, m) or _is_parent(m, n):
                continue
            if _layer(m) > _layer(n):
                wrong.append(f"{n} imports {m}")
    assert wrong == []


def test_the_cycle_check_finds_a_cycle_hidden_in_a_function(tmp_path, monkeypatch):
    """The walker sees lazy imports (the way the old cycles hid)."""
    pkg = tmp_path / "cosim"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import f\n")
    (pkg / "b.py").write_text("def f():\n    from .a import g\n")
    modules = {"cosim": pkg / "__init__.py", "cosim.a": pkg / "a.py", "cosim.b": pkg / "b.py"}
    assert _imports("cosim.a", modules["cosim.a"], modules) == {"cosim.b"}
    assert _imports("cosim.b", modules["cosim.b"], modules) == {"cosim.a"}
