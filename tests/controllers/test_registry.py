"""The registries: case kinds (built-in and plug-in) and the T-S models by name."""

from __future__ import annotations

import tomllib

import pytest

from modelgen.analysis.fuzzy import THESIS_FUZZY_MODELS
from modelgen.controllers.registry import (
    FUZZY_MODELS,
    case_kind,
    case_kinds,
    fuzzy_model,
    load_plugin,
)
from modelgen.errors import ModelgenError
from modelgen.resources import scenarios_dir


def test_the_built_in_kinds_are_found_without_a_list():
    assert {"rde_tracking", "pdc"} <= set(case_kinds())
    assert case_kind("pdc").kind == "pdc"
    with pytest.raises(ModelgenError, match=r"unknown case kind 'nope' \(known: .*pdc"):
        case_kind("nope")


def test_fuzzy_models_come_from_the_analysis_layer_by_name():
    assert FUZZY_MODELS == tuple(THESIS_FUZZY_MODELS)
    # every T-S model a shipped scenario names is there (the file, read as plain TOML)
    named = {tomllib.loads(p.read_text())["scenario"].get("fuzzy_model")
             for p in scenarios_dir().glob("*.toml")}  # fmt: skip
    assert "thesis-3.5" in named and named - {None} <= set(FUZZY_MODELS)
    assert fuzzy_model("thesis-3.5").rule_base.n_rules == 27
    with pytest.raises(ModelgenError, match="unknown fuzzy model 'x'"):
        fuzzy_model("x")


def test_a_plugin_must_be_a_python_file_that_registers_a_kind(tmp_path):
    with pytest.raises(ModelgenError, match="is not a Python file"):
        load_plugin(tmp_path / "missing.py")
    empty = tmp_path / "empty.py"
    empty.write_text("x = 1\n")
    with pytest.raises(ModelgenError, match="registers no case kind"):
        load_plugin(empty)
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(ModelgenError, match="plug-in broken.py: RuntimeError: boom"):
        load_plugin(broken)


def test_two_classes_cannot_take_one_kind(tmp_path):
    clash = tmp_path / "clash.py"
    clash.write_text(
        "from modelgen.controllers import register_kind\n"
        "from modelgen.controllers.pdc import PDCController\n"
        "@register_kind\nclass Other(PDCController):\n    kind = 'pdc'\n"
    )
    with pytest.raises(ModelgenError, match="case kind 'pdc' is registered twice"):
        load_plugin(clash)
