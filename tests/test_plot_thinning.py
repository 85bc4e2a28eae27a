"""Long lines are drawn from their M4 samples: the same picture (a
chattering band keeps its envelope, a break stays a break) from a few
thousand points instead of every sample; a run's panels drawn by several
processes are the same files as drawn by one."""
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cosim.studies.plots import COLUMNS, m4_indices, plot_result, thin_lines


def chattering(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A slow wave with a sample-to-sample switching band, as sigma and tau have."""
    t = np.linspace(0.0, 20.0, n)
    return t, np.sin(t) + 0.05 * rng.choice([-1.0, 1.0], n) * rng.uniform(0.2, 1.0, n)


def test_each_column_keeps_its_first_last_smallest_and_largest_sample(rng):
    t, y = chattering(100_001, rng)
    idx = m4_indices(y, 1000)
    assert len(idx) <= 4 * 1000 and idx[0] == 0 and idx[-1] == len(y) - 1
    assert np.all(np.diff(idx) > 0)
    width = -(-len(y) // 1000)
    for c in (0, 1, 517, -(-len(y) // width) - 1):  # the last column is the short one
        col = slice(c * width, min((c + 1) * width, len(y)))
        kept = idx[(idx >= col.start) & (idx < col.stop)]
        assert y[kept].min() == y[col].min() and y[kept].max() == y[col].max()


def test_a_break_in_the_line_stays_where_it_is(rng):
    _, y = chattering(50_000, rng)
    y[12_345] = np.nan
    idx = m4_indices(y, 1000)
    assert {12_344, 12_345, 12_346} <= set(idx.tolist())
    assert np.isnan(y[idx]).sum() == 1


def _pixels(fig: Figure) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)


def _figure(t: np.ndarray, ys: list[np.ndarray]) -> Figure:
    fig = Figure(figsize=(8, 3), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for y in ys:
        ax.plot(t, y)
    ax.plot([0.0, 20.0], [0.0, 0.0], "k--")
    return fig


def test_a_thinned_figure_is_the_picture_of_every_sample(rng):
    t, y = chattering(100_001, rng)
    _, z = chattering(100_001, rng)
    whole = _pixels(_figure(t, [y, z + 1.0]))
    fig = _figure(t, [y, z + 1.0])
    thin_lines(fig)
    thinned = _pixels(fig)
    lines = fig.axes[0].get_lines()
    assert len(lines[0].get_xdata()) < 8 * COLUMNS < len(t)
    # lines on one time axis keep one set of samples; a short line is left alone
    assert np.array_equal(lines[0].get_xdata(), lines[1].get_xdata())
    assert len(lines[2].get_xdata()) == 2
    far = np.abs(whole - thinned).max(axis=2) > 64
    # every 25th sample instead (as many points) differs in 1.3 % of the pixels
    assert far.mean() < 0.008, f"{far.mean():.2%} of the pixels differ"


def test_a_line_of_few_samples_is_drawn_whole(rng):
    t, y = chattering(4 * COLUMNS, rng)
    fig = _figure(t, [y])
    thin_lines(fig)
    assert np.array_equal(fig.axes[0].get_lines()[0].get_ydata(), y)


@pytest.mark.parametrize("n", [4001, 99_999])
def test_lengths_that_do_not_divide_into_columns(n, rng):
    _, y = chattering(n, rng)
    idx = m4_indices(y, 1000)
    assert idx[-1] == n - 1 and y[idx].max() == y.max() and y[idx].min() == y.min()


def test_panels_drawn_side_by_side_are_the_files_drawn_in_this_process(tmp_path):
    from cosim.reference.monolithic import simulate

    res = simulate("TEST3", t_end=11.0, output_interval=1e-3)
    one = plot_result(res, tmp_path / "one", workers=1)
    three = plot_result(res, tmp_path / "three", workers=3)
    assert [p.name for p in one] == [p.name for p in three] and len(one) == 6
    for a, b in zip(one, three):
        assert a.read_bytes() == b.read_bytes(), a.name
