"""The analysis layer: pure functions of a Model.

* :mod:`~modelgen.analysis.linearize` -- Jacobians and local models at operating points
* :mod:`~modelgen.analysis.fuzzy` -- memberships, partitions, rule bases, T-S models,
  sector-nonlinearity models, modelling-error bounds, the thesis' section 3.5 / 4.5 models
  (:mod:`~modelgen.analysis.takagi_sugeno` re-exports it for older imports)
* :mod:`~modelgen.analysis.observability` -- Kalman rank tests, Lie-derivative observability
* :mod:`~modelgen.analysis.decomposition` -- orthogonal decomposition B+, B_perp, projectors
"""

from modelgen.analysis.decomposition import (
    OrthogonalDecomposition,
    complement_basis,
    orthogonal_decomposition,
)
from modelgen.analysis.fuzzy import (
    ErrorBound,
    MembershipFunction,
    Partition,
    RuleBase,
    SectorTSModel,
    TSErrorBounds,
    TSModel,
    assign_rules_by_jacobian_fit,
    bell,
    error_bound,
    gaussian,
    jacobian_ts_model,
    nzp_partition,
    product_rule_base,
    sector_nonlinearity_model,
    sigmoid,
    thesis_3_5_fuzzy_model,
    thesis_4_5_fuzzy_model,
    trapezoidal,
    triangular,
    ts_error_bounds,
    two_set_partition,
)
from modelgen.analysis.linearize import (
    Jacobians,
    LocalModel,
    jacobians,
    linearize,
    operating_point,
    parse_assignments,
    resolve_parameter_values,
)
from modelgen.analysis.observability import (
    ObservabilityReport,
    RankTest,
    controllability_test,
    numeric_rank,
    observability,
    observability_matrix,
    observability_test,
    singular_set,
    ts_rank_tests,
)

# fmt: off
__all__ = [
    "ErrorBound", "Jacobians", "LocalModel", "MembershipFunction", "ObservabilityReport",
    "OrthogonalDecomposition", "Partition", "RankTest", "RuleBase", "SectorTSModel",
    "TSErrorBounds", "TSModel", "assign_rules_by_jacobian_fit", "bell", "complement_basis",
    "controllability_test", "error_bound", "gaussian", "jacobian_ts_model", "jacobians",
    "linearize", "numeric_rank", "nzp_partition", "observability", "observability_matrix",
    "observability_test", "operating_point", "orthogonal_decomposition", "parse_assignments",
    "product_rule_base", "resolve_parameter_values", "sector_nonlinearity_model", "sigmoid",
    "singular_set", "thesis_3_5_fuzzy_model", "thesis_4_5_fuzzy_model", "trapezoidal",
    "triangular", "ts_error_bounds", "ts_rank_tests", "two_set_partition",
]
# fmt: on
