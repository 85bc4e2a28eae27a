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
    """The project's five FMUs and the C Actuator FMUs, built once."""
    from fmus.build import build
    from fmus.cbuild import build_c_fmus

    d = tmp_path_factory.mktemp("fmus")
    build(d)
    build_c_fmus(d)
    return d
