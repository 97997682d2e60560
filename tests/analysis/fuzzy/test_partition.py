"""Partitions: N/Z/P and POS1/POS2 sets, the cover and sum-to-one checks."""

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.fuzzy.membership import gaussian, triangular
from modelgen.analysis.fuzzy.partition import Partition, nzp_partition, two_set_partition
from modelgen.errors import ModelgenError

Z = sp.Symbol("z", real=True)
RNG = np.random.default_rng(12345)


@pytest.mark.parametrize("shape", ["triangular", "trapezoidal"])
def test_nzp_partitions_sum_to_one(shape):
    part = nzp_partition("w", -4, 5, shape=shape, core=1.0 if shape == "trapezoidal" else 0.0)
    z = RNG.uniform(-10, 10, 2000)  # also beyond the range: shoulders saturate
    np.testing.assert_allclose(part.evaluate(z).sum(axis=0), 1.0, atol=1e-12)
    total = sp.lambdify(Z, sp.Add(*part.exprs(Z)), "numpy")
    np.testing.assert_allclose(total(z), 1.0, atol=1e-12)
    assert part.labels == ("N", "Z", "P")


@pytest.mark.parametrize("shape", ["sigmoid", "trapezoidal"])
def test_pos1_pos2_partitions_are_complementary(shape):
    part = two_set_partition("x1", 0.0, 2.0, shape=shape)
    z = RNG.uniform(0, 2, 1000)
    mu = part.evaluate(z)
    np.testing.assert_allclose(mu.sum(axis=0), 1.0, atol=1e-12)
    assert mu[0, z.argmin()] > 0.5 > mu[0, z.argmax()]  # POS1 is the low end
    assert part.labels == ("POS1", "POS2")


def test_partition_checks_cover_and_sum_naming_the_variable():
    with pytest.raises(ModelgenError, match="'q'.*cover"):
        Partition("q", ("A", "B"), (triangular(-1, 0, 1), triangular(2, 3, 4)), -1, 4)
    with pytest.raises(ModelgenError, match="'q'.*sum"):
        Partition("q", ("A", "B"), (gaussian(-1, 1), gaussian(1, 1)), -2, 2)
    # a covering Gaussian family is fine once normalised
    part = Partition("q", ("A", "B"), (gaussian(-1, 1), gaussian(1, 1)), -2, 2, normalize=True)
    np.testing.assert_allclose(part.evaluate(np.linspace(-2, 2, 9)).sum(axis=0), 1.0)


def test_modal_values_are_plateau_midpoints_or_the_end_a_sigmoid_rises_to():
    nzp = nzp_partition("w", -4, 4, shape="trapezoidal", core=1.0)
    assert [nzp.modal_value(lab) for lab in nzp.labels] == pytest.approx([-4.0, 0.0, 4.0])
    pos = two_set_partition("x", 0.0, 2.0, shape="sigmoid")
    assert [pos.modal_value(lab) for lab in pos.labels] == [0.0, 2.0]
    with pytest.raises(ModelgenError, match="no set 'M'"):
        nzp.modal_value("M")
