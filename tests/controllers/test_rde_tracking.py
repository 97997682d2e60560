"""The chapter 3 RDE tracking controller: its symbolic pieces equal Theorem 2's formulas."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.takagi_sugeno import thesis_3_5_fuzzy_model
from modelgen.codegen.function import Layout
from modelgen.controllers.rde_tracking import (
    RDETrackingController,
    are_solution,
    design_constants,
)
from modelgen.errors import ModelgenError

F1 = 40.0  # a given f1 keeps these tests fast; the rule itself is tested once below


@pytest.fixture(scope="module")
def ts():
    return thesis_3_5_fuzzy_model()


@pytest.fixture(scope="module")
def design(ts):
    return design_constants(ts, [-1.0] * 3, [0.2] * 3, [1.5] * 3, f1=F1)


def _ctrl(ts, design, mode):
    xr = sp.symbols("p_ref q_ref w_ref", real=True)
    return RDETrackingController(ts, design, xr, [2 + xr[1] * xr[2], -xr[0] * xr[2], 2], mode)


def _spd(rng, n=3):
    G = rng.uniform(-1, 1, (n, n))
    return G @ G.T + np.eye(n)


def _packed(P):
    n = P.shape[0]
    return np.array([P[i, j] for i in range(n) for j in range(i, n)])


def test_p2_solves_the_are_of_eq_3_26():
    A2, Q2, R2 = -np.eye(3), 0.2 * np.eye(3), 1.5 * np.eye(3)
    P2 = are_solution(A2, Q2, R2)
    assert np.abs(A2.T @ P2 + P2 @ A2 - P2 @ R2 @ P2 + Q2).max() < 1e-12
    # scalar closed form of 1.5 p^2 + 2 p - 0.2 = 0, positive root
    assert P2[0, 0] == pytest.approx((-2 + np.sqrt(4 + 4 * 1.5 * 0.2)) / 3, rel=1e-12)


def test_design_rules(ts, design):
    lam = [np.linalg.eigvalsh(0.5 * (a + a.T)).min() for a in ts.numeric_locals()["A"]]
    assert design.alpha == pytest.approx(0.5 * min(abs(v) for v in lam))
    assert np.allclose(design.P0, 2 * design.P2)
    assert design.notes and "zero real part" in design.notes[0]


def test_f1_rule_is_a_sector_bound_on_fresh_samples(ts):
    d = design_constants(ts, [-1.0] * 3, [0.2] * 3, [1.5] * 3)
    rng = np.random.default_rng(7)
    pts = rng.uniform(-6, 6, (3, 4000))
    A = ts.blended_numeric({"p": pts[0], "q": pts[1], "w": pts[2]})["A"]
    p, q, w = pts
    f = np.stack([q * w, -p * w, 0 * p])
    eta = f.T - np.einsum("kij,jk->ki", A, pts)
    assert np.all((eta ** 2).sum(1) <= d.f0 + d.f1 * (pts ** 2).sum(0) + 1e-9)


@pytest.mark.parametrize("mode", ["as-printed", "forward-flow"])
def test_riccati_rhs_equals_eq_3_27_computed_in_numpy(ts, design, mode):
    c = _ctrl(ts, design, mode)
    num = c.numeric()
    rng = np.random.default_rng(1)
    B = np.array([[1, 0], [0, 0], [0, 1.0]])
    Bperp = np.eye(3) - B @ np.linalg.pinv(B)
    S1 = Bperp @ np.linalg.pinv(Bperp.T @ Bperp) @ Bperp.T  # eq. 3.18 with a pseudo-inverse
    for _ in range(5):
        x = rng.uniform(-5, 5, 3)
        P = _spd(rng)
        A = ts.blended_numeric({"p": x[0], "q": x[1], "w": x[2]})["A"]
        Abar = A + design.alpha / 2 * np.eye(3)
        R1 = 3 * (A @ A.T + S1 @ S1.T + 2 * np.eye(3))
        Q1 = 2 * F1 * np.eye(3)
        printed = P @ R1 @ P - P @ Abar - Abar.T @ P - Q1  # eq. 3.27
        want = printed if mode == "as-printed" else -printed
        assert np.allclose(num["dP"](x, _packed(P)), _packed(want), rtol=1e-12, atol=1e-10)
        K = 2 * np.linalg.solve(B.T @ B, B.T) @ R1 @ P  # eq. 3.19
        assert np.allclose(num["K"](x, _packed(P)), K, rtol=1e-12, atol=1e-10)
        xr = rng.uniform(-1, 1, 3)
        s = np.array([2 + xr[1] * xr[2], -xr[0] * xr[2], 2.0])
        v = np.linalg.solve(B.T @ B, B.T @ s)  # eq. 3.11
        assert np.allclose(num["u"](x, xr, _packed(P)), -K @ (x - xr) + v, rtol=1e-12)


def test_s1_is_the_complement_projector(ts, design):
    c = _ctrl(ts, design, "forward-flow")
    S1 = np.array(c.S1.tolist(), dtype=float)
    assert np.allclose(S1, S1 @ S1) and np.allclose(S1, np.diag([0, 1, 0]))


def test_lemma_4_hamiltonian_condition_cannot_hold(ts, design):
    c = _ctrl(ts, design, "as-printed")
    diag = c.lemma4_diagnostics(np.array([[2.0, -2.0, 4.0], [0.0, 0.0, 0.0]]).T)
    assert diag["min_eig_H"] < 0 and not diag["H_nonnegative"]


def test_generated_functions_are_well_formed(ts, design):
    c = _ctrl(ts, design, "forward-flow")
    fns = {f.name: f for f in c.functions()}
    assert set(fns) == {"alpha", "rhs_P", "gain", "control"}
    assert fns["rhs_P"].outputs[0].layout == "symmetric"
    # the output law and the state block's right-hand side take every declared argument:
    # signals, then state blocks, then parameters
    assert [a.name for a in fns["control"].inputs] == ["x", "xr", "xrdot", "P", "c"]
    assert [a.name for a in fns["rhs_P"].inputs] == ["x", "xr", "xrdot", "P", "c"]
    assert [a.name for a in fns["gain"].inputs] == ["x", "P", "c"] and fns["gain"].role == "gain"
    roles = [s.role.value for s in c.signals]
    assert roles == ["plant_state", "reference", "reference_dot"]
    (block,) = c.state_blocks
    assert block.name == "P" and block.positive_definite and block.arg.layout == "symmetric"
    # no design number is baked in: the functions do not depend on the design at all
    other = design_constants(ts, [-1.0] * 3, [0.2] * 3, [1.5] * 3, f1=1.0, alpha=0.1)
    again = {f.name: f for f in _ctrl(ts, other, "forward-flow").functions()}
    assert all(again[k].outputs[0].matrix == fns[k].outputs[0].matrix for k in fns)
    # the specs become valid codegen IR (symmetric output checked at a random point)
    from modelgen.codegen.controllers import symbolic_functions

    ir = {f.name: f for f in symbolic_functions(c.functions())}
    assert ir["rhs_P"].outputs[0].layout is Layout.SYMMETRIC
    ir["rhs_P"].check_numerically()
    assert sum(c.numeric()["alpha"]([0.3, -0.2, 0.1])) == pytest.approx(1.0)


def test_generated_functions_with_the_design_inputs_equal_the_numeric_controller(ts, design):
    """control(x, xr, xrdot = s(xr), P, c = constant_values()) is eq. 3.19 with the design's
    constants; rhs_P likewise (the run-time inputs reproduce the baked-in form exactly)."""
    from modelgen.codegen.controllers import symbolic_functions

    for mode in ("forward-flow", "as-printed"):
        c = _ctrl(ts, design, mode)
        ir = {f.name: f for f in symbolic_functions(c.functions())}
        num = c.numeric()
        rng = np.random.default_rng(3)
        consts = c.constant_values()
        assert list(consts) == [design.alpha, *design.lambdas, design.f1]
        for _ in range(3):
            x, xr = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
            P = _packed(_spd(rng))
            xrdot = np.array([2 + xr[1] * xr[2], -xr[0] * xr[2], 2.0])
            u = _lam(ir["control"])(x, xr, xrdot, P, consts)
            assert np.allclose(u, num["u"](x, xr, P), rtol=1e-12)
            assert np.allclose(_lam(ir["rhs_P"])(x, xr, xrdot, P, consts), num["dP"](x, P),
                               rtol=1e-12)


def _lam(fn):
    """sympy.lambdify of a SymbolicFunction's single output (storage order), intermediates
    substituted."""
    from modelgen.codegen.function import storage_positions

    (full,) = fn.expanded_outputs()
    o = fn.outputs[0]
    f = sp.lambdify([list(a.flat) for a in fn.inputs],
                    [full[i, j] for i, j in storage_positions(o.shape, o.layout)])
    return lambda *args: np.asarray(f(*args), dtype=float)


def test_bad_input(ts, design):
    with pytest.raises(ModelgenError, match="unknown RDE mode"):
        _ctrl(ts, design, "backwards")
    with pytest.raises(ModelgenError, match="p0_factor"):
        design_constants(ts, [-1.0] * 3, [0.2] * 3, [1.5] * 3, f1=1.0, p0_factor=1.0)


def test_as_printed_rde_leaves_the_positive_definite_cone_at_once(ts):
    # eq. 3.27 integrated forward from P(0) = 2 P2 with Q1 = 2 f1 I (f1 by the rule): the
    # constant -Q1 dominates the small P(0), so lambda_min(P) reaches 0 within milliseconds
    from modelgen.verify.simulate import PMonitor, integrate_ivp

    d = design_constants(ts, [-1.0] * 3, [0.2] * 3, [1.5] * 3)
    c = _ctrl(ts, d, "as-printed")
    num = c.numeric()
    x = np.array([2.0, -2.0, 4.0])  # frozen plant state: P's own dynamics only
    tr = integrate_ivp(lambda t, z: num["dP"](x, z), c.packed_initial(), 1.0,
                       monitor=PMonitor(0, 3))
    assert tr.status == "lost_positive_definiteness" and tr.t_event < 0.01
    ff = _ctrl(ts, d, "forward-flow")
    numf = ff.numeric()
    tr = integrate_ivp(lambda t, z: numf["dP"](x, z), ff.packed_initial(), 5.0,
                       monitor=PMonitor(0, 3))
    assert tr.status == "ok"
    eig = np.linalg.eigvalsh(ff.unpack_numeric(tr.z[-1]))
    assert eig.min() > 0 and eig.max() <= ff.forward_flow_bound()
