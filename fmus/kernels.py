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

The C callbacks the status shim calls (the cfuncs of :data:`KERNEL_MODULES`)
are also linked into one shared library, ``OUT/native/libauv2sm_kernels.so``
(:func:`native_library`): the object code of each, as numba saved it, and a
C runtime of numba's few runtime functions they call (``kernel_runtime.c``),
so that a host loads the kernels without importing numba
(:mod:`plant.native`).  The manifest's ``native`` entry names the library,
its SHA-256, each kernel's C entry symbol and what it fits.  Where it cannot
be made (not Linux x86-64, no gcc or Python.h, a numba whose layout the
runtime does not match, a cache entry of a layout it does not know) the
folder ships without it and the build says why in one line.

The portable compile is kept in numba's cache folder of this machine
(``<kernel cache>/../portable-<target>``), so a second build of the same
sources with the same toolchain copies it instead of compiling again (the
same files: two fresh compiles differ in the names numba gives array
expressions, which hold memory addresses, and in annotation text, not in
what the code computes).
"""
from __future__ import annotations

import argparse
import ctypes
import hashlib
import importlib
import json
import os
import pickle
import platform
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path
from typing import Any, NamedTuple, Optional, Sequence

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: the folder under ``resources/`` an FMU ships its kernels in
FOLDER = "auv2sm-kernels"
TS = 2e-4
#: the modules whose C callbacks make the native library: (package, module stem)
KERNEL_MODULES = (("plant", "cfuncs"), ("controller", "cfuncs"))
#: the native library, in the shipped folder
NATIVE = "native/libauv2sm_kernels.so"
#: numba's runtime functions the kernels call, defined for the native library
RUNTIME = HERE / "kernel_runtime.c"
#: the signature of a C callback in numba's index (plant.cfuncs.SIGNATURE)
CFUNC_SIGNATURE = "(float64, float64, int64*) -> int32"
#: the numba releases whose runtime ``kernel_runtime.c`` is written against (its MemInfo
#: layout, exception info and the symbols numba binds on load)
NATIVE_NUMBA = ("0.68",)
#: numba settings that would change the code; the portable compile runs without them
_CLEARED = ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_OPT", "NUMBA_BOUNDSCHECK",
            "NUMBA_DISABLE_JIT", "NUMBA_CACHE_DIR", "NUMBA_CACHE_LOCATOR_CLASSES",
            "NUMBA_DEBUGINFO", "NUMBA_FASTMATH")


def toolchain() -> str:
    """What the shipped kernels are compiled with, for the build's sources
    digest (the installed versions, read without importing numba: a run
    checks its FMUs with it)."""
    from importlib import metadata

    import numpy

    try:
        numba, llvmlite = metadata.version("numba"), metadata.version("llvmlite")
    except metadata.PackageNotFoundError:
        return "no numba"
    return (f"{sys.implementation.name} {sys.version_info[0]}.{sys.version_info[1]}"
            f"{getattr(sys, 'abiflags', '')} {platform.machine()} numba {numba} "
            f"llvmlite {llvmlite} numpy {numpy.__version__}")


def slave_instance(module: str):
    """An instance of the slave class of ``fmus.<module>`` (the build reads
    its metadata; :func:`exercise` runs it)."""
    mod = importlib.import_module(f"fmus.{module}")
    cls = next(c for c in vars(mod).values()
               if isinstance(c, type) and c.__module__ == mod.__name__)
    return cls(instance_name="build")


def exercise(modules: Sequence[str]) -> None:
    """Run the slave of each of ``modules`` through a first use's calls, on
    the Python path.  Where numba compiles (not where its cache holds them
    all), say so on stderr, then after each module what is done and left
    with an estimate: the build's longest part, up to a minute."""
    import time

    from plant import jit

    compiling: list[bool] = []

    def say_compiling() -> None:
        compiling.append(True)
        print("fmus.kernels: compiling the FMUs' kernels for the portable CPU (once for these "
              "sources, up to a minute)...", file=sys.stderr, flush=True)

    jit.on_compile(say_compiling)
    t0 = time.monotonic()
    for i, module in enumerate(modules, 1):
        first_calls(module)
        if compiling:
            say_done(f"fmus.kernels: {module} compiled", i, len(modules), t0)


def say_done(what: str, done: int, total: int, since: float) -> None:
    """``what (done of total, spent; about ... left)`` on stderr: a build's
    line of progress (a log line, not a bar: ``fmus`` is below
    :mod:`cosim.progress`), the time left estimated from the mean so far."""
    import time

    spent = time.monotonic() - since
    print(f"{what} ({done} of {total}, {spent:.1f} s; about "
          f"{spent / done * (total - done):.0f} s left)", file=sys.stderr, flush=True)


def first_calls(module: str) -> None:
    """The calls of a first use of the slave of ``module`` (instantiate,
    initialize, read the outputs, a step, a step with input derivatives,
    the output derivatives)."""
    from fmus.fastpath import DSTALE, ORDER
    from fmus.slave import MAX_ORDER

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

    numba = jit.load_numba()
    if jit._CACHE_DIR is None:
        raise SystemExit("fmus.kernels: numba's cache folder cannot be written")
    if jit.kernel_target()["cpu"] != str(numba.config.CPU_NAME) or \
            numba.config.CPU_FEATURES != "":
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
    manifest: dict[str, Any] = {"target": jit.kernel_target()}
    try:
        native = native_library(out, cache)
    except NativeUnavailable as exc:
        print(f"fmus.kernels: the kernels ship without a native library: {exc}",
              file=sys.stderr, flush=True)
    else:
        files[native["library"]] = native["sha256"]
        manifest["native"] = native
    manifest["files"] = dict(sorted(files.items()))
    (out / jit.MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")


class NativeUnavailable(Exception):
    """Why the native library of the kernels cannot be made here (one line)."""


class CFuncObject(NamedTuple):
    """A cfunc's code as numba saved it."""

    code: bytes  #: ELF x86-64 relocatable object
    symbol: str  #: the C entry point
    environments: tuple  #: the environment globals numba sets when it loads the code


def cfunc_object(payload: Any, where: str) -> CFuncObject:
    """The object code, C entry symbol and environment globals of numba's
    saved cfunc entry ``payload`` (the unpickled ``.nbc``: ``(library,
    fndesc, environment, signature, ..., referenced environments)``, the
    library ``(name, "object", (object code, bitcode))``)."""
    try:
        name, kind, (code, _) = payload[0]
        symbol = payload[1].llvm_cfunc_wrapper_name
        environments = tuple(env.env_name for env in payload[8])
        if not all(isinstance(e, str) and e.startswith("_ZN08NumbaEnv") for e in environments):
            raise ValueError(f"environment names {environments[:2]}...")
    except (TypeError, ValueError, IndexError, AttributeError) as exc:
        raise NativeUnavailable(f"{where}: a cache entry of a layout this build does not know "
                                f"({type(exc).__name__}: {exc})") from None
    # ELF, 64-bit, little-endian, relocatable (e_type 1), x86-64 (e_machine 62)
    if not (kind == "object" and isinstance(code, bytes) and code[:6] == b"\x7fELF\x02\x01"
            and code[16:20] == b"\x01\x00\x3e\x00"):
        raise NativeUnavailable(f"{where}: the cache entry holds no x86-64 ELF relocatable "
                                f"object (kind {kind!r})")
    if symbol.encode() + b"\x00" not in code:
        raise NativeUnavailable(f"{where}: its entry symbol {symbol} is not in its object code")
    return CFuncObject(code, symbol, environments)


def bindings_source(objects: Sequence[CFuncObject]) -> str:
    """The C file of what numba binds when it loads the objects (see
    ``kernel_runtime.c``): their environment globals, and the PyExc
    variables their code names."""
    envs = sorted({e for o in objects for e in o.environments})
    # names end where the next begins (``\0PyExc_SystemError\0PyExc_RuntimeError\0``):
    # the closing NUL is looked at, not taken
    excs = sorted({m.decode() for o in objects
                   for m in re.findall(rb"\0(PyExc_\w+)(?=\0)", o.code)})
    lines = ["/* Generated by fmus/kernels.py bindings_source() */", "#include <Python.h>", ""]
    lines += [f'extern void *env{i} __asm__("{e}");' for i, e in enumerate(envs)]
    lines += ["void **const auv2sm_environments[] = {",
              *[f"    &env{i}," for i in range(len(envs))], "    NULL};",
              "PyObject **const auv2sm_exception_variables[] = {",
              *[f"    &{e}," for e in excs], "    NULL};", ""]
    return "\n".join(lines)


def native_library(out: Path, cache: Path) -> dict[str, Any]:
    """Link the C callbacks of :data:`KERNEL_MODULES` found in numba's cache
    folder ``cache`` (generic CPU entries) with :data:`RUNTIME` into
    ``out/``:data:`NATIVE`, check that it loads and exports every entry, and
    return the manifest's ``native`` entry.  Raises :class:`NativeUnavailable`
    saying why it cannot be made here."""
    from plant import jit, native

    if (platform.system(), platform.machine()) != ("Linux", "x86_64"):
        raise NativeUnavailable(f"it is made on Linux x86-64 only, not {platform.system()} "
                                f"{platform.machine()}")
    numba_version = jit.load_numba().__version__
    if ".".join(numba_version.split(".")[:2]) not in NATIVE_NUMBA:
        raise NativeUnavailable(f"numba {numba_version}: kernel_runtime.c is written against "
                                f"the runtime of numba {', '.join(NATIVE_NUMBA)}")
    gcc = shutil.which("gcc")
    include = sysconfig.get_paths()["include"]
    if gcc is None:
        raise NativeUnavailable("gcc is not on the PATH (install gcc)")
    if not (Path(include) / "Python.h").is_file():
        raise NativeUnavailable(f"Python.h is not in {include} (install Python's headers, "
                                f"e.g. python3-dev)")
    objects: dict[str, CFuncObject] = {}
    for package, stem in KERNEL_MODULES:
        for index in sorted((cache / package).glob(f"{stem}.*.nbi")):
            match = re.fullmatch(rf"{re.escape(stem)}\.(\w+)-\d+\.py\w+\.nbi", index.name)
            if match is None:
                continue
            for (sig, magic, _), data_name in jit.index_entries(index.read_bytes()).items():
                if str(sig) == CFUNC_SIGNATURE and tuple(magic[1:]) == (jit.PORTABLE_CPU, ""):
                    try:
                        payload = pickle.loads((cache / package / data_name).read_bytes())
                    except Exception as exc:  # noqa: BLE001 - any damage: no library, said why
                        raise NativeUnavailable(f"{package}/{data_name} does not load "
                                                f"({type(exc).__name__}: {exc})") from None
                    objects[f"{package}.{match[1]}"] = cfunc_object(
                        payload, f"{package}/{data_name}")
    if not objects:
        modules = ", ".join(f"{p}/{s}" for p, s in KERNEL_MODULES)
        raise NativeUnavailable(f"no C callback of {modules} is in numba's cache {cache}")
    with tempfile.TemporaryDirectory(prefix="auv2sm_native_") as tmp:
        linked = Path(tmp) / Path(NATIVE).name  # into out/ only when it loads
        paths = []
        for name, obj in sorted(objects.items()):
            paths.append(Path(tmp) / f"{name}.o")
            paths[-1].write_bytes(obj.code)
        bindings = Path(tmp) / "bindings.c"
        bindings.write_text(bindings_source(list(objects.values())))
        # numba's large code model relocates text with absolute addresses
        # (DT_TEXTREL); numba passes the symbol PyExc_X as the class X (--wrap)
        cmd = [gcc, "-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-Wl,-z,notext",
               "-Wl,--wrap=PyErr_SetString", "-Wl,--wrap=PyErr_SetNone",
               f"-I{include}", "-o", str(linked), *map(str, paths), str(RUNTIME),
               str(bindings), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise NativeUnavailable(f"linking it failed: {' '.join(proc.stderr.split())[:400]}")
        try:
            lib = ctypes.CDLL(str(linked))  # this process runs Python: the C API resolves
        except OSError as exc:
            raise NativeUnavailable(f"the linked library does not load ({exc})") from None
        for name, obj in objects.items():
            try:
                lib[obj.symbol]
            except AttributeError:
                raise NativeUnavailable(f"the linked library lacks {obj.symbol} ({name})") \
                    from None
        data = linked.read_bytes()
    (out / NATIVE).parent.mkdir(parents=True, exist_ok=True)
    (out / NATIVE).write_bytes(data)
    return {"library": NATIVE, "sha256": hashlib.sha256(data).hexdigest(),
            "symbols": {name: obj.symbol for name, obj in sorted(objects.items())},
            "fits": native.fit(), "numba": numba_version}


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

    if not jit.HAVE_NUMBA or jit.load_numba() is None:  # none, or one that does not import
        return None
    out = Path(out)
    env = {k: v for k, v in os.environ.items() if k not in _CLEARED}
    env.update(NUMBA_CPU_NAME=jit.PORTABLE_CPU, AUV_NUMBA_CACHE=str(_portable_cache()),
               AUV_FMU_FAST="1", PYTHONPATH=os.pathsep.join(
                   [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    cmd = [sys.executable, "-m", "fmus.kernels", str(out), *modules]
    said: list[str] = []
    # its own lines (the compile's progress, why there is no native library)
    # are passed on as they come; the rest is shown only if it fails
    with subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True) as proc:
        for line in proc.stdout:
            said.append(line)
            if line.startswith("fmus.kernels: "):
                print(line.rstrip("\n"), file=sys.stderr, flush=True)
    if proc.returncode != 0:
        raise SystemExit(f"fmus.kernels: compiling the FMUs' kernels failed:\n{''.join(said)}")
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
