"""Build the plain-C FMUs the tests use: ``python tests/cfmus/cbuild.py [--out DIR]``.

They stand in for third-party FMUs (C, no Python inside), so that the tests
can show the co-simulation master running components that pythonfmu did not
build.  Two are the actuator of docs/design.md eq. (18), ``tau_dot = H tau + cmd``:

``CActuator.fmu``
    FMI 2.0, Co-Simulation (exact step for ``cmd`` held) and Model Exchange
    (states ``tau[1..6]``), from ``actuator_fmi2.c``.
``CActuator3.fmu``
    FMI 3.0, the same two interfaces, from ``actuator_fmi3.c``.

Both share the model code in ``actuator_model.h`` and the variable names and
value references (``tau[i]`` 1..6, ``der(tau[i])`` 7..12, ``cmd[i]``
13..18, ``H[i]`` 19..24).

``CGain.fmu``
    FMI 2.0 Co-Simulation, ``y = k u + c`` with direct feedthrough, from
    ``gain_fmi2.c``: two of them in a ring make an algebraic loop.

``CBouncingBall.fmu``, ``CBouncingBall3.fmu``
    FMI 2.0 and FMI 3.0 Model Exchange, a bouncing ball with every kind of
    event (state events at the floor and the ceiling, a time event, a step
    event, a request to terminate), from ``ball_fmi2.c`` and ``ball_fmi3.c``
    over the model in ``ball_model.h``.

``CArray3.fmu``
    FMI 3.0 Co-Simulation whose ports are FMI 3.0 arrays (``y = K u`` with
    ``K`` n x n, its integral ``x``) and Float32, Int32, Int64 and Boolean
    scalars, from ``array_fmi3.c``.
``CCounter.fmu``
    FMI 2.0 Co-Simulation with Integer and Boolean inputs and outputs (a
    counter that adds ``increment`` while ``enable``), from ``counter_fmi2.c``.

The FMI 2.0 FMUs are compiled with ``fmi2_common.c``, the FMI calls
that do not depend on the model.  Each FMU's ``modelDescription.xml`` (and
``buildDescription.xml``) is in the folder named after its model identifier.
The sources go into each FMU under ``sources/``.  Compiling needs ``gcc``
and the FMI headers that ship with fmpy (``fmpy/c-code``); the result is a
Linux shared object.
"""
from __future__ import annotations

import argparse
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence
from xml.etree import ElementTree as ET

import fmpy

C_DIR = Path(__file__).resolve().parent
ROOT = C_DIR.parents[1]
DEFAULT_OUT = ROOT / "build" / "cfmus"
#: how the messages name this builder
PROG = "tests/cfmus/cbuild.py"
FMI_HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"
CFLAGS = ["-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-fvisibility=hidden"]
#: zip entries get a fixed date so that two builds of the same sources are identical
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


class CBuildError(RuntimeError):
    """A C FMU could not be built; the message says which step and why."""


@dataclass(frozen=True)
class CFmu:
    """One C FMU: where its files are and how its binary is named."""

    model_identifier: str  # also the folder of C_DIR that holds its modelDescription.xml
    fmi_major: int  # 2 or 3
    sources: tuple[str, ...]  # the C files compiled together; the first defines ...
    token_macro: str  # ... this macro, which must equal ...
    token_attribute: str  # ... this attribute of the modelDescription
    headers: tuple[str, ...] = ()  # the files the sources include, shipped with them

    @property
    def description(self) -> Path:
        return C_DIR / self.model_identifier / "modelDescription.xml"


C_FMUS = (
    CFmu("CActuator", 2, ("actuator_fmi2.c", "fmi2_common.c"), "MODEL_GUID", "guid",
         headers=("fmi2_common.h", "actuator_model.h")),
    CFmu("CActuator3", 3, ("actuator_fmi3.c",), "INSTANTIATION_TOKEN", "instantiationToken",
         headers=("actuator_model.h",)),
    CFmu("CGain", 2, ("gain_fmi2.c", "fmi2_common.c"), "MODEL_GUID", "guid",
         headers=("fmi2_common.h",)),
    CFmu("CBouncingBall", 2, ("ball_fmi2.c", "fmi2_common.c"), "MODEL_GUID", "guid",
         headers=("fmi2_common.h", "ball_model.h")),
    CFmu("CBouncingBall3", 3, ("ball_fmi3.c",), "INSTANTIATION_TOKEN", "instantiationToken",
         headers=("ball_model.h",)),
    CFmu("CArray3", 3, ("array_fmi3.c",), "INSTANTIATION_TOKEN", "instantiationToken"),
    CFmu("CCounter", 2, ("counter_fmi2.c", "fmi2_common.c"), "MODEL_GUID", "guid",
         headers=("fmi2_common.h",)),
)

#: ``platform.machine()`` -> FMI 3.0 architecture name (FMI 3.0 spec, 2.5.1.1)
FMI3_ARCHITECTURES = {
    "x86_64": "x86_64", "amd64": "x86_64",
    "i386": "x86", "i486": "x86", "i586": "x86", "i686": "x86",
    "aarch64": "aarch64", "arm64": "aarch64",
}


def binaries_dir(fmi_major: int, machine: str | None = None) -> str:
    """Folder under ``binaries/`` for a Linux shared object of this machine.

    FMI 2.0 names only the word size (``linux64``, ``linux32``); FMI 3.0 names
    the architecture (``x86_64-linux``, ``aarch64-linux``, ``x86-linux``).
    """
    if not sys.platform.startswith("linux"):
        raise CBuildError(f"{PROG} builds Linux shared objects with gcc; this is "
                          f"{sys.platform!r}. Build on Linux, or compile the sources of "
                          f"C_FMUS with the platform's compiler")
    machine = (machine or platform.machine()).lower()
    arch = FMI3_ARCHITECTURES.get(machine)
    if arch is None:
        raise CBuildError(f"{PROG}: no FMI platform name for machine {machine!r} "
                          f"(known: {', '.join(sorted(FMI3_ARCHITECTURES))}); add it to "
                          f"FMI3_ARCHITECTURES in {PROG}")
    if fmi_major == 2:
        return "linux32" if arch == "x86" else "linux64"
    return f"{arch}-linux"


def check_token(fmu: CFmu) -> None:
    """The GUID / instantiation token of the source must match the model
    description, or every instantiation of the built FMU fails."""
    declared = ET.parse(fmu.description).getroot().get(fmu.token_attribute)
    source = fmu.sources[0]
    match = re.search(rf'#define\s+{fmu.token_macro}\s+"([^"]*)"', (C_DIR / source).read_text())
    if match is None:
        raise CBuildError(f"{source}: no '#define {fmu.token_macro} \"...\"' found")
    if match.group(1) != declared:
        raise CBuildError(f"{source}: {fmu.token_macro} is {match.group(1)} but "
                          f"{fmu.description.relative_to(ROOT)} has "
                          f"{fmu.token_attribute}=\"{declared}\"; make them equal")


def compile_shared(sources: Sequence[Path], dest: Path, extra_flags: Sequence[str] = ()) -> str:
    """Compile ``sources`` into the shared object ``dest``; return gcc's
    warnings (empty when there are none)."""
    cmd = ["gcc", *CFLAGS, *extra_flags, f"-I{FMI_HEADERS}", f"-I{C_DIR}",
           "-o", str(dest), *map(str, sources), "-lm"]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True)
    except FileNotFoundError:
        raise CBuildError(f"{PROG}: gcc not found; it compiles the C FMUs "
                          "(install it, e.g. apt-get install gcc)") from None
    if done.returncode != 0:
        raise CBuildError(f"{PROG}: compiling {' '.join(s.name for s in sources)} failed "
                          f"(exit {done.returncode}):\n  {' '.join(cmd)}\n{done.stderr}")
    return done.stderr


def _add(zf: zipfile.ZipFile, arcname: str, data: bytes) -> None:
    info = zipfile.ZipInfo(arcname, date_time=ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    zf.writestr(info, data)


def build_c_fmu(fmu: CFmu, out_dir: Path) -> Path:
    """Compile and package one C FMU into ``out_dir/<modelIdentifier>.fmu``."""
    check_token(fmu)
    binary = f"binaries/{binaries_dir(fmu.fmi_major)}/{fmu.model_identifier}.so"
    with tempfile.TemporaryDirectory(prefix=f"{fmu.model_identifier}-") as tmp:
        so = Path(tmp) / f"{fmu.model_identifier}.so"
        warnings = compile_shared([C_DIR / s for s in fmu.sources], so)
        if warnings:
            print(f"{PROG}: gcc warnings for {fmu.model_identifier}:\n{warnings}",
                  file=sys.stderr)
        target = out_dir / f"{fmu.model_identifier}.fmu"
        partial = target.with_suffix(".fmu.part")
        with zipfile.ZipFile(partial, "w") as zf:
            _add(zf, "modelDescription.xml", fmu.description.read_bytes())
            _add(zf, binary, so.read_bytes())
            for name in (*fmu.sources, *fmu.headers):
                _add(zf, f"sources/{name}", (C_DIR / name).read_bytes())
            build_description = fmu.description.with_name("buildDescription.xml")
            if build_description.exists():
                _add(zf, "sources/buildDescription.xml", build_description.read_bytes())
        partial.replace(target)  # never leave a half-written .fmu under the final name
    return target


def build_c_fmus(out_dir: Path | str = DEFAULT_OUT) -> dict[str, Path]:
    """Build every C FMU into ``out_dir``; model identifier -> ``.fmu`` path."""
    if shutil.which("gcc") is None:
        raise CBuildError(f"{PROG}: gcc not found; it compiles the C FMUs "
                          "(install it, e.g. apt-get install gcc)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return {fmu.model_identifier: build_c_fmu(fmu, out) for fmu in C_FMUS}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=f"python {PROG}",
        description="Build the plain-C FMUs the tests use, with gcc and fmpy's FMI headers: "
                    "the actuator of docs/design.md eq. 18 as CActuator.fmu (FMI 2.0) and "
                    "CActuator3.fmu (FMI 3.0), each Co-Simulation + Model Exchange, and "
                    "CGain.fmu (FMI 2.0 Co-Simulation, y = k u + c with direct feedthrough), "
                    "CBouncingBall.fmu and CBouncingBall3.fmu (FMI 2.0 and 3.0 Model Exchange, "
                    "a bouncing ball with state, time and step events), "
                    "CArray3.fmu (FMI 3.0 Co-Simulation: array ports y = K u, Float32, Int32, "
                    "Int64 and Boolean ports).")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output folder (default: {DEFAULT_OUT})")
    args = parser.parse_args(argv)
    try:
        built = build_c_fmus(args.out)
    except CBuildError as exc:
        print(exc, file=sys.stderr)
        return 1
    for path in built.values():
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
