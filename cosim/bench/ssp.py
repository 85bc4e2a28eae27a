"""Speed of this master against ``fmpy.ssp.simulation.simulate_ssp`` on the
same ``.ssp``: TEST 3 at the paper's step (Ts = 0.2 ms).

Both run the exported TEST 3 archive with its parameter set.  fmpy's
simulator cannot set String parameters, so they are left out of the set it
is given; the benchmark checks that every one equals the FMU's default, so
both runs simulate the same system.  fmpy records every connector at every
step (it has no option not to); the master records the scenario's signals
every 5th step, as TEST3.toml does.
"""
from __future__ import annotations

import json
import os
import platform
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

from ..master import Execution
from ..scenario import apply_overrides, ensure_project_fmus, load_scenario
from ..ssp import SSV_NAME, export_ssp, load_ssp

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "TEST3.toml"


def fmpy_parameter_set(ssp: str | Path) -> Any:
    """The archive's parameter set in the form ``simulate_ssp`` takes, without
    the String parameters it cannot set (each must equal the FMU's default,
    or the two simulators would not run the same system)."""
    from fmpy import read_model_description
    from fmpy.ssp.ssd import ParameterSet, read_ssd, read_ssv

    ps = read_ssv(str(ssp), resource=SSV_NAME)
    ssd = read_ssd(str(ssp))
    sources = {c.name: c.source for c in ssd.system.elements}
    kept = []
    with zipfile.ZipFile(ssp) as zf, tempfile.TemporaryDirectory() as tmp:
        for p in ps.parameters:
            if p.type != "String":
                kept.append(p)
                continue
            comp, var = p.name.split(".", 1)
            fmu = zf.extract(sources[comp], tmp)
            default = next(v.start for v in read_model_description(fmu).modelVariables
                           if v.name == var)
            if default != p.value:
                raise ValueError(
                    f"parameter {p.name} = {p.value!r}: fmpy.ssp cannot set String parameters "
                    f"and the FMU's default is {default!r}, so fmpy would simulate another "
                    f"system; use the default or a simulator that sets strings")
    return ParameterSet(name=ps.name, parameters=kept)


def run_benchmark(stop: float = 2.0, step: float = 2e-4, fmu_dir: Path | None = None,
                  repeat: int = 1) -> dict[str, Any]:
    """Export TEST 3 to a temporary ``.ssp`` and time both simulators on it."""
    from fmpy.ssp.simulation import simulate_ssp

    fmu_dir = ensure_project_fmus(fmu_dir)
    sc = apply_overrides(load_scenario(SCENARIO, fmu_dir=fmu_dir),
                         {"experiment.stop": stop, "experiment.step": step})
    with tempfile.TemporaryDirectory() as tmp:
        ssp = export_ssp(sc, Path(tmp) / "TEST3.ssp")
        master, master_run = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            s = load_ssp(ssp)
            res = Execution(s.components, s.connections, s.settings, s.events).run()
            master.append(time.perf_counter() - t0)
            master_run.append(res.wall_time)
        ps = fmpy_parameter_set(ssp)
        fm = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            rows = simulate_ssp(str(ssp), stop_time=stop, step_size=step, parameter_set=ps)
            fm.append(time.perf_counter() - t0)
    steps = sc.settings.n_steps
    best_m, best_f = min(master), min(fm)
    return {
        "benchmark": f"TEST3 .ssp, step {step:g} s, {stop:g} s simulated",
        "steps": steps,
        "master_s": best_m,
        "master_loop_s": min(master_run),
        "master_us_per_step": best_m / steps * 1e6,
        "fmpy_simulate_ssp_s": best_f,
        "fmpy_rows": int(len(rows)),
        "fmpy_us_per_step": best_f / len(rows) * 1e6,
        "speedup": best_f / best_m,
        "repeat": repeat,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "platform": platform.platform()},
    }


def main(stop: float = 2.0, step: float = 2e-4, json_path: str | Path | None = None,
         repeat: int = 1) -> dict[str, Any]:
    """Run, print the figures and write them as JSON."""
    r = run_benchmark(stop=stop, step=step, repeat=repeat)
    print(f"{r['benchmark']}: {r['steps']} steps")
    print(f"  this master          {r['master_s']:.2f} s ({r['master_us_per_step']:.0f} us/step; "
          f"loading the .ssp included, loop {r['master_loop_s']:.2f} s)")
    print(f"  fmpy simulate_ssp    {r['fmpy_simulate_ssp_s']:.2f} s "
          f"({r['fmpy_us_per_step']:.0f} us/step)")
    print(f"  this master is {r['speedup']:.1f}x faster")
    if json_path is not None:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(r, indent=2))
        print(f"  written to {json_path}")
    return r
