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
