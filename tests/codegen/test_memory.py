"""Memory safety and the status contract of the generated C under AddressSanitizer and UBSan:
every model and every shipped controller, on the replay build of its fuzz harness
(modelgen/codegen/fuzz.py), and the example main.c programs under valgrind memcheck.

The replay build is the libFuzzer harness without libFuzzer: its ``main`` runs every
operation (each function, a controller's sequence of steps) on edge values (zeros, +-1,
infinities, NaN, the largest and smallest reals, subnormals, +-1e30), alternating pairs of
them, and seeded random inputs, with the parameters from the defaults and from the input, then
every file of the module's corpus (tests/fuzz/corpus/<module>/). Every array is exactly its
declared size (an access past it is an ASan error); a status other than 0 or 1, or 0 with a
non-finite output, aborts; for a controller's step, its fault policy (status 0, 1 or 2, the
output finite whatever the status, a finite state staying finite). The build is the one
test_fuzz.py fuzzes (the ``harness`` fixture: clang's, linked twice from one object), or
gcc's where libFuzzer is missing; the harness's own checks are tested on gcc's build.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess

import pytest

from modelgen.codegen.build import BuildOptions, run_build
from modelgen.codegen.fuzz import build_harness, encode_input, replay_module, targets_in_build
from modelgen.resources import repository_root

ROOT = repository_root()
GENERATED = ROOT / "generated"
CORPUS = ROOT / "tests" / "fuzz" / "corpus"
_MANIFEST = json.loads((GENERATED / "manifest.json").read_text())
MODULES = sorted([*_MANIFEST["models"], *_MANIFEST["controllers"]])
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer")
FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-g", "-O1")
#: A float build of a model and of a controller with state: the harness decodes 4-byte reals
#: and compiles under the float flags (-Wdouble-promotion -Wconversion).
FLOAT_MODULES = ("auv_lateral_2dof", "thesis_6_5_neuro_fuzzy")
NO_CHECK = ("MODELGEN_NO_STATUS_CHECK",)


def _compiler() -> str:
    for cc in ("gcc", "clang"):
        if shutil.which(cc):
            return cc
    pytest.skip("no C compiler")


@pytest.fixture(scope="module")
def targets() -> dict:
    return {t.module: (t, p) for t, p in targets_in_build(GENERATED)}


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


@pytest.mark.parametrize("module", MODULES)
def test_sanitizers_and_the_status_contract_hold_on_edge_random_and_corpus_inputs(module, harness):
    target, _, build = harness(module)
    corpus = CORPUS / module
    assert replay_module(build, [corpus] if corpus.is_dir() else []) is None
    proc = _run([str(build.replay)])
    count = int(re.match(r"modelgen fuzz replay: (\d+) built-in inputs", proc.stdout).group(1))
    assert count == len(target.operations) * 2 * (16 * 4 + 16)


def test_a_float_build_keeps_the_contract_too(tmp_path):
    out = tmp_path / "float"
    run_build(BuildOptions(out_dir=out, precision="float", models=FLOAT_MODULES[:1],
                           controllers=FLOAT_MODULES[1:], use_cache=False))  # fmt: skip
    for target, precision in targets_in_build(out):
        assert precision == "float"
        build = build_harness(target, out, tmp_path / target.module, precision=precision,
                              compiler=_compiler(), fuzzer=False)  # fmt: skip
        assert replay_module(build) is None, target.module


def test_the_replay_catches_an_output_written_one_entry_past_its_end(targets, tmp_path):
    """The harness's arrays are exactly their declared size: a function that writes one entry
    further (here rhs's last store moved past xdot) is stopped by AddressSanitizer."""
    target, precision = targets["auv_lateral_2dof"]
    broken = tmp_path / "generated"
    shutil.copytree(GENERATED / target.folder, broken / target.folder)
    source = broken / target.folder / f"{target.module}.c"
    text = source.read_text()
    assert "    xdot[3] = " in text
    source.write_text(text.replace("    xdot[3] = ", "    xdot[4] = ", 1))
    build = build_harness(target, broken, tmp_path / "work", precision=precision,
                          compiler=_compiler(), fuzzer=False)  # fmt: skip
    failure = replay_module(build)
    assert failure is not None and "stack-buffer-overflow" in failure, failure


def test_the_replay_catches_a_status_0_with_a_nan(targets, tmp_path):
    target, precision = targets["auv_earth_4dof"]
    build = build_harness(target, GENERATED, tmp_path, precision=precision,
                          compiler=_compiler(), fuzzer=False,
                          defines=NO_CHECK)  # fmt: skip
    failure = replay_module(build)
    assert failure is not None and re.fullmatch(
        r"modelgen fuzz: auv_earth_4dof_\w+ returned 0 with [\w>-]+\[\d+\] = -?(nan|inf) "
        r"\(step -1\)",
        failure,
    ), failure


#: The inputs of the fuzzer's findings, kept in the corpus: what the generated code did with
#: each before its fix (tests/codegen/test_backends.py pins the function checks).
FINDINGS = {
    "auv_earth_4dof/finding-output-nan-state": "auv_earth_4dof_output returned 0 with y[0] = -nan",
    "auv_earth_4dof_full/finding-rhs-overflowing-state":
        "auv_earth_4dof_full_rhs returned 0 with xdot[4] = -inf",
    "thesis_appD_backstepping_sta/finding-step-update-overflows":
        "thesis_appD_backstepping_sta_step returned 0 with state->sta[0] = inf, finite before "
        "(step 1)",
}  # fmt: skip


@pytest.mark.parametrize("finding", sorted(FINDINGS))
def test_the_inputs_of_the_findings_keep_the_contract(finding, harness):
    _, _, build = harness(finding.split("/")[0])
    assert replay_module(build, [CORPUS / finding], builtin=False) is None


def test_without_its_state_check_the_step_returns_0_with_an_infinite_state(targets, tmp_path):
    """The step's check of its new state is what the finding needs: with it removed from the
    generated source, the fuzzer's input (finite stages, an update that overflows at step 1)
    fails again."""
    target, precision = targets["thesis_appD_backstepping_sta"]
    broken = tmp_path / "generated"
    shutil.copytree(GENERATED / target.folder, broken / target.folder)
    source = broken / target.folder / f"{target.module}.c"
    text = source.read_text()
    assert text.count("        status = 1;\n") == 1  # the state check, in *_step only
    source.write_text(text.replace("        status = 1;\n", ""))
    build = build_harness(target, broken, tmp_path / "work", precision=precision,
                          compiler=_compiler(), fuzzer=False)  # fmt: skip
    finding = "thesis_appD_backstepping_sta/finding-step-update-overflows"
    failure = replay_module(build, [CORPUS / finding], builtin=False)
    assert failure == "modelgen fuzz: " + FINDINGS[finding]


def test_an_input_puts_its_reals_into_the_arguments_in_order(targets, tmp_path):
    """Raw reals fill x, u, d in argument order: a NaN in x[1] is y[1] of the output (body
    3-DOF: y = x), reported when the status check is compiled out, and not otherwise."""
    target, precision = targets["auv_body_3dof"]
    data = encode_input(target.operations.index("output"), [1.0, math.nan, 3.0, 0.5, 0.5, 0.25])
    (tmp_path / "in").write_bytes(data)
    off = build_harness(target, GENERATED, tmp_path / "off", precision=precision,
                        compiler=_compiler(), defines=NO_CHECK, fuzzer=False)  # fmt: skip
    assert replay_module(off, [tmp_path / "in"], builtin=False) == (
        "modelgen fuzz: auv_body_3dof_output returned 0 with y[1] = nan (step -1)"
    )
    on = build_harness(target, GENERATED, tmp_path / "on", precision=precision,
                       compiler=_compiler(), fuzzer=False)  # fmt: skip
    assert replay_module(on, [tmp_path / "in"]) is None


def test_example_programs_are_clean_under_asan_and_valgrind(tmp_path):
    """Each example main.c (models: prepare then every function; controllers: every function,
    then init and one step) under ASan+UBSan and, built plainly, under valgrind memcheck."""
    cc = _compiler()
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind is not installed (.ci/run installs Debian's valgrind)")
    for module in MODULES:
        src = GENERATED / (module if module in _MANIFEST["models"] else f"controllers/{module}")
        sources = [str(src / "main.c"), str(src / f"{module}.c")]
        for tag, extra in (("asan", SANITIZE), ("plain", ())):
            exe = tmp_path / f"main_{module}_{tag}"
            proc = _run([cc, *FLAGS, *extra, f"-I{src}", *sources, "-o", str(exe), "-lm"])
            assert proc.returncode == 0, proc.stderr
        run = _run([str(tmp_path / f"main_{module}_asan")])
        assert "ERROR: AddressSanitizer" not in run.stderr and "runtime error" not in run.stderr
        assert run.returncode == 0, (module, run.stderr)
        mem = _run([valgrind, "--error-exitcode=99", "--leak-check=full", "-q",
                    str(tmp_path / f"main_{module}_plain")])  # fmt: skip
        assert mem.returncode == 0, (module, mem.stderr)
