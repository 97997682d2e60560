"""Scenario files (re-export): the format lives in :mod:`modelgen.controllers.scenario`, where
code generation can read the cases it ships as firmware."""

from modelgen.controllers.scenario import (
    CaseSpec,
    Scenario,
    load_scenario,
    module_name,
    scenario_names,
    scenario_path,
)

__all__ = [
    "Scenario",
    "CaseSpec",
    "load_scenario",
    "scenario_names",
    "scenario_path",
    "module_name",
]
