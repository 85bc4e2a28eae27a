"""The documents name what exists, the site builds, and what its pages say to
run runs.

Every repository path and Python name that the README and the pages of
``docs/`` mention (in backticks, links or code blocks) is in the repository,
every reference to the design document points to a file of the repository
and to one of its numbered sections, ``mkdocs build --strict`` builds the
site without a warning, and every ``sh`` and ``python`` block of a page is
run: the ``auv-cosim`` commands in this process (shortened: see
:func:`shortened`), other commands in a shell, the Python blocks as they
stand, all in a temporary folder with copies of ``scenarios/`` and
``examples/`` and the FMUs of the ``fmu_dir`` fixture.  A comment
``# exit N`` on a command is the exit code it must end with (0 without); a
value shown as the comment of a Python expression (``r[-1]  # [0.0054 ...]``,
``unit  # 'm'``) is the value it gives.
"""
import contextlib
import importlib
import io
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
DOCUMENTS = ("README.md", *(f"docs/{p}" for p in PAGES))

#: what a run writes: the documents name these folders, the repository does not hold them
OUTPUTS = ("results/", "build/")
#: paths that live elsewhere: inside an FMU or .ssp archive, inside the installed
#: fmpy, or a placeholder for the folder a command is given
ELSEWHERE = ("resources/", "documentation/", "fmpy/", "OUT/")

#: the project's top-level folders: a path that starts with one is checked even
#: after the folder is gone
PROJECT = ("numerics", "plant", "controller", "cosim", "fmus", "tests", "scenarios", "docs")

_PATH = re.compile(r"^[\w.*-]+(/[\w.*-]+)*/?$")
_FILE = re.compile(r"\.[A-Za-z]\w*$")
_SEPARATORS = re.compile(r"[\s\"'`=,;:()\[\]{}<>|]+")
_NAME = re.compile(r"^(cosim|fmus|numerics|plant|controller)(\.\w+)+$")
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


def exists(path: str, base: Path = ROOT) -> bool:
    """Whether ``path`` is in the repository: from its top, or from ``base``
    (a page's folder: its links and pictures are relative to it)."""
    for top in dict.fromkeys((ROOT, base)):
        if "*" in path:
            if any(top.glob(path)):
                return True
            continue
        p = top / path
        if p.is_dir() if path.endswith("/") else p.exists():
            return True
    return False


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
    missing = sorted({p for p in paths if not exists(p, (ROOT / doc).parent)})
    assert not missing, f"{doc} names paths that do not exist: {missing}"


def test_the_path_and_name_checks_recognise_what_the_documents_name():
    """The checks above find something to check (a pattern that matched
    nothing would pass them all)."""
    for doc in ("docs/design.md", "docs/getting-started.md"):
        text = (ROOT / doc).read_text(encoding="utf-8")
        assert len(repository_paths(text)) >= 10, doc
        assert [t for t in mentions(text) if _NAME.match(t)], doc


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_every_python_name_a_document_gives_resolves(doc):
    text = (ROOT / doc).read_text(encoding="utf-8")
    names = [t for t in mentions(text) if _NAME.match(t)]
    names += re.findall(r"^::: ([\w.]+)", text, flags=re.M)  # the API reference's objects
    unresolved = sorted({n for n in names if not python_name_resolves(n)})
    assert not unresolved, f"{doc} names modules or objects that do not exist: {unresolved}"


def test_every_reference_to_the_design_document_points_to_a_file_and_section_of_the_repository():
    refs = design_references()
    assert any(path == "docs/design.md" for _, _, path, _ in refs)
    bad = []
    for where, line, path, sections in refs:
        target = (ROOT / path).resolve()
        if not target.is_file():  # a page's link, relative to its folder
            target = ((ROOT / where).parent / path).resolve()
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


# -- the site ---------------------------------------------------------------------------


def test_the_site_builds_without_a_warning(tmp_path):
    """``mkdocs build --strict``: a broken link, a page left out of the nav, an
    API object that does not resolve or a docstring that does not render fail
    the build."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(tmp_path / "site")], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    for page in PAGES:
        html = tmp_path / "site" / ("index.html" if page == "index.md" else
                                    f"{page[:-3]}/index.html")
        assert html.is_file(), f"{page} is not in the site"
    api = (tmp_path / "site" / "api" / "index.html").read_text(encoding="utf-8")
    assert "Co-simulate the scenario file" in api  # cosim.simulate's docstring


# -- what the pages say to run ----------------------------------------------------------

_BLOCK = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", flags=re.S | re.M)
#: the fences of blocks that are run; the others are data (toml), output or
#: pictures (text, none) and must not look like commands
RUN = ("sh", "python")
_COMMAND = re.compile(r"^\s*(auv-cosim|python|pip|dask|apt-get|mkdocs)\b", re.M)
#: the stop time every shortened co-simulation or reference run gets (s)
STOP = "0.048"


def blocks(page: str) -> list[tuple[str, str]]:
    """``(language, text)`` of the fenced blocks of a page, in order."""
    return _BLOCK.findall((ROOT / "docs" / page).read_text(encoding="utf-8"))


def commands(text: str) -> list[tuple[str, int]]:
    """The command lines of an ``sh`` block (continuations joined, comments
    and blank lines left out) with the exit code each must end with."""
    out = []
    for line in text.replace("\\\n", " ").splitlines():
        code = line.split("#", 1)[0].strip()
        if code:
            m = re.search(r"#\s*exit (\d+)", line)
            out.append((code, int(m.group(1)) if m else 0))
    return out


def shortened(args: list[str]) -> list[str]:
    """An ``auv-cosim`` command as the tests run it: every co-simulation and
    reference run stopped at :data:`STOP` without plots, one seed of a
    campaign (a whole run: its metrics have windows; the first of its
    seeds, or seed 0 where it gives none), the first two values of
    each grid axis, one repetition and two runs of a benchmark, a few
    steps of the study and of the FMU call benchmark, the controller
    comparison just past its steady window at a coarser step.  What the command
    reads and writes, its options and its exit code are the page's."""
    sub = [a for a in args[:2] if not a.startswith("-")]
    head = sub[0]
    out: list[str] = []
    it = iter(args)
    for a in it:
        if a in ("--stop", "--t-end", "--repeat", "--steps", "--runs", "--sliding-ts", "--Ts",
                 "--solvers"):
            next(it)
            continue
        if a == "--set":
            value = next(it)
            if value.split("=")[0] not in ("experiment.stop", "t_end"):
                out += [a, value]
            continue
        if a == "--seeds":
            lo = int(next(it).split(":")[0])
            out += [a, f"{lo}:{lo + 1}"]
            continue
        if a == "--grid":
            key, values = next(it).split("=", 1)
            out += [a, f"{key}={','.join(values.split(',')[:2])}"]
            continue
        if a == "--workers":
            out += [a, ",".join(str(min(int(n), 2)) for n in next(it).split(","))]
            continue
        out.append(a)
    if sub[:2] == ["campaign", "run"] and "--seeds" not in args:
        out += ["--seeds", "0:1"]  # a file's seeds, or the default 100
    if "local" in args and "--dask" in args and "--workers" not in args:
        out += ["--workers", "1"]  # a LocalCluster of one process
    no_plots = [] if "--no-plots" in out else ["--no-plots"]
    if head == "run" or sub[:2] == ["ssp", "run"]:
        out += ["--stop", STOP] + (no_plots if head == "run" else [])
    elif head == "reference":
        out += ["--set", f"t_end={STOP}"] + no_plots
    elif head == "sweep":
        out += ["--set", f"experiment.stop={STOP}"] + no_plots
    elif head == "benchmark" or sub[:2] == ["ssp", "benchmark"]:
        out += ["--t-end" if head == "benchmark" else "--stop", STOP, "--repeat", "1"]
    elif sub[:2] == ["campaign", "bench"]:
        out += ["--t-end", STOP, "--runs", "2"]
    elif head == "study":
        out += ["--t-end", STOP, "--steps", "4e-4,2e-4", "--sliding-ts", "4e-4,2e-4",
                "--solvers", "euler,rk4"]
    elif head == "compare-laws":
        out += ["--t-end", "10.2", "--Ts", "1e-3"]  # its disturbance response is from 10 s on
    elif head == "fmu-benchmark":
        out += ["--steps", "20"]
    return out


#: commands that a test of their own runs (as the page gives them, shortened),
#: by the start of the command: ``file::test`` and the arguments it passes
RUN_BY_OTHER_TESTS = {
    # every tool in a fresh process, half a minute even shortened
    "auv-cosim benchmark --side-by-side": (
        "tests/test_ssp_peers.py::test_side_by_side_benchmark_runs_everything_and_writes_"
        "consistent_json", 'main(["benchmark", "--side-by-side"'),
    # ten commands, each a whole TEST 3 in a fresh process, twice or more
    "auv-cosim benchmark --commands": (
        "tests/test_bench_commands.py::test_the_commands_are_timed_in_both_checkouts_round_by_"
        "round", 'main(["benchmark", "--commands"'),
    # the C FMUs: the fmu_dir fixture builds them with the function the script runs
    "python tests/cfmus/cbuild.py": ("tests/conftest.py::fmu_dir", "build_c_fmus(d)"),
}


def assert_runs_elsewhere(line: str, where: tuple[str, str]) -> None:
    """The function ``where`` names exists and makes the command's call."""
    test, call = where
    path, name = test.split("::")
    source = (ROOT / path).read_text(encoding="utf-8")
    body = source[source.index(f"def {name}("):]
    end = body.find("\ndef ", 1)
    assert call in (body if end < 0 else body[:end]), f"{line}: {test} does not run it"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PageRun:
    """Runs the blocks of one page in ``work``; a ``dask scheduler`` or
    ``dask worker`` it starts runs in the background until :meth:`close`,
    on a free port that replaces the page's ``scheduler:8786``."""

    def __init__(self, work: Path, env: dict[str, str]) -> None:
        self.work, self.env = work, env
        self.background: list[subprocess.Popen] = []
        self.address = f"127.0.0.1:{_free_port()}"
        self.namespace: dict = {}

    def close(self) -> None:
        """End the scheduler and the worker, each with the processes it
        started (its own process group)."""
        import signal

        for p in self.background:
            os.killpg(p.pid, signal.SIGTERM)
        for p in self.background:
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()

    def command(self, line: str, expected: int) -> None:
        t0 = time.perf_counter()
        try:
            self._command(line, expected)
        finally:
            print(f"{time.perf_counter() - t0:6.2f} s  {line}")  # shown with pytest -s

    def _command(self, line: str, expected: int) -> None:
        if "scheduler:8786" in line and not line.startswith("dask") and not self.background:
            # a command for the cluster the page starts further down: start it now
            self._one("dask scheduler --port 8786", 0)
            self._one("dask worker tcp://scheduler:8786 --nworkers 1 --nthreads 1", 0)
        line = line.replace("scheduler:8786", self.address)
        for part in line.split(" && "):
            self._one(part.strip(), expected if part is line.split(" && ")[-1] else 0)

    def _one(self, line: str, expected: int) -> None:
        import shlex

        line = line.replace("scheduler:8786", self.address)
        argv = shlex.split(line)
        if argv[0] in ("apt-get",) or argv[:4] == ["python", "-m", "pip", "install"] or \
                argv[:3] == ["python", "-m", "pytest"]:
            # the install and test commands: the README's, which CI runs (.ci/run)
            readme = (ROOT / "README.md").read_text(encoding="utf-8")
            assert line in readme, f"{line!r} is not one of the README's commands"
            return
        elsewhere = [test for prefix, test in RUN_BY_OTHER_TESTS.items() if line.startswith(prefix)]
        if elsewhere:
            assert_runs_elsewhere(line, elsewhere[0])
            return
        if argv[:2] == ["dask", "scheduler"]:
            if self.background:
                return  # started for an earlier command
            port = self.address.rsplit(":", 1)[1]
            self._start(["dask", "scheduler", "--host", "127.0.0.1", "--port", port,
                         "--no-dashboard"])
            return
        if argv[:2] == ["dask", "worker"]:
            if len(self.background) > 1:
                return
            args = argv.copy()
            if "--nworkers" in args:
                args[args.index("--nworkers") + 1] = "1"
            self._start(args + ["--no-dashboard"])
            self._wait_for_workers()
            return
        if argv[0] == "auv-cosim" and not set(argv) & {"|", "<", "$("}:
            self._in_process(argv, expected)
            return
        if argv[:3] == ["python", "-m", "cosim.bench.master"]:
            line = shlex.join(argv[:3] + shortened(["benchmark"] + argv[3:])[1:]).replace(
                "--t-end", "--stop")
        done = subprocess.run(["bash", "-c", line], cwd=self.work, env=self.env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == expected, f"{line}: exit {done.returncode}\n{done.stdout}{done.stderr}"

    def _in_process(self, argv: list[str], expected: int) -> None:
        from cosim.cli import main

        target, mode = None, "w"
        for redirect in (">>", ">"):
            if redirect in argv:
                i = argv.index(redirect)
                target, mode, argv = self.work / argv[i + 1], "a" if redirect == ">>" else "w", argv[:i]
                break
        args = shortened(argv[1:])
        buf, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
            try:
                code = main(args)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
        if target is not None:
            with open(target, mode) as fh:
                fh.write(buf.getvalue())
        assert code == expected, (f"auv-cosim {' '.join(args)}: exit {code}, expected "
                                  f"{expected}\n{buf.getvalue()}{err.getvalue()}")

    def _start(self, argv: list[str]) -> None:
        self.background.append(subprocess.Popen(argv, cwd=self.work, env=self.env,
                                                stdout=subprocess.DEVNULL,
                                                stderr=subprocess.DEVNULL,
                                                start_new_session=True))

    def _wait_for_workers(self) -> None:
        from distributed import Client

        with Client(f"tcp://{self.address}", timeout=60) as client:
            client.wait_for_workers(1, timeout=120)

    def python(self, code: str) -> None:
        t0 = time.perf_counter()
        exec(compile(code, "<page block>", "exec"), self.namespace)
        print(f"{time.perf_counter() - t0:6.2f} s  python: {code.splitlines()[0]}")
        for expr, shown in shown_values(code):
            assert_shows(eval(expr, self.namespace), shown, expr)


def shown_values(code: str) -> list[tuple[str, str]]:
    """``(expression, value)`` of the lines of a Python block that are an
    expression followed by the value it gives as a comment: ``x  # 'm'``,
    ``r[-1]  # [0.0054 0.0081]``, ``n  # 3``."""
    import ast

    out = []
    for line in code.splitlines():
        expr, sep, comment = line.partition("  #")
        comment = comment.strip()
        if not sep or not expr.strip() or expr.startswith((" ", "\t")):
            continue
        if not re.fullmatch(r"'[^']*'|\[[-+0-9.e ]+\]|[-+0-9.e]+", comment):
            continue
        try:
            ast.parse(expr.strip(), mode="eval")
        except SyntaxError:
            continue
        out.append((expr.strip(), comment))
    return out


def assert_shows(value, shown: str, expr: str) -> None:
    """``value`` is what the page shows: the same text, or the numbers to the
    digits printed."""
    import numpy as np

    if shown.startswith("'"):
        assert value == shown[1:-1], f"{expr} is {value!r}, the page shows {shown}"
        return
    numbers = np.array(shown.strip("[]").split(), dtype=float)
    got = np.ravel(np.asarray(value, dtype=float))
    assert got.shape == numbers.shape and np.allclose(got, numbers, rtol=5e-6, atol=0), \
        f"{expr} is {got}, the page shows {shown}"


def runnable_pages() -> list[str]:
    return [p for p in PAGES if any(lang in RUN for lang, _ in blocks(p))]


def test_every_block_that_looks_like_commands_is_run():
    """A command in a block of another language would not be run."""
    for page in PAGES:
        for lang, text in blocks(page):
            if lang not in RUN:
                assert not _COMMAND.search(text), f"{page}: a ```{lang} block holds a command"
    assert {"getting-started.md", "changing-the-code.md", "campaigns.md"} <= set(runnable_pages())


def test_the_pages_install_and_test_commands_are_the_readmes_and_ci_runs_the_test_command():
    text = (ROOT / "docs" / "getting-started.md").read_text(encoding="utf-8")
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    two = [line for lang, block in _BLOCK.findall(readme) if lang == "sh"
           for line, _ in commands(block)]
    assert len(two) == 2 and all(line in text for line in two), two
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "python -m pip install -e '.[test]' && python -m pytest -q" in ci


def test_a_value_a_page_shows_is_checked():
    code = 'x = 2.0\nx * 3  # 6.0\nname = "m"\nname  # \'m\'\nprint(x)  # a comment\n'
    assert shown_values(code) == [("x * 3", "6.0"), ("name", "'m'")]
    assert_shows([0.00545431, 0.0081906], "[0.00545431 0.0081906]", "r")
    with pytest.raises(AssertionError):
        assert_shows([0.00545431, 0.0081916], "[0.00545431 0.0081906]", "r")
    with pytest.raises(AssertionError):
        assert_shows("s", "'m'", "unit")


def test_shortened_commands_keep_the_pages_options():
    args = shortened("campaign run examples/campaign-CActuator3.toml --seeds 0:1000 --param "
                     "actuator.H=uniform:0.5 --workers 4".split())
    assert args == ["campaign", "run", "examples/campaign-CActuator3.toml", "--seeds", "0:1",
                    "--param", "actuator.H=uniform:0.5", "--workers", "2"]
    args = shortened("run scenarios/TEST3.toml --set experiment.stop=5 --set controller.a=1500 "
                     "--out results/short".split())
    assert args == ["run", "scenarios/TEST3.toml", "--set", "controller.a=1500", "--out",
                    "results/short", "--stop", STOP, "--no-plots"]
    assert commands("auv-cosim run a.toml \\\n    --stop 1   # exit 2: why\n\n# a comment\n") == [
        ("auv-cosim run a.toml      --stop 1", 2)]


@pytest.mark.parametrize("page", runnable_pages())
def test_the_commands_and_python_blocks_of_a_page_run(page, fmu_dir, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    for folder in ("scenarios", "examples"):
        shutil.copytree(ROOT / folder, work / folder)
    (work / "tests").symlink_to(ROOT / "tests")
    (work / "build" / "cfmus").mkdir(parents=True)
    for f in fmu_dir.glob("C*.fmu"):
        shutil.copy(f, work / "build" / "cfmus" / f.name)
    env = {**os.environ, "AUV_FMU_DIR": str(fmu_dir),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ["PATH"]])}
    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    monkeypatch.chdir(work)
    run = PageRun(work, env)
    try:
        for lang, text in blocks(page):
            if lang == "sh":
                for line, expected in commands(text):
                    run.command(line, expected)
            elif lang == "python":
                run.python(text)
    finally:
        run.close()


def test_the_toml_blocks_of_the_pages_are_toml():
    """Scenario and campaign fragments parse (an outline with ``...`` is not
    meant to)."""
    import tomllib

    seen = 0
    for page in PAGES:
        for lang, text in blocks(page):
            if lang == "toml" and "..." not in text:
                tomllib.loads(text)
                seen += 1
    assert seen >= 3
