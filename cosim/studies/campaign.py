"""Monte-Carlo campaigns (``auv-cosim campaign``): a plan's seeded runs on
:mod:`cosim.studies.batch`, one flat row each.  :class:`CampaignPlan`
draws parameters of any system and takes metrics; the paper's TEST 4 is
the plan :class:`Test4Plan`.  docs/campaigns.md describes the outputs."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from plant.parameters import ParameterError

from ..scenario import parse_sets
from .batch import (STOP_GRACE, Batch, BatchError, BatchInterrupted, Task, add_batch_options,
                    add_system_options, check_batch_options, command, pool_size, resume,
                    run_task)
from .metrics import (TOLERANCE, Metric, MetricsError, add_metric_option, parse_metric,
                      unique_names)
from .outputs import pyplot, write_json
from .sampling import (Distribution, DistributionError, check_distributions, check_keys, draw,
                       distribution_from_table, parse_distribution, test4_distributions)
from .systems import MonolithicSystem, ScenarioSystem, warm_monolithic

__all__ = ["STOP_GRACE", "Campaign", "CampaignError", "CampaignInterrupted", "CampaignPlan",
           "Test4Plan", "perturbed_run", "summarize", "parse_seeds", "main"]

STEADY_FROM = 10.0
#: most runs in one campaign (its manifest and the rows are held in memory)
MAX_SEEDS = 1_000_000

CampaignError = BatchError
CampaignInterrupted = BatchInterrupted


#: a batch of seeded runs (``runs/seed-NNNNNN.json``, ``campaign.json``)
Campaign = Batch


def _seed_key(seed: int) -> str:
    return f"seed-{seed:06d}"


def _stats(v: np.ndarray) -> dict[str, float]:
    return {"min": float(v.min()), "median": float(np.median(v)),
            "p95": float(np.quantile(v, 0.95)), "max": float(v.max()), "mean": float(v.mean())}


def _counts(rows: Sequence[dict[str, Any]]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The successful rows, and how many runs, ok and failed."""
    ok = [r for r in rows if r.get("status") == "ok"]
    return ok, {"runs": len(rows), "ok": len(ok), "failed": len(rows) - len(ok)}


def _failures(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return {r["key"]: r.get("error") for r in rows if r.get("status") != "ok"}


def _histogram(ax: Any, v: np.ndarray, limit: float | None, log: bool, bins: int) -> None:
    """``v`` as a histogram, on log bins when ``log``, its limit drawn."""
    if len(v):
        span = np.append(v, limit) if limit is not None else v
        ax.hist(v, bins=np.logspace(np.log10(span.min()) - 0.1, np.log10(span.max()) + 0.1,
                                    30) if log else bins)
    if log:
        ax.set_xscale("log")


# -- the paper's TEST 4 ------------------------------------------------------


@dataclass(frozen=True)
class Test4Plan:
    """The TEST-4 campaign: seed ``N`` draws the perturbation of
    ``simulate(test, seed=N)`` (overrides by the monolithic model's names);
    its rows are the paper's figures."""

    test: str = "TEST4"
    t_end: float = 20.0
    Ts: float = 2e-4
    overrides: dict[str, Any] = field(default_factory=dict)

    name = "TEST-4"

    @property
    def output_interval(self) -> float:
        """Recording interval of a run: the multiple of Ts nearest 1 ms."""
        return self.Ts * max(1, round(1e-3 / self.Ts))

    def check(self, seed: int = 0) -> None:
        """Build the experiment here: a bad shared setting fails once, not per run."""
        from ..reference.experiments import experiment

        try:
            experiment(self.test, self.overrides, seed=seed, t_end=self.t_end, Ts=self.Ts,
                       output_interval=self.output_interval)
        except ParameterError as exc:
            raise CampaignError(f"the campaign's settings cannot run: {exc} (from --test, "
                                f"--t-end, --Ts or --set); no run was started") from None

    def task(self, seed: int) -> Task:
        made_with = {"seed": seed, "test": self.test, "t_end": self.t_end, "Ts": self.Ts,
                     "overrides": self.overrides}
        fields = {**made_with, "overrides": json.dumps(self.overrides, sort_keys=True)}
        del fields["seed"]
        return Task(_seed_key(seed), self, {"seed": seed, **fields}, made_with, seed=seed)

    def describe(self) -> dict[str, Any]:
        return {}  # every run's manifest says all

    def warm(self) -> None:
        warm_monolithic()

    def fill(self, task: Task, row: dict[str, Any], shared: Any = None) -> None:
        """Draw the perturbation of ``task.seed``, run it, add the paper's figures."""
        from .metrics import run_metrics

        system = MonolithicSystem(self.test, {**self.overrides, "seed": None, "t_end": self.t_end,
                                              "Ts": self.Ts,
                                              "output_interval": self.output_interval})
        ex = system.experiment({})
        dists = test4_distributions(ex.spread, ex.buoyancy)
        values, factors = draw(dists, {d.key: system.nominal(d.key) for d in dists}, task.seed)
        res = system.simulate(values).result
        summ = res.summary(STEADY_FROM)
        m = run_metrics(res, steady=(STEADY_FROM, max(self.t_end, STEADY_FROM)))
        perturbation = {k.split(".", 1)[1]: v for k, v in factors.items()}
        row.update({
            "steady_error_max": summ["steady_position_error_max"],
            "steady_error_norm_max": summ["steady_position_error_norm_max"],
            "steady_one_minus_eta_max": summ["steady_one_minus_abs_eta_max"],
            "final_attitude_error": summ["final_attitude_error_rad"],
            **{k: m[k] for k in ("pos_rms_steady", "pos_peak_transient",
                                 "sliding_accuracy_steady", "reaching_time", "tv_tau_total",
                                 "control_effort")},
            "sim_wall_time": res.wall_time,
            "perturbation": json.dumps(perturbation), "vehicle": json.dumps(res.vehicle),
            "factor_W": float(perturbation["W"]), "factor_B": float(perturbation["B"]),
        })
        if summ["steady_position_error_max"] is not None:
            row["within_tolerance"] = bool(summ["steady_position_error_max"] <= TOLERANCE)
        if res.failure:
            row.update(status="failed", error=res.failure)

    def progress(self, row: dict[str, Any]) -> str:
        e = row.get("steady_error_max")
        return f", steady error {e:.3g} m" if e else ""

    def summarize(self, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
        return summarize(rows)

    def plot(self, rows: Sequence[dict[str, Any]], out: Path) -> list[Path]:
        return [plot_campaign(rows, out / "steady_error.png")]

    def lines(self, summ: Mapping[str, Any]) -> list[str]:
        if not summ["with_steady_window"]:
            return []
        return [f"  steady max|e_r,i|: median {summ['steady_error_median']:.3g} m, 95 % "
                f"{summ['steady_error_p95']:.3g} m, max {summ['steady_error_max']:.3g} m; "
                f"within 5e-4 m: {100 * summ['fraction_within_tolerance']:.1f} %"]


def perturbed_run(seed: int, test: str = "TEST4", t_end: float = 20.0, Ts: float = 2e-4,
              overrides: Mapping[str, Any] | None = None) -> Task:
    """Run ``seed`` of the TEST-4 campaign of ``test``."""
    return Test4Plan(test, t_end, Ts, dict(overrides or {})).task(seed)


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The steady position error ``max_i |e_r_i|`` (m) of a TEST-4 campaign's
    runs: its distribution and the fraction within :data:`TOLERANCE`."""
    ok, out = _counts(rows)
    e = np.array([r["steady_error_max"] for r in ok if r.get("steady_error_max") is not None])
    out.update(with_steady_window=len(e), tolerance_m=TOLERANCE)
    if len(e):
        out.update({f"steady_error_{k}": v for k, v in _stats(e).items()})
        out["fraction_within_tolerance"] = float(np.mean(e <= TOLERANCE))
    out["failures"] = _failures(rows)
    return out


def plot_campaign(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Histogram of the steady position error (log scale) with the 5e-4 m line."""
    plt = pyplot()
    e = np.array([r["steady_error_max"] for r in rows
                  if r.get("status") == "ok" and r.get("steady_error_max")])
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    _histogram(ax, e, TOLERANCE, True, 30)
    ax.axvline(TOLERANCE, color="r", ls="--", label="5e-4 m (paper)")
    ax.set_xlabel("steady-state max |e_r,i|, 10-20 s (m)")
    ax.set_ylabel("runs")
    ax.set_title(f"TEST 4 Monte Carlo, {len(e)} runs")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- any system --------------------------------------------------------------


@dataclass(frozen=True)
class CampaignPlan:
    """What every run of a campaign shares: the system, the distributions (in
    drawing order), the metrics, the nominals and the signals recorded."""

    system: Any
    distributions: tuple[Distribution, ...]
    metrics: tuple[Metric, ...] = ()
    nominals: dict[str, Any] = field(default_factory=dict)
    record: tuple[str, ...] = ()

    #: the fields of a row besides the draws and the metrics
    ROW_FIELDS = ("key", "seed", "system", "status", "error", "pid", "draws", "factors",
                  "sim_wall_time", "wall_time", "steps", "fmu_calls", "units")

    @classmethod
    def make(cls, system: Any, distributions: Sequence[Distribution],
             metrics: Sequence[Metric] = (), check: bool = True) -> "CampaignPlan":
        """The plan with the system's nominals; with ``check``, the first draw
        is built into the system, so that a bad parameter, size or signal is
        refused before anything runs."""
        try:
            unique_names(metrics, cls.ROW_FIELDS)
        except MetricsError as exc:
            raise CampaignError(str(exc)) from None
        nominals = {d.key: system.nominal(d.key) for d in distributions}
        check_distributions(distributions, nominals)
        record = tuple(dict.fromkeys(m.signal for m in metrics))
        plan = cls(system, tuple(distributions), tuple(metrics), nominals, record)
        if check:
            values, _ = draw(plan.distributions, nominals, 0)
            system.check(values, record)
            st = system.settings_with(values)
            for m in metrics:
                if m.window is not None and (m.window[1] < st.start or m.window[0] > st.stop):
                    raise CampaignError(
                        f"metric {m.name}: window [{m.window[0]:g}, {m.window[1]:g}] s lies "
                        f"outside the run ({st.start:g} to {st.stop:g} s): it would have no "
                        f"value; choose a window within the run")
        return plan

    @property
    def name(self) -> str:
        return self.system.name

    def describe(self) -> dict[str, Any]:
        return {"system": self.system.describe(),
                "distributions": [d.manifest() for d in self.distributions],
                "metrics": [m.manifest() for m in self.metrics], "nominals": self.nominals}

    def task(self, seed: int) -> Task:
        return Task(_seed_key(seed), self, {"seed": seed, "system": self.system.name},
                    {"seed": seed}, seed=seed)

    def warm(self) -> None:
        self.system.warm()

    def fill(self, task: Task, row: dict[str, Any], shared: Mapping[str, bytes] | None = None
             ) -> None:
        """Draw the parameters of ``task.seed``, simulate, add draws, cost and metrics."""
        values, factors = draw(self.distributions, self.nominals, task.seed)
        row.update({k: v for k, v in values.items() if isinstance(v, float)})
        row["draws"] = json.dumps(values)
        row["factors"] = json.dumps(factors)
        out = self.system.simulate(values, self.record, fmus=shared)
        row.update({"sim_wall_time": out.wall_time, "steps": out.steps,
                    "fmu_calls": out.fmu_calls})
        if out.failure is not None:  # no figures of a run cut short
            row.update(status="failed", error=out.failure)
            return
        units = {}
        for m in self.metrics:
            v = m.value(out.t, out.signal(m.signal))
            row[m.name] = v
            if m.limit is not None and v is not None:
                row[f"{m.name}_within"] = bool(v <= m.limit)
            units[m.name] = m.unit(out.unit(m.signal))
        row["units"] = json.dumps(units)

    def progress(self, row: dict[str, Any]) -> str:
        figures = ", ".join(f"{m.name} {row[m.name]:.3g}" for m in self.metrics
                            if row.get(m.name) is not None)
        return f", {figures}" if figures else ""

    def summarize(self, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
        """Per metric, its distribution over the runs and the fraction within its limit."""
        ok, out = _counts(rows)
        out["metrics"] = {}
        for m in self.metrics:
            v = np.array([r[m.name] for r in ok if r.get(m.name) is not None], float)
            stats: dict[str, Any] = {**m.manifest(), "runs": len(v)}
            if len(v):
                stats.update(_stats(v))
                if m.limit is not None:
                    stats["fraction_within"] = float(np.mean(v <= m.limit))
            out["metrics"][m.name] = stats
        out["failures"] = _failures(rows)
        return out

    def plot(self, rows: Sequence[dict[str, Any]], out: Path) -> list[Path]:
        png = plot_metrics(rows, self, out / "metrics.png", f"{self.system.name} Monte Carlo")
        return [png] if png else []

    def lines(self, summ: Mapping[str, Any]) -> list[str]:
        out = []
        for m_name, st in summ["metrics"].items():
            if st["runs"]:
                within = (f"; at or below {st['limit']:g}: {100 * st['fraction_within']:.1f} %"
                          if st.get("limit") is not None else "")
                out.append(f"  {m_name}: median {st['median']:.3g}, 95 % {st['p95']:.3g}, max "
                           f"{st['max']:.3g}{within}")
        return out


def _metric_label(m: Metric, rows: Sequence[dict[str, Any]]) -> str:
    window = f", {m.window[0]:g}-{m.window[1]:g} s" if m.window else ""
    unit = next((json.loads(r["units"]).get(m.name) for r in rows if r.get("units")), None)
    return f"{m.name}: {m.stat} of {m.signal}{window} ({unit or '-'})"


def plot_metrics(rows: Sequence[dict[str, Any]], plan: CampaignPlan, path: Path,
                 title: str) -> Path | None:
    """One histogram per metric, its limit drawn, on a log axis over more than
    a decade; None without metrics."""
    if not plan.metrics:
        return None
    from matplotlib.ticker import MaxNLocator

    plt = pyplot()
    n = len(plan.metrics)
    fig, axes = plt.subplots(1, n, figsize=(5.0 * n, 4.2), layout="constrained", squeeze=False)
    for ax, m in zip(axes[0], plan.metrics):
        v = np.array([r[m.name] for r in rows
                      if r.get("status") == "ok" and r.get(m.name) is not None], float)
        span = np.append(v, m.limit) if m.limit is not None else v
        wide = bool(len(v)) and span.min() > 0 and span.max() / span.min() > 10
        _histogram(ax, v, m.limit, wide, 15)
        if not wide:
            ax.xaxis.set_major_locator(MaxNLocator(5))
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        if m.limit is not None:
            ax.axvline(m.limit, color="r", ls="--", label=f"limit {m.limit:g}")
            ax.legend()
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel(_metric_label(m, rows))
        ax.set_ylabel("runs")
    ok = sum(r.get("status") == "ok" for r in rows)
    fig.suptitle(f"{title}: {ok} of {len(rows)} runs")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- campaign files ----------------------------------------------------------

_FILE_KEYS = ("description", "scenario", "test", "seeds", "set", "parameters", "metrics")
_METRIC_KEYS = {"signal", "stat", "window", "limit"}


def load_campaign_file(path: str | Path) -> dict[str, Any]:
    """A campaign file (docs/campaigns.md), every value checked, a bad one
    named with its line."""
    from ..scenario.files import where_in

    p = Path(path)
    if not p.is_file():
        raise CampaignError(f"campaign file {p}: " + ("does not exist" if not p.exists()
                                                      else "is not a file"))
    text = p.read_text(encoding="utf-8", errors="replace")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{p}: TOML syntax error: {exc}") from None

    def at(*key: str) -> str:
        return where_in(p, text, key)

    for k in doc:
        if k not in _FILE_KEYS:
            raise CampaignError(f"{at(k)}: unknown key {k!r} (keys: {', '.join(_FILE_KEYS)})")
    out: dict[str, Any] = {"set": {}, "parameters": [], "metrics": []}
    if "scenario" in doc and "test" in doc:
        raise CampaignError(f"{at('test')}: give scenario (a scenario file) or test (the "
                            f"monolithic model of a TEST), not both")
    for key in ("scenario", "test", "seeds", "description"):
        if key in doc:
            if not isinstance(doc[key], str):
                raise CampaignError(f"{at(key)}: {key} must be text in quotes, got "
                                    f"{doc[key]!r}")
            out[key] = doc[key]
    if "scenario" in out:
        out["scenario"] = str((p.parent / out["scenario"]))
    for table in ("set", "parameters", "metrics"):
        if not isinstance(doc.get(table, {}), dict):
            raise CampaignError(f"{at(table)}: {table} must be a table [{table}]")
    out["set"] = dict(doc.get("set", {}))
    for key, spec in doc.get("parameters", {}).items():
        try:
            out["parameters"].append(distribution_from_table(key, spec, at("parameters", key)))
        except DistributionError as exc:
            raise CampaignError(str(exc)) from None
    for name, spec in doc.get("metrics", {}).items():
        where = at("metrics", name)
        if not isinstance(spec, dict) or "signal" not in spec:
            raise CampaignError(f"{where}: metrics.{name} must be a table with signal, e.g. "
                                f"{{ signal = \"controller.e_r\", stat = \"absmax\", "
                                f"window = [10.0, 20.0], limit = 5e-4 }}")
        check_keys(where, f"metrics.{name}", spec, _METRIC_KEYS, CampaignError)
        try:
            out["metrics"].append(Metric(name, **spec))
        except MetricsError as exc:
            raise CampaignError(f"{where}: {exc}") from None
    return out


# -- benchmark -------------------------------------------------------------


def _barrier(x: float) -> float:
    time.sleep(x)
    return x


def benchmark(runs: int = 8, workers: Sequence[int] = (1, 2), t_end: float = 20.0,
              plan: Any = None) -> dict[str, Any]:
    """Wall time of ``runs`` seeds of ``plan`` (default TEST 4) on local pools
    of each size, warm and cold (see ``campaign bench --help``)."""
    plan = plan if plan is not None else Test4Plan(t_end=t_end)
    specs = [plan.task(s) for s in range(runs)]
    out: dict[str, Any] = {"runs": runs, "what": plan.name, "t_end": t_end,
                           "cores": os.cpu_count(), "pools": {}}
    for n in workers:
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=n, initializer=plan.warm) as pool:
            # one sleeping task per worker: every worker is started and warm after it
            list(pool.map(_barrier, [0.3] * n))
            t1 = time.perf_counter()
            rows = list(pool.map(run_task, specs))
            t2 = time.perf_counter()
        bad = [f"{r['key']} ({r['error']})" for r in rows if r["status"] != "ok"]
        if bad:
            raise CampaignError(f"benchmark runs failed: {'; '.join(bad)}")
        out["pools"][n] = {"warm_s": t2 - t1, "cold_s": t2 - t0 - 0.3,
                           "sum_run_s": sum(r["wall_time"] for r in rows)}
    base = out["pools"][workers[0]]
    for n in workers:
        p = out["pools"][n]
        p["speedup_warm"] = base["warm_s"] / p["warm_s"]
        p["speedup_cold"] = base["cold_s"] / p["cold_s"]
    return out


# -- command line ----------------------------------------------------------


def parse_seeds(text: str) -> list[int]:
    """``"0:100"``, ``"1,5,9"`` or ``"0:10,42"``: integers >= 0, at most :data:`MAX_SEEDS`."""
    parts: list[range] = []
    try:
        for part in text.split(","):
            if ":" in part:
                a, b = part.split(":", 1)
                parts.append(range(int(a), int(b)))
            elif part.strip():
                parts.append(range(int(part), int(part) + 1))
    except ValueError:
        raise CampaignError(f"--seeds {text!r}: expected a range 0:100 or a list 1,5,9") from None
    if any(len(r) and r.start < 0 for r in parts):
        raise CampaignError(f"--seeds {text!r}: seeds are integers >= 0")
    count = sum(len(r) for r in parts)
    if count > MAX_SEEDS:  # counted before a list is made: 0:10**12 would fill the memory
        raise CampaignError(f"--seeds {text!r}: {count} runs, more than {MAX_SEEDS} in one "
                            f"campaign; split it into several --out folders")
    seeds = [s for r in parts for s in r]
    if not seeds:
        raise CampaignError(f"--seeds {text!r}: no seeds")
    return seeds


def _add_plan_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", nargs="?", type=Path, default=None,
                   help="campaign file (TOML: scenario or test, seeds, [set], [parameters], "
                   "[metrics]; see docs/campaigns.md); the options below add to it or replace it")
    p.add_argument("--scenario", type=Path, default=None,
                   help="co-simulate this scenario file through its FMUs (default: the "
                   "monolithic model of --test)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=DIST",
                   help="a parameter's distribution: plant.W=normal:0.05 (relative to the "
                   "nominal), actuator.H=uniform:0.5:absolute (in its units), "
                   "plant.M=uniform:0.3:symmetric:positive-definite, plant.B=same:plant.W")
    add_metric_option(p, "")
    p.add_argument("--limit", action="append", default=[], metavar="NAME=VALUE",
                   help="the summary counts the runs whose metric NAME is at or below VALUE")
    p.add_argument("--t-end", type=float, default=None,
                   help="simulated time of each run (s); default 20, or the scenario's stop")
    add_system_options(p)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="auv-cosim campaign",
        description="Monte-Carlo campaigns in parallel (local cores or Dask), resumable: the "
        "paper's TEST 4 (N seeds of the +-30 %% plant perturbation, monolithic), or any "
        "scenario with seeded parameter draws through its FMUs; results in "
        "OUT/campaign.parquet, a summary and plots.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run (or resume) a campaign",
                       description="Run the seeds of a campaign, one JSON file per finished run "
                       "in OUT/runs/.  Without a campaign file, --scenario, --param or "
                       "--metric: the paper's TEST 4 with the monolithic model.  Run again with "
                       "the same --out, only the seeds that have no file yet run (with "
                       "--retry-failed, the failed ones too); --fresh starts over.")
    _add_plan_options(r)
    r.add_argument("--seeds", default=None,
                   help="seeds: 0:100, 1,5,9 (default: the campaign file's, else 0:32)")
    r.add_argument("--test", default=None,
                   help="the TEST of the monolithic model (default TEST4)")
    r.add_argument("--Ts", type=float, default=None,
                   help="sampling period of the controller = macro step (s); default 2e-4, or "
                   "the scenario's step")
    add_batch_options(r, "campaign folder (default results/campaign, "
                      "results/campaign-<scenario> for a scenario)")
    b = sub.add_parser("bench", help="speed-up of the local pool (warm and cold)",
                       description="Time the same seeds on local process pools of each size: "
                       "warm (every worker started and its kernels and FMUs loaded before the "
                       "clock starts) and cold (clock from creating the pool).  The TEST-4 "
                       "campaign, or with --scenario co-simulated runs of that scenario.")
    _add_plan_options(b)
    b.add_argument("--runs", type=int, default=8, help="seeds timed on each pool (default 8)")
    b.add_argument("--workers", default="1,2", help="pool sizes, default 1,2")
    return p


def _limits(items: Sequence[str]) -> dict[str, float]:
    out = {}
    for item in items:
        name, eq, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise CampaignError(f"--limit {item}: expected NAME=VALUE with a number, e.g. "
                                f"steady=5e-4") from None
        if not eq:
            raise CampaignError(f"--limit {item}: expected NAME=VALUE, e.g. steady=5e-4")
    return out


def _is_plan(args: argparse.Namespace) -> bool:
    return bool(args.file or args.scenario or args.param or args.metric)


def plan_from_args(args: argparse.Namespace, t_end: float | None = None,
                   Ts: float | None = None, require_params: bool = True) -> tuple[CampaignPlan,
                                                                                 dict[str, Any]]:
    """The plan the options and the campaign file describe, and the file's values."""
    doc = load_campaign_file(args.file) if args.file else {"set": {}, "parameters": [],
                                                            "metrics": []}
    sets = {**doc["set"], **parse_sets(args.set)}
    scenario = args.scenario or doc.get("scenario")
    test = getattr(args, "test", None) or doc.get("test")
    if scenario is not None and test is not None and getattr(args, "test", None):
        raise CampaignError("--test: the campaign co-simulates a scenario (--scenario or the "
                            "campaign file's scenario); --test names the monolithic model")
    dists = {d.key: d for d in doc["parameters"]}
    for item in args.param:
        key, eq, text = item.partition("=")
        if not (eq and "." in key):
            raise CampaignError(f"--param {item}: expected KEY=DIST, e.g. plant.W=normal:0.05")
        dists[key.strip()] = parse_distribution(key.strip(), text)
    metrics = {m.name: m for m in doc["metrics"]}
    for item in args.metric:
        m = parse_metric(item)
        metrics[m.name] = m
    for name, limit in _limits(args.limit).items():
        if name not in metrics:
            raise CampaignError(f"--limit {name}: no metric {name} (metrics: "
                                f"{', '.join(metrics) or 'none'}); give --metric {name}=...")
        metrics[name] = Metric(**{**metrics[name].manifest(), "limit": limit})
    if require_params and not dists:
        raise CampaignError("the campaign draws no parameter, so every run would be the same: "
                            "give --param KEY=DIST (e.g. plant.W=normal:0.05) or [parameters] "
                            "in the campaign file")
    if scenario is not None:
        if t_end is not None:
            sets["experiment.stop"] = t_end
        if Ts is not None:
            sets["experiment.step"] = Ts
        system: Any = ScenarioSystem(scenario, sets, args.fmu_dir)
    else:
        mono = {"seed": None, "t_end": t_end or 20.0, "Ts": Ts or 2e-4}
        system = MonolithicSystem(test or "TEST4", {**mono, **sets})
    return CampaignPlan.make(system, list(dists.values()), list(metrics.values())), doc


def _bench(args: argparse.Namespace) -> int:
    try:
        sizes = [pool_size(int(x)) for x in args.workers.split(",")]
    except ValueError:
        raise CampaignError(f"--workers {args.workers!r}: expected pool sizes such as "
                            f"1,2") from None
    if args.runs < 1:
        raise CampaignError(f"--runs {args.runs}: give at least 1 run")
    plan = None
    if _is_plan(args):
        plan, _ = plan_from_args(args, args.t_end, require_params=False)
    r = benchmark(args.runs, sizes, args.t_end or 20.0, plan)
    if plan is not None:
        st = plan.system.settings_with({})
        length = f"{st.stop - st.start:g} s co-simulated ({st.n_steps} macro steps)"
    else:
        length = f"{r['t_end']:g} s"
    print(f"{r['runs']} {r['what']} runs of {length} on {r['cores']} cores")
    for n, p in r["pools"].items():
        print(f"  {n} worker(s): warm {p['warm_s']:.2f} s (speed-up {p['speedup_warm']:.2f}), "
              f"cold {p['cold_s']:.2f} s (speed-up {p['speedup_cold']:.2f}), "
              f"sum of run times {p['sum_run_s']:.2f} s")
    return 0


def _execute(camp: Campaign, args: argparse.Namespace, plan: Any, asked: int,
             shared: Any) -> tuple[list[dict[str, Any]] | None, int]:
    """Run what is left: the rows, or None and the exit code after a signal."""
    def progress(row: dict[str, Any]) -> None:
        print(f"  {row['key']}: {row['status']}" + plan.progress(row)
              + (f" ({row['error']})" if row.get("error") else ""), flush=True)

    t0 = time.perf_counter()
    try:
        return camp.run(args.workers, args.dask, args.retry_failed, progress,
                        shared=shared), 0
    except CampaignInterrupted as stop:
        rows = camp.rows()
        summ = {**plan.summarize(rows), "stopped_by": stop.signame, "asked": asked}
        write_json(args.out / "summary.json", summ)
        kept = [str(args.out / "summary.json")]
        if rows:
            kept.insert(0, str(camp.write_parquet(rows)))
        print(f"error: campaign stopped by {stop.signame} after {time.perf_counter() - t0:.1f} s: "
              f"{len(rows)} of {asked} runs finished ({summ['ok']} ok, {summ['failed']} "
              f"failed), kept in {camp.runs_dir}; the runs not finished were not recorded; "
              f"the same command resumes with them.  Summary of the finished runs: "
              f"{', '.join(kept)}", file=sys.stderr)
        return None, 128 + stop.signum


def _plan_of(args: argparse.Namespace) -> tuple[Any, list[int]]:
    """The plan the options describe, and its seeds; ``args.out`` set."""
    if not _is_plan(args):
        seeds = parse_seeds(args.seeds or "0:32")
        plan: Any = Test4Plan(args.test or "TEST4", args.t_end or 20.0, args.Ts or 2e-4,
                              parse_sets(args.set))
        plan.check(seeds[0])
        args.out = args.out or Path("results/campaign")
        return plan, seeds
    plan, doc = plan_from_args(args, args.t_end, args.Ts)
    seeds = parse_seeds(args.seeds or doc.get("seeds") or "0:32")
    args.out = args.out or Path(f"results/campaign-{plan.system.name.replace(' ', '-')}")
    print(f"{plan.system.name}: {len(plan.distributions)} parameter(s) drawn ("
          f"{', '.join(d.key for d in plan.distributions)}), metrics "
          f"{', '.join(m.name for m in plan.metrics) or 'none'}", flush=True)
    return plan, seeds


def _resume(camp: Campaign, args: argparse.Namespace, asked: int) -> int:
    """Say what finished earlier and what is left; returns how many are left."""
    finished, left, phrase = resume(camp, args)
    print(f"campaign {args.out}: {asked} runs asked, {phrase}", flush=True)
    failed = sum(r.get("status") != "ok" for r in finished.values())
    if failed:
        print(f"  {failed} of the earlier runs failed: "
              + ("they run again (--retry-failed)" if args.retry_failed
                 else "kept as failed (--retry-failed runs them again)"), flush=True)
    if not left:
        print(f"  nothing left to run: the results below are those of the earlier runs in "
              f"{camp.runs_dir}; to run them again use --fresh (discards {args.out}) or "
              f"another --out folder", flush=True)
    return left


def _run(args: argparse.Namespace) -> int:
    check_batch_options(args, ships_fmus=_is_plan(args))
    plan, seeds = _plan_of(args)
    camp = Campaign(args.out, [plan.task(s) for s in seeds], settings=plan.describe())
    left = _resume(camp, args, len(seeds))
    t0 = time.perf_counter()
    system = getattr(plan, "system", None)
    shared = (system.fmu_files() if args.dask is not None and not args.shared_fmus
              and isinstance(system, ScenarioSystem) else None)
    rows, code = _execute(camp, args, plan, len(seeds), shared)
    if rows is None:
        return code
    files = [camp.write_parquet(rows), args.out / "summary.json"]
    summ = plan.summarize(rows)
    write_json(args.out / "summary.json", summ)
    files += plan.plot(rows, args.out)
    print((f"done in {time.perf_counter() - t0:.1f} s: " if left else "earlier runs: ")
          + f"{summ['ok']} ok, {summ['failed']} failed")
    for line in plan.lines(summ):
        print(line)
    print(f"  results: {', '.join(map(str, files))}")
    return 0 if summ["failed"] == 0 else 1


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return command(_bench if args.command == "bench" else _run, args)


if __name__ == "__main__":
    sys.exit(main())
