"""The scenario format: the shipped suite loads; every malformed file names file and field."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from modelgen.errors import ModelgenError
from modelgen.resources import scenarios_dir
from modelgen.verify.scenario import load_scenario, scenario_names


def test_shipped_thesis_scenario_loads_with_printed_numbers():
    assert "thesis-3.5" in scenario_names()
    s = load_scenario("thesis-3.5")
    assert s.model_name == "auv_body_3dof" and s.horizon == 10.0
    assert len(s.local_A) == 4 and len(s.local_B) == 4
    assert s.local_A[3][0, 1] == 5.3 and s.section("plant")["x0"] == [2.0, -2.0, 4.0]
    # the cases and kinds the file gives (read as plain TOML), in its order
    raw = tomllib.loads((scenarios_dir() / "thesis-3.5.toml").read_text())["case"]
    assert s.controllers == tuple(c["name"] for c in raw)
    assert all(s.case(c["name"]).kind == c["kind"] for c in raw if "kind" in c)
    # `like` copies the earlier case's kind and fields, then overrides
    stable = s.case("rde_stable")
    assert "kind" not in next(c for c in raw if c["name"] == "rde_stable")
    assert stable.kind == s.case("rde_as_printed").kind == "rde_tracking"
    assert stable.fields["mode"] == "forward-flow" and stable.fields["A2"] == [-1.0] * 3
    assert stable.build and not s.case("rde_as_printed").build
    assert s.case("thesis_pdc").fields["gains"][3][1, 2] == 11.6351


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = (scenarios_dir() / "thesis-3.5.toml").read_text()
    assert old in text
    path = tmp_path / "thesis-3.5.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def _builtin_kinds() -> dict[str, type]:
    """The registry's built-in case kinds, by name (without a plug-in another test loaded)."""
    from modelgen.controllers import registry

    return {k: c for k, c in registry.case_kinds().items()
            if c.__module__.startswith("modelgen.controllers.")}  # fmt: skip


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("horizon = 10.0", "horizon = 10.0\nhorizn = 3", r"\[scenario\] horizn: unknown key"),
        ("horizon = 10.0", "", r"\[scenario\] horizon: missing field"),
        ("[plant]", "[plantt]", r"\[plantt\]: unknown section"),
        ("x0 = [2.0, -2.0, 4.0]", "x0 = [2.0, -2.0]", r"\[plant\] x0: has 2 entries"),
        ('model = "auv_body_3dof"', 'model = "nope"', r"\[scenario\] model: unknown model"),
        ('kind = "pdc"', 'kind = "magic"', r"\[\[case\]\] lmi_pdc kind: unknown case kind 'magic' "
         rf"\(known: {', '.join(_builtin_kinds())}\)"),
        ('mode = "as-printed"', 'mode = "as-printed"\nmdoe = 1',
         r"\[\[case\]\] rde_as_printed mdoe: unknown key"),
        ('A2 = [-1.0, -1.0, -1.0]         # eq. 3.26\n', '',
         r"\[\[case\]\] rde_as_printed A2: missing field"),
        ('like = "rde_as_printed"', 'like = "nobody"', r"\[\[case\]\] rde_stable like: no earlier"),
        ('name = "thesis_pdc"', 'name = "lmi_pdc"', r"\[\[case\]\] lmi_pdc name: two cases"),
        ('model = "auv_body_3dof"', 'model = "auv_body_3dof"\nparams = "no-such-set"',
         r"\[scenario\] params: .*no-such-set"),
        ('about_s = 2.0', 'about_s = 2.0, more_than_s = 1.0',
         r"\[claims\] settling\[1\]: give exactly one"),
        ('cases = ["rde_stable"]', 'cases = ["rde_stabel"]',
         r"\[claims\] settling\[1\] cases: no case 'rde_stabel'"),
        ('rhs = ["2 + q_ref*w_ref"', 'rhs = ["2 + frobnicate(q_ref)"',
         r"\[reference_model\] rhs\[1\]: .*frobnicate"),
        ("rtol = 1e-8", 'rtol = "tight"',
         r"\[simulation\] rtol: value must be a number, got a string"),
        ("[0.0, 5.3, 1.2]", "[0.0, 5.3]", r"\[local_models\] A\[4\]: matrix rows"),
        ('relaxation = "tanaka-wang"', 'relaxation = "x"', r"\[\[case\]\] lmi_pdc relaxation"),
        ('fuzzy_model = "thesis-3.5"', 'fuzzy_model = "nope"',
         r"\[scenario\] fuzzy_model: unknown fuzzy model 'nope'"),
        ('method = "LSODA"', 'method = "RK99"',
         r"\[simulation\] method: expected one of .*got .RK99."),
        ("feedforward = false             # the", "feedforward = 1 # the",
         r"\[\[case\]\] lmi_pdc feedforward: expected true or false"),
    ],
)
def test_malformed_scenarios_name_file_and_field(tmp_path, monkeypatch, old, new, message):
    from modelgen.controllers import registry

    # the registry is process-wide: a plug-in another test loaded in this worker is a known kind
    # there, and the message lists the built-in kinds only without one
    monkeypatch.setattr(registry, "_KINDS", _builtin_kinds())
    path = _variant(tmp_path, old, new)
    # the file and the line of the key (a missing one: its table's)
    with pytest.raises(ModelgenError, match=r"thesis-3.5.toml:\d+: " + message):
        load_scenario(path)


def test_unknown_scenario_name_lists_the_known_ones():
    with pytest.raises(ModelgenError, match="unknown scenario 'nope'.*thesis-3.5"):
        load_scenario("nope")


def test_invalid_toml_is_reported(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[scenario\nname=")
    with pytest.raises(ModelgenError, match="bad.toml: invalid TOML"):
        load_scenario(path)


def _reference_model(s):
    import sympy as sp

    from modelgen.model.spec import parse_expression

    ref = s.section("reference_model")
    names = {nm: sp.Symbol(nm, real=True) for nm in ref["states"]}
    return [names[nm] for nm in ref["states"]], [parse_expression(e, names) for e in ref["rhs"]]


def test_erratum_printed_reference_initial_condition_is_impossible():
    # s(x_ref) = [2 + q w, -p w, 2]: the third component is a nonzero constant, so no x_ref has
    # s(x_ref(0)) = [0, 0, 0] as printed; the scenario reads it as x_ref(0) = 0 (errata E11)
    s = load_scenario("thesis-3.5")
    _, rhs = _reference_model(s)
    assert rhs[2].is_number and rhs[2] != 0
    assert s.section("reference_model")["x0"] == [0.0, 0.0, 0.0]


def test_erratum_reference_is_unbounded_and_leaves_the_premise_range():
    # the scenario's own reference model integrated from its x_ref(0): w_ref grows without bound
    # (against assumption A2, eq. 3.13) and leaves the T-S premise range [-6, 6] at t = 3 s,
    # reaching 20 rad/s at the 10 s horizon (errata E12)
    import numpy as np
    import sympy as sp
    from scipy.integrate import solve_ivp

    from modelgen.analysis.takagi_sugeno import THESIS_PREMISE_RANGE

    s = load_scenario("thesis-3.5")
    states, rhs = _reference_model(s)
    f = sp.lambdify([states], rhs)
    t = np.linspace(0.0, s.horizon, 10001)
    sol = solve_ivp(lambda _t, z: np.asarray(f(z), dtype=float), (0.0, s.horizon),
                    s.section("reference_model")["x0"], t_eval=t, rtol=1e-10, atol=1e-12)
    w = sol.y[2]
    leave = t[np.argmax(np.abs(w) > THESIS_PREMISE_RANGE)]
    assert leave == pytest.approx(3.0, abs=2e-3)
    assert w[-1] == pytest.approx(20.0, rel=1e-9)


def _appd_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = (scenarios_dir() / "thesis-appD.toml").read_text()
    assert old in text
    path = tmp_path / "thesis-appD.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_a_reference_over_some_states_is_compared_on_those():
    s = load_scenario("thesis-appD")
    assert s.tracked == (0, 1, 2)
    assert [r.name for r in s.reference_states] == ["x_ref", "y_ref", "z_ref"]
    np.testing.assert_allclose(s.xr0, [0.0, 50.0, 2.5])
    np.testing.assert_allclose(s.tracked_states(s.x0), [1.5, 1.2, 0.0])


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('states = ["x", "y", "z"]  ', 'states = ["x", "y", "w"]  ',
         r"\[reference\] states: unknown state 'w'"),
        ('states = ["x", "y", "z"]  ', 'states = ["x", "x", "z"]  ',
         r"\[reference\] states: a state is named twice"),
        ('x = ["50*sin(0.1*t)", "50*cos(0.1*t)", 2.5]', 'x = ["50*sin(0.1*t)", 2.5]',
         r"\[reference\] x: expected 3 entries \(one per entry of \[reference\] states\)"),
        ('states = ["x", "y", "z"]\n', 'states = ["x", "psi"]\n',
         r"\[claims\] states: state 'psi' is not in \[reference\] states"),
    ],
)
def test_a_bad_reference_state_list_names_the_field(tmp_path, old, new, message):
    path = _appd_variant(tmp_path, old, new)
    with pytest.raises(ModelgenError, match=r"thesis-appD.toml:\d+: " + message):
        load_scenario(path)


def test_a_build_lists_the_cases_without_deriving_the_model(monkeypatch):
    """scenario_cases validates the cases as load_scenario does (the same CaseSpec values) and
    derives no model: a no-change rebuild lists its controller modules from it."""
    import modelgen.model.catalog as catalog
    from modelgen.controllers.scenario import scenario_cases

    full = {n: load_scenario(n) for n in scenario_names()}

    def no_model(*_args, **_kw):
        raise AssertionError("scenario_cases derived a model")

    monkeypatch.setattr(catalog, "get_model", no_model)
    for name, sc in full.items():
        title, cases = scenario_cases(name)
        assert title == sc.name and len(cases) == len(sc.cases)
        for got, want in zip(cases, sc.cases, strict=True):
            assert (got.name, got.kind, got.build, got.module) == \
                (want.name, want.kind, want.build, want.module)
            assert repr(got.fields) == repr(want.fields)
