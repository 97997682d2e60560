"""A scenario's plant in an ocean current: ``[environment] current`` and ``--vary-current``.

The toy scenario (the plug-in recipe's filtered PD on the lateral 2-DOF model) gets a current;
its plant is then the catalog model derived in it, its controllers are designed in still water.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from modelgen.cli import main
from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError
from modelgen.model.catalog import catalog_model_in_current, get_model
from modelgen.verify.sweep.sampling import current_variations

TOY = Path(__file__).parent / "toy"
PLANT = "[plant]\n"


@pytest.fixture(autouse=True)
def _toy_kind(monkeypatch):
    # the toy kind is registered for these tests only (the registry is process-wide)
    from modelgen.controllers import registry

    registry.case_kinds()
    monkeypatch.setattr(registry, "_KINDS", dict(registry._KINDS))
    registry.load_plugin(TOY / "filtered_pd.py")


def toy_in(tmp_path: Path, environment: str) -> Path:
    text = (TOY / "toy-pd.toml").read_text()
    assert PLANT in text
    path = tmp_path / "toy-pd.toml"
    path.write_text(text.replace(PLANT, f"[environment]\n{environment}\n\n{PLANT}", 1))
    return path


def test_the_plant_is_in_the_current_and_the_design_in_still_water(tmp_path):
    sc = load_scenario(toy_in(tmp_path, "current = { speed = 0.1, direction = 45 }"))
    assert sc.current == ("general", 0.1, math.pi / 4)
    assert sc.model() == catalog_model_in_current("auv_lateral_2dof", "general")
    assert sc.design_model() == get_model("auv_lateral_2dof")
    p = dict(zip((s.name for s in sc.model().parameters), sc.parameter_vector(sc.model()),
                 strict=True))  # fmt: skip
    assert (p["V_c"], p["beta_c"], p["alpha_c"]) == (0.1, math.pi / 4, 0.0)
    assert "V_c" not in sc.design_context().parameter_values
    assert any("designed in still water" in note for note in sc.notes)


@pytest.mark.parametrize(
    ("environment", "key", "message"),
    [
        ("current = { speed = -0.1, direction = 0 }", "current", "speed must be finite and >= 0"),
        ("current = { speed = inf, direction = 0 }", "current", "speed must be finite"),
        ("current = { speed = 0.1, direction = nan }", "current", "direction must be finite"),
        ('current = { speed = 0.1, direction = 0, unit = "m" }', "current",
         "unit must be an angle unit"),
        ("current = { speed = 0.1 }", "current", "direction: missing"),
        ('current = { speed = 0.1, direction = 0, model = "x" }', "current",
         "must be one of general, horizontal"),
        ("wind = 3", "wind", "unknown key"),
    ],
)  # fmt: skip
def test_a_bad_current_is_one_line_naming_file_line_and_key(tmp_path, environment, key, message):
    path = toy_in(tmp_path, environment)
    with pytest.raises(ModelgenError) as err:
        load_scenario(path)
    text = str(err.value)
    line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if t.startswith(key))
    assert "\n" not in text and message in text
    assert text.startswith(f"toy-pd.toml:{line}: [environment] {key}")


def test_a_body_frame_scenario_model_keeping_the_heading_is_refused(tmp_path):
    text = (TOY / "toy-pd.toml").read_text().replace('"auv_lateral_2dof"', '"auv_body_3dof"')
    path = tmp_path / "toy-pd.toml"
    path.write_text(text.replace(PLANT, "[environment]\ncurrent = { speed = 0.1, direction = 0 }"
                                        f"\n\n{PLANT}", 1))  # fmt: skip
    with pytest.raises(ModelgenError, match=r"\[environment\] current: .*depends on psi"):
        load_scenario(path)


def test_vary_current_is_vary_on_v_c_and_beta_c_in_radians():
    got = current_variations(("speed=uniform(0,0.2)", "direction=+-30", "direction=+-10%",
                              "direction=normal(90,10)"))  # fmt: skip
    assert got == ("V_c=uniform(0,0.2)", f"beta_c=+-{math.radians(30)!r}", "beta_c=+-10%",
                   f"beta_c=normal({math.radians(90)!r},{math.radians(10)!r})")  # fmt: skip
    with pytest.raises(ModelgenError, match="^--vary-current 'heading=1': expected speed="):
        current_variations(("heading=1",))


def test_a_sweep_over_the_current_runs_and_the_current_changes_the_loop(tmp_path):
    path = toy_in(tmp_path, "current = { speed = 0.05, direction = 0 }")
    out = {}
    for name, vary in (("current", ["--vary-current", "speed=uniform(0.2,0.3)"]),
                       ("still", ["--vary", "V_c=uniform(0,1e-9)"])):  # fmt: skip
        table, summary = tmp_path / f"{name}.csv", tmp_path / f"{name}.json"
        args = ["sweep", str(path), "--plugin", str(TOY / "filtered_pd.py"), "--case", "pd",
                "--samples", "2", *vary, "--workers", "0", "--backend", "numpy",
                "--table", str(table), "--format", "csv", "--json", str(summary)]  # fmt: skip
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 0, r.output
        out[name] = json.loads((tmp_path / f"{name}.json").read_text())
    assert "param:V_c" in (tmp_path / "current.csv").read_text().splitlines()[0]
    iae = {k: v["metrics"]["iae"]["max"] for k, v in out.items()}
    # the current's force on the lateral model is its damping, D nu_c = 0.05 kg/s * 0.25 m/s
    # ~ 0.0125 N against a PD with kp = 40: small, but far above the loop's rounding
    assert abs(iae["current"] - iae["still"]) > 1e-5 * iae["still"]
