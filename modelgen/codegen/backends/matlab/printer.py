"""The MATLAB/Octave expression printer (:class:`MatlabPrinter`: elementwise, so one call
evaluates a row of points), its function table and the escaper of ``%`` comments."""

from __future__ import annotations

from collections.abc import Mapping

import sympy as sp
from sympy.printing.octave import OctaveCodePrinter

from modelgen.codegen.printers import _Common
from modelgen.codegen.templating import _is_unsafe, _replace_chars, _u_plus

__all__ = ["MATLAB_FUNCTIONS", "MatlabPrinter", "escape_matlab"]

#: sympy function -> MATLAB/Octave builtin (all elementwise on arrays; ``min``/``max`` with two
#: arguments are elementwise too and, as C's fmin/fmax, ignore a NaN operand).
MATLAB_FUNCTIONS: dict[type, str] = {
    sp.sin: "sin", sp.cos: "cos", sp.tan: "tan", sp.asin: "asin", sp.acos: "acos",
    sp.atan: "atan", sp.atan2: "atan2", sp.sinh: "sinh", sp.cosh: "cosh", sp.tanh: "tanh",
    sp.exp: "exp", sp.log: "log", sp.Abs: "abs", sp.floor: "floor", sp.ceiling: "ceil",
    sp.sign: "sign", sp.Min: "min", sp.Max: "max",
}  # fmt: skip


def escape_matlab(text: str) -> str:
    """Text inert in a MATLAB ``%`` line comment (a help block): unsafe characters (a line
    break would end the comment) become ``<U+XXXX>``. A ``%{`` block-comment opener only acts
    alone on its line, and every shipped comment line starts with ``%`` and text before it."""
    return _replace_chars(text, _is_unsafe, _u_plus)


class MatlabPrinter(_Common, OctaveCodePrinter):
    """MATLAB/Octave expressions over rows of points: products, quotients and powers of
    arrays are the elementwise ``.*``, ``./`` (sympy's Octave printer decides where)."""

    backend = "matlab"
    functions = MATLAB_FUNCTIONS
    sqrt_name, pow_name = "sqrt", "power"

    def __init__(self, names: Mapping[sp.Symbol, str], *, context: str = "expression") -> None:
        super().__init__({"strict": False, "order": "none", "inline": True})
        self._init_names(names, context)

    def _int_power(self, base: sp.Expr, k: int) -> str:
        b = self.parenthesize(base, 50)
        return "(" + ".*".join([b] * k) + ")"

    def _print_Pow(self, expr):  # noqa: N802
        base, e = expr.args
        if e.is_Integer and int(e) < 0:
            k = -int(e)
            inner = self._int_power(base, k) if k > 1 else self.parenthesize(base, 50)
            return f"({self.literal(1)}./{inner})"
        if e == -sp.S.Half:
            return f"({self.literal(1)}./{self._call(self.sqrt_name, [base])})"
        return super()._print_Pow(expr)


for _fn in MATLAB_FUNCTIONS:
    setattr(MatlabPrinter, f"_print_{_fn.__name__}", MatlabPrinter._print_Function)
for _name in ("AppliedUndef", "Derivative", "Integral", "Indexed", "MatrixBase", "Mod", "re",
              "im", "conjugate"):  # fmt: skip
    setattr(MatlabPrinter, f"_print_{_name}", MatlabPrinter._unsupported)
