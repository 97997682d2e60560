"""SymbolicFunction: the one intermediate representation every backend consumes.

A symbolic function has a name, ordered input arguments, ordered output arguments and a
docstring. Each argument has a shape and a storage layout:

``vector``     an (n, 1) column, stored as n consecutive reals;
``matrix``     an (r, c) matrix stored row-major (element (i, j) at index i*c + j);
``symmetric``  an (n, n) symmetric matrix stored as its packed upper triangle, row by row
               (element (i, j), i <= j, at index i*n - i*(i-1)/2 + (j - i); n(n+1)/2 reals).

Inputs are matrices of distinct real sympy symbols; outputs are sympy expressions in those
symbols and, optionally, in *intermediate* symbols defined (in order) by ``intermediates``.
Intermediates let a caller hand over a program-shaped definition (e.g. a Jacobian computed on a
common-subexpression DAG) without expanding it into a tree. Entries that are exactly zero are
*structural zeros*: backends write them as constants and never compute them.

This module knows nothing about vehicles.
"""

from __future__ import annotations

import hashlib
import keyword
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.model import MemoisedRepr

__all__ = ["Layout", "Argument", "Output", "SymbolicFunction", "INTERMEDIATE_PREFIX"]

#: Prefix reserved for intermediate symbols created by modelgen itself; user symbols may not use it.
INTERMEDIATE_PREFIX = "_mg"

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def check_identifier(name: str, what: str) -> None:
    """Raise ModelgenError unless ``name`` is a C and Python identifier."""
    if not isinstance(name, str) or not _IDENT.match(name) or keyword.iskeyword(name):
        raise ModelgenError(f"{what} {name!r} is not a valid C/Python identifier")


class Layout(StrEnum):
    """Storage layout of an argument (see the module docstring)."""

    VECTOR = "vector"
    MATRIX = "matrix"
    SYMMETRIC = "symmetric"


def storage_positions(shape: tuple[int, int], layout: Layout) -> list[tuple[int, int]]:
    """The matrix position (i, j) stored at each flat index, in storage order."""
    r, c = shape
    if layout is Layout.SYMMETRIC:
        return [(i, j) for i in range(r) for j in range(i, r)]
    return [(i, j) for i in range(r) for j in range(c)]


def _layout_description(shape: tuple[int, int], layout: Layout) -> str:
    r, c = shape
    if layout is Layout.VECTOR:
        return f"vector of {r}"
    if layout is Layout.MATRIX:
        return f"{r} x {c} matrix, row-major ({r * c} values, element (i, j) at [i*{c} + j])"
    return (
        f"{r} x {r} symmetric matrix, packed upper triangle row by row ({r * (r + 1) // 2} values,"
        f" (i, j) with i <= j at [i*{r} - i*(i-1)/2 + j - i])"
    )


def _validate_shape(name: str, shape: tuple[int, int], layout: Layout) -> None:
    r, c = shape
    if r < 0 or c < 0:
        raise ModelgenError(f"argument {name!r} has a negative shape {shape}")
    if layout is Layout.VECTOR and c != 1:
        raise ModelgenError(f"vector argument {name!r} must have shape (n, 1), got {shape}")
    if layout is Layout.SYMMETRIC and r != c:
        raise ModelgenError(f"symmetric argument {name!r} must be square, got {shape}")


@dataclass(frozen=True)
class Argument:
    """An input argument: a named matrix of real symbols with a layout.

    ``symbols`` is the matrix; for a symmetric layout it must be symmetric (the same symbol at
    (i, j) and (j, i)). ``element_names`` (optional) documents each stored entry.
    """

    name: str
    symbols: sp.ImmutableMatrix
    layout: Layout = Layout.VECTOR
    doc: str = ""

    def __post_init__(self) -> None:
        check_identifier(self.name, "argument name")
        object.__setattr__(self, "symbols", sp.ImmutableMatrix(self.symbols))
        object.__setattr__(self, "layout", Layout(self.layout))
        _validate_shape(self.name, self.shape, self.layout)
        for i, j in storage_positions(self.shape, self.layout):
            s = self.symbols[i, j]
            if not isinstance(s, sp.Symbol):
                raise ModelgenError(f"input {self.name!r} entry ({i}, {j}) is not a symbol: {s}")
            if s.name.startswith(INTERMEDIATE_PREFIX):
                raise ModelgenError(
                    f"input symbol {s.name!r} uses the reserved prefix {INTERMEDIATE_PREFIX!r}"
                )
        if self.layout is Layout.SYMMETRIC:
            n = self.shape[0]
            for i in range(n):
                for j in range(i + 1, n):
                    if self.symbols[i, j] != self.symbols[j, i]:
                        raise ModelgenError(f"symmetric input {self.name!r} is not symmetric")
        flat = self.flat
        if len(set(flat)) != len(flat):
            raise ModelgenError(f"input {self.name!r} repeats a symbol")

    # -- constructors ----------------------------------------------------------------------
    @classmethod
    def vector(cls, name: str, symbols: Sequence[sp.Symbol], doc: str = "") -> Argument:
        """A column vector of the given symbols."""
        return cls(name, sp.ImmutableMatrix(len(symbols), 1, list(symbols)), Layout.VECTOR, doc)

    @classmethod
    def matrix(cls, name: str, rows: int, cols: int, doc: str = "") -> Argument:
        """A row-major matrix of fresh real symbols ``{name}_{i}_{j}``."""
        M = sp.ImmutableMatrix(rows, cols, lambda i, j: sp.Symbol(f"{name}_{i}_{j}", real=True))
        return cls(name, M, Layout.MATRIX, doc)

    @classmethod
    def symmetric(cls, name: str, n: int, doc: str = "") -> Argument:
        """A packed symmetric matrix of fresh real symbols ``{name}_{i}_{j}`` (i <= j)."""
        syms = {
            (i, j): sp.Symbol(f"{name}_{i}_{j}", real=True) for i in range(n) for j in range(i, n)
        }
        M = sp.ImmutableMatrix(n, n, lambda i, j: syms[(min(i, j), max(i, j))])
        return cls(name, M, Layout.SYMMETRIC, doc)

    # -- views -------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the argument as a matrix; (n, 1) for a vector."""
        return tuple(self.symbols.shape)  # type: ignore[return-value]

    @property
    def size(self) -> int:
        """Number of stored reals."""
        return len(storage_positions(self.shape, self.layout))

    @property
    def flat(self) -> tuple[sp.Symbol, ...]:
        """The symbols in storage order."""
        return tuple(self.symbols[i, j] for i, j in storage_positions(self.shape, self.layout))

    @property
    def layout_description(self) -> str:
        """The shape and storage layout in words, as the generated headers document it."""
        return _layout_description(self.shape, self.layout)


@dataclass(frozen=True)
class Output:
    """An output argument: a matrix of expressions with a layout.

    For a symmetric layout only the upper triangle is used (and computed); the caller
    guarantees symmetry, which :meth:`SymbolicFunction.check_numerically` verifies.
    """

    name: str
    exprs: sp.ImmutableMatrix
    layout: Layout = Layout.VECTOR
    doc: str = ""
    element_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_identifier(self.name, "output name")
        object.__setattr__(self, "exprs", sp.ImmutableMatrix(self.exprs))
        object.__setattr__(self, "layout", Layout(self.layout))
        _validate_shape(self.name, self.shape, self.layout)
        if self.element_names and len(self.element_names) != self.size:
            raise ModelgenError(
                f"output {self.name!r} has {self.size} entries but "
                f"{len(self.element_names)} element names"
            )

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the output as a matrix; (n, 1) for a vector."""
        return tuple(self.exprs.shape)  # type: ignore[return-value]

    @property
    def size(self) -> int:
        """Number of stored reals (n(n+1)/2 for a symmetric n x n output)."""
        return len(storage_positions(self.shape, self.layout))

    @property
    def flat(self) -> tuple[sp.Expr, ...]:
        """The expressions in storage order."""
        return tuple(self.exprs[i, j] for i, j in storage_positions(self.shape, self.layout))

    @property
    def structural_zeros(self) -> tuple[int, ...]:
        """Storage indices whose expression is exactly zero."""
        return tuple(k for k, e in enumerate(self.flat) if e == 0)

    @property
    def layout_description(self) -> str:
        """The shape and storage layout in words, as the generated headers document it."""
        return _layout_description(self.shape, self.layout)


@dataclass(frozen=True)
class SymbolicFunction:
    """A named function ``outputs = F(inputs)`` with sympy expressions and a docstring.

    ``intermediates`` is an ordered tuple of ``(symbol, expr)`` definitions; each expression may
    use inputs and earlier intermediates, and outputs may use any of them. Intermediate symbols
    must be named with :data:`INTERMEDIATE_PREFIX` (they never appear in generated code: every
    backend renames them to its own temporaries).

    ``c_kernel`` (optional) is a structured evaluation the C backend emits instead of the
    straight-line program: an object whose ``c_context(module, program, config)`` returns the
    function's template context (the benchmarks' loop-shaped Riccati kernel,
    ``bench/riccati_loops.py``, is one; no library function attaches one); the outputs stay
    the definition (numpy, the reference evaluation, the verifier).
    """

    name: str
    inputs: tuple[Argument, ...]
    outputs: tuple[Output, ...]
    doc: str = ""
    intermediates: tuple[tuple[sp.Symbol, sp.Expr], ...] = field(default=())
    c_kernel: object | None = None

    def __post_init__(self) -> None:
        check_identifier(self.name, "function name")
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "outputs", tuple(self.outputs))
        object.__setattr__(
            self,
            "intermediates",
            tuple((s, sp.sympify(e)) for s, e in self.intermediates),
        )
        if not self.outputs:
            raise ModelgenError(f"function {self.name!r} has no outputs")
        names = [a.name for a in self.inputs] + [o.name for o in self.outputs]
        for nm in names:
            if names.count(nm) > 1:
                raise ModelgenError(f"function {self.name!r}: argument name {nm!r} is used twice")
        seen: dict[sp.Symbol, str] = {}
        for arg in self.inputs:
            for s in arg.flat:
                if s in seen:
                    raise ModelgenError(
                        f"function {self.name!r}: symbol {s.name!r} appears in inputs "
                        f"{seen[s]!r} and {arg.name!r}"
                    )
                seen[s] = arg.name
        known = set(seen)
        by_name = {s.name: s for s in known}
        for s, e in self.intermediates:
            if not isinstance(s, sp.Symbol) or not s.name.startswith(INTERMEDIATE_PREFIX):
                raise ModelgenError(
                    f"function {self.name!r}: intermediate {s} must be a symbol named "
                    f"{INTERMEDIATE_PREFIX}..."
                )
            stray = e.free_symbols - known
            if stray:
                raise ModelgenError(
                    f"function {self.name!r}: intermediate {s.name} uses undefined symbols "
                    + ", ".join(sorted(x.name for x in stray))
                )
            if s in known:
                raise ModelgenError(f"function {self.name!r}: intermediate {s.name} defined twice")
            known.add(s)
        for out in self.outputs:
            stray = set().union(*(e.free_symbols for e in out.flat)) - known
            if stray:
                raise ModelgenError(
                    f"function {self.name!r}: output {out.name!r} uses symbols that are not "
                    "inputs: " + ", ".join(sorted(x.name for x in stray))
                )
        # Two distinct symbols with one name would print as one variable.
        for s in known:
            if by_name.setdefault(s.name, s) != s:
                raise ModelgenError(
                    f"function {self.name!r}: two different symbols are named {s.name!r}"
                )

    # -- views -------------------------------------------------------------------------------
    @property
    def input_symbols(self) -> tuple[sp.Symbol, ...]:
        """Every input symbol, argument by argument, each in storage order."""
        return tuple(s for a in self.inputs for s in a.flat)

    def input(self, name: str) -> Argument:
        """The input argument called ``name`` (ModelgenError if there is none)."""
        for a in self.inputs:
            if a.name == name:
                return a
        raise ModelgenError(f"function {self.name!r} has no input {name!r}")

    def output(self, name: str) -> Output:
        """The output called ``name`` (ModelgenError if there is none)."""
        for o in self.outputs:
            if o.name == name:
                return o
        raise ModelgenError(f"function {self.name!r} has no output {name!r}")

    def expanded_outputs(self) -> tuple[sp.ImmutableMatrix, ...]:
        """Each output's matrix with the intermediates substituted back (may be large)."""
        subs: dict[sp.Symbol, sp.Expr] = {}
        for s, e in self.intermediates:
            subs[s] = e.xreplace(subs)
        return tuple(o.exprs.xreplace(subs) for o in self.outputs)

    @property
    def content_hash(self) -> str:
        """SHA-256 of the function's complete definition (names, layouts, expressions, doc)."""
        # srepr's text, each distinct subexpression printed once (a Jacobian repeats subtrees;
        # sorting the terms of every occurrence took seconds of a cold build); one memo for all
        srepr = MemoisedRepr().doprint
        parts = [self.name, self.doc]
        for a in self.inputs:
            parts += [a.name, a.layout.value, repr(a.shape), srepr(a.symbols), a.doc]
        for s, e in self.intermediates:
            parts += [s.name, srepr(e)]
        for o in self.outputs:
            parts += [o.name, o.layout.value, repr(o.shape), srepr(o.exprs), o.doc]
            parts += list(o.element_names)
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()

    # -- a reference evaluator, independent of the code generators --------------------------
    def evaluate(
        self, values: Mapping[str, Iterable[float | complex]], *, dps: int = 40
    ) -> dict[str, list]:
        """Evaluate the symbolic definition at one point with mpmath (``dps`` digits).

        ``values`` maps each input name to its stored entries (storage order; complex values
        allowed, e.g. for complex-step differentiation). The result maps each output name to
        its stored entries as mpmath numbers. The evaluator walks the expression DAG directly
        (no CSE, no printers of ours), memoising shared subexpressions, so it is an independent
        reference for the generated code.
        """
        import mpmath

        env: dict[sp.Basic, object] = {}
        with mpmath.workdps(dps):
            for a in self.inputs:
                if a.name not in values:
                    raise ModelgenError(f"function {self.name!r}: no value for input {a.name!r}")
                vals = list(values[a.name])
                if len(vals) != a.size:
                    raise ModelgenError(
                        f"function {self.name!r}: input {a.name!r} needs {a.size} values, "
                        f"got {len(vals)}"
                    )
                for sym, v in zip(a.flat, vals, strict=True):
                    env[sym] = mpmath.mpmathify(v)
            for sym, e in self.intermediates:
                env[sym] = numeric_value(e, env)
            return {o.name: [numeric_value(e, env) for e in o.flat] for o in self.outputs}

    def check_numerically(self, *, seed: int = 0) -> None:
        """Raise ModelgenError if a symmetric output is not symmetric at a random point."""
        import random

        sym = [o for o in self.outputs if o.layout is Layout.SYMMETRIC]
        if not sym:
            return
        rng = random.Random(seed)
        point = {a.name: [rng.uniform(-1, 1) for _ in range(a.size)] for a in self.inputs}
        subs: dict[sp.Symbol, sp.Expr] = {}
        for a in self.inputs:
            subs.update({s: sp.Float(v, 30) for s, v in zip(a.flat, point[a.name], strict=True)})
        for s, e in self.intermediates:
            subs[s] = e.xreplace(subs).evalf(30)
        for o in sym:
            n = o.shape[0]
            for i in range(n):
                for j in range(i + 1, n):
                    a = complex(o.exprs[i, j].xreplace(subs).evalf(30))
                    b = complex(o.exprs[j, i].xreplace(subs).evalf(30))
                    if abs(a - b) > 1e-9 * max(1.0, abs(a), abs(b)):
                        raise ModelgenError(
                            f"function {self.name!r}: symmetric output {o.name!r} differs at "
                            f"({i}, {j}) and ({j}, {i})"
                        )


_MPMATH_FUNCTIONS = {
    "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos", "atan": "atan",
    "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "exp": "exp", "log": "log", "Abs": "fabs",
    "sec": "sec", "csc": "csc", "cot": "cot",
}  # fmt: skip


def numeric_value(expr: sp.Basic, memo: dict) -> object:
    """mpmath value of ``expr``; ``memo`` maps symbols (and, as a cache, subexpressions) to
    values. Runs at the caller's mpmath precision."""
    import mpmath

    if expr in memo:
        return memo[expr]
    if expr.is_Symbol:
        raise ModelgenError(f"no value for symbol {expr.name!r}")
    if expr.is_Integer:
        value = mpmath.mpf(int(expr))
    elif expr.is_Rational:
        value = mpmath.mpf(int(expr.p)) / int(expr.q)
    elif expr.is_Float:
        value = mpmath.mpf(expr._mpf_)
    elif expr is sp.pi:
        value = mpmath.pi
    elif expr is sp.E:
        value = mpmath.e
    else:
        args = [numeric_value(a, memo) for a in expr.args]
        if isinstance(expr, sp.Add):
            value = mpmath.fsum(args)
        elif isinstance(expr, sp.Mul):
            value = mpmath.fprod(args)
        elif isinstance(expr, sp.Pow):
            b, e = args
            value = b ** int(expr.exp) if expr.exp.is_Integer else mpmath.power(b, e)
        elif isinstance(expr, sp.atan2):
            value = mpmath.atan2(*args)
        elif isinstance(expr, sp.sign):
            value = mpmath.sign(args[0])
        elif type(expr).__name__ in _MPMATH_FUNCTIONS:
            value = getattr(mpmath, _MPMATH_FUNCTIONS[type(expr).__name__])(*args)
        else:
            raise ModelgenError(f"the reference evaluator cannot evaluate {type(expr).__name__!r}")
    memo[expr] = value
    return value
