"""modelgen.analysis.takagi_sugeno re-exports the fuzzy package: every name it had still works.

The tests of the code itself are under tests/analysis/fuzzy/, one file per module.
"""

import pytest

import modelgen.analysis.fuzzy as fuzzy
from modelgen.analysis import takagi_sugeno

#: The public names of takagi_sugeno.py before it became a package (its own definitions).
OLD_PUBLIC_NAMES = (
    "ArrayLike", "ErrorBound", "MembershipFunction", "PARTITION_CHECK_POINTS",
    "PARTITION_SUM_TOLERANCE", "PARTITION_TOLERANCE", "Partition", "Region", "Rule", "RuleBase",
    "SectorTSModel", "THESIS_3_5_MAPPING", "THESIS_3_5_OPERATING_POINTS", "THESIS_4_5_MAPPING",
    "THESIS_4_5_OPERATING_POINTS", "THESIS_PREMISE_RANGE", "TSErrorBounds", "TSModel",
    "assign_rules_by_jacobian_fit", "bell", "default_state_matrix", "error_bound", "gaussian",
    "jacobian_ts_model", "nzp_partition", "product_rule_base", "sector_nonlinearity_model",
    "sigmoid", "thesis_3_5_fuzzy_model", "thesis_4_5_fuzzy_model", "thesis_partitions",
    "trapezoidal", "triangular", "ts_error_bounds", "two_set_partition",
)  # fmt: skip


@pytest.mark.parametrize("name", OLD_PUBLIC_NAMES)
def test_every_old_public_name_is_the_fuzzy_packages_object(name):
    assert name in takagi_sugeno.__all__
    assert getattr(takagi_sugeno, name) is getattr(fuzzy, name)


def test_the_re_export_is_the_whole_package_and_nothing_else():
    assert set(takagi_sugeno.__all__) == set(fuzzy.__all__)
    assert set(OLD_PUBLIC_NAMES) <= set(fuzzy.__all__)


def test_the_private_box_helpers_are_still_reachable():
    from modelgen.analysis.fuzzy.box import box_extrema, check_region
    from modelgen.analysis.fuzzy.sector import _vanishes_on_box

    assert takagi_sugeno._check_region is check_region
    assert takagi_sugeno._box_extrema is box_extrema
    assert takagi_sugeno._vanishes_on_box is _vanishes_on_box


def test_old_style_membership_construction_and_the_cached_thesis_models():
    mf = takagi_sugeno.MembershipFunction("trapezoidal", (0, 1, 2, 3))
    assert mf == fuzzy.trapezoidal(0, 1, 2, 3) and mf.kind == "trapezoidal"
    assert takagi_sugeno.thesis_3_5_fuzzy_model() is fuzzy.thesis_3_5_fuzzy_model()
