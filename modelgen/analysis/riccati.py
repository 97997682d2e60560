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

This module is pure mathematics: it imports only sympy and the error type.
"""

from __future__ import annotations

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
    n x n matrices (P and R are used as given; only entries (i, j) with i <= j are formed, so an
    unsymmetric R or Q would silently be symmetrised from its upper triangle: they are checked).
    ``A`` is any n x n matrix. Entries that are structurally zero stay exact zeros.
    """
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
    PR = P * R  # n^3 products, shared by every entry of P R P
    PA = P * A
    sign = -1 if forward else 1
    out = []
    for i in range(n):
        for j in range(i, n):
            prp = sum((PR[i, k] * P[k, j] for k in range(n)), sp.Integer(0))
            # (P A)[i, j] + (A^T P)[i, j] = (P A)[i, j] + (P A)[j, i] for symmetric P.
            entry = prp - PA[i, j] - PA[j, i] - Q[i, j]
            out.append(sign * entry)
    return sp.ImmutableMatrix(out)
