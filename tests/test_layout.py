"""The package layout: imports go one way, and no module imports itself back.

Every import is counted, at module level or inside a function: an import
cycle hidden by a lazy import is still a cycle for a reader.
"""
import ast
from pathlib import Path

from cosim.system.graph import strongly_connected

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("numerics", "plant", "controller", "fmus", "cosim")

#: the layers, lowest first: a module may import from its own layer or a lower one
LAYERS = [
    ("numerics",),
    ("plant",),
    ("controller",),
    ("fmus", "cosim.errors", "cosim.progress", "cosim.lazy"),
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


def _resolve(target: str, modules: dict[str, Path]) -> str:
    """The most specific project module of a dotted name ('' if none)."""
    while target and target not in modules:
        target = target.rpartition(".")[0]
    return target


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Project modules that ``name`` imports, at module level or in a
    function: each imported name resolved to the most specific module
    (``from .pkg import a, b`` imports ``pkg.a`` and ``pkg.b`` when they are
    modules, else ``pkg``), and with each its packages that Python runs on
    the way (``import a.b.c`` runs ``a.b``'s ``__init__``), except those
    ``name`` already sits in."""
    is_pkg = path.name == "__init__.py"
    own = name.split(".") if is_pkg else name.split(".")[:-1]
    inside = {".".join(own[:i]) for i in range(1, len(own) + 1)} | {name}
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = own[: len(own) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" for a in node.names]
        for t in targets:
            t = _resolve(t, modules)
            while t and t not in inside:
                out.add(t)
                t = _resolve(t.rpartition(".")[0], modules)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {n: _imports(n, p, modules) for n, p in modules.items()}


def _is_parent(a: str, b: str) -> bool:
    return b.startswith(a + ".")


def test_no_import_cycle_among_the_projects_modules():
    """A package's ``__init__`` importing its submodules counts as any
    import does: a submodule that imports back into the package closes a
    cycle."""
    cycles = [sorted(c) for c in strongly_connected(_graph()) if len(c) > 1]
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


#: the generic layers: what they share with the physics (the integrators of
#: model exchange) comes from numerics, never from plant or controller
FREE_OF_THE_PHYSICS = ("numerics", "cosim.fmi", "cosim.system", "cosim.master.native.me")


def test_the_fmi_layer_and_the_system_take_their_integrators_from_numerics_not_the_physics():
    wrong = [f"{n} imports {m}" for n, deps in _graph().items()
             if any(n == g or n.startswith(g + ".") for g in FREE_OF_THE_PHYSICS)
             for m in deps if m.split(".")[0] in ("plant", "controller")]
    assert wrong == []
    assert "numerics.integrators" in _graph()["cosim.fmi.fmi2"]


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


def _tree(tmp_path: Path, files: dict[str, str]) -> dict[str, Path]:
    """Write ``files`` (module name: source) under ``tmp_path``; their paths by name."""
    modules = {}
    for name, source in files.items():
        parts = name.split(".")
        is_pkg = any(other.startswith(name + ".") for other in files)
        path = tmp_path.joinpath(*parts, "__init__.py") if is_pkg else \
            tmp_path.joinpath(*parts[:-1], parts[-1] + ".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(source)
        modules[name] = path
    return modules


def test_the_walker_counts_every_name_of_a_from_import(tmp_path):
    modules = _tree(tmp_path, {"cosim": "", "cosim.a": "from . import b, c\n",
                               "cosim.b": "", "cosim.c": ""})
    assert _imports("cosim.a", modules["cosim.a"], modules) == {"cosim.b", "cosim.c"}


def test_the_cycle_check_sees_a_cycle_through_a_packages_init(tmp_path):
    """The shape of the recorder/native cycle: a module imports a package
    (or one of its submodules: the package's ``__init__`` runs first) whose
    ``__init__`` imports a submodule that imports the module back."""
    for line in ("    from .native import ENV\n", "    from .native.build import lib\n"):
        modules = _tree(tmp_path / str(len(line)), {
            "cosim": "", "cosim.recorder": "def f():\n" + line,
            "cosim.native": "from .build import lib\nfrom .program import ENV\n",
            "cosim.native.build": "", "cosim.native.program": "from ..recorder import f\n"})
        g = {n: _imports(n, p, modules) for n, p in modules.items()}
        assert [sorted(c) for c in strongly_connected(g) if len(c) > 1] == [
            ["cosim.native", "cosim.native.program", "cosim.recorder"]]
