"""The C99 backend: its configuration, expression printer and header/source generation."""

from modelgen.codegen.backends.c.config import (
    DEFAULT_CONFIG,
    PARAMETER_MODES,
    PRECISIONS,
    CConfig,
)
from modelgen.codegen.backends.c.generate import (
    HEADER_TEMPLATE,
    MAIN_TEMPLATE,
    SOURCE_TEMPLATE,
    c_function_context,
    generate_c,
)
from modelgen.codegen.backends.c.printer import CPrinter

__all__ = ["CConfig", "DEFAULT_CONFIG", "PRECISIONS", "PARAMETER_MODES", "CPrinter", "generate_c",
           "c_function_context", "HEADER_TEMPLATE", "SOURCE_TEMPLATE", "MAIN_TEMPLATE"]  # fmt: skip
