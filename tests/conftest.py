import re
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20070101)


def random_quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """The project's five FMUs and the C FMUs of tests/cfmus, built once."""
    from cfmus.cbuild import build_c_fmus
    from fmus.build import build

    d = tmp_path_factory.mktemp("fmus")
    build(d)
    build_c_fmus(d)
    return d


SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def scenario(fmu_dir, extra="", base="TEST3.toml", **sets):
    """A scenario that extends ``scenarios/<base>`` with ``extra`` TOML and
    experiment settings."""
    from cosim.scenario import apply_overrides, load_scenario

    text = f'extends = "{SCENARIOS / base}"\n' + extra
    sc = load_scenario(text=text, fmu_dir=fmu_dir)
    return apply_overrides(sc, {f"experiment.{k}": v for k, v in sets.items()})


def run(fmu_dir, extra="", base="TEST3.toml", out_dir=None, **sets):
    """Co-simulate :func:`scenario` and return the result."""
    from cosim.master import Execution

    sc = scenario(fmu_dir, extra, base, **sets)
    return Execution(sc.components, sc.connections, sc.settings, sc.events, out_dir=out_dir).run()


def flip_member(fmu: Path, member: str) -> None:
    """Invert 16 bytes in the middle of ``member``'s compressed data in the
    FMU (a zip) ``fmu``, in place: a member whose CRC no longer matches."""
    import zipfile

    with zipfile.ZipFile(fmu) as zf:
        info = zf.getinfo(member)
    with open(fmu, "r+b") as fh:
        fh.seek(info.header_offset + 26)
        n, m = int.from_bytes(fh.read(2), "little"), int.from_bytes(fh.read(2), "little")
        at = info.header_offset + 30 + n + m + info.compress_size // 2
        fh.seek(at)
        data = fh.read(16)
        fh.seek(at)
        fh.write(bytes(b ^ 0xFF for b in data))


# -- what the plots show ---------------------------------------------------------------

PANELS = ("attitude", "velocities", "quaternion", "position_error", "forces", "sliding_vector")


@pytest.fixture
def written_figures(monkeypatch):
    """Every figure saved during the test, by file name: the figures as they
    were written, to check what the PNGs show (drawn in this process, not by
    the processes that draw a run's panels side by side)."""
    from matplotlib.figure import Figure

    monkeypatch.setenv("AUV_PLOT_WORKERS", "1")

    seen: dict = {}
    savefig = Figure.savefig

    def spy(self, fname, *args, **kwargs):
        name = Path(fname).name  # a PNG is written as .NAME.<pid>.part, then renamed
        seen[re.sub(r"^\.(.+)\.\d+\.part$", r"\1", name)] = self
        return savefig(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return seen


def assert_readable(fig) -> None:
    """Every axes has a y label with its unit in parentheses, x label t (s)
    or a unit, and y limits that hold the plotted data."""
    from cosim.studies.plots import figure_summary

    for ax in figure_summary(fig)["axes"]:
        assert re.search(r"\(.+\)$", ax["ylabel"]), ax["ylabel"]
        assert re.search(r"\(.+\)$", ax["xlabel"]) or not ax["xlabel"], ax["xlabel"]
        lo, hi = ax["data_range"]
        assert ax["ylim"][0] <= lo and hi <= ax["ylim"][1], (ax["ylabel"], ax["ylim"], lo, hi)
