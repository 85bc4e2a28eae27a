"""Scenario files (TOML): a system of FMUs, its experiment and timed events,
and the names of the project's FMUs they may use."""
from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_names

#: each public name and the module that defines it, imported when the name is
#: first used: the ``--set`` parser (:mod:`.overrides`)
#: imports without the scenario reader and the system it builds
_WHERE = {
    "apply_overrides": ".files", "load_scenario": ".files", "resolve_fmu": ".files",
    "ScenarioError": ".overrides", "parse_sets": ".overrides", "parse_value": ".overrides",
    "PROJECT_FMUS": ".resolver", "SCENARIO_NAMES": ".resolver",
    "ensure_project_fmus": ".resolver", "project_fmu_dir": ".resolver",
    "project_resolver": ".resolver", "scenarios_dir": ".resolver",
    "shipped_scenario": ".resolver",
}
__all__ = list(_WHERE)

if TYPE_CHECKING:  # the same names, for readers, checkers and the API pages
    from .files import apply_overrides, load_scenario, resolve_fmu
    from .overrides import ScenarioError, parse_sets, parse_value
    from .resolver import (
        PROJECT_FMUS, SCENARIO_NAMES, ensure_project_fmus, project_fmu_dir, project_resolver,
        scenarios_dir, shipped_scenario,
    )

__getattr__, __dir__ = lazy_names(globals(), _WHERE)
