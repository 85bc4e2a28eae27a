"""Co-simulation of the AUV loop as FMUs, and its monolithic reference.

One call runs a scenario file, or a shipped scenario by name (the paper's
TEST1 ... TEST4)::

    import cosim
    res = cosim.simulate("TEST3", {"controller.a": 1500}, stop=5.0)
    res["plant.r"], res.names, res.units

The packages, in the direction of their imports (each uses only those
after it): ``cli`` -> ``bench``, ``studies`` -> ``reference`` (the
monolithic model) and ``ssp``, ``scenario`` -> ``master`` (execution,
algorithms, observers, manipulators) -> ``system`` (structure, settings,
dependency order) -> ``fmi`` (FMU components over fmpy) -> the physics in
``plant`` and ``controller``.  ``docs/design.md`` describes them.
"""
from __future__ import annotations

from typing import Any

__all__ = ["simulate", "CosimError", "CosimResult", "SimulationError"]


def __getattr__(name: str) -> Any:
    # lazy: ``import cosim.reference`` should not load fmpy and the master
    if name == "simulate":
        from .api import simulate
        return simulate
    if name == "CosimError":
        from .errors import CosimError
        return CosimError
    if name in ("CosimResult", "SimulationError"):
        from . import master
        return getattr(master, name)
    raise AttributeError(f"module 'cosim' has no attribute {name!r}")
