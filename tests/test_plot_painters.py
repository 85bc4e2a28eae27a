"""The paper's panels are laid out in one measurement where matplotlib's
constrained layout took passes at every draw, with the same picture; the
processes that draw them, forked before the run, write the bytes this
process writes, and a panel no process could draw is drawn here.  A command
ends without the interpreter's teardown, with its status and its output."""
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.studies.plots import PANELS, Painters, panel_names, plot_result, thin_lines

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A short reference run and its saved ``result.npz``."""
    from cosim.reference.monolithic import simulate

    res = simulate("TEST3", t_end=11.0, output_interval=1e-3)
    out = tmp_path_factory.mktemp("run")
    return res, res.save(out)["npz"]


def _constrained_positions(res, name, monkeypatch):
    """Where matplotlib's constrained layout puts the axes of a panel
    (inches: left, bottom, width, height), as the panels were laid out."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def constrained(rows, height, sharex=False):
        fig = Figure(figsize=(8, height), dpi=110, layout="constrained")
        FigureCanvasAgg(fig)
        return fig, list(fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0])

    with monkeypatch.context() as m:
        m.setattr("cosim.studies.plots.new_figure", constrained)
        fig = PANELS[name](res, "TEST3", 10.0)
    thin_lines(fig)
    fig.savefig(io.BytesIO(), format="png", dpi=110)
    return _positions(fig)


def _positions(fig):
    w, h = fig.get_size_inches()
    return np.array([[p.x0 * w, p.y0 * h, p.width * w, p.height * h]
                     for p in (a.get_position() for a in fig.axes)])


@pytest.mark.parametrize("name", list(PANELS))
def test_each_panel_is_laid_out_where_constrained_layout_put_it(run, name, monkeypatch):
    from cosim.studies.plots import stack_layout

    res, _ = run
    fig = PANELS[name](res, "TEST3", 10.0)
    thin_lines(fig)
    stack_layout(fig)
    fig.savefig(io.BytesIO(), format="png", dpi=110)
    mine, theirs = _positions(fig), _constrained_positions(res, name, monkeypatch)
    # within 0.02 in (2 pixels at 110 dpi); a wrong margin is 0.2 in or more
    assert np.abs(mine - theirs).max() < 0.02, (mine, theirs)
    assert fig.get_layout_engine() is None  # so that saving draws the figure once


def test_the_painters_order_holds_every_panel_once():
    from cosim.studies.plots import DRAW_ORDER

    assert sorted(DRAW_ORDER) == sorted(PANELS)


def test_painters_started_before_the_run_write_the_bytes_drawn_here(run, tmp_path):
    res, npz = run
    here = plot_result(res, tmp_path / "here", workers=1)
    with Painters(2) as painters:  # forked without the result: they read the .npz
        there = painters.draw(res, tmp_path / "there", saved=npz)
    assert [p.name for p in there] == [f"{n}.png" for n in panel_names(res)]
    for a, b in zip(here, there):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_panels_of_a_painter_that_ended_are_drawn_here(run, tmp_path):
    res, npz = run
    here = plot_result(res, tmp_path / "here", workers=1)
    with Painters(2) as painters:
        gone = painters._proc
        gone.kill()
        gone.join()
        there = painters.draw(res, tmp_path / "there", saved=npz)
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(here, there))


def test_panels_of_a_result_the_painter_cannot_read_are_drawn_here(run, tmp_path):
    res, _ = run
    damaged = tmp_path / "result.npz"
    damaged.write_bytes(b"not a zip")
    with Painters(2) as painters:
        paths = painters.draw(res, tmp_path / "there", saved=damaged)
    here = plot_result(res, tmp_path / "here", workers=1)
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(here, paths))


def test_the_share_of_a_helper_that_died_is_drawn_here(run, tmp_path, monkeypatch):
    import cosim.studies.plots as plots

    res, _ = run
    here = plot_result(res, tmp_path / "here", workers=1)
    command, draw = os.getpid(), plots.draw_panel

    def dies_in_a_helper(name, *args):
        if name == "sliding_vector" and os.getpid() != command:
            os._exit(3)  # the helper's share: sliding_vector, attitude, quaternion
        return draw(name, *args)

    monkeypatch.setattr(plots, "draw_panel", dies_in_a_helper)
    there = plot_result(res, tmp_path / "there", workers=2)
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(here, there))


def test_a_panel_a_painter_cannot_write_is_the_commands_error(run, tmp_path):
    res, npz = run
    (tmp_path / "attitude.png").mkdir()  # a folder where the PNG goes
    with Painters(2) as painters, pytest.raises(OSError, match="attitude.png"):
        painters.draw(res, tmp_path, saved=npz)


def test_a_panel_cut_short_leaves_the_earlier_picture_and_no_part_file(run, tmp_path,
                                                                      monkeypatch):
    """A PNG is written whole or not at all: a write that fails half-way (a
    full disk, a killed process) leaves the picture that was there."""
    from matplotlib.figure import Figure

    from cosim.studies.plots import draw_panel

    res, _ = run
    path = draw_panel("quaternion", res, "TEST3", 10.0, tmp_path / "quaternion.png")
    before = path.read_bytes()

    def half(self, fname, **kw):
        Path(fname).write_bytes(before[:100])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", half)
    with pytest.raises(OSError, match="No space left"):
        draw_panel("quaternion", res, "TEST3", 10.0, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["quaternion.png"]


@pytest.mark.parametrize("name", ["sliding_vector", "quaternion"])
def test_a_panel_is_written_at_a_fast_compression_with_the_pixels_drawn(run, name, tmp_path):
    """zlib's fast level: the pixels the figure was drawn with, in a file
    somewhat larger than PIL's default level writes."""
    from PIL import Image

    from cosim.studies.plots import _save

    fig = PANELS[name](run[0], "TEST3", 10.0)
    path = _save(fig, tmp_path / f"{name}.png")
    drawn = np.asarray(fig.canvas.buffer_rgba())
    assert np.array_equal(np.asarray(Image.open(path)), drawn)
    default = io.BytesIO()
    Image.fromarray(drawn).save(default, format="png")  # PIL's level 6
    assert default.tell() < path.stat().st_size < 1.25 * default.tell()


def test_without_painters_the_panels_are_drawn_here(run, tmp_path):
    res, npz = run
    painters = Painters.start(enabled=False)
    assert painters._proc is None
    with painters:
        paths = painters.draw(res, tmp_path, saved=npz)
    assert len(paths) == 6 and all(p.stat().st_size > 10_000 for p in paths)


def _cli(code: str, *argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=120)


MAIN = "import sys\nfrom cosim.cli import main\n{before}sys.exit(main())\n"


@pytest.mark.parametrize("argv, status", [(["--help"], 0), (["list"], 0),
                                          (["reference", "TEST9"], 2), (["nonsense"], 2)])
def test_the_command_ends_with_its_status_and_all_it_printed(argv, status):
    """The process ends without the interpreter's teardown, but with the
    command's exit status and every line it printed."""
    done = _cli(MAIN.format(before=""), *argv)
    assert done.returncode == status, done.stderr
    if argv == ["list"]:
        assert done.stdout.count("\n") == 5 and done.stdout.startswith("TEST1 ")
    if argv == ["--help"]:
        assert done.stdout.rstrip().endswith("docs/design.md.")


def test_a_command_that_fails_with_a_bug_ends_with_status_1_and_its_traceback():
    before = ("m = sys.modules['cosim.cli.main']\n"
              "def broken(args):\n    raise RuntimeError('a bug')\n"
              "m._cmd_list = broken\n")
    done = _cli(MAIN.format(before=before), "list")
    assert done.returncode == 1
    assert "RuntimeError: a bug" in done.stderr


def test_the_exit_handlers_a_command_registers_run_before_it_ends(tmp_path):
    flag = tmp_path / "ran"
    before = ("import atexit\nm = sys.modules['cosim.cli.main']\n"
              "def listing(args):\n"
              f"    atexit.register(lambda: open({str(flag)!r}, 'w').close())\n"
              "    return 0\n"
              "m._cmd_list = listing\n")
    done = _cli(MAIN.format(before=before), "list")
    assert done.returncode == 0, done.stderr
    assert flag.exists()
