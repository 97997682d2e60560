"""The analysis layer works on a user model spec exactly as on a catalog model."""

import json

import numpy as np
import pytest
import sympy as sp
from click.testing import CliRunner

from modelgen.analysis import (
    jacobian_ts_model,
    linearize,
    nzp_partition,
    observability,
    resolve_parameter_values,
    sector_nonlinearity_model,
)
from modelgen.cli import main
from modelgen.errors import ModelgenError
from modelgen.model.catalog import load_model

SPEC = '''
name = "pendulum_cart"
description = "a damped pendulum with a torque input, measuring the angle"
states = ["th", "om"]
inputs = ["tq"]

[parameters]
k = { value = 2.0 }
c = { value = 0.5 }

[equations]
th = "om"
om = "-k*sin(th) - c*om + tq"

[outputs]
y_th = "th"
'''


@pytest.fixture()
def spec_path(tmp_path):
    path = tmp_path / "pendulum.toml"
    path.write_text(SPEC)
    return path


def test_linearize_a_spec_with_its_own_parameter_values(spec_path):
    model = load_model(str(spec_path))
    values = resolve_parameter_values(model)
    assert values == {"k": 2.0, "c": 0.5}
    num = linearize(model, {"th": 0.3}, values).numeric()
    np.testing.assert_allclose(num["A"], [[0, 1], [-2.0 * np.cos(0.3), -0.5]])
    np.testing.assert_allclose(num["C"], [[1, 0]])


def test_cli_linearize_and_observability_of_a_spec(spec_path):
    runner = CliRunner()
    result = runner.invoke(main, ["linearize", str(spec_path), "--at", "th=0.3", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["A"][1][0] == pytest.approx(-2.0 * np.cos(0.3))
    result = runner.invoke(main, ["observability", str(spec_path), "--at", "th=1", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["rank"] == 2 and data["singular_set"] == []


def test_ts_and_sector_models_of_a_spec(spec_path):
    model = load_model(str(spec_path))
    values = resolve_parameter_values(model)
    parts = [nzp_partition("th", -1.5, 1.5)]
    ts = jacobian_ts_model(model, parts, [{"th": -1.5}, {"th": 0}, {"th": 1.5}], [0, 1, 2],
                           parameters=values)
    assert ts.A.free_symbols == {model.symbols_by_name["th"]}
    num = model.substitute_parameters(values)
    th, om = num.states
    sec = sector_nonlinearity_model(
        num, {"th": (-1.5, 1.5), "om": (-2, 2)},
        state_matrix=sp.Matrix([[0, 1], [-2.0 * sp.sinc(th), -0.5]]),
    )
    assert sec.n_rules == 2
    fn = sp.lambdify([th, om, *num.inputs], list(sec.rhs() - num.rhs), "numpy")
    rng = np.random.default_rng(3)
    pts = [rng.uniform(-1.5, 1.5, 500), rng.uniform(-2, 2, 500), rng.uniform(-1, 1, 500)]
    assert max(np.max(np.abs(np.broadcast_to(v, (500,)))) for v in fn(*pts)) < 1e-12
    assert observability(num).rank == 2
    # SymPy cannot simplify sinc(th) th = sin(th), so the check falls back to sampling; it must
    # still see a coefficient that is off by 1e-10 relative (the terms are of size 2)
    with pytest.raises(ModelgenError, match="does not factor"):
        sector_nonlinearity_model(
            num, {"th": (-1.5, 1.5), "om": (-2, 2)},
            state_matrix=sp.Matrix([[0, 1], [-2.0 * (1 + 1e-10) * sp.sinc(th), -0.5]]),
        )
    # the default factorisation integral_0^1 J(s x) ds gives A_21 = -2 sin(th)/th: also exact
    sec_default = sector_nonlinearity_model(num, {"th": (-1.5, 1.5), "om": (-2, 2)})
    fn = sp.lambdify([th, om, *num.inputs], list(sec_default.rhs() - num.rhs), "numpy")
    assert max(np.max(np.abs(np.broadcast_to(v, (500,)))) for v in fn(*pts)) < 1e-12
