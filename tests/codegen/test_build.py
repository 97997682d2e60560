"""`modelgen build`: determinism, --check, the cache, atomic failure, bad input, C integration."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.codegen.backends import build_backends, get_backend
from modelgen.codegen.build import (
    BuildOptions,
    check_build,
    render_model,
    run_build,
)
from modelgen.codegen.compile import FLOAT_FLAGS
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model, model_names
from modelgen.model.model import Model
from tests.codegen.conftest import example_inputs, require_compiler, run_example

SMALL = ("auv_body_3dof", "auv_earth_4dof")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    """Builds in these tests never touch the repository's .modelgen-cache/."""
    monkeypatch.setenv("MODELGEN_CACHE_DIR", str(tmp_path / "modelgen-cache"))


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    code = "import sys; from modelgen.cli import main; sys.exit(main())"
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        cwd=Path(__file__).resolve().parents[2],
    )


def _files(root: Path, prefix: str = "") -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.relative_to(root).as_posix().startswith(prefix)
    }


def test_builds_are_byte_identical_across_processes_and_hash_seeds(builds, tmp_path):
    """Two fresh builds in separate processes with different hash seeds give the same bytes as
    the session build, for every generated model file."""
    outs = []
    for seed in ("1", "2"):
        out = tmp_path / f"seed{seed}"
        args = ["build", "--no-cache", "--out", str(out)]
        for m in SMALL:
            args += ["--model", m]
        proc = _cli(*args, env={"PYTHONHASHSEED": seed})
        assert proc.returncode == 0, proc.stderr
        outs.append(out)
    manifest = json.loads((builds["double"] / "manifest.json").read_text())
    for m in SMALL:
        a, b, ref = (_files(o / m) for o in (*outs, builds["double"]))
        names = [f for f in manifest["models"][m]["functions"] if f != "prepare"]
        # every build backend's files (the registry's) and C's example main.c
        expected = {f for n in build_backends() for f in get_backend(n).files(m, names)}
        assert a == b == ref and expected | {"main.c"} <= set(a)


def test_fossen_render_is_deterministic_in_process(builds):
    again = render_model(get_model("fossen_6dof"))
    for rel, text in again.files.items():
        assert (builds["double"] / rel).read_text() == text, rel


def test_check_passes_on_fresh_output_and_names_a_hand_edited_file(builds, tmp_path):
    out = tmp_path / "gen"
    shutil.copytree(builds["double"], out)
    ok = _cli("build", "--check", "--out", str(out), "--model", "auv_body_3dof")
    assert ok.returncode == 0, ok.stderr
    edited = out / "auv_body_3dof" / "auv_body_3dof.c"
    edited.write_text(edited.read_text().replace("return 0;", "return 2;", 1))
    bad = _cli("build", "--check", "--out", str(out), "--model", "auv_body_3dof")
    assert bad.returncode == 1
    assert "auv_body_3dof/auv_body_3dof.c" in bad.stderr
    assert "auv_body_3dof/auv_body_3dof.h" not in bad.stderr
    assert "Traceback" not in bad.stderr


def test_check_reports_missing_and_unexpected_files(builds, tmp_path):
    out = tmp_path / "gen"
    shutil.copytree(builds["double"], out)
    (out / "auv_lateral_2dof" / "main.c").unlink()
    (out / "stray.txt").write_text("x")
    cache = tmp_path / "cache"
    stale = check_build(BuildOptions(out_dir=out, cache_dir=cache, use_cache=False))
    assert "auv_lateral_2dof/main.c (missing)" in stale
    assert "stray.txt (not generated)" in stale
    assert len(stale) == 2


def test_no_change_rebuild_uses_the_cache_and_rewrites_nothing(tmp_path):
    opts = BuildOptions(out_dir=tmp_path / "gen", models=SMALL, cache_dir=tmp_path / "cache")
    first = run_build(opts)
    assert first.cached == [] and first.written
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "gen").rglob("*") if p.is_file()}
    second = run_build(opts)
    assert second.written == [] and sorted(second.cached) == sorted(SMALL)
    assert stamps == {p: p.stat().st_mtime_ns for p in stamps}
    # the cache never changes what is generated
    third = run_build(BuildOptions(out_dir=tmp_path / "gen", models=SMALL, use_cache=False))
    assert third.written == []


def test_worker_processes_render_the_same_files_and_skip_what_the_cache_holds(tmp_path,
                                                                             monkeypatch):
    """--jobs changes where modules are rendered, never what: the tree of a two-process build
    equals the one-process build's, and a rebuild the cache holds starts no worker."""
    import modelgen.parallel
    from modelgen.codegen.plan import plan_build

    models = ("auv_body_3dof", "auv_lateral_2dof")
    one = BuildOptions(out_dir=tmp_path / "a", models=models, controllers=("thesis_3_5_pdc",),
                       use_cache=False)  # fmt: skip
    two = BuildOptions(out_dir=tmp_path / "b", models=models, controllers=("thesis_3_5_pdc",),
                       cache_dir=tmp_path / "cache", jobs=2)  # fmt: skip
    seconds: dict = {}
    tree_two, cached = plan_build(two, seconds=seconds)
    assert cached == [] and set(seconds) == {*models, "controllers/thesis_3_5_pdc"}
    assert plan_build(one)[0] == tree_two

    def no_workers(*_args, **_kw):
        raise AssertionError("a cached module was sent to a worker")

    monkeypatch.setattr(modelgen.parallel, "run_in_processes", no_workers)
    tree_again, cached = plan_build(two)
    assert tree_again == tree_two and len(cached) == 3


def test_partial_build_keeps_other_models(tmp_path):
    out = tmp_path / "gen"
    run_build(BuildOptions(out_dir=out, models=SMALL, use_cache=False))
    before = _files(out, "auv_earth_4dof/")
    run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",), precision="float",
                           use_cache=False))  # fmt: skip
    assert _files(out, "auv_earth_4dof/") == before
    assert "typedef float" in (out / "auv_body_3dof" / "auv_body_3dof.h").read_text()
    assert "auv_earth_4dof" in (out / "modelgen.mk").read_text()


def test_failed_build_leaves_previous_output_untouched(tmp_path):
    out = tmp_path / "gen"
    run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",), use_cache=False))
    before = _files(out)
    broken = tmp_path / "tmpl" / "c"
    broken.mkdir(parents=True)
    (broken / "source.c.jinja").write_text("{{ no_such_variable }}")
    with pytest.raises(ModelgenError, match="auv_body_3dof.*no_such_variable"):
        run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",),
                               templates=tmp_path / "tmpl", use_cache=False))  # fmt: skip
    assert _files(out) == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == [".gen.lock"]


def test_rebuild_swaps_the_folder_in_and_leaves_no_temporaries(tmp_path):
    """A changed rebuild replaces the folder (an atomic exchange where Linux offers it) and
    leaves no temporary or old sibling behind."""
    from modelgen.codegen.outdir import exchange

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "f").write_text("A"), (b / "f").write_text("B")
    if exchange(a, b):
        assert ((a / "f").read_text(), (b / "f").read_text()) == ("B", "A")
    out = tmp_path / "gen"
    run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",), use_cache=False))
    run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",), precision="float",
                           use_cache=False))  # fmt: skip
    assert "typedef float" in (out / "auv_body_3dof" / "auv_body_3dof.h").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".gen.lock", "a", "b", "gen"]


def test_user_templates_override_the_shipped_ones(tmp_path):
    tmpl = tmp_path / "tmpl" / "c"
    tmpl.mkdir(parents=True)
    from modelgen.resources import templates_dir

    text = (templates_dir() / "c" / "main.c.jinja").read_text()
    (tmpl / "main.c.jinja").write_text("/* my firmware example */\n" + text)
    proc = _cli("build", "--out", str(tmp_path / "gen"), "--model", "auv_body_3dof",
                "--templates", str(tmp_path / "tmpl"), "--no-cache")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    main_c = (tmp_path / "gen" / "auv_body_3dof" / "main.c").read_text()
    assert main_c.startswith("/* my firmware example */")


def test_unprintable_function_names_model_and_function():
    x, u = sp.Symbol("x", real=True), sp.Symbol("u", real=True)
    model = Model(name="bad", states=(x,), inputs=(u,), disturbances=(), parameters=(),
                  f=[sp.besselj(0, x)], G=[[1]], E=sp.zeros(1, 0), h=[x], outputs=("y",))
    with pytest.raises(ModelgenError, match="model 'bad', function 'rhs'.*'besselj'"):
        render_model(model)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--model", "no_such_model"], "unknown model 'no_such_model'"),
        (["--model", "missing.toml"], "spec file 'missing.toml' does not exist"),
    ],
)
def test_bad_input_is_one_line_and_exit_1(args, message, tmp_path):
    proc = _cli("build", "--out", str(tmp_path / "gen"), *args)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"modelgen: error: {message}")
    assert not (tmp_path / "gen").exists()


@pytest.mark.parametrize("jobs", ["0", "two"])
def test_a_bad_number_of_jobs_is_a_usage_error(jobs, tmp_path):
    proc = _cli("build", "--out", str(tmp_path / "gen"), "--jobs", jobs)
    assert proc.returncode == 2
    assert f"--jobs must be a positive integer or 'auto', got {jobs!r}" in proc.stderr
    assert not (tmp_path / "gen").exists()


def test_unwritable_or_foreign_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = _cli("build", "--out", str(blocker / "gen"), "--model", "auv_body_3dof")
    assert proc.returncode == 1 and "cannot write the output folder" in proc.stderr
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    proc = _cli("build", "--out", str(foreign), "--model", "auv_body_3dof")
    assert proc.returncode == 1 and "refusing to replace" in proc.stderr
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_manifest_records_hashes_versions_and_op_counts(builds):
    import hashlib
    import json

    manifest = json.loads((builds["double"] / "manifest.json").read_text())
    assert set(manifest["tools"]) >= {"modelgen", "python", "sympy", "numpy", "jinja2"}
    assert sorted(manifest["models"]) == sorted(model_names())
    for name, entry in manifest["models"].items():
        assert entry["input_hash"] == get_model(name).content_hash
        for rel, digest in entry["files"].items():
            assert hashlib.sha256((builds["double"] / rel).read_bytes()).hexdigest() == digest
        header = (builds["double"] / name / f"{name}.h").read_text()
        assert f"Input hash: {entry['input_hash']}" in header
        for fn, meta in entry["functions"].items():
            assert f"Cost: {meta['ops']['total']} operations after CSE" in header, (name, fn)


# -- C integration: example programs and build fragments ------------------------------------
@pytest.mark.parametrize("compiler", ["gcc", "clang"])
@pytest.mark.parametrize("model", model_names())
def test_example_main_compiles_runs_and_agrees_with_numpy(model, compiler, builds, numpy_modules,
                                                         tmp_path):  # fmt: skip
    require_compiler(compiler)
    src = builds["double"] / model
    printed = run_example(compiler, src, model, tmp_path / "example")
    inputs = example_inputs((src / "main.c").read_text())
    mod = numpy_modules(model)
    for name, values in printed.items():
        np.testing.assert_allclose(values, getattr(mod, name)(**inputs).reshape(-1), rtol=1e-12,
                                   atol=1e-12)  # fmt: skip


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_float_example_mains_compile_at_the_float_flags_and_run(compiler, builds, tmp_path):
    """The float build's examples compile with -Wdouble-promotion -Wconversion -Werror too, run
    successfully and print every entry the double example prints, close to it."""
    require_compiler(compiler)
    for model in model_names():
        runs = {
            precision: run_example(compiler, builds[precision] / model, model,
                                   tmp_path / f"{model}_{precision}", FLOAT_FLAGS)
            for precision in ("double", "float")
        }  # fmt: skip
        assert {k: len(v) for k, v in runs["float"].items()} == {
            k: len(v) for k, v in runs["double"].items()}, model
        got = np.concatenate([runs["float"][k] for k in sorted(runs["double"])])
        want = np.concatenate([runs["double"][k] for k in sorted(runs["double"])])
        assert np.max(np.abs(got - want)) <= 1e-4 * max(np.max(np.abs(want)), 1.0), model


def test_makefile_fragment_builds_every_model(builds, tmp_path):
    gen = builds["double"]
    (tmp_path / "app.c").write_text(
        "#include \"auv_earth_4dof.h\"\n#include \"fossen_6dof.h\"\n"
        "int main(void) { double x[8] = {0}, u[3] = {0}, d[4] = {0}, p[12], out[8]; int i;\n"
        "auv_earth_4dof_params_t prm;\n"
        "for (i = 0; i < 12; ++i) p[i] = 2.0 + i;\n"
        "if (auv_earth_4dof_prepare(p, &prm) != 0) return 2;\n"
        "return auv_earth_4dof_rhs(x, u, d, &prm, out); }\n"
    )
    (tmp_path / "Makefile").write_text(
        f"include {gen}/modelgen.mk\n"
        "app: app.c $(MODELGEN_SOURCES)\n"
        "\t$(CC) -Wall -Wextra -Werror $(MODELGEN_CFLAGS) -o $@ $^ $(MODELGEN_LDLIBS)\n"
    )
    subprocess.run(["make", "-s", "app"], cwd=tmp_path, check=True, capture_output=True)
    assert subprocess.run([str(tmp_path / "app")]).returncode == 0


def test_the_makefile_recipe_builds_objects_outside_the_generated_folder(builds, tmp_path):
    gen = builds["double"]
    before = _files(gen)
    shutil.copy(gen / "auv_body_3dof" / "main.c", tmp_path / "main.c")
    (tmp_path / "Makefile").write_text(
        f"include {gen}/modelgen.mk\n"
        "CFLAGS += -I$(MODELGEN_DIR)/auv_body_3dof -Wall -Wextra -Werror $(MODELGEN_CFLAGS)\n"
        "app: main.o $(MODELGEN_OBJECTS) ; $(CC) -o $@ $^ $(MODELGEN_LDLIBS)\n"
    )
    subprocess.run(["make", "-s", "app"], cwd=tmp_path, check=True, capture_output=True)
    assert (tmp_path / "build" / "modelgen" / "auv_body_3dof" / "auv_body_3dof.o").is_file()
    assert _files(gen) == before
    assert subprocess.run([str(tmp_path / "app")], capture_output=True).returncode == 0


def test_cmake_fragment_builds_a_library(builds, tmp_path):
    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed")
    (tmp_path / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.10)\nproject(demo C)\n"
        f"include({builds['double']}/modelgen.cmake)\n"
        "add_executable(demo main.c)\ntarget_link_libraries(demo modelgen_generated)\n"
    )
    shutil.copy(builds["double"] / "auv_body_3dof" / "main.c", tmp_path / "main.c")
    build = tmp_path / "build"
    subprocess.run(["cmake", "-S", str(tmp_path), "-B", str(build)], check=True,
                   capture_output=True)  # fmt: skip
    subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True)
    assert subprocess.run([str(build / "demo")], capture_output=True).returncode == 0


def test_the_example_main_uses_the_models_own_parameter_values(tmp_path):
    spec = tmp_path / "toy.toml"
    spec.write_text(
        'name = "toy"\nstates = ["x"]\ninputs = ["u"]\n'
        '[parameters]\nk = 0.75\nm = 30.5\n[equations]\nx = "(-k*x + u)/m"\n'
    )
    out = tmp_path / "gen"
    run_build(BuildOptions(out_dir=out, models=(str(spec),)))
    main_c = (out / "toy" / "main.c").read_text()
    assert "p[2] = { 0.75, 30.5 };" in main_c and "(from toy.toml)" in main_c
    spec.write_text(spec.read_text().replace("30.5", "31.5"))
    run_build(BuildOptions(out_dir=out, models=(str(spec),)))  # the cache must not hide it
    assert "p[2] = { 0.75, 31.5 };" in (out / "toy" / "main.c").read_text()
