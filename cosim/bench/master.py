"""Speed of the co-simulation master against a minimal hand-written loop.

Both step the same five FMUs (TEST 3, Jacobi, the paper's macro step) through
the same raw FMI calls with preallocated ctypes arrays; the hand loop has no
recording, no checks and no generality.  A third run of the master with a
timer around every FMU call gives the share of wall time spent inside FMUs.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from ..fmi import load_component
from ..master import CallTimer, Execution
from ..reference.monolithic import simulate
from ..scenario import apply_overrides, load_scenario

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "TEST3.toml"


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


def _execution(fmu_dir: Path, stop: float) -> Execution:
    sc = apply_overrides(load_scenario(SCENARIO, fmu_dir=fmu_dir), {"experiment.stop": stop})
    return Execution(sc.components, sc.connections, sc.settings, sc.events)


def _timed_master(fmu_dir: Path, stop: float) -> tuple[float, float, int]:
    """Master run with a timer around every FMU call: (loop wall, inside FMUs, calls)."""
    ex = _execution(fmu_dir, stop)
    timer = ex.add_observer(CallTimer())
    res = ex.run()
    return res.stats["loop_s"], timer.seconds, timer.calls


def run_cosim_benchmark(fmu_dir: Path, stop: float = 20.0, repeat: int = 3) -> dict[str, Any]:
    # warm the compiled kernels and the FMU caches first
    _execution(fmu_dir, 0.01).run()
    hand_loop(fmu_dir, 0.01)
    # alternate the two so that a noisy spell of a shared machine hits both;
    # the best of each is compared
    masters, hands = [], []
    for _ in range(repeat):
        masters.append(_execution(fmu_dir, stop).run())
        hands.append(hand_loop(fmu_dir, stop))
    master = min(masters, key=lambda r: r.stats["loop_s"])
    hand = min(hands)
    timed_wall, inside, calls = _timed_master(fmu_dir, stop)
    mono = simulate("TEST3", t_end=stop)
    steps = master.stats["steps"]
    return {
        "benchmark": "co-simulation TEST3, 5 FMUs, Jacobi, macro step 0.2 ms",
        "t_end_s": stop,
        "steps": steps,
        "master_wall_s": master.wall_time,
        "master_real_time_factor": stop / master.wall_time,
        "master_us_per_step": master.wall_time / steps * 1e6,
        "master_loop_s": master.stats["loop_s"],
        "master_loop_all_s": [r.stats["loop_s"] for r in masters],
        "hand_loop_all_s": hands,
        "repeat": repeat,
        "master_initialization_s": master.stats["initialization_s"],
        "hand_loop_wall_s": hand,
        "master_over_hand_loop": master.stats["loop_s"] / hand,
        "fmu_call_share": inside / timed_wall,
        "fmu_calls_per_step": calls / steps,
        "monolithic_wall_s": mono.wall_time,
        "cosim_over_monolithic": master.wall_time / mono.wall_time,
    }


def main(fmu_dir: Path, stop: float = 20.0) -> dict[str, Any]:
    r = run_cosim_benchmark(fmu_dir, stop)
    print(f"{r['benchmark']}: {r['steps']} steps")
    print(f"  master       {r['master_wall_s']:.2f} s, real-time factor "
          f"{r['master_real_time_factor']:.2f} ({r['master_us_per_step']:.1f} us/step)")
    print(f"  stepping     {r['master_loop_s']:.2f} s (initialization "
          f"{r['master_initialization_s']:.2f} s)")
    print(f"  hand loop    {r['hand_loop_wall_s']:.2f} s; master / hand loop (stepping, best of "
          f"{r['repeat']} each) = {r['master_over_hand_loop']:.3f}")
    print(f"  inside FMUs  {100 * r['fmu_call_share']:.0f} % of the master's wall time "
          f"({r['fmu_calls_per_step']:.0f} calls a step)")
    print(f"  monolithic   {r['monolithic_wall_s']:.2f} s (co-simulation is "
          f"{r['cosim_over_monolithic']:.1f}x slower)")
    return r
