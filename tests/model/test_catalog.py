"""The catalog models, derived from Fossen's equations, equal the thesis' printed equations."""

import pytest
import sympy as sp

from modelgen.model.catalog import get_model, model_names, thesis_coefficients
from modelgen.model.fossen import symbol

c = {f"c{i}": sp.Symbol(f"c{i}") for i in range(1, 14)}
x, y, z, psi = (symbol(n) for n in ("x", "y", "z", "psi"))
xd, yd, zd, psid = (symbol(n) for n in ("xdot", "ydot", "zdot", "psidot"))
X, Y, Z, N = (symbol(n) for n in ("X", "Y", "Z", "N"))
tE1, tE2, tE3, tE6 = (symbol(n) for n in ("tau_E1", "tau_E2", "tau_E3", "tau_E6"))
s, co = sp.sin(psi), sp.cos(psi)


def expand_c(expr):
    """A printed equation with c1..c13 replaced by their definitions (section 2.3)."""
    defs = thesis_coefficients()
    return expr.subs({c[k]: v for k, v in defs.items()})


def same(a, b) -> bool:
    return sp.simplify(sp.expand(a - b)) == 0


# Printed equations, typed from the thesis exactly as they appear (with c1..c13).
EQ_2_6 = (
    (c["c1"] * co**2 + c["c2"] * s**2) * xd
    + (c["c1"] * co * s - c["c2"] * s * co - psid) * yd
    + (c["c3"] * (xd * s * co - yd * co**2) + c["c4"] * (xd * s * co + yd * s**2)) * psid
    + c["c5"] * X * co
    + c["c5"] * tE1 * co
    - c["c6"] * tE2 * s
)
EQ_2_7 = (
    (psid + c["c1"] * s * co - c["c2"] * co * s) * xd
    + (c["c1"] * s**2 + c["c2"] * co**2) * yd
    + (c["c3"] * (xd * s**2 - yd * s * co) - c["c4"] * (yd * s * co + xd * co**2)) * psid
    + c["c5"] * X * s
    + c["c5"] * tE1 * s
    + c["c6"] * tE2 * co
)
EQ_2_8 = c["c7"] * zd + c["c8"] + c["c9"] * Z + c["c9"] * tE3
EQ_2_9 = (
    (c["c10"] * (xd * s * co - yd * co**2) + c["c11"] * (xd * s * co + yd * s**2)) * xd
    + (c["c10"] * (xd * s**2 - yd * s * co) - c["c11"] * (yd * s * co + xd * co**2)) * yd
    + c["c12"] * psid
    + c["c13"] * N
    + c["c13"] * tE6
)
EQ_2_10 = EQ_2_6 - c["c6"] * Y * s
EQ_2_11 = EQ_2_7 + c["c6"] * Y * co
EQ_2_12 = c["c1"] * xd + c["c5"] * X + c["c5"] * tE1
EQ_2_13 = EQ_2_8


def test_catalog_names_are_the_public_contract():
    assert model_names() == (
        "fossen_6dof", "auv_body_3dof", "auv_body_3dof_output",
        "auv_earth_4dof", "auv_earth_4dof_full", "auv_lateral_2dof",
    )  # fmt: skip


@pytest.mark.parametrize(
    "name, states, inputs, disturbances",
    [
        ("fossen_6dof", "x y z phi theta psi u v w p q r", "X Y Z K M N",
         "tau_E1 tau_E2 tau_E3 tau_E4 tau_E5 tau_E6"),
        ("auv_body_3dof", "p q w", "tau_p tau_w", "xi"),
        ("auv_body_3dof_output", "p q w", "tau_p tau_w", "xi"),
        ("auv_earth_4dof", "x y z psi xdot ydot zdot psidot", "X Z N",
         "tau_E1 tau_E2 tau_E3 tau_E6"),
        ("auv_earth_4dof_full", "x y z psi xdot ydot zdot psidot", "X Y Z N",
         "tau_E1 tau_E2 tau_E3 tau_E6"),
        ("auv_lateral_2dof", "x z xdot zdot", "X Z", "tau_E1 tau_E3"),
    ],
)  # fmt: skip
def test_orderings_and_symbol_names(name, states, inputs, disturbances):
    m = get_model(name)
    assert [s.name for s in m.states] == states.split()
    assert [s.name for s in m.inputs] == inputs.split()
    assert [s.name for s in m.disturbances] == disturbances.split()


def test_eq_2_1_body_frame_3dof():
    m = get_model("auv_body_3dof")
    p, q, w, tp, tw, xi = (symbol(n) for n in ("p", "q", "w", "tau_p", "tau_w", "xi"))
    printed = [q * w + tp + xi, -p * w, tw]
    assert all(same(a, b) for a, b in zip(m.rhs, printed, strict=True))
    # eq. 2.2: f, B and zeta
    assert m.f == sp.Matrix([q * w, -p * w, 0])
    assert m.G == sp.Matrix([[1, 0], [0, 0], [0, 1]])
    assert m.E == sp.Matrix([1, 0, 0])
    assert m.parameters == ()


def test_eq_2_3_output_map_is_q_and_w():
    m = get_model("auv_body_3dof_output")
    assert m.rhs == get_model("auv_body_3dof").rhs
    assert m.h == sp.Matrix([symbol("q"), symbol("w")])
    assert m.h.jacobian(m.x) == sp.Matrix([[0, 1, 0], [0, 0, 1]])  # C of eq. 2.4


@pytest.mark.parametrize(
    "name, printed",
    [
        ("auv_earth_4dof", [EQ_2_6, EQ_2_7, EQ_2_8, EQ_2_9]),
        ("auv_earth_4dof_full", [EQ_2_10, EQ_2_11, EQ_2_8, EQ_2_9]),
    ],
)
def test_earth_frame_4dof_equals_printed_equations(name, printed):
    m = get_model(name)
    assert list(m.rhs[:4]) == [xd, yd, zd, psid]
    for k, (derived, eq) in enumerate(zip(m.rhs[4:], printed, strict=True)):
        assert same(derived, expand_c(eq)), f"{name}: second-order equation {k} differs"


def test_eq_2_12_2_13_lateral_model():
    m = get_model("auv_lateral_2dof")
    assert list(m.rhs[:2]) == [xd, zd]
    assert same(m.rhs[2], expand_c(EQ_2_12))
    assert same(m.rhs[3], expand_c(EQ_2_13))


def test_erratum_e1_eq_5_33_f4_has_a_spurious_zdot_term():
    """Eq. 5.33 prints f4 with '+ x7' inside the c10 bracket; eq. 2.9 and the derivation don't."""
    m = get_model("auv_earth_4dof_full")
    x5, x6, x7, x8 = xd, yd, zd, psid
    printed_5_33_f4 = (
        (c["c10"] * (x5 * s * co - x6 * co**2 + x7) + c["c11"] * (x5 * s * co + x6 * s**2)) * x5
        + (c["c10"] * (x5 * s**2 - x6 * s * co) - c["c11"] * (x6 * s * co + x5 * co**2)) * x6
        + c["c12"] * x8
    )
    derived_f4 = m.f[7]
    difference = sp.simplify(expand_c(printed_5_33_f4) - derived_f4)
    assert same(difference, expand_c(c["c10"] * x7 * x5))
    assert difference != 0


def test_c8_is_weight_minus_buoyancy_over_heave_inertia():
    m = get_model("auv_earth_4dof")
    W, B, mass, Zwd = (symbol(n) for n in ("W", "B", "m", "Z_wdot"))
    assert same(m.f[6].subs(zd, 0), (W - B) / (mass - Zwd))


def test_earth_models_are_parametrised_by_sname_parameters_not_c_coefficients():
    m = get_model("auv_earth_4dof")
    assert [s.name for s in m.parameters] == [
        "m", "Iz", "X_udot", "Y_vdot", "Z_wdot", "N_rdot", "X_u", "Y_v", "Z_w", "N_r", "W", "B",
    ]  # fmt: skip
    assert m.default_parameter_set == "thesis-5.7"


def test_models_are_hashable_and_content_hash_is_stable():
    a, b = get_model("auv_lateral_2dof"), get_model("auv_earth_4dof")
    assert len({a, b}) == 2
    assert a.content_hash == a.replace().content_hash
    assert a.content_hash != b.content_hash
