"""Names in one place: model names that collide with the output or with standard headers and
modules are refused; the generated functions are named as modelgen.codegen.names spells them."""

from __future__ import annotations

from pathlib import Path

import pytest

from modelgen.codegen.build import BuildOptions, run_build
from modelgen.codegen.names import reserved_reason
from modelgen.errors import ModelgenError
from modelgen.model.catalog import model_names

SPEC = """\
name = "{name}"
states = ["x"]
inputs = ["u"]
[equations]
x = "-x + u"
"""


@pytest.mark.parametrize(
    "name, reason",
    [
        ("main", "a file or folder that modelgen build writes"),
        ("controllers", "a file or folder that modelgen build writes"),
        ("math", "shadow the C standard header <math.h>"),
        ("stdio", "shadow the C standard header <stdio.h>"),
        ("numpy", "shadow the Python module 'numpy'"),
        ("json", "shadow the Python module 'json'"),
    ],
)
def test_a_reserved_name_is_refused_with_the_reason_and_nothing_is_written(name, reason, tmp_path):
    spec = tmp_path / f"{name}.toml"
    spec.write_text(SPEC.format(name=name))
    out = tmp_path / "gen"
    with pytest.raises(ModelgenError, match=f"model name '{name}' is reserved: .*{reason}"):
        run_build(BuildOptions(out_dir=out, models=(str(spec),), use_cache=False))
    assert not out.exists()


def test_ordinary_and_catalog_names_are_not_reserved():
    for name in (*model_names(), "toy", "mathx", "my_numpy"):
        assert reserved_reason(name) is None


def test_the_committed_modules_define_the_functions_names_py_spells():
    """Each committed model defines its standard functions (and prepare, when its parameters
    are prepared) under the names of modelgen.codegen.names, in every backend it holds."""
    import json

    from modelgen.codegen.backends import build_backends, get_backend, written_backends
    from modelgen.codegen.names import PREPARE
    from modelgen.codegen.standard import standard_function_names
    from modelgen.model.catalog import get_model

    root = Path(__file__).resolve().parents[2] / "generated"
    manifest = json.loads((root / "manifest.json").read_text())["models"]
    for name, entry in manifest.items():
        want = set(standard_function_names(get_model(name)))
        assert set(entry["functions"]) - {PREPARE} == want, name
        assert set(build_backends()) <= set(written_backends(root / name, name, sorted(want)))
        text = (root / name / get_backend("numpy").files(name, sorted(want))[0]).read_text()
        assert all(f"\ndef {f}(" in text for f in entry["functions"]), name


@pytest.mark.parametrize("scenario", ["thesis-3.5", "thesis-appD"])
def test_reference_functions_are_named_by_names_py(scenario):
    """A reference ODE gives s and J_s s; a reference of t gives r and its derivatives, each
    named by reference_function(k)."""
    from modelgen.codegen.controllers import reference_functions
    from modelgen.codegen.names import REFERENCE_DDOT, REFERENCE_RHS, reference_function
    from modelgen.controllers.scenario import load_scenario
    from modelgen.controllers.signals import MAX_ORDER

    sc = load_scenario(scenario)
    names = [f.name for f in reference_functions(sc)]
    if sc.reference_t is None:
        assert names == [REFERENCE_RHS, REFERENCE_DDOT]
    else:
        assert names == [reference_function(k) for k in range(MAX_ORDER + 1)]
        assert reference_function(2) == "reference_2"  # the generated C and numpy spell it so
