"""Figures of merit of one closed-loop run, for monolithic and co-simulation results.

:func:`run_metrics` turns a monolithic ``SimulationResult`` or a
``CosimResult`` into one flat row of the paper's figures (``e_r = r -
r_d``, ``theta~ = 2 acos|eta~|`` of (28), windows ``[t0, t1]``): RMS, IAE
and peak of the tracking errors (trapezoidal rule); the reaching time
(the last exit of ``max_i |sigma_i|`` from the band ``tol``) and the
sliding accuracy of (48) (``O(Ts^2)`` for the 2-SM law); the control
effort ``int |tau|^2 dt``, the total variation and the largest jump of
``tau``; the error against a reference run.

:class:`Metric` is the figure sweeps and campaigns ask of any recorded
signal: a statistic (:data:`STATS`) of ``|x(t)|`` over a window, or of its
error against a reference run.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from controller.references import attitude_error_angle
from plant.jit import py_func
from plant.quaternion import qmul
from ..errors import CosimError

Arr = NDArray[np.float64]

#: co-simulation signal names of a run's quantities (this project's port names),
#: for the metrics and the plots of :mod:`cosim.studies.plots`
COSIM_SIGNALS = {
    "r": "plant.r", "quat": "plant.quat", "nu": "plant.nu", "tau": "actuator.tau",
    "sigma": "controller.sigma", "e_r": "controller.e_r", "eta_tilde": "controller.eta_tilde",
    "r_d": "trajectory.r_d", "q_d": "trajectory.q_d",
}

TRANSIENT = (0.0, 5.0)
STEADY = (10.0, 20.0)
#: band of the reaching time: ``max_i |sigma_i|`` below it (m/s, rad/s)
SIGMA_TOL = 1e-3
#: the paper's TEST-4 accuracy claim (Fig. 6 zoom): steady |e_r_i| within 5e-4 m
TOLERANCE = 5e-4


class MetricsError(CosimError):
    """A result that lacks what a metric needs."""


def is_number(v: Any) -> bool:
    """A finite real number, and not a boolean (``true`` is an ``int`` in Python)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass
class Signals:
    """The time series the metrics use; a missing one is ``None``."""

    t: Arr
    r: Arr | None = None
    quat: Arr | None = None
    tau: Arr | None = None
    sigma: Arr | None = None
    e_r: Arr | None = None
    eta_tilde: Arr | None = None
    wall_time: float = float("nan")
    fmu_calls: int | None = None
    steps: int | None = None
    kind: str = "monolithic"


def signals_of(res: Any, names: Mapping[str, str] | None = None) -> Signals:
    """The signals of a monolithic or a co-simulation result (read by the names
    of :data:`COSIM_SIGNALS`, ``names`` mapping others); unrecorded ones ``None``."""
    if isinstance(res, Signals):
        return res
    stats = dict(getattr(res, "stats", {}) or {})
    cosim = hasattr(res, "names") and hasattr(res, "data")
    mapping = {**COSIM_SIGNALS, **(names or {})}
    for attr in () if cosim else ("t", "r", "quat"):
        if not hasattr(res, attr):
            raise MetricsError(
                f"result of type {type(res).__name__} has no {attr!r}: pass a SimulationResult, "
                f"a CosimResult or a cosim.studies.metrics.Signals")

    def get(key: str) -> Arr | None:
        if not cosim:
            return getattr(res, key, None)
        try:
            v = np.asarray(res[mapping[key]], dtype=float)
        except KeyError:
            return None
        return v.reshape(-1) if key == "eta_tilde" else v

    return Signals(t=np.asarray(res.t, float),
                   **{k: get(k) for k in ("r", "quat", "tau", "sigma", "e_r", "eta_tilde")},
                   wall_time=float(getattr(res, "wall_time", float("nan"))),
                   fmu_calls=stats.get("fmu_calls") if cosim else None, steps=stats.get("steps"),
                   kind="co-simulation" if cosim else "monolithic")


def rotation_angle(qa: Arr, qb: Arr) -> Arr:
    """Angle (rad) of ``conj(qa) (x) qb``, eq. (22), row by row: ``2 atan2(|vec|,
    |scalar|)``, accurate for small angles, blind to norms and signs."""
    a, b = qa.T, qb.T
    d = py_func(qmul)(a[0], -a[1], -a[2], -a[3], b[0], b[1], b[2], b[3])
    return 2.0 * np.arctan2(np.sqrt(d[1] ** 2 + d[2] ** 2 + d[3] ** 2), np.abs(d[0]))


def _mask(t: Arr, window: tuple[float, float]) -> NDArray[np.bool_]:
    eps = 1e-9 * max(1.0, abs(window[1]))
    return (t >= window[0] - eps) & (t <= window[1] + eps)


def window_stats(t: Arr, e: Arr, window: tuple[float, float]) -> dict[str, float]:
    """RMS, IAE and peak of the scalar error ``e(t)`` over ``window``
    (trapezoidal rule); NaN when the window holds fewer than two samples."""
    w = _mask(t, window)
    if w.sum() < 2:
        return {"rms": math.nan, "iae": math.nan, "peak": math.nan}
    tw, ew = t[w], np.abs(e[w])
    span = tw[-1] - tw[0]
    return {
        "rms": float(np.sqrt(np.trapezoid(ew ** 2, tw) / span)),
        "iae": float(np.trapezoid(ew, tw)),
        "peak": float(ew.max()),
    }


def reaching_time(t: Arr, sigma: Arr, tol: float) -> float:
    """First recorded time after which ``max_i |sigma_i| < tol`` until the end;
    NaN if the last sample is not inside the band."""
    s = np.max(np.abs(sigma), axis=1)
    outside = np.nonzero(s >= tol)[0]
    if len(outside) == 0:
        return float(t[0])
    k = outside[-1] + 1
    return float(t[k]) if k < len(t) else math.nan


def total_variation(x: Arr) -> Arr:
    """``TV_i = sum_k |x_i(t_k+1) - x_i(t_k)|`` per column."""
    return np.sum(np.abs(np.diff(x, axis=0)), axis=0)


def reference_error(sig: Signals, ref: Signals) -> dict[str, float]:
    """``max_t |r - r_ref|`` (m), the same at the end, and the largest angle of
    ``conj(q_ref) (x) q`` (rad), at the run's times."""
    if sig.r is None or ref.r is None:
        raise MetricsError("reference error needs the position r of both runs (record plant.r)")
    t = sig.t
    inside = (t >= ref.t[0] - 1e-12) & (t <= ref.t[-1] + 1e-12)
    t = t[inside]
    r_ref = np.column_stack([np.interp(t, ref.t, ref.r[:, i]) for i in range(3)])
    dr = np.linalg.norm(sig.r[inside] - r_ref, axis=1)
    out = {"ref_position_error_max": float(dr.max()), "ref_position_error_final": float(dr[-1])}
    if sig.quat is not None and ref.quat is not None:
        q_ref = np.column_stack([np.interp(t, ref.t, ref.quat[:, i]) for i in range(4)])
        out["ref_attitude_error_max"] = float(np.max(rotation_angle(q_ref, sig.quat[inside])))
    return out


def run_metrics(res: Any, reference: Any | None = None, sigma_tol: float = SIGMA_TOL,
                transient: tuple[float, float] = TRANSIENT,
                steady: tuple[float, float] = STEADY,
                names: Mapping[str, str] | None = None) -> dict[str, Any]:
    """All metrics of one run as a flat dict (the module docstring); a
    ``reference`` adds its error, a signal not recorded gives ``None``."""
    if not sigma_tol > 0:
        raise MetricsError(f"sigma_tol: must be > 0, got {sigma_tol}")
    s = signals_of(res, names)
    t = s.t
    if len(t) < 2:
        raise MetricsError(f"result has {len(t)} recorded sample(s); metrics need at least 2")
    row: dict[str, Any] = {"kind": s.kind, "t_end": float(t[-1]), "samples": len(t)}
    for label, e in (("pos", None if s.e_r is None else np.linalg.norm(s.e_r, axis=1)),
                     ("att", None if s.eta_tilde is None else attitude_error_angle(s.eta_tilde))):
        for wname, win in (("transient", transient), ("steady", steady)):
            st = window_stats(t, e, win) if e is not None else dict.fromkeys(("rms", "iae", "peak"))
            for k, v in st.items():
                row[f"{label}_{k}_{wname}"] = v
    if s.sigma is not None:
        tr = reaching_time(t, s.sigma, sigma_tol)
        row["reaching_time"] = tr
        smax = np.max(np.abs(s.sigma), axis=1)
        row["sliding_accuracy"] = (float(smax[t >= tr].max()) if math.isfinite(tr) else math.nan)
        w = _mask(t, steady)
        row["sliding_accuracy_steady"] = float(smax[w].max()) if w.any() else math.nan
    else:
        row.update(reaching_time=None, sliding_accuracy=None, sliding_accuracy_steady=None)
    if s.tau is not None:
        row["control_effort"] = float(np.trapezoid(np.sum(s.tau ** 2, axis=1), t))
        tv = total_variation(s.tau)
        for i, v in enumerate(tv, start=1):
            row[f"tv_tau{i}"] = float(v)
        row["tv_tau_total"] = float(tv.sum())
        row["tau_jump_max"] = float(np.max(np.abs(np.diff(s.tau, axis=0))))
        w = _mask(t, steady)
        row["tv_tau_steady"] = float(total_variation(s.tau[w]).sum()) if w.sum() > 1 else math.nan
    else:
        row.update(control_effort=None, tv_tau_total=None, tau_jump_max=None, tv_tau_steady=None)
    if reference is not None:
        row.update(reference_error(s, signals_of(reference, names)))
    row["wall_time"] = s.wall_time
    row["steps"] = s.steps
    row["fmu_calls"] = s.fmu_calls
    return row


def common_times(ta: Arr, tb: Arr) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Indices ``(ia, ib)`` of the times ``ta`` and ``tb`` share (to 1e-9 of the span)."""
    if len(ta) == 0 or len(tb) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(ta))), float(np.max(np.abs(tb))))
    j = np.clip(np.searchsorted(tb, ta), 1, max(len(tb) - 1, 1))
    lo = np.clip(j - 1, 0, len(tb) - 1)
    hi = np.clip(j, 0, len(tb) - 1)
    near = np.where(np.abs(tb[lo] - ta) <= np.abs(tb[hi] - ta), lo, hi)
    ok = np.abs(tb[near] - ta) <= tol
    return np.flatnonzero(ok), near[ok]


def _rms(t: Arr, n: Arr, x: Arr) -> float | None:
    if len(n) < 2:  # the RMS of one sample is its value
        return float(n[0])
    return window_stats(t, n, (float(t[0]), float(t[-1])))["rms"]


def _iae(t: Arr, n: Arr, x: Arr) -> float | None:
    v = window_stats(t, n, (float(t[0]), float(t[-1])))["iae"]
    return None if math.isnan(v) else v


@dataclass(frozen=True)
class Statistic:
    """What a :class:`Metric` takes of a signal: ``of(t, n, x)`` of the times,
    norms ``|x(t)|`` and elements (None: no value); ``times_s``: an integral."""

    description: str
    of: Callable[[Arr, Arr, Arr], float | None]
    times_s: bool = False


#: statistics by the name ``--metric NAME=STAT:SIGNAL`` gives them
STATS: dict[str, Statistic] = {
    "max": Statistic("largest |x(t)|", lambda t, n, x: float(n.max())),
    "absmax": Statistic("largest |x_i(t)| of any element", lambda t, n, x: float(np.abs(x).max())),
    "rms": Statistic("RMS of |x(t)| over the window (trapezoidal rule)", _rms),
    "iae": Statistic("integral of |x(t)| over the window", _iae, times_s=True),
    "final": Statistic("|x| at the last sample of the window", lambda t, n, x: float(n[-1])),
}


@dataclass(frozen=True)
class Metric:
    """A figure of one run: statistic ``stat`` (:data:`STATS`) of ``|x(t)|``
    of ``signal`` over ``window`` (s; None: the whole run); with
    ``reference``, of ``|x(t) - x_ref(t)|`` at the common times.  A
    campaign counts the runs at or below ``limit``."""

    name: str
    signal: str
    stat: str = "max"
    window: tuple[float, float] | None = None
    limit: float | None = None
    reference: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.stat, str) or self.stat not in STATS:
            raise MetricsError(f"metric {self.name}: statistic {self.stat!r} is unknown "
                               f"(choose: {', '.join(STATS)})")
        comp, dot, var = (self.signal.partition(".") if isinstance(self.signal, str)
                          else ("", "", ""))
        if not (comp and dot and var):
            raise MetricsError(f"metric {self.name}: signal {self.signal!r} is not "
                               f"component.variable (e.g. controller.e_r)")
        if self.window is not None:
            w = tuple(self.window) if isinstance(self.window, (list, tuple)) else ()
            if len(w) != 2 or not all(map(is_number, w)) or w[1] <= w[0]:
                raise MetricsError(f"metric {self.name}: window {self.window!r} must be two "
                                   f"times [t0, t1] (s) with t0 < t1")
            object.__setattr__(self, "window", (float(w[0]), float(w[1])))
        if self.limit is not None and not is_number(self.limit):
            raise MetricsError(f"metric {self.name}: limit {self.limit!r} must be a number")

    def manifest(self) -> dict[str, Any]:
        out = asdict(self)
        if not self.reference:  # the manifests of campaigns made before it existed
            del out["reference"]
        return out

    def unit(self, signal_unit: str | None) -> str | None:
        if not STATS[self.stat].times_s:
            return signal_unit
        return "s" if signal_unit is None else f"{signal_unit} s"

    def value(self, t: Arr, x: Arr | None, ref: tuple[Arr, Arr] | None = None) -> float | None:
        """The metric of samples ``x`` at times ``t`` (against ``ref = (t_ref,
        x_ref)``); None without a signal or a sample in the window."""
        if x is None or len(t) == 0:
            return None
        x = np.asarray(x, float).reshape(len(t), -1)
        if self.reference:
            t_ref, x_ref = ref if ref is not None else (np.zeros(0), None)
            ia, ib = common_times(t, t_ref)
            if len(ia) and x.shape[1] != x_ref.shape[1]:
                raise MetricsError(f"the signal has {x.shape[1]} elements in the run and "
                                   f"{x_ref.shape[1]} in its reference")
            t, n = t[ia], np.linalg.norm(x[ia] - x_ref[ib], axis=1)
            x = n[:, None]
        else:
            n = np.linalg.norm(x, axis=1)
        w = _mask(t, self.window) if self.window is not None else np.ones(len(t), bool)
        if not w.any():
            return None
        return STATS[self.stat].of(t[w], n[w], x[w])


def parse_metric(text: str) -> Metric:
    """``--metric NAME=STAT:SIGNAL[:T0:T1]``, e.g. ``steady=absmax:controller.e_r:10:20``."""
    form = "NAME=STAT:SIGNAL[:T0:T1] (e.g. steady=absmax:controller.e_r:10:20)"
    name, eq, rest = text.partition("=")
    parts = rest.split(":")
    if not (eq and name.strip() and len(parts) in (2, 4)):
        raise MetricsError(f"--metric {text}: expected {form}; statistics: {', '.join(STATS)}")
    window = None
    if len(parts) == 4:
        try:
            window = (float(parts[2]), float(parts[3]))
        except ValueError:
            raise MetricsError(f"--metric {text}: the window {parts[2]}:{parts[3]} is not two "
                               f"times (s); expected {form}") from None
    return Metric(name.strip(), parts[1].strip(), parts[0].strip(), window)


def add_metric_option(p: Any, what: str) -> None:
    """``--metric``, as sweeps and campaigns take it; ``what`` ends its first phrase."""
    p.add_argument("--metric", action="append", default=[], metavar="NAME=STAT:SIGNAL[:T0:T1]",
                   help=f"a figure of each run{what}: steady=absmax:controller.e_r:10:20 "
                   f"(statistics {', '.join(STATS)} of the signal over the window)")


def unique_names(metrics: Sequence[Metric], taken: Sequence[str]) -> None:
    """Refuse two metrics of one name, or a name a row has for itself."""
    names = [m.name for m in metrics]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise MetricsError(f"metric {twice[0]}: given twice; give each metric one name")
    for name in names:
        if name in taken or name.endswith("_within") and name[:-7] in names:
            raise MetricsError(f"metric {name}: the name is one of a row's own fields "
                               f"({', '.join(sorted(taken))}); give the metric another name")
