"""Open an FMU file as a component of the right FMI version and interface."""
from __future__ import annotations

from pathlib import Path

from .component import Component, ComponentError, model_description
from .fmi2 import FMI2CoSimulation, FMI2ModelExchange
from .fmi3 import FMI3CoSimulation, FMI3ModelExchange


def load_component(name: str, path: str | Path, interface: str | None = None,
                   integrator: str = "rk4", substeps: int = 1) -> Component:
    """Open the FMU at ``path`` as component ``name``.  ``interface`` is
    ``"co-simulation"`` (default when the FMU has it) or ``"model-exchange"``."""
    path = Path(path)
    md = model_description(name, path)
    if interface is None:
        interface = "co-simulation" if md.coSimulation is not None else "model-exchange"
    if interface not in ("co-simulation", "model-exchange"):
        raise ComponentError(f"component {name}: interface {interface!r} is unknown "
                             f"(choose co-simulation or model-exchange)")
    major = md.fmiVersion.split(".")[0]
    if major not in ("2", "3"):
        raise ComponentError(f"component {name}: FMI {md.fmiVersion} is not supported (2.0, 3.0)")
    if interface == "co-simulation":
        cls = FMI2CoSimulation if major == "2" else FMI3CoSimulation
        return cls(name, path, md=md)
    cls = FMI2ModelExchange if major == "2" else FMI3ModelExchange
    return cls(name, path, integrator=integrator, substeps=substeps, md=md)
