"""Sweeps (``auv-cosim sweep``): a grid of settings of a system run on
:mod:`cosim.studies.batch`, each run measured against a :class:`Reference`
(``max_error[s]``, ``rms_error[s]`` and the ``--metric`` figures of its
stored signals), orders along the numeric axes; docs/studies.md describes
the outputs."""
from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..errors import CosimError
from .batch import (ARRAYS, Batch, BatchInterrupted, Task, add_batch_options, add_system_options,
                    check_batch_options, command, names, resume)
from .metrics import (Metric, add_metric_option, common_times, is_number, parse_metric,
                      unique_names)
from .orders import fit_series, grouped, plot_orders, plot_work_precision
from .outputs import write_json, write_parquet, write_table
from .systems import (MonolithicSystem, ScenarioSystem, canonical, load_system,
                      problem_settings)

System = ScenarioSystem | MonolithicSystem


class SweepError(CosimError):
    """A sweep that cannot run as asked."""


# -- the grid ----------------------------------------------------------------


def split_values(text: str) -> list[str]:
    """``"2e-4,1e-4"`` -> ``["2e-4", "1e-4"]``, not split inside brackets or quotes."""
    out, depth, quote, cur = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return [v for v in out if v]


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``--grid KEY=V1,V2,...`` options as axes, in their order."""
    from ..scenario import parse_value

    axes: dict[str, list[Any]] = {}
    for item in items:
        key, eq, values = item.partition("=")
        key = key.strip()
        if not (eq and key and "." in key):
            raise SweepError(f"--grid {item!r}: expected KEY=V1,V2,... with a --set name, "
                             f"e.g. experiment.step=2e-4,1e-4 or plant.solver=rk4,dopri5")
        if key in axes:
            raise SweepError(f"--grid {key}: given twice; give its values in one --grid")
        vals = [parse_value(v) for v in split_values(values)]
        if not vals:
            raise SweepError(f"--grid {item!r}: no values; give KEY=V1,V2,...")
        shown = [canonical(v) for v in vals]
        twice = sorted({v for v in shown if shown.count(v) > 1})
        if twice:
            raise SweepError(f"--grid {key}: value {twice[0]} given twice")
        axes[key] = vals
    return axes


def grid_points(axes: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the axes' values (the last axis varies fastest)."""
    keys = list(axes)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(axes[k] for k in keys))]


def numeric_axes(axes: Mapping[str, Sequence[Any]]) -> list[str]:
    """The axes an order can be fitted along: two or more positive numbers."""
    return [k for k, vs in axes.items()
            if len(vs) >= 2 and all(is_number(v) and v > 0 for v in vs)]


# -- references --------------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """What a run is compared with: ``system`` (None: the sweep's own) with
    the run's settings, then ``changes``; a monolithic one takes only the
    run's problem (:func:`problem_settings`) and the adaptive solver."""

    system: Any = None
    changes: dict[str, Any] = field(default_factory=dict)

    def of(self, system: System, overrides: Mapping[str, Any]) -> tuple[System, dict[str, Any]]:
        """The system and settings of the reference of a run."""
        ref = self.system if self.system is not None else system
        if isinstance(self.system, MonolithicSystem):
            return ref, {**problem_settings(overrides), **_timing(system, overrides),
                         "plant.solver": "adaptive", **self.changes}
        return ref, {**overrides, **self.changes}

    def describe(self) -> dict[str, Any]:
        return {"system": None if self.system is None else self.system.describe(),
                "changes": self.changes}

    def label(self) -> str:
        changes = ", ".join(f"{k}={_short(v)}" for k, v in self.changes.items())
        if self.system is None:
            return f"the same run with {changes}" if changes else "the same run"
        what = (f"monolithic {self.system.test} at the run's step (adaptive Dormand-Prince)"
                if isinstance(self.system, MonolithicSystem) else self.system.path)
        return what + (f" with {changes}" if changes else "")


def _timing(system: System, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A run's step, stop and recording interval, wherever given: what its
    monolithic reference shares."""
    st = system.settings_with(overrides)
    out = {"experiment.step": st.step, "experiment.stop": st.stop,
           "experiment.output_interval": st.output_interval}
    if st.start != 0:
        out["experiment.start"] = st.start  # refused by the monolithic model, by name
    return out


def parse_reference(items: Sequence[str], own: System, fmu_dir: Path | None = None
                    ) -> Reference | None:
    """``--reference`` options: ``KEY=VALUE`` changes, at most one of
    ``monolithic[:TEST]`` and a scenario file; None without any."""
    from ..scenario import parse_value

    changes: dict[str, Any] = {}
    system: System | None = None
    for item in items:
        key, eq, value = item.partition("=")
        if eq and "." in key and not item.endswith(".toml"):
            changes[key.strip()] = parse_value(value.strip())
            continue
        if system is not None:
            raise SweepError(f"--reference {item}: a second system for the reference; give "
                             f"one scenario file or monolithic[:TEST], and KEY=VALUE changes")
        if item == "monolithic" or item.startswith("monolithic:"):
            test = item.partition(":")[2] or _test_of(own)
            sets = problem_settings(own.sets) if isinstance(own, ScenarioSystem) else own.sets
            system = MonolithicSystem(test, sets)
        else:
            if not item.endswith(".toml"):
                raise SweepError(f"--reference {item}: expected KEY=VALUE (a setting changed "
                                 f"for the reference, e.g. plant.solver=adaptive), "
                                 f"monolithic[:TEST] or a scenario file (.toml)")
            system = ScenarioSystem(item, own.sets, fmu_dir)
    if system is None and not changes:
        return None
    return Reference(system, changes)


def _test_of(own: System) -> str:
    """The TEST a scenario is, by its file name (``TEST3.toml``)."""
    from ..reference.experiments import TESTS

    name = own.test if isinstance(own, MonolithicSystem) else Path(own.path).stem.upper()
    if name not in TESTS:
        raise SweepError(f"--reference monolithic: {own.name} is not one of the paper's TESTs "
                         f"by name; say which it is, e.g. --reference monolithic:TEST3 (TESTs: "
                         f"{', '.join(TESTS)})")
    return name


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    text = v if isinstance(v, str) else json.dumps(v)
    return text if len(text) <= 24 else text[:21] + "..."


# -- one run -----------------------------------------------------------------


@dataclass(frozen=True)
class SweepRun:
    """A run of a sweep: ``system`` at the task's point, recording ``record``
    and storing ``stored``; ``hook(outcome) -> dict`` (module level) adds
    figures to the row in the worker, where the whole result is."""

    system: Any
    stored: tuple[str, ...]
    record: tuple[str, ...]
    hook: Callable[[Any], dict[str, Any]] | None = None

    def task(self, overrides: Mapping[str, Any]) -> Task:
        s = self.system
        ident = [s.kind, getattr(s, "path", getattr(s, "test", ""))]
        digest = hashlib.sha1(canonical([ident, dict(overrides)]).encode()).hexdigest()
        return Task(f"run-{digest[:12]}", self,
                    {"system": s.name, "kind": s.kind, "settings": canonical(dict(overrides))},
                    {"system": s.name, "overrides": dict(overrides)}, point=dict(overrides))

    def fill(self, task: Task, row: dict[str, Any], shared: Mapping[str, bytes] | None = None
             ) -> None:
        """Simulate at the task's point: cost, hook's figures, stored signals."""
        out = self.system.simulate(task.point, self.record, fmus=shared)
        row.update({"wall_time": out.wall_time, "steps": out.steps,
                    "fmu_calls": out.fmu_calls, "fmu_time": out.fmu_time, **out.extra})
        if out.failure is None and self.hook is not None:
            row.update(self.hook(out))
        if out.failure is not None:
            row.update(status="failed", error=out.failure)
        arrays, units = {"t": out.t}, {}
        for s in self.stored:
            v = out.signal(s)
            if v is not None:
                arrays[s] = v
                units[s] = out.unit(s)
        row["units"] = units
        row[ARRAYS] = arrays


def max_error_column(signal: str) -> str:
    return f"max_error[{signal}]"


def rms_error_column(signal: str) -> str:
    return f"rms_error[{signal}]"


def error_metrics(signal: str) -> tuple[Metric, Metric]:
    """``max_error[s]`` and ``rms_error[s]`` against the reference."""
    return (Metric(max_error_column(signal), signal, "max", reference=True),
            Metric(rms_error_column(signal), signal, "rms", reference=True))


# -- orders ------------------------------------------------------------------


def series_of(row: Mapping[str, Any], axes: Sequence[str], along: str) -> str:
    """The series of ``row`` along ``along``: the other axes' values, or ``all``."""
    others = [_short(row["point"][k]) for k in axes if k != along]
    return ", ".join(others) if others else "all"


def fit_orders(rows: Sequence[Mapping[str, Any]], axes: Sequence[str], along: str,
               signal: str, floor: float = 0.0) -> list[dict[str, Any]]:
    """Per series along ``along``: the fit of ``max_error[signal]`` (:func:`fit_series`)."""
    col = max_error_column(signal)
    groups = grouped([r for r in rows if r.get(col) is not None],
                     lambda r: series_of(r, axes, along))
    fits = fit_series({k: ([r["point"][along] for r in rs], [r[col] for r in rs])
                       for k, rs in ((k, sorted(rs, key=lambda r: r["point"][along]))
                                     for k, rs in groups.items())}, floor)
    return [{"axis": along, "series": k, "signal": signal, **f} for k, f in fits.items()]


# -- the sweep ---------------------------------------------------------------


def _settings_error(system: System, overrides: Mapping[str, Any], what: str,
                    extra: Mapping[str, Any] | None = None) -> Any:
    """A run's experiment settings, or a SweepError naming the run."""
    from plant.parameters import ParameterError

    try:
        return system.settings_with({**overrides, **(extra or {})})
    except (CosimError, ParameterError) as exc:
        given = ", ".join(f"{k}={_short(v)}" for k, v in overrides.items()) or "no changes"
        raise SweepError(f"{what} ({given}) cannot run: {exc}") from None


def recording_interval(steps: Iterable[float], interval: float | None) -> float | None:
    """A recording interval every step divides, so that the runs share their
    times: ``interval``, else the largest step; None if neither."""
    hs = sorted(set(float(h) for h in steps))

    def divides_all(x: float) -> bool:
        return all(abs(x / h - round(x / h)) < 1e-6 and round(x / h) >= 1 for h in hs)

    if interval is not None and divides_all(interval):
        return interval
    if hs and divides_all(hs[-1]):
        return hs[-1]
    return None


class Sweep:
    """Runs of systems with settings, each against its reference.

    ``runs`` are ``(system, settings)`` pairs (:meth:`grid` makes them);
    ``axes`` are shown as columns and fitted along; ``signals`` are
    compared; ``metrics`` are taken of every run's stored signals;
    ``hook`` and ``record`` as in :class:`SweepRun`."""

    def __init__(self, runs: Sequence[tuple[System, Mapping[str, Any]]],
                 axes: Sequence[str], reference: Reference | None = None,
                 signals: Sequence[str] = (), hook: Callable[[Any], dict[str, Any]] | None = None,
                 record: Sequence[str] = (), metrics: Sequence[Metric] = ()) -> None:
        if not runs:
            raise SweepError("the sweep has no runs: give --grid KEY=V1,V2,...")
        self.axes = list(axes)
        self.reference = reference
        self.signals = tuple(dict.fromkeys(signals))
        self.metrics = tuple(metrics)
        try:
            unique_names(self.metrics, [c for s in self.signals for c in (
                max_error_column(s), rms_error_column(s))] + ["common_samples"])
        except CosimError as exc:
            raise SweepError(str(exc)) from None
        stored = tuple(dict.fromkeys([*self.signals, *(m.signal for m in self.metrics)]))
        rec = tuple(dict.fromkeys([*stored, *record]))
        self.hook = hook
        self.run_keys: list[str] = []
        self.reference_of: dict[str, str] = {}
        by_key: dict[str, Task] = {}
        for system, point in runs:
            task = SweepRun(system, stored, rec, hook).task(point)
            by_key.setdefault(task.key, task)
            self.run_keys.append(task.key)
            if reference is not None:
                ref_sys, ref_over = reference.of(system, point)
                ref = SweepRun(ref_sys, stored, rec, hook).task(ref_over)
                by_key.setdefault(ref.key, ref)
                self.reference_of[task.key] = ref.key
        self.tasks = list(by_key.values())
        self.points = {t.key: t.point for t in self.tasks}

    @classmethod
    def grid(cls, system: System, axes: Mapping[str, Sequence[Any]],
             reference: Reference | None = None, signals: Sequence[str] = (),
             check: bool = True, **kw: Any) -> "Sweep":
        """The sweep of ``system`` over every point of ``axes``, with a common
        recording interval, checked before anything runs."""
        points = grid_points(axes)
        interval = cls._common_recording(system, points, reference)
        if interval is not None:
            extra = {"experiment.output_interval": interval}
            system = system.with_sets(extra)
            if reference is not None and reference.system is not None \
                    and "experiment.output_interval" not in reference.system.sets:
                reference = Reference(reference.system.with_sets(extra), reference.changes)
        sweep = cls([(system, p) for p in points], list(axes), reference, signals, **kw)
        if check:
            sweep.check()
        return sweep

    @staticmethod
    def _common_recording(system: System, points: Sequence[Mapping[str, Any]],
                          reference: Reference | None) -> float | None:
        """The recording interval all runs keep when the step changes and the
        settings give none; None when nothing is to change."""
        if "experiment.output_interval" in system.sets or any(
                "experiment.output_interval" in p for p in points):
            return None
        changes = reference.changes if reference is not None else {}
        if not any("experiment.step" in p for p in points) and "experiment.step" not in changes:
            return None
        interval = _settings_error(system, {}, "the scenario").output_interval
        steps = [_settings_error(system, p, "the grid point",
                                 {"experiment.output_interval": None}).step for p in points]
        if "experiment.step" in changes:
            steps.append(float(changes["experiment.step"]))
        chosen = recording_interval(steps, interval)
        if chosen is None:
            raise SweepError(
                f"the steps {', '.join(f'{h:g}' for h in sorted(set(steps)))} s have no common "
                f"recording interval (none is a multiple of all): give one that each divides, "
                f"--set experiment.output_interval=...")
        return None if chosen == interval else chosen

    def check(self) -> None:
        """Refuse a run whose settings cannot run and, once per system,
        settings or signals its FMUs do not have."""
        built: set[str] = set()
        for task in self.tasks:
            role = "the reference" if task.key not in self.run_keys else "the grid point"
            system = task.plan.system
            _settings_error(system, task.point, role)
            ident = system.name + canonical(sorted(task.point))
            if ident not in built:
                built.add(ident)
                try:
                    system.check(task.point, task.plan.record)
                except CosimError as exc:
                    raise SweepError(f"{role} of {system.name}: {exc}") from None

    def settings(self) -> dict[str, Any]:
        systems = {t.plan.system.name: t.plan.system for t in self.tasks}
        return {"systems": {n: s.describe() for n, s in systems.items()},
                "signals": list(self.signals), "record": list(self.tasks[0].plan.record),
                "hook": None if self.hook is None else
                f"{self.hook.__module__}.{self.hook.__qualname__}",
                "reference": None if self.reference is None else self.reference.describe()}

    def shared_fmus(self) -> dict[str, bytes]:
        out: dict[str, bytes] = {}
        for t in self.tasks:
            if isinstance(t.plan.system, ScenarioSystem):
                out.update(t.plan.system.fmu_files())
        return out

    def batch(self, out: str | Path) -> Batch:
        return Batch(out, self.tasks, what="sweep", settings=self.settings())

    def run(self, out: str | Path | Batch | None = None, workers: int | None = None,
            dask: str | None = None, inline: bool = False, ship_fmus: bool = True,
            retry_failed: bool = False, progress: Callable[[dict[str, Any]], None] | None = None
            ) -> "SweepResult":
        """Run what is not finished in ``out`` (a folder, a :meth:`batch`, None:
        a temporary folder) and compare; ``ship_fmus``: send Dask the FMU files."""
        if out is None:
            with tempfile.TemporaryDirectory(prefix="auv-sweep-") as tmp:
                return self.run(tmp, workers, dask, inline, ship_fmus, retry_failed, progress)
        batch = out if isinstance(out, Batch) else self.batch(out)
        shared = self.shared_fmus() if dask is not None and ship_fmus else None
        batch.run(workers, dask, retry_failed, progress, shared=shared, inline=inline)
        return self.result(batch)

    def result(self, batch: Batch) -> "SweepResult":
        """The finished runs' rows with their errors and metrics."""
        done = batch.done()
        arrays = {k: batch.arrays(r) for k, r in done.items()}
        rows = []
        for key in dict.fromkeys(self.run_keys):
            if key not in done:
                continue
            row = {**done[key], "point": {k: self.points[key].get(k) for k in self.axes},
                   "role": "run"}
            ref_key = self.reference_of.get(key)
            if ref_key is not None:
                row.update(self._errors(key, ref_key, done, arrays))
            rows.append(self._measured(row, arrays[key]))
        refs = []
        for key in dict.fromkeys(self.reference_of.values()):
            if key in done and key not in self.run_keys:
                point = {k: self.points[key][k] for k in self.axes if k in self.points[key]}
                refs.append(self._measured({**done[key], "role": "reference", "point": point},
                                           arrays[key]))
        return SweepResult(self, rows, refs, arrays)

    def _measured(self, row: dict[str, Any], arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
        """``row`` with the metrics of its stored signals (none of a failed run)."""
        for m in self.metrics:
            ok = row.get("status") == "ok" and m.signal in arrays
            row[m.name] = m.value(arrays["t"], arrays[m.signal]) if ok else None
        return row

    def _errors(self, key: str, ref_key: str, done: Mapping[str, Mapping[str, Any]],
                arrays: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, Any]:
        out: dict[str, Any] = {"reference": ref_key}
        ref = done.get(ref_key)
        if ref is None or ref.get("status") != "ok" or done[key].get("status") != "ok":
            out["reference_note"] = ("the reference has not run" if ref is None else
                                     "the reference failed" if ref.get("status") != "ok"
                                     else "the run failed")
            return out
        a, b = arrays[key], arrays[ref_key]
        for s in self.signals:
            if s not in a or s not in b:
                out["reference_note"] = f"{s} was not recorded"
                continue
            for m in error_metrics(s):
                out[m.name] = m.value(a["t"], a[s], (b["t"], b[s]))
            out["common_samples"] = len(common_times(a["t"], b["t"])[0])
        return out


@dataclass
class SweepResult:
    """The compared runs (``rows``, in grid order), the references that are
    no grid point, and every run's stored signals by key."""

    sweep: Sweep
    rows: list[dict[str, Any]]
    references: list[dict[str, Any]]
    arrays: dict[str, dict[str, np.ndarray]]

    def table(self) -> list[dict[str, Any]]:
        out = []
        for r in self.rows + self.references:
            flat = {k: _cell(r.get("point", {}).get(k)) for k in self.sweep.axes}
            flat.update({k: _cell(v) for k, v in r.items() if k not in ("point",)})
            out.append(flat)
        return out

    def orders(self, floor: float = 0.0) -> list[dict[str, Any]]:
        """The observed orders along every numeric axis, per series and signal."""
        ok = [r for r in self.rows if r.get("status") == "ok"]
        return [o for a in numeric_axes(_values(self)) for s in self.sweep.signals
                for o in fit_orders(ok, self.sweep.axes, a, s, floor)]


def _cell(v: Any) -> Any:
    """A table cell: a number, text or boolean, anything else as JSON."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return json.dumps(v)


# -- plots -------------------------------------------------------------------


def _error_label(signal: str, unit: str | None) -> str:
    return f"max$_t$ |{signal} - {signal}$_\\mathrm{{ref}}$| ({unit or '-'})"


def _values(result: SweepResult) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for k in result.sweep.axes:
        seen: dict[str, Any] = {}
        for r in result.rows:
            seen.setdefault(canonical(r["point"][k]), r["point"][k])
        out[k] = list(seen.values())
    return out


def main_axis(result: SweepResult) -> str | None:
    """The macro step if it is swept, else the first numeric axis."""
    num = numeric_axes(_values(result))
    if "experiment.step" in num:
        return "experiment.step"
    return num[0] if num else None


def plot_sweep(result: SweepResult, out: Path, title: str, floor: float = 0.0) -> list[Path]:
    """``error_vs_step.png`` and ``work_precision.png`` of the first signal."""
    if not result.sweep.signals:
        return []
    s = result.sweep.signals[0]
    col = max_error_column(s)
    ok = [r for r in result.rows if r.get(col) is not None]
    if not ok:
        return []
    along = main_axis(result)
    unit = next((r.get("units", {}).get(s) for r in ok if r.get("units", {}).get(s)), None)
    ylabel = _error_label(s, unit)
    written = []
    series = grouped(ok, lambda r: series_of(r, result.sweep.axes, along) if along else "runs")
    if along is not None:
        for label in series:
            series[label].sort(key=lambda r: r["point"][along])
        groups = {k: ([r["point"][along] for r in rs], [r[col] for r in rs])
                  for k, rs in series.items()}
        xlabel = "macro step h (s)" if along == "experiment.step" else along
        plot_orders(groups, out / "error_vs_step.png", f"{title}: error vs {xlabel}",
                    xlabel=xlabel, ylabel=ylabel, floor=floor)
        written.append(out / "error_vs_step.png")
    work = [("wall_time", "wall time (s)")]
    if all(r.get("fmu_calls") for r in ok):
        work.append(("fmu_calls", "FMU calls"))
    elif all(r.get("steps") for r in ok):
        work.append(("steps", "macro steps"))
    plot_work_precision(series, out / "work_precision.png", f"{title}: work-precision",
                        col, ylabel, work, floor, unit=unit)
    written.append(out / "work_precision.png")
    return written


# -- outputs -----------------------------------------------------------------


def write_outputs(result: SweepResult, out: Path, title: str, floor: float = 0.0,
                  plots: bool = True) -> dict[str, Any]:
    """Tables, orders, summary and plots in ``out``; returns the summary."""
    table = result.table()
    sig = result.sweep.signals
    md_cols = ["role", "system", *result.sweep.axes, "status", "steps", "fmu_calls", "wall_time",
               *[c for s in sig for c in (max_error_column(s), rms_error_column(s))],
               *[m.name for m in result.sweep.metrics], "error"]
    ref = result.sweep.reference
    note = (f"Reference of each run: {ref.label()}.  Errors at the times both recorded, "
            f"e(t) = |s(t) - s_ref(t)|: max_error is its largest value, rms_error its RMS "
            f"over time." if ref is not None else "No reference: no errors.")
    write_table(table, out / "sweep.csv", out / "sweep.md",
                columns=[c for c in md_cols if any(c in r for r in table)],
                title=title, note=note)
    write_parquet(table, out / "sweep.parquet")
    orders = result.orders(floor)
    write_table(orders or [{"axis": None}], out / "orders.csv", out / "orders.md",
                title=f"{title}: observed orders of max_error",
                note=f"Least-squares slope of log max_error against log value along each "
                f"numeric axis, per series of runs sharing the other axes; errors at or below "
                f"{floor:g} are left out.")
    failed = {r["key"]: r.get("error") for r in result.rows + result.references
              if r.get("status") != "ok"}
    summary = {"runs": len(result.rows), "ok": sum(r.get("status") == "ok" for r in result.rows),
               "references": len(result.references), "reference": None if ref is None
               else ref.label(), "error_floor": floor, "signals": list(sig),
               "orders": orders, "failures": failed}
    write_json(out / "summary.json", summary)
    if plots:
        summary["plots"] = [str(p) for p in plot_sweep(result, out, title, floor)]
    return summary


# -- command line ------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="auv-cosim sweep",
        description="Sweep a scenario over a grid of settings (any --set name: "
        "experiment.step, experiment.algorithm, plant.solver, plant.substeps, a parameter), "
        "through the master and its FMUs, in parallel processes or on Dask; compare each run "
        "with a reference on chosen signals (max and RMS error at the common times), fit the "
        "observed orders along numeric axes, write tables (CSV, Markdown, Parquet), a "
        "work-precision plot and an error-vs-step plot.  Resumable: the same command runs "
        "only what is not finished in --out.",
        epilog="Example: auv-cosim sweep scenarios/TEST3.toml --grid experiment.step=4e-4,"
        "2e-4,1e-4 --grid plant.solver=rk4,dopri5 --reference experiment.step=5e-5 "
        "--reference plant.solver=adaptive --signals plant.r --set experiment.stop=2")
    p.add_argument("scenario", help="scenario file (.toml), or monolithic:TEST3 for the "
                   "monolithic model of a TEST")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="an axis: a --set name and its values, e.g. experiment.step=2e-4,1e-4 "
                   "or plant.solver=rk4,dopri5 (repeat for more axes; every combination runs)")
    p.add_argument("--reference", action="append", default=[], metavar="SPEC",
                   help="what each run is compared with: KEY=VALUE changes the run's setting "
                   "(repeat: plant.solver=adaptive, experiment.step=5e-5); monolithic[:TEST] "
                   "the monolithic model at the run's step; a scenario file (.toml) another "
                   "system with the run's settings.  Default: no reference, no errors")
    p.add_argument("--signals", type=names, default=None, metavar="S1,S2",
                   help="recorded signals compared with the reference, e.g. plant.r,plant.quat "
                   "(default: the scenario's experiment.record)")
    add_metric_option(p, ", a column of the tables")
    add_system_options(p)
    p.add_argument("--error-floor", type=float, default=0.0,
                   help="errors at or below it are round-off and are left out of the fitted "
                   "orders (default 0)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_batch_options(p, "sweep folder (default results/sweep-<scenario>)")
    return p


def _progress(sweep: Sweep) -> Callable[[dict[str, Any]], None]:
    runs = set(sweep.run_keys)

    def show(row: dict[str, Any]) -> None:
        point = sweep.points.get(row["key"], {})
        where = ", ".join(f"{k}={_short(v)}" for k, v in point.items()) or row["key"]
        if row["key"] not in runs:
            where = f"reference {row['system']}: {where}"
        cost = f"{row['wall_time']:.2f} s" if row.get("wall_time") is not None else ""
        print(f"  {where}: {row['status']}" + (f", {cost}" if cost else "")
              + (f" ({row['error']})" if row.get("error") else ""), flush=True)
    return show


def _sweep_of(args: argparse.Namespace) -> tuple[Sweep, System, Reference | None]:
    """The sweep the options describe, checked before anything runs."""
    from ..scenario import parse_sets

    check_batch_options(args)
    if not args.grid:
        raise SweepError("no --grid: give at least one axis, e.g. --grid experiment.step=2e-4,"
                         "1e-4")
    if not (math.isfinite(args.error_floor) and args.error_floor >= 0):
        raise SweepError(f"--error-floor {args.error_floor}: must be a finite number >= 0 (the "
                         f"errors at or below it are left out of the fitted orders)")
    axes = parse_grid(args.grid)
    sets = parse_sets(args.set)
    both = [k for k in sets if k in axes]
    if both:
        raise SweepError(f"--set {both[0]}: the grid also sweeps {both[0]} (--grid "
                         f"{both[0]}=...), which would override the --set; give it once, in "
                         f"the grid or as a --set")
    metrics = [parse_metric(m) for m in args.metric]
    system = load_system(args.scenario, sets, args.fmu_dir)
    reference = parse_reference(args.reference, system, args.fmu_dir)
    signals = args.signals
    if signals is None:
        signals = (list(system.scenario.settings.record) if isinstance(system, ScenarioSystem)
                   else ["plant.r"])
    if not signals and reference is not None:
        raise SweepError("no signals to compare: give --signals plant.r (the scenario records "
                         "none)")
    return Sweep.grid(system, axes, reference, signals, metrics=metrics), system, reference


def _report(summary: Mapping[str, Any], out: Path, took: str) -> int:
    print(took + f"{summary['ok']} of {summary['runs']} runs ok")
    for o in summary["orders"]:
        if o["order"] is not None:
            print(f"  order of max_error[{o['signal']}] along {o['axis']} ({o['series']}): "
                  f"{o['order']:.2f} (errors {o['error_min']:.3g} to {o['error_max']:.3g})")
    for key, err in summary["failures"].items():
        print(f"  {key} failed: {err}")
    print(f"  results: {out / 'sweep.csv'}, {out / 'sweep.md'}, {out / 'sweep.parquet'}, "
          f"{out / 'orders.md'}, {out / 'summary.json'}"
          + "".join(f", {p}" for p in summary.get("plots", [])))
    return 0 if not summary["failures"] else 1


def _run(args: argparse.Namespace) -> int:
    sweep, system, reference = _sweep_of(args)
    out = Path(args.out or f"results/sweep-{system.name.replace(' ', '-')}")
    batch = sweep.batch(out)
    _, left, phrase = resume(batch, args)
    runs = len(dict.fromkeys(sweep.run_keys))
    print(f"sweep {out}: {runs} runs and {len(sweep.tasks) - runs} reference run(s) of "
          f"{system.name}; {phrase}", flush=True)
    if reference is not None:
        print(f"  reference: {reference.label()}", flush=True)
    t0 = time.perf_counter()
    try:
        result = sweep.run(batch, args.workers, args.dask, ship_fmus=not args.shared_fmus,
                           retry_failed=args.retry_failed, progress=_progress(sweep))
    except BatchInterrupted as stop:
        print(f"error: sweep stopped by {stop.signame} after {time.perf_counter() - t0:.1f} s; "
              f"the finished runs are kept in {batch.runs_dir}: the same command resumes",
              file=sys.stderr)
        return 128 + stop.signum
    summary = write_outputs(result, out, f"Sweep of {system.name}", args.error_floor,
                            plots=not args.no_plots)
    took = f"done in {time.perf_counter() - t0:.1f} s: " if left else "earlier runs: "
    return _report(summary, out, took)


def main(argv: Sequence[str] | None = None) -> int:
    return command(_run, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
