"""The trim check: at rest with zero input a vehicle file's non-zero g(0) is a warning naming
the force, its key and a hint, or an error when the file declares [vehicle] trimmed = true."""

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.fossen import ETA, restoring_forces, symbol
from modelgen.model.vehicle import TrimWarning, read_vehicle, trim_findings

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "thesis_auv.toml"
TEXT = EXAMPLE.read_text()
R_B = "r_B = { value = [0.0, 0.0, -0.01]"
BUOYANCY = "B = { value = 41.9868"


def variant(tmp_path: Path, text: str, name: str = "auv.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def off_trim(trimmed: bool = False) -> str:
    """The thesis AUV with r_B 5 cm forward and 2 cm to starboard of G and B = 42.5 N."""
    text = TEXT.replace(R_B, "r_B = { value = [0.05, 0.02, -0.01]").replace(
        BUOYANCY, "B = { value = 42.5"
    )
    return text.replace('name = "thesis_auv"', 'name = "thesis_auv"\ntrimmed = true') if trimmed \
        else text  # fmt: skip


def g_at_rest(values: dict[str, float]) -> np.ndarray:
    """Fossen's g(eta) at eta = 0 with the values substituted: the reference for the check."""
    g = restoring_forces().xreplace({s: 0 for s in ETA})
    return np.array(g.xreplace({symbol(k): v for k, v in values.items()}), dtype=float).ravel()


def test_each_non_zero_entry_of_g0_is_one_finding_with_the_net_force_and_a_hint():
    values = {"W": 41.9868, "B": 42.5, "xg": 0.0, "yg": 0.0, "zg": 0.0,
              "xb": 0.05, "yb": 0.02, "zb": -0.01}  # fmt: skip
    found = trim_findings(values)
    g0 = g_at_rest(values)
    assert [f.force[0] for f in found] == ["Z", "K", "M"]
    assert [f.g0 for f in found] == pytest.approx([g0[2], g0[3], g0[4]], rel=1e-12)
    # by hand: W - B = -0.5132 N (it rises), x_B B = 2.125 N m nose up, -y_B B = -0.85 N m
    assert [-f.g0 for f in found] == pytest.approx([41.9868 - 42.5, -0.02 * 42.5, 0.05 * 42.5])
    assert [f.hint for f in found] == ["W != B: buoyant, it rises", "y_B != y_G", "x_B != x_G"]
    assert g0[[0, 1, 5]].tolist() == [0.0, 0.0, 0.0]  # surge, sway, yaw: nothing at rest


def test_a_vertical_offset_or_equal_moments_are_in_trim():
    """z_B above z_G is the righting arm, not a trim error; W x_G = B x_B balances."""
    assert trim_findings({"W": 10.0, "B": 10.0, "xg": 0.1, "yg": 0.0, "zg": 0.02,
                          "xb": 0.1, "yb": 0.0, "zb": -0.01}) == []  # fmt: skip
    assert trim_findings({"W": 10.0, "B": 20.0, "xg": 0.2, "yg": 0.0, "zg": 0.0,
                          "xb": 0.1, "yb": 0.0, "zb": 0.0})[1:] == []  # fmt: skip


def test_a_moment_from_w_not_b_with_the_cg_off_the_origin_names_w_and_b():
    (z, m) = trim_findings({"W": 10.0, "B": 12.0, "xg": 0.1, "yg": 0.0, "zg": 0.0,
                            "xb": 0.1, "yb": 0.0, "zb": 0.0})  # fmt: skip
    assert m.force.startswith("M") and m.hint == "W != B, CG off the origin"


def test_reading_a_file_out_of_trim_warns_once_per_finding_naming_file_line_and_key(tmp_path):
    path = variant(tmp_path, off_trim())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        read_vehicle(path)
        read_vehicle(path)  # a command reads its file more than once: still one warning each
    messages = [str(w.message) for w in caught if w.category is TrimWarning]
    assert len(messages) == 3
    line_b = next(n for n, t in enumerate(off_trim().splitlines(), 1) if t.startswith("B ="))
    assert messages[0].startswith(f"{path}:{line_b}: rigid_body.B: out of trim at rest: net Z")
    assert all(re.match(rf"{re.escape(str(path))}:\d+: rigid_body\.r_G: ", m) for m in messages[1:])


def test_a_file_that_declares_itself_trimmed_is_an_error_naming_the_key(tmp_path):
    path = variant(tmp_path, off_trim(trimmed=True))
    with pytest.raises(ModelgenError, match=r"auv\.toml:\d+: rigid_body\.B: \[vehicle\] trimmed = "
                       r"true, but out of trim at rest: net Z .*; net K .*; net M "):  # fmt: skip
        read_vehicle(path)


def test_a_trimmed_vehicle_reads_silently_and_trimmed_must_be_a_boolean(tmp_path):
    text = TEXT.replace('name = "thesis_auv"', 'name = "thesis_auv"\ntrimmed = true')
    with warnings.catch_warnings():
        warnings.simplefilter("error", TrimWarning)
        read_vehicle(variant(tmp_path, text))
    with pytest.raises(ModelgenError, match=r"vehicle\.trimmed: must be true or false"):
        read_vehicle(variant(tmp_path, text.replace("trimmed = true", 'trimmed = "yes"'), "b.toml"))


def test_the_message_reads_net_force_formula_value_and_hint():
    """Floats from the file (never SymPy numbers) in one readable line."""
    (z,) = trim_findings({"W": 2.0, "B": 1.0, "xg": 0.0, "yg": 0.0, "zg": 0.0,
                          "xb": 0.0, "yb": 0.0, "zb": 0.0})  # fmt: skip
    assert isinstance(z.g0, float) and not isinstance(z.g0, sp.Basic)
    assert z.message() == "net Z (heave force) = W - B = 1 N (g(0) has -1; W != B: heavier " \
        "than buoyant, it sinks)"  # fmt: skip
