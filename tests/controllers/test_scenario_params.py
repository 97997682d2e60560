"""A scenario's plant parameters: a parameter set, or a table over one, through the model
layer's checks (finite numbers, known names, no new physical violation)."""

from __future__ import annotations

from pathlib import Path

import pytest

from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError
from modelgen.model.params import load_parameter_set

TOY = Path(__file__).parents[1] / "verify" / "toy" / "toy-pd.toml"


def _with_params(tmp_path: Path, params: str) -> Path:
    text = TOY.read_text()
    assert 'params = "thesis-5.7"' in text
    path = tmp_path / "toy-pd.toml"
    path.write_text(text.replace('params = "thesis-5.7"', f"params = {params}"))
    return path


@pytest.fixture(autouse=True)
def _toy_kind(monkeypatch):
    # the toy kind is registered for these tests only (the registry is process-wide)
    from modelgen.controllers import registry

    registry.case_kinds()
    monkeypatch.setattr(registry, "_KINDS", dict(registry._KINDS))
    registry.load_plugin(TOY.parent / "filtered_pd.py")


def test_a_parameter_set_gives_every_parameter_of_the_model():
    sc = load_scenario(TOY)
    with pytest.warns(UserWarning, match="thesis-5.7"):
        shipped = load_parameter_set("thesis-5.7").values
    assert sc.parameter_values == {k: shipped[k] for k in sc.parameter_values}
    assert list(sc.parameter_vector(sc.model())) == [shipped[s.name]
                                                     for s in sc.model().parameters]
    assert any("thesis-5.7" in note for note in sc.notes)  # its documented unphysical warning


def test_a_table_overrides_its_base_set(tmp_path):
    sc = load_scenario(_with_params(tmp_path, '{ base = "thesis-5.7", m = 60.0 }'))
    assert sc.parameter_values["m"] == 60.0


@pytest.mark.parametrize(("table", "message"), [
    ('{ base = "thesis-5.7", mm = 60.0 }', r"params: unknown parameter of model "
                                           r"auv_lateral_2dof 'mm' \(did you mean 'm'\?\)"),
    ('{ base = "thesis-5.7", m = nan }', r"params m: value must be finite"),
    ('{ base = "thesis-5.7", m = -1.0 }', r"params: unphysical: .*mass m = -1 must be > 0"),
    ('{ base = "thesis-5.7", X_u = 3.0 }', r"params: unphysical: damping derivative X_u = 3"),
    ('{ m = 60.0 }', r"params: no value for B, W, X_u"),
    ('"no-such-set"', r"params: .*no-such-set"),
])
def test_bad_parameters_name_the_file_and_key(tmp_path, table, message):
    with pytest.raises(ModelgenError, match=r"toy-pd.toml:\d+: \[scenario\] " + message):
        load_scenario(_with_params(tmp_path, table))
