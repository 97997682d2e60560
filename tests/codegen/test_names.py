"""Model names that collide with the output or with standard headers and modules are refused."""

from __future__ import annotations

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
