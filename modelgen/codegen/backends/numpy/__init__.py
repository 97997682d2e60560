"""The numpy backend: its expression printer and module generation (no configuration of its
own: a module computes in its inputs' dtype and takes the parameter vector ``p``)."""

from modelgen.codegen.backends.numpy.generate import (
    MODULE_TEMPLATE,
    generate_numpy,
    load_numpy_module,
)
from modelgen.codegen.backends.numpy.printer import NumpyPrinter

__all__ = ["NumpyPrinter", "generate_numpy", "load_numpy_module", "MODULE_TEMPLATE"]
