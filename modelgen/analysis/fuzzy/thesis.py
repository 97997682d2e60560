"""The thesis' T-S models (sections 3.5 and 4.5) as data, and the registry that names them."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

from modelgen.analysis.fuzzy.partition import Partition, nzp_partition
from modelgen.analysis.fuzzy.ts_model import TSModel, jacobian_ts_model

#: Operating points (p, q, w) read off the local matrices of section 3.5: the Jacobian of eq. 2.1
#: is [[0, w, q], [-w, 0, -p], [0, 0, 0]], so A^i gives w = A[0,1], q = A[0,2], p = -A[1,2].
THESIS_3_5_OPERATING_POINTS: dict[str, dict[str, float]] = {
    "1": {"p": 2.0, "q": 1.0, "w": 1.0},
    "2": {"p": 1.0, "q": 0.5, "w": 1.0},
    "3": {"p": 0.5, "q": 0.8, "w": 2.0},
    "4": {"p": 3.5, "q": 1.2, "w": 5.3},
}
#: Operating points read off the six local matrices of section 4.5 (same reading).
THESIS_4_5_OPERATING_POINTS: dict[str, dict[str, float]] = {
    "1": {"p": 2.0, "q": 2.5, "w": 3.0},
    "2": {"p": 1.0, "q": 0.5, "w": 1.0},
    "3": {"p": 0.5, "q": 0.8, "w": 2.0},
    "4": {"p": 4.5, "q": 5.2, "w": 1.3},
    "5": {"p": 4.0, "q": 2.0, "w": 3.0},
    "6": {"p": -0.3, "q": -0.2, "w": 1.0},
}
#: Half-width of the premise range [-R, R] (covers every operating point above; the thesis'
#: Fig. 3.2 gives no numbers). Beyond the range the N and P shoulders stay at 1.
THESIS_PREMISE_RANGE = 6.0
# fmt: off
#: Section 3.5 rule -> local model (1-based names), rules over (p, q, w) in N/Z/P, p slowest.
#: The thesis gives none; this table is the output of assign_rules_by_jacobian_fit for the
#: partitions of thesis_3_5_fuzzy_model (a test recomputes it).
THESIS_3_5_MAPPING: tuple[str, ...] = (
    "2", "2", "3", "2", "3", "3", "2", "3", "3",
    "2", "2", "4", "2", "2", "4", "1", "1", "4",
    "1", "1", "4", "1", "1", "4", "1", "1", "4",
)
# fmt: on
#: Section 4.5 rule -> local model, rules over (q, w) in N/Z/P, q slowest (same provenance).
THESIS_4_5_MAPPING: tuple[str, ...] = ("6", "6", "3", "2", "6", "5", "4", "4", "1")


def thesis_partitions(variables: Sequence[str]) -> tuple[Partition, ...]:
    """Triangular N/Z/P partitions (Fig. 3.2) on [-6, 6] for each variable."""
    r = THESIS_PREMISE_RANGE
    return tuple(nzp_partition(v, -r, r, shape="triangular") for v in variables)


@dataclass(frozen=True)
class ThesisFuzzyModel:
    """One of the thesis' T-S models as data: a catalog model, the premise variables (each with
    the triangular N/Z/P partition of :func:`thesis_partitions`), the operating points of the
    Jacobian local models by name, and the rule -> local-model mapping by local-model name."""

    model: str
    premise_variables: tuple[str, ...]
    operating_points: Mapping[str, Mapping[str, float]]
    mapping: tuple[str, ...]
    description: str

    def build(self) -> TSModel:
        """The T-S model (uncached; the ``thesis_*_fuzzy_model`` functions cache it)."""
        from modelgen.model.catalog import get_model

        names = list(self.operating_points)
        seq = [names.index(m) for m in self.mapping]
        return jacobian_ts_model(
            get_model(self.model),
            thesis_partitions(self.premise_variables),
            self.operating_points,
            seq,
            description=self.description,
        )


THESIS_3_5 = ThesisFuzzyModel(
    model="auv_body_3dof",
    premise_variables=("p", "q", "w"),
    operating_points=THESIS_3_5_OPERATING_POINTS,
    mapping=THESIS_3_5_MAPPING,
    description="thesis section 3.5: 27 rules, 4 local models",
)
THESIS_4_5 = ThesisFuzzyModel(
    model="auv_body_3dof_output",
    premise_variables=("q", "w"),
    operating_points=THESIS_4_5_OPERATING_POINTS,
    mapping=THESIS_4_5_MAPPING,
    description="thesis section 4.5: 9 rules, 6 local models",
)


@lru_cache(maxsize=1)
def thesis_3_5_fuzzy_model() -> TSModel:
    """The section 3.5 T-S model of eq. 2.1: 27 rules over the signs of p, q, w (N/Z/P,
    triangular on [-6, 6]) and four Jacobian local models A^1..A^4 with B^i = B (eq. 3.28).

    Rule base: ``.rule_base`` (``.mapping_table()`` lists it), partitions
    ``.rule_base.partitions``, local models ``.local_models``; blended ``.A``, ``.B``, weights
    ``.alpha_exprs``. Used by the verifier's "thesis-3.5" scenario. Cached: the same immutable
    object is returned on every call.
    """
    return THESIS_3_5.build()


@lru_cache(maxsize=1)
def thesis_4_5_fuzzy_model() -> TSModel:
    """The section 4.5 T-S model of eq. 2.3: 9 rules over the signs of the measured q, w
    (N/Z/P, triangular on [-6, 6]) and six Jacobian local models with B^i = B, C^i = C (eq. 4.31).
    """
    return THESIS_4_5.build()


#: The thesis' T-S models by the name scenarios and the build use (``fuzzy_model = "..."``).
THESIS_FUZZY_MODELS: dict[str, Callable[[], TSModel]] = {
    "thesis-3.5": thesis_3_5_fuzzy_model,
    "thesis-4.5": thesis_4_5_fuzzy_model,
}
