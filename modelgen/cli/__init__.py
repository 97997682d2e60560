"""The modelgen command line: one click group, commands registered by the modules below."""

from modelgen.cli import analysis_commands, build_commands, model_commands, verify_commands  # noqa: F401
from modelgen.cli.app import main

__all__ = ["main"]
