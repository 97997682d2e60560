"""The reductions A1-A4 are named, composable, and produce the catalog's equations."""

import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model import reduce
from modelgen.model.fossen import P, fossen_equations


def test_thesis_assumptions_are_recorded_in_order():
    eq = reduce.apply(fossen_equations(quadratic_damping=True), *reduce.THESIS_ASSUMPTIONS)
    assert [a.split()[0] for a in eq.assumptions] == ["quadratic", "A1", "A2", "A3", "A4"]
    assert eq.nu == tuple(sp.Symbol(n, real=True) for n in ("u", "v", "w", "r"))


def test_reduced_mass_and_damping_are_diagonal():
    eq = reduce.apply(fossen_equations(quadratic_damping=True), *reduce.THESIS_ASSUMPTIONS)
    assert eq.M.is_diagonal() and eq.D.is_diagonal()
    assert eq.M == sp.diag(P["m"] - P["X_udot"], P["m"] - P["Y_vdot"], P["m"] - P["Z_wdot"],
                           P["Iz"] - P["N_rdot"])  # fmt: skip
    assert not (eq.D.free_symbols & {P["X_uu"], P["N_rr"]}), "A1 drops quadratic damping"


def test_assumptions_commute():
    a = reduce.apply(fossen_equations(), *reduce.THESIS_ASSUMPTIONS)
    b = reduce.apply(fossen_equations(), *reversed(reduce.THESIS_ASSUMPTIONS))
    model_a = reduce.earth_frame_model(a, "a")
    model_b = reduce.earth_frame_model(b, "b")
    assert sp.simplify(model_a.rhs - model_b.rhs) == sp.zeros(8, 1)


def test_without_a4_the_centre_of_gravity_couples_the_equations():
    eq = reduce.apply(fossen_equations(), reduce.low_speed, reduce.three_plane_symmetry,
                      reduce.no_roll_pitch)  # fmt: skip
    assert {P["xg"], P["yg"]} <= eq.M.free_symbols
    assert not eq.M.is_diagonal()


def test_unknown_degree_of_freedom_is_an_error():
    with pytest.raises(ModelgenError, match="unknown degree"):
        reduce.select_dofs(("u", "sway"))


def test_a_different_vehicle_gets_its_own_equations():
    """Any parameter set: the derived model is symbolic in the SNAME parameters."""
    eq = reduce.apply(fossen_equations(), *reduce.THESIS_ASSUMPTIONS)
    model = reduce.body_frame_model(eq, "body4")
    u, v, r = (sp.Symbol(n, real=True) for n in ("u", "v", "r"))
    m, Xud, Yvd, Xu = P["m"], P["X_udot"], P["Y_vdot"], P["X_u"]
    expected_u_dot = ((m - Yvd) * v * r + Xu * u + sp.Symbol("X", real=True)
                      + sp.Symbol("tau_E1", real=True)) / (m - Xud)  # fmt: skip
    assert sp.simplify(model.rhs[0] - expected_u_dot) == 0
