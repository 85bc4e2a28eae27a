"""What one run of a sweep or a campaign simulates, with settings by their
``--set`` names and results under the scenario's signal names: a scenario
through its FMUs (:class:`ScenarioSystem`) or the monolithic model of a
TEST (:class:`MonolithicSystem`)."""
from __future__ import annotations

import copy
import hashlib
import json
import os
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import CosimError

#: the monolithic model's results under the scenario's signal names
MONOLITHIC_SIGNALS = {
    "plant.r": "r", "plant.quat": "quat", "plant.nu": "nu", "actuator.tau": "tau",
    "controller.cmd": "cmd", "controller.sigma": "sigma", "controller.e_r": "e_r",
    "controller.eta_tilde": "eta_tilde", "trajectory.r_d": "r_d", "trajectory.q_d": "q_d",
}
#: scenario settings that are the monolithic model's own, under its names
_MONOLITHIC_SETTINGS = {"experiment.step": "Ts", "experiment.stop": "t_end",
                        "experiment.output_interval": "output_interval",
                        "experiment.max_steps": "max_steps"}
#: how the monolithic model integrates: its method, not the problem it solves
_MONOLITHIC_METHOD = {"plant.solver": "integrator", "plant.substeps": "substeps",
                      "plant.rtol": "rtol", "plant.atol": "atol"}
#: component parameters of the scenario -> parameter groups of the monolithic model
_MONOLITHIC_GROUPS = {"plant": "vehicle", "actuator": "actuator", "controller": "controller",
                      "trajectory": "trajectory", "disturbance": "disturbance"}
#: parameters whose FMU name differs from the monolithic field's
_MONOLITHIC_FIELDS = {"controller.lambda": "controller.lam"}


class SystemSettingError(CosimError):
    """A system that cannot take a setting it was given."""


@dataclass
class Outcome:
    """What one run gave: its result (co-simulated or monolithic, as far as it
    got), why it failed if it did, and its cost."""

    result: Any
    failure: str | None
    wall_time: float
    steps: int | None = None
    fmu_calls: int | None = None
    fmu_time: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return np.asarray(self.result.t, float) if self.result is not None else np.zeros(0)

    def signal(self, name: str) -> np.ndarray | None:
        """Recorded signal ``name`` (samples x elements), None when not recorded."""
        res = self.result
        if res is None:
            return None
        if hasattr(res, "names"):
            try:
                v = np.asarray(res[name], float)
            except KeyError:
                return None
        else:
            attr = MONOLITHIC_SIGNALS.get(name)
            if attr is None:
                return None
            v = np.asarray(getattr(res, attr), float)
        return v.reshape(len(v), -1) if len(v) else v.reshape(0, v.shape[1] if v.ndim > 1 else 1)

    def unit(self, name: str) -> str | None:
        """The unit its FMU declares for signal ``name`` (a vector's first element's)."""
        res = self.result
        if not hasattr(res, "unit"):
            return None
        for n in (name, f"{name}[1]"):
            try:
                return res.unit(n) or None
            except (ValueError, IndexError):
                continue
        return None


def _digest(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def canonical(obj: Any) -> str:
    """``obj`` as JSON text that is the same for the same value."""
    return json.dumps(obj, sort_keys=True, default=str)


class ScenarioSystem:
    """A scenario file, loaded once, with the ``--set`` values every run shares."""

    kind = "co-simulation"

    def __init__(self, path: str | Path, sets: Mapping[str, Any] | None = None,
                 fmu_dir: str | Path | None = None, scenario: Any = None) -> None:
        from ..scenario import apply_overrides, load_scenario

        self.path = str(path)
        self.scenario = scenario if scenario is not None else load_scenario(
            path, fmu_dir=Path(fmu_dir) if fmu_dir is not None else None)
        self.sets = dict(sets or {})
        if self.sets:  # a bad --set is refused here, once, with where it was given
            apply_overrides(copy.deepcopy(self.scenario), self.sets)

    @property
    def name(self) -> str:
        return Path(self.path).stem

    def with_sets(self, extra: Mapping[str, Any]) -> "ScenarioSystem":
        return ScenarioSystem(self.path, {**self.sets, **extra}, scenario=self.scenario)

    def describe(self) -> dict[str, Any]:
        """What its runs depend on, for a manifest: the file, the ``--set`` values
        and a digest of the description and of every FMU file."""
        sc = self.scenario
        comps = [{**asdict(c), "fmu": _digest(c.fmu)} for c in sc.components]
        text = canonical({"components": comps, "connections": sc.connections,
                           "settings": asdict(sc.settings),
                           "events": [asdict(e) for e in sc.events]})
        return {"kind": self.kind, "scenario": self.path, "set": self.sets,
                "digest": hashlib.sha256(text.encode()).hexdigest()}

    def settings_with(self, overrides: Mapping[str, Any]) -> Any:
        return self.scenario_with(overrides).settings

    def scenario_with(self, overrides: Mapping[str, Any],
                      record: Sequence[str] | None = None) -> Any:
        """A copy of the scenario with the shared ``--set`` values, ``overrides``
        and ``record`` as the recorded signals."""
        from ..scenario import apply_overrides

        sets = {**self.sets, **overrides}
        if record is not None:
            sets["experiment.record"] = list(record)
        return apply_overrides(copy.deepcopy(self.scenario), sets)

    def check(self, overrides: Mapping[str, Any], record: Sequence[str] | None = None) -> None:
        """Build a run's system without stepping it: a bad setting or signal is
        refused here, with where it was given."""
        from ..master import Execution
        from ..scenario.files import located
        from ..system import SystemStructureError

        sc = self.scenario_with(overrides, record)
        try:
            Execution(sc.components, sc.connections, sc.settings, sc.events).close()
        except SystemStructureError as exc:
            raise located(exc, sc.path, {**self.sets, **overrides}) from None

    def fmu_files(self) -> dict[str, bytes]:
        """The scenario's FMU files by their paths, for workers on other machines."""
        return {c.fmu: Path(c.fmu).read_bytes() for c in self.scenario.components}

    def nominal(self, key: str) -> Any:
        """Parameter ``key`` (``plant.W``) without overrides: the ``--set`` value,
        the scenario's or the FMU's declared start."""
        if key in self.sets:
            return self.sets[key]
        comp_name, _, var = key.partition(".")
        spec = next((c for c in self.scenario.components if c.name == comp_name), None)
        if spec is None or not var:
            names = ", ".join(c.name for c in self.scenario.components)
            raise SystemSettingError(f"{key}: no component {comp_name!r} in {self.path} "
                                     f"(components: {names}); a parameter is component.name")
        if var in spec.parameters:
            return spec.parameters[var]
        return declared_start(spec, var)

    def simulate(self, overrides: Mapping[str, Any], record: Sequence[str] | None = None,
                 fmus: Mapping[str, bytes] | None = None) -> Outcome:
        """Co-simulate with ``overrides`` (``fmus``: :meth:`fmu_files` sent
        here); a fault is the outcome's ``failure``."""
        from ..master import CallTimer, Execution, Interrupted, SimulationError

        sc = self.scenario_with(overrides, record)
        if fmus:
            sc = localized(sc, fmus)
        t0 = time.perf_counter()
        ex = Execution(sc.components, sc.connections, sc.settings, sc.events)
        timer = ex.add_observer(CallTimer())
        try:
            res, failure = ex.run(), None
        except Interrupted:
            raise KeyboardInterrupt from None
        except SimulationError as exc:
            res, failure = exc.result, str(exc)
        wall = res.wall_time if res.wall_time else time.perf_counter() - t0
        res.stats["fmu_calls"] = timer.calls
        return Outcome(res, failure, wall, steps=res.stats.get("steps"),
                       fmu_calls=timer.calls, fmu_time=timer.seconds,
                       extra={"loop": res.stats.get("loop")})


    def warm(self) -> None:
        """Two macro steps in this process, so that a worker's first run is
        timed as its others (a failure here is each run's to report)."""
        st = self.settings_with({})
        try:
            self.simulate({"experiment.stop": st.start + 2 * st.step,
                           "experiment.output_interval": None}, record=[])
        except Exception:  # noqa: BLE001 - the runs report it
            pass


def declared_start(spec: Any, var: str) -> Any:
    """The start the FMU of ``spec`` declares for ``var`` (a vector or a matrix
    as nested lists)."""
    from ..fmi import load_component
    from ..system.structure import declared_shape, vector_elements

    comp = load_component(spec.name, spec.fmu, spec.interface, spec.integrator, spec.substeps)
    try:
        shape = declared_shape(comp, var)
        if shape is None:
            why = comp.unknown_variable_message(var, "parameter")
            raise SystemSettingError(f"{spec.name}.{var}: {why}")
        if not shape:
            return comp.variables[var].start
        values = [comp.variables[n].start for n in vector_elements(comp, var)]
        return np.asarray(values, float).reshape(shape).tolist()
    finally:
        comp.free()


def localized(sc: Any, fmus: Mapping[str, bytes]) -> Any:
    """``sc`` with each FMU in ``fmus`` replaced by a copy of those bytes here
    (one per content)."""
    folder = Path(tempfile.gettempdir()) / "auv-cosim-shipped-fmus"
    folder.mkdir(parents=True, exist_ok=True)
    sc = copy.deepcopy(sc)
    for spec in sc.components:
        data = fmus.get(spec.fmu)
        if data is None:
            continue
        digest = hashlib.sha256(data).hexdigest()
        local = folder / f"{digest}-{Path(spec.fmu).name}"
        if not (local.exists() and local.stat().st_size == len(data)):
            tmp = local.with_name(f"{local.name}.{os.getpid()}.tmp")
            tmp.write_bytes(data)
            os.replace(tmp, local)
        spec.fmu = str(local)
    return sc


def monolithic_overrides(sets: Mapping[str, Any]) -> dict[str, Any]:
    """Scenario settings (``--set`` names) as the monolithic model's
    (``experiment.step -> Ts``, ``plant.W -> vehicle.W``); its own names pass,
    one it has no counterpart of is refused by name."""
    out: dict[str, Any] = {}
    for key, value in sets.items():
        if key in _MONOLITHIC_SETTINGS or key in _MONOLITHIC_METHOD:
            out[{**_MONOLITHIC_SETTINGS, **_MONOLITHIC_METHOD}[key]] = value
        elif key == "actuator.solver":
            raise SystemSettingError(f"{key}: the monolithic model integrates the actuator "
                                     f"with the plant (plant.solver sets both)")
        elif key == "experiment.record":
            continue  # it records every signal
        elif key == "experiment.start":
            if value != 0:
                raise SystemSettingError(f"{key}={value}: the monolithic model starts at 0 s")
        elif key.startswith("experiment."):
            raise SystemSettingError(
                f"{key}: the monolithic model has no such setting (it integrates the plant "
                f"and the actuator together and samples the controller; settings: "
                f"{', '.join(_MONOLITHIC_SETTINGS)})")
        elif "." in key and key.split(".", 1)[0] in _MONOLITHIC_GROUPS:
            comp, name = key.split(".", 1)
            if "[" in name:
                raise SystemSettingError(f"{key}: the monolithic model sets whole vectors; "
                                         f"give {comp}.{name.split('[')[0]} = [...]")
            out[_MONOLITHIC_FIELDS.get(key, f"{_MONOLITHIC_GROUPS[comp]}.{name}")] = value
        else:
            out[key] = value
    return out


def problem_settings(sets: Mapping[str, Any]) -> dict[str, Any]:
    """The settings of ``sets`` that say what problem a run solves (step,
    stop, recording, parameters), not how it is computed (the algorithm,
    the plant's solver, a component's interface, integrator, substeps, rate,
    feedthrough): what a monolithic reference takes from a co-simulated run."""
    from ..scenario.files import COMPONENT_SETTINGS

    keep = set(_MONOLITHIC_SETTINGS) | {"experiment.start"}

    def how(k: str) -> bool:
        parts = k.split(".")
        return (k.startswith("experiment.") or k in _MONOLITHIC_METHOD or k == "actuator.solver"
                or (len(parts) == 3 and parts[0] == "components"
                    and parts[2] in COMPONENT_SETTINGS))

    return {k: v for k, v in sets.items() if k in keep or not how(k)}


class MonolithicSystem:
    """The monolithic model of a TEST, with the settings every run shares."""

    kind = "monolithic"

    def __init__(self, test: str, sets: Mapping[str, Any] | None = None) -> None:
        from ..reference.experiments import experiment

        self.test = test
        self.sets = dict(sets or {})
        experiment(test, monolithic_overrides(self.sets))  # refused here, once

    @property
    def name(self) -> str:
        return f"monolithic {self.test}"

    def with_sets(self, extra: Mapping[str, Any]) -> "MonolithicSystem":
        return MonolithicSystem(self.test, {**self.sets, **extra})

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "test": self.test, "set": self.sets}

    def experiment(self, overrides: Mapping[str, Any]) -> Any:
        from ..reference.experiments import experiment

        return experiment(self.test, monolithic_overrides({**self.sets, **overrides}))

    def settings_with(self, overrides: Mapping[str, Any]) -> Any:
        """The run's step, stop and recording interval as experiment settings."""
        from ..system import Settings

        ex = self.experiment(overrides)
        return Settings(stop=ex.t_end, step=ex.Ts, output_interval=ex.output_interval)

    def check(self, overrides: Mapping[str, Any], record: Sequence[str] | None = None) -> None:
        self.experiment(overrides)
        missing = [s for s in record or () if s not in MONOLITHIC_SIGNALS]
        if missing:
            raise SystemSettingError(f"{', '.join(missing)}: not a signal of the monolithic model "
                               f"(signals: {', '.join(MONOLITHIC_SIGNALS)})")

    def nominal(self, key: str) -> Any:
        """Parameter ``key`` (``plant.W`` or ``vehicle.W``) in this TEST."""
        ex = self.experiment({})
        name = next(iter(monolithic_overrides({key: None})))
        group, _, fld = name.partition(".")
        params = getattr(ex, group, None) if fld else None
        if params is None or not hasattr(params, fld):
            raise SystemSettingError(f"{key}: the monolithic model has no parameter {name}")
        value = getattr(params, fld)
        return value.tolist() if isinstance(value, np.ndarray) else value

    def warm(self) -> None:
        warm_monolithic()

    def simulate(self, overrides: Mapping[str, Any], record: Sequence[str] | None = None,
                 fmus: Mapping[str, bytes] | None = None) -> Outcome:
        """Run the monolithic model (it records every signal)."""
        from ..reference.monolithic import simulate

        res = simulate(self.experiment(overrides))
        return Outcome(res, res.failure, res.wall_time, steps=res.stats.get("steps"),
                       extra={"rejected": res.stats.get("rejected"),
                              "integrator": res.stats.get("integrator")})


def warm_monolithic() -> None:
    """Load the compiled monolithic kernel here, so that a first run is timed as the others."""
    from ..reference.monolithic import simulate

    simulate("TEST3", t_end=2 * 2e-4)


def load_system(text: str, sets: Mapping[str, Any] | None = None,
                fmu_dir: str | Path | None = None) -> ScenarioSystem | MonolithicSystem:
    """``monolithic:TEST3`` or the path of a scenario file, as a system."""
    if text.startswith("monolithic:"):
        return MonolithicSystem(text.split(":", 1)[1], sets)
    return ScenarioSystem(text, sets, fmu_dir)
