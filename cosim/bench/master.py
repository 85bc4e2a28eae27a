"""Speed of the co-simulation master against a minimal hand-written loop.

All runs step the same five FMUs (TEST 3, Jacobi, the paper's macro step)
through the same raw FMI calls with preallocated ctypes arrays.  The master
runs in its compiled loop (the default), with TEST 3's recording (48
signals every 1 ms, in memory), with that recording written to CSV and
``.npz`` as ``auv-cosim run`` does, and without recording; with the FMI 3.0
versions of the five FMUs (array ports, ``examples/TEST3-fmi3.toml``) in
place of the FMI 2.0 ones; and in its Python loop.  The hand loop has no recording, no checks and no generality.  One
more compiled run with a timer around every FMU call (taken inside the
compiled loop) gives the share of wall time spent inside the FMUs, and so
the master's own cost a step.

``python -m cosim.bench.master [--stop S] [--repeat N] [--json FILE]`` runs
this part alone; ``auv-cosim benchmark`` runs it after the monolithic
reference.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

from ..fmi import load_component
from ..master import CallTimer, CosimResult, Execution
from ..progress import progress_bar
from ..reference.monolithic import simulate
from ..scenario import apply_overrides, ensure_project_fmus, load_scenario, scenarios_dir

SCENARIO = scenarios_dir() / "TEST3.toml"


def hand_loop(fmu_dir: Path, stop: float, h: float = 2e-4) -> float:
    """The loop a user would write by hand over the raw FMI calls (batched
    value references, no checks); returns its wall time (s)."""
    names = {"trajectory": "Trajectory", "disturbance": "Disturbance",
             "controller": "SMController", "actuator": "Actuator", "plant": "AUVPlant"}
    c = {k: load_component(k, fmu_dir / f"{v}.fmu") for k, v in names.items()}
    ports = {
        "trajectory": ([], [f"{n}[{i}]" for n, m in (("r_d", 3), ("r_d_dot", 3), ("q_d", 4),
                                                     ("omega_d", 3)) for i in range(1, m + 1)]),
        "disturbance": ([], [f"delta[{i}]" for i in range(1, 7)]),
        "controller": ([f"{n}[{i}]" for n, m in (("r", 3), ("quat", 4), ("nu", 6), ("r_d", 3),
                                                 ("r_d_dot", 3), ("q_d", 4), ("omega_d", 3))
                        for i in range(1, m + 1)], [f"cmd[{i}]" for i in range(1, 7)]),
        "actuator": ([f"cmd[{i}]" for i in range(1, 7)], [f"tau[{i}]" for i in range(1, 7)]),
        "plant": ([f"tau[{i}]" for i in range(1, 7)] + [f"delta[{i}]" for i in range(1, 7)],
                  [f"{n}[{i}]" for n, m in (("r", 3), ("quat", 4), ("nu", 6))
                   for i in range(1, m + 1)]),
    }
    for k, comp in c.items():
        comp.instantiate(logging=False)
        comp.setup(0.0, stop)
    c["trajectory"].set_value("profile", "A")
    for comp in c.values():
        comp.enter_initialization()
    for comp in c.values():
        comp.exit_initialization()
    bi = {k: c[k].buffer(ports[k][0]) for k in c if ports[k][0]}
    bo = {k: c[k].buffer(ports[k][1]) for k in c}
    # one batched FMI call each, with its arguments bound once
    gets = [c[k].raw_reader(bo[k]) for k in ("trajectory", "disturbance", "plant", "actuator")]
    set_ctrl, get_ctrl = c["controller"].raw_writer(bi["controller"]), c["controller"].raw_reader(bo["controller"])
    set_act, set_plant = c["actuator"].raw_writer(bi["actuator"]), c["plant"].raw_writer(bi["plant"])
    steps = [c[k].raw_stepper() for k in ("trajectory", "disturbance", "controller", "actuator",
                                          "plant")]
    ci, ai, pi = bi["controller"].values, bi["actuator"].values, bi["plant"].values
    plant, traj = bo["plant"].values, bo["trajectory"].values
    ctrl, act, dist = bo["controller"].values, bo["actuator"].values, bo["disturbance"].values
    n = int(round(stop / h))
    t0 = time.perf_counter()
    for k in range(n):
        t = k * h
        for get in gets:
            get()
        ci[0:13] = plant
        ci[13:26] = traj
        set_ctrl()
        get_ctrl()
        ai[:] = ctrl
        set_act()
        pi[0:6] = act
        pi[6:12] = dist
        set_plant()
        for step in steps:
            step(t, h, 1)
    wall = time.perf_counter() - t0
    for comp in c.values():
        comp.terminate()
        comp.free()
    return wall


#: the master's runs: name -> (compiled loop, recording, writing files, the
#: FMI 3.0 versions of the FMUs)
VARIANTS = {
    "native": (True, True, False, False),
    "native_files": (True, True, True, False),
    "native_no_recording": (True, False, False, False),
    "native_fmi3": (True, True, False, True),
    "python": (False, True, False, False),
}

#: TEST 3 with the FMI 3.0 versions swapped in, as examples/TEST3-fmi3.toml does
FMI3_VERSIONS = "".join(f'[components.{c}]\nfmu = "{m}-fmi3"\n' for c, m in (
    ("trajectory", "Trajectory"), ("disturbance", "Disturbance"), ("controller", "SMController"),
    ("actuator", "Actuator"), ("plant", "AUVPlant")))


def _execution(fmu_dir: Path, stop: float, native: bool = True, record: bool = True,
               out_dir: Path | None = None, fmi3: bool = False) -> Execution:
    sets: dict[str, Any] = {"experiment.stop": stop}
    if not record:
        sets["experiment.record"] = []
    if fmi3:
        sc = load_scenario(text=f"extends = {str(SCENARIO)!r}\n{FMI3_VERSIONS}", fmu_dir=fmu_dir)
    else:
        sc = load_scenario(SCENARIO, fmu_dir=fmu_dir)
    return Execution.from_scenario(apply_overrides(sc, sets), out_dir=out_dir, native=native)


def _master_run(fmu_dir: Path, stop: float, variant: str) -> CosimResult:
    native, record, files, fmi3 = VARIANTS[variant]
    if not files:
        return _execution(fmu_dir, stop, native, record, fmi3=fmi3).run()
    with tempfile.TemporaryDirectory(prefix="auv2sm-bench-") as out:
        return _execution(fmu_dir, stop, native, record, Path(out), fmi3).run()


def _timed_master(fmu_dir: Path, stop: float, fmi3: bool = False) -> tuple[float, float, int]:
    """Master run with a timer around every FMU call: (loop wall, inside FMUs, calls)."""
    ex = _execution(fmu_dir, stop, fmi3=fmi3)
    timer = ex.add_observer(CallTimer())
    res = ex.run()
    return res.stats["loop_s"], timer.seconds, timer.calls


def run_cosim_benchmark(fmu_dir: Path, stop: float = 20.0, repeat: int = 3) -> dict[str, Any]:
    # warm the compiled kernels, the compiled loop and the FMU caches first
    for variant in VARIANTS:
        _master_run(fmu_dir, 0.01, variant)
    hand_loop(fmu_dir, 0.01)
    # alternate the runs so that a noisy spell of a shared machine hits all;
    # the best of each is compared
    runs: dict[str, list[CosimResult]] = {v: [] for v in VARIANTS}
    hands = []
    with progress_bar(repeat * (len(VARIANTS) + 1), "co-simulation benchmark", "run") as bar:
        for _ in range(repeat):
            for variant in VARIANTS:
                runs[variant].append(_master_run(fmu_dir, stop, variant))
                bar.update()
            hands.append(hand_loop(fmu_dir, stop))
            bar.update()
    best = {v: min(rs, key=lambda r: r.stats["loop_s"]) for v, rs in runs.items()}
    loop = {v: r.stats["loop_s"] for v, r in best.items()}
    hand = min(hands)
    master = best["native"]
    timed_wall, inside, calls = _timed_master(fmu_dir, stop)
    timed3_wall, inside3, _ = _timed_master(fmu_dir, stop, fmi3=True)
    mono = simulate("TEST3", t_end=stop)
    steps = master.stats["steps"]
    return {
        "benchmark": "co-simulation TEST3, 5 FMUs, Jacobi, macro step 0.2 ms",
        "t_end_s": stop,
        "steps": steps,
        "repeat": repeat,
        "master_loop": master.stats["loop"],
        "python_loop_reason": master.stats["python_loop_reason"],
        "fmi3_loop": best["native_fmi3"].stats["loop"],
        "fmi3_python_loop_reason": best["native_fmi3"].stats["python_loop_reason"],
        "fmi3_over_fmi2": loop["native_fmi3"] / loop["native"],
        "fmi3_master_own_us_per_step": (timed3_wall - inside3) / steps * 1e6,
        "fmi3_inside_fmus_us_per_step": inside3 / steps * 1e6,
        "inside_fmus_us_per_step": inside / steps * 1e6,
        "master_wall_s": master.wall_time,
        "master_real_time_factor": stop / master.wall_time,
        "master_us_per_step": master.wall_time / steps * 1e6,
        "master_loop_s": loop["native"],
        "master_initialization_s": master.stats["initialization_s"],
        "loop_s": loop,
        "loop_us_per_step": {v: s / steps * 1e6 for v, s in loop.items()},
        "loop_all_s": {v: [r.stats["loop_s"] for r in rs] for v, rs in runs.items()},
        "hand_loop_wall_s": hand,
        "hand_loop_us_per_step": hand / steps * 1e6,
        "hand_loop_all_s": hands,
        "master_over_hand_loop": loop["native"] / hand,
        "over_hand_loop": {v: s / hand for v, s in loop.items()},
        "recording_over_no_recording": loop["native"] / loop["native_no_recording"],
        "fmu_call_share": inside / timed_wall,
        "fmu_calls_per_step": calls / steps,
        "master_own_us_per_step": (timed_wall - inside) / steps * 1e6,
        "monolithic_wall_s": mono.wall_time,
        "cosim_over_monolithic": master.wall_time / mono.wall_time,
    }


#: how the report names the runs
LABELS = {"native": "compiled loop, recording", "native_files": "compiled loop, to CSV + npz",
          "native_no_recording": "compiled loop, no recording",
          "native_fmi3": "compiled loop, FMI 3.0 FMUs",
          "python": "Python loop, recording"}


def main(fmu_dir: Path, stop: float = 20.0, repeat: int = 3) -> dict[str, Any]:
    r = run_cosim_benchmark(fmu_dir, stop, repeat)
    print(f"{r['benchmark']}: {r['steps']} steps, stepping time best of {r['repeat']} "
          f"alternating runs")
    if r["python_loop_reason"]:
        print(f"  (the compiled loop did not run: {r['python_loop_reason']})")
    for v, label in LABELS.items():
        print(f"  master, {label:<28} {r['loop_s'][v]:7.2f} s  "
              f"{r['loop_us_per_step'][v]:7.1f} us/step  {r['over_hand_loop'][v]:.3f} x hand loop")
    print(f"  hand loop{'':<29} {r['hand_loop_wall_s']:7.2f} s  "
          f"{r['hand_loop_us_per_step']:7.1f} us/step")
    print(f"  recording costs {100 * (r['recording_over_no_recording'] - 1):+.1f} % of the "
          f"compiled loop's time")
    if r["fmi3_python_loop_reason"]:
        print(f"  (the FMI 3.0 FMUs ran in the Python loop: {r['fmi3_python_loop_reason']})")
    print(f"  the FMI 3.0 versions (arrays) step in {r['fmi3_over_fmi2']:.2f} x the time of the "
          f"FMI 2.0 ones (scalars); inside the FMUs {r['fmi3_inside_fmus_us_per_step']:.2f} "
          f"against {r['inside_fmus_us_per_step']:.2f} us a step, the master's own work "
          f"{r['fmi3_master_own_us_per_step']:.2f} against {r['master_own_us_per_step']:.2f} us")
    print(f"  master (compiled)  {r['master_wall_s']:.2f} s with initialization, real-time "
          f"factor {r['master_real_time_factor']:.2f}")
    print(f"  inside FMUs  {100 * r['fmu_call_share']:.0f} % of the compiled loop's time "
          f"({r['fmu_calls_per_step']:.0f} calls a step); the master's own work "
          f"{r['master_own_us_per_step']:.2f} us a step")
    print(f"  monolithic   {r['monolithic_wall_s']:.2f} s (co-simulation is "
          f"{r['cosim_over_monolithic']:.1f}x slower)")
    return r


def _cli(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m cosim.bench.master",
        description="Time TEST 3 through the five FMUs: the master's compiled loop (with and "
                    "without recording, writing files, with the FMI 3.0 versions of the FMUs) and "
                    "Python loop against a hand-written "
                    "loop; prints the figures, writes them as JSON.")
    parser.add_argument("--stop", type=float, default=20.0, help="simulated time (s), default 20")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs of each (best is kept)")
    parser.add_argument("--json", default="results/master_benchmark.json",
                        help="JSON output file (default results/master_benchmark.json)")
    args = parser.parse_args(argv)
    r = main(ensure_project_fmus(), args.stop, args.repeat)
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(r, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(_cli())
