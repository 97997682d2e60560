"""`modelgen build` on float precision: one accuracy line per module, lossy entries named on
stderr, --precision-tolerance failing in one line, values beyond the float range refused, and
the scaled REMUS 100 of issue 35 with and without --combine-coefficients."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from modelgen.cli import main
from tests.codegen.conftest import require_compiler
from tests.codegen.test_accuracy import CANCEL

REPO = Path(__file__).resolve().parents[2]
SCALED = REPO / "examples" / "remus100_scaled.toml"


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MODELGEN_CACHE_DIR", str(tmp_path / "modelgen-cache"))


def run(*args: str):
    return CliRunner().invoke(main, ["build", *args])


@pytest.fixture
def spec(tmp_path) -> Path:
    path = tmp_path / "cancel.toml"
    path.write_text(CANCEL)
    return path


def test_a_float_build_prints_its_accuracy_and_names_the_lossy_entry(spec, tmp_path):
    require_compiler("cc")
    result = run("--model", str(spec), "--precision", "float", "--out", str(tmp_path / "gen"))
    assert result.exit_code == 0, result.output
    lines = result.stderr.splitlines()
    (summary,) = [line for line in lines if line.startswith("modelgen: accuracy: ")]
    assert summary.startswith(
        "modelgen: accuracy: cancel: float accuracy over 256 samples: 1 of 10 entries lose more "
        "than 12 bits; worst rhs xdot[0]"
    )
    (named,) = [line for line in lines if line.startswith("modelgen: precision: ")]
    assert named.startswith("modelgen: precision: cancel rhs xdot[0] (dx/dt) loses ")
    manifest = json.loads((tmp_path / "gen" / "manifest.json").read_text())
    assert manifest["models"]["cancel"]["accuracy"]["worst"]["entry"] == "xdot[0]"
    double = run("--model", str(spec), "--out", str(tmp_path / "double"))
    assert double.exit_code == 0 and "accuracy" not in double.stderr


def test_the_tolerance_fails_in_one_line_and_writes_nothing(spec, tmp_path):
    require_compiler("cc")
    out = tmp_path / "gen"
    result = run("--model", str(spec), "--precision", "float", "--out", str(out),
                 "--precision-tolerance", "12")  # fmt: skip
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert lines[-1].startswith("modelgen: error: --precision-tolerance 12: 1 float output "
                                "entry loses more than 12 bits, the worst cancel rhs xdot[0] "
                                "(dx/dt)")  # fmt: skip
    assert lines[-1].endswith("; nothing was written")
    assert any(line.startswith("modelgen: precision: cancel rhs xdot[0]") for line in lines)
    assert not (out / "manifest.json").exists()
    fixed = run("--model", str(spec), "--precision", "float", "--out", str(out),
                "--precision-tolerance", "12", "--combine-coefficients")  # fmt: skip
    assert fixed.exit_code == 0, fixed.output
    assert "modelgen: precision:" not in fixed.stderr


@pytest.mark.parametrize(
    "args",
    [
        ("--precision-tolerance", "12"),
        ("--precision", "float", "--precision-tolerance", "-1"),
        ("--precision", "float", "--precision-tolerance", "nan"),
    ],
)
def test_a_tolerance_needs_a_float_build_and_a_number(spec, tmp_path, args):
    result = run("--model", str(spec), "--out", str(tmp_path / "gen"), *args)
    assert result.exit_code == 2
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_value_beyond_the_float_range_ends_the_build_in_one_line(tmp_path):
    text = (REPO / "examples" / "thesis_auv.toml").read_text()
    row = "    [0.05, 0.0,  0.0,  0.0,  0.0,  0.0],\n    [0.0,  0.05"
    path = tmp_path / "vehicle.toml"
    path.write_text(text.replace(row, row.replace("0.05", "1.0e39", 1), 1))
    model = f"{path}#thesis_lateral_2dof"
    result = run("--model", model, "--precision", "float", "--out", str(tmp_path / "gen"))
    assert result.exit_code == 1
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"modelgen: error: {path}:")
    assert ": damping.D_l: X_u = -1e+39 is outside the float range" in line
    assert run("--model", model, "--out", str(tmp_path / "double")).exit_code == 0


def test_the_scaled_remus_loses_r_dot_in_float_unless_coefficients_are_combined(tmp_path):
    """Issue 35's example: the float rhs loses r_dot; --combine-coefficients keeps every entry
    of rhs, rhs_jac_x and rhs_jac_u within the documented 12 bits."""
    require_compiler("cc")
    plain = run("--model", str(SCALED), "--precision", "float", "--out", str(tmp_path / "a"))
    assert plain.exit_code == 0, plain.output
    named = [line for line in plain.stderr.splitlines() if "modelgen: precision:" in line]
    assert any(" rhs xdot[11] (dr/dt) loses " in line for line in named), plain.stderr
    combined = run("--model", str(SCALED), "--precision", "float", "--combine-coefficients",
                   "--precision-tolerance", "12", "--out", str(tmp_path / "b"))  # fmt: skip
    assert combined.exit_code == 0, combined.output
    assert "modelgen: precision:" not in combined.stderr
    report = json.loads((tmp_path / "b" / "manifest.json").read_text())
    rhs = report["models"]["remus100_scaled_6dof"]["accuracy"]["functions"]["rhs"]
    assert rhs["bits_lost"][11] <= 4
