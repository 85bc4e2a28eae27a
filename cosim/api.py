"""The one-call entry point: run a scenario file, get the recorded signals."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from .master import CosimResult, Execution, Observer
from .scenario import apply_overrides, load_scenario


def simulate(scenario: str | Path, overrides: Mapping[str, Any] | None = None, *,
             out_dir: str | Path | None = None, fmu_dir: str | Path | None = None,
             observers: Sequence[Observer] = (), **settings: Any) -> CosimResult:
    """Co-simulate the scenario file ``scenario`` and return its result.

    ``overrides`` are ``--set`` values (``{"controller.a": 1500,
    "experiment.stop": 5}``); keyword arguments are experiment settings
    (``stop=5, step=1e-4, algorithm="gauss-seidel"``).  The result holds
    ``names``, ``units`` and ``data`` (time in column 0); ``res["plant.r"]``
    is a recorded vector, ``res.unit("plant.r[1]")`` its unit.  With
    ``out_dir`` the CSV and ``.npz`` are written there.  A fault raises
    :class:`cosim.master.SimulationError`, whose ``result`` keeps what was
    computed.

    >>> import cosim
    >>> res = cosim.simulate("scenarios/TEST3.toml", stop=1.0)      # doctest: +SKIP
    >>> res["plant.r"][-1]                                           # doctest: +SKIP
    """
    sc = load_scenario(scenario, fmu_dir=Path(fmu_dir) if fmu_dir is not None else None)
    sets = dict(overrides or {})
    sets.update({f"experiment.{k}": v for k, v in settings.items()})
    if sets:
        sc = apply_overrides(sc, sets)
    ex = Execution(sc.components, sc.connections, sc.settings, sc.events, out_dir=out_dir,
                   metadata={"scenario": str(scenario)}, observers=observers)
    return ex.run()
