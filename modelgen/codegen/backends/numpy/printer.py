"""The numpy expression printer: :class:`NumpyPrinter` (elementwise, so it broadcasts).

The rules both backends share are :class:`modelgen.codegen.printers._Common`'s.
"""

from __future__ import annotations

from collections.abc import Mapping

import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from modelgen.codegen.printers import NUMPY_FUNCTIONS, _Common

__all__ = ["NumpyPrinter"]


class NumpyPrinter(_Common, NumPyPrinter):
    """numpy expressions (elementwise, so they broadcast over leading batch axes)."""

    backend = "numpy"
    functions = NUMPY_FUNCTIONS
    sqrt_name, pow_name = "np.sqrt", "np.power"

    def __init__(self, names: Mapping[sp.Symbol, str], *, context: str = "expression") -> None:
        super().__init__({"fully_qualified_modules": False, "strict": False, "order": "none"})
        self._init_names(names, context)


for _fn in NUMPY_FUNCTIONS:
    setattr(NumpyPrinter, f"_print_{_fn.__name__}", NumpyPrinter._print_Function)
