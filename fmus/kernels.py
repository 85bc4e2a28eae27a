"""The compiled kernels an FMU carries: ``python -m fmus.kernels OUT MODULES``.

Without them the first instantiate of an FMU in a new host (an empty numba
cache) compiles every kernel: 11-19 s per FMU.  So the build compiles them
once, for the portable CPU target (``NUMBA_CPU_NAME=generic``: code every
CPU of the architecture runs, never this machine's extensions), in a
process of its own that runs each slave through the calls of a first use
(instantiate, initialize, read the outputs, a step, a step with input
derivatives, the output derivatives) on their Python path, which compiles
every function the shim's kernels and the Python slaves call.  What numba
saved (``plant.jit`` keeps it path-independent: ``<package>/<function>``,
stamped with the hash of the sources) is copied to ``OUT`` with a
``manifest.json`` of what it fits (:func:`plant.jit.kernel_target`) and the
SHA-256 of every file; the build puts ``OUT`` in each FMU as
``resources/auv2sm-kernels/`` and the FMU's runtime hands it to
:func:`plant.jit.use_kernels` (``fmus/_runtime.py``).

The portable compile is kept in numba's cache folder of this machine
(``<kernel cache>/../portable-<target>``), so a second build of the same
sources with the same toolchain copies it instead of compiling again (the
same files: two fresh compiles differ in the names numba gives array
expressions, which hold memory addresses, and in annotation text, not in
what the code computes).
"""
from __future__ import annotations

import argparse
import hashlib
import importlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Optional, Sequence

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: the folder under ``resources/`` an FMU ships its kernels in
FOLDER = "auv2sm-kernels"
TS = 2e-4
#: numba settings that would change the code; the portable compile runs without them
_CLEARED = ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_OPT", "NUMBA_BOUNDSCHECK",
            "NUMBA_DISABLE_JIT", "NUMBA_CACHE_DIR", "NUMBA_CACHE_LOCATOR_CLASSES",
            "NUMBA_DEBUGINFO", "NUMBA_FASTMATH")


def toolchain() -> str:
    """What the shipped kernels are compiled with, for the build's sources digest."""
    import platform

    try:
        import llvmlite
        import numba
        import numpy
    except ImportError:
        return "no numba"
    return (f"{sys.implementation.name} {sys.version_info[0]}.{sys.version_info[1]}"
            f"{getattr(sys, 'abiflags', '')} {platform.machine()} numba {numba.__version__} "
            f"llvmlite {llvmlite.__version__} numpy {numpy.__version__}")


def slave_instance(module: str):
    """An instance of the slave class of ``fmus.<module>`` (the build reads
    its metadata; :func:`exercise` runs it)."""
    mod = importlib.import_module(f"fmus.{module}")
    cls = next(c for c in vars(mod).values()
               if isinstance(c, type) and c.__module__ == mod.__name__)
    return cls(instance_name="build")


def exercise(modules: Sequence[str]) -> None:
    """Run the slave of each of ``modules`` through a first use's calls, on
    the Python path."""
    from fmus.fastpath import DSTALE, ORDER
    from fmus.slave import MAX_ORDER

    for module in modules:
        s = slave_instance(module)
        reals = sorted(s._reals)
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        s.get_real(reals)
        s.exit_initialization_mode()
        ins = sorted(s._inputs)
        names = {vr: name for name, vr in s.vr.items()}
        values = [1.0 if names[vr] in ("quat[1]", "q_d[1]") else 0.0 for vr in ins]
        if ins:
            s.set_real(ins, values)
        s.get_real(reals)
        s.do_step(0.0, TS)
        s.get_real(reals)
        if s.INPUT_DERIVATIVES:
            s.ctx[ORDER] = MAX_ORDER
            s.do_step(TS, TS)
        if s.OUTPUT_DERIVATIVES:
            s.ctx[DSTALE] = 1.0
            s.get_real(reals)
        if s.error is not None:
            raise SystemExit(f"fmus.kernels: {module} failed its first use: {s.error}")


def collect(out: Path) -> None:
    """Copy what numba saved for this process (its index files and the data
    files they name) to ``out``, with the manifest."""
    from plant import jit

    if jit._CACHE_DIR is None:
        raise SystemExit("fmus.kernels: numba's cache folder cannot be written")
    if jit.kernel_target()["cpu"] != str(jit._numba.config.CPU_NAME) or \
            jit._numba.config.CPU_FEATURES != "":
        raise SystemExit("fmus.kernels: collect runs with NUMBA_CPU_NAME=generic only")
    cache = Path(jit._CACHE_DIR)
    files: dict[str, str] = {}
    for index in sorted(cache.glob("*/*.nbi")):
        overloads = jit.index_entries(index.read_bytes())
        if not overloads:
            continue
        package = index.parent.name
        for name in [index.name, *sorted(set(overloads.values()))]:
            data = (cache / package / name).read_bytes()
            (out / package).mkdir(parents=True, exist_ok=True)
            (out / package / name).write_bytes(data)
            files[f"{package}/{name}"] = hashlib.sha256(data).hexdigest()
    manifest = {"target": jit.kernel_target(), "files": dict(sorted(files.items()))}
    (out / jit.MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def _portable_cache() -> Path:
    """Where this machine keeps the portable compile of the current sources
    (beside numba's cache folder)."""
    from plant import jit

    here = jit.kernel_cache_dir()
    target = dict(jit.kernel_target(), sources=jit.SOURCES)
    tag = hashlib.sha256(json.dumps(target, sort_keys=True).encode()).hexdigest()[:16]
    return Path(here).parent / f"portable-{tag}"


def compile_kernels(out: Path, modules: Sequence[str]) -> Optional[Path]:
    """Compile the kernels of the slave ``modules`` for the portable CPU
    into ``out`` (made; must not exist) and return it; None if numba is not
    in use here (the FMUs then ship none and compile on first use where
    numba is installed)."""
    from plant import jit

    if not jit.HAVE_NUMBA:
        return None
    out = Path(out)
    env = {k: v for k, v in os.environ.items() if k not in _CLEARED}
    env.update(NUMBA_CPU_NAME=jit.PORTABLE_CPU, AUV_NUMBA_CACHE=str(_portable_cache()),
               AUV_FMU_FAST="1", PYTHONPATH=os.pathsep.join(
                   [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    cmd = [sys.executable, "-m", "fmus.kernels", str(out), *modules]
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"fmus.kernels: compiling the FMUs' kernels failed:\n"
                         f"{proc.stdout}{proc.stderr}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m fmus.kernels",
        description="Compile the kernels of the slave MODULES (run it with "
                    "NUMBA_CPU_NAME=generic; fmus.build does) and copy them with their "
                    "manifest to OUT.")
    parser.add_argument("out", type=Path, help="folder to write (must not exist)")
    parser.add_argument("modules", nargs="+", help="slave modules of fmus/ (auv2sm_plant ...)")
    args = parser.parse_args(argv)
    if args.out.exists():
        parser.error(f"{args.out} exists; name a new folder")
    exercise(args.modules)
    staging = args.out.with_name(args.out.name + ".part")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    collect(staging)
    staging.rename(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
