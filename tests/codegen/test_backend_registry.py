"""The backend registry: a plug-in file adds a backend that `modelgen build --backend` writes
(no library file changed), unknown and duplicate names are refused in one line, and what a
plain build writes is what the registry declares."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.codegen.backends import (
    BACKENDS,
    build_backends,
    get_backend,
    loop_backends,
    register_backend,
)
from modelgen.codegen.standard import STANDARD_FUNCTIONS
from modelgen.errors import ModelgenError

ROOT = Path(__file__).resolve().parents[2]

TOY_PLUGIN = '''
"""A toy backend: one text file per module listing its functions."""
from modelgen.codegen.backends import BackendConfig, register_backend
from modelgen.codegen.templating import render


class Toy:
    name = "toy"
    title = "a list of the module's functions"
    config_class = BackendConfig
    printer = object
    functions = {}
    template_folder = "toy"
    language = "toy"
    suffixes = (".toy",)
    escaper = staticmethod(lambda text: text.replace("\\n", " "))
    generation_tool = None
    tool = None
    loop = False

    def generate(self, request):
        names = [p.function.name for p in request.programs]
        text = render("toy/module.toy.jinja", {"module": request.name, "names": names},
                      request.templates)
        return {f"{request.name}.toy": text}

    def files(self, module, functions):
        return (f"{module}.toy",)

    def load(self, source_dir, module, functions, workdir, *, precision, compilers):
        return {"toy": "the toy backend cannot be evaluated"}


register_backend(Toy())
'''


def _modelgen(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "modelgen", *args], cwd=cwd,
                          capture_output=True, text=True, check=False,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})  # fmt: skip


def test_a_plugin_file_adds_a_backend_that_build_writes(tmp_path):
    (tmp_path / "toy_backend.py").write_text(TOY_PLUGIN)
    (tmp_path / "tpl" / "toy").mkdir(parents=True)
    (tmp_path / "tpl" / "toy" / "module.toy.jinja").write_text(
        "{{ module }}:{% for n in names %} {{ n }}{% endfor %}\n"
    )
    args = ["--plugin", "toy_backend.py", "--backend", "toy", "--templates", "tpl"]
    run = _modelgen("build", *args, "--model", "auv_body_3dof", "--out", "out", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    text = (tmp_path / "out" / "auv_body_3dof" / "auv_body_3dof.toy").read_text()
    assert text.strip() == "auv_body_3dof: " + " ".join(STANDARD_FUNCTIONS)
    files = json.loads((tmp_path / "out" / "manifest.json").read_text())["models"]
    assert list(files["auv_body_3dof"]["files"]) == ["auv_body_3dof/auv_body_3dof.toy"]
    assert not list((tmp_path / "out").rglob("*.c"))  # only the named backend's files


def test_an_unknown_backend_is_one_line_and_writes_nothing(tmp_path):
    run = _modelgen("build", "--backend", "fortran", "--out", "out", cwd=tmp_path)
    assert run.returncode != 0
    assert run.stderr.strip().count("\n") == 0
    assert "unknown backend 'fortran'" in run.stderr and all(n in run.stderr for n in BACKENDS)
    assert not (tmp_path / "out").exists()


def test_a_backend_subset_into_generated_is_refused_in_one_line(tmp_path):
    # generated/ holds every backend's files: a subset there would drop the others' (--check,
    # so that a regression reports stale files instead of rewriting the repository's tree)
    args = ["--backend", "matlab", "--model", "auv_body_3dof", "--check"]
    run = _modelgen("build", *args, cwd=tmp_path)
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0 and "give --out DIR" in run.stderr


def test_a_name_already_taken_is_refused_naming_both():
    c = get_backend("c")
    taken = r"backend 'c' from a plug-in is already registered by .*c\.backend"
    with pytest.raises(ModelgenError, match=taken):
        register_backend(c, origin="a plug-in")
    assert BACKENDS["c"] is c


def test_generated_holds_every_backend_a_plain_build_writes():
    """generated/ (committed, checked by `modelgen build --check`) has each build backend's
    files for every model in its manifest."""
    manifest = json.loads((ROOT / "generated" / "manifest.json").read_text())
    for name, entry in manifest["models"].items():
        functions = list(entry["functions"])
        for backend in build_backends():
            for f in get_backend(backend).files(name, [f for f in functions if f != "prepare"]):
                assert f"{name}/{f}" in entry["files"], (backend, f)


def test_loop_backends_are_registered_backends_that_run_loops():
    assert set(loop_backends()) <= set(BACKENDS)
    assert all(get_backend(n).loop for n in loop_backends())
