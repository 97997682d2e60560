"""Orthogonal decomposition (eqs. 3.10-3.12, 4.5-4.6): B+, B_perp, v, r and the projectors."""

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.decomposition import (
    complement_basis,
    orthogonal_decomposition,
    printed_residual_gram,
)
from modelgen.analysis.takagi_sugeno import thesis_3_5_fuzzy_model
from modelgen.errors import ModelgenError

B = sp.Matrix([[1, 0], [0, 0], [0, 1]])  # eq. 2.2
p, q, w = sp.symbols("p_ref q_ref w_ref", real=True)
S = sp.Matrix([2 + q * w, -p * w, 2])  # s(x_ref), section 3.5


def test_pseudo_inverse_and_complement_of_the_auv_input_matrix():
    dec = orthogonal_decomposition(B)
    assert dec.B_plus == sp.Matrix([[1, 0, 0], [0, 0, 1]])
    assert dec.B_perp == sp.diag(0, 1, 0)
    assert dec.S_range == sp.diag(1, 0, 1)
    assert dec.S_perp == dec.B_perp


def test_reference_dynamics_split_into_feedforward_and_residual():
    dec = orthogonal_decomposition(B)
    assert dec.feedforward(S) == sp.Matrix([2 + q * w, 2])
    assert dec.residual(S) == sp.Matrix([0, -p * w, 0])
    assert sp.simplify(dec.reconstruct(S) - S) == sp.zeros(3, 1)


@pytest.mark.parametrize("seed", range(5))
def test_projector_identities_for_random_input_matrices(seed):
    rng = np.random.default_rng(seed)
    b = sp.Matrix(rng.normal(size=(5, 2)).round(3))
    dec = orthogonal_decomposition(b)
    bp = np.array(dec.B_perp, dtype=float)
    sr = np.array(dec.S_range, dtype=float)
    np.testing.assert_allclose(bp @ bp, bp, atol=1e-12)  # idempotent
    np.testing.assert_allclose(bp, bp.T, atol=1e-12)  # symmetric
    np.testing.assert_allclose(bp @ np.array(b, dtype=float), 0, atol=1e-12)
    np.testing.assert_allclose(sr + bp, np.eye(5), atol=1e-12)
    n = complement_basis(b)
    assert n.shape == (5, 3)
    np.testing.assert_allclose(n.T @ n, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(n @ n.T, bp, atol=1e-12)
    s = sp.Matrix(rng.normal(size=(5, 1)))
    np.testing.assert_allclose(np.array(dec.reconstruct(s) - s, dtype=float), 0, atol=1e-12)


def test_printed_inverse_of_bperp_gram_does_not_exist():
    gram = printed_residual_gram(B)
    assert gram.rank() == 1 and gram.det() == 0  # so [(B_perp)^T B_perp]^-1 is undefined
    # the Moore-Penrose pseudo-inverse of that Gram matrix is B_perp itself
    assert gram.pinv() == orthogonal_decomposition(B).B_perp


def test_singular_b_transpose_b_is_an_error_naming_the_matrix():
    with pytest.raises(ModelgenError, match="T\\^T T is singular"):
        orthogonal_decomposition(sp.Matrix([[1, 2], [0, 0], [0, 0]]), name="T")
    z = sp.Symbol("z", real=True)
    with pytest.raises(ModelgenError, match="singular"):
        orthogonal_decomposition(sp.Matrix([[z, z], [1, 1]]))
    # columns independent on paper, but B^T B has condition number ~4e14
    with pytest.raises(ModelgenError, match="numerically singular"):
        orthogonal_decomposition(sp.Matrix([[1, 1], [0, 1e-7], [0, 0]]))


def test_decomposition_is_symbolic_in_a_state_dependent_b():
    # the thesis' blended B(z) is the constant B (every B^i = B), so its B_perp is constant too
    dec = orthogonal_decomposition(thesis_3_5_fuzzy_model().B)
    assert dec.B_perp == sp.diag(0, 1, 0)
    # a genuinely state-dependent B(z): B+ = (1 + z^2)^-1 [1, z], B_perp = I - B B+
    zz = sp.Symbol("zz", real=True)
    dec2 = orthogonal_decomposition(sp.Matrix([[1], [zz]]))
    assert sp.simplify(dec2.B_plus - sp.Matrix([[1, zz]]) / (1 + zz**2)) == sp.zeros(1, 2)
    expected_perp = sp.Matrix([[zz**2, -zz], [-zz, 1]]) / (1 + zz**2)
    assert sp.simplify(dec2.B_perp - expected_perp) == sp.zeros(2, 2)
