"""Model exchange at compiled speed: a scenario whose model-exchange
components the master integrates, timed beside the same FMUs as
co-simulation in the same run.

The case is a scenario (default ``examples/TEST3-CActuator.toml``: TEST 3
with the C actuator of ``tests/cfmus`` as model exchange under rk4; build it
with ``python tests/cfmus/cbuild.py``).  It runs three ways, the stepping
time (``stats["loop_s"]``) of each taken:

- ``compiled``: as the scenario says, the master's integrator in the
  compiled loop (``cosim/master/native/me.c``);
- ``co-simulation``: every model-exchange component switched to its FMU's
  co-simulation interface (``components.C.interface``; skipped when an FMU
  has none), the FMU stepping itself;
- ``python``: the scenario in the Python loop (``Execution(native=False)``,
  as ``AUV_NATIVE_LOOP=0``), what model exchange cost before the compiled
  stepper; run once, it is the slow one.

The first two alternate, best of ``repeat``.  Another model-exchange FMU
(the project's plant, one of a user's) is a scenario away:
``auv-cosim benchmark --me-scenario FILE``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import CosimError
from ..master import CosimResult, Execution
from ..progress import progress_bar
from ..scenario import apply_overrides, load_scenario

#: the default case, in a checkout (examples/ is not installed)
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "examples" / "TEST3-CActuator.toml"
#: the runs, as the report names them
LABELS = {"compiled": "model exchange, compiled loop",
          "co-simulation": "the same FMUs as co-simulation",
          "python": "model exchange, Python loop"}


def _case(scenario: str | Path, stop: float, interface: dict[str, str] | None = None) -> Any:
    """The scenario stopping at ``stop``, the components of ``interface``
    switched to the interface it gives them (loaded anew: overrides change
    the scenario they are applied to)."""
    sets: dict[str, Any] = {"experiment.stop": stop}
    sets.update({f"components.{n}.interface": i for n, i in (interface or {}).items()})
    return apply_overrides(load_scenario(scenario), sets)


def _run(sc: Any, native: bool = True) -> CosimResult:
    return Execution(sc.components, sc.connections, sc.settings, sc.events, native=native).run()


def model_exchange_components(scenario: str | Path) -> list[str]:
    """The components of ``scenario`` the master integrates; a CosimError
    when it cannot be loaded or has none."""
    names = [c.name for c in load_scenario(scenario).components
             if c.interface == "model-exchange"]
    if not names:
        raise CosimError(f"{scenario}: no component has interface = \"model-exchange\"; the "
                         f"model-exchange benchmark needs one")
    return names


def run_me_benchmark(scenario: str | Path = DEFAULT_SCENARIO, stop: float = 20.0,
                     repeat: int = 3) -> dict[str, Any]:
    """The figures of the case (see the module's docstring)."""
    names = model_exchange_components(scenario)
    interfaces: dict[str, dict[str, str] | None] = {
        "compiled": None, "co-simulation": {n: "co-simulation" for n in names}}
    why_no_cs = None
    try:  # warms the compiled loop and the FMUs' caches too
        _run(_case(scenario, 0.01, interfaces["co-simulation"]))
    except CosimError as exc:
        interfaces.pop("co-simulation")
        why_no_cs = str(exc).splitlines()[0]
    _run(_case(scenario, 0.01))
    runs: dict[str, list[CosimResult]] = {k: [] for k in interfaces}
    with progress_bar(repeat * len(interfaces) + 1, "model-exchange benchmark", "run") as bar:
        for _ in range(repeat):
            for kind, interface in interfaces.items():
                runs[kind].append(_run(_case(scenario, stop, interface)))
                bar.update()
        python = _run(_case(scenario, stop), native=False)
        bar.update()
    best = {k: min(rs, key=lambda r: r.stats["loop_s"]) for k, rs in runs.items()}
    best["python"] = python
    loop = {k: r.stats["loop_s"] for k, r in best.items()}
    steps = best["compiled"].stats["steps"]
    return {
        "benchmark": f"{Path(scenario).name}: model exchange ({', '.join(names)}) integrated "
                     f"by the master",
        "scenario": str(scenario),
        "t_end_s": stop,
        "steps": steps,
        "repeat": repeat,
        "loops": {k: r.stats["loop"] for k, r in best.items()},
        "python_loop_reason": best["compiled"].stats["python_loop_reason"],
        "loop_s": loop,
        "loop_all_s": {k: [r.stats["loop_s"] for r in rs] for k, rs in runs.items()},
        "us_per_step": {k: s / steps * 1e6 for k, s in loop.items()},
        "compiled_over_cosimulation": (loop["compiled"] / loop["co-simulation"]
                                       if "co-simulation" in loop else None),
        "python_over_compiled": loop["python"] / loop["compiled"],
        "no_cosimulation_because": why_no_cs,
    }


def main(scenario: str | Path = DEFAULT_SCENARIO, stop: float = 20.0,
         repeat: int = 3) -> dict[str, Any] | None:
    """Print the figures (None, with the reason printed, when the case cannot run)."""
    try:
        r = run_me_benchmark(scenario, stop, repeat)
    except CosimError as exc:
        remedy = (" (the default case's C FMUs are built by python tests/cfmus/cbuild.py)"
                  if Path(scenario) == DEFAULT_SCENARIO else "")
        print(f"model-exchange benchmark skipped: {exc}{remedy}")
        return None
    print(f"{r['benchmark']}: {r['steps']} steps, stepping time (best of {r['repeat']} "
          f"alternating runs; the Python loop once)")
    if r["python_loop_reason"]:
        print(f"  (the compiled loop did not run: {r['python_loop_reason']})")
    for kind, label in LABELS.items():
        if kind in r["loop_s"]:
            print(f"  {label:<32} {r['loop_s'][kind]:7.2f} s  {r['us_per_step'][kind]:7.1f} us/step")
    if r["compiled_over_cosimulation"] is not None:
        print(f"  model exchange in the compiled loop takes {r['compiled_over_cosimulation']:.2f}x "
              f"the co-simulation FMUs' time, {r['python_over_compiled']:.0f}x less than in the "
              f"Python loop")
    else:
        print(f"  (no co-simulation run: {r['no_cosimulation_because']})")
    return r
