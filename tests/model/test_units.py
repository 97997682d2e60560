"""Dimensional homogeneity: every term of every derived equation has the unit of its state rate."""

import numpy as np
import pytest
import sympy as sp

from modelgen.model.catalog import get_model
from modelgen.model.params import load_parameter_set

BASE = {"kg": (1, 0, 0), "m": (0, 1, 0), "s": (0, 0, 1), "N": (1, 1, -2), "rad": (0, 0, 0)}


def dimension(unit: str) -> np.ndarray:
    """(kg, m, s) exponents of a unit string such as 'kg m^2/s' or 'N m'."""
    total = np.zeros(3)
    numerator, *denominators = unit.split("/")
    for sign, part in [(1, numerator)] + [(-1, d) for d in denominators]:
        for token in part.split():
            name, _, power = token.partition("^")
            total += sign * (int(power) if power else 1) * np.array(BASE[name])
    return total


def scaled_ratio(term, units, rng):
    """How a term scales when kg, m, s are rescaled: returns (log ratio, exponents seen)."""
    scale = np.exp(rng.normal(0, 1, 3))
    base = {s: rng.uniform(0.5, 2.0) for s in term.free_symbols}
    scaled = {s: v * np.prod(scale ** dimension(units[s.name])) for s, v in base.items()}
    v0, v1 = float(term.subs(base)), float(term.subs(scaled))
    return np.log(abs(v1 / v0)), np.log(scale)


@pytest.mark.parametrize("name", ["auv_earth_4dof_full", "auv_lateral_2dof"])
def test_erratum_e5_every_term_of_the_earth_model_is_an_acceleration(name):
    model = get_model(name)
    units = model.unit_map
    rng = np.random.default_rng(5)
    for state, expr in zip(model.states, model.rhs, strict=True):
        expected = dimension(units[state.name]) - np.array([0, 0, 1])
        for term in sp.Add.make_args(sp.expand(expr)):
            got, log_scale = scaled_ratio(term, units, rng)
            assert got == pytest.approx(expected @ log_scale, abs=1e-9), (state, term)


def test_parameter_files_store_consistent_units_and_keep_the_printed_ones():
    with pytest.warns(UserWarning):
        pset = load_parameter_set("thesis-5.7")
    model = get_model("auv_earth_4dof")
    for name in ("X_udot", "Y_vdot", "Z_wdot", "N_rdot", "X_u", "N_r", "m", "Iz", "W"):
        assert pset.units[name] == model.unit_map[name], name
    assert pset.units["X_udot"] == "kg"
