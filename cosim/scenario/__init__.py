"""Scenario files (TOML): a system of FMUs, its experiment and timed events,
and the names of the project's FMUs they may use."""
from .files import (
    ScenarioError, apply_overrides, load_scenario, parse_sets, parse_value, resolve_fmu,
)
from .resolver import (
    PROJECT_FMUS, SCENARIO_NAMES, ensure_project_fmus, project_fmu_dir, project_resolver,
    scenarios_dir, shipped_scenario,
)

__all__ = ["ScenarioError", "apply_overrides", "load_scenario", "parse_sets", "parse_value",
           "resolve_fmu", "PROJECT_FMUS", "ensure_project_fmus", "project_fmu_dir",
           "project_resolver", "SCENARIO_NAMES", "scenarios_dir", "shipped_scenario"]
