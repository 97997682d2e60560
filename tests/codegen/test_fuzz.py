"""libFuzzer on the generated C (modelgen/codegen/fuzz.py, templates/fuzz/harness.c.jinja).

Every module of the committed generated/ runs for a fixed number of executions from the
example seeds and its corpus in tests/fuzz/corpus/<module>/ (read only here: ``modelgen fuzz
--corpus tests/fuzz/corpus --merge`` grows it); a crash, a sanitizer report or a status broken
(0 with a non-finite output or state) fails. The harness's own checks are tested by compiling
the module with its status check out. Skipped without clang's libFuzzer runtime (.ci/run
installs it).
"""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from modelgen.cli import main
from modelgen.codegen.fuzz import (
    MAX_STEPS,
    build_harness,
    fuzz_module,
    libfuzzer_missing,
    replay_module,
    run_fuzzer,
    seed_inputs,
    targets_in_build,
)
from modelgen.resources import repository_root

ROOT = repository_root()
GENERATED = ROOT / "generated"
CORPUS = ROOT / "tests" / "fuzz" / "corpus"
_MANIFEST = json.loads((GENERATED / "manifest.json").read_text())
MODULES = sorted([*_MANIFEST["models"], *_MANIFEST["controllers"]])

#: Executions per harness in CI. A module without state runs 200,000 single calls; a
#: controller's inputs are mostly sequences of up to 1,000 steps, each step several calls
#: under the sanitizers (thesis_5_7_neuro_fuzzy: about 0.1 ms a step), so its harness runs
#: 1,000 inputs: some 100,000 steps.
RUNS = {"calls": 200_000, "steps": 1_000}
NO_CHECK = ("MODELGEN_NO_STATUS_CHECK",)


@pytest.fixture(scope="module")
def targets() -> dict:
    return {t.module: (t, p) for t, p in targets_in_build(GENERATED)}


@pytest.fixture
def libfuzzer():
    """Skip without clang's libFuzzer runtime (.ci/run installs Debian's libclang-rt-N-dev)."""
    why = libfuzzer_missing()
    if why:
        pytest.skip(why)


@pytest.mark.parametrize("module", MODULES)
def test_every_harness_survives_its_fuzz_runs(module, harness, tmp_path, libfuzzer):
    target, precision, build = harness(module)
    runs = RUNS["steps" if target.stateful else "calls"]
    corpus = CORPUS / module
    before = sorted(corpus.iterdir())
    run = fuzz_module(build, tmp_path, seed_inputs(target, precision), corpus=corpus, runs=runs)
    assert run.failure is None, f"{module}: {run.failure} (input: {run.artifact})"
    assert run.executions >= runs
    assert sorted(corpus.iterdir()) == before  # read, not written


def test_every_module_has_a_corpus_and_every_corpus_a_module():
    folders = {p.name for p in CORPUS.iterdir() if p.is_dir()}
    assert folders == set(MODULES)
    for module in MODULES:
        assert any((CORPUS / module).iterdir()), module


def test_the_fuzzer_finds_a_status_0_with_a_nan_once_the_check_is_compiled_out(
    targets, tmp_path, libfuzzer
):
    """From nothing, libFuzzer reaches a NaN output in a few thousand inputs; the input it
    saves replays to the same failure."""
    target, precision = targets["auv_lateral_2dof"]
    build = build_harness(target, GENERATED, tmp_path, precision=precision, defines=NO_CHECK)
    run = run_fuzzer(build.fuzz, target.module, [], tmp_path, runs=50_000)
    assert run.failure is not None and "returned 0 with" in run.failure, run.failure
    assert run.failure.startswith("modelgen fuzz: auv_lateral_2dof_")
    assert replay_module(build, [run.artifact], builtin=False) == run.failure


def test_seed_inputs_cover_every_operation_and_a_longest_sequence(targets):
    target, precision = targets["thesis_6_5_neuro_fuzzy"]
    seeds = seed_inputs(target, precision)
    assert sorted(seeds) == sorted(f"example-{op}" for op in target.operations)
    step = seeds["example-step"]
    assert step[0] == target.operations.index("step") and step[1] == 1
    assert (step[2] << 8 | step[3]) + 1 == MAX_STEPS


def test_the_fuzz_command_runs_the_named_modules_and_writes_json(tmp_path, libfuzzer):
    out = tmp_path / "fuzz.json"
    result = CliRunner().invoke(
        main,
        [
            "fuzz",
            "--model",
            "auv_body_3dof",
            "--controller",
            "thesis_3_5_pdc",
            "--runs",
            "500",
            "--json",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == ["auv_body_3dof", "thesis_3_5_pdc"]
    assert all("500 executions" in line for line in lines)
    rows = json.loads(out.read_text())["results"]
    assert [r["failure"] for r in rows] == [None, None]
    result = CliRunner().invoke(main, ["fuzz", "--model", "auv_body_3dof", "--replay-only"])
    assert result.exit_code == 0 and result.stdout == "auv_body_3dof: replay ok\n"


def test_the_harness_is_rendered_from_the_declared_arguments_and_deterministic(targets):
    """The same text twice, no version or time in it; every input array at its declared size,
    the prepared struct for a model with parameters, the state structs for a step."""
    from modelgen import __version__
    from modelgen.codegen.fuzz import render_harness

    target, precision = targets["auv_earth_4dof"]
    text = render_harness(target, precision)
    assert text == render_harness(target, precision) and __version__ not in text
    assert f"Input hash: {target.input_hash}." in text
    for fn in target.functions:
        for a in fn.inputs:
            assert f"auv_earth_4dof_real in_{a.name}[{a.size}];" in text
    assert "auv_earth_4dof_params_t prm;" in text and "auv_earth_4dof_prepare(p, prm)" in text
    target, precision = targets["thesis_6_5_neuro_fuzzy"]
    text = render_harness(target, precision)
    assert "thesis_6_5_neuro_fuzzy_state_t state;" in text
    assert "thesis_6_5_neuro_fuzzy_init(&state, &params);" in text
    assert f"% {MAX_STEPS}u" in text
