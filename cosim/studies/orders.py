"""Observed orders of convergence and the plots of error against step and
against work, for sweeps and the study."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence, TypeVar

import numpy as np

from .outputs import pyplot

T = TypeVar("T")


def observed_order(h: Sequence[float], err: Sequence[float], floor: float = 0.0) -> float:
    """Least-squares slope ``p`` of ``log err = p log h + c`` over the finite
    errors above ``floor`` (an error at the floor measures the floor, not the
    method); NaN with fewer than two of them."""
    h_a = np.asarray(h, float)
    e_a = np.asarray([math.nan if e is None else e for e in err], float)
    ok = np.isfinite(e_a) & (e_a > max(floor, 0.0)) & np.isfinite(h_a) & (h_a > 0)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(h_a[ok]), np.log(e_a[ok]), 1)[0])


def fit_series(series: Mapping[str, tuple[Sequence[float], Sequence[float]]],
               floor: float = 0.0) -> dict[str, dict[str, Any]]:
    """Per series of ``(steps, errors)``: the order (None without two errors
    above ``floor``), the points, those above the floor, the errors' range."""
    out = {}
    for label, (h, e) in series.items():
        p = observed_order(h, e, floor)
        out[label] = {"order": p if math.isfinite(p) else None, "points": len(e),
                      "above_floor": sum(v > floor for v in e), "error_min": min(e),
                      "error_max": max(e)}
    return out


def grouped(rows: Iterable[T], label: Callable[[T], str]) -> dict[str, list[T]]:
    """``rows`` by their ``label``, in the order the labels first appear."""
    out: dict[str, list[T]] = {}
    for r in rows:
        out.setdefault(label(r), []).append(r)
    return out


_MARKERS = "osD^vP*X<>"


def step_ticks(axis: Any, values: Iterable[float]) -> None:
    """Label a log axis at the steps used (a few, far enough apart), not at minor ticks."""
    from matplotlib.ticker import NullFormatter

    from .plots import sci_notation

    vals = sorted(set(float(v) for v in values))
    apart = all(b / a >= 1.4 for a, b in zip(vals, vals[1:]))  # labels that do not collide
    if 1 < len(vals) <= 8 and apart:
        axis.set_ticks(vals, [sci_notation(v) if v < 1 or v >= 1e4 else f"{v:g}" for v in vals])
        axis.set_minor_formatter(NullFormatter())


def default_styles(labels: Iterable[str]) -> dict[str, dict[str, Any]]:
    """A colour, marker and line style per label, the markers shrinking so
    that lines that coincide stay visible."""
    return {k: {"color": f"C{i % 10}", "marker": _MARKERS[i % len(_MARKERS)],
                "ls": ("-", "--", "-.", ":")[i % 4], "ms": max(3.0, 8.5 - 1.5 * i)}
            for i, k in enumerate(labels)}


def plot_orders(groups: Mapping[str, tuple[Sequence[float], Sequence[float]]], path: Path,
                title: str, xlabel: str = "step h (s)", ylabel: str = "error",
                floor: float = 0.0, styles: Mapping[str, Mapping[str, Any]] | None = None
                ) -> Any:
    """Error vs step on log-log axes, one line per group with its order in
    the legend, points at or below ``floor`` hollow; writes ``path``."""
    from .plots import sci_notation

    plt = pyplot()
    styles = styles or default_styles(groups)
    few = len(groups) <= 4  # a legend of a few lines fits below the axes, a long one beside
    fig, ax = plt.subplots(figsize=(8.0, 5.2) if few else (11.0, 5.0), layout="constrained")
    for label, (h, e) in groups.items():
        h_a, e_a = np.asarray(h, float), np.asarray(e, float)
        order = np.argsort(h_a)
        h_a, e_a = h_a[order], e_a[order]
        p = observed_order(h_a, e_a, floor)
        above = int(np.sum(e_a > floor))
        fit = (f"order {p:.2f}" if math.isfinite(p)
               else f"no order ({above} of {len(e_a)} above floor)")
        st = dict(styles[label])
        low = e_a <= floor
        ax.loglog(h_a, np.maximum(e_a, 1e-300), label=f"{label}: {fit}",
                  markevery=list(np.flatnonzero(~low)), **st)
        if low.any():
            ax.loglog(h_a[low], np.maximum(e_a[low], 1e-300), ls="none",
                      marker=st.get("marker", "o"), ms=st.get("ms", 6.0), mfc="white",
                      mec=st["color"])
    if floor > 0:
        ax.axhline(floor, color="0.4", lw=1, ls="-.",
                   label=f"round-off floor {sci_notation(floor)}: not fitted")
    step_ticks(ax.xaxis, [x for h, _ in groups.values() for x in h])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(loc="outside lower center" if few else "outside right upper", ncol=2 if few else 1,
               fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def plot_work_precision(series: Mapping[str, Sequence[Mapping[str, Any]]], path: Path,
                        title: str, error: str, ylabel: str, work: Sequence[tuple[str, str]],
                        floor: float = 0.0,
                        styles: Mapping[str, Mapping[str, Any]] | None = None,
                        unit: str | None = None) -> Any:
    """Row field ``error`` against each ``(field, label)`` of ``work``, one
    panel each, one line per series; writes ``path``."""
    from .plots import sci_notation

    plt = pyplot()
    styles = styles or default_styles(series)
    fig, ax = plt.subplots(1, len(work), figsize=(6.5 * len(work), 4.8), layout="constrained",
                           squeeze=False)
    ax = ax[0]
    for label, rs in series.items():
        err = [max(r[error], 1e-16) for r in rs]
        for a, (fld, _) in zip(ax, work):
            a.loglog([r[fld] for r in rs], err, label=label if a is ax[0] else None,
                     **styles[label])
    for a, (fld, xlabel) in zip(ax, work):
        a.set_xlabel(xlabel)
        if fld != "wall_time":
            step_ticks(a.xaxis, [r[fld] for rs in series.values() for r in rs])
        if floor > 0:
            a.axhline(floor, color="0.4", lw=1, ls="-.",
                      label=f"round-off floor {sci_notation(floor)}" + (f" {unit}" if unit else "")
                      if a is ax[0] else None)
        a.set_ylabel(ylabel)
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(title)
    fig.legend(loc="outside right upper", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig
