"""Symbolic controllers: the Controller protocol, scenario case kinds, and LMI baselines.

Controllers come before code generation in the layering, so they describe the functions to
generate as plain data (:class:`~modelgen.controllers.base.FunctionSpec`,
:class:`~modelgen.controllers.base.ArgSpec`: names, SymPy matrices, a layout word, docs); the
code generator turns them into ``SymbolicFunction`` objects
(``modelgen.codegen.controllers.symbolic_functions``). A controller is a
:class:`~modelgen.controllers.base.Controller` registered as a scenario case kind
(:mod:`modelgen.controllers.registry`); scenario files live in
:mod:`modelgen.controllers.scenario`. See ``docs/controllers.md`` for the recipe.

:data:`FUZZY_MODELS` names the T-S models controllers are designed on (scenario files refer to
them by these names).
"""

from __future__ import annotations

from modelgen.controllers.base import (
    CONTROL_FUNCTION,
    ArgSpec,
    CaseCheck,
    CaseRun,
    Controller,
    DesignContext,
    FunctionSpec,
    Role,
    Signal,
    StateBlock,
    derivative_function,
)
from modelgen.controllers.registry import (
    FUZZY_MODELS,
    case_kind,
    case_kinds,
    fuzzy_model,
    load_plugin,
    register_kind,
)

__all__ = [
    "ArgSpec",
    "FunctionSpec",
    "CONTROL_FUNCTION",
    "CaseCheck",
    "CaseRun",
    "Controller",
    "DesignContext",
    "Role",
    "Signal",
    "StateBlock",
    "derivative_function",
    "FUZZY_MODELS",
    "fuzzy_model",
    "case_kind",
    "case_kinds",
    "load_plugin",
    "register_kind",
]
