"""Rule bases: product grids, rule -> local-model mappings, product inference."""

import itertools

import numpy as np
import pytest

from modelgen.analysis.fuzzy.membership import triangular
from modelgen.analysis.fuzzy.partition import Partition, nzp_partition
from modelgen.analysis.fuzzy.rules import product_rule_base
from modelgen.errors import ModelgenError


def test_premise_values_where_no_rule_fires_are_an_error_naming_them():
    # two sets that cover [-1, 1] but are both 0 beyond 1.5
    part = Partition("q", ("A", "B"), (triangular(-1.5, -1, 1), triangular(-1, 1, 1.5)), -1, 1)
    rb = product_rule_base([part], [0, 1], ["a", "b"])
    np.testing.assert_allclose(rb.alpha({"q": np.array([-1.0, 0.0, 1.0])}).sum(axis=0), 1.0)
    with pytest.raises(ModelgenError, match="no rule fires at q=2"):
        rb.alpha({"q": np.array([0.0, 2.0])})


def test_a_rule_without_local_model_is_an_error_naming_it():
    parts = [nzp_partition("q", -1, 1), nzp_partition("w", -1, 1)]
    mapping = {rule: 0 for rule in itertools.product("NZP", repeat=2)}
    del mapping[("Z", "P")]
    with pytest.raises(ModelgenError, match="R6 \\(q is Z and w is P\\)"):
        product_rule_base(parts, mapping, ["one"])
    with pytest.raises(ModelgenError, match="R9"):
        product_rule_base(parts, [0] * 8, ["one"])
    with pytest.raises(ModelgenError, match="local model 3"):
        product_rule_base(parts, [3] * 9, ["one", "two"])
