"""A parameter expression that is zero at the given values is an error naming it, in every
analysis that divides by it (observability, linearize, the T-S layer), never silent nonsense."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from modelgen.analysis.linearize import linearize
from modelgen.analysis.observability import observability
from modelgen.analysis.takagi_sugeno import jacobian_ts_model, nzp_partition
from modelgen.cli import main
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model

MODEL = get_model("auv_lateral_2dof")
#: Zero effective inertia in x: m - X_udot = 0.
ZERO = {"m": 0.5, "X_udot": 0.5, "Z_wdot": 0.3, "X_u": -0.05, "Z_w": -0.05, "W": 4.0, "B": 4.0}
MESSAGE = r"denominator -X_udot \+ m is zero at X_udot = 0.5, m = 0.5"


def test_observability_reports_the_zero_denominator_instead_of_a_rank():
    with pytest.raises(ModelgenError, match=MESSAGE):
        observability(MODEL, parameters=ZERO)


def test_linearize_reports_the_zero_denominator():
    with pytest.raises(ModelgenError, match=MESSAGE):
        linearize(MODEL, {}, ZERO)


def test_the_ts_layer_reports_the_zero_denominator():
    parts = [nzp_partition("xdot", -1.0, 1.0)]
    with pytest.raises(ModelgenError, match=MESSAGE):
        jacobian_ts_model(MODEL, parts, [{"xdot": -1.0}, {"xdot": 0.0}, {"xdot": 1.0}],
                          [0, 1, 2], parameters=ZERO)  # fmt: skip


@pytest.mark.parametrize("command", ["linearize", "observability"])
def test_the_cli_prints_one_line_even_with_allow_unphysical(command, tmp_path):
    path = tmp_path / "zero.toml"
    path.write_text(
        'name = "zero"\n[parameters]\n' + "".join(f"{k} = {v}\n" for k, v in ZERO.items())
    )
    result = CliRunner().invoke(main, [command, MODEL.name, "--params", str(path),
                                       "--allow-unphysical", "--json"])  # fmt: skip
    assert result.exit_code == 1 and result.stdout == ""
    errors = [line for line in result.stderr.splitlines() if "warning" not in line]
    assert len(errors) == 1 and "denominator -X_udot + m is zero" in errors[0]


def test_json_output_is_strict_a_non_finite_result_is_an_error_naming_it(tmp_path):
    huge = {**ZERO, "m": 1e-320, "X_udot": 0.0, "X_u": -1e300}
    path = tmp_path / "huge.toml"
    path.write_text(
        'name = "huge"\n[parameters]\n' + "".join(f"{k} = {v}\n" for k, v in huge.items())
    )
    result = CliRunner().invoke(main, ["linearize", MODEL.name, "--params", str(path),
                                       "--allow-unphysical", "--json"])  # fmt: skip
    assert result.exit_code == 1 and "Infinity" not in result.stdout
    assert "result['A'][2][2] = -inf is not a finite number" in result.stderr
