"""The C99 expression printer: :class:`CPrinter`, one real type (``double`` or ``float``).

The rules both backends share (powers as products, literals, whitelisted functions) are
:class:`modelgen.codegen.printers._Common`'s; this adds C's literals of the real type, the ``f``
suffix of the float math functions and ``sign`` as a conditional expression.
"""

from __future__ import annotations

from collections.abc import Mapping

import sympy as sp
from sympy.printing.c import C99CodePrinter

from modelgen.codegen.printers import C_FUNCTIONS, _Common, _float_literal
from modelgen.errors import ModelgenError

__all__ = ["CPrinter"]


class CPrinter(_Common, C99CodePrinter):
    """C99 expressions for one real type: ``"double"`` or ``"float"``."""

    backend = "C"
    functions = C_FUNCTIONS
    sqrt_name, pow_name = "sqrt", "pow"

    def __init__(self, names: Mapping[sp.Symbol, str], *, precision: str = "double",
                 context: str = "expression") -> None:  # fmt: skip
        if precision not in ("double", "float"):
            raise ModelgenError(f"precision must be 'double' or 'float', got {precision!r}")
        super().__init__({"strict": False, "order": "none"})
        self._init_names(names, context)
        self.precision = precision
        self._suffix = "f" if precision == "float" else ""

    def literal(self, value: float) -> str:
        """A C real literal, ``f``-suffixed in the float build."""
        return _float_literal(value) + self._suffix

    def _call(self, name: str, args) -> str:
        # sinf, cosf, sqrtf, ... in the float build: no silent promotion to double
        return f"{name}{self._suffix}(" + ", ".join(self._print(a) for a in args) + ")"

    def _print_sign(self, expr):  # noqa: N802
        a = self._print(expr.args[0])
        one, zero = self.literal(1), self.literal(0)
        return f"(({a}) > {zero} ? {one} : (({a}) < {zero} ? -{one} : {zero}))"


for _fn in C_FUNCTIONS:
    setattr(CPrinter, f"_print_{_fn.__name__}", CPrinter._print_Function)
for _name in ("AppliedUndef", "Derivative", "Integral", "Indexed", "MatrixBase", "Mod", "re",
              "im", "conjugate"):  # fmt: skip
    setattr(CPrinter, f"_print_{_name}", CPrinter._unsupported)
