"""The figures a waiting painter makes ahead, with their tick objects, draw
the pixels new figures draw, for runs whose panels differ; a panel takes one
only if it was made with the settings in force, and the making stops when
the job comes."""
import io

import numpy as np
import pytest
from matplotlib import rc_context
from matplotlib.axis import Axis
from PIL import Image

import cosim.studies.plots as plots
from cosim.studies.plots import DRAW_ORDER, FIGURES, draw_panel, make_ahead, new_figure


def _test3(**kw):
    from cosim.reference.monolithic import simulate

    return simulate("TEST3", **{"output_interval": 1e-3, **kw})


def _without_sigma():
    res = _test3(t_end=11.0)
    res.sigma = None  # a run that did not record it: five panels
    return res


RUNS = {
    "TEST3": lambda: _test3(),
    # 5 samples: no steady window, no reaching time
    "TEST3 failed at 0.8 s": lambda: _test3(Ts=0.2, output_interval=0.2),
    "TEST3 without sigma": _without_sigma,
}


def _pixels(res):
    """The decoded pixels of each panel of ``res``."""
    out = {}
    for name in plots.panel_names(res):
        buf = io.BytesIO()
        draw_panel(name, res, "TEST3", 10.0, buf)
        out[name] = np.asarray(Image.open(io.BytesIO(buf.getvalue())))
    return out


def _kept():
    return sum(len(figs) for figs in plots._AHEAD.values())


@pytest.fixture
def no_figures_ahead():
    plots._AHEAD.clear()
    yield
    plots._AHEAD.clear()


@pytest.mark.filterwarnings("error::RuntimeWarning")  # a diverged run's inf is drawn, not warned
@pytest.mark.parametrize("run", list(RUNS))
def test_panels_on_figures_made_ahead_are_the_pixels_of_new_figures(run, no_figures_ahead):
    res = RUNS[run]()
    if run.endswith("failed at 0.8 s"):
        assert res.failure and len(res.t) == 5
    new = _pixels(res)
    make_ahead()
    assert _kept() == len(FIGURES)
    ahead = _pixels(res)
    assert _kept() == len(FIGURES) - len(new)  # each panel took one
    assert list(ahead) == list(new)
    for name in new:
        assert new[name].shape == ahead[name].shape, name
        assert np.array_equal(new[name], ahead[name]), (
            name, int((new[name] != ahead[name]).any(axis=2).sum()))


def test_a_test3_panel_on_a_figure_made_ahead_makes_no_tick(no_figures_ahead, monkeypatch):
    res = _test3(t_end=11.0)
    make_ahead()
    made = []
    get_tick = Axis._get_tick
    monkeypatch.setattr(Axis, "_get_tick", lambda self, major: made.append(major)
                        or get_tick(self, major))
    for name in DRAW_ORDER:
        draw_panel(name, res, "TEST3", 10.0, io.BytesIO())
    assert _kept() == 0
    assert made == []
    plots._AHEAD.clear()
    draw_panel("attitude", res, "TEST3", 10.0, io.BytesIO())  # on a new figure
    assert len(made) > 20  # the ticks it makes


def test_a_figure_made_ahead_is_taken_only_under_the_settings_it_was_made_with(
        no_figures_ahead):
    make_ahead()
    kept = list(plots._AHEAD[FIGURES["attitude"]])
    with rc_context({"lines.linewidth": 3.0}):
        fig, axes = new_figure(*FIGURES["attitude"])
    assert all(fig is not f for f, _ in kept)
    assert len(axes) == 3 and plots._AHEAD[FIGURES["attitude"]] == kept
    fig, axes = new_figure(*FIGURES["attitude"])
    assert fig is kept[0][0] and axes == fig.axes
    assert plots._AHEAD[FIGURES["attitude"]] == []


def test_making_figures_ahead_stops_when_the_job_comes(no_figures_ahead):
    def stop():  # the job comes once the second figure is made
        return _kept() >= 2

    make_ahead(stop)
    # the dearest panels' first: position_error's and sliding_vector's shape,
    # the second without the ticks it would have had
    (first, _), (second, _) = plots._AHEAD.pop((3, 8.5, False))
    assert not plots._AHEAD
    ticks = [len(axis.majorTicks) for fig in (first, second) for a in fig.axes
             for axis in (a.xaxis, a.yaxis)]
    assert ticks == [plots.TICKS_AHEAD] * 6 + [1] * 6
