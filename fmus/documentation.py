"""The ``documentation/index.html`` of each FMU (FMI 2.0 section 2.1, FMI 3.0
section 2.5: the FMU's own documentation), made from its model description
and binaries, for either version.

Written by the build from what it has just made: the completed model
description (ports, parameters, units, capabilities), the binaries inside
the FMU (the C library versions they need, read from their ELF version
references with ``objdump -p``) and the runtime rules of the status shim
(``fmus/shim/runtime.c``).  Nothing in it is written by hand per FMU.
"""
from __future__ import annotations

import html
import re
import subprocess
import tempfile
from pathlib import Path
from typing import Mapping
from xml.etree import ElementTree as ET

#: the mingw-w64 cross compiler that builds the win64 shim
MINGW = "x86_64-w64-mingw32-gcc"
#: what the build prints, and the FMU's documentation says, without it
NO_WIN64 = (f"{MINGW} not found: the FMUs ship no win64 binary (pythonfmu's own DLL does "
            f"not serve the derivative and state calls their model description declares); "
            f"install gcc-mingw-w64-x86-64 (Debian, Ubuntu) to build the status shim for win64")

#: the environment variable that names the interpreter (fmus/shim/runtime.c ENV_VAR)
ENV_VAR = "AUV2SM_PYTHON"
#: where the build records its interpreter (fmus/shim/runtime.c RECORD)
PYTHON_RECORD = "resources/auv2sm-python.txt"
#: the oldest Python the shim accepts (fmus/shim/runtime.c MIN_MAJOR, MIN_MINOR)
MIN_PYTHON = (3, 9)


def _version_key(v: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r"\d+", v))


def library_needs(binary: bytes) -> dict[str, str]:
    """The newest version of each versioned library ``binary`` (an ELF shared
    object) needs, e.g. ``{"GLIBC": "2.34", "GLIBCXX": "3.4.30"}``; {} if
    ``objdump`` cannot read it."""
    out = _objdump(binary, ".so")
    if out is None:
        return {}
    needs: dict[str, str] = {}
    for name, version in re.findall(r"\b(GLIBC|GLIBCXX|CXXABI|GCC)_([0-9][0-9.]*)\b", out):
        if name not in needs or _version_key(version) > _version_key(needs[name]):
            needs[name] = version
    return needs


def _objdump(binary: bytes, suffix: str) -> str | None:
    """What ``objdump -p`` prints of ``binary``; None if it cannot read it."""
    with tempfile.NamedTemporaryFile(suffix=suffix) as f:
        f.write(binary)
        f.flush()
        try:
            return subprocess.run(["objdump", "-p", f.name], capture_output=True, text=True,
                                  check=True).stdout
        except (OSError, subprocess.CalledProcessError):
            return None


def dll_imports(binary: bytes) -> list[str]:
    """The DLLs ``binary`` (a Windows PE DLL) imports, as ``objdump -p`` lists
    them; [] if ``objdump`` cannot read it."""
    out = _objdump(binary, ".dll")
    if out is None:
        return []
    return re.findall(r"DLL Name: (\S+)", out)


#: platforms pythonfmu ships no binary for, so neither does this project
NOT_BUILT = {"darwin64": "macOS x86-64",
             "aarch64": "ARM 64-bit Linux and macOS; FMI 2.0 names no platform for them"}
#: ... by their FMI 3.0 names (FMI 3.0 section 2.5.1.1)
NOT_BUILT3 = {"x86_64-darwin": "macOS x86-64", "aarch64-linux": "ARM 64-bit Linux",
              "aarch64-darwin": "ARM 64-bit macOS"}
#: the folders of the binaries this project builds, in FMI 2.0 and in FMI 3.0
FOLDERS = {"2": ("linux64", "win64"), "3": ("x86_64-linux", "x86_64-windows")}


def _cell(text: str | None) -> str:
    return f"<td>{html.escape(text or '')}</td>"


def _variables_table(root: ET.Element) -> str:
    """The variables of an FMI 2.0 description (ScalarVariable, its type a
    child) or of an FMI 3.0 one (the type the element, an array's sizes its
    Dimension children: ``Float64[6]``, ``Float64[6,6]``)."""
    rows = []
    for sv in root.find("ModelVariables"):
        if sv.tag == "ScalarVariable":
            typed, kind = next(iter(sv)), next(iter(sv)).tag
        else:
            sizes = [d.get("start", "?") for d in sv.findall("Dimension")]
            typed, kind = sv, sv.tag + (f"[{','.join(sizes)}]" if sizes else "")
        rows.append("<tr>" + "".join([
            _cell(sv.get("name")), _cell(sv.get("causality", "local")),
            _cell(sv.get("variability", "continuous")), _cell(kind),
            _cell(typed.get("unit")), _cell(typed.get("start")),
            _cell(typed.get("min")), _cell(typed.get("max")), _cell(sv.get("description")),
        ]) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in ("name", "causality", "variability", "type",
                                              "unit", "start", "min", "max", "description"))
    return f"<table>\n<tr>{head}</tr>\n" + "\n".join(rows) + "\n</table>"


def index_html(model_description: bytes, binaries: Mapping[str, bytes],
               runtime: str | None = None) -> str:
    """The page for the FMU with ``model_description`` and ``binaries``
    (member name -> bytes); ``runtime`` is the record of the Python runtime
    a standalone FMU carries (:func:`fmus.standalone.record`)."""
    root = ET.fromstring(model_description)
    cs = root.find("CoSimulation")
    fmi = root.get("fmiVersion", "2")[:1]
    token = root.get("instantiationToken" if fmi == "3" else "guid", "")
    lin, win = FOLDERS.get(fmi, FOLDERS["2"])
    inst = "<code>fmi2Instantiate</code>"
    if fmi == "3":
        inst = "<code>fmi3InstantiateCoSimulation</code>" + (
            " or <code>fmi3InstantiateModelExchange</code>"
            if root.find("ModelExchange") is not None else "")
    interfaces = ("co-simulation and model-exchange" if root.find("ModelExchange") is not None
                  else "co-simulation")
    name = root.get("modelName", "")
    ident = cs.get("modelIdentifier", name)
    desc = root.get("description") or ""
    esc = html.escape
    platforms = sorted({m.split("/")[1] for m in binaries})
    needs: dict[str, str] = {}
    for data in (d for m, d in binaries.items() if m.startswith(f"binaries/{lin}/")):
        for lib, version in library_needs(data).items():
            if lib not in needs or _version_key(version) > _version_key(needs[lib]):
                needs[lib] = version
    libc = ", ".join(f"{lib} {v}" for lib, v in sorted(needs.items())) or "not measured"
    caps = "".join(f"<li><code>{esc(k)} = {esc(v)}</code></li>"
                   for k, v in sorted(cs.attrib.items()))
    experiment = root.find("DefaultExperiment")
    default = ", ".join(f"{k} = {v}" for k, v in experiment.attrib.items()) \
        if experiment is not None else "none"
    inner_name = {lin: f"{ident}.pythonfmu.so", win: f"{ident}.pythonfmu.dll"}
    shimmed = {p for p in platforms if f"binaries/{p}/{inner_name.get(p, '')}" in binaries}
    described = {lin: "Linux x86-64", win: "Windows x86-64, cross-compiled with "
                 "mingw-w64"}
    others = [p for p in platforms if p not in shimmed]
    other_note = (f"<p>The {', '.join(others)} binary is pythonfmu's own, without this "
                  f"project's status shim: it does not check the call sequence, serve the "
                  f"derivative calls, or find a Python runtime by itself.</p>"
                  if others else "")
    missing = [f"<li><b>{win}</b> (Windows x86-64): {esc(NO_WIN64)}.</li>"] \
        if win not in platforms else []
    missing += [f"<li><b>{esc(p)}</b> ({esc(d)}): pythonfmu has no binary for it, so this "
                f"FMU has none.</li>"
                for p, d in (NOT_BUILT3 if fmi == "3" else NOT_BUILT).items()]
    windows = ""
    if win in shimmed:
        shim_dlls = dll_imports(binaries[f"binaries/{win}/{ident}.dll"])
        inner_dlls = dll_imports(binaries[f"binaries/{win}/{ident}.pythonfmu.dll"])
        windows = f"""
<h2>On Windows</h2>
<p>The {win} binary is the same status shim, cross-compiled with mingw-w64, in front of
pythonfmu's DLL <code>binaries/{win}/{esc(ident)}.pythonfmu.dll</code>. The shim imports
{esc(", ".join(shim_dlls) or "not measured")}; pythonfmu's DLL imports
{esc(", ".join(inner_dlls) or "not measured")}: the Microsoft Visual C++ 2015-2022
runtime and CPython's <code>python3.dll</code>, which it links itself (no libpython to
load, no home to set: CPython finds its standard library next to its DLL). In a Python
host the host's <code>python3.dll</code> serves. Otherwise, at the first
{inst}, the shim loads the <code>python3.dll</code> next to the
interpreter named by <code>{ENV_VAR}</code> if set (e.g.
<code>{ENV_VAR}=C:\\Python312\\python.exe</code>; for a virtual environment, the home in
its <code>pyvenv.cfg</code>: that base installation's packages are used, so install numpy
there or put the environment's <code>Lib\\site-packages</code> on <code>PYTHONPATH</code>),
else the one on the <code>PATH</code>; if none loads,
{inst} returns NULL and logs what it tried and what to install. It
does not run the interpreter to check its version and numpy as on Linux: use a 64-bit
CPython 3.9 or newer with numpy 1.26 or newer installed. The shim was tested under wine
with a stand-in of pythonfmu's DLL (<code>tests/test_win64_shim.py</code>), not with a real
Windows Python.</p>
"""
    py = f"{MIN_PYTHON[0]}.{MIN_PYTHON[1]}"
    carried = dict(line.split(" ", 1) for line in (runtime or "").splitlines() if " " in line)
    standalone = (f"<p><b>This FMU carries its own Python runtime</b> (CPython "
                  f"{esc(carried.get('version', ''))}, its standard library, numpy, numba and "
                  f"llvmlite, under <code>resources/python/</code>): in a host without Python "
                  f"it loads that one before looking for any other, so it runs on a Linux "
                  f"x86-64 machine where no Python is installed. A Python host runs it in its "
                  f"own interpreter, which then needs numpy.</p>" if runtime else "")
    arrays = (f"""
<p>This is the FMI 3.0 version of <code>{esc(ident)}.fmu</code>: the same model and the
same binaries, behind an FMI 3.0 front that checks each call against the FMI 3.0 state
machine. A vector or matrix port is one Float64 array (its sizes in the table below,
matrices row-major); its value reference is that of its first element, and a call on it
passes all its values (<code>nValues</code>). Event Mode in co-simulation, clocks and
Configuration Mode are refused with <code>fmi3Error</code> and a logged message.</p>"""
              if fmi == "3" else "")
    return f"""<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{esc(name)}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 6px;text-align:left}}
code,pre{{background:#f4f4f4}}</style></head>
<body>
<h1>{esc(name)}</h1>
<p>{esc(desc)}</p>
<p>FMI {esc(root.get("fmiVersion", ""))} {interfaces} FMU, model identifier
<code>{esc(ident)}</code>, version {esc(root.get("version", ""))}, {
    "instantiation token" if fmi == "3" else "GUID"}
<code>{esc(token)}</code>. Made with pythonfmu by the
<code>auv-2sm-cosim</code> project (<code>auv-cosim build-fmus</code>); the model's
Python code is inside it, under <code>resources/</code>.</p>{arrays}

<h2>What it needs from a host</h2>
<ul>
<li><b>Platforms:</b> {esc(", ".join(
        p + (f" ({described[p]}, this project's status shim in front of pythonfmu's binary)"
             if p in shimmed else "") for p in platforms) or "none")}.</li>
<li><b>Not shipped:</b><ul>{"".join(missing)}</ul></li>
<li><b>C library</b> (the newest symbol versions the {lin} binaries need, measured on
them): {esc(libc)}; that is glibc {esc(needs.get("GLIBC", "?"))} or newer and a
libstdc++ with GLIBCXX {esc(needs.get("GLIBCXX", "?"))} or newer.</li>
<li><b>Python:</b> CPython {py} or newer (not a free-threaded build) with
<code>numpy</code> 1.26 or newer
(<code>resources/requirements.txt</code>), and <code>numba</code> for speed (without it the
model runs uncompiled, with the same results, more slowly). In a host that is not written
in Python the interpreter must have a shared libpython (most distribution, pyenv and conda
builds do; one built without <code>--enable-shared</code> cannot serve).</li>
</ul>

<h2>How it finds Python (Linux; Windows below)</h2>
{standalone}
<p>In a Python host (FMPy, libcosimpy, a Python master) the FMU uses the host's
interpreter: nothing to set. In any other host (fmusim, the FMU Compliance Checker,
OMSimulator, Simulink, Dymola, a C program) the binary looks, at the first
{inst}, for an interpreter, in this order:</p>
<ol>
<li>the one named by the environment variable <code>{ENV_VAR}</code>, if set (and then no
other), e.g. <code>{ENV_VAR}=/usr/bin/python3</code> or the <code>bin/python</code> of a
virtual environment;</li>
<li>the interpreter the FMU was built with, if it is still there (its path is in
<code>{PYTHON_RECORD}</code>);</li>
<li><code>python3</code> on the <code>PATH</code>.</li>
</ol>
<p>It runs each once to check its version and that numpy imports, loads its libpython
and starts it with that interpreter's home and module paths (the host's environment is
left as it was). If none fits, {inst} returns NULL and logs, through
the host's logger, every interpreter it tried, why each did not fit and what to install or
set. A host started with the environment that <code>python -m fmus.hostenv</code> prints
(<code>LD_PRELOAD</code>, <code>PYTHONHOME</code>, <code>PYTHONPATH</code>) also works: the
FMU then uses the preloaded libpython.</p>
<p>The first instance in a new environment may take some seconds while numba compiles the
model's kernels into <code>~/.cache/auv2sm-fmus/</code> (<code>$XDG_CACHE_HOME</code> if
set); later ones start from that cache.</p>
{other_note}{windows}
<h2>Capabilities</h2>
<ul>{caps}</ul>
<p>Default experiment: {esc(default)}.</p>

<h2>Variables</h2>
{_variables_table(root)}
</body>
</html>
"""
