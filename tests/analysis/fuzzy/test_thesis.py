"""The thesis' section 3.5, 4.5, 5.7 and 6.5 T-S models and their registry."""

import pytest

from modelgen.analysis.fuzzy.rules import assign_rules_by_jacobian_fit
from modelgen.analysis.fuzzy.thesis import (
    THESIS_3_5,
    THESIS_3_5_MAPPING,
    THESIS_4_5,
    THESIS_4_5_MAPPING,
    THESIS_5_7,
    THESIS_6_5,
    THESIS_6_5_TANK,
    THESIS_FUZZY_MODELS,
    ThesisFuzzyModel,
    thesis_3_5_fuzzy_model,
    thesis_4_5_fuzzy_model,
    thesis_5_7_fuzzy_model,
    thesis_6_5_fuzzy_model,
)


def test_thesis_3_5_rule_base_shape():
    ts = thesis_3_5_fuzzy_model()
    assert ts.rule_base.n_rules == 27 and ts.rule_base.n_local == 4
    assert ts.rule_base.premise_variables == ("p", "q", "w")
    assert not ts.rule_base.unused_local_models
    table = ts.mapping_table()
    assert table[0] == {
        "rule": 1,
        "p": "N",
        "q": "N",
        "w": "N",
        "local_model": THESIS_3_5_MAPPING[0],
    }
    assert {k: table[13][k] for k in "pqw"} == {"p": "Z", "q": "Z", "w": "Z"}  # p slowest
    assert [row["local_model"] for row in table] == list(THESIS_3_5_MAPPING)


def test_thesis_4_5_rule_base_shape():
    ts = thesis_4_5_fuzzy_model()
    assert ts.rule_base.n_rules == 9 and ts.rule_base.n_local == 6
    assert ts.rule_base.premise_variables == ("q", "w")
    assert not ts.rule_base.unused_local_models
    assert [row["local_model"] for row in ts.mapping_table()] == list(THESIS_4_5_MAPPING)


@pytest.mark.parametrize("build", [thesis_3_5_fuzzy_model, thesis_4_5_fuzzy_model])
def test_frozen_thesis_mappings_are_what_the_documented_algorithm_gives(build):
    ts = build()
    names = [lm.name for lm in ts.local_models]
    fit = assign_rules_by_jacobian_fit(ts.model, ts.rule_base.partitions, ts.local_models)
    assert [names[i] for i in fit] == [names[i] for i in ts.rule_base.mapping]


def test_thesis_fuzzy_models_are_registered_by_their_scenario_names():
    assert THESIS_FUZZY_MODELS["thesis-3.5"] is thesis_3_5_fuzzy_model
    assert THESIS_FUZZY_MODELS["thesis-4.5"] is thesis_4_5_fuzzy_model
    assert THESIS_FUZZY_MODELS["thesis-5.7"] is thesis_5_7_fuzzy_model
    assert THESIS_FUZZY_MODELS["thesis-6.5"] is thesis_6_5_fuzzy_model
    for build in THESIS_FUZZY_MODELS.values():
        assert build() is build()  # cached


@pytest.mark.parametrize(
    ("data", "build"), [(THESIS_3_5, thesis_3_5_fuzzy_model), (THESIS_4_5, thesis_4_5_fuzzy_model),
                        (THESIS_5_7, thesis_5_7_fuzzy_model),
                        (THESIS_6_5, thesis_6_5_fuzzy_model)]
)
def test_the_thesis_models_are_data_that_builds_them(data, build):
    assert isinstance(data, ThesisFuzzyModel)
    ts = build()
    assert ts.model.name == data.model and ts.description == data.description
    assert ts.rule_base.premise_variables == data.premise_variables
    assert [lm.name for lm in ts.local_models] == list(data.operating_points)
    fresh = data.build()
    assert fresh is not ts and fresh.A == ts.A and fresh.rule_base == ts.rule_base


def test_thesis_6_5_partitions_the_tank_movement_space_into_four_squares():
    # section 6.3: 132 cm x 52 cm of movement space, four squares (Fig. 6.9), rules x slowest
    ts = thesis_6_5_fuzzy_model()
    assert ts.model.name == "auv_lateral_2dof"
    assert ts.rule_base.n_rules == 4 and ts.rule_base.premise_variables == ("x", "z")
    (xlo, xhi), (zlo, zhi) = THESIS_6_5_TANK.values()
    assert (round(xhi - xlo, 9), round(zhi - zlo, 9)) == (1.32, 0.52)
    # the rectangle is centred on the centre of eq. 6.2's path (x in [-1.2, 0], z in [0, 0.4])
    assert ((xlo + xhi) / 2, (zlo + zhi) / 2) == pytest.approx((-0.6, 0.2))
    w = ts.rule_base.alpha({"x": -1.0, "z": 0.4})  # deep in square (x POS1, z POS2): rule 2
    assert int(max(range(4), key=lambda j: float(w[j]))) == 1
