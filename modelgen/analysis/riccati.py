"""Symmetric Riccati differential-equation right-hand sides in packed upper-triangle storage.

For square sympy matrices ``A`` (the shifted system matrix Abar), ``R`` and ``Q`` (symmetric),
and a symmetric unknown ``P``, the backward (control) Riccati differential equation used by the
thesis' tracking controllers (chapter 3, the RDE of Theorem 2) reads

    dP/dt = P R P - P A - A^T P - Q,

and its sign-flipped forward form (observer / filter direction, chapter 4) reads

    dP/dt = P A + A^T P - P R P + Q.

Both right-hand sides are symmetric whenever P, R and Q are, so only the upper triangle is
computed and stored, row by row ("packed upper triangle"): for an n x n matrix the element (i, j)
with i <= j lives at index ``packed_index(i, j, n) = i*n - i*(i-1)/2 + (j - i)``.

How the packed entries are formed (fewer operations, the same mathematics). Write the shifted
matrix as ``A = A' + c I`` where ``c`` collects the terms common to every diagonal entry (the
issue's ``Abar = A(x, u) + 0.25 I`` gives ``c = 1/4``; ``c = 0`` when there is none). Then

    P R P - P A - A^T P = N P - P A',    N = P R - A'^T - 2 c I,

because ``N P = P R P - A'^T P - 2 c P`` and ``P A = P A' + c P``. Every packed entry is one
inner product of a row of N with a column of P (n multiplications) minus the part of
``(P A')`` it needs; since the result is symmetric, entry (i, j) may equally be formed as
(j, i), and each entry uses whichever of the columns i, j of ``A'`` has fewer nonzeros (for a
vehicle, ``A'`` has zero columns for the positions). ``N`` is shared by all entries of its row
and structural zeros of ``A'`` and ``R`` never become operations. :func:`riccati_program`
returns this as named intermediates (N, the nonzero entries of ``A'`` and ``R``) and packed
entries in them; :func:`riccati_rhs` returns the same entries with the intermediates
substituted (plain expressions).

This module is pure mathematics: it imports only sympy and the error type.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import sympy as sp

from modelgen.errors import ModelgenError

__all__ = [
    "packed_size",
    "packed_index",
    "pack",
    "unpack",
    "symmetric_symbols",
    "riccati_rhs",
    "riccati_rhs_matrix",
    "riccati_program",
    "RiccatiProgram",
    "split_shift",
    "checked_riccati_matrices",
]


def packed_size(n: int) -> int:
    """Number of entries in the packed upper triangle of an n x n matrix: n (n + 1) / 2."""
    if n < 0:
        raise ModelgenError(f"matrix size must be non-negative, got {n}")
    return n * (n + 1) // 2


def packed_index(i: int, j: int, n: int) -> int:
    """Index of element (i, j) of a symmetric n x n matrix in row-wise packed upper storage.

    ``(i, j)`` and ``(j, i)`` share an index.
    """
    if i > j:
        i, j = j, i
    if not (0 <= i < n and 0 <= j < n):
        raise ModelgenError(f"index ({i}, {j}) is outside a {n} x {n} matrix")
    return i * n - i * (i - 1) // 2 + (j - i)


def pack(M: sp.MatrixBase) -> sp.ImmutableMatrix:
    """The upper triangle of square ``M``, row by row, as a column (symmetry is not checked)."""
    M = sp.Matrix(M)
    if M.rows != M.cols:
        raise ModelgenError(f"pack needs a square matrix, got shape {M.shape}")
    n = M.rows
    return sp.ImmutableMatrix([M[i, j] for i in range(n) for j in range(i, n)])


def unpack(v, n: int) -> sp.ImmutableMatrix:
    """The symmetric n x n matrix whose packed upper triangle is ``v`` (a sequence or column)."""
    entries = list(v)
    if len(entries) != packed_size(n):
        raise ModelgenError(
            f"a packed {n} x {n} symmetric matrix has {packed_size(n)} entries, got {len(entries)}"
        )
    return sp.ImmutableMatrix(n, n, lambda i, j: entries[packed_index(i, j, n)])


def symmetric_symbols(name: str, n: int, **assumptions) -> sp.ImmutableMatrix:
    """A symmetric n x n matrix of real symbols ``{name}_{i}_{j}`` (i <= j), shared across the
    diagonal, e.g. ``P_0_1`` for both (0, 1) and (1, 0)."""
    assumptions.setdefault("real", True)
    syms = [sp.Symbol(f"{name}_{i}_{j}", **assumptions) for i in range(n) for j in range(i, n)]
    return unpack(syms, n)


def _check_square(label: str, M: sp.MatrixBase, n: int) -> sp.Matrix:
    M = sp.Matrix(M)
    if M.shape != (n, n):
        raise ModelgenError(f"Riccati matrix {label} has shape {M.shape}, expected ({n}, {n})")
    return M


def riccati_rhs_matrix(P, A, R, Q, *, forward: bool = False) -> sp.ImmutableMatrix:
    """The full (dense, symmetric) Riccati right-hand side; see :func:`riccati_rhs`."""
    n = sp.Matrix(P).rows
    return unpack(riccati_rhs(P, A, R, Q, forward=forward), n)


def riccati_rhs(P, A, R, Q, *, forward: bool = False) -> sp.ImmutableMatrix:
    """The packed upper triangle of the symmetric Riccati right-hand side.

    Backward (default): ``P R P - P A - A^T P - Q``; ``forward=True``:
    ``P A + A^T P - P R P + Q`` (exactly the negation). ``P``, ``R``, ``Q`` must be symmetric
    n x n matrices (checked: an unsymmetric one is a ModelgenError naming it and the entry).
    ``A`` is any n x n matrix. Entries that are structurally zero stay exact zeros. The
    entries are formed as described in the module docstring (``N P - P A'``), with the
    intermediates of :func:`riccati_program` substituted back.
    """
    prog = riccati_program(P, A, R, Q, forward=forward, symbols=_placeholders())
    subs: dict[sp.Symbol, sp.Expr] = {}
    for s, e in prog.intermediates:
        subs[s] = e.xreplace(subs)
    return sp.ImmutableMatrix([e.xreplace(subs) for e in prog.packed])


@dataclass(frozen=True)
class RiccatiProgram:
    """The Riccati right-hand side as ordered ``intermediates`` ``(symbol, expr)`` (each may use
    the inputs and earlier intermediates) and the ``packed`` upper triangle in terms of them.

    ``shift`` is the ``c`` of ``A = A' + c I`` that was folded into N (0 when none)."""

    intermediates: tuple[tuple[sp.Symbol, sp.Expr], ...]
    packed: sp.ImmutableMatrix
    shift: sp.Expr


def split_shift(A) -> tuple[sp.Expr, sp.Matrix]:
    """``(c, A')`` with ``A = A' + c I`` exactly, where ``c`` is the sum of the additive terms
    common to every diagonal entry of square ``A`` (``0`` when there are none).

    ``A(x, u) + 1/4 I`` gives ``c = 1/4`` (the numeric part of each diagonal entry, when all
    are equal), ``A + alpha/2 I`` gives ``c = alpha/2``.
    """
    A = sp.Matrix(A)
    n = A.rows
    if n == 0:
        return sp.Integer(0), A
    diag = [A[i, i] for i in range(n)]
    consts = [d.as_coeff_Add()[0] for d in diag]
    c = consts[0] if all(x == consts[0] for x in consts) else sp.Integer(0)
    rest = [d - c for d in diag]
    common = set(sp.Add.make_args(rest[0]))
    for d in rest[1:]:
        common &= set(sp.Add.make_args(d))
    common.discard(sp.Integer(0))
    c = c + sp.Add(*sorted(common, key=sp.default_sort_key))
    if c == 0:
        return sp.Integer(0), A
    return c, A - c * sp.eye(n)


def riccati_program(
    P,
    A,
    R,
    Q,
    *,
    forward: bool = False,
    symbols: Iterator[sp.Symbol],
    rewrite: Callable[[Sequence[sp.Expr]], Sequence[sp.Expr]] | None = None,
) -> RiccatiProgram:
    """The packed Riccati right-hand side of :func:`riccati_rhs` as a program.

    ``symbols`` yields fresh symbols for the intermediates (the caller chooses their names, e.g.
    a code generator's reserved prefix). Intermediates, in order: the nonzero, non-atomic
    entries of ``A'`` and of the upper triangle of ``R`` (after ``rewrite``, an optional exact
    rewrite applied to that list, e.g. to pick a cheaper form), then the non-atomic entries of
    ``N = P R - A'^T - 2 c I``. ``packed[k]`` for (i, j), i <= j, is
    ``sum_k N[a, k] P[k, b] - sum_k P[a, k] A'[k, b] - Q[i, j]`` with ``(a, b)`` either
    ``(i, j)`` or ``(j, i)``, whichever uses the column of ``A'`` with fewer nonzeros (negated
    for ``forward=True``). Shapes and symmetry are checked as in :func:`riccati_rhs`.
    """
    P, A, R, Q = checked_riccati_matrices(P, A, R, Q)
    n = P.rows
    c, Ap = split_shift(A)
    R = sp.Matrix(R)
    # The nonzero, non-atomic entries of A' and R become intermediates (named, shared).
    slots = [("A", i, j) for i in range(n) for j in range(n) if not Ap[i, j].is_Atom]
    slots += [("R", i, j) for i in range(n) for j in range(i, n) if not R[i, j].is_Atom]
    exprs = [(Ap if t == "A" else R)[i, j] for t, i, j in slots]
    if rewrite is not None and exprs:
        exprs = list(rewrite(exprs))
        if len(exprs) != len(slots):
            raise ModelgenError("riccati_program: the rewrite changed the number of entries")
    inter: list[tuple[sp.Symbol, sp.Expr]] = []
    An, Rn = sp.Matrix(Ap), sp.Matrix(R)
    for (t, i, j), e in zip(slots, exprs, strict=True):
        if e.is_Atom:
            value = e
        else:
            value = next(symbols)
            inter.append((value, e))
        if t == "A":
            An[i, j] = value
        else:
            Rn[i, j] = Rn[j, i] = value
    # N = P R - A'^T - 2 c I, row by row; atomic entries (often just P[i, k]) stay inline.
    N = sp.zeros(n, n)
    for i in range(n):
        for k in range(n):
            e = sp.Add(*[P[i, m] * Rn[m, k] for m in range(n)]) - An[k, i]
            if i == k:
                e = e - 2 * c
            if e.is_Atom:
                N[i, k] = e
            else:
                N[i, k] = next(symbols)
                inter.append((N[i, k], e))
    # Column cost of (P A')[., b]: a unit entry costs an addition, another nonzero a product too.
    cost = [sum(1 if Ap[k, b] in (1, -1) else 2 for k in range(n) if Ap[k, b] != 0)
            for b in range(n)]  # fmt: skip
    sign = -1 if forward else 1
    out = []
    for i in range(n):
        for j in range(i, n):
            a, b = (i, j) if cost[j] <= cost[i] else (j, i)
            entry = (
                sp.Add(*[N[a, k] * P[k, b] for k in range(n)])
                - sp.Add(*[P[a, k] * An[k, b] for k in range(n)])
                - Q[i, j]
            )
            out.append(sign * entry)
    return RiccatiProgram(tuple(inter), sp.ImmutableMatrix(out), c)


def _placeholders() -> Iterator[sp.Symbol]:
    # Dummy symbols cannot collide with any user symbol; they are substituted away.
    while True:
        yield sp.Dummy("ric", real=True)


def checked_riccati_matrices(P, A, R, Q) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix, sp.Matrix]:
    """P, A, R, Q as matrices, after checking that they are n x n and P, R, Q symmetric."""
    P = sp.Matrix(P)
    if P.rows != P.cols:
        raise ModelgenError(f"Riccati matrix P has shape {P.shape}, expected a square matrix")
    n = P.rows
    A = _check_square("A", A, n)
    R = _check_square("R", R, n)
    Q = _check_square("Q", Q, n)
    for label, M in (("P", P), ("R", R), ("Q", Q)):
        for i in range(n):
            for j in range(i + 1, n):
                if sp.expand(M[i, j] - M[j, i]) != 0:
                    raise ModelgenError(
                        f"Riccati matrix {label} is not symmetric: entry ({i}, {j}) differs "
                        f"from ({j}, {i})"
                    )
    return P, A, R, Q
