"""Orthogonal decomposition of the reference dynamics (thesis eqs. 3.10-3.12, 4.5-4.6, 4.20).

For an input matrix B (n x m, full column rank) the thesis writes
s = B v + B_perp r with

    B+ = (B^T B)^-1 B^T,      B_perp = I - B B+,       v = B+ s,
    r  = [(B_perp)^T B_perp]^-1 (B_perp)^T s          (as printed, eqs. 3.11 and 4.6).

B_perp is the orthogonal projector onto Im(B)^perp: symmetric, idempotent, of rank n - m, so
(B_perp)^T B_perp = B_perp is singular whenever m >= 1 and the printed inverse does not exist.
What the proofs use is only that B v + B_perp r = s and that S1/S3 (eqs. 3.18, 4.20) project onto
Im(B)^perp. Both hold with the Moore-Penrose pseudo-inverse in place of the inverse:
pinv(B_perp^T B_perp) = B_perp, hence

    r  = B_perp s                                        (any r' with B_perp r' = B_perp s works)
    S_range = B (B^T B)^-1 B^T = B B+                    (S2 of eq. 4.20)
    S_perp  = B_perp pinv(B_perp^T B_perp) B_perp^T = B_perp   (S1 of eq. 3.18, S3 of eq. 4.20)

and, in coordinates, r_c = N^T s with N an orthonormal basis of Im(B)^perp (n x (n - m)),
B_perp = N N^T. Everything here is symbolic (SymPy) so it applies to a blended B(z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from modelgen.errors import ModelgenError

#: Largest condition number of a numeric B^T B accepted. Inverting it loses about log10(cond)
#: of the ~16 digits of a double; past 1e12 (cond(B) > 1e6) B+ would keep fewer than 4 digits.
MAX_GRAM_CONDITION = 1e12


def _gram_inverse(b: sp.Matrix, name: str) -> sp.Matrix:
    """(b^T b)^-1; ModelgenError naming ``name`` if b^T b is (numerically) singular."""
    gram = b.T * b
    det = sp.simplify(gram.det())
    if det == 0:
        raise ModelgenError(
            f"{name}^T {name} is singular ({name} has rank < {b.cols} columns): "
            f"B+ = ({name}^T {name})^-1 {name}^T does not exist"
        )
    if not det.free_symbols:
        cond = np.linalg.cond(np.array(gram.tolist(), dtype=float))
        if cond > MAX_GRAM_CONDITION:
            raise ModelgenError(
                f"{name}^T {name} is numerically singular (condition number {cond:.3g} > "
                f"{MAX_GRAM_CONDITION:g})"
            )
    return gram.inv()


@dataclass(frozen=True)
class OrthogonalDecomposition:
    """B+, B_perp and the projectors of one input matrix (symbolic)."""

    B: sp.ImmutableMatrix
    B_plus: sp.ImmutableMatrix
    B_perp: sp.ImmutableMatrix
    S_range: sp.ImmutableMatrix
    S_perp: sp.ImmutableMatrix

    def feedforward(self, s: sp.MatrixBase) -> sp.ImmutableMatrix:
        """v = B+ s (eq. 3.11), m x 1."""
        return sp.ImmutableMatrix(sp.Matrix(self.B_plus) * sp.Matrix(s))

    def residual(self, s: sp.MatrixBase) -> sp.ImmutableMatrix:
        """r = pinv(B_perp^T B_perp) B_perp^T s = B_perp s (eq. 3.11 with the pseudo-inverse)."""
        return sp.ImmutableMatrix(sp.Matrix(self.B_perp) * sp.Matrix(s))

    def reconstruct(self, s: sp.MatrixBase) -> sp.ImmutableMatrix:
        """B v + B_perp r, which equals s (eq. 3.10)."""
        return sp.ImmutableMatrix(
            sp.Matrix(self.B) * self.feedforward(s) + sp.Matrix(self.B_perp) * self.residual(s)
        )


def orthogonal_decomposition(b: sp.MatrixBase, name: str = "B") -> OrthogonalDecomposition:
    """B+, B_perp = I - B B+, S_range = B B+, S_perp = B_perp (eqs. 3.12, 3.18, 4.20).

    A singular B^T B (B without full column rank) is a ModelgenError naming ``name``.
    """
    bm = sp.Matrix(b)
    if bm.cols == 0:
        raise ModelgenError(f"{name} has no columns: nothing to decompose")
    b_plus = _gram_inverse(bm, name) * bm.T
    b_plus = b_plus.applyfunc(sp.simplify)
    s_range = (bm * b_plus).applyfunc(sp.simplify)
    b_perp = (sp.eye(bm.rows) - s_range).applyfunc(sp.simplify)
    return OrthogonalDecomposition(
        B=sp.ImmutableMatrix(bm),
        B_plus=sp.ImmutableMatrix(b_plus),
        B_perp=sp.ImmutableMatrix(b_perp),
        S_range=sp.ImmutableMatrix(s_range),
        S_perp=sp.ImmutableMatrix(b_perp),
    )


def complement_basis(b: np.ndarray | sp.MatrixBase) -> np.ndarray:
    """An orthonormal basis N (n x (n - rank B)) of Im(B)^perp, so that B_perp = N N^T."""
    from scipy.linalg import null_space

    a = np.array(sp.Matrix(b).tolist() if isinstance(b, sp.MatrixBase) else b, dtype=float)
    return null_space(a.T)


def printed_residual_gram(b: sp.MatrixBase) -> sp.ImmutableMatrix:
    """(B_perp)^T B_perp as printed in eqs. 3.11/4.6 (singular: its inverse does not exist)."""
    dec = orthogonal_decomposition(b)
    return sp.ImmutableMatrix(sp.Matrix(dec.B_perp).T * sp.Matrix(dec.B_perp))
