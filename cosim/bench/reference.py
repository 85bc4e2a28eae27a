"""Speed of the monolithic reference: wall time and real-time factor.

``auv-cosim benchmark`` runs TEST 3 at the paper's settings (Ts = 0.2 ms,
20 s, ode5) in this process after a warm-up, times a cold process that loads
the compiled kernels from the on-disk cache, measures every integrator, and
the plain (uncompiled) Python cost per step; prints the figures and writes
them as JSON.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from ..progress import progress_bar
from ..reference.monolithic import simulate
from . import write_json

_COLD = (
    "import time; t0 = time.perf_counter(); "
    "from cosim.reference.monolithic import simulate; r = simulate('TEST3', t_end=0.01); "
    "print(time.perf_counter() - t0)"
)


def _subprocess_seconds(code: str, env: dict[str, str] | None = None) -> float:
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, env=env)
    return float(out.stdout.strip().splitlines()[-1])


def run_benchmark(t_end: float = 20.0, repeat: int = 3, plain_steps: int = 200) -> dict[str, Any]:
    """Measure and return the figures (seconds)."""
    integrator_names = ("euler", "heun", "rk4", "dopri5", "adaptive")
    with progress_bar(1 + repeat + len(integrator_names) + 2, "benchmark", "run") as bar:
        first_t0 = time.perf_counter()
        simulate("TEST3", t_end=0.01)
        first_call = time.perf_counter() - first_t0
        bar.update()
        walls = []
        for _ in range(repeat):
            walls.append(simulate("TEST3", t_end=t_end).wall_time)
            bar.update()
        best = min(walls)
        integrators = {}
        for name in integrator_names:
            r = simulate("TEST3", t_end=t_end, integrator=name)
            integrators[name] = {"wall_s": r.wall_time, "real_time_factor": t_end / r.wall_time,
                                 "accepted_steps": r.stats["accepted"]}
            bar.update()
        cold = _subprocess_seconds(_COLD)
        bar.update()
        Ts = 2e-4
        plain_code = (
            "import time; from cosim.reference.monolithic import simulate; "
            f"r = simulate('TEST3', t_end={plain_steps * Ts!r}); print(r.wall_time)"
        )
        plain = _subprocess_seconds(plain_code, dict(os.environ, NUMBA_DISABLE_JIT="1"))
        bar.update()
    steps = round(t_end / Ts)
    return {
        "benchmark": "monolithic TEST3, Ts = 0.2 ms, ode5",
        "t_end_s": t_end,
        "steps": steps,
        "wall_s": best,
        "wall_all_s": walls,
        "real_time_factor": t_end / best,
        "us_per_step": best / steps * 1e6,
        "first_call_in_process_s": first_call,
        "cold_process_import_and_first_run_s": cold,
        "plain_python_us_per_step": plain / plain_steps * 1e6,
        "compiled_speedup": (plain / plain_steps) / (best / steps),
        "integrators": integrators,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "platform": platform.platform()},
    }


def main(t_end: float = 20.0, repeat: int = 3, json_path: str | Path | None = None,
         cosim: bool = True, me_scenario: str | Path | None = None) -> dict[str, Any]:
    """The monolithic reference's figures; with ``cosim``, the master's on
    the project's FMUs and on model exchange (``me_scenario``, default
    :data:`.model_exchange.DEFAULT_SCENARIO`)."""
    res = run_benchmark(t_end=t_end, repeat=repeat)
    print(f"{res['benchmark']}: {res['steps']} steps")
    print(f"  wall time          {res['wall_s']:.3f} s (best of {repeat}), "
          f"real-time factor {res['real_time_factor']:.1f}, {res['us_per_step']:.2f} us/step")
    print(f"  first call         {res['first_call_in_process_s']:.2f} s in this process; "
          f"cold process (cached kernels) {res['cold_process_import_and_first_run_s']:.2f} s")
    print(f"  uncompiled Python  {res['plain_python_us_per_step']:.0f} us/step "
          f"(compiled is {res['compiled_speedup']:.0f}x faster)")
    for name, r in res["integrators"].items():
        print(f"  {name:9s} {r['wall_s']:.3f} s  RTF {r['real_time_factor']:.1f}  "
              f"({r['accepted_steps']} steps)")
    if cosim:
        from .master import main as cosim_main
        from ..scenario import ensure_project_fmus

        res["cosim"] = cosim_main(ensure_project_fmus(), stop=t_end)
        from .model_exchange import DEFAULT_SCENARIO, main as me_main

        res["model_exchange"] = me_main(me_scenario or DEFAULT_SCENARIO, stop=t_end,
                                        repeat=repeat)
    write_json(res, json_path)
    return res
