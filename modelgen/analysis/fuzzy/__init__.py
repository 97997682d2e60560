"""Takagi-Sugeno fuzzy models (thesis eqs. 3.2-3.5, 4.8-4.13): one module per concern.

* :mod:`.membership` -- membership functions, one class per family
  (:class:`Triangular`, :class:`Trapezoidal`, :class:`Sigmoid`, :class:`Gaussian`, :class:`Bell`);
* :mod:`.partition` -- the fuzzy sets of one premise variable (:func:`nzp_partition`,
  :func:`two_set_partition`);
* :mod:`.rules` -- product-grid rule bases and product inference;
* :mod:`.ts_model` -- T-S models: weights alpha_i(z), blended A(z), B(z), C(z);
* :mod:`.sector` -- exact sector-nonlinearity models (Tanaka & Wang 2001);
* :mod:`.box` -- box regions and the one search over them;
* :mod:`.error_bounds` -- modelling-error bounds ||e||^2 <= f0 + f1 ||x||^2;
* :mod:`.thesis` -- the thesis' section 3.5 and 4.5 models and :data:`THESIS_FUZZY_MODELS`.
"""

from modelgen.analysis.fuzzy.box import Box, Region, box_extrema, check_region
from modelgen.analysis.fuzzy.error_bounds import (
    ErrorBound,
    TSErrorBounds,
    error_bound,
    ts_error_bounds,
)
from modelgen.analysis.fuzzy.membership import (
    ArrayLike,
    Bell,
    Gaussian,
    MembershipFunction,
    Sigmoid,
    Trapezoidal,
    Triangular,
    bell,
    gaussian,
    sigmoid,
    trapezoidal,
    triangular,
)
from modelgen.analysis.fuzzy.partition import (
    PARTITION_CHECK_POINTS,
    PARTITION_SUM_TOLERANCE,
    PARTITION_TOLERANCE,
    Partition,
    nzp_partition,
    two_set_partition,
)
from modelgen.analysis.fuzzy.rules import (
    Rule,
    RuleBase,
    assign_rules_by_jacobian_fit,
    product_rule_base,
)
from modelgen.analysis.fuzzy.sector import SectorTSModel, sector_nonlinearity_model
from modelgen.analysis.fuzzy.thesis import (
    THESIS_3_5,
    THESIS_3_5_MAPPING,
    THESIS_3_5_OPERATING_POINTS,
    THESIS_4_5,
    THESIS_4_5_MAPPING,
    THESIS_4_5_OPERATING_POINTS,
    THESIS_FUZZY_MODELS,
    THESIS_PREMISE_RANGE,
    ThesisFuzzyModel,
    thesis_3_5_fuzzy_model,
    thesis_4_5_fuzzy_model,
    thesis_partitions,
)
from modelgen.analysis.fuzzy.ts_model import TSModel, default_state_matrix, jacobian_ts_model

# fmt: off
__all__ = [
    "PARTITION_CHECK_POINTS", "PARTITION_SUM_TOLERANCE", "PARTITION_TOLERANCE", "THESIS_3_5",
    "THESIS_3_5_MAPPING", "THESIS_3_5_OPERATING_POINTS", "THESIS_4_5", "THESIS_4_5_MAPPING",
    "THESIS_4_5_OPERATING_POINTS", "THESIS_FUZZY_MODELS", "THESIS_PREMISE_RANGE", "ArrayLike",
    "Bell", "Box", "ErrorBound", "Gaussian", "MembershipFunction", "Partition", "Region", "Rule",
    "RuleBase", "SectorTSModel", "Sigmoid", "TSErrorBounds", "TSModel", "ThesisFuzzyModel",
    "Trapezoidal", "Triangular", "assign_rules_by_jacobian_fit", "bell", "box_extrema",
    "check_region", "default_state_matrix", "error_bound", "gaussian", "jacobian_ts_model",
    "nzp_partition", "product_rule_base", "sector_nonlinearity_model", "sigmoid",
    "thesis_3_5_fuzzy_model", "thesis_4_5_fuzzy_model", "thesis_partitions", "trapezoidal",
    "triangular", "ts_error_bounds", "two_set_partition",
]
# fmt: on
