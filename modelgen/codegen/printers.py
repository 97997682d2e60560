"""What the C99 and numpy expression printers share (the printers themselves are
``modelgen.codegen.backends.c.printer.CPrinter`` and
``modelgen.codegen.backends.numpy.printer.NumpyPrinter``).

Both subclass SymPy's printers for the operator precedence logic only; every leaf (symbols,
numbers), power and function call is printed by us:

* integer powers become multiplications (``x**3`` -> ``(x*x*x)``, ``x**-2`` -> ``(1.0/(x*x))``),
  ``x**(1/2)`` becomes ``sqrt(x)``; never ``pow(x, 2)``;
* in C, every number is a literal of the real type (``2.0`` or ``2.0f``; rationals as a quotient
  of two literals), so a float build has no silent promotion to double; math functions carry the
  ``f`` suffix for float (``sinf``, ``cosf``, ``sqrtf``, ...);
* an unsupported function raises :class:`ModelgenError` naming it.
"""

from __future__ import annotations

from collections.abc import Mapping

import sympy as sp

from modelgen.errors import ModelgenError

__all__ = ["C_FUNCTIONS", "NUMPY_FUNCTIONS"]

#: sympy function -> C99 libm name (the float variant appends "f").
C_FUNCTIONS: dict[type, str] = {
    sp.sin: "sin", sp.cos: "cos", sp.tan: "tan", sp.asin: "asin", sp.acos: "acos",
    sp.atan: "atan", sp.atan2: "atan2", sp.sinh: "sinh", sp.cosh: "cosh", sp.tanh: "tanh",
    sp.exp: "exp", sp.log: "log", sp.Abs: "fabs", sp.floor: "floor", sp.ceiling: "ceil",
    sp.Min: "fmin", sp.Max: "fmax",
}  # fmt: skip

NUMPY_FUNCTIONS: dict[type, str] = {
    sp.sin: "np.sin", sp.cos: "np.cos", sp.tan: "np.tan", sp.asin: "np.arcsin",
    sp.acos: "np.arccos", sp.atan: "np.arctan", sp.atan2: "np.arctan2", sp.sinh: "np.sinh",
    sp.cosh: "np.cosh", sp.tanh: "np.tanh", sp.exp: "np.exp", sp.log: "np.log",
    sp.Abs: "np.abs", sp.floor: "np.floor", sp.ceiling: "np.ceil", sp.sign: "np.sign",
    sp.Min: "np.minimum", sp.Max: "np.maximum",
}  # fmt: skip


def _float_literal(value: float) -> str:
    text = repr(float(value))
    if text in ("inf", "-inf", "nan"):
        raise ModelgenError(f"cannot print the non-finite constant {text}")
    if "." not in text and "e" not in text:
        text += ".0"
    return text


def _wrapped(text: str) -> bool:
    """True if ``text`` is one parenthesised group: ``(a + b)``, not ``(a)*(b)``."""
    if not (text.startswith("(") and text.endswith(")")):
        return False
    depth = 0
    for k, ch in enumerate(text):
        depth += (ch == "(") - (ch == ")")
        if depth == 0 and k < len(text) - 1:
            return False
    return True


class _Common:
    """What both backends print alike: symbols from a name table, numbers as real literals,
    small integer powers as products, whitelisted functions; everything else is refused.

    Redundant parentheses are left out (a readability rule, the expression tree is unchanged):
    a group that already prints parenthesised (a rational ``(53.0/10.0)``, a reciprocal
    ``(1.0/x)``, a power ``(t0*t0)``) is not wrapped again, and a whole right-hand side is not
    parenthesised (``t0 = 1.0/(p[0] - p[2]);``)."""

    backend: str
    functions: Mapping
    sqrt_name: str
    pow_name: str

    def doprint(self, expr, *args, **kwargs) -> str:
        """``expr`` as code, without a redundant outermost pair of parentheses."""
        text = super().doprint(expr, *args, **kwargs)  # type: ignore[misc]
        return text[1:-1] if "\n" not in text and _wrapped(text) else text

    def parenthesize(self, item, level, strict=False) -> str:
        """sympy's precedence rule, but never ``((...))``."""
        text = super().parenthesize(item, level, strict)  # type: ignore[misc]
        return text[1:-1] if _wrapped(text) and _wrapped(text[1:-1]) else text

    def _init_names(self, names: Mapping[sp.Symbol, str], context: str) -> None:
        self._names = dict(names)
        self._context = context

    def _print_Symbol(self, expr: sp.Symbol) -> str:  # noqa: N802 (sympy dispatch name)
        try:
            return self._names[expr]
        except KeyError:
            raise ModelgenError(f"{self._context}: symbol {expr.name!r} is not defined") from None

    def _unsupported(self, expr: sp.Basic) -> str:
        name = getattr(expr.func, "__name__", str(expr.func))
        raise ModelgenError(f"{self._context}: the {self.backend} backend cannot print {name!r}")

    def _int_power(self, base: sp.Expr, k: int) -> str:
        b = self.parenthesize(base, 50)  # at multiplication precedence
        return "(" + "*".join([b] * k) + ")"

    # -- numbers ---------------------------------------------------------------------------
    def literal(self, value: float) -> str:
        """A number as a real literal of the backend (shortest round-trip decimal)."""
        return _float_literal(value)

    def _print_Float(self, expr):  # noqa: N802
        return self.literal(float(expr))

    def _print_Integer(self, expr):  # noqa: N802
        return self.literal(int(expr))

    _print_Zero = _print_One = _print_NegativeOne = _print_Integer  # noqa: N815

    def _print_Rational(self, expr):  # noqa: N802
        return f"({self.literal(expr.p)}/{self.literal(expr.q)})"

    _print_Half = _print_Rational  # noqa: N815

    def _print_Pi(self, expr):  # noqa: N802
        return self.literal(float(sp.pi))

    def _print_Exp1(self, expr):  # noqa: N802
        return self.literal(float(sp.E))

    # -- powers and calls --------------------------------------------------------------------
    def _call(self, name: str, args) -> str:
        return f"{name}(" + ", ".join(self._print(a) for a in args) + ")"

    def _print_Pow(self, expr):  # noqa: N802
        base, e = expr.args
        if e.is_Integer:
            k = int(e)
            if k > 0:
                return self._int_power(base, k) if k > 1 else self._print(base)
            if k == 0:
                return self.literal(1)
            inner = self._int_power(base, -k) if k < -1 else self.parenthesize(base, 50)
            return f"({self.literal(1)}/{inner})"
        if e == sp.S.Half:
            return self._call(self.sqrt_name, [base])
        if e == -sp.S.Half:
            return f"({self.literal(1)}/{self._call(self.sqrt_name, [base])})"
        return self._call(self.pow_name, [base, e])

    def _print_Function(self, expr):  # noqa: N802
        name = self.functions.get(expr.func)
        if name is None:
            return self._unsupported(expr)
        if expr.func in (sp.Min, sp.Max) and len(expr.args) > 2:
            head, *rest = expr.args
            return self._call(name, [head, expr.func(*rest)])
        return self._call(name, expr.args)

    def _print_Piecewise(self, expr):  # noqa: N802
        return self._unsupported(expr)

    def _print_Relational(self, expr):  # noqa: N802
        return self._unsupported(expr)

    def _print_ImaginaryUnit(self, expr):  # noqa: N802
        return self._unsupported(expr)

    def emptyPrinter(self, expr):  # noqa: N802
        return self._unsupported(expr)
