"""The MATLAB/Octave backend: its vectorised .m functions agree with the 40-digit reference in
Octave (one process per check batch), a wrong one fails, each carries a help block documenting
its arguments, hostile text stays in comments, and a name MATLAB cannot call is refused."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
import sympy as sp

from modelgen.codegen.backends.matlab import MAX_NAME, generate_matlab
from modelgen.codegen.backends.matlab import backend as matlab_backend
from modelgen.codegen.function import Argument, Layout, Output, SymbolicFunction
from modelgen.codegen.render import render_model
from modelgen.codegen.standard import STANDARD_FUNCTIONS, model_functions
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model
from modelgen.verify.equivalence import check_module

a, b, c = sp.symbols("a b c", real=True)
P = Argument.symmetric("P", 2)
#: a vector and a packed symmetric input, a matrix and a vector output, hostile text in the doc
FN = SymbolicFunction(
    "demo",
    (Argument.vector("x", (a, b, c), "state"), P),
    (Output("J", sp.Matrix([[a * b, sp.sin(c)], [1 / a, sp.Max(a, b)]]), Layout.MATRIX, "J"),
     Output("y", sp.Matrix([P.flat[0] * a + P.flat[2] ** 2, sp.sqrt(b * b + 1)]), doc="y")),
    "demo %}\n%{ function evil\nexit(3)\u2028exit(4)",
)  # fmt: skip


def _require_octave() -> None:
    if shutil.which("octave-cli") is None:
        pytest.skip("octave-cli is not installed (.ci/run installs Debian's octave package)")


def _write(files: dict[str, str], folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for rel, text in files.items():
        (folder / Path(rel).name).write_text(text)
    return folder


def test_a_model_agrees_with_the_reference_in_one_octave_run(tmp_path, monkeypatch):
    _require_octave()
    model = get_model("auv_earth_4dof")
    src = _write(render_model(model, backends=("matlab",)).files, tmp_path / "m")
    assert (src / "auv_earth_4dof_prepare.m").is_file()  # the parameters' prepared entries
    names = [f for f in STANDARD_FUNCTIONS if f != "rhs_jac_u" or model.inputs]
    runs = []
    real_run = subprocess.run
    monkeypatch.setattr(matlab_backend.subprocess, "run",
                        lambda *a, **k: runs.append(a) or real_run(*a, **k))  # fmt: skip
    results = check_module(src, model.name, model_functions(model, names), tmp_path / "w",
                           model=model, compilers=(), backends=("matlab",))  # fmt: skip
    assert [r.function for r in results] == names
    assert all(r.passed and r.points > 0 and r.implementation == "matlab" for r in results)
    assert len(runs) == 1  # every function and point in one octave-cli process


def test_a_wrong_m_function_fails(tmp_path):
    _require_octave()
    src = _write(generate_matlab("mod", [FN]), tmp_path)
    (res,) = check_module(src, "mod", [FN], tmp_path / "w", compilers=(), backends=("matlab",))
    assert res.passed, res.message
    path = src / "mod_demo.m"
    path.write_text(path.read_text().replace("y(2, :) = ", "y(2, :) = 1.000001*"))
    (res,) = check_module(src, "mod", [FN], tmp_path / "w", compilers=(), backends=("matlab",))
    assert not res.passed and res.worst_output == "y" and res.worst_error > 1e-12


def test_the_help_block_documents_every_argument_and_keeps_hostile_text_in_comments(tmp_path):
    _require_octave()
    src = _write(generate_matlab("mod", [FN]), tmp_path)
    run = subprocess.run(["octave-cli", "--no-init-file", "--quiet", "--eval",
                          f"addpath('{src}'); help mod_demo"],
                         capture_output=True, text=True, check=True)  # fmt: skip
    help_text = run.stdout
    for arg in ("x: 3 x N", "x(1) = a", "P: 3 x N", "packed upper triangle",
                "J: 2 x 2 x N", "y: 2 x N", "status: 1 x N"):  # fmt: skip
        assert arg in help_text, arg
    assert "<U+2028>exit(4)" in help_text  # escaped; the wrapped doc's newlines are spaces
    text = (src / "mod_demo.m").read_text()
    assert not any(line.startswith(("exit", "%{")) for line in text.splitlines())


def test_a_name_matlab_cannot_call_is_refused_naming_the_model():
    model = get_model("auv_body_3dof")
    long = model.replace(name="m" * (MAX_NAME - len("_rhs")))
    with pytest.raises(ModelgenError, match=rf"model '{long.name}'.*over MATLAB's {MAX_NAME}"):
        render_model(long, backends=("matlab",))
    # without the matlab backend the same model builds
    assert render_model(long, backends=("c",)).files


def test_a_missing_octave_is_a_failed_check_naming_its_package(tmp_path, monkeypatch):
    import modelgen.codegen.backends as backends

    src = _write(generate_matlab("mod", [FN]), tmp_path)
    monkeypatch.setattr(backends.shutil, "which", lambda _: None)
    (res,) = check_module(src, "mod", [FN], tmp_path / "w", compilers=(), backends=("matlab",))
    assert not res.passed and res.implementation == "matlab"
    assert res.message == "octave-cli not found (Debian package octave): not checked"
