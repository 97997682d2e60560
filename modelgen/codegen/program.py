"""From a SymbolicFunction to a deterministic straight-line program.

:func:`build_program` runs ``sympy.cse`` (canonical order) over every computed output entry and
intermediate of a function at once, then emits, in a fixed depth-first order from the outputs:

* temporaries ``t0, t1, ...`` numbered in emission order (stable across runs; a clash with an
  argument or reserved name raises :class:`ModelgenError`, never a silent shadowing);
* shared factors pulled out of sums (``a*b + a*c`` -> ``a*(b + c)``), then cse once more, kept
  when it saves operations (cse only matches whole subtrees);
* a sum or product that is a temporary and also occurs negated is reused as ``-t`` (sympy
  writes ``-(a - b)`` as ``b - a`` and ``-(a*b)`` as ``Mul(-1, a, b)``);
* ``tan(a)`` as ``sin(a)/cos(a)`` when ``sin(a)`` and ``cos(a)`` are computed anyway (the pair
  is one ``sincos`` call);
* every libm call (sin, cos, exp, ...) as its own temporary, the calls and what they need
  first: a call clobbers every floating-point register, so a value computed before it is
  spilled to the stack and reloaded after it;
* one store per stored output entry: structural zeros and constants as literal stores, the
  upper triangle only for symmetric outputs;
* an operation count (:class:`OpCount`) in which small integer powers are counted as the
  multiplications the printers emit (``x**3`` -> ``x*x*x``) and a shared ``sin``/``cos`` of one
  angle is counted once (CSE gives it one temporary).

The program is backend-neutral: the C and numpy printers only decide how a symbol, a number and
a function call are spelled.
"""

from __future__ import annotations

import functools
import keyword
from dataclasses import dataclass

import sympy as sp

from modelgen.codegen.function import INTERMEDIATE_PREFIX, Layout, SymbolicFunction
from modelgen.errors import ModelgenError

__all__ = ["OpCount", "Assignment", "Store", "Program", "build_program", "count_ops", "RESERVED"]

#: Names that may never be used for temporaries or arguments (C keywords, libm, Python keywords).
RESERVED: frozenset[str] = frozenset(
    """auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef union
    unsigned void volatile while _Bool _Complex _Imaginary sin cos tan asin acos atan atan2 sinh
    cosh
    tanh exp log sqrt pow fabs floor ceil fmin fmax sinf cosf tanf asinf acosf atanf atan2f sinhf
    coshf tanhf expf logf sqrtf powf fabsf floorf ceilf fminf fmaxf isfinite np numpy math i_
    batch_ dtype_ out_ _input _entries check_sum_
    """.split()
) | frozenset(keyword.kwlist)

TEMP_PREFIX = "t"


@dataclass(frozen=True)
class OpCount:
    """Arithmetic operations of a program: additions/subtractions, multiplications, divisions and
    calls of elementary functions (sin, cos, sqrt, ...)."""

    add: int = 0
    mul: int = 0
    div: int = 0
    call: int = 0

    @property
    def total(self) -> int:
        """All operations together."""
        return self.add + self.mul + self.div + self.call

    def __add__(self, other: OpCount) -> OpCount:
        return OpCount(
            self.add + other.add, self.mul + other.mul, self.div + other.div, self.call + other.call
        )

    def as_dict(self) -> dict[str, int]:
        """The counts and their total, as written into the manifest."""
        return {"add": self.add, "mul": self.mul, "div": self.div, "call": self.call,
                "total": self.total}  # fmt: skip


def count_ops(expr: sp.Expr) -> OpCount:
    """Operations the printers emit for ``expr`` (without looking into symbols/temporaries)."""
    if expr.is_Atom:
        return OpCount()
    if isinstance(expr, sp.Add):
        base = OpCount(add=len(expr.args) - 1)
        return sum((count_ops(a) for a in expr.args), base)
    if isinstance(expr, sp.Mul):
        coeff, factors = expr.as_coeff_mul()
        n = len(factors) - 1 + (0 if abs(coeff) == 1 else 1)
        total = OpCount(mul=max(n, 0))
        for f in factors:
            if isinstance(f, sp.Pow) and f.exp.is_Integer and f.exp < 0:
                # a / b**k prints as a division, not a multiplication by 1/b**k
                total = total + OpCount(mul=-1 if n > 0 else 0)
            total = total + count_ops(f)
        return total
    if isinstance(expr, sp.Pow):
        b, e = expr.args
        inner = count_ops(b)
        if e.is_Integer:
            k = int(e)
            if k > 0:
                return inner + OpCount(mul=k - 1)
            return inner + OpCount(mul=-k - 1, div=1)
        if e == sp.S.Half:
            return inner + OpCount(call=1)
        if e == -sp.S.Half:
            return inner + OpCount(call=1, div=1)
        return inner + count_ops(e) + OpCount(call=1)
    if isinstance(expr, sp.Function):
        return sum((count_ops(a) for a in expr.args), OpCount(call=1))
    return sum((count_ops(a) for a in expr.args), OpCount())


@dataclass(frozen=True)
class Assignment:
    """``symbol = expr``; ``symbol`` is a real Symbol named ``t<k>``."""

    symbol: sp.Symbol
    expr: sp.Expr


@dataclass(frozen=True)
class Store:
    """``output[index] = expr`` (``expr`` is a number for constants and structural zeros)."""

    output: str
    index: int
    expr: sp.Expr

    @property
    def is_constant(self) -> bool:
        """True for a literal store (a structural zero or another constant)."""
        return bool(self.expr.is_Number)


@dataclass(frozen=True)
class Program:
    """A straight-line program computing a SymbolicFunction.

    ``used_inputs`` maps each input name to the sorted storage indices the program reads;
    ``stores`` covers every stored entry of every output (outputs are fully written).
    """

    function: SymbolicFunction
    assignments: tuple[Assignment, ...]
    stores: tuple[Store, ...]
    used_inputs: dict[str, tuple[int, ...]]
    op_count: OpCount
    structural_zeros: int

    @property
    def name(self) -> str:
        """The function's name (without a module prefix)."""
        return self.function.name

    @property
    def has_division(self) -> bool:
        """True if the program divides or calls a function with a restricted domain."""

        def risky(e: sp.Expr) -> bool:
            for node in sp.preorder_traversal(e):
                if isinstance(node, sp.Pow) and not (node.exp.is_Integer and node.exp > 0):
                    return True
                if isinstance(node, (sp.log, sp.tan, sp.asin, sp.acos, sp.sec, sp.csc, sp.cot)):
                    return True
            return False

        return any(risky(a.expr) for a in self.assignments) or any(
            risky(s.expr) for s in self.stores
        )


def _emission_order(roots: list[sp.Expr], defs: dict[sp.Symbol, sp.Expr]) -> list[sp.Symbol]:
    """Defined symbols needed by ``roots``, dependencies first, in deterministic DFS order."""
    order: list[sp.Symbol] = []
    done: set[sp.Symbol] = set()

    def deps(e: sp.Expr) -> list[sp.Symbol]:
        # free_symbols is a set: sort by name for determinism.
        return sorted((s for s in e.free_symbols if s in defs), key=_symbol_sort_key)

    for root in roots:
        stack: list[tuple[sp.Symbol, bool]] = [(s, False) for s in reversed(deps(root))]
        while stack:
            sym, expanded = stack.pop()
            if sym in done:
                continue
            if expanded:
                done.add(sym)
                order.append(sym)
                continue
            stack.append((sym, True))
            for d in reversed(deps(defs[sym])):
                if d not in done:
                    stack.append((d, False))
    return order


def _is_negated_atom(e: sp.Expr) -> bool:
    """True for ``-a`` with ``a`` a symbol or number (``Mul(-1, a)``)."""
    return isinstance(e, sp.Mul) and len(e.args) == 2 and e.args[0] == -1 and e.args[1].is_Atom


def _symbol_sort_key(s: sp.Symbol) -> tuple[str, int]:
    # "_mgc12" sorts numerically by its suffix, so the order follows creation order.
    name = s.name
    digits = len(name) - len(name.rstrip("0123456789"))
    if digits:
        return (name[:-digits], int(name[-digits:]))
    return (name, -1)


#: Elementary functions that compile to a call into libm (fabs, fmin, floor, ... and sqrt are
#: inlined by the compiler): their arguments and results do not survive a call in registers.
LIBM_CALLS = (sp.sin, sp.cos, sp.tan, sp.asin, sp.acos, sp.atan, sp.atan2, sp.sinh, sp.cosh,
              sp.tanh, sp.exp, sp.log)  # fmt: skip


def _is_call(e: sp.Expr) -> bool:
    return isinstance(e, LIBM_CALLS)


def _tan_as_sin_cos(exprs: list[sp.Expr]) -> list[sp.Expr]:
    """``tan(a)`` written ``sin(a)/cos(a)`` where ``sin(a)`` and ``cos(a)`` are both computed
    anyway: compilers fuse the pair into one ``sincos`` call, so the tangent costs a division
    (or a multiplication by a ``1/cos(a)`` already there) instead of a call of its own (glibc:
    ~12 ns; avr-libc: ~3,000 cycles, against a 481-cycle division). Exact; the result differs
    from libm's tan by a few ulp. A tangent without both companions is left alone: making it
    one would add a call."""
    tans = {t for e in exprs for t in e.atoms(sp.tan)}
    if not tans:
        return exprs
    present = {(type(f), f.args[0]) for e in exprs for f in e.atoms(sp.sin, sp.cos)}
    table = {t: sp.sin(t.args[0]) / sp.cos(t.args[0]) for t in tans
             if (sp.sin, t.args[0]) in present and (sp.cos, t.args[0]) in present}  # fmt: skip
    return [e.xreplace(table) for e in exprs] if table else exprs


def _reuse_negations(out_exprs: list[sp.Expr], defs: dict[sp.Symbol, sp.Expr]) -> list[sp.Expr]:
    """Where a temporary's sum or product also occurs negated (``t = a*b - c*d`` and, elsewhere,
    ``c*d - a*b``; ``t = a*b`` and ``-a*b``), use ``-t``: sympy.cse compares subtrees, and sympy
    writes ``-(a - b)`` as ``b - a`` and ``-(a*b)`` as ``Mul(-1, a, b)``, so it never sees the
    two as one. A temporary that becomes the negation of an earlier one is inlined as ``-t``.
    Definitions are visited in emission order, so that of two mutual negations the later one
    is rewritten. ``defs`` is updated; returns the outputs."""
    order = _emission_order([*out_exprs, *sorted(defs, key=_symbol_sort_key)], defs)
    negated: dict[sp.Expr, sp.Expr] = {}
    for s in order:
        e = defs[s]
        # not the later of a pair; and not ``s = -a`` (a symbol or number): ``s`` is an alias,
        # inlined below, so ``a`` looked up as ``-s`` would name a deleted definition
        if isinstance(e, (sp.Add, sp.Mul)) and e not in negated and not _is_negated_atom(e):
            negated.setdefault(-e, -s)
    if not negated:
        return out_exprs
    aliases: dict[sp.Symbol, sp.Expr] = {}
    for s in order:
        # -1/x holds its own negation 1/x: a definition never uses its own entry
        own = negated.pop(-defs[s], None) if isinstance(defs[s], (sp.Add, sp.Mul)) else None
        e = defs[s].xreplace(aliases) if aliases else defs[s]
        e = e.xreplace(negated)
        if own is not None:
            negated[-defs[s]] = own
        if _is_negated_atom(e):
            aliases[s] = e
            del defs[s]
        else:
            defs[s] = e
    outs = [e.xreplace(aliases) for e in out_exprs] if aliases else out_exprs
    return [e.xreplace(negated) for e in outs]


def _factor_out_common(e: sp.Expr, memo: dict[sp.Expr, sp.Expr]) -> sp.Expr:
    """``e`` with every sum's shared factors pulled out greedily: ``a*b + a*c + d`` becomes
    ``a*(b + c) + d`` (the factor in most terms first, ties in sympy's sort order). On a CSE'd
    program the factors are temporaries and inputs, so this is the partial factoring that
    sympy.cse (which only matches whole subtrees) and factor_terms (which only pulls out what
    every term shares) leave undone."""
    if e.is_Atom:
        return e
    if e in memo:
        return memo[e]
    args = [_factor_out_common(a, memo) for a in e.args]
    if not isinstance(e, sp.Add):
        out = e.func(*args) if args != list(e.args) else e
    else:
        terms = []
        for t in args:
            coeff, rest = t.as_coeff_Mul()
            factors: list[sp.Expr] = []
            for f in sp.Mul.make_args(rest):
                base, k = f.as_base_exp()
                if k.is_Integer and k > 1:
                    factors += [base] * int(k)
                elif f != 1:
                    factors.append(f)
            terms.append((coeff, factors))
        out = _grouped_sum(terms)
    memo[e] = out
    return out


def _grouped_sum(terms: list[tuple[sp.Expr, list[sp.Expr]]]) -> sp.Expr:
    counts: dict[sp.Expr, int] = {}
    for _, factors in terms:
        for f in set(factors):
            counts[f] = counts.get(f, 0) + 1
    shared = [f for f, k in counts.items() if k >= 2]
    if not shared:
        return sp.Add(*[c * sp.Mul(*fs) for c, fs in terms])
    best = min(shared, key=lambda f: (-counts[f], sp.default_sort_key(f)))
    inside, outside = [], []
    for c, fs in terms:
        if best in fs:
            rest = list(fs)
            rest.remove(best)
            inside.append((c, rest))
        else:
            outside.append((c, fs))
    return best * _grouped_sum(inside) + (_grouped_sum(outside) if outside else sp.S.Zero)


def _factored(
    out_exprs: list[sp.Expr], defs: dict[sp.Symbol, sp.Expr]
) -> tuple[list[sp.Expr], dict[sp.Symbol, sp.Expr]]:
    """The program with shared factors pulled out of its sums (:func:`_factor_out_common`)
    and a second CSE over the result (the new inner sums may repeat, e.g. ``b + c``)."""
    memo: dict[sp.Expr, sp.Expr] = {}
    order = _emission_order(out_exprs, defs)
    exprs = [_factor_out_common(defs[s], memo) for s in order]
    exprs += [_factor_out_common(e, memo) for e in out_exprs]
    names = sp.numbered_symbols(f"{INTERMEDIATE_PREFIX}d", real=True)
    replacements, reduced = sp.cse(exprs, symbols=names, order="canonical")
    new_defs = dict(replacements)
    new_defs.update(zip(order, reduced[: len(order)], strict=True))
    outs = list(reduced[len(order) :])
    return _inline_trivial(outs, new_defs)


def _inline_trivial(
    out_exprs: list[sp.Expr], defs: dict[sp.Symbol, sp.Expr]
) -> tuple[list[sp.Expr], dict[sp.Symbol, sp.Expr]]:
    """Inline definitions that are a bare symbol or number, or only the negation of a symbol:
    no ``t5 = t3;`` copies and no ``t0 = -p[0]; t1 = 1.0/(-p[2] - t0);`` (it reads
    ``1.0/(p[0] - p[2])``; a negation costs no counted operation either way)."""
    defs = dict(defs)
    trivial: dict[sp.Symbol, sp.Expr] = {}
    for s in _emission_order(out_exprs, defs):
        e = defs[s].xreplace(trivial) if trivial else defs[s]
        defs[s] = e
        if e.is_Atom or _is_negated_atom(e):
            trivial[s] = e
    if trivial:
        out_exprs = [e.xreplace(trivial) for e in out_exprs]
        for s in trivial:
            del defs[s]
    return out_exprs, defs


def _program_ops(out_exprs: list[sp.Expr], defs: dict[sp.Symbol, sp.Expr]) -> int:
    needed = _emission_order(out_exprs, defs)
    ops = sum((count_ops(defs[s]) for s in needed), OpCount())
    return sum((count_ops(e) for e in out_exprs), ops).total


def _calls_as_temporaries(
    out_exprs: list[sp.Expr], defs: dict[sp.Symbol, sp.Expr]
) -> list[sp.Expr]:
    """Give every libm call inside a larger expression its own temporary (``defs`` is updated;
    returns the output expressions in terms of them), so that :func:`_calls_first` can move it
    to the top of the program."""
    calls: dict[sp.Expr, sp.Symbol] = {}
    names = sp.numbered_symbols(f"{INTERMEDIATE_PREFIX}f", real=True)
    already = {e for e in defs.values() if _is_call(e)}

    def visit(e: sp.Expr) -> None:
        for node in sp.postorder_traversal(e):
            if _is_call(node) and node not in calls and node not in already:
                calls[node] = next(names)

    for s in _emission_order(out_exprs, defs):
        visit(defs[s])
    for e in out_exprs:
        visit(e)
    if not calls:
        return out_exprs
    # the calls themselves, with calls in their arguments replaced (postorder: inner first)
    for node, sym in calls.items():
        defs[sym] = node.func(*[a.xreplace(calls) for a in node.args])
    new = set(calls.values())
    for s, e in list(defs.items()):
        if s not in new:  # an existing call definition keeps its own node (it is not in calls)
            defs[s] = e.xreplace(calls)
    return [e.xreplace(calls) for e in out_exprs]


def _calls_first(order: list[sp.Symbol], defs: dict[sp.Symbol, sp.Expr]) -> list[sp.Symbol]:
    """``order`` with the libm calls and what they depend on moved to the front (a stable
    partition, so still dependencies first): every call clobbers the floating-point registers,
    so a value computed before a call must be spilled to the stack and reloaded."""
    front: set[sp.Symbol] = set()
    for s in reversed(order):
        if _is_call(defs[s]) or s in front:
            front.add(s)
            front.update(d for d in defs[s].free_symbols if d in defs)
    return [s for s in order if s in front] + [s for s in order if s not in front]


def tree_size(expr: sp.Basic, _memo: dict | None = None) -> int:
    """Number of nodes of ``expr`` as a tree, computed on its DAG (linear time)."""
    memo = {} if _memo is None else _memo
    stack = [expr]
    while stack:
        e = stack[-1]
        if e in memo:
            stack.pop()
            continue
        pending = [a for a in e.args if a not in memo]
        if pending:
            stack.extend(pending)
            continue
        memo[e] = 1 + sum(memo[a] for a in e.args)
        stack.pop()
    return memo[expr]


#: Outputs whose trees together exceed this many nodes are not rewritten before CSE. With
#: prepared parameters fossen_6dof's rhs (5,347 nodes) is the only catalog function above it:
#: its rewrite search took 3.2 s of a 16 s cold build and saved one operation (323 -> 322).
REWRITE_LIMIT = 5_000


def _rewrites(fn: SymbolicFunction) -> list[SymbolicFunction]:
    """Exact algebraic rewrites of the outputs worth trying before CSE: common factors pulled
    out (``sympy.factor_terms``), alone and after collecting on the symbols of every input but
    the last (typically the parameter vector; all inputs when there is only one). Only stored
    entries are rewritten (the upper triangle of a symmetric output)."""
    from dataclasses import replace

    from modelgen.codegen.function import Output, storage_positions

    args = [list(a.flat) for a in fn.inputs]
    order = [s for a in (args[:-1] if len(args) > 1 else args) for s in a]

    factored: dict[sp.Expr, sp.Expr] = {}  # shared: collect often leaves an entry as it is

    def factor(e: sp.Expr) -> sp.Expr:
        hit = factored.get(e)
        if hit is None:
            hit = factored[e] = sp.factor_terms(e)
        return hit

    def collect_factor(e: sp.Expr) -> sp.Expr:
        return factor(sp.collect(e, order))

    def rewrite(transform) -> SymbolicFunction:
        memo: dict[sp.Expr, sp.Expr] = {}
        outs = []
        for o in fn.outputs:
            M = sp.Matrix(o.exprs)
            for i, j in storage_positions(o.shape, o.layout):
                e = M[i, j]
                if e not in memo:
                    memo[e] = transform(e)
                M[i, j] = memo[e]
                if o.layout is Layout.SYMMETRIC:
                    M[j, i] = M[i, j]
            outs.append(Output(o.name, M, o.layout, o.doc, o.element_names))
        return replace(fn, outputs=tuple(outs))

    return [rewrite(factor), rewrite(collect_factor)]


def build_program(
    fn: SymbolicFunction, *, reserved: frozenset[str] = RESERVED, rewrite: bool = True
) -> Program:
    """CSE ``fn`` into a :class:`Program` (see the module docstring). Memoised per process
    (:func:`_cached_program`): a module rendered in double and in float, or a verifier's copy
    of a module, compiles each function once.

    With ``rewrite`` (for functions without intermediates whose outputs are of moderate size,
    see :data:`REWRITE_LIMIT`) a few exact
    rewrites of the outputs (:func:`_rewrites`) are also compiled and the program with the fewest
    operations is kept (ties: the unrewritten one), deterministically.

    Raises ModelgenError when an argument or the function is named like a reserved word or a
    generated temporary.
    """
    return _cached_program(fn, reserved, rewrite)


@functools.lru_cache(maxsize=512)
def _cached_program(fn: SymbolicFunction, reserved: frozenset[str], rewrite: bool) -> Program:
    best = _build_program(fn, reserved)
    if not rewrite or fn.intermediates:  # program-shaped definitions are left as they are
        return best
    memo: dict = {}
    size = sum(tree_size(e, memo) for o in fn.outputs for e in o.flat)
    if size > REWRITE_LIMIT:
        return best
    # A rewrite that left every output as it was (or as an earlier rewrite made it) compiles
    # to the same program, which is never strictly better: it is not compiled again.
    seen = [tuple(o.exprs for o in fn.outputs)]
    for candidate in _rewrites(fn):
        key = tuple(o.exprs for o in candidate.outputs)
        if key in seen:
            continue
        seen.append(key)
        prog = _build_program(candidate, reserved)
        if prog.op_count.total < best.op_count.total:
            best = Program(fn, prog.assignments, prog.stores, prog.used_inputs, prog.op_count,
                           prog.structural_zeros)  # fmt: skip
    return best


def _build_program(fn: SymbolicFunction, reserved: frozenset[str]) -> Program:
    arg_names = {a.name for a in fn.inputs} | {o.name for o in fn.outputs}
    for nm in sorted(arg_names | {fn.name}):
        if nm in reserved:
            raise ModelgenError(f"function {fn.name!r}: name {nm!r} is reserved in generated code")

    # The entries that need computing, in storage order per output.
    computed: list[tuple[str, int, sp.Expr]] = []
    stores_const: dict[tuple[str, int], sp.Expr] = {}
    zeros = 0
    for out in fn.outputs:
        for k, e in enumerate(out.flat):
            if e.is_Number:
                stores_const[(out.name, k)] = e
                zeros += int(e == 0)
            else:
                computed.append((out.name, k, e))

    inter_syms = [s for s, _ in fn.intermediates]
    exprs = _tan_as_sin_cos([e for _, e in fn.intermediates] + [e for _, _, e in computed])
    cse_syms = sp.numbered_symbols(f"{INTERMEDIATE_PREFIX}c", real=True)
    replacements, reduced = sp.cse(exprs, symbols=cse_syms, order="canonical")
    defs: dict[sp.Symbol, sp.Expr] = dict(replacements)
    for s, e in zip(inter_syms, reduced[: len(inter_syms)], strict=True):
        defs[s] = e
    out_exprs = list(reduced[len(inter_syms) :])

    out_exprs, defs = _inline_trivial(out_exprs, defs)
    f_outs, f_defs = _factored(out_exprs, defs)
    if _program_ops(f_outs, f_defs) < _program_ops(out_exprs, defs):
        out_exprs, defs = f_outs, f_defs

    out_exprs = _reuse_negations(out_exprs, defs)
    out_exprs = _calls_as_temporaries(out_exprs, defs)
    order = _calls_first(_emission_order(out_exprs, defs), defs)
    rename: dict[sp.Symbol, sp.Symbol] = {}
    for k, s in enumerate(order):
        rename[s] = sp.Symbol(f"{TEMP_PREFIX}{k}", real=True)
    temp_names = {r.name for r in rename.values()}
    clash = sorted(temp_names & (arg_names | {fn.name}))
    if clash:
        raise ModelgenError(
            f"function {fn.name!r}: argument name {clash[0]!r} clashes with a generated temporary"
        )
    assignments = tuple(Assignment(rename[s], defs[s].xreplace(rename)) for s in order)

    stores: list[Store] = []
    computed_map = {
        (o, k): e.xreplace(rename) for (o, k, _), e in zip(computed, out_exprs, strict=True)
    }
    for out in fn.outputs:
        for k in range(out.size):
            key = (out.name, k)
            if key in stores_const:
                stores.append(Store(out.name, k, stores_const[key]))
            else:
                e = computed_map[key]
                if e.is_Number:
                    zeros += int(e == 0)
                stores.append(Store(out.name, k, e))

    index = {s: (a.name, k) for a in fn.inputs for k, s in enumerate(a.flat)}
    used: dict[str, set[int]] = {a.name: set() for a in fn.inputs}
    for e in [a.expr for a in assignments] + [s.expr for s in stores]:
        for sym in e.free_symbols:
            if sym in index:
                name, k = index[sym]
                used[name].add(k)
            elif sym.name not in temp_names:
                raise ModelgenError(
                    f"function {fn.name!r}: symbol {sym.name!r} has no definition after CSE"
                )
    ops = sum((count_ops(a.expr) for a in assignments), OpCount())
    ops = sum((count_ops(s.expr) for s in stores), ops)
    return Program(
        function=fn,
        assignments=assignments,
        stores=tuple(stores),
        used_inputs={k: tuple(sorted(v)) for k, v in used.items()},
        op_count=ops,
        structural_zeros=zeros,
    )
