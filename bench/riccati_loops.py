"""A loop-shaped C evaluation of the packed Riccati right-hand side that compilers vectorise.

Benchmark code (``bench/riccati_kernel.py``, the packed 8x8 row of ``bench/codegen.py``): no
model or controller that ``modelgen build`` generates uses it, so it lives here, not in the
library. :func:`with_kernel` attaches it to a :func:`modelgen.codegen.standard.riccati_function`
as its ``c_kernel``, which the C backend then emits instead of the straight-line program
(:meth:`RiccatiKernel.c_context`).

The straight-line program of :func:`modelgen.analysis.riccati.riccati_program` (one inner
product per packed entry) spills heavily in C: for the issue's 8 x 8 benchmark GCC -O2 spends
about 2 instructions per operation. This kernel computes the same entries,

    dP = N P - P A' - Q,   N = P R - E^T,   E = A' + 2 c I      (backward form; forward: -dP)

with the P-independent coefficients (the nonzero entries of A', E, R and Q) first, as one
CSE'd block, and the P-dependent part in a shape that GCC's and clang's -O2 vectorisers
turn into two-lane SSE2 arithmetic:

* ``Nc[k*n + j] = N(j, k)``: N stored column by column (row k of ``R P - E``), so that the
  lanes j, j+1 of one packed row read adjacent entries;
* packed entry (i, j), j >= i, is formed as element (j, i) of the formula (dP is symmetric):
  the entries of packed row i are then one contiguous run ``dP[idx(i, i) - i + j]``, j in
  [s, n), computed by one loop ``for (j = s; j < n; j += 2)`` with two statements, lanes j and
  j + 1 (the compiler makes one two-lane SSE2 operation of each pair, and the loop control runs
  half as often as with one lane per iteration), and the broadcasts P(k, i) hoisted;
  a row whose packed length is odd starts one lane early (s = i - 1), so that every loop has an
  even number of lanes (no scalar epilogue): the extra lane's store is overwritten by the row
  before, which has the same start and shares the loop; two rows with the same start share a
  loop (for odd n, row 0's diagonal is straight-line code instead);
* rows of the full P that a loop needs beyond what the packed storage holds contiguously are
  unpacked into ``Pf`` (``memcpy`` of the stored part, scalar copies of the rest).

Structural zeros of A', R and Q never become operations, unit entries no multiplications. The
kernel is exact (the same sums as the straight-line program, in another order). The benchmarks
use it for n >= :data:`KERNEL_MIN_N`; smaller Riccati equations keep the straight-line program,
whose loops would have one or two lanes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import sympy as sp

from modelgen.analysis.riccati import checked_riccati_matrices, packed_index, split_shift
from modelgen.codegen.backends.c import CConfig, CPrinter
from modelgen.codegen.backends.c.generate import CHECK_SUM, _wrap, function_context
from modelgen.codegen.function import Argument, Layout, Output, SymbolicFunction
from modelgen.codegen.program import OpCount, Program, build_program
from modelgen.codegen.standard import cheapest_form
from modelgen.errors import ModelgenError

__all__ = ["RiccatiKernel", "riccati_kernel", "kernel_c_lines", "KERNEL_MIN_N",
           "riccati_c_kernel", "with_kernel"]  # fmt: skip

#: The smallest n for which the benchmarks attach the kernel: bench/riccati_kernel.py measures
#: 8-19 % fewer instructions from n = 6 on (n = 6, 8, 10) and 3-7 % more below (n = 3, 4, 5).
KERNEL_MIN_N = 6

Entry = sp.Expr | str | None  # a number, the C name of a coefficient, or None for zero


@dataclass(frozen=True)
class RiccatiKernel:
    """The structure of one packed Riccati right-hand side.

    ``coefficients`` are the named P-independent entries ``(C name, expression)``; ``A``
    (A', the shifted system matrix without its common diagonal), ``E`` (A' + 2 c I), ``R`` and
    ``Q`` are n x n tables whose entries are None (structural zero), a sympy number or the
    name of a coefficient. ``forward`` selects ``P A + A^T P - P R P + Q``.
    """

    n: int
    forward: bool
    coefficients: tuple[tuple[str, sp.Expr], ...]
    A: tuple[tuple[Entry, ...], ...]
    E: tuple[tuple[Entry, ...], ...]
    R: tuple[tuple[Entry, ...], ...]
    Q: tuple[tuple[Entry, ...], ...]

    @property
    def local_names(self) -> frozenset[str]:
        """Every name the kernel declares (checked against the function's arguments)."""
        n = self.n
        names = {"Pf", "Nc", "j"} | {c for c, _ in self.coefficients}
        names |= {f"b{i}_{k}" for i in range(n) for k in range(n)}
        return frozenset(names)

    def c_context(self, module: str, program: Program, config: CConfig) -> dict:
        """The C backend's template context of the function (``SymbolicFunction.c_kernel``)."""
        return kernel_context(module, program, self, config)


def riccati_kernel(
    A: sp.MatrixBase,
    R: sp.MatrixBase,
    Q: sp.MatrixBase,
    *,
    forward: bool = False,
    rewrite: Callable[[Sequence[sp.Expr]], Sequence[sp.Expr]] | None = None,
) -> RiccatiKernel:
    """The kernel structure for ``A`` (Abar), ``R`` and ``Q`` (P-independent matrices).

    ``rewrite`` (optional) maps the list of coefficient expressions to an exactly equal list,
    e.g. a cheaper form for CSE."""
    A, R, Q = sp.Matrix(A), sp.Matrix(R), sp.Matrix(Q)
    n = A.rows
    # the same checks as the symbolic definition's (riccati_program)
    _, A, R, Q = checked_riccati_matrices(sp.eye(n), A, R, Q)
    c, Ap = split_shift(A)
    named: dict[str, sp.Expr] = {}

    def entry(e: sp.Expr, name: str) -> Entry:
        e = sp.sympify(e)
        if e == 0:
            return None
        if e.is_Number:
            return e
        named[name] = e
        return name

    At = [[entry(Ap[i, j], f"a{i}_{j}") for j in range(n)] for i in range(n)]
    Et = []
    for k in range(n):
        row = []
        for j in range(n):
            if k != j:
                row.append(At[k][j])  # the same value as A'(k, j)
            else:
                row.append(entry(Ap[k, k] + 2 * c, f"e{k}_{k}"))
        Et.append(row)
    Rt = [[None] * n for _ in range(n)]
    Qt = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i, n):
            Rt[i][j] = Rt[j][i] = entry(R[i, j], f"r{i}_{j}")
            Qt[i][j] = Qt[j][i] = entry(Q[i, j], f"q{i}_{j}")
    names = list(named)
    exprs = [named[k] for k in names]
    if rewrite is not None and exprs:
        exprs = list(rewrite(exprs))
        if len(exprs) != len(names):
            raise ModelgenError("riccati_kernel: the rewrite changed the number of entries")
    return RiccatiKernel(
        n, forward, tuple(zip(names, exprs, strict=True)),
        *(tuple(tuple(r) for r in t) for t in (At, Et, Rt, Qt)),
    )  # fmt: skip


class _Sum:
    """A sum of terms being printed, with its operation count."""

    def __init__(self) -> None:
        self.text, self.add, self.mul = "", 0, 0

    def term(self, src: str, factor: Entry, sign: int = 1) -> None:
        """Add ``sign * src * factor`` (no product for a unit factor)."""
        if factor == -1:
            factor, sign = 1, -sign
        prod = src if factor == 1 else f"{src}*{factor}"
        self.mul += factor != 1
        if not self.text:
            self.text = prod if sign > 0 else f"-{prod}"
        else:
            self.add += 1
            self.text += f" + {prod}" if sign > 0 else f" - {prod}"


def kernel_c_lines(
    k: RiccatiKernel, p_name: str, out_name: str, real: str, literal: Callable[[sp.Expr], str]
) -> tuple[list[str], OpCount, int]:
    """The P-dependent C statements of the kernel (after the coefficient block), their
    operation count (loop bodies counted once per lane) and the number of reals its local
    arrays take on the stack. ``literal`` prints a number as a real literal of the build."""
    n = k.n
    P, dP = p_name, out_name
    ops = OpCount()

    def idx(i: int, j: int) -> int:
        return packed_index(min(i, j), max(i, j), n)

    def value(e: Entry) -> Entry:
        return e if isinstance(e, str) or e in (1, -1) else literal(e)

    def text_of(e: Entry) -> str:
        return e if isinstance(e, str) else literal(e)

    def count(s: _Sum, times: int = 1) -> str:
        nonlocal ops
        ops += OpCount(add=s.add * times, mul=s.mul * times)
        return s.text

    identity = [col for col in range(n)
                if all(k.R[l][col] == (1 if l == col else None) for l in range(n))]  # fmt: skip
    mixed = [col for col in range(n) if col not in identity]
    # Packed row i holds n - i entries. An odd count gets one extra lane in front, j = i - 1, so
    # that every loop has an even number of lanes: that lane's store lands on the last entry of
    # packed row i - 1, which has the same start, so shares the loop and is stored after it
    # (row i's statement comes first: the dependence runs forward and the loop still
    # vectorises). Row 0 has no row before it: for odd n its diagonal is straight-line code.
    start = [i if (n - i) % 2 == 0 else (i - 1 if i > 0 else 1) for i in range(n)]
    scalar_diagonal = [i for i in range(n) if start[i] > i]
    groups: dict[int, list[int]] = {}
    for i in reversed(range(n)):
        if start[i] < n:
            groups.setdefault(start[i], []).append(i)

    def column(m: int, s: int, lane: str) -> str:
        """P(j, m) for the lane j >= s: packed row m when m <= s (contiguous there), else Pf."""
        return f"{P}[{idx(m, m) - m} + {lane}]" if m <= s else f"Pf[{m * n} + {lane}]"

    lines: list[str] = ["int j;"]
    need = {l for col in mixed for l in range(n) if k.R[l][col] is not None}
    for s, rows in groups.items():
        need |= {m for i in rows for m in range(n) if k.A[m][i] is not None and m > s}
    stack_reals = n * n * (2 if need else 1)
    if need:
        lines.append(f"{real} Pf[{n * n}];  /* rows {sorted(need)} of the full P: "
                     f"Pf[m*{n} + j] = P(m, j) */")  # fmt: skip
        for m in sorted(need):
            lines.append(f"memcpy(Pf + {m * n + m}, {P} + {idx(m, m)}, "
                         f"{n - m}*sizeof({real}));")  # fmt: skip
            lines += [f"Pf[{m * n + j}] = {P}[{idx(j, m)}];" for j in range(m)]
    lines.append(f"{real} Nc[{n * n}];  /* N = P R - A'^T - 2 c I by columns: "
                 f"Nc[k*{n} + j] = N(j, k) */")  # fmt: skip
    for col in identity:  # R e_k = e_k: column k of P R is column k of P
        lines.append(f"memcpy(Nc + {col * n + col}, {P} + {idx(col, col)}, "
                     f"{n - col}*sizeof({real}));")  # fmt: skip
        lines += [f"Nc[{col * n + j}] = {P}[{idx(j, col)}];" for j in range(col)]
    if mixed:
        lines.append(f"for (j = 0; j < {n}; ++j) {{")
        for col in mixed:
            acc = _Sum()
            for l in range(n):
                if k.R[l][col] is not None:
                    acc.term(f"Pf[{l * n} + j]", value(k.R[l][col]))
            lines.append(f"    Nc[{col * n} + j] = {count(acc, n) or literal(sp.S.Zero)};")
        lines.append("}")
    for col in range(n):
        for j in range(n):
            if k.E[col][j] is not None:
                ops += OpCount(add=1)
                lines.append(f"Nc[{col * n + j}] -= {text_of(k.E[col][j])};")

    def entry(i: int, lane: Callable[[int], str], bcast: Callable[[int], str],
              src: Callable[[int], str], times: int) -> str:  # fmt: skip
        """dP(j, i) = sum_k N(j, k) P(k, i) - sum_m P(j, m) A'(m, i) (negated if forward)."""
        sign = -1 if k.forward else 1
        acc = _Sum()
        for m in range(n):  # forward: the corrections first, so that no leading minus is needed
            if k.forward and k.A[m][i] is not None:
                acc.term(src(m), value(k.A[m][i]))
        for kk in range(n):
            acc.term(lane(kk), bcast(kk), sign)
        for m in range(n):
            if not k.forward and k.A[m][i] is not None:
                acc.term(src(m), value(k.A[m][i]), -1)
        return count(acc, times)

    for i in scalar_diagonal:
        text = entry(i, lambda kk, i=i: f"Nc[{kk * n + i}]",
                     lambda kk, i=i: f"{P}[{idx(kk, i)}]",
                     lambda m, i=i: f"{P}[{idx(i, m)}]", 1)  # fmt: skip
        q = k.Q[i][i]  # Q(i, i) joins the straight-line entry (no second pass over it)
        if q is not None:
            ops += OpCount(add=1)
            text += f" {'+' if k.forward else '-'} {text_of(q)}"
        lines.append(f"{dP}[{idx(i, i)}] = {text};")
    for s, rows in sorted(groups.items(), reverse=True):
        early = [i for i in rows if i > s]
        note = (f"; row {early[0]}'s extra lane j = {s} lands on entry ({s}, {n - 1}), which "
                f"row {s} stores after it" if early else "")  # fmt: skip
        lines.append(f"{{  /* packed rows {rows}: entries (i, j), j in [{s}, {n}), "
                     f"formed as (j, i){note} */")  # fmt: skip
        body = []
        for i in rows:
            lines += [f"    const {real} b{i}_{kk} = {P}[{idx(kk, i)}];" for kk in range(n)]
            for lane in ("j", "j + 1"):
                text = entry(i, lambda kk, lane=lane: f"Nc[{kk * n} + {lane}]",
                             lambda kk, i=i: f"b{i}_{kk}",
                             lambda m, s=s, lane=lane: column(m, s, lane),
                             (n - s) // 2)  # fmt: skip
                body.append(f"        {dP}[{idx(i, i) - i} + {lane}] = {text};")
        # two lanes per iteration: the compiler makes one SSE2 operation of each pair and the
        # loop control runs half as often
        lines.append(f"    for (j = {s}; j < {n}; j += 2) {{")
        lines += body
        lines += ["    }", "}"]
    for i in range(n):
        for j in range(i, n):
            if k.Q[i][j] is not None and not (i == j and i in scalar_diagonal):
                ops += OpCount(add=1)
                lines.append(f"{dP}[{idx(i, j)}] {'+=' if k.forward else '-='} "
                             f"{text_of(k.Q[i][j])};")  # fmt: skip
    return lines, ops, stack_reals


def riccati_c_kernel(
    A: sp.MatrixBase,
    R: sp.MatrixBase,
    Q: sp.MatrixBase,
    inputs: Sequence[Argument],
    *,
    forward: bool = False,
) -> RiccatiKernel:
    """The loop-shaped C kernel of a packed Riccati right-hand side, its coefficients in the
    cheapest exact form (:func:`modelgen.codegen.standard.cheapest_form`)."""
    return riccati_kernel(A, R, Q, forward=forward,
                          rewrite=lambda exprs: cheapest_form(exprs, inputs))  # fmt: skip


def with_kernel(
    fn: SymbolicFunction,
    A: sp.MatrixBase,
    R: sp.MatrixBase,
    Q: sp.MatrixBase,
    inputs: Sequence[Argument],
    *,
    forward: bool = False,
) -> SymbolicFunction:
    """``fn`` (a :func:`~modelgen.codegen.standard.riccati_function` of the same A, R, Q,
    inputs and direction) with the kernel as its C body when n >= :data:`KERNEL_MIN_N`."""
    if sp.Matrix(A).rows < KERNEL_MIN_N:
        return fn
    return replace(fn, c_kernel=riccati_c_kernel(A, R, Q, inputs, forward=forward))


def _two_chain_sum(terms: Sequence[str]) -> str:
    """``a + b + c + d`` as ``(a + b) + (c + d)``: two flat halves. C adds left to right and the
    compiler may not reassociate, so a flat sum of the kernel's outputs is a chain of
    len(terms) - 1 dependent additions after the last store (about 140 cycles for 36 entries);
    two independent chains halve that, and, unlike a balanced tree, each term is added straight
    from memory (one instruction, no register to hold it: 11 fewer instructions for 36
    entries)."""
    if len(terms) <= 2:
        return " + ".join(terms)
    half = (len(terms) + 1) // 2
    return f"({' + '.join(terms[:half])}) + ({' + '.join(terms[half:])})"


def kernel_context(module: str, program: Program, kernel: RiccatiKernel,
                    config: CConfig) -> dict:  # fmt: skip
    """A packed Riccati right-hand side as the loop-shaped kernel of
    :mod:`riccati_loops`: the P-independent coefficients as one CSE'd block
    (the usual straight-line program, calls first), then the kernel's statements."""
    fn = program.function
    real = f"{module}_real"
    P, rest = fn.inputs[0], fn.inputs[1:]
    (out,) = fn.outputs
    clash = kernel.local_names & ({a.name for a in fn.inputs} | {out.name, CHECK_SUM})
    if clash:
        raise ModelgenError(f"argument name {sorted(clash)[0]!r} clashes with a kernel local")
    body: list[str] = []
    ops = OpCount()
    n_temps = 0
    used = {P.name}
    if kernel.coefficients:
        coef_fn = SymbolicFunction(
            f"{fn.name}_coefficients", rest,
            (Output("c", sp.Matrix([e for _, e in kernel.coefficients]), Layout.VECTOR),),
        )  # fmt: skip
        coef = build_program(coef_fn, rewrite=False)
        names = {s: f"{a.name}[{k}]" for a in rest for k, s in enumerate(a.flat)}
        names.update({asg.symbol: asg.symbol.name for asg in coef.assignments})
        temps = {asg.symbol.name for asg in coef.assignments}
        clash = temps & kernel.local_names
        if clash:
            raise ModelgenError(f"kernel local {sorted(clash)[0]!r} clashes with a temporary")
        printer = CPrinter(names, precision=config.precision, context=f"function {fn.name!r}")
        body += [f"const {real} {a.symbol.name} = {printer.doprint(a.expr)};"
                 for a in coef.assignments]  # fmt: skip
        body += [f"const {real} {kernel.coefficients[st.index][0]} = {printer.doprint(st.expr)};"
                 for st in coef.stores]  # fmt: skip
        ops, n_temps = coef.op_count, len(coef.assignments)
        used |= {a.name for a in rest if coef.used_inputs.get(a.name)}
    literal = CPrinter({}, precision=config.precision).doprint
    lines, kops, stack_reals = kernel_c_lines(kernel, P.name, out.name, real, literal)
    body += lines
    entries = [f"{out.name}[{k}]" for k in range(out.size)]
    # every generated function with computed entries checks them (status 0: finite outputs),
    # whether or not it divides: the kernel keeps the contract of the function it stands for
    check = config.status_check
    if check:
        first, *more = _wrap(f"{real} {CHECK_SUM} = {_two_chain_sum(entries)};", 88)
        body += [first] + [f"        {line}" for line in more]
    total = ops + kops
    ops_text = (
        f"{total.total} operations: {ops.total} for the P-independent coefficients after CSE "
        f"({n_temps} temporaries), {kops.total} in the loop-shaped P-dependent part "
        f"(bench/riccati_loops.py); {stack_reals} reals of local arrays on the "
        f"stack"
    )
    return function_context(module, fn, body, check, used, total, ops_text, uses_memcpy=True)
