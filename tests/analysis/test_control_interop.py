"""python-control interoperation: a linearisation as a named control.StateSpace, and as the
Python that builds it (``modelgen linearize --format python-control``)."""

from __future__ import annotations

import json
import sys

import control  # in the test extra: CI fails loudly without it
import numpy as np
import pytest
from click.testing import CliRunner

from modelgen.analysis.linearize import linearize, resolve_parameter_values
from modelgen.cli import main
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model

POINT = {"p": 3.5, "q": 1.2, "w": 5.3}


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_statespace_has_the_matrices_and_the_model_names():
    model = get_model("auv_body_3dof_output")
    local = linearize(model, POINT)
    ss = local.to_statespace()
    num = local.numeric()
    assert isinstance(ss, control.StateSpace)
    np.testing.assert_array_equal(ss.A, num["A"])
    np.testing.assert_array_equal(ss.B, num["B"])
    np.testing.assert_array_equal(ss.C, num["C"])
    np.testing.assert_array_equal(ss.D, np.zeros((2, 2)))
    assert ss.state_labels == [s.name for s in model.states]
    assert ss.input_labels == [s.name for s in model.inputs]
    assert ss.output_labels == list(model.outputs)
    assert ss.name == "auv_body_3dof_output"


def test_disturbances_follow_the_inputs_as_columns_of_E():
    local = linearize(get_model("auv_body_3dof"), POINT)
    ss = local.to_statespace(disturbances=True)
    assert ss.input_labels == ["tau_p", "tau_w", "xi"]
    np.testing.assert_array_equal(ss.B[:, 2], local.numeric()["E"][:, 0])


def test_printed_python_builds_the_same_system_exactly():
    result = run("linearize", "auv_lateral_2dof", "--format", "python-control")
    assert result.exit_code == 0, result.output
    namespace: dict = {}
    exec(result.stdout, namespace)  # the printed program is the product under test
    built = namespace["sys"]
    model = get_model("auv_lateral_2dof")
    with pytest.warns(Warning):  # the default set thesis-5.7 carries its errata warning
        expected = linearize(model, None, resolve_parameter_values(model, None, False))
    want = expected.to_statespace()
    for key in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(built, key), getattr(want, key))
    assert (built.state_labels, built.input_labels, built.output_labels) == (
        want.state_labels, want.input_labels, want.output_labels)  # fmt: skip


def test_format_json_is_the_json_flag():
    args = ("linearize", "auv_body_3dof", "--at", "p=3.5,q=1.2,w=5.3")
    by_flag, by_format = run(*args, "--json"), run(*args, "--format", "json")
    assert by_flag.exit_code == by_format.exit_code == 0
    assert json.loads(by_flag.stdout) == json.loads(by_format.stdout)
    assert run(*args, "--format", "text").stdout == run(*args).stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [(("--format", "yaml"), "'yaml' is not one of"),
     (("--format", "text", "--json"), "contradict")],
)  # fmt: skip
def test_bad_format_is_one_line_error(args, needle):
    result = run("linearize", "auv_body_3dof", *args)
    assert result.exit_code != 0 and needle in result.output
    assert "Traceback" not in result.output and result.stdout.count("\n") <= 1


def test_missing_python_control_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)  # import control now raises ImportError
    local = linearize(get_model("auv_body_3dof"), POINT)
    with pytest.raises(ModelgenError, match=r"pip install 'modelgen\[control\]'"):
        local.to_statespace()
    result = run("linearize", "auv_body_3dof", "--format", "python-control")
    assert result.exit_code == 1 and "modelgen[control]" in result.output
    assert len(result.output.strip().splitlines()) == 1 and "import" not in result.stdout
