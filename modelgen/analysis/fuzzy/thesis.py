"""The thesis' T-S models (sections 3.5, 4.5, 5.7, 6.5) as data, and the registry naming them."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

from modelgen.analysis.fuzzy.partition import Partition, nzp_partition, two_set_partition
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
    #: the premise partitions; None: the triangular N/Z/P ones of :func:`thesis_partitions`
    partitions: tuple[Partition, ...] | None = None
    #: the parameter set the local models are linearised with (None: the model has no
    #: parameters left)
    parameter_set: str | None = None

    def build(self) -> TSModel:
        """The T-S model (uncached; the ``thesis_*_fuzzy_model`` functions cache it)."""
        import warnings

        from modelgen.model.catalog import get_model
        from modelgen.model.params import PhysicalityWarning, load_parameter_set

        values = None
        if self.parameter_set is not None:
            with warnings.catch_warnings():  # documented in docs/errata.md (E2)
                warnings.simplefilter("ignore", PhysicalityWarning)
                values = load_parameter_set(self.parameter_set).values

        model = get_model(self.model)
        if values is not None:  # a set may name parameters a reduced model no longer has
            have = {s.name for s in model.parameters}
            values = {k: v for k, v in values.items() if k in have}
        names = list(self.operating_points)
        seq = [names.index(m) for m in self.mapping]
        return jacobian_ts_model(
            model,
            self.partitions or thesis_partitions(self.premise_variables),
            self.operating_points,
            seq,
            parameters=values,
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


#: Section 5.7's movement space: "a cube of 2 meters" split into eight cubes (Fig. 5.2, no
#: coordinates printed). modelgen rule: the cube of side 2 m centred on the centre of the
#: reference path's bounding box (eq. 5.35: x, y in [-1, 1], z in [0, 0.5], so (0, 0, 0.25)),
#: so that the planes splitting it pass through the path's centre and every sub-cube is visited.
THESIS_5_7_CUBE: dict[str, tuple[float, float]] = {
    "x": (-1.0, 1.0),
    "y": (-1.0, 1.0),
    "z": (-0.75, 1.25),
}


def thesis_5_7_partitions() -> tuple[Partition, ...]:
    """POS1/POS2 of x1, x2, x3 on :data:`THESIS_5_7_CUBE` (Fig. 5.3's shapes are not printed;
    modelgen rule: complementary sigmoids crossing at the cube's middle plane with the default
    slope 10 / side, i.e. 5 per metre: 0.12 / 0.88 at a quarter side from the plane)."""
    return tuple(two_set_partition(v, lo, hi) for v, (lo, hi) in THESIS_5_7_CUBE.items())


def _cube_centres() -> dict[str, dict[str, float]]:
    """The centre of each sub-cube, in rule order (x slowest, POS1 before POS2), at rest and
    at heading 0: where the PDC's local models of eq. 5.40 are linearised (B^[j] at x4 = 0)."""
    import itertools

    halves = [((lo + hi) / 2 - (hi - lo) / 4, (lo + hi) / 2 + (hi - lo) / 4)
              for lo, hi in THESIS_5_7_CUBE.values()]  # fmt: skip
    out = {}
    for k, (x, y, z) in enumerate(itertools.product(*halves)):
        out[str(k + 1)] = {"x": x, "y": y, "z": z, "psi": 0.0, "xdot": 0.0, "ydot": 0.0,
                           "zdot": 0.0, "psidot": 0.0}  # fmt: skip
    return out


THESIS_5_7 = ThesisFuzzyModel(
    model="auv_earth_4dof_full",
    premise_variables=("x", "y", "z"),
    operating_points=_cube_centres(),
    mapping=tuple(str(k + 1) for k in range(8)),
    description="thesis section 5.7: 8 rules (POS1/POS2 of x, y, z), one local model per cube",
    partitions=thesis_5_7_partitions(),
    parameter_set="thesis-5.7",
)


#: Section 6.3's movement space in the tank: 132 cm (x) by 52 cm (z), "partitioned in four
#: squares" (Figs. 6.8-6.9, no coordinates printed). modelgen rule (the section 5.7 rule): the
#: rectangle centred on the centre of the reference path's bounding box (eq. 6.2: x in
#: [-1.2, 0], z in [0, 0.4], so (-0.6, 0.2)), so that the lines splitting it pass through the
#: path's centre and every square is visited.
THESIS_6_5_TANK: dict[str, tuple[float, float]] = {
    "x": (-1.26, 0.06),
    "z": (-0.06, 0.46),
}


def thesis_6_5_partitions() -> tuple[Partition, ...]:
    """POS1/POS2 of x1 = x and x2 = z on :data:`THESIS_6_5_TANK` (Fig. 6.10's shapes were
    "selected by trial and error" and are not printed; modelgen rule, as for section 5.7:
    complementary sigmoids crossing at the middle line with the default slope 10 / side)."""
    return tuple(two_set_partition(v, lo, hi) for v, (lo, hi) in THESIS_6_5_TANK.items())


def _square_centres() -> dict[str, dict[str, float]]:
    """The centre of each square, in rule order (x slowest, POS1 before POS2), at rest."""
    import itertools

    halves = [((lo + hi) / 2 - (hi - lo) / 4, (lo + hi) / 2 + (hi - lo) / 4)
              for lo, hi in THESIS_6_5_TANK.values()]  # fmt: skip
    return {str(k + 1): {"x": x, "z": z, "xdot": 0.0, "zdot": 0.0}
            for k, (x, z) in enumerate(itertools.product(*halves))}  # fmt: skip


THESIS_6_5 = ThesisFuzzyModel(
    model="auv_lateral_2dof",
    premise_variables=("x", "z"),
    operating_points=_square_centres(),
    mapping=tuple(str(k + 1) for k in range(4)),
    description="thesis section 6.5: 4 rules (POS1/POS2 of x, z), one local model per square "
    "of the tank",
    partitions=thesis_6_5_partitions(),
    parameter_set="thesis-5.7",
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


@lru_cache(maxsize=1)
def thesis_5_7_fuzzy_model() -> TSModel:
    """The section 5.7 T-S model of the fully-actuated earth-frame AUV (eq. 5.33): 8 rules over
    POS1/POS2 of x, y, z (eq. 5.34), one Jacobian local model per sub-cube at its centre, at
    rest and psi = 0 (the PDC baseline's local models, eq. 5.40); the neuro-fuzzy identifier
    uses its rule weights."""
    return THESIS_5_7.build()


@lru_cache(maxsize=1)
def thesis_6_5_fuzzy_model() -> TSModel:
    """The section 6.5 T-S model of the lateral 2-DOF AUV (eqs. 2.12-2.13, section 6.3): 4
    rules over POS1/POS2 of x and z (eq. 6.1, Fig. 6.9), one Jacobian local model per square
    at its centre, at rest; the neuro-fuzzy identifier uses its rule weights."""
    return THESIS_6_5.build()


#: The thesis' T-S models by the name scenarios and the build use (``fuzzy_model = "..."``).
THESIS_FUZZY_MODELS: dict[str, Callable[[], TSModel]] = {
    "thesis-3.5": thesis_3_5_fuzzy_model,
    "thesis-4.5": thesis_4_5_fuzzy_model,
    "thesis-5.7": thesis_5_7_fuzzy_model,
    "thesis-6.5": thesis_6_5_fuzzy_model,
}
