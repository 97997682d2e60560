"""The packed symmetric Riccati right-hand sides (backward and forward forms)."""

from __future__ import annotations

import pytest
import sympy as sp

from modelgen.analysis.riccati import (
    pack,
    packed_index,
    packed_size,
    riccati_program,
    riccati_rhs,
    riccati_rhs_matrix,
    split_shift,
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


def _dense_numeric(P, A, R, Q, values):
    """The dense formula P R P - P A - A^T P - Q evaluated with numbers (no structure used)."""
    import numpy as np

    num = [np.array(sp.Matrix(M).xreplace(values).evalf(30), dtype=float) for M in (P, A, R, Q)]
    Pn, An, Rn, Qn = num
    return Pn @ Rn @ Pn - Pn @ An - An.T @ Pn - Qn


@pytest.mark.parametrize("forward", [False, True])
def test_shifted_sparse_system_equals_the_dense_formula_at_random_points(forward):
    """A vehicle-like A (identity block, zero position columns) shifted by 1/4 I and by a
    symbolic alpha/2 I, R = B B^T + I: the packed entries equal the dense formula to 1e-12."""
    import numpy as np

    n = 4
    rng = np.random.default_rng(3)
    P = symmetric_symbols("P", n)
    s = sp.symbols("s0:6", real=True)
    alpha = sp.Symbol("alpha", real=True)
    A = sp.Matrix([[0, 0, 1, 0], [0, 0, 0, 1], [0, s[0], s[1], sp.sin(s[2])],
                   [0, s[3] * s[4], 0, s[5] ** 2]])  # fmt: skip
    B = sp.Matrix([[0, 0], [0, 0], [sp.cos(s[2]), 0], [s[1], s[4]]])
    R = B * B.T + sp.eye(n)
    Q = sp.diag(1, 2, 3, 4) / 10
    for shift in (sp.Rational(1, 4), alpha / 2):
        Abar = A + shift * sp.eye(n)
        packed = riccati_rhs(P, Abar, R, Q, forward=forward)
        for _ in range(3):
            vals = {x: sp.Float(rng.uniform(-1.5, 1.5)) for x in (*s, alpha)}
            Pm = rng.normal(size=(n, n))
            Pm = Pm @ Pm.T
            vals.update({P[i, j]: sp.Float(Pm[i, j]) for i in range(n) for j in range(i, n)})
            want = _dense_numeric(P, Abar, R, Q, vals) * (-1 if forward else 1)
            got = np.array([float(e.xreplace(vals).evalf(30)) for e in packed])
            ref = np.array([want[i, j] for i in range(n) for j in range(i, n)])
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_split_shift_takes_the_common_diagonal_terms():
    alpha, a, b = sp.symbols("alpha a b", real=True)
    c, rest = split_shift(sp.Matrix([[a + sp.Rational(1, 4), 1], [b, sp.Rational(1, 4)]]))
    assert c == sp.Rational(1, 4) and rest == sp.Matrix([[a, 1], [b, 0]])
    c, rest = split_shift(sp.Matrix([[a + alpha / 2, 0], [0, alpha / 2 + 1]]))
    assert c == alpha / 2 and rest == sp.Matrix([[a, 0], [0, 1]])
    assert split_shift(sp.Matrix([[a, 0], [0, b]]))[0] == 0
    assert split_shift(sp.Matrix([[1, 0], [0, 2]]))[0] == 0


def test_program_form_is_exactly_the_formula_and_uses_the_cheaper_column():
    """riccati_program's intermediates substituted back equal the dense formula symbolically;
    N holds the shift, and entries next to a zero column of A' need no product with A'."""
    n = 3
    P = symmetric_symbols("P", n)
    a = sp.symbols("a0:4", real=True)
    A = sp.Matrix([[0, 1, 0], [0, a[0], a[1]], [0, a[2], a[3]]]) + sp.eye(n) / 4
    R = sp.Matrix([[1, 0, 0], [0, 2 + a[0] ** 2, a[1]], [0, a[1], 3]])
    Q = sp.eye(n) / 10
    names = sp.numbered_symbols("ric", real=True)
    prog = riccati_program(P, A, R, Q, symbols=names)
    assert prog.shift == sp.Rational(1, 4)
    subs: dict = {}
    for s_, e in prog.intermediates:
        subs[s_] = e.xreplace(subs)
    dense = pack(P * R * P - P * A - A.T * P - Q)
    assert all(sp.expand(prog.packed[k].xreplace(subs) - dense[k]) == 0 for k in range(6))
    # (0, 2) is formed as (2, 0): column 0 of A' is zero, so no A' entry appears in it.
    a_syms = {s_ for s_, e in prog.intermediates if e.free_symbols <= set(a)}
    assert not (prog.packed[packed_index(0, 2, n)].free_symbols & a_syms)
    assert not (prog.packed[packed_index(0, 2, n)].free_symbols & set(a))
