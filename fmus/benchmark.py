"""Call cost of the FMUs: ``python -m fmus.benchmark [--fmus DIR] [--json FILE]``.

For each FMU, one co-simulation step as a master does it through
``fmpy.fmi2.FMU2Slave``: set all inputs (one batched call), ``doStep``, get
all outputs (one batched call); timed over ``--steps`` steps after a warm-up,
both with fmpy's ``setReal``/``getReal`` (new ctypes arrays per call) and with
preallocated ctypes arrays passed to ``fmi2SetReal``/``fmi2GetReal``; each
FMU once on the compiled path the status shim serves (``fmus/fastpath.py``)
and once with every call through the Python slave (``AUV_FMU_FAST=0``), in
the same run.  For the FMUs that are model exchange too (AUVPlant,
Actuator), one evaluation of the derivatives as a host's integrator makes it
at every stage (``fmi2SetTime``, ``fmi2SetContinuousStates``,
``fmi2GetDerivatives``, preallocated ctypes arrays), on both paths.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave

from .build import FMUS
from .location import default_fmu_dir

TS = 2e-4


def measure(fmu: Path, steps: int, fast: bool = True,
            model_exchange: bool = False) -> dict[str, Any]:
    """Microseconds per set + doStep + get for ``fmu`` (``model_exchange``:
    per derivative evaluation), on the compiled path (``fast``) or through
    the Python slave."""
    saved = os.environ.get("AUV_FMU_FAST")
    os.environ["AUV_FMU_FAST"] = "1" if fast else "0"  # read when the FMU initializes
    try:
        return _measure_me(fmu, steps) if model_exchange else _measure(fmu, steps)
    finally:
        if saved is None:
            os.environ.pop("AUV_FMU_FAST", None)
        else:
            os.environ["AUV_FMU_FAST"] = saved


def _measure(fmu: Path, steps: int) -> dict[str, Any]:
    md = read_model_description(str(fmu))
    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    t0 = time.perf_counter()
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    t_init = time.perf_counter() - t0
    values = [0.0] * len(ins)
    if "quat[1]" in {v.name for v in md.modelVariables if v.causality == "input"}:
        names = [v.name for v in md.modelVariables if v.causality == "input"]
        values[names.index("quat[1]")] = values[names.index("q_d[1]")] = 1.0

    def run_fmpy(n: int, t: float) -> float:
        for k in range(n):
            if ins:
                slave.setReal(ins, values)
            slave.doStep(t + k * TS, TS)
            slave.getReal(outs)
        return t + n * TS

    vr_in = (ctypes.c_uint * len(ins))(*ins)
    val_in = (ctypes.c_double * len(ins))(*values)
    vr_out = (ctypes.c_uint * len(outs))(*outs)
    val_out = (ctypes.c_double * len(outs))()
    comp = slave.component

    def run_ctypes(n: int, t: float) -> float:
        set_real, do_step, get_real = slave.fmi2SetReal, slave.fmi2DoStep, slave.fmi2GetReal
        for k in range(n):
            if ins:
                set_real(comp, vr_in, len(ins), val_in)
            do_step(comp, t + k * TS, TS, 1)
            get_real(comp, vr_out, len(outs), val_out)
        return t + n * TS

    t = run_fmpy(200, 0.0)
    result: dict[str, Any] = {"inputs": len(ins), "outputs": len(outs),
                              "instantiate_to_initialized_s": t_init}
    for label, run in (("fmpy_us", run_fmpy), ("ctypes_us", run_ctypes)):
        t0 = time.perf_counter()
        t = run(steps, t)
        result[label] = (time.perf_counter() - t0) / steps * 1e6
    slave.terminate()
    slave.freeInstance()
    return result


def _measure_me(fmu: Path, calls: int) -> dict[str, Any]:
    md = read_model_description(str(fmu))
    nx = md.numberOfContinuousStates
    model = FMU2Model(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.modelExchange.modelIdentifier, instanceName="bench")
    model.instantiate()
    model.setupExperiment(startTime=0.0)
    model.enterInitializationMode()
    model.exitInitializationMode()
    model.newDiscreteStates()
    model.enterContinuousTimeMode()
    x, dx = (ctypes.c_double * nx)(), (ctypes.c_double * nx)()
    model.getContinuousStates(x, nx)
    comp = ctypes.c_void_p(model.component)
    # the binary's functions themselves (fmpy's wrappers add a Python call each)
    set_time, set_x, get_dx = (getattr(model.dll, f) for f in (
        "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives"))
    set_time.argtypes = [ctypes.c_void_p, ctypes.c_double]
    set_x.argtypes = get_dx.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t]

    def run(n: int) -> None:
        for k in range(n):
            set_time(comp, k * TS)
            set_x(comp, x, nx)
            get_dx(comp, dx, nx)

    run(200)
    t0 = time.perf_counter()
    run(calls)
    result = {"states": nx, "derivatives_us": (time.perf_counter() - t0) / calls * 1e6}
    model.terminate()
    model.freeInstance()
    return result


def build_parser(prog: str = "auv-cosim fmu-benchmark") -> argparse.ArgumentParser:
    """The command line of :func:`main`; ``prog`` is how the help names it."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Call cost of each FMU through fmpy's FMU2Slave: one co-simulation step "
        "as a master makes it (set all inputs, doStep, get all outputs), in microseconds, "
        "with fmpy's setReal/getReal and with preallocated ctypes arrays.")
    parser.add_argument("--fmus", type=Path, default=None,
                        help="folder with the built FMUs (auv-cosim build-fmus; default: "
                        "$AUV_FMU_DIR, else build/fmus of the checkout, else "
                        "~/.cache/auv2sm/fmus)")
    parser.add_argument("--steps", type=int, default=5000,
                        help="timed steps per FMU (default 5000)")
    parser.add_argument("--json", type=Path, default=None,
                        help="write the figures here (default: <fmus>/benchmark.json)")
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "auv-cosim fmu-benchmark") -> int:
    args = build_parser(prog).parse_args(argv)
    args.fmus = args.fmus or default_fmu_dir()
    results = {}
    for name in FMUS:
        fmu = args.fmus / f"{name}.fmu"
        if not fmu.is_file():
            raise SystemExit(f"{fmu} not found: build the FMUs first (auv-cosim build-fmus "
                             f"--out {args.fmus})")
        fast, slow = measure(fmu, args.steps, True), measure(fmu, args.steps, False)
        results[name] = {"inputs": fast["inputs"], "outputs": fast["outputs"],
                         "compiled": fast, "python": slow}
        for label, r in (("compiled", fast), ("python", slow)):
            print(f"{name:13s} {r['inputs']:2d} in {r['outputs']:2d} out  {label:8s} "
                  f"set+doStep+get {r['fmpy_us']:6.1f} us (fmpy)  {r['ctypes_us']:6.1f} us "
                  f"(ctypes)   init {r['instantiate_to_initialized_s'] * 1e3:.0f} ms")
        print(f"{'':13s} python/compiled (ctypes): {slow['ctypes_us'] / fast['ctypes_us']:.1f}x")
        if read_model_description(str(fmu)).modelExchange is not None:
            me = {label: measure(fmu, args.steps, label == "compiled", model_exchange=True)
                  for label in ("compiled", "python")}
            results[name]["model_exchange"] = me
            print(f"{'':13s} model exchange, setTime+setContinuousStates+getDerivatives "
                  f"(ctypes): compiled {me['compiled']['derivatives_us']:.1f} us, python "
                  f"{me['python']['derivatives_us']:.1f} us")
    out = args.json or args.fmus / "benchmark.json"
    out.write_text(json.dumps({"python": sys.version, "steps": args.steps, "fmus": results},
                              indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(prog="python -m fmus.benchmark"))
