"""The closed loop, generated once: its wiring as SymbolicFunctions, its module, its C driver."""

from modelgen.codegen.loop.wiring import (
    LOOP_CONTROLLER_RHS,
    LOOP_JAC,
    LOOP_OUTPUTS,
    LOOP_PLANT_RHS,
    LOOP_RHS,
    LOOP_SIGNALS,
    LoopBlock,
    LoopFunctions,
    LoopLayout,
    closed_loop_functions,
)

__all__ = [
    "LOOP_CONTROLLER_RHS",
    "LOOP_JAC",
    "LOOP_OUTPUTS",
    "LOOP_PLANT_RHS",
    "LOOP_RHS",
    "LOOP_SIGNALS",
    "LoopBlock",
    "LoopFunctions",
    "LoopLayout",
    "closed_loop_functions",
]
