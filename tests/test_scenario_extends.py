"""A scenario that extends another: a component table naming another FMU
replaces the inherited component whole, one with the same FMU is merged
into it, ``replace`` says it outright; what the parent wrote for the FMU
that was replaced is refused with its line, the variable and the remedy."""
import contextlib
import io
import os
import re
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.master import Execution
from cosim.scenario import ScenarioError, apply_overrides, load_scenario

from conftest import SCENARIOS

SCENARIO_PAGE = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"
TEST3 = SCENARIOS / "TEST3.toml"
#: TEST 3's connections without the two of the actuator
OTHER_CONNECTIONS = [
    "trajectory.r_d -> controller.r_d", "trajectory.r_d_dot -> controller.r_d_dot",
    "trajectory.q_d -> controller.q_d", "trajectory.omega_d -> controller.omega_d",
    "plant.r -> controller.r", "plant.quat -> controller.quat", "plant.nu -> controller.nu",
    "disturbance.delta -> plant.delta",
]


def page_swap_example() -> str:
    """The TOML of "Swapping in your own FMU" in docs/scenarios.md."""
    text = SCENARIO_PAGE.read_text()
    section = text[text.index("## Swapping in your own FMU"):]
    return re.search(r"```toml\n(.*?)```", section, flags=re.DOTALL).group(1)


def write(folder: Path, text: str, name: str = "swap.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text)
    return path


def line_of(path: Path, needle: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if needle in line)


def specs(path: Path, fmu_dir: Path) -> dict:
    return {c.name: c for c in load_scenario(path, fmu_dir=fmu_dir).components}


def run_file(path: Path, fmu_dir: Path, **settings):
    sc = load_scenario(path, fmu_dir=fmu_dir)
    sc = apply_overrides(sc, {f"experiment.{k}": v for k, v in settings.items()})
    return Execution(sc.components, sc.connections, sc.settings, sc.events).run()


def refused(fmu_dir: Path, path: Path, monkeypatch) -> str:
    """``auv-cosim run path``: exit code 2 and one error line, returned."""
    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["run", str(path), "--out", str(path.parent / "out"), "--no-plots",
                   "--set", "experiment.stop=0.002"])
    assert rc == 2, err.getvalue()
    lines = [line for line in err.getvalue().splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in err.getvalue(), err.getvalue()
    return lines[0]


# -- replacing and merging -------------------------------------------------------------


def test_the_pages_swap_example_runs_with_a_c_actuator_and_its_own_parameters_only(
        fmu_dir, tmp_path):
    """The example of docs/scenarios.md with the C actuator (model exchange, dopri5) for
    MyActuator.fmu: its table is all the component has, so H[1] = -4 and
    the other poles are the FMU's defaults (-2).  The pythonfmu Actuator with
    H = [-4, -2, ...] (a same-FMU override, merged) gives the same forces to
    1e-9 N over 0.3 s (the bound of the plain swap in test_cosim.py), and
    H[1] = -2 would be off by more than 0.1 N."""
    text = page_swap_example()
    assert 'fmu = "MyActuator.fmu"' in text and 'extends = "TEST3.toml"' in text
    swap = write(tmp_path, text.replace('"TEST3.toml"', f'"{TEST3}"')
                 .replace('"MyActuator.fmu"', f'"{fmu_dir / "CActuator.fmu"}"'))
    actuator = specs(swap, fmu_dir)["actuator"]
    assert actuator.parameters == {"H[1]": -4.0} and actuator.interface == "model-exchange"
    same = write(tmp_path, f'extends = "{TEST3}"\n[components.actuator]\n'
                           'parameters = { H = [-4.0, -2.0, -2.0, -2.0, -2.0, -2.0] }\n',
                 "same.toml")
    assert specs(same, fmu_dir)["actuator"].fmu == str(fmu_dir / "Actuator.fmu")
    res = run_file(swap, fmu_dir, stop=0.3, output_interval=2e-4)
    ref = run_file(same, fmu_dir, stop=0.3, output_interval=2e-4)
    old = run_file(TEST3, fmu_dir, stop=0.3, output_interval=2e-4)
    assert np.array_equal(res.t, ref.t) and len(res.t) == 1501
    assert np.max(np.abs(res["actuator.tau"] - ref["actuator.tau"])) < 1e-9
    assert np.max(np.abs(res["plant.r"] - ref["plant.r"])) < 1e-12
    assert np.max(np.abs(res["actuator.tau"][:, 0] - old["actuator.tau"][:, 0])) > 0.1


def test_an_fmu_with_other_names_replaces_the_component_and_runs_with_its_parameters(
        fmu_dir, tmp_path):
    """The gain FMU (parameters k and c, ports u and y) for the actuator of
    TEST 3: none of the Actuator's H reaches it, and with the connections and
    the record written anew it runs, y = k cmd[1] + c at every point."""
    conns = ",\n    ".join(f'"{c}"' for c in OTHER_CONNECTIONS +
                          ["controller.cmd[1] -> actuator.u", "actuator.y -> plant.tau[1]"])
    swap = write(tmp_path, f'extends = "{TEST3}"\nconnections = [\n    {conns},\n]\n'
                           '[experiment]\nrecord = ["controller.cmd", "actuator.y", '
                           '"plant.tau[1]", "plant.r"]\n'
                           f'[components.actuator]\nfmu = "{fmu_dir / "CGain.fmu"}"\n'
                           'parameters = { k = 0.5, c = 1.0 }\n')
    assert specs(swap, fmu_dir)["actuator"].parameters == {"k": 0.5, "c": 1.0}
    res = run_file(swap, fmu_dir, stop=0.02)
    y, cmd = res["actuator.y"].ravel(), res["controller.cmd"][:, 0]
    assert np.max(np.abs(cmd)) > 100.0  # the controller commands something
    np.testing.assert_allclose(y, 0.5 * cmd + 1.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res["plant.tau[1]"].ravel(), y)


def test_a_table_with_the_same_fmu_is_merged_key_by_key(fmu_dir, tmp_path):
    """The same FMU, by name or by another spelling of its path: the child's
    keys over the parent's, parameters merged one by one."""
    cact = fmu_dir / "CActuator.fmu"
    write(tmp_path / "a", f'extends = "{TEST3}"\n[components.actuator]\n'
                          f'fmu = "{cact}"\ninterface = "model-exchange"\n'
                          'integrator = "dopri5"\nparameters = { "H[1]" = -3.0 }\n', "parent.toml")
    child_dir = tmp_path / "b"
    rel = os.path.relpath(cact, child_dir)
    child = write(child_dir, f'extends = "../a/parent.toml"\n'
                             '[components.plant]\nfmu = "AUVPlant"\n'
                             'parameters = { substeps = 2 }\n'
                             f'[components.actuator]\nfmu = "{rel}"\n'
                             'parameters = { "H[2]" = -5.0 }\n', "child.toml")
    comps = specs(child, fmu_dir)
    assert comps["plant"].parameters == {"solver": "dopri5", "substeps": 2}
    act = comps["actuator"]
    assert Path(act.fmu).resolve() == cact.resolve()
    assert act.parameters == {"H[1]": -3.0, "H[2]": -5.0}
    assert (act.interface, act.integrator) == ("model-exchange", "dopri5")


def test_replace_says_outright_whether_a_table_replaces_or_merges(fmu_dir, tmp_path):
    keep = write(tmp_path, f'extends = "{TEST3}"\n[components.actuator]\n'
                           f'fmu = "{fmu_dir / "CActuator3.fmu"}"\nreplace = false\n', "keep.toml")
    assert specs(keep, fmu_dir)["actuator"].parameters == {"H": [-2.0] * 6}
    fresh = write(tmp_path, f'extends = "{TEST3}"\n[components.plant]\nfmu = "AUVPlant"\n'
                            'replace = true\n', "fresh.toml")
    assert specs(fresh, fmu_dir)["plant"].parameters == {}
    bad = write(tmp_path, f'extends = "{TEST3}"\n[components.plant]\nfmu = "AUVPlant"\n'
                          'replace = "yes"\n', "bad.toml")
    with pytest.raises(ScenarioError, match=re.escape(
            f'{bad}:4: components.plant.replace: must be true (this table replaces the '
            f'inherited component whole) or false (it is merged into it key by key), '
            f'got "yes" (a string)')):
        load_scenario(bad, fmu_dir=fmu_dir)


def test_a_file_extending_a_replacement_merges_into_the_new_component(fmu_dir, tmp_path):
    write(tmp_path, f'extends = "{TEST3}"\n[components.actuator]\n'
                    f'fmu = "{fmu_dir / "CActuator.fmu"}"\n'
                    'parameters = { "H[1]" = -3.0 }\n', "middle.toml")
    top = write(tmp_path, 'extends = "middle.toml"\n[components.actuator]\n'
                          'parameters = { "H[2]" = -5.0 }\nrate = 2\n', "top.toml")
    act = specs(top, fmu_dir)["actuator"]
    assert act.fmu == str(fmu_dir / "CActuator.fmu")
    assert act.parameters == {"H[1]": -3.0, "H[2]": -5.0} and act.rate == 2


def test_an_fmu_path_through_a_variable_in_a_parent_is_not_taken_as_relative(
        fmu_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("AUV_TEST_CFMUS", str(fmu_dir))
    write(tmp_path / "a", f'extends = "{TEST3}"\n[components.actuator]\n'
                          'fmu = "$AUV_TEST_CFMUS/CActuator.fmu"\n', "parent.toml")
    top = write(tmp_path / "b", 'extends = "../a/parent.toml"\n')
    assert specs(top, fmu_dir)["actuator"].fmu == str(fmu_dir / "CActuator.fmu")


# -- what the parent wrote for the FMU that was replaced -------------------------------


def gain_swap(folder: Path, fmu_dir: Path, extra: str = "") -> Path:
    return write(folder, f'extends = "{TEST3}"\n{extra}[components.actuator]\n'
                         f'fmu = "{fmu_dir / "CGain.fmu"}"\nparameters = {{ k = 0.5 }}\n')


def test_an_inherited_connection_the_new_fmu_cannot_take_names_its_line_and_the_remedy(
        fmu_dir, tmp_path, monkeypatch):
    swap = gain_swap(tmp_path, fmu_dir)
    line = refused(fmu_dir, swap, monkeypatch)
    conn = "controller.cmd -> actuator.cmd"
    assert line == (
        f"error: {TEST3}:{line_of(TEST3, conn)}: connection '{conn}': component actuator "
        f"(CGain) has no variable 'cmd' (inputs: u); {swap}:{line_of(swap, 'fmu =')} "
        f"replaces component actuator whole (fmu = \"{fmu_dir / 'CGain.fmu'}\"), and this "
        f"connection is inherited from {TEST3}: write the connections in full in {swap} "
        f"(a connections list there replaces the inherited one)")


def test_an_inherited_recorded_signal_the_new_fmu_lacks_names_its_line_and_the_remedy(
        fmu_dir, tmp_path, monkeypatch):
    conns = ", ".join(f'"{c}"' for c in OTHER_CONNECTIONS + ["controller.cmd[1] -> actuator.u"])
    swap = gain_swap(tmp_path, fmu_dir, f"connections = [{conns}]\n")
    line = refused(fmu_dir, swap, monkeypatch)
    assert line.startswith(
        f"error: {TEST3}:{line_of(TEST3, 'record = [')}: experiment.record: 'actuator.tau': "
        f"component actuator (CGain) has no variable 'tau' (variables: k, c, u, y); "
        f"{swap}:{line_of(swap, 'fmu =')} replaces component actuator whole"), line
    assert line.endswith(f"and this setting is inherited from {TEST3}: give experiment.record "
                         f"in {swap}, naming the new FMU's variables (it replaces the "
                         f"inherited value)"), line


def test_a_connection_written_beside_the_replacement_gets_the_plain_message(
        fmu_dir, tmp_path, monkeypatch):
    conns = ", ".join(f'"{c}"' for c in OTHER_CONNECTIONS + ["controller.cmd -> actuator.x"])
    swap = gain_swap(tmp_path, fmu_dir, f"connections = [{conns}]\n")
    line = refused(fmu_dir, swap, monkeypatch)
    assert line == (f"error: {swap}:2: connection 'controller.cmd -> actuator.x': component "
                    f"actuator (CGain) has no variable 'x' (inputs: u)")


def test_an_inherited_event_on_a_variable_the_new_fmu_lacks_names_its_line_and_the_remedy(
        fmu_dir, tmp_path, monkeypatch):
    parent = write(tmp_path, f'extends = "{TEST3}"\n[[events]]\ntime = 0.001\n'
                             'add = { "actuator.cmd[1]" = 5.0 }\n', "parent.toml")
    conns = ", ".join(f'"{c}"' for c in OTHER_CONNECTIONS + ["controller.cmd[1] -> actuator.u"])
    swap = write(tmp_path, f'extends = "parent.toml"\nconnections = [{conns}]\n'
                           '[experiment]\nrecord = ["plant.r"]\n[components.actuator]\n'
                           f'fmu = "{fmu_dir / "CGain.fmu"}"\n')
    line = refused(fmu_dir, swap, monkeypatch)
    assert line.startswith(f"error: {parent}:2: event events[0] add actuator.cmd[1] at "
                           f"t = 0.001 s: component actuator (CGain) has no variable "
                           f"'cmd[1]'"), line
    assert line.endswith(f"{swap}:6 replaces component actuator whole (fmu = "
                         f"\"{fmu_dir / 'CGain.fmu'}\"), and this event is inherited from "
                         f"{parent}: write the [[events]] in full in {swap} (they replace the "
                         f"inherited ones)"), line
