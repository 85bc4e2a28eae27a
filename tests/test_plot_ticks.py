"""A log axis's unlabelled minor ticks are drawn as one line of tick marks
and one collection of grid lines, at the places and in the style of the
axis's own minor ticks, with the same picture; a mathematical text is
parsed once in a process (and the painter's rehearsal parses the panels'
fixed texts before the run ends), and a forked process draws the same
bytes from the parses it inherits."""
import io
import multiprocessing

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.ticker import NullLocator

import cosim.studies.plots as plots
from cosim.studies.plots import (PANELS, minor_ticks_as_collections, new_figure, rehearse,
                                 stack_layout, thin_lines)


@pytest.fixture(scope="module")
def run():
    from cosim.reference.monolithic import simulate

    return simulate("TEST3", t_end=11.0, output_interval=1e-3)


def _drawn(res, name, collections):
    """The panel ``name`` laid out and drawn, its minor ticks as collections
    or as matplotlib's ticks; and its pixels."""
    fig = PANELS[name](res, "TEST3", 10.0)
    thin_lines(fig)
    if collections:
        minor_ticks_as_collections(fig)
    stack_layout(fig)
    fig.canvas.draw()
    return fig, np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)


def _minor_ticks(ax):
    return [a for a in ax.get_children() if type(a).__name__ == "MinorTicks"]


@pytest.mark.parametrize("name", ["position_error", "sliding_vector"])
def test_minor_ticks_are_drawn_where_and_as_the_axis_draws_them(run, name):
    fig, mine = _drawn(run, name, collections=True)
    ref, theirs = _drawn(run, name, collections=False)
    logs = [(a, b) for a, b in zip(fig.axes, ref.axes) if a.get_yscale() == "log"]
    assert logs
    for a, b in logs:
        (ticks,) = _minor_ticks(a)
        assert isinstance(a.yaxis.get_minor_locator(), NullLocator)  # no Tick objects
        assert a.yaxis.get_minorticklocs().size == 0
        lo, hi = b.get_ylim()
        theirs_locs = [t for t in b.yaxis.get_minorticklocs() if lo <= t <= hi]
        assert len(theirs_locs) >= 10  # several decades of 8 minor ticks
        np.testing.assert_allclose(ticks.locations(), theirs_locs, rtol=1e-12)
        segments = ticks.grid.get_segments()
        assert len(segments) == len(theirs_locs)
        np.testing.assert_allclose([s[0][1] for s in segments], theirs_locs, rtol=1e-12)
        grid = b.yaxis.get_minor_ticks()[0].gridline
        assert ticks.grid.get_alpha() == grid.get_alpha() == 0.3
        assert ticks.grid.get_linewidth()[0] == grid.get_linewidth()
        np.testing.assert_allclose(ticks.grid.get_color()[0][:3],
                                   to_rgb(grid.get_color()))
        np.testing.assert_allclose(ticks.tick.tick1line.get_ydata(), theirs_locs, rtol=1e-12)
    for a in fig.axes:  # a linear axis has no minor ticks to replace
        if a.get_yscale() != "log":
            assert not _minor_ticks(a)
    assert mine.shape == theirs.shape
    far = np.abs(mine - theirs).max(axis=2)
    # the same picture: without the minor grid lines 5 % of the pixels
    # differ, with them at half their length 2.6 %
    assert (far > 0).mean() < 1e-3 and far.max() <= 4, ((far > 0).mean(), far.max())


def test_minor_ticks_that_carry_labels_stay_the_axis_ticks():
    fig, (ax,) = new_figure(1, 3)
    ax.semilogy([0.0, 1.0], [2.0, 5.0])  # under a decade: the minor ticks are labelled
    ax.set_ylim(2.0, 5.0)
    ax.grid(True, which="both")
    minor_ticks_as_collections(fig)
    stack_layout(fig)
    fig.canvas.draw()
    assert not _minor_ticks(ax)
    assert len(ax.yaxis.get_minorticklocs()) > 0
    assert any(t.get_text() for t in ax.yaxis.get_minorticklabels())


def _parses():
    return plots._MATH[0]._parse_cached


def test_a_text_is_parsed_once_for_all_the_figures_of_a_process(monkeypatch):
    calls = []
    for _ in range(2):
        fig, (ax,) = new_figure(1, 3)
        parses = _parses()
        monkeypatch.setattr(parses, "parse", lambda *key, f=parses.parse: calls.append(key[0])
                            or f(*key))
        ax.set_ylabel("a label only this test has: $\\omega_{17}$ (rad/s)")
        fig.savefig(io.BytesIO(), format="png")
    assert calls.count("a label only this test has: $\\omega_{17}$ (rad/s)") == 1


def test_the_rehearsal_parses_the_panels_texts_that_do_not_depend_on_the_run(
        run, monkeypatch):
    new_figure(1, 1)  # this process's parser made, then emptied: a painter's at its start
    _parses().kept.clear()
    rehearse()
    parsed = []
    parses = _parses()
    monkeypatch.setattr(parses, "parse", lambda *key, f=parses.parse: parsed.append(key[0])
                        or f(*key))
    for name in PANELS:
        fig = PANELS[name](run, "TEST3", 10.0)
        fig.savefig(io.BytesIO(), format="png")
    # left: the titles (the scenario's name), legends with the run's
    # numbers, tick labels of the run's limits
    assert parsed and all("TEST3" in s or any(c.isdigit() for c in s) for s in parsed), parsed
    assert len(parsed) <= 25, parsed


def _draw_to(conn, res):
    buf = io.BytesIO()
    plots.draw_panel("sliding_vector", res, "TEST3", 10.0, buf)
    conn.send(buf.getvalue())


def test_a_forked_process_draws_from_the_parses_it_inherits_the_same_bytes(run, tmp_path):
    here = io.BytesIO()
    plots.draw_panel("sliding_vector", run, "TEST3", 10.0, here)  # its texts parsed here
    ctx = multiprocessing.get_context("fork")
    mine, theirs = ctx.Pipe()
    child = ctx.Process(target=_draw_to, args=(theirs, run))
    child.start()
    again = io.BytesIO()
    plots.draw_panel("sliding_vector", run, "TEST3", 10.0, again)  # while the child draws
    there = mine.recv()
    child.join()
    assert child.exitcode == 0
    assert here.getvalue() == again.getvalue() == there


def test_the_panels_benchmark_times_each_panel_in_a_fork_of_a_warm_process(run, tmp_path):
    from cosim.bench.panels import main

    run.save(tmp_path)
    res = main([str(tmp_path / "result.npz"), "--repeat", "2", "--json",
                str(tmp_path / "panels.json")])
    assert list(res["panels"]) == list(PANELS)
    for p in res["panels"].values():
        assert len(p["all_s"]) == 2 and 0.01 < p["best_s"] <= p["median_s"] < 30
    assert res["sum_best_s"] == pytest.approx(sum(p["best_s"] for p in res["panels"].values()))
    assert (tmp_path / "panels.json").stat().st_size > 100


def test_the_rehearsal_stops_when_the_job_comes():
    """The job comes once the second panel's first label is parsed: the
    rehearsal stops there, within the panel, not at its end."""
    def parsed():
        return {key[0] for key in _parses().kept}

    def stop():
        return "linear $\\sigma$ (m/s)" in parsed()  # sliding_vector, second in the order

    new_figure(1, 1)
    _parses().kept.clear()
    rehearse(stop)
    kept = parsed()
    assert "$|e_r|$ (m)" in kept  # position_error, first: rehearsed whole
    assert "linear $\\sigma$ (m/s)" in kept
    assert "angular $\\sigma$ (rad/s)" not in kept  # the rest of the panel: left to its drawing
    assert "$\\tau_1$" not in kept  # forces, third: left to its drawing


@pytest.mark.parametrize("job_came", [False, True])
def test_a_painter_freezes_what_it_holds_and_collects_first_only_while_no_job_waits(
        job_came, monkeypatch):
    import gc

    collected = []
    monkeypatch.setattr(gc, "collect", lambda *a: collected.append(a) or 0)
    try:
        plots.get_ready(rehearsal=False, stop=lambda: job_came)
        assert gc.get_freeze_count() > 1000  # this process's modules, at least
    finally:
        gc.unfreeze()
    assert len(collected) == (0 if job_came else 1)


@pytest.mark.parametrize("name", list(PANELS))
def test_a_panel_whose_axes_keep_their_ticks_is_drawn_as_matplotlib_draws_it(
        run, name, monkeypatch):
    mine = io.BytesIO()
    plots.draw_panel(name, run, "TEST3", 10.0, mine)
    monkeypatch.setattr(plots, "_keep_ticks", lambda axis: None)
    theirs = io.BytesIO()
    plots.draw_panel(name, run, "TEST3", 10.0, theirs)
    assert mine.getvalue() == theirs.getvalue()


def test_an_axis_finds_its_ticks_again_only_when_its_view_or_place_changes(monkeypatch):
    from matplotlib.axis import Axis

    fig, (ax,) = new_figure(1, 3)
    ax.plot([0.0, 10.0], [0.0, 1.0])
    found, measured = [], []
    update, measure = Axis._update_ticks, Axis._get_ticklabel_bboxes
    monkeypatch.setattr(Axis, "_update_ticks", lambda self: found.append(self) or update(self))
    monkeypatch.setattr(Axis, "_get_ticklabel_bboxes", lambda self, *a: measured.append(self)
                        or measure(self, *a))
    plots._keep_ticks(ax.xaxis)
    renderer = fig.canvas.get_renderer()
    first = ax.xaxis._update_ticks()
    assert ax.xaxis._update_ticks() == first and len(found) == 1
    boxes = ax.xaxis._get_ticklabel_bboxes(first, renderer)
    assert ax.xaxis._get_ticklabel_bboxes(first, renderer) == boxes and len(measured) == 1
    assert [t.get_loc() for t in first] == list(range(0, 11, 2))
    ax.set_xlim(0.0, 5.0)  # a new view: found again, labels measured again
    assert [t.get_loc() for t in ax.xaxis._update_ticks()] == list(range(6))
    ax.xaxis._get_ticklabel_bboxes(ax.xaxis._update_ticks(), renderer)
    assert len(found) == 2 and len(measured) == 2
    ax.set_position([0.1, 0.1, 0.05, 0.8])  # a new place (narrower: fewer ticks fit)
    assert len(ax.xaxis._update_ticks()) < 6 and len(found) == 3
    # ticks it did not find (another axis's) are measured, not kept
    other = ax.yaxis._update_ticks()
    ax.xaxis._get_ticklabel_bboxes(other, renderer)
    assert len(measured) == 3


def test_a_panel_finds_each_axis_ticks_at_most_twice(run, monkeypatch):
    """Once where the axes were made, once where the layout puts them
    (eight times, and the labels measured four times, without)."""
    from matplotlib.axis import Axis

    found = []
    update = Axis._update_ticks
    monkeypatch.setattr(Axis, "_update_ticks", lambda self: found.append(self) or update(self))
    fig = PANELS["attitude"](run, "TEST3", 10.0)
    plots._save(fig, io.BytesIO())
    assert len(fig.axes) == 3
    assert max(found.count(axis) for a in fig.axes for axis in (a.xaxis, a.yaxis)) <= 2
