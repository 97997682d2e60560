"""libFuzzer on a closed loop's generated module (modelgen.codegen.fuzz.loop_target): every
loop function (loop_rhs, loop_outputs, the sampled-data halves) under the fuzzer with the
sanitizers, the status contract as for a model's functions. The driver around them is
exercised by the loop's runtime tests and by verify."""

from __future__ import annotations

import pytest

from modelgen.codegen.fuzz import (
    build_harness,
    fuzz_module,
    libfuzzer_missing,
    loop_target,
    replay_module,
    seed_inputs,
)
from modelgen.verify import closed_loop as cl

#: Executions in CI: single calls of a loop function, as a model's (tests/codegen/test_fuzz.py).
RUNS = 200_000


@pytest.fixture(scope="module")
def loop_build(tmp_path_factory):
    """thesis-3.5's rde_stable loop module written as a build folder, and its target."""
    from modelgen.controllers.scenario import load_scenario

    setup = cl.build_setup(load_scenario("thesis-3.5"), only=["rde_stable"])
    case = setup.cases[0]
    name = cl.loop_module_name(case)
    build = tmp_path_factory.mktemp("loop-build")
    (build / name).mkdir()
    for rel, text in cl.loop_files(setup, case).items():
        (build / name / rel).write_text(text)
    p, z0 = cl.loop_parameters(setup, case), cl.loop_initial_state(setup, case)
    target = loop_target(cl.case_loop(setup, case), name, p, z0, f"thesis-3.5 case {case.name}")
    return build, target


def test_every_loop_function_is_an_operation_of_the_harness(loop_build):
    _, target = loop_build
    names = set(target.operations)
    assert {"loop_rhs", "loop_outputs", "loop_plant_rhs"} <= names
    assert target.prepared_entries is not None and target.kind == "loop"


def test_the_loop_module_survives_its_fuzz_run(loop_build, tmp_path):
    why = libfuzzer_missing()
    if why:
        pytest.skip(why)
    build_dir, target = loop_build
    build = build_harness(target, build_dir, tmp_path / "h")
    assert replay_module(build) is None
    run = fuzz_module(build, tmp_path / "f", seed_inputs(target), runs=RUNS)
    assert run.failure is None, run.failure
    assert run.executions >= RUNS


def test_the_harness_catches_a_status_0_with_a_nan_once_the_check_is_compiled_out(
    loop_build, tmp_path
):
    # the harness's own contract check, on this module: without the status check a NaN output
    # comes with status 0, which the replay's edge values reach
    build_dir, target = loop_build
    build = build_harness(target, build_dir, tmp_path, fuzzer=False, compiler="gcc",
                          defines=("MODELGEN_NO_STATUS_CHECK",))  # fmt: skip
    assert "loop_rhs returned 0 with" in (replay_module(build) or "")
