"""Modes of a local model: a mass-spring-damper spec's eigenvalues, damping ratio, natural
frequency and time constants match the closed form and numpy; pairs are one mode; JSON is strict."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from modelgen.analysis.modes import modes
from modelgen.cli import main
from modelgen.errors import ModelgenError

SPEC = """
name = "msd"
description = "mass-spring-damper: m v' = -k x - c v + F"
states = [{{ name = "x", unit = "m" }}, {{ name = "v", unit = "m/s" }}]
inputs = [{{ name = "F", unit = "N" }}]

[parameters]
m = {{ value = {m}, unit = "kg" }}
k = {{ value = {k}, unit = "kg/s^2" }}
c = {{ value = {c}, unit = "kg/s" }}

[equations]
x = "v"
v = "(-k*x - c*v + F) / m"
"""


def _strict(text: str) -> dict:
    def refuse(token):
        raise AssertionError(f"not strict JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def linearized(tmp_path, m: float, k: float, c: float) -> dict:
    path = tmp_path / "msd.toml"
    path.write_text(SPEC.format(m=m, k=k, c=c))
    result = CliRunner().invoke(main, ["linearize", str(path), "--json"])
    assert result.exit_code == 0, result.output
    return _strict(result.stdout)


def test_an_underdamped_pair_is_one_mode_with_the_closed_form_damping_and_frequency(tmp_path):
    m, k, c = 2.0, 8.0, 1.2
    data = linearized(tmp_path, m, k, c)
    zeta, wn = c / (2 * math.sqrt(k * m)), math.sqrt(k / m)
    (mode,) = data["modes"]
    assert mode["damping_ratio"] == pytest.approx(zeta, rel=1e-12)
    assert mode["natural_frequency"] == pytest.approx(wn, rel=1e-12)
    assert mode["time_constant"] == pytest.approx(1 / (zeta * wn), rel=1e-12)
    lam = max(np.linalg.eigvals(np.array(data["A"])), key=lambda z: z.imag)
    assert mode["eigenvalue"] == pytest.approx([lam.real, lam.imag], rel=1e-12)
    assert mode["eigenvalue"][1] > 0
    assert sorted(mode["dominant_states"]) == ["v", "x"]
    assert data["stable"] is True and data["stability"] == "stable"


def test_an_overdamped_system_has_two_real_modes_with_the_roots_time_constants(tmp_path):
    m, k, c = 1.0, 2.0, 5.0
    data = linearized(tmp_path, m, k, c)
    roots = sorted(np.roots([m, c, k]).real, key=abs)  # m s^2 + c s + k = 0
    assert [md["eigenvalue"] for md in data["modes"]] == [
        pytest.approx([r, 0.0], abs=1e-12) for r in roots
    ]
    assert [md["time_constant"] for md in data["modes"]] == pytest.approx([-1 / r for r in roots])
    assert [md["damping_ratio"] for md in data["modes"]] == [1.0, 1.0]


def test_negative_damping_is_unstable_with_a_negative_time_constant(tmp_path):
    data = linearized(tmp_path, 1.0, 4.0, -0.4)
    (mode,) = data["modes"]
    assert data["stable"] is False and data["stability"] == "unstable"
    assert mode["damping_ratio"] == pytest.approx(-0.4 / (2 * math.sqrt(4.0)))
    assert mode["time_constant"] < 0


def test_a_free_mass_has_an_integrator_mode_with_null_time_constant_and_damping(tmp_path):
    """k = 0: eigenvalues 0 and -c/m. The zero mode is the position's, the other the velocity's
    (left and right eigenvectors [1, 0] and [1, -m/c]; [0, 1] and [c/m, 1] by hand)."""
    data = linearized(tmp_path, 2.0, 0.0, 0.5)
    zero, damped = data["modes"]
    assert zero == {"eigenvalue": [0.0, 0.0], "damping_ratio": None, "natural_frequency": 0.0,
                    "time_constant": None, "dominant_states": ["x"]}  # fmt: skip
    assert damped["time_constant"] == pytest.approx(2.0 / 0.5)
    assert damped["dominant_states"] == ["v"]
    assert data["stable"] is False and data["stability"] == "marginal"


def test_a_jordan_block_reads_its_dominant_state_from_the_eigenvector():
    analysis = modes(np.array([[0.0, 1.0], [0.0, 0.0]]), ["x", "u"])
    assert [md.dominant_states for md in analysis.modes] == [("x",), ("x",)]
    assert analysis.stability == "marginal"


def test_pairs_and_real_modes_of_a_block_matrix_are_counted_once_each():
    pair = np.array([[-0.1, 3.0], [-3.0, -0.1]])
    A = np.zeros((3, 3))
    A[:2, :2], A[2, 2] = pair, -7.0
    analysis = modes(A, ["a", "b", "c"])
    assert [md.eigenvalue for md in analysis.modes] == [
        pytest.approx(complex(-0.1, 3.0)),
        pytest.approx(complex(-7.0, 0.0)),
    ]
    assert analysis.modes[1].dominant_states == ("c",)
    assert analysis.stable


def test_a_matrix_of_the_wrong_shape_or_with_a_nan_is_refused():
    with pytest.raises(ModelgenError, match="names 3 states"):
        modes(np.eye(2), ["a", "b", "c"])
    with pytest.raises(ModelgenError, match="finite"):
        modes(np.array([[math.nan]]), ["a"])


def test_linearize_prints_the_modes_and_the_verdict(tmp_path):
    path = tmp_path / "msd.toml"
    path.write_text(SPEC.format(m=1.0, k=4.0, c=0.4))
    result = CliRunner().invoke(main, ["linearize", str(path)])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    row = next(line for line in lines if "+/-" in line)
    assert row.split()[:4] == ["-0.2", "+/-", "1.99j", "0.1"]  # zeta = 0.4 / (2 sqrt 4)
    assert lines[-1].startswith("stable:")
