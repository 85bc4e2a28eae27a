"""Names a scenario may use instead of paths: the project's own FMUs
(:data:`fmus.FMUS`, FMI 2.0 co-simulation, and their FMI 3.0 versions,
``AUVPlant-fmi3`` ...: :func:`fmus.fmi3.fmi3_name`), built on first use (into
``build/fmus`` of a checkout, else a user cache), and the paper's scenarios
shipped with the package (``TEST3``).

A scenario reader asks a *resolver* (``name -> Path | None``) before it
takes ``fmu = "..."`` as a path; this is the only place of the master that
knows the project's FMU names and calls their build.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Callable

from fmus import FMUS
from fmus.fmi3 import fmi3_name

from ..errors import CosimError

#: the FMI 2.0 versions first (the default), then the FMI 3.0 ones
PROJECT_FMUS = tuple(FMUS) + tuple(fmi3_name(n) for n in FMUS)

#: ``resolve(reference) -> path``, or None when the reference is not a name it knows
Resolver = Callable[[str], "Path | None"]

_ROOT = Path(__file__).resolve().parents[2]
#: the paper's TESTs, shipped with the package (``scenarios/`` of a checkout)
SCENARIO_NAMES = ("TEST1", "TEST2", "TEST3", "TEST4")


def scenarios_dir() -> Path:
    """The folder of the shipped scenarios: ``cosim/scenarios`` of an
    installed wheel (``pyproject.toml`` maps the checkout's ``scenarios/``
    there), else the checkout's ``scenarios/``."""
    installed = Path(__file__).resolve().parents[1] / "scenarios"
    return installed if (installed / "TEST3.toml").is_file() else _ROOT / "scenarios"


def shipped_scenario(ref: str | Path) -> Path | None:
    """The shipped scenario file that ``ref`` names (``TEST3`` or
    ``TEST3.toml``, any case), or None."""
    stem = str(ref)
    if stem.lower().endswith(".toml"):
        stem = stem[:-5]
    for name in SCENARIO_NAMES:
        if stem.upper() == name:
            return scenarios_dir() / f"{name}.toml"
    return None


def project_fmu_dir() -> Path:
    """Where the project's FMUs are built: :func:`fmus.location.default_fmu_dir`
    (``$AUV_FMU_DIR``, ``build/fmus`` of a checkout, else the user cache)."""
    from fmus.location import default_fmu_dir

    d = default_fmu_dir()
    if d.exists() and not d.is_dir():
        where = "$AUV_FMU_DIR" if os.environ.get("AUV_FMU_DIR") else "the FMU folder"
        raise CosimError(f"{where} = {d} is a file, not a folder: point it at a folder for the "
                         f"project's FMUs (it is made if missing)")
    return d


#: FMUs found whole and built from the sources of the digest, by
#: (path, inode, size, mtime): a scenario resolves each name, and a rebuilt
#: FMU is a new file
_VERIFIED: dict[tuple[str, int, int, int], str] = {}


def _stat_key(f: Path) -> tuple[str, int, int, int] | None:
    try:
        st = f.stat()
    except OSError:
        return None
    return (str(f), st.st_ino, st.st_size, st.st_mtime_ns)


def ensure_project_fmus(out_dir: Path | None = None) -> Path:
    """Build the project's FMUs that are missing, broken (a zip that does not
    open, a member twice, a bad CRC, a binary missing) or built from other
    sources than the current ones (the hash each FMU records); returns their
    folder.  The CRCs of a file are read once: the folder's
    :class:`fmus.build.CrcRecord` remembers the files that passed.
    Concurrent callers take turns on the build folder's lock, and the later
    ones find the FMUs built."""
    from fmus.build import CrcRecord, build, fmu_problems, sources_digests

    d = Path(out_dir or project_fmu_dir())
    stale: dict[str, str] = {}
    record = CrcRecord(d)
    for model, digest in sources_digests(tuple(FMUS)).items():
        for name in (model, fmi3_name(model)):  # one build makes both versions
            f = d / f"{name}.fmu"
            key = _stat_key(f)
            if key is not None and _VERIFIED.get(key) == digest:
                continue
            problems = fmu_problems(f, name, digest, record)
            if problems:
                stale.setdefault(model, problems[0])
            elif key is not None:
                _VERIFIED[key] = digest
    record.save()
    if stale:
        reasons = set(stale.values())
        why = ("first use" if reasons == {"missing"} else reasons.pop() if len(reasons) == 1
               else "; ".join(f"{n}.fmu: {p}" for n, p in stale.items()))
        print(f"building the project's FMUs {', '.join(stale)} into {d} ({why})...",
              file=sys.stderr, flush=True)
        build(d, list(stale))
    return d


def project_resolver(fmu_dir: Path | None = None) -> Resolver:
    """The resolver of the project's FMU names (``"AUVPlant"`` ...)."""

    def resolve(ref: str) -> Path | None:
        if ref in PROJECT_FMUS:
            return ensure_project_fmus(fmu_dir) / f"{ref}.fmu"
        return None

    resolve.names = PROJECT_FMUS  # type: ignore[attr-defined]
    return resolve
