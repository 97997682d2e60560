"""`modelgen verify` from the command line: passes on good code, fails on a hand edit.

The generated code under test is built into a temporary folder (never the committed generated/).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.codegen.build import BuildOptions, run_build
from modelgen.resources import scenarios_dir
from tests.verify.conftest import scenario_variant

MODELGEN = [
    str(Path(sys.executable).parent / "modelgen")]


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run([*MODELGEN, *args], capture_output=True, text=True, env=env, cwd=cwd,
                          timeout=600)


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "generated"
    run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",), use_cache=False))
    return out


def _verify_equivalence(gen: Path, tmp: Path) -> tuple[subprocess.CompletedProcess, dict]:
    report = tmp / "r.json"
    proc = _run("verify", "--generated", str(gen), "--equivalence-only", "--no-float",
                "--compiler", "gcc", "--json", str(report))
    return proc, json.loads(report.read_text())


def test_verify_passes_on_freshly_generated_code(clean_run):
    # the fresh build of the model and two controllers: one verify run serves this test and
    # the committed controllers' one (the model's checks are the same in either build)
    proc, rep = clean_run
    assert proc.returncode == 0, proc.stderr
    assert rep["passed"] is True
    ids = [c["id"] for c in rep["checks"]]
    for fn in ("rhs", "rhs_jac_x", "rhs_jac_u", "output"):
        assert f"equivalence/generated/auv_body_3dof.{fn}/c:gcc/double" in ids
        assert f"equivalence/generated/auv_body_3dof.{fn}/numpy/double" in ids
    worst = max(e["worst_error"] for e in rep["equivalence"] if e["module"] == "auv_body_3dof")
    assert worst <= 1e-12


def _corrupt_copy(built: Path, tmp: Path, filename: str, old: str, new: str) -> Path:
    import shutil

    gen = tmp / "generated"
    shutil.copytree(built, gen)
    path = gen / "auv_body_3dof" / filename
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return gen


def test_verify_fails_on_a_hand_edited_c_file(built, tmp_path):
    gen = _corrupt_copy(built, tmp_path, "auv_body_3dof.c", "xdot[1] = -x[0]*x[2];",
                        "xdot[1] = -x[0]*x[1];")
    proc, rep = _verify_equivalence(gen, tmp_path)
    assert proc.returncode == 1
    failed = {c["id"] for c in rep["checks"] if not c["passed"]}
    assert "equivalence/generated/auv_body_3dof.rhs/c:gcc/double" in failed
    assert "generated/auv_body_3dof/files" in failed
    assert "equivalence/generated/auv_body_3dof.rhs/numpy/double" not in failed
    assert "FAILED: equivalence generated auv_body_3dof.rhs [c:gcc, double]" in proc.stderr
    assert "worst scaled error" in proc.stderr


def test_verify_fails_on_a_hand_edited_numpy_module(built, tmp_path):
    gen = _corrupt_copy(built, tmp_path, "auv_body_3dof.py", "xdot[..., 2] = u_1",
                        "xdot[..., 2] = 1.000001*u_1")
    proc, rep = _verify_equivalence(gen, tmp_path)
    assert proc.returncode == 1
    failed = {c["id"] for c in rep["checks"] if not c["passed"]}
    assert "equivalence/generated/auv_body_3dof.rhs/numpy/double" in failed


CONTROLLERS = ("thesis_3_5_rde_stable", "thesis_3_5_pdc")


@pytest.fixture(scope="module")
def built_with_controllers(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("genc") / "generated"
    run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",), controllers=CONTROLLERS,
                           use_cache=False))
    return out


@pytest.fixture(scope="module")
def clean_run(built_with_controllers, tmp_path_factory):
    """verify's equivalence phase on the untouched fresh build with controllers."""
    return _verify_equivalence(built_with_controllers, tmp_path_factory.mktemp("clean"))


def _corrupt_controller(built: Path, tmp: Path, module: str, filename: str, old: str,
                        new: str, count: int = 1) -> Path:
    import shutil

    gen = tmp / "generated"
    shutil.copytree(built, gen)
    path = gen / "controllers" / module / filename
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, count))
    return gen


def test_verify_checks_the_committed_controllers(clean_run):
    proc, rep = clean_run
    assert proc.returncode == 0, proc.stderr
    ids = {c["id"] for c in rep["checks"]}
    for module in CONTROLLERS:
        assert f"generated/controllers/{module}/files" in ids
        assert f"generated/controllers/{module}/up_to_date" in ids
        for impl in ("c:gcc", "numpy"):
            assert f"equivalence/generated_controller/{module}.control/{impl}/double" in ids
    # the state machine of the RDE module: its step against the symbolic RK4 step
    for impl in ("numpy", "c-gcc"):
        assert f"generated/controllers/thesis_3_5_rde_stable/step/{impl}" in ids


def test_verify_fails_on_a_hand_edited_committed_controller(built_with_controllers, tmp_path):
    # every copy of the line: the staged step (modelgen.codegen.staged) carries its own copy
    # of the output law, so an edit of `control` alone leaves `step` right
    gen = _corrupt_controller(built_with_controllers, tmp_path, "thesis_3_5_rde_stable",
                              "thesis_3_5_rde_stable.c", "u[1] = xrdot[2]",
                              "u[1] = xrdot[1]", count=-1)
    proc, rep = _verify_equivalence(gen, tmp_path)
    assert proc.returncode == 1
    failed = {c["id"] for c in rep["checks"] if not c["passed"]}
    assert "generated/controllers/thesis_3_5_rde_stable/files" in failed
    assert "equivalence/generated_controller/thesis_3_5_rde_stable.control/c:gcc/double" in failed
    assert "generated/controllers/thesis_3_5_rde_stable/step/c-gcc" in failed
    assert ("equivalence/generated_controller/thesis_3_5_rde_stable.control/numpy/double"
            not in failed)
    assert "generated/controllers/thesis_3_5_rde_stable/step/numpy" not in failed


def test_scenario_reports_a_hand_edited_committed_controller(built_with_controllers, tmp_path):
    """The scenario's cases name the committed module they use and check its files: a hand
    edit of the committed numpy PDC module fails the run as a manifest mismatch. The closed
    loop itself is generated from the case (modelgen.codegen.loop), so its checks are
    unaffected: the edited module's numbers are the equivalence phase's to catch."""
    gen = _corrupt_controller(built_with_controllers, tmp_path, "thesis_3_5_pdc",
                              "thesis_3_5_pdc.py", "u[..., 1] = ", "u[..., 1] = 1.001*")
    sc = _short_scenario(tmp_path, ["thesis_pdc"])
    proc = _run("verify", "--scenario", str(sc), "--scenarios-only", "--no-float", "--compiler",
                "gcc", "--generated", str(gen), "--json", "-")
    rep = json.loads(proc.stdout)
    assert proc.returncode == 1
    src = rep["scenarios"]["thesis-3.5"]["cases"]["thesis_pdc"]["source"]
    assert src["committed"] and src["path"] == str(gen / "controllers" / "thesis_3_5_pdc")
    checks = {c["id"]: c["passed"] for c in rep["checks"]}
    assert checks["thesis-3.5/thesis_pdc/codegen_numpy"] is True
    assert checks["thesis-3.5/thesis_pdc/codegen_c"] is True
    assert checks["thesis-3.5/thesis_pdc/module_files"] is False
    assert checks["thesis-3.5/thesis_pdc/module"] is True


def test_a_shipped_controller_missing_from_generated_is_a_failure(built, tmp_path):
    # `built` holds one model and no controllers: the scenario still runs (on a copy rendered
    # on the fly) but verify fails, naming the missing committed module
    sc = _short_scenario(tmp_path, ["lmi_pdc", "thesis_pdc"])
    proc = _run("verify", "--scenario", str(sc), "--scenarios-only", "--no-float", "--compiler",
                "gcc", "--generated", str(built), "--json", "-")
    rep = json.loads(proc.stdout)
    assert proc.returncode == 1
    checks = {c["id"]: c["passed"] for c in rep["checks"]}
    assert checks["thesis-3.5/lmi_pdc/module_committed"] is False
    assert rep["scenarios"]["thesis-3.5"]["cases"]["thesis_pdc"]["source"]["committed"] is False


def _short_scenario(tmp_path: Path, cases: list[str], horizon: float = 1.0) -> Path:
    return scenario_variant(tmp_path, cases, horizon)


def test_a_named_missing_compiler_is_a_failure(built, tmp_path):
    proc = _run("verify", "--generated", str(built), "--equivalence-only", "--no-float",
                "--compiler", "no-such-cc")
    assert proc.returncode == 1
    assert "C compiler 'no-such-cc' (named with --compiler) not found" in proc.stderr


def test_a_missing_default_compiler_is_listed_as_not_checked(built, tmp_path):
    """Without --compiler, verify checks with the compilers it finds: on a PATH holding only
    gcc, clang (and Octave, for the .m files) is reported "not checked" and the run still
    passes; with no compiler, it fails."""
    import shutil

    bindir = tmp_path / "bin"
    bindir.mkdir()
    for tool in ("gcc", "as", "ld"):  # gcc runs the assembler and the linker from PATH
        (bindir / tool).symlink_to(shutil.which(tool))
    env_path = f"{bindir}:{Path(sys.executable).parent}"
    rep_file = tmp_path / "r.json"
    proc = subprocess.run([*MODELGEN, "verify", "--generated", str(built), "--equivalence-only",
                           "--no-float", "--json", str(rep_file)], capture_output=True,
                          text=True, env={**os.environ, "PATH": env_path}, timeout=600)
    rep = json.loads(rep_file.read_text())
    assert proc.returncode == 0, proc.stderr
    assert rep["not_checked"] == [
        "generated C with clang (compiler not found)",
        # Octave is not on this PATH either: the .m files are not checked, and the run passes
        "generated matlab code: octave-cli not found (Debian package octave)",
    ]
    assert "not checked: generated C with clang" in proc.stderr
    (bindir / "gcc").unlink()
    proc = subprocess.run([*MODELGEN, "verify", "--generated", str(built), "--equivalence-only",
                           "--no-float"], capture_output=True, text=True,
                          env={**os.environ, "PATH": env_path}, timeout=600)
    assert proc.returncode == 1 and "none of gcc, clang found" in proc.stderr


def test_missing_generated_code_is_a_failure(tmp_path):
    proc = _run("verify", "--generated", str(tmp_path / "nothing"), "--equivalence-only")
    assert proc.returncode == 1 and "nothing generated to verify" in proc.stderr


def test_unknown_scenario_is_one_line_error():
    proc = _run("verify", "--scenario", "nope")
    assert proc.returncode == 1
    assert proc.stderr.strip().startswith("modelgen: error: unknown scenario 'nope'")
    assert "Traceback" not in proc.stderr


def test_scenario_report_follows_the_json_contract(tmp_path):
    # a short variant of thesis-3.5 (2 s, without rde_stable and the claims) keeps this fast
    sc = scenario_variant(tmp_path, ["rde_as_printed", "lmi_pdc", "thesis_pdc"], 2.0)
    rep_dir = tmp_path / "report"
    proc = _run("verify", "--scenario", str(sc), "--scenarios-only", "--no-float", "--compiler",
                "gcc", "--report", str(rep_dir), "--json", "-")
    rep = json.loads(proc.stdout)
    assert {"passed", "checks", "scenarios", "not_checked"} <= set(rep)
    assert all({"id", "name", "passed", "detail"} <= set(c) for c in rep["checks"])
    assert len({c["id"] for c in rep["checks"]}) == len(rep["checks"])
    assert [c["id"] for c in rep["checks"] if not c["passed"]] == []
    assert rep["passed"] is True and proc.returncode == 0, proc.stderr
    s = rep["scenarios"]["thesis-3.5"]
    assert len(s["local_models"]["A"]) == 4 and len(s["local_models"]["B"]) == 4
    lmi = s["cases"]["lmi_pdc"]["design"]
    assert {"status", "gains", "lyapunov", "decay_rate", "solve_time_s"} <= set(lmi)
    assert lmi["status"] == "feasible" and len(lmi["gains"]) == 4 and lmi["decay_rate"] > 0
    printed = s["cases"]["rde_as_printed"]["metrics"]
    assert printed["status"] in ("ok", "finite_escape", "lost_positive_definiteness")
    for name in ("lmi_pdc", "thesis_pdc"):
        m = s["cases"][name]["metrics"]
        for key in ("settling_time_s", "iae", "final_error", "control_energy", "max_gain_norm"):
            assert key in m
        assert m["codegen_deviation"]["c"] <= 1e-6 and m["codegen_deviation"]["numpy"] <= 1e-6
    ids = {c["id"] for c in rep["checks"]}
    assert {"thesis-3.5/rde_as_printed/step/numpy", "thesis-3.5/rde_as_printed/step/c-gcc",
            "thesis-3.5/rde_as_printed/behaviour_reported", "thesis-3.5/lmi_pdc/lmi_certified",
            "thesis-3.5/thesis_pdc/printed_gains_certified"} <= ids
    assert (rep_dir / "report.json").is_file() and (rep_dir / "report.md").is_file()
    assert (rep_dir / "thesis-3.5-states.png").is_file()
    assert (rep_dir / "thesis-3.5-gain.png").is_file()
    assert (rep_dir / "thesis-3.5-states-thesis_pdc.png").is_file()
    assert (rep_dir / "thesis-3.5-eigP.png").is_file()
    assert (rep_dir / "thesis-3.5-control.png").is_file()


def test_lmi_pdc_command_prints_certified_gains_as_json():
    proc = _run("lmi", "pdc", "--scenario", "thesis-3.5", "--decay-rate", "0.5", "--json")
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["status"] == "feasible" and res["decay_rate"] >= 0.5 - 1e-6
    assert len(res["gains"]) == 4 and res["max_eigenvalue"] < 0
    assert {"solver", "solve_time_s", "lyapunov"} <= set(res)


def test_malformed_scenario_fails_naming_file_and_field(tmp_path):
    text = (scenarios_dir() / "thesis-3.5.toml").read_text()
    sc = tmp_path / "thesis-3.5.toml"
    sc.write_text(text.replace("horizon = 10.0", "horizn = 10.0", 1))
    proc = _run("verify", "--scenario", str(sc), "--scenarios-only", "--compiler", "gcc")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    line = 1 + text.splitlines().index("horizon = 10.0                  # s")
    assert f"thesis-3.5.toml:{line}: [scenario] horizn: unknown key" in proc.stderr


def test_a_build_with_another_integrator_is_verified_with_it(tmp_path):
    out = tmp_path / "generated"
    run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",),
                           controllers=("thesis_3_5_rde_stable",), use_cache=False,
                           integrator="heun"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["controllers"]["thesis_3_5_rde_stable"]["integrator"] == "heun"
    proc, rep = _verify_equivalence(out, tmp_path)
    assert proc.returncode == 0, proc.stderr
    step = {c["id"]: c for c in rep["checks"]}[
        "generated/controllers/thesis_3_5_rde_stable/step/c-gcc"]
    assert step["passed"] and "heun" in step["name"]


def test_jobs_run_the_same_checks_in_the_same_order(built, tmp_path):
    # --jobs 2: the equivalence phase and the scenario in separate processes; the report and
    # the check list are those of the sequential run (merged in the jobs' order)
    sc = scenario_variant(tmp_path, ["lmi_pdc", "thesis_pdc"], 0.5)
    reports = {}
    for jobs in ("1", "2"):
        out = tmp_path / f"r{jobs}.json"
        proc = _run("verify", "--generated", str(built), "--scenario", str(sc), "--no-float",
                    "--compiler", "gcc", "--jobs", jobs, "--json", str(out))
        assert out.is_file(), proc.stderr[-2000:]
        reports[jobs] = json.loads(out.read_text())
    # (the scenario's shipped controller is not in this small build: the same failed check
    # in both runs)
    ids = {j: [(c["id"], c["passed"]) for c in r["checks"]] for j, r in reports.items()}
    assert ids["1"] == ids["2"] and len(ids["1"]) > 10
    assert set(reports["2"]["scenarios"]) == {"thesis-3.5"}
    assert len(reports["2"]["equivalence"]) == len(reports["1"]["equivalence"])
    m1 = reports["1"]["scenarios"]["thesis-3.5"]["cases"]["lmi_pdc"]["metrics"]
    m2 = reports["2"]["scenarios"]["thesis-3.5"]["cases"]["lmi_pdc"]["metrics"]
    assert m1["iae"] == m2["iae"]


def test_jobs_must_be_a_positive_count_or_auto():
    proc = _run("verify", "--jobs", "zero")
    assert proc.returncode != 0 and "--jobs must be a positive integer or 'auto'" in proc.stderr
