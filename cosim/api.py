"""The one-call entry point: run a scenario file, get the recorded signals."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from .errors import ArgumentError
from .master import CosimResult, Execution, Observer
from .scenario import apply_overrides, load_scenario


def simulate(scenario: str | Path, overrides: Mapping[str, Any] | None = None, *,
             out_dir: str | Path | None = None, fmu_dir: str | Path | None = None,
             observers: Sequence[Observer] = (), **settings: Any) -> CosimResult:
    """Co-simulate the scenario file ``scenario`` (or the shipped scenario of
    that name: ``"TEST3"``) and return its result.

    ``overrides`` are ``--set`` values (``{"controller.a": 1500,
    "experiment.stop": 5}``); keyword arguments are experiment settings
    (``stop=5, step=1e-4, algorithm="gauss-seidel"``).  The result holds
    ``names``, ``units`` and ``data`` (time in column 0); ``res["plant.r"]``
    is a recorded vector, ``res.unit("plant.r[1]")`` its unit.  With
    ``out_dir`` the CSV and ``.npz`` are written there.  A fault raises
    :class:`cosim.master.SimulationError`, whose ``result`` keeps what was
    computed.

    >>> import cosim
    >>> res = cosim.simulate("TEST3", stop=1.0)                     # doctest: +SKIP
    >>> res["plant.r"][-1]                                           # doctest: +SKIP
    """
    _check_arguments(scenario, overrides, out_dir, fmu_dir, observers)
    sc = load_scenario(scenario, fmu_dir=Path(fmu_dir) if fmu_dir is not None else None)
    sets = dict(overrides or {})
    sets.update({f"experiment.{k}": v for k, v in settings.items()})
    if sets:
        sc = apply_overrides(sc, sets)
    ex = Execution.from_scenario(sc, out_dir=out_dir, metadata={"scenario": str(scenario)},
                                 observers=observers)
    return ex.run()


def _check_arguments(scenario: Any, overrides: Any, out_dir: Any, fmu_dir: Any,
                     observers: Any) -> None:
    """Refuse arguments of the wrong kind with :class:`ArgumentError`, naming
    the argument, what it got and what it takes."""
    def kind(x: Any) -> str:
        return f"{x!r} ({type(x).__name__})"

    if not isinstance(scenario, (str, Path)) or not str(scenario).strip():
        raise ArgumentError(f"simulate(scenario={kind(scenario)}): give the path of a scenario "
                            f"file or the name of a shipped one (\"TEST3\")")
    if overrides is not None and not (isinstance(overrides, Mapping)
                                      and all(isinstance(k, str) for k in overrides)):
        raise ArgumentError(f"simulate(overrides={kind(overrides)}): give a mapping of --set "
                            f"names to values, e.g. {{\"controller.a\": 1500}}")
    for name, value in (("out_dir", out_dir), ("fmu_dir", fmu_dir)):
        if value is not None and not isinstance(value, (str, Path)):
            raise ArgumentError(f"simulate({name}={kind(value)}): give a folder path (str or "
                                f"pathlib.Path) or None")
    if isinstance(observers, (str, bytes)) or not isinstance(observers, (list, tuple)) or \
            not all(isinstance(ob, Observer) for ob in observers):
        raise ArgumentError(f"simulate(observers={kind(observers)}): give a list of "
                            f"cosim.master.Observer instances")
