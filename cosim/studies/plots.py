"""The paper's figure panels for a run, and an overlay of runs (PNG).

Works on any result with the attributes of
:class:`cosim.reference.monolithic.SimulationResult` (``t, r, quat, nu, tau, e_r,
eta_tilde, r_d, q_d`` and, if recorded, ``sigma``).  Each ``*_figure`` function
builds a figure and returns it; :func:`plot_result` and :func:`plot_comparison`
write them as PNG.  :func:`figure_summary` says what a figure shows (titles,
labels, scales, limits, legends), for checks that a plot is the right one.

Importing this module imports neither matplotlib nor numba (a figure
does): a command forks the processes that draw (:class:`Painters`) before
it pays for either, and they import matplotlib while the command computes.
"""
from __future__ import annotations

import contextlib
import functools
import gc
import multiprocessing
import os
import pickle
import signal
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from ..errors import CosimError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: the TESTs' steady attitude bound, ``1 - |eta~| <= 1e-3``, as an angle (rad)
ATTITUDE_BOUND = 2.0 * np.arccos(1.0 - 1e-3)

#: signals a run may lack and still be plotted (its sliding-vector figure is then left out)
OPTIONAL = ("sigma",)


class PaperSignals:
    """The signals the paper's panels need, taken from a co-simulation result
    by name (defaults: :data:`cosim.studies.metrics.COSIM_SIGNALS`; a
    scenario's ``[plot]`` table maps other names)."""

    def __init__(self) -> None:
        self.missing: list[str] = []

    @classmethod
    def from_result(cls, res: Any, mapping: dict[str, str] | None = None) -> "PaperSignals":
        from .metrics import COSIM_SIGNALS

        self = cls()
        self.t = res.t
        for attr, sig in {**COSIM_SIGNALS, **(mapping or {})}.items():
            try:
                setattr(self, attr, res[sig])
            except KeyError:
                setattr(self, attr, None)
                if attr not in OPTIONAL:
                    self.missing.append(sig)
        return self


def load_run(path: str | Path, mapping: dict[str, str] | None = None) -> Any:
    """The paper signals of a saved run: a co-simulation's or the monolithic
    reference's ``result.npz`` (or the folder holding it); ``mapping`` as
    for :meth:`PaperSignals.from_result` (a co-simulation's)."""
    p = Path(path)
    if p.is_dir():
        p = p / "result.npz"
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such result (give a result.npz or its folder)")
    try:
        sig = _read_run(p, mapping)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise CosimError(f"{p}: not a readable result ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else 'damaged'}); give a "
                         f"result.npz written by 'auv-cosim run' or 'auv-cosim reference'"
                         ) from None
    if sig.missing:
        raise CosimError(f"{p}: not recorded: {', '.join(sig.missing)}")
    return sig


def _read_run(p: Path, mapping: dict[str, str] | None = None) -> Any:
    """The signals of the ``.npz`` at ``p`` (no pickled objects are read);
    raises ValueError for arrays that do not fit together."""
    if not zipfile.is_zipfile(p):
        raise ValueError("it is not an .npz archive (a zip of arrays)")
    with np.load(p, allow_pickle=False) as d:
        if "names" in d:
            from ..master import CosimResult

            names, units, data = list(map(str, d["names"])), list(map(str, d["units"])), d["data"]
            if data.ndim != 2 or data.shape[1] != len(names) or len(units) != len(names) \
                    or not np.issubdtype(data.dtype, np.floating) or not len(data):
                raise ValueError(f"its data ({data.shape}, {data.dtype}) do not match its "
                                 f"{len(names)} names and {len(units)} units")
            res = CosimResult(names=names, units=units, data=np.asarray(data, float))
            return PaperSignals.from_result(res, mapping)
        from .metrics import COSIM_SIGNALS

        sig = PaperSignals()
        sig.t = np.asarray(d["t"], float)
        for k in COSIM_SIGNALS:
            x = np.asarray(d[k], float) if k in d else None
            if x is not None and len(x) != len(sig.t):
                raise ValueError(f"{k} has {len(x)} rows, t has {len(sig.t)}")
            setattr(sig, k, x)
            if x is None and k not in OPTIONAL:
                sig.missing.append(k)
        return sig


_ANGLES = ("roll $\\phi$", "pitch $\\theta$", "yaw $\\psi$")


def _euler_deg(quat: np.ndarray) -> np.ndarray:
    from plant.quaternion import euler_from_quat  # (compiled: imported where drawn)

    return np.rad2deg(np.unwrap(euler_from_quat(quat), axis=0))


def desired_near_actual(actual_deg: np.ndarray, desired_deg: np.ndarray) -> np.ndarray:
    """``desired`` shifted, sample by sample, by the multiple of 360 deg that
    puts it nearest ``actual``: the same angle, drawn so that the gap reads as
    the rotation left, not as a full turn.  A sample where the shift changes is
    NaN, so that a 360 deg jump is not drawn as a motion."""
    k = np.round((actual_deg - desired_deg) / 360.0)
    out = desired_deg + 360.0 * k
    jump = np.zeros(out.shape, bool)
    jump[1:] = np.diff(k, axis=0) != 0
    out[jump] = np.nan
    return out


def sci_notation(x: float) -> str:
    """``5e-4`` rather than ``0.0005`` or ``5e-04``."""
    m, e = f"{x:.1e}".split("e")
    return f"{m.rstrip('0').rstrip('.')}e{int(e)}"


#: columns a long line is reduced to before it is drawn (:func:`thin_lines`):
#: more than an axes is wide in pixels (about 750 at the figures' 8 in, 110 dpi)
COLUMNS = 1000


def m4_indices(y: np.ndarray, columns: int = COLUMNS) -> np.ndarray:
    """The samples of ``y`` (one per time step) that draw it as it is drawn
    whole, ``columns`` columns across: the first, the last, the smallest and
    the largest sample of each column (M4, Jugel et al., "M4: a
    visualization-oriented time series data aggregation", VLDB 2014), so a
    chattering band keeps its envelope; and every NaN with the samples
    beside it, so a break in the line stays where it is.  Sorted indices."""
    n = len(y)
    width = -(-n // columns)
    padded = np.full(columns * width, np.nan)
    padded[:n] = y
    block = padded.reshape(columns, width)
    start = np.arange(columns) * width
    finite = np.isfinite(block)
    low = np.argmin(np.where(finite, block, np.inf), axis=1)
    high = np.argmax(np.where(finite, block, -np.inf), axis=1)
    gaps = np.flatnonzero(~np.isfinite(y))
    idx = np.concatenate([start, start + width - 1, start + low, start + high,
                          gaps - 1, gaps, gaps + 1])
    return np.unique(np.clip(idx, 0, n - 1))


def thin_lines(fig: Figure, columns: int = COLUMNS) -> None:
    """Every line of more than ``4 columns`` samples reduced to those of
    :func:`m4_indices`: the same picture, drawn in a fraction of the time.
    Lines of an axes that share their x data keep one set of samples (the
    union of theirs), so they stay comparable point by point."""
    for ax in fig.axes:
        groups: list[tuple[np.ndarray, list[Any]]] = []
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata(orig=True))
            if x.ndim != 1 or len(x) <= 4 * columns:
                continue
            for x0, members in groups:
                if x0 is x or (len(x0) == len(x) and np.array_equal(x0, x)):
                    members.append(line)
                    break
            else:
                groups.append((x, [line]))
        for x, lines in groups:
            idx = np.unique(np.concatenate([
                m4_indices(np.asarray(line.get_ydata(orig=True), float), columns)
                for line in lines]))
            for line in lines:
                line.set_data(x[idx], np.asarray(line.get_ydata(orig=True))[idx])


#: resolution of the PNGs (dots per inch); the figures are made at it, so
#: that the layout is measured with the text as it is drawn
DPI = 110

#: space around the decorations of an axes (tick labels, axis labels,
#: titles; inches): matplotlib's constrained-layout default, which laid the
#: figures out before :func:`stack_layout`
PAD = 3 / 72


def new_figure(rows: int, height: float, sharex: bool = False) -> tuple[Figure, list[Any]]:
    """A figure 8 in wide of ``rows`` axes stacked, for the Agg canvas
    (no pyplot: nothing is registered, nothing needs closing), laid out
    near where :func:`stack_layout` will put them: one made ahead
    (:func:`make_ahead`) if this process holds one of that shape, made
    with the same settings, else a new one."""
    from matplotlib import rcParams

    for k, (fig, rc) in enumerate(_AHEAD.get((rows, height, sharex), [])):
        # raw values compared: RcParams' own lookup of "backend" could pick one
        if dict.__eq__(rcParams, rc):
            del _AHEAD[rows, height, sharex][k]
            return fig, list(fig.axes)
    return _made_figure(rows, height, sharex)


def _made_figure(rows: int, height: float, sharex: bool) -> tuple[Figure, list[Any]]:
    from matplotlib import rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, height), dpi=DPI)
    renderer = FigureCanvasAgg(fig).get_renderer()
    renderer.mathtext_parser = _math_parser(renderer)
    # titles at the top of their axes, where matplotlib's automatic place
    # puts them when nothing is drawn above an axes (no ticks or labels on
    # top), without measuring the axis and spines again at every draw
    with rc_context({"axes.titley": 1.0}):
        axes = list(fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0])
    _place(fig, [(0.8, 0.05, 0.05 if sharex else 0.45, 0.25)] * rows)
    return fig, axes


#: figures made ahead by :func:`make_ahead`, by :func:`new_figure`'s
#: ``(rows, height, sharex)``, each with the settings (``rcParams``) it was made with
_AHEAD: dict[tuple[int, float, bool], list[tuple[Figure, dict[str, Any]]]] = {}

#: major tick objects made ahead on each axis of a figure made ahead: the
#: most a linear axis draws (its locator's at most 9 intervals: 10 ticks in
#: view) and one beyond each end, which matplotlib makes as well
TICKS_AHEAD = 12


def make_ahead(stop: Callable[[], bool] = lambda: False) -> None:
    """Make the figures a run's panels ask :func:`new_figure` for
    (:data:`FIGURES`, in :data:`DRAW_ORDER`), each axis with the tick
    objects a drawing makes (:data:`TICKS_AHEAD` major ticks, made from
    the axis's tick keywords as a drawing makes them, and its first minor
    tick), until ``stop()``: what a painter does while it waits for its job,
    about a fifth of a panel's time taken off it.  The processes forked from
    this one inherit them; a figure that a panel's code then changes gets
    every change, as a new one does, so the pictures are the same."""
    from matplotlib import rcParams

    rc = dict.copy(rcParams)
    for name in DRAW_ORDER:
        if stop():
            return
        fig, axes = _made_figure(*FIGURES[name])
        _AHEAD.setdefault(FIGURES[name], []).append((fig, rc))
        for axis in (axis for ax in axes for axis in (ax.xaxis, ax.yaxis)):
            if stop():  # kept with the ticks made so far: a drawing makes the others
                return
            axis.get_major_ticks(TICKS_AHEAD)
            axis.get_minor_ticks(1)


#: mathematical texts a process keeps parsed: the rehearsal and a run's six
#: panels parse about 80 (labels, legends, titles, the log axes' tick labels)
MATH_CACHE = 1024


class _Parses:
    """matplotlib's parse of a mathematical text, kept for every figure of
    this process and of the processes forked from it: a parse holds the
    glyphs' fonts, which a forked process must not share (they read their
    font files through one file offset; matplotlib opens its fonts again
    after a fork), so the first parse asked for in a new process gets the
    kept ones with that process's own fonts of the same files."""

    def __init__(self, parse: Callable[..., Any]) -> None:
        self.parse = parse
        self.kept: dict[tuple[Any, ...], Any] = {}
        self.pid = os.getpid()

    def __call__(self, *key: Any) -> Any:
        if self.pid != os.getpid():
            self._own_fonts()
        try:
            return self.kept[key]
        except KeyError:
            if len(self.kept) >= MATH_CACHE:
                self.kept.clear()
            done = self.kept[key] = self.parse(*key)
            return done

    def _own_fonts(self) -> None:
        from matplotlib.font_manager import get_font

        self.pid = os.getpid()
        for key, done in self.kept.items():
            glyphs = getattr(done, "glyphs", None)  # a raster parse holds no fonts
            if glyphs is not None:
                self.kept[key] = done._replace(
                    glyphs=[(get_font(g[0].fname), *g[1:]) for g in glyphs])


#: the parser of mathematical text of this process's figures (:func:`_math_parser`)
_MATH: list[Any] = []


def _math_parser(renderer: Any) -> Any:
    """One parser of mathematical text for the renderers of every figure
    (the first renderer's), so that a text parsed for one figure, or while
    the painter rehearses, is not parsed again for the next: matplotlib
    gives each renderer a parser of its own and keeps the last 50 parses
    of all of them; this one keeps :data:`MATH_CACHE` (:class:`_Parses`)."""
    if not _MATH:
        parser = renderer.mathtext_parser
        parse = getattr(type(parser), "_parse_cached", None)
        if hasattr(parse, "__wrapped__"):  # matplotlib's cache of parses, replaced
            parser._parse_cached = _Parses(functools.partial(parse.__wrapped__, parser))
        _MATH.append(parser)
    return _MATH[0]


def _ticks(fig: Figure) -> list[Any]:
    return [(a.xaxis.get_majorticklocs().tolist(), a.yaxis.get_majorticklocs().tolist())
            for a in fig.axes]


def _place(fig: Figure, outside: Sequence[tuple[float, float, float, float]]) -> None:
    """Stack the axes of ``fig``, each with room for the decorations
    ``outside`` it (left, right, below, above; inches) and :data:`PAD`."""
    axes = fig.axes
    w, h = fig.get_size_inches()
    left = max(o[0] for o in outside) + PAD
    right = max(o[1] for o in outside) + PAD
    gaps = [outside[i][2] + outside[i + 1][3] + 2 * PAD for i in range(len(axes) - 1)]
    top, bottom = outside[0][3] + PAD, outside[-1][2] + PAD
    height = (h - top - bottom - sum(gaps)) / len(axes)
    y = h - top
    for a, gap in zip(axes, gaps + [0.0]):
        a.set_position([left / w, (y - height) / h, (w - left - right) / w, height / h])
        y -= height + gap


def stack_layout(fig: Figure) -> None:
    """Place the stacked axes of ``fig`` so that their tick labels, axis
    labels and titles fit, with :data:`PAD` around them and the axes of
    equal height and aligned left edges: what matplotlib's constrained
    layout gives a single column, from a measurement of the decorations
    (again if the axes' new size changed their ticks) instead of its
    passes at every draw, which were most of a figure's time."""
    renderer = fig.canvas.get_renderer()
    for _ in range(3):
        ticks = _ticks(fig)
        outside = []
        for a in fig.axes:
            box = a.get_window_extent(renderer)
            tight = a.get_tightbbox(renderer, for_layout_only=True)
            outside.append(((box.x0 - tight.x0) / fig.dpi, (tight.x1 - box.x1) / fig.dpi,
                            (box.y0 - tight.y0) / fig.dpi, (tight.y1 - box.y1) / fig.dpi))
        _place(fig, outside)
        if _ticks(fig) == ticks:
            return


@functools.cache
def _minor_ticks_type() -> type:
    """:class:`MinorTicks`, made on first use (it is a matplotlib artist,
    and importing this module does not import matplotlib)."""
    from matplotlib.artist import Artist
    from matplotlib.collections import LineCollection
    from matplotlib.ticker import NullLocator

    class MinorTicks(Artist):
        """The minor tick marks and grid lines of an axis, drawn as what
        the axis's own minor ticks draw (the same tick-mark lines, the grid
        lines with the same style), at the same places, when the minor
        ticks have no labels: one line of markers and one collection of
        grid lines instead of a :class:`~matplotlib.axis.Tick` of five
        artists per location, which a log axis has dozens of.  The places
        are the minor locator's at draw time, as the axis's would be."""

        def __init__(self, axis: Any) -> None:
            super().__init__()
            self.axis = axis
            self.locator = axis.get_minor_locator()
            self.tick = axis.get_minor_ticks(1)[0]  # a tick in the axis's minor style
            g = self.tick.gridline
            self.grid = LineCollection(
                [], colors=[g.get_color()], linewidths=[g.get_linewidth()],
                linestyles=[g.get_linestyle()], alpha=g.get_alpha(),
                capstyle=g.get_solid_capstyle(), antialiaseds=[g.get_antialiased()],
                transform=g.get_transform(), zorder=g.get_zorder())
            self.grid.set_clip_path(axis.axes.patch)
            self.grid.set_visible(g.get_visible())
            self.set_zorder(axis.get_zorder())
            self.set_in_layout(False)  # the axis's tick marks are outside its layout too
            axis.set_minor_locator(NullLocator())

        def locations(self) -> np.ndarray:
            """Where it draws, now (:func:`_minor_locations`)."""
            return _minor_locations(self.axis, self.locator)

        def draw(self, renderer: Any) -> None:
            if not self.get_visible():
                return
            locs = self.locations()
            y = self.axis.axis_name == "y"
            ends = np.zeros((len(locs), 2, 2))
            ends[:, :, 1 if y else 0] = locs[:, None]
            ends[:, 1, 0 if y else 1] = 1.0
            self.grid.set_segments(ends)
            self.grid.draw(renderer)
            for line in (self.tick.tick1line, self.tick.tick2line):
                if line.get_visible():
                    across = np.full(len(locs), (line.get_xdata if y else line.get_ydata)()[0])
                    line.set_data((across, locs) if y else (locs, across))
                    line.draw(renderer)
            self.stale = False

    return MinorTicks


def _minor_locations(axis: Any, locator: Any) -> np.ndarray:
    """The places the minor ticks of ``axis`` would be drawn at with
    ``locator`` as its minor locator: the locator's, less the major ticks'
    places, within the view (as matplotlib's ``Axis._update_ticks``)."""
    ticker = axis.minor
    null, ticker.locator = ticker.locator, locator
    try:
        locs = np.asarray(axis.get_minorticklocs(), float)
    finally:
        ticker.locator = null
    tr = axis.get_transform()
    lo, hi = sorted(tr.transform(np.asarray(axis.get_view_interval(), float)))
    at = tr.transform(locs)
    tol = 1e-10 * (hi - lo)  # matplotlib's _interval_contains_close
    return locs[(at >= lo - tol) & (at <= hi + tol)]


def _keep_ticks(axis: Any) -> None:
    """Make ``axis`` find its ticks and measure their labels again only
    when its view or its place on the figure has changed: matplotlib finds
    them (the locator's places, the formatter's labels, each tick moved
    and labelled) at every measurement of the axis, of its label and of
    its spine and at its draw, eight times a panel, and measures the labels
    four times, where they are the same but after :func:`stack_layout` has
    moved the axes.  For a figure whose texts, scales, locators and
    formatters are set (a panel's, when it is saved)."""
    update = getattr(axis, "_update_ticks", None)
    measure = getattr(axis, "_get_ticklabel_bboxes", None)
    if update is None or measure is None:  # a matplotlib without them: measured as it does
        return
    if getattr(update, "keeps_ticks", False):  # a figure saved again: kept already
        return
    kept: list[Any] = [None, [], None, None]  # the view and place, ticks, their labels' boxes

    def update_ticks() -> list[Any]:
        key = (tuple(axis.get_view_interval()), axis.axes.bbox.bounds)
        if kept[0] != key:
            kept[:] = [key, update(), None, None]
        return list(kept[1])

    def ticklabel_boxes(ticks: list[Any], renderer: Any) -> Any:
        if ticks != kept[1]:
            return measure(ticks, renderer)
        if kept[3] is not renderer:
            kept[2], kept[3] = measure(ticks, renderer), renderer
        return [list(boxes) for boxes in kept[2]]

    update_ticks.keeps_ticks = True  # type: ignore[attr-defined]
    axis._update_ticks, axis._get_ticklabel_bboxes = update_ticks, ticklabel_boxes


def minor_ticks_as_collections(fig: Figure) -> None:
    """The minor ticks of every log axis of ``fig`` whose minor ticks are
    unlabelled drawn by a :class:`MinorTicks` (the same marks and grid
    lines) instead of a tick object each; an axis whose minor ticks carry
    labels (one that spans about a decade or less) keeps them."""
    from matplotlib.ticker import NullLocator

    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() != "log" or isinstance(axis.get_minor_locator(), NullLocator):
                continue
            locs = axis.get_minorticklocs()
            if any(axis.get_minor_formatter().format_ticks(locs)):
                continue
            ax.add_artist(_minor_ticks_type()(axis))


#: zlib's level for the PNGs (PIL's default is 6): the same pixels, a run's
#: six panels encoded in 0.13 s of processor time instead of 0.21 s, in 8 %
#: more bytes (566 kB instead of 523 kB for TEST 3); levels 1-3 are zlib's
#: fast strategy, and 3 the smallest of them
PNG_COMPRESSION = 3


def _save(fig: Figure, path: Path) -> Path:
    thin_lines(fig)
    minor_ticks_as_collections(fig)
    for axes in fig.axes:
        for axis in (axes.xaxis, axes.yaxis):
            _keep_ticks(axis)
    stack_layout(fig)
    png = {"dpi": DPI, "format": "png", "pil_kwargs": {"compress_level": PNG_COMPRESSION}}
    if not isinstance(path, (str, os.PathLike)):  # a file object (the benchmark's)
        fig.savefig(path, **png)
        return path
    # written whole or not at all: a killed command, or a helper left drawing
    # by a painter that died while the command draws the same panel, never
    # leaves a half PNG
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        fig.savefig(tmp, **png)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _window(t: np.ndarray, t_from: float) -> tuple[np.ndarray, str]:
    """The samples at ``t >= t_from`` and a caption; the whole run if fewer than two."""
    w = t >= t_from - 1e-9
    if w.sum() >= 2:
        return w, f"steady window t >= {t_from:g} s"
    return np.ones(len(t), bool), f"whole run (none at t >= {t_from:g} s)"


def _log_limits(ax: Any, values: Sequence[np.ndarray], bound: float | None = None) -> None:
    """y limits of a log axis holding the positive ``values`` and ``bound``."""
    pos = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in values] + [np.array([])])
    if bound is not None:
        pos = np.append(pos, bound)
    if pos.size:
        ax.set_ylim(pos.min() / 3.0, pos.max() * 3.0)


#: the figure each panel is drawn on: :func:`new_figure`'s ``(rows, height
#: (in), sharex)``, which a painter makes ahead (:func:`make_ahead`)
FIGURES: dict[str, tuple[int, float, bool]] = {
    "attitude": (3, 7, True), "velocities": (2, 6, True), "quaternion": (2, 6, True),
    "position_error": (3, 8.5, False), "forces": (2, 6, True),
    "sliding_vector": (3, 8.5, False)}


def _three_by_two(name: str, t: np.ndarray, x: np.ndarray, labels: Sequence[str],
                  ylabels: Sequence[str], title: str) -> Figure:
    """The panel ``name``: columns 1-3 of ``x`` above, 4-6 below (linear / angular)."""
    fig, ax = new_figure(*FIGURES[name])
    for row in range(2):
        for i in range(3):
            ax[row].plot(t, x[:, 3 * row + i], label=labels[3 * row + i])
        ax[row].set_ylabel(ylabels[row])
        ax[row].legend(ncol=3)
        ax[row].grid(True, alpha=0.3)
    ax[0].set_title(title)
    ax[-1].set_xlabel("t (s)")
    return fig


def attitude_figure(res: Any, title: str) -> Figure:
    """zyx Euler angles, actual and desired; the desired angles are drawn
    within 180 deg of the actual ones (:func:`desired_near_actual`)."""
    fig, ax = new_figure(*FIGURES["attitude"])
    t = res.t
    e = _euler_deg(res.quat)
    ed = desired_near_actual(e, _euler_deg(res.q_d))
    for i in range(3):
        ax[i].plot(t, e[:, i], label="actual")
        ax[i].plot(t, ed[:, i], "--", label="desired (mod 360 deg, nearest the actual)")
        ax[i].set_ylabel(f"{_ANGLES[i]} (deg)")
        ax[i].grid(True, alpha=0.3)
    ax[0].legend()
    ax[0].set_title(f"{title}: attitude (zyx Euler angles)")
    ax[-1].set_xlabel("t (s)")
    return fig


def quaternion_figure(res: Any, title: str) -> Figure:
    fig, ax = new_figure(*FIGURES["quaternion"])
    for i, n in enumerate(("$\\eta$", "$\\epsilon_1$", "$\\epsilon_2$", "$\\epsilon_3$")):
        ax[0].plot(res.t, res.quat[:, i], label=n)
    ax[0].set_ylabel("quaternion (1)")
    ax[0].legend(ncol=4)
    ax[0].set_title(f"{title}: attitude quaternion and error $\\tilde\\eta$")
    ax[1].plot(res.t, np.reshape(res.eta_tilde, -1))
    ax[1].set_ylabel("$\\tilde\\eta$ (1)")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[-1].set_xlabel("t (s)")
    return fig


def position_error_figure(res: Any, title: str, steady_from: float = 10.0) -> Figure:
    """The components of ``e_r`` over the run; ``|e_r|`` and the attitude
    error angle ``2 acos|eta~|`` on log axes in the steady window, against the
    paper's position accuracy and the TESTs' attitude bound."""
    from controller.references import attitude_error_angle
    from .metrics import TOLERANCE as POSITION_BOUND

    t = res.t
    fig, ax = new_figure(*FIGURES["position_error"])
    for i, n in enumerate("xyz"):
        ax[0].plot(t, res.e_r[:, i], label=f"$e_{n}$")
    ax[0].set_ylabel("position error (m)")
    ax[0].ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useMathText=True)
    ax[0].legend(ncol=3)
    ax[0].set_title(f"{title}: position error $e_r = r - r_d$")

    w, caption = _window(t, steady_from)
    with np.errstate(over="ignore"):  # a diverged run: squares of its huge values overflow to inf
        pos = np.linalg.norm(res.e_r[w], axis=1)
    att = attitude_error_angle(np.reshape(res.eta_tilde, -1)[w])
    ax[1].semilogy(t[w], pos, color="C0", label=f"$|e_r|$, largest {pos.max():.2g} m")
    ax[1].axhline(POSITION_BOUND, color="k", ls="--", lw=1,
                  label=f"{sci_notation(POSITION_BOUND)} m: the paper's steady accuracy "
                  "(Fig. 6 zoom)")
    ax[1].set_ylabel("$|e_r|$ (m)")
    ax[1].set_title(f"{caption}, log scale")
    _log_limits(ax[1], [pos], POSITION_BOUND)
    ax[2].semilogy(t[w], att, color="C3",
                   label=f"$\\tilde\\theta = 2\\,\\arccos|\\tilde\\eta|$, "
                   f"largest {att.max():.2g} rad")
    ax[2].axhline(ATTITUDE_BOUND, color="k", ls="--", lw=1,
                  label=f"{ATTITUDE_BOUND:.3g} rad ($1 - |\\tilde\\eta| = 10^{{-3}}$): "
                  "the TESTs' steady bound")
    ax[2].set_ylabel("attitude error $\\tilde\\theta$ (rad)")
    _log_limits(ax[2], [att], ATTITUDE_BOUND)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("t (s)")
    for a in ax[1:]:
        a.legend(loc="center right", fontsize=8)
    return fig


def sliding_vector_figure(res: Any, title: str, steady_from: float = 10.0) -> Figure:
    """The sliding vector (48), ``sigma = nu - nu_r``: its linear and angular
    components over the run with the reaching time, and their magnitudes on a
    log axis in the steady window (the 2-SM estimate: ``O(Ts^2)``)."""
    from .metrics import SIGMA_TOL, reaching_time
    t, s = res.t, np.asarray(res.sigma, float)
    fig, ax = new_figure(*FIGURES["sliding_vector"])
    names = [f"$\\sigma_{i}$" for i in range(1, 7)]
    for row, unit in ((0, "m/s"), (1, "rad/s")):
        for i in range(3):
            ax[row].plot(t, s[:, 3 * row + i], label=names[3 * row + i])
        ax[row].set_ylabel(f"{'linear' if row == 0 else 'angular'} $\\sigma$ ({unit})")
    t_r = reaching_time(t, s, SIGMA_TOL)
    if np.isfinite(t_r):
        for a in ax[:2]:
            a.axvline(t_r, color="k", ls=":", lw=1,
                      label=f"$t_r$ = {t_r:.3g} s: max$_i|\\sigma_i|$ < {SIGMA_TOL:g} from here on")
    for a in ax[:2]:
        a.legend(ncol=2, fontsize=8)
    ax[0].set_title(f"{title}: sliding vector $\\sigma = \\nu - \\nu_r$, eq. (48)")

    w, caption = _window(t, steady_from)
    with np.errstate(over="ignore"):  # a diverged run: squares of its huge values overflow to inf
        lin, ang = np.linalg.norm(s[w, :3], axis=1), np.linalg.norm(s[w, 3:], axis=1)
    ax[2].semilogy(t[w], lin, label=f"$|\\sigma_{{1:3}}|$ (m/s), largest {lin.max():.2g}")
    ax[2].semilogy(t[w], ang, label=f"$|\\sigma_{{4:6}}|$ (rad/s), largest {ang.max():.2g}")
    ax[2].set_ylabel("$|\\sigma|$ (m/s, rad/s)")
    ax[2].set_title(f"{caption}, log scale: the 2-SM band is $O(T_s^2)$")
    _log_limits(ax[2], [lin, ang])
    ax[2].legend(fontsize=8)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("t (s)")
    return fig


#: the panels of one run by file name (without ``.png``): ``figure(res, title, steady_from)``
PANELS: dict[str, Callable[[Any, str, float], Figure]] = {
    "attitude": lambda res, title, steady_from: attitude_figure(res, title),
    "velocities": lambda res, title, steady_from: _three_by_two(
        "velocities", res.t, res.nu, ("u", "v", "w", "p", "q", "r"),
        ("linear (m/s)", "angular (rad/s)"), f"{title}: body velocities"),
    "quaternion": lambda res, title, steady_from: quaternion_figure(res, title),
    "position_error": position_error_figure,
    "forces": lambda res, title, steady_from: _three_by_two(
        "forces", res.t, res.tau, [f"$\\tau_{i}$" for i in range(1, 7)],
        ("force (N)", "torque (N m)"), f"{title}: actuator forces and torques"),
    "sliding_vector": sliding_vector_figure,
}

#: processes that draw the panels of :func:`plot_result` (1: this process);
#: unset, one per core up to one per panel
WORKERS_ENV = "AUV_PLOT_WORKERS"


def panel_names(res: Any) -> list[str]:
    """The panels of ``res``: the sliding-vector one only if ``sigma`` was recorded."""
    return [n for n in PANELS if n != "sliding_vector" or getattr(res, "sigma", None) is not None]


def paper_figures(res: Any, title: str, steady_from: float = 10.0) -> dict[str, Figure]:
    """The figures of one run by file name (without ``.png``)."""
    return {name: PANELS[name](res, title, steady_from) for name in panel_names(res)}


def draw_panel(name: str, res: Any, title: str, steady_from: float, path: Path) -> Path:
    """Build the panel ``name`` of ``res`` and write it to ``path``."""
    return _save(PANELS[name](res, title, steady_from), path)


def plot_workers(panels: int) -> int:
    """How many processes draw ``panels`` panels: ``$AUV_PLOT_WORKERS``, else
    one per core up to one per panel; 1 (this process) where processes
    cannot be forked."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    env = os.environ.get(WORKERS_ENV, "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise CosimError(f"${WORKERS_ENV} = {env!r}: give a whole number of processes "
                             f"(1: draw in this process)") from None
    return max(1, min(panels, os.cpu_count() or 1))


#: the order in which a run's panels are shared out: the dearest first (the
#: log axes' minor ticks are most of a figure's cost), dealt in turn to the
#: processes that draw, so that their shares cost about the same
DRAW_ORDER = ("position_error", "sliding_vector", "forces", "attitude", "velocities",
              "quaternion")


class Painters:
    """Processes that draw a run's panels, side by side, forked from this one.

    One process, the painter, is forked by :meth:`start` before a command's
    work: it gets ready (:func:`get_ready`: imports matplotlib, draws a
    first figure, then the panels' texts and figures ahead) while the
    command loads and steps, on a core the command leaves idle.  Given the
    panels, it reads the run's ``result.npz`` and forks a helper for each
    further share (``workers`` shares in all, :data:`DRAW_ORDER` dealt in turn), so
    that the helpers start with what it loaded and warmed and none imports
    matplotlib again.  Forked once the result is in memory (``res``), the
    painter shares it with this process instead (nothing is copied or
    sent).  The pictures are the bytes this process would draw; panels no
    process drew (none was forked, or one ended) are drawn by this one."""

    def __init__(self, workers: int, res: Any = None) -> None:
        self._res = res
        self._conn: Any = None
        self._proc: Any = None
        if workers > 0:
            ctx = multiprocessing.get_context("fork")
            mine, theirs = ctx.Pipe()
            # this process's end is closed in the painter, so that the painter
            # sees the pipe close when this process ends, however it ends
            self._proc = ctx.Process(target=_paint, args=(theirs, mine, res, workers),
                                     daemon=True, name="panel painter")
            self._proc.start()
            theirs.close()
            self._conn = mine

    @classmethod
    def start(cls, enabled: bool = True) -> "Painters":
        """Painters for a run still to come (:func:`plot_workers` shares);
        none when ``enabled`` is false or the panels are drawn here."""
        n = plot_workers(len(PANELS)) if enabled else 0
        return cls(n if n > 1 else 0)

    def draw(self, res: Any, out_dir: str | Path, title: str | None = None,
             steady_from: float = 10.0, saved: Path | None = None,
             mapping: dict[str, str] | None = None) -> list[Path]:
        """Write the panels of ``res`` into ``out_dir``; returns the PNG
        paths.  The painters draw from ``saved``, the run's ``result.npz``
        (its signals named by ``mapping``), or from the result they were
        forked with."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        title = title or getattr(getattr(res, "experiment", None), "name", "run")
        names = panel_names(res)
        todo = sorted(names, key=DRAW_ORDER.index)
        source = (Path(saved), mapping) if saved is not None else None
        if self._conn is not None and (source is not None or self._res is not None):
            replies: list[tuple[str, str, Any]] = []
            try:
                self._conn.send((todo, title, steady_from, out, source))
                replies = self._conn.recv()
            except (EOFError, OSError):  # the painter has ended: what is left is drawn here
                pass
            for status, name, value in replies:
                if status != "ok":
                    raise value
                todo.remove(name)
        for name in todo:
            draw_panel(name, res, title, steady_from, out / f"{name}.png")
        return [out / f"{name}.png" for name in names]

    def close(self) -> None:
        """End the painter (it ends when its pipe closes)."""
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.send(None)
            self._conn.close()
            self._proc.join(5)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
        self._conn = self._proc = None

    def __enter__(self) -> "Painters":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _paint(conn: Any, kept: Any, res: Any, workers: int) -> None:
    """The painter's life: get ready, then draw the panels of each job it is
    sent, with ``workers - 1`` helpers, until told to stop or the command's
    end of the pipe closes."""
    kept.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the command's to handle
    get_ready(rehearsal=res is None, stop=conn.poll)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        names, title, steady_from, out, source = job
        try:
            sig = res if source is None else load_run(*source)
        except Exception:  # noqa: BLE001 -- an .npz it cannot read: the command draws them all
            replies = []
        else:
            shares = [names[i::workers] for i in range(workers)]
            helpers = [_helper(share, sig, title, steady_from, out) for share in shares[1:]
                       if share]
            replies = [_draw_one(name, sig, title, steady_from, out) for name in shares[0]]
            for pid, reading in helpers:
                with os.fdopen(reading, "rb") as f:
                    with contextlib.suppress(EOFError, pickle.UnpicklingError):
                        replies += pickle.load(f)  # nothing from a helper that died
                os.waitpid(pid, 0)
        try:
            conn.send(_sendable(replies))
        except OSError:  # the command has gone
            return


def _helper(names: Sequence[str], sig: Any, title: str, steady_from: float,
            out: Path) -> tuple[int, int]:
    """Fork a process that draws ``names`` and writes its replies to a pipe;
    returns its pid and the pipe's reading end."""
    reading, writing = os.pipe()
    pid = os.fork()
    if pid == 0:  # the helper: draw, write, and end without this process's exit handlers
        status = 0
        try:
            os.close(reading)
            replies = [_draw_one(name, sig, title, steady_from, out) for name in names]
            with os.fdopen(writing, "wb") as f:
                pickle.dump(_sendable(replies), f)
        except BaseException:  # noqa: BLE001 -- what it did not draw, the command draws
            status = 1
        finally:
            os._exit(status)
    os.close(writing)
    return pid, reading


def _draw_one(name: str, sig: Any, title: str, steady_from: float,
              out: Path) -> tuple[str, str, Any]:
    """``("ok", name, path)``, or ``("error", name, exception)``."""
    try:
        return "ok", name, draw_panel(name, sig, title, steady_from, out / f"{name}.png")
    except Exception as exc:  # noqa: BLE001 -- the command raises it
        return "error", name, exc


def _sendable(replies: list[tuple[str, str, Any]]) -> list[tuple[str, str, Any]]:
    """``replies`` with an exception that does not pickle told as a
    :class:`CosimError` of its type and message."""
    out = []
    for status, name, value in replies:
        if status != "ok":
            try:
                pickle.dumps(value)
            except Exception:  # noqa: BLE001 -- any failure to pickle
                value = CosimError(f"drawing {name}: {type(value).__name__}: {value}")
        out.append((status, name, value))
    return out


def rehearsal_run(n: int = 201) -> PaperSignals:
    """A made-up run of ``n`` samples over 20 s with every signal the panels
    draw, its errors falling over the decades a TEST's do: what
    :func:`rehearse` draws its panels of."""
    sig = PaperSignals()
    t = np.linspace(0.0, 20.0, n)
    fall = np.exp(-t)[:, None]
    sig.t = t
    sig.quat = sig.q_d = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    sig.nu = sig.tau = np.sin(t)[:, None] * np.ones(6)
    sig.e_r = 1e-4 * fall * np.ones(3) + 1e-7
    sig.eta_tilde = np.cos(1e-5 * (1.0 + fall[:, 0]))
    sig.r = sig.r_d = np.zeros((n, 3))
    sig.sigma = 1e-3 * fall * np.ones(6) + 1e-6
    return sig


def get_ready(rehearsal: bool = True, stop: Callable[[], bool] = lambda: False) -> None:
    """What a painter does before its first job: :func:`rehearse` and
    :func:`make_ahead` (unless it was forked with the result, when there is
    no run to wait for; until ``stop()``, which says that the job has
    come), then
    leave what this process holds (the command's modules, matplotlib's, the
    rehearsal's parses) to no collection of the garbage collector again
    (``gc.freeze``): it would walk them at every full collection while a
    panel is drawn, about a tenth of a panel's time, and they live as long
    as the painter and its helpers."""
    if rehearsal:
        rehearse(stop)
        make_ahead(stop)
    if not stop():  # a tenth of a second the job does not wait for
        gc.collect()
    gc.freeze()


def rehearse(stop: Callable[[], bool] = lambda: False) -> None:
    """Import matplotlib and draw a figure with the panels' kinds of text
    (plain, mathematical, log-axis tick labels), so that the fonts, the
    parser of mathematical text and Agg are loaded before the first panel
    (and what the panels import: not the campaigns' machinery, whose
    tolerance :func:`position_error_figure` draws); then build the panels
    of :func:`rehearsal_run` and measure their mathematical texts (titles,
    axis labels, legends), so that those the run's panels share with them
    are parsed already (:func:`_math_parser`); not their tick labels, whose
    ticks cost more to make than their parses save.  It stops before the
    next panel or text once ``stop()`` is true: a text not parsed yet is parsed
    when it is drawn, and the run's panels do not wait for the rehearsal."""
    import io

    from . import metrics  # noqa: F401 -- with the physics the panels compute with

    fig, ax = new_figure(2, 3)
    ax[0].plot([0.0, 1.0], [1.0, 2.0], label="$\\sigma_1$")
    ax[0].legend()
    ax[0].set_title("$e_r = r - r_d$")
    ax[1].semilogy([0.0, 1.0], [1e-6, 1e-3])
    ax[1].grid(True, which="both")
    stack_layout(fig)
    fig.savefig(io.BytesIO(), format="png", dpi=DPI)
    run = rehearsal_run()
    for name in DRAW_ORDER:
        if stop():
            return
        fig = PANELS[name](run, "", 10.0)
        renderer = fig.canvas.get_renderer()
        for text in _texts(fig):
            if stop():  # the job does not wait for the rest of a rehearsal panel
                return
            if "$" in text.get_text():
                text.get_window_extent(renderer)


def _texts(fig: Figure) -> list[Any]:
    """The titles, axis labels and legend entries of ``fig``'s axes (not
    through ``findobj``, which would make every axis's ticks)."""
    texts = []
    for a in fig.axes:
        texts += [a.title, a.xaxis.label, a.yaxis.label]
        if a.get_legend() is not None:
            texts += a.get_legend().get_texts()
    return texts


def plot_result(res: Any, out_dir: str | Path, title: str | None = None,
                steady_from: float = 10.0, workers: int | None = None) -> list[Path]:
    """Write the panels of one run into ``out_dir``; returns the PNG paths.

    ``workers`` processes (default :func:`plot_workers`) forked now draw
    them side by side (:class:`Painters`), or this process (1).
    matplotlib's cost is per figure (tick and text layout), a few tenths of
    a second each; the pictures are the same bytes whichever process draws
    them."""
    n = plot_workers(len(PANELS)) if workers is None else workers
    n = min(n, len(panel_names(res)))
    with Painters(n if n > 1 else 0, res) as painters:
        return painters.draw(res, out_dir, title, steady_from)


_RUN_STYLES = ("-", "--", ":", "-.")


def comparison_figure(runs: Sequence[Any], labels: Sequence[str],
                      title: str | None = None) -> Figure:
    """Overlay of position error, attitude error angle and force of runs;
    each run has its own colour and line style, so that runs that coincide
    stay visible."""
    from controller.references import attitude_error_angle
    fig, ax = new_figure(3, 8, sharex=True)
    for k, (res, label) in enumerate(zip(runs, labels)):
        style = dict(color=f"C{k % 10}", ls=_RUN_STYLES[k % len(_RUN_STYLES)], label=label)
        ax[0].plot(res.t, np.linalg.norm(res.e_r, axis=1), **style)
        ax[1].plot(res.t, attitude_error_angle(np.reshape(res.eta_tilde, -1)), **style)
        ax[2].plot(res.t, np.linalg.norm(res.tau[:, :3], axis=1), **style)
    ax[0].set_ylabel("$|r - r_d|$ (m)")
    ax[0].set_yscale("log")
    ax[1].set_ylabel("attitude error $2\\,\\arccos|\\tilde\\eta|$ (rad)")
    ax[1].set_yscale("log")
    ax[2].set_ylabel("force $|\\tau_{1:3}|$ (N)")
    ax[2].set_xlabel("t (s)")
    ax[0].set_title(title or f"{' vs '.join(labels)}: tracking errors and force")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    ax[0].legend()
    return fig


def plot_comparison(runs: Sequence[Any], labels: Sequence[str], path: str | Path,
                    title: str | None = None) -> Path:
    """Write :func:`comparison_figure` to ``path``."""
    return _save(comparison_figure(runs, labels, title), Path(path))


def figure_summary(fig: Figure) -> dict[str, Any]:
    """What ``fig`` shows: its title and legends and, per axes, the title,
    axis labels, scales, y limits, the number of lines, the legend's entries
    and the range of the plotted y data (positive values only on a log axis)."""
    axes = []
    for a in fig.axes:
        ys = []
        for line in a.get_lines():
            y = np.asarray(line.get_ydata(), float)
            y = y[np.isfinite(y)]
            ys.append(y[y > 0] if a.get_yscale() == "log" else y)
        data = np.concatenate(ys) if ys else np.array([])
        legend = a.get_legend()
        axes.append({
            "title": a.get_title(), "xlabel": a.get_xlabel(), "ylabel": a.get_ylabel(),
            "xscale": a.get_xscale(), "yscale": a.get_yscale(), "ylim": a.get_ylim(),
            "lines": len(ys),
            "legend": [x.get_text() for x in legend.get_texts()] if legend else [],
            "data_range": (float(data.min()), float(data.max())) if data.size else None,
        })
    return {"title": fig.get_suptitle(),
            "legend": [x.get_text() for lg in fig.legends for x in lg.get_texts()],
            "axes": axes}
