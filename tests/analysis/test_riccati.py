"""The packed symmetric Riccati right-hand sides (backward and forward forms)."""

from __future__ import annotations

import pytest
import sympy as sp

from modelgen.analysis.riccati import (
    pack,
    packed_index,
    packed_size,
    riccati_rhs,
    riccati_rhs_matrix,
    symmetric_symbols,
    unpack,
)
from modelgen.errors import ModelgenError


def test_packed_storage_is_the_upper_triangle_row_by_row():
    assert [packed_size(n) for n in range(5)] == [0, 1, 3, 6, 10]
    order = [(i, j) for i in range(4) for j in range(i, 4)]
    assert [packed_index(i, j, 4) for i, j in order] == list(range(10))
    assert packed_index(3, 1, 4) == packed_index(1, 3, 4)
    M = sp.Matrix(3, 3, lambda i, j: 10 * min(i, j) + max(i, j))
    assert list(pack(M)) == [0, 1, 2, 11, 12, 22]
    assert unpack(pack(M), 3) == M
    with pytest.raises(ModelgenError, match="6 entries"):
        unpack([1, 2, 3], 3)


def test_symmetric_symbols_share_the_off_diagonal():
    P = symmetric_symbols("P", 3)
    assert P == P.T and P[0, 2].name == "P_0_2" and len(P.free_symbols) == 6


def test_backward_form_equals_the_dense_formula_and_forward_is_its_negation():
    n = 3
    P = symmetric_symbols("P", n)
    A = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"a{i}{j}", real=True))
    B = sp.Matrix(n, 2, lambda i, j: sp.Symbol(f"b{i}{j}", real=True))
    R = B * B.T + sp.eye(n)
    Q = sp.diag(1, 2, 3) / 10
    dense = P * R * P - P * A - A.T * P - Q
    packed = riccati_rhs(P, A, R, Q)
    assert packed.shape == (6, 1)
    assert all(sp.expand(packed[k] - pack(dense)[k]) == 0 for k in range(6))
    forward = riccati_rhs(P, A, R, Q, forward=True)
    assert all(sp.expand(forward[k] + packed[k]) == 0 for k in range(6))
    full = riccati_rhs_matrix(P, A, R, Q)
    assert full == full.T


def test_structural_zeros_stay_exact_zeros():
    P = sp.diag(*sp.symbols("p0:3", real=True))
    A = sp.diag(*sp.symbols("a0:3", real=True))
    out = riccati_rhs(P, A, sp.eye(3), sp.zeros(3))
    assert [out[packed_index(0, 1, 3)], out[packed_index(0, 2, 3)]] == [0, 0]


def test_bad_shapes_and_asymmetry_are_named():
    P = symmetric_symbols("P", 2)
    with pytest.raises(ModelgenError, match="matrix A has shape"):
        riccati_rhs(P, sp.eye(3), sp.eye(2), sp.eye(2))
    with pytest.raises(ModelgenError, match="R is not symmetric"):
        riccati_rhs(P, sp.eye(2), sp.Matrix([[1, 2], [0, 1]]), sp.eye(2))
