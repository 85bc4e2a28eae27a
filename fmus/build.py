"""Build the project's FMUs (:data:`fmus.FMUS`): ``python -m fmus.build [--out DIR]``.

For each slave module pythonfmu's builder makes the ``.fmu`` (bundling the
``plant`` and ``controller`` packages, the slave support code of this
package and a ``requirements.txt`` under ``resources/``); then the
``modelDescription.xml`` inside is completed with what pythonfmu does not
write (docs/design.md section 7): ``UnitDefinitions`` and ``unit=`` on every
physical variable, exact start values, ``ModelStructure`` with the
dependencies of every output and the ``InitialUnknowns``, and a
``DefaultExperiment`` (0-20 s, step 2e-4 s, the paper's ``Ts``).  On Linux
the status shim (``fmus/shim/*.c``, compiled with ``gcc`` with the layout
header :func:`fmus.fastpath.c_header` writes) is put in front of
pythonfmu's binary: refused calls return ``fmi2Error``, and a host without
Python gets one loaded (``fmus/shim/runtime.c``; the interpreter of this
build is recorded in ``resources/auv2sm-python.txt`` as one it may use).
The same shim is cross-compiled for win64 with mingw-w64
(``x86_64-w64-mingw32-gcc``, Debian's ``gcc-mingw-w64-x86-64``) and put in
front of pythonfmu's DLL (``binaries/win64/<id>.pythonfmu.dll``); without
that compiler the FMUs ship no win64 binary (pythonfmu's own DLL does not
serve the derivative calls and the state calls the model description
declares) and the build says so.
Each FMU carries its kernels compiled for the portable CPU target
(``resources/auv2sm-kernels/``, ``fmus/kernels.py``): a new host loads them
instead of compiling on first use.

Builders into one folder take turns on a lock there; each FMU is written to
a file of its own, checked (:func:`fmu_problems`: the zip, unique members,
the binaries, the model description, the hash of its sources recorded in
``resources/``) and only then moved over the old one.  A folder's
:class:`CrcRecord` (``.checked.json``) remembers which files passed the one
costly part of the check, the CRC of every member, so that a run reads them
again only when the file changed.
"""
from __future__ import annotations

import argparse
import fcntl
import hashlib
import json
import os
import secrets
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import zipfile
from collections import Counter
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

import fmpy
import pythonfmu
from pythonfmu import FmuBuilder

from fmus import FMUS
from fmus import fmi3
from fmus._runtime import PACKAGES
from fmus.kernels import FOLDER as KERNELS
from fmus.kernels import compile_kernels, say_done, slave_instance, toolchain

from .location import default_fmu_dir

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: SI base-unit exponents of every unit the slaves use
UNITS = {
    "1": {},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "kg": {"kg": 1},
    "kg.m": {"kg": 1, "m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "N.m/s": {"kg": 1, "m": 2, "s": -3},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.s2/m2": {"kg": 1, "m": -1},
    "N.m.s2/rad2": {"kg": 1, "m": 2, "rad": -2},
}

DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "20.0", "stepSize": "0.0002"}
#: order of the children of fmiModelDescription in the FMI 2.0 schema
SCHEMA_ORDER = ["ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions",
                "LogCategories", "DefaultExperiment", "VendorAnnotations", "ModelVariables",
                "ModelStructure"]
REQUIREMENTS = "numpy>=1.26\nnumba>=0.59  # optional: the kernels also run uncompiled\n"

#: the member of every FMU that records its :func:`sources_digests` entry
SOURCES_MEMBER = "resources/auv2sm-sources.sha256"
#: builders into one folder take turns on this file's lock
LOCK_NAME = ".build.lock"
#: an FMU being written is ``<out>/.building-<name>-<pid>-<random>.fmu``
PART_PREFIX = ".building-"


def complete_model_description(xml: bytes, slave) -> bytes:
    """Add units, exact start values, limits, dependencies, InitialUnknowns,
    the default experiment and the model version to pythonfmu's
    ``modelDescription.xml``; replace its random GUID by one derived from
    the sources (the same sources give the same GUID) and drop its
    generation time (a rebuild of unchanged code gives the same description)."""
    import hashlib
    import uuid
    from importlib.metadata import version

    root = ET.fromstring(xml)
    root.set("version", version("auv-2sm-cosim"))
    root.attrib.pop("generationDateAndTime", None)
    for el in root.iter():  # drop pythonfmu's pretty-printing before printing again
        if el.text is not None and not el.text.strip():
            el.text = None
        if el.tail is not None and not el.tail.strip():
            el.tail = None
    for tag in ("ModelExchange", "UnitDefinitions", "DefaultExperiment", "ModelStructure"):
        for old in root.findall(tag):
            root.remove(old)
    used = sorted(set(slave.units.values()))
    unknown = [u for u in used if u not in UNITS]
    if unknown:
        raise ValueError(f"{slave.modelName}: units {unknown} have no entry in fmus.build.UNITS")
    unit_defs = ET.Element("UnitDefinitions")
    for u in used:
        ET.SubElement(ET.SubElement(unit_defs, "Unit", name=u), "BaseUnit",
                      {k: str(e) for k, e in UNITS[u].items()})
    index: dict[str, int] = {}
    inputs, parameters, outputs = [], [], []
    for i, sv in enumerate(root.find("ModelVariables").findall("ScalarVariable"), start=1):
        name = sv.get("name")
        index[name] = i
        real = sv.find("Real")
        if real is not None:
            if name in slave.units:
                real.set("unit", slave.units[name])
            if real.get("start") is not None:
                real.set("start", repr(float(slave.v[int(sv.get("valueReference"))])))
        typed = real if real is not None else sv.find("Integer")
        if typed is not None and name in slave.limits:
            for attr, limit in zip(("min", "max"), slave.limits[name]):
                if limit is not None:
                    typed.set(attr, repr(limit))
        causality = sv.get("causality")
        {"input": inputs, "parameter": parameters, "output": outputs}.get(causality, []).append(sv)
    derivatives = []
    for sv in root.find("ModelVariables").findall("ScalarVariable"):
        name = sv.get("name")
        if name in slave.derivative_of:  # model exchange: der(x) and the state x
            sv.find("Real").set("derivative", str(index[slave.derivative_of[name]]))
            derivatives.append(sv)
        elif name in slave.nominals:
            sv.find("Real").set("nominal", repr(slave.nominals[name]))
    structure = ET.Element("ModelStructure")
    outs = ET.SubElement(structure, "Outputs")
    ders = ET.SubElement(structure, "Derivatives") if derivatives else None
    initial: list[tuple[int, list[int]]] = []
    for sv in outputs + derivatives:
        name = sv.get("name")
        deps = sorted(index[d] for d in slave.depends_on.get(name, []))
        ET.SubElement(outs if sv in outputs else ders, "Unknown", index=str(index[name]),
                      dependencies=" ".join(map(str, deps)))
        if sv.get("initial") in ("calculated", "approx") or sv in derivatives:
            initial.append((index[name], sorted(set(deps) |
                                                {index[p.get("name")] for p in parameters})))
    if initial:
        unknowns = ET.SubElement(structure, "InitialUnknowns")
        for i, deps in sorted(initial):
            ET.SubElement(unknowns, "Unknown", index=str(i), dependencies=" ".join(map(str, deps)))
    cs = root.find("CoSimulation")
    if derivatives:  # one binary serves both interfaces (fmus/shim/me.c)
        root.set("numberOfEventIndicators", "0")
        me = ET.Element("ModelExchange", {k: cs.get(k) for k in (
            "modelIdentifier", "needsExecutionTool", "canNotUseMemoryManagementFunctions",
            "canGetAndSetFMUstate", "canSerializeFMUstate") if cs.get(k) is not None})
        me.set("completedIntegratorStepNotNeeded", "true")
        root.append(me)
    if slave.INPUT_DERIVATIVES:
        cs.set("canInterpolateInputs", "true")
    if slave.OUTPUT_DERIVATIVES:
        cs.set("maxOutputDerivativeOrder", str(slave.OUTPUT_DERIVATIVES))
    root.append(unit_defs)
    root.append(ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))
    root.append(structure)
    children = sorted(root, key=lambda e: SCHEMA_ORDER.index(e.tag))
    root[:] = children
    # the GUID: a hash of this description and of every source the FMU runs
    digest = hashlib.sha256()
    root.set("guid", "")
    digest.update(ET.tostring(root, encoding="UTF-8"))
    module = HERE / f"{type(slave).__module__.rsplit('.', 1)[-1]}.py"
    sources = [module, *shim_sources()]
    sources += [HERE / n for n in ("__init__.py", "_runtime.py", "slave.py", "fastpath.py")]
    sources += sorted(f for pkg in PACKAGES for f in (ROOT / pkg).glob("*.py"))
    for f in sources:
        digest.update(f"{f.relative_to(ROOT)}\n".encode())
        digest.update(f.read_bytes())
    root.set("guid", str(uuid.UUID(bytes=digest.digest()[:16], version=5)))
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(encoding="UTF-8")


def shim_sources() -> list[Path]:
    """The status shim's sources (``fmus/shim/``: its C files and header)."""
    return sorted((HERE / "shim").glob("*.[ch]"))


from .documentation import MINGW, NO_WIN64  # noqa: E402 - the page says what the build prints


def win64_compiler() -> str | None:
    """The path of the mingw-w64 compiler for the win64 shim; None if absent."""
    return shutil.which(MINGW)


def compile_shim(dest: Path, win64: bool = False) -> None:
    """Compile the status shim to ``dest`` (gcc, or with ``win64`` mingw-w64's
    :data:`MINGW` for a Windows DLL; FMI 2.0 headers from fmpy, the layout it
    shares with Python generated into a folder beside ``dest``)."""
    from fmus.fastpath import c_header

    headers = Path(fmpy.__file__).parent / "c-code"
    generated = dest.parent / "shim-include"
    generated.mkdir(exist_ok=True)
    (generated / "fast_layout.h").write_text(c_header())
    sources = [str(f) for f in shim_sources() if f.suffix == ".c"]
    if win64:  # static libgcc: the DLL needs only KERNEL32 and msvcrt
        compiler = MINGW
        cmd = [MINGW, "-shared", "-O2", "-s", "-static-libgcc", "-Wall", "-Werror",
               f"-I{generated}", f"-I{headers}", "-o", str(dest), *sources, "-lm"]
        install = "install gcc-mingw-w64-x86-64"
    else:
        compiler = "gcc"
        # -Bsymbolic: the FMI 3.0 front calls this binary's own FMI 2.0 functions,
        # never those of pythonfmu's binary or another FMU loaded before it
        cmd = ["gcc", "-shared", "-fPIC", "-Wl,-Bsymbolic", "-O2", "-Wall", "-Werror", "-pthread",
               f"-I{generated}",
               f"-I{headers}", "-o", str(dest), *sources, "-ldl", "-lm"]
        install = "install gcc, e.g. apt-get install gcc"
    try:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    except FileNotFoundError:
        raise SystemExit(f"fmus.build: {compiler} not found; it compiles the FMUs' status shim "
                         f"({install})") from None
    except subprocess.CalledProcessError as exc:
        raise SystemExit(f"fmus.build: compiling the status shim with {compiler} failed:\n"
                         f"{exc.stderr}") from None


def rewrite_fmu(fmu: Path, slave, shim: Path | None, digest: str | None = None,
                standalone: bool = False, win64_shim: Path | None = None) -> None:
    """Replace the model description (and, with ``shim``, the Linux binary) in
    ``fmu``, put ``win64_shim`` in front of pythonfmu's DLL (without it the
    win64 binaries are left out: pythonfmu's DLL alone does not serve what the
    model description declares), record ``digest`` (:func:`sources_digests`)
    and this build's interpreter in it, write its ``documentation/index.html``
    and, if ``standalone``, add this interpreter's runtime
    (:mod:`fmus.standalone`)."""
    from fmus import standalone as runtime
    from fmus.documentation import PYTHON_RECORD, index_html

    ident = slave.modelName
    linux = f"binaries/linux64/{ident}.so"
    windows = f"binaries/win64/{ident}.dll"
    tmp = part_path(fmu.parent, ident)
    description, binaries = b"", {}
    try:
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "x", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                data = src.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = description = complete_model_description(data, slave)
                elif item.filename == linux and shim is not None:
                    inner = f"binaries/linux64/{ident}.pythonfmu.so"
                    dst.writestr(inner, data)
                    binaries[inner] = data
                    data = shim.read_bytes()
                elif item.filename.startswith("binaries/win64/"):
                    if win64_shim is None:
                        continue
                    if item.filename == windows:
                        inner = f"binaries/win64/{ident}.pythonfmu.dll"
                        dst.writestr(inner, data)
                        binaries[inner] = data
                        data = win64_shim.read_bytes()
                if item.filename.startswith("binaries/") and not item.filename.endswith("/"):
                    binaries[item.filename] = data
                if not item.filename.startswith("documentation/"):
                    dst.writestr(item.filename, data)
            if digest is not None:
                dst.writestr(SOURCES_MEMBER, digest + "\n")
            dst.writestr(PYTHON_RECORD, sys.executable + "\n")
            if standalone:
                for path, member in runtime.runtime_members():
                    dst.write(path, member)
                dst.writestr(runtime.RECORD, runtime.record())
            dst.writestr("documentation/index.html",
                         index_html(description, binaries, runtime.record() if standalone
                                    else None))
        tmp.replace(fmu)
    finally:
        tmp.unlink(missing_ok=True)


def part_path(folder: Path, name: str) -> Path:
    """A fresh name in ``folder`` for an FMU ``name`` being written."""
    return folder / f"{PART_PREFIX}{name}-{os.getpid()}-{secrets.token_hex(6)}.fmu"


def _hash_files(h, files: Sequence[Path]) -> None:
    for f in files:
        for part in (f.relative_to(ROOT).as_posix().encode(), f.read_bytes()):
            h.update(len(part).to_bytes(8, "little") + part)


def sources_digests(names: Sequence[str] = tuple(FMUS),
                    standalone: bool = False) -> dict[str, str]:
    """SHA-256 of what each FMU of ``names`` is made of: the files it bundles
    (``numerics/``, ``plant/``, ``controller/``, the slave support, its slave module), this
    build script and the shim's sources, pythonfmu's version, the
    requirements, what the shipped kernels are compiled with
    (:func:`fmus.kernels.toolchain`) and (``standalone``) the runtime it
    carries, by the interpreter's path and version; an FMU recording another
    digest is out of date."""
    common = sorted(f for pkg in PACKAGES for f in (ROOT / pkg).rglob("*")
                    if f.is_file() and "__pycache__" not in f.parts)
    common += [HERE / n for n in ("__init__.py", "_runtime.py", "slave.py", "fastpath.py", "build.py",
                                  "kernels.py", "kernel_runtime.c")]
    common += [HERE / n for n in ("documentation.py", "standalone.py", "fmi3.py")]
    common += shim_sources()
    h = hashlib.sha256(
        f"pythonfmu {pythonfmu.__version__}\n{sys.platform}\n{REQUIREMENTS}\n"
        f"{toolchain()}\n".encode())
    if standalone:
        h.update(f"standalone {sys.executable} {sys.version}\n".encode())
    _hash_files(h, common)
    digests = {}
    for name in names:
        own = h.copy()
        _hash_files(own, [HERE / f"{FMUS[name]}.py"])
        digests[name] = own.hexdigest()
    return digests


def expected_binaries(name: str) -> list[str]:
    """The binaries a build of ``name`` on this platform puts in the FMU
    (on Linux the shim as ``<id>.so`` in front of pythonfmu's ``<id>.pythonfmu.so``;
    with mingw-w64, the win64 shim as ``<id>.dll`` in front of ``<id>.pythonfmu.dll``);
    for the FMI 3.0 version (:func:`fmus.fmi3.fmi3_name`) in FMI 3.0's platform folders."""
    model = fmi3.model_of(name)
    linux, windows = ("linux64", "win64") if model == name else tuple(fmi3.PLATFORMS.values())
    found = []
    if sys.platform.startswith("linux"):
        found += [f"binaries/{linux}/{model}.so", f"binaries/{linux}/{model}.pythonfmu.so"]
    if win64_compiler():
        found += [f"binaries/{windows}/{model}.dll", f"binaries/{windows}/{model}.pythonfmu.dll"]
    return found


#: a folder's record of the FMUs whose members passed their CRC check
CHECKED_NAME = ".checked.json"


def file_identity(st: os.stat_result) -> list[int]:
    """What changes whenever a file's bytes do: its device, inode, size,
    modification and status-change times (ns).  A rewrite in place changes
    the status-change time, which no program can set back."""
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


class CrcRecord:
    """Which FMUs of ``folder`` passed the CRC check of every member (the one
    part of :func:`fmu_problems` that reads the whole file), by the
    :func:`file_identity` of the file that was read.  Kept in
    ``folder/.checked.json``, written to a file of its own and renamed over
    it, so a reader sees a whole record or the old one; a record that is
    missing, unreadable or cannot be written only costs a full check."""

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder) / CHECKED_NAME
        self.changed = False
        try:
            entries = json.loads(self.path.read_text())
        except (OSError, ValueError):
            entries = {}
        self.entries: dict[str, list[int]] = (
            {k: v for k, v in entries.items() if isinstance(v, list)}
            if isinstance(entries, dict) else {})

    def whole(self, name: str, st: os.stat_result) -> bool:
        """Whether the file ``name`` was found whole as it is now (``st``)."""
        return self.entries.get(name) == file_identity(st)

    def note(self, name: str, st: os.stat_result, whole: bool) -> None:
        """Remember (``whole``) or forget that the file ``name`` as ``st`` passed."""
        entry = file_identity(st) if whole else None
        if self.entries.get(name) != entry:
            self.changed = True
            if entry is None:
                del self.entries[name]
            else:
                self.entries[name] = entry

    def save(self) -> None:
        """Write the record if it changed (silently not, where the folder
        cannot be written: the next run checks in full)."""
        if not self.changed:
            return
        part = part_path(self.path.parent, "checked").with_suffix(".json")
        try:
            part.write_text(json.dumps(self.entries, sort_keys=True) + "\n")
            os.replace(part, self.path)
            self.changed = False
        except OSError:
            part.unlink(missing_ok=True)


def fmu_problems(fmu: Path, name: str, digest: str | None = None,
                 record: CrcRecord | None = None) -> list[str]:
    """What is wrong with ``fmu`` as the built FMU ``name`` ([] if nothing):
    not a regular file, not a zip, a member twice, a bad CRC, a missing
    binary, a model description that does not parse or names another model,
    or (given ``digest``) built from other sources.  With ``record``, the
    CRCs are checked only when ``record`` has no note of this very file
    passing them (and the outcome is noted); the rest is checked each time."""
    try:
        st = os.stat(fmu)
    except FileNotFoundError:
        return ["missing"]
    if not stat.S_ISREG(st.st_mode):
        return ["not a regular file"]
    try:
        with open(fmu, "rb") as fh, zipfile.ZipFile(fh) as zf:
            st = os.fstat(fh.fileno())  # the file read, even if replaced since the stat
            names = zf.namelist()
            twice = sorted(n for n, k in Counter(names).items() if k > 1)
            if twice:
                return [f"member {n!r} occurs twice" for n in twice]
            if record is None or not record.whole(fmu.name, st):
                bad = zf.testzip()
                if record is not None:
                    record.note(fmu.name, st, bad is None)
                if bad is not None:
                    return [f"member {bad!r} fails its CRC check"]
            problems = [f"member {m!r} is missing"
                        for m in ["modelDescription.xml", *expected_binaries(name)]
                        if m not in names]
            if SOURCES_MEMBER not in names:
                problems.append(f"no record of the sources it was built from ({SOURCES_MEMBER})")
            if problems:
                return problems
            root = ET.fromstring(zf.read("modelDescription.xml"))
            cs = root.find("CoSimulation")
            ident = cs.get("modelIdentifier") if cs is not None else None
            version = "3.0" if fmi3.model_of(name) != name else "2.0"
            if ident != fmi3.model_of(name) or root.get("fmiVersion") != version:
                return [f"its model description is of {ident!r} (FMI {root.get('fmiVersion')})"
                        f", not of {fmi3.model_of(name)!r} (FMI {version})"]
            if digest is not None and zf.read(SOURCES_MEMBER).decode().strip() != digest:
                return ["built from other sources than the current ones"]
    except (zipfile.BadZipFile, ET.ParseError, OSError, EOFError, ValueError) as exc:
        if record is not None:
            record.note(fmu.name, st, False)
        return [f"unreadable ({type(exc).__name__}: {exc})"]
    return []


@contextmanager
def build_lock(out: Path) -> Iterator[None]:
    """Hold the lock of the build folder ``out`` (waiting for another builder)."""
    lock = out / LOCK_NAME
    with open(lock, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"fmus.build: waiting for the build in progress in {out} (lock {lock})...",
                  file=sys.stderr, flush=True)
            fcntl.flock(fh, fcntl.LOCK_EX)
        yield


def stage_support(tmp: Path) -> list[Path]:
    """The project files every FMU bundles: ``numerics/``, ``plant/``,
    ``controller/``, the slave support of this package and ``requirements.txt``."""
    support = tmp / "fmus"
    support.mkdir()
    for name in ("__init__.py", "_runtime.py", "slave.py", "fastpath.py"):
        shutil.copy2(HERE / name, support / name)
    req = tmp / "requirements.txt"
    req.write_text(REQUIREMENTS)
    return [*(ROOT / pkg for pkg in PACKAGES), support, req]


def build(out: Path | None = None, names: Sequence[str] = tuple(FMUS),
          force: bool = False, standalone: bool = False) -> list[Path]:
    """Build the FMUs ``names`` into ``out`` (default
    :func:`fmus.location.default_fmu_dir`); returns their paths.

    Builders into one folder take turns (a lock in ``out``); an FMU that
    passes :func:`fmu_problems` with the current :func:`sources_digests` is
    kept unless ``force``.  ``standalone`` FMUs carry this interpreter's
    runtime (:mod:`fmus.standalone`).  Each FMU is written to a file of its own and
    checked before it replaces the old one in one step, so a reader sees
    either the old FMU or the new one, whole."""
    out = Path(out) if out is not None else default_fmu_dir()
    out.mkdir(parents=True, exist_ok=True)
    with build_lock(out):
        for part in out.glob(f"{PART_PREFIX}*"):  # left by a builder that was killed
            part.unlink(missing_ok=True)
        digests = sources_digests(names, standalone)
        todo = [n for n in names if force or any(
            fmu_problems(out / f"{v}.fmu", v, digests[n]) for v in (n, fmi3.fmi3_name(n)))]
        if todo:
            _build_into(out, todo, digests, standalone)
    return [out / f"{name}.fmu" for name in names]


def _build_into(out: Path, names: Sequence[str], digests: dict[str, str],
                standalone: bool = False) -> None:
    with tempfile.TemporaryDirectory(prefix="auv2sm_build_") as tmpdir:
        tmp = Path(tmpdir)
        project = stage_support(tmp)
        # resources/auv2sm-kernels (fmus/kernels.py): of every FMU, whichever are built
        kernels = compile_kernels(tmp / KERNELS, list(FMUS.values()))
        if kernels is not None:
            project.append(kernels)
        shim = win64_shim = None
        if sys.platform.startswith("linux"):
            shim = tmp / "shim.so"
            compile_shim(shim)
        if win64_compiler():
            (tmp / "win64").mkdir()
            win64_shim = tmp / "win64" / "shim.dll"
            compile_shim(win64_shim, win64=True)
        else:
            print(f"fmus.build: {NO_WIN64}", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        for i, name in enumerate(names, 1):
            _build_one(out, name, project, shim, digests[name], standalone, win64_shim)
            if len(names) > 1:  # what is done and what is left
                say_done(f"fmus.build: {name}.fmu built", i, len(names), t0)


def _build_one(out: Path, name: str, project: list[Path], shim: Path | None, digest: str,
               standalone: bool, win64_shim: Path | None) -> None:
    """Build ``name`` and its FMI 3.0 version (:mod:`fmus.fmi3`), check them,
    and put them in place of ``out/<name>.fmu`` and ``out/<name>-fmi3.fmu``."""
    module = FMUS[name]
    part = part_path(out, name)
    name3 = fmi3.fmi3_name(name)
    part3 = part_path(out, name3)
    try:
        FmuBuilder.build_FMU(HERE / f"{module}.py", dest=part, project_files=project,
                             canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        slave = slave_instance(module)
        rewrite_fmu(part, slave, shim, digest, standalone, win64_shim)
        fmi3.write_fmu(part, slave, part3)
        for built, called in ((part, name), (part3, name3)):
            problems = fmu_problems(built, called, digest)
            if problems:
                raise SystemExit(f"fmus.build: the {called}.fmu just built is broken "
                                 f"({'; '.join(problems)}); {out / (called + '.fmu')} was "
                                 f"left as it was")
        os.replace(part3, out / f"{name3}.fmu")
        os.replace(part, out / f"{name}.fmu")
    finally:
        part.unlink(missing_ok=True)
        part3.unlink(missing_ok=True)


def build_parser(prog: str = "auv-cosim build-fmus") -> argparse.ArgumentParser:
    """The command line of :func:`main`; ``prog`` is how the help names it."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Build the AUVPlant, Actuator, SMController, Trajectory and Disturbance "
                    "FMUs (pythonfmu), each as FMI 2.0 co-simulation (NAME.fmu) and as FMI 3.0 "
                    "co-simulation (NAME-fmi3.fmu), AUVPlant and Actuator in both versions as "
                    "model exchange too, and check each with fmpy.validation.validate_fmu.")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: $AUV_FMU_DIR, else build/fmus of the "
                        "checkout, else ~/.cache/auv2sm/fmus for an installed package)")
    parser.add_argument("--only", nargs="+", choices=list(FMUS), default=list(FMUS),
                        metavar="NAME", help=f"build only these ({', '.join(FMUS)})")
    parser.add_argument("--force", action="store_true",
                        help="rebuild even the FMUs that are whole and built from the current "
                             "sources (by default those are kept)")
    parser.add_argument("--standalone", action="store_true",
                        help="FMUs that carry this Python's runtime (libpython, the standard "
                             "library, numpy, numba, llvmlite: about 100 MB each) and run on a "
                             "Linux x86-64 machine without Python (Linux only)")
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "auv-cosim build-fmus") -> int:
    args = build_parser(prog).parse_args(argv)
    from fmpy.validation import validate_fmu

    failed = 0
    if args.standalone and not sys.platform.startswith("linux"):
        print("fmus.build: --standalone builds Linux x86-64 FMUs; build them on Linux",
              file=sys.stderr)
        return 2
    built = build(args.out, args.only, force=args.force, standalone=args.standalone)
    for fmu in [f for p in built for f in (p, p.with_name(f"{fmi3.fmi3_name(p.stem)}.fmu"))]:
        problems = validate_fmu(str(fmu))
        failed += bool(problems)
        print(f"{fmu}: {'valid' if not problems else 'INVALID'}")
        for p in problems:
            print(f"  {p}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(prog="python -m fmus.build"))
