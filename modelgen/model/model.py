"""The Model: an immutable, hashable control-affine system rhs = f + G(x) u + E(x) d, y = h(x)."""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import sympy as sp
from sympy.printing.repr import ReprPrinter

from modelgen.errors import ModelgenError


def _matrix(rows: Iterable, n_rows: int, n_cols: int) -> sp.ImmutableMatrix:
    m = (
        sp.ImmutableMatrix(rows)
        if not isinstance(rows, sp.MatrixBase)
        else sp.ImmutableMatrix(rows)
    )
    if m.shape == (0, 0):
        m = sp.ImmutableMatrix.zeros(n_rows, n_cols)
    return m


#: Jacobian entries up to this size are simplified before an input is declared non-affine
#: (d/du (sin(u)**2 + cos(u)**2) = 0); larger ones are judged as they are.
MAX_SIMPLIFY_OPS = 200


@lru_cache(maxsize=128)
def denominators(exprs: tuple[sp.Expr, ...]) -> tuple[sp.Expr, ...]:
    """The distinct denominators in ``exprs`` (bases of negative powers), in first-seen order;
    cached, as the T-S layer asks for the same model's at every operating point."""
    found: dict[sp.Expr, None] = {}
    for expr in exprs:
        for node in sp.preorder_traversal(expr):
            if isinstance(node, sp.Pow) and node.exp.is_negative:
                found.setdefault(node.base)
    return tuple(found)


def check_denominators(
    exprs: Iterable[sp.Expr], subs: Mapping[sp.Symbol, sp.Expr], what: str
) -> None:
    """Refuse values that make a denominator of ``exprs`` zero, naming it: dividing by it would
    silently drop or blow up terms (a zero effective inertia, a zero mass)."""
    for den in denominators(tuple(exprs)):
        value = den.xreplace(dict(subs))
        if value.is_number and value.is_zero:
            used = sorted(den.free_symbols & set(subs), key=str)
            shown = ", ".join(f"{s} = {float(subs[s]):g}" for s in used)
            raise ModelgenError(f"{what}: the denominator {den} is zero at {shown}")


def _free_symbols(e: sp.Basic, memo: dict[sp.Basic, frozenset]) -> frozenset:
    """``e.free_symbols``, each distinct sum, product and power visited once (those three do not
    override Basic's union over the arguments)."""
    found = memo.get(e)
    if found is None:
        if isinstance(e, (sp.Add, sp.Mul, sp.Pow)):
            found = frozenset().union(*(_free_symbols(a, memo) for a in e.args))
        else:
            found = frozenset(e.free_symbols)
        memo[e] = found
    return found


def _derivative(e: sp.Expr, v: sp.Symbol, memo: dict, free: dict) -> sp.Expr:
    """``e.diff(v)``, built as sympy builds it (a zero where ``v`` does not occur, the sum rule
    of ``Add._eval_derivative``, the Leibniz rule of ``Mul._eval_derivative_n_times``, sympy's
    own ``diff`` at every other node), without sympy's walk over the whole subtree's free
    symbols at every level: fossen_6dof's acceleration trees made that the slowest step of
    deriving the model. ``memo`` is per ``v``; ``free`` is shared."""
    from sympy.ntheory.multinomial import multinomial_coefficients_iterator

    found = memo.get(e)
    if found is not None:
        return found
    if v not in _free_symbols(e, free):
        found = sp.S.Zero
    elif isinstance(e, sp.Add):
        found = e.func(*[_derivative(a, v, memo, free) for a in e.args])
    elif isinstance(e, sp.Mul):
        args = e.args
        terms = []
        for kvals, c in multinomial_coefficients_iterator(len(args), 1):
            factors = [
                _derivative(a, v, memo, free) if k else a for k, a in zip(kvals, args, strict=False)
            ]  # as sympy zips them
            terms.append(c * sp.Mul(*factors))
        found = sp.Add(*terms)
    else:
        found = e.diff(v)
    memo[e] = found
    return found


def affine_split(
    rhs: sp.MatrixBase,
    states: Sequence[sp.Symbol],
    inputs: Sequence[sp.Symbol],
    disturbances: Sequence[sp.Symbol],
    fail: Callable[[int, str], Exception] | None = None,
) -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix, sp.ImmutableMatrix]:
    """f, G, E with rhs = f + G u + E d, checking that rhs is affine in u and d.

    ``fail(i, reason)`` builds the exception for state ``i`` (default: a ModelgenError naming
    the state).
    """
    n = len(states)
    acting = set(inputs) | set(disturbances)
    free: dict[sp.Basic, frozenset] = {}

    def error(i: int, reason: str) -> Exception:
        if fail is not None:
            return fail(i, reason)
        return ModelgenError(f"the equation of state {states[i].name!r} {reason}")

    def jacobian(variables: Sequence[sp.Symbol], label: str) -> sp.ImmutableMatrix:
        if not variables:
            return sp.ImmutableMatrix.zeros(n, 0)
        memos: dict[sp.Symbol, dict] = {v: {} for v in variables}  # rows share subtrees
        J = sp.Matrix(
            n,
            len(variables),
            [_derivative(rhs[i], v, memos[v], free) for i in range(n) for v in variables],
        )
        for i in range(n):
            for j, var in enumerate(variables):
                entry = J[i, j]
                if entry.free_symbols & acting and sp.count_ops(entry) <= MAX_SIMPLIFY_OPS:
                    entry = J[i, j] = sp.simplify(entry)
                if entry.free_symbols & acting:
                    others = ", ".join(sorted(s.name for s in entry.free_symbols & acting))
                    raise error(i, f"is not affine in the {label}: its derivative with respect "
                                   f"to {var.name} depends on {others}")  # fmt: skip
        return sp.ImmutableMatrix(J)

    G = jacobian(inputs, "inputs")
    E = jacobian(disturbances, "disturbances")
    f = rhs.xreplace({s: sp.Integer(0) for s in acting})
    for i in range(n):
        if f[i].has(sp.nan, sp.zoo, sp.oo, -sp.oo):
            raise error(i, "is undefined at zero inputs and disturbances")
    return sp.ImmutableMatrix(f), G, E


class MemoisedRepr(ReprPrinter):
    """``sympy.srepr`` in time linear in the expression DAG rather than the tree.

    fossen_6dof's tree repeats large shared subexpressions: plain srepr takes seconds there.
    """

    def __init__(self) -> None:
        super().__init__()
        self._memo: dict[sp.Basic, str] = {}

    def _print(self, expr, **kwargs):
        if not isinstance(expr, sp.Basic):
            return super()._print(expr, **kwargs)
        if expr not in self._memo:
            self._memo[expr] = super()._print(expr, **kwargs)
        return self._memo[expr]


@dataclass(frozen=True)
class Model:
    """A control-affine vehicle model with ordered symbols.

    ``rhs = f + G u + E d`` gives the state derivative, ``h`` the measured outputs.
    ``parameters`` is the ordered parameter vector (the order generated code expects);
    ``units`` maps symbol names to SI units, ``reference`` names the thesis equations.
    ``ranges`` holds ``(name, low, high)`` for states, inputs or disturbances: the operating
    box a file's optional ``[ranges]`` table gives (the float build's accuracy report samples
    it, :mod:`modelgen.codegen.accuracy`). Instances are immutable and hashable;
    ``content_hash`` identifies the mathematics (units and ranges are not part of it).
    """

    name: str
    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    disturbances: tuple[sp.Symbol, ...]
    parameters: tuple[sp.Symbol, ...]
    f: sp.ImmutableMatrix
    G: sp.ImmutableMatrix
    E: sp.ImmutableMatrix
    h: sp.ImmutableMatrix
    outputs: tuple[str, ...]
    description: str = ""
    reference: str = ""
    default_parameter_set: str | None = None
    units: tuple[tuple[str, str], ...] = field(default=())
    ranges: tuple[tuple[str, float, float], ...] = field(default=())

    def __post_init__(self) -> None:
        n, m, q = len(self.states), len(self.inputs), len(self.disturbances)
        object.__setattr__(self, "f", _matrix(self.f, n, 1))
        object.__setattr__(self, "G", _matrix(self.G, n, m))
        object.__setattr__(self, "E", _matrix(self.E, n, q))
        object.__setattr__(self, "h", _matrix(self.h, len(self.outputs), 1))
        checks = [
            ("f", self.f.shape, (n, 1)),
            ("G", self.G.shape, (n, m)),
            ("E", self.E.shape, (n, q)),
            ("h", self.h.shape, (len(self.outputs), 1)),
        ]
        for label, got, want in checks:
            if got != want:
                raise ModelgenError(
                    f"model {self.name!r}: {label} has shape {got}, expected {want} "
                    f"({n} states, {m} inputs, {q} disturbances, {len(self.outputs)} outputs)"
                )
        names = [s.name for s in (*self.states, *self.inputs, *self.disturbances, *self.parameters)]
        seen: set[str] = set()
        for nm in names:
            if nm in seen:
                raise ModelgenError(f"model {self.name!r}: symbol {nm!r} is declared twice")
            seen.add(nm)
        declared = set(self.states) | set(self.parameters)
        for label, mat in (("f", self.f), ("G", self.G), ("E", self.E), ("h", self.h)):
            stray = mat.free_symbols - declared
            if stray:
                names = ", ".join(sorted(s.name for s in stray))
                raise ModelgenError(
                    f"model {self.name!r}: {label} uses undeclared or forbidden symbols: {names}"
                )
        self._check_ranges()

    def _check_ranges(self) -> None:
        """Each range names a state, input or disturbance once, with finite low <= high."""
        signals = {s.name for s in (*self.states, *self.inputs, *self.disturbances)}
        seen: set[str] = set()
        for name, low, high in self.ranges:
            if name not in signals or name in seen:
                what = "twice" if name in seen else "but it is no state, input or disturbance"
                raise ModelgenError(f"model {self.name!r}: a range is given for {name!r} {what}")
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ModelgenError(f"model {self.name!r}: the range of {name!r} must be finite "
                                    f"with low <= high, got [{low!r}, {high!r}]")  # fmt: skip
            seen.add(name)

    # -- sizes -----------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_disturbances(self) -> int:
        return len(self.disturbances)

    @property
    def n_outputs(self) -> int:
        return len(self.outputs)

    # -- vectors -----------------------------------------------------------------------------
    @property
    def x(self) -> sp.ImmutableMatrix:
        """The state vector as a column."""
        return sp.ImmutableMatrix(self.states)

    @property
    def u(self) -> sp.ImmutableMatrix:
        """The input vector as a column (n_inputs x 1; 0 x 1 when the model has none)."""
        return sp.ImmutableMatrix(len(self.inputs), 1, list(self.inputs))

    @property
    def d(self) -> sp.ImmutableMatrix:
        """The disturbance vector as a column."""
        return sp.ImmutableMatrix(len(self.disturbances), 1, list(self.disturbances))

    @property
    def p(self) -> sp.ImmutableMatrix:
        """The parameter vector as a column, in the order generated code expects."""
        return sp.ImmutableMatrix(len(self.parameters), 1, list(self.parameters))

    @cached_property
    def rhs(self) -> sp.ImmutableMatrix:
        """The state derivative f + G u + E d."""
        out = sp.Matrix(self.f)
        if self.inputs:
            out += self.G * self.u
        if self.disturbances:
            out += self.E * self.d
        return sp.ImmutableMatrix(out)

    @property
    def symbols_by_name(self) -> dict[str, sp.Symbol]:
        """Every declared symbol by name."""
        return {
            s.name: s for s in (*self.states, *self.inputs, *self.disturbances, *self.parameters)
        }

    @property
    def unit_map(self) -> dict[str, str]:
        return dict(self.units)

    @cached_property
    def content_hash(self) -> str:
        """A SHA-256 of the model's mathematics and ordering (stable across runs and machines)."""
        printer = MemoisedRepr()
        parts = [
            self.name,
            repr([s.name for s in self.states]),
            repr([s.name for s in self.inputs]),
            repr([s.name for s in self.disturbances]),
            repr([s.name for s in self.parameters]),
            repr(list(self.outputs)),
            *(printer.doprint(mat) for mat in (self.f, self.G, self.E, self.h)),
        ]
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()

    def substitute_parameters(self, values: Mapping[sp.Symbol | str, float]) -> Model:
        """A copy with some parameters replaced by numbers (removed from the parameter vector)."""
        by_name = {s.name: s for s in self.parameters}
        subs: dict[sp.Symbol, sp.Expr] = {}
        for key, value in values.items():
            name = key if isinstance(key, str) else key.name
            if name not in by_name:
                raise ModelgenError(f"model {self.name!r} has no parameter {name!r}")
            subs[by_name[name]] = sp.nsimplify(value) if isinstance(value, int) else sp.Float(value)
        check_denominators((*self.f, *self.G, *self.E, *self.h), subs, f"model {self.name!r}")
        # xreplace, not subs: symbols for numbers is all this is, and subs' pattern search made
        # fossen_6dof's substitution take minutes (the same rebuilt expressions come out)
        return self.replace(
            parameters=tuple(s for s in self.parameters if s not in subs),
            f=self.f.xreplace(subs),
            G=self.G.xreplace(subs),
            E=self.E.xreplace(subs),
            h=self.h.xreplace(subs),
        )

    def replace(self, **changes) -> Model:
        """A copy with some fields changed (validated like a new Model)."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        fields.update(changes)
        return Model(**fields)
