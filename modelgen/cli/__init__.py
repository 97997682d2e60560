"""The modelgen command line: one click group, commands registered by the modules below."""

from modelgen.cli import (  # noqa: F401
    analysis_commands,
    build_commands,
    fuzz_commands,
    model_commands,
    rig_commands,
    simulate_commands,
    sweep_commands,
    tune_commands,
    verify_commands,
)
from modelgen.cli.app import main

__all__ = ["main"]
