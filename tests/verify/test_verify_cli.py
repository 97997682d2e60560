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


def test_verify_passes_on_freshly_generated_code(built, tmp_path):
    proc, rep = _verify_equivalence(built, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert rep["passed"] is True
    names = [c["name"] for c in rep["checks"]]
    for fn in ("rhs", "rhs_jac_x", "rhs_jac_u", "output"):
        assert f"equivalence generated auv_body_3dof.{fn} [c:gcc, double]" in names
        assert f"equivalence generated auv_body_3dof.{fn} [numpy, double]" in names
    worst = max(e["worst_error"] for e in rep["equivalence"])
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
    failed = {c["name"] for c in rep["checks"] if not c["passed"]}
    assert "equivalence generated auv_body_3dof.rhs [c:gcc, double]" in failed
    assert "generated auv_body_3dof: files match manifest" in failed
    assert "equivalence generated auv_body_3dof.rhs [numpy, double]" not in failed
    assert "FAILED: equivalence generated auv_body_3dof.rhs [c:gcc, double]" in proc.stderr
    assert "worst scaled error" in proc.stderr


def test_verify_fails_on_a_hand_edited_numpy_module(built, tmp_path):
    gen = _corrupt_copy(built, tmp_path, "auv_body_3dof.py", "xdot[..., 2] = u_1",
                        "xdot[..., 2] = 1.000001*u_1")
    proc, rep = _verify_equivalence(gen, tmp_path)
    assert proc.returncode == 1
    failed = {c["name"] for c in rep["checks"] if not c["passed"]}
    assert "equivalence generated auv_body_3dof.rhs [numpy, double]" in failed


CONTROLLERS = ("thesis_3_5_rde_stable", "thesis_3_5_pdc")


@pytest.fixture(scope="module")
def built_with_controllers(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("genc") / "generated"
    run_build(BuildOptions(out_dir=out, models=("auv_body_3dof",), controllers=CONTROLLERS,
                           use_cache=False))
    return out


def _corrupt_controller(built: Path, tmp: Path, module: str, filename: str, old: str,
                        new: str) -> Path:
    import shutil

    gen = tmp / "generated"
    shutil.copytree(built, gen)
    path = gen / "controllers" / module / filename
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return gen


def test_verify_checks_the_committed_controllers(built_with_controllers, tmp_path):
    proc, rep = _verify_equivalence(built_with_controllers, tmp_path)
    assert proc.returncode == 0, proc.stderr
    names = {c["name"] for c in rep["checks"]}
    for module in CONTROLLERS:
        assert f"generated controllers/{module}: files match manifest" in names
        assert f"generated controllers/{module}: up to date" in names
        for impl in ("c:gcc", "numpy"):
            assert f"equivalence generated controller {module}.control [{impl}, double]" in names


def test_verify_fails_on_a_hand_edited_committed_controller(built_with_controllers, tmp_path):
    gen = _corrupt_controller(built_with_controllers, tmp_path, "thesis_3_5_rde_stable",
                              "thesis_3_5_rde_stable.c", "u[1] = xrdot[2]",
                              "u[1] = xrdot[1]")
    proc, rep = _verify_equivalence(gen, tmp_path)
    assert proc.returncode == 1
    failed = {c["name"] for c in rep["checks"] if not c["passed"]}
    assert "generated controllers/thesis_3_5_rde_stable: files match manifest" in failed
    assert ("equivalence generated controller thesis_3_5_rde_stable.control [c:gcc, double]"
            in failed)
    assert ("equivalence generated controller thesis_3_5_rde_stable.control [numpy, double]"
            not in failed)


def test_scenario_closed_loop_runs_the_committed_controller(built_with_controllers, tmp_path):
    """The scenario simulates with the committed files: a hand edit of the committed numpy PDC
    module shows up as a failed closed-loop check (and a manifest mismatch)."""
    gen = _corrupt_controller(built_with_controllers, tmp_path, "thesis_3_5_pdc",
                              "thesis_3_5_pdc.py", "u[..., 1] = ", "u[..., 1] = 1.001*")
    sc = _short_scenario(tmp_path, ["thesis_pdc"])
    proc = _run("verify", "--scenario", str(sc), "--scenarios-only", "--no-float", "--compiler",
                "gcc", "--generated", str(gen), "--json", "-")
    rep = json.loads(proc.stdout)
    assert proc.returncode == 1
    src = rep["scenarios"]["thesis-3.5"]["controller_sources"]["thesis_pdc"]
    assert src["committed"] and src["path"] == str(gen / "controllers" / "thesis_3_5_pdc")
    checks = {c["name"]: c["passed"] for c in rep["checks"]}
    assert checks["thesis-3.5: thesis_pdc closed loop, generated numpy vs symbolic reference"] \
        is False
    assert checks["thesis-3.5: thesis_pdc closed loop, generated c vs symbolic reference"] is True
    assert checks["thesis-3.5: generated controllers/thesis_3_5_pdc: files match manifest"] \
        is False


def test_a_shipped_controller_missing_from_generated_is_a_failure(built, tmp_path):
    # `built` holds one model and no controllers: the scenario still runs (on a copy rendered
    # on the fly) but verify fails, naming the missing committed module
    sc = _short_scenario(tmp_path, ["thesis_pdc"])
    proc = _run("verify", "--scenario", str(sc), "--scenarios-only", "--no-float", "--compiler",
                "gcc", "--generated", str(built), "--json", "-")
    rep = json.loads(proc.stdout)
    assert proc.returncode == 1
    checks = {c["name"]: c["passed"] for c in rep["checks"]}
    assert checks["thesis-3.5: committed controllers/thesis_3_5_pdc present"] is False
    assert rep["scenarios"]["thesis-3.5"]["controller_sources"]["thesis_pdc"]["committed"] is False


def _short_scenario(tmp_path: Path, controllers: list[str]) -> Path:
    text = (scenarios_dir() / "thesis-3.5.toml").read_text()
    text = text.replace('controllers = ["rde_as_printed", "rde_stable", "lmi_pdc", "thesis_pdc"]',
                        f"controllers = {json.dumps(controllers)}")
    text = text.replace("horizon = 10.0", "horizon = 1.0")
    sc = tmp_path / "thesis-3.5.toml"
    sc.write_text(text)
    return sc


def test_missing_compiler_is_reported_not_passed(built, tmp_path):
    proc = _run("verify", "--generated", str(built), "--equivalence-only", "--no-float",
                "--compiler", "no-such-cc")
    assert proc.returncode == 1
    assert "C compiler 'no-such-cc' not found" in proc.stderr


def test_missing_generated_code_is_a_failure(tmp_path):
    proc = _run("verify", "--generated", str(tmp_path / "nothing"), "--equivalence-only")
    assert proc.returncode == 1 and "nothing generated to verify" in proc.stderr


def test_unknown_scenario_is_one_line_error():
    proc = _run("verify", "--scenario", "nope")
    assert proc.returncode == 1
    assert proc.stderr.strip().startswith("modelgen: error: unknown scenario 'nope'")
    assert "Traceback" not in proc.stderr


def test_scenario_report_follows_the_json_contract(tmp_path):
    # a short variant of thesis-3.5 (2 s, without rde_stable) keeps this test fast; without the
    # well-posed RDE the claim's RDE half cannot be read, which must fail as "not checked"
    text = (scenarios_dir() / "thesis-3.5.toml").read_text()
    text = text.replace('controllers = ["rde_as_printed", "rde_stable", "lmi_pdc", "thesis_pdc"]',
                        'controllers = ["rde_as_printed", "lmi_pdc", "thesis_pdc"]')
    text = text.replace("horizon = 10.0", "horizon = 2.0")
    sc = tmp_path / "thesis-3.5.toml"
    sc.write_text(text)
    rep_dir = tmp_path / "report"
    proc = _run("verify", "--scenario", str(sc), "--scenarios-only", "--no-float", "--compiler",
                "gcc", "--report", str(rep_dir), "--json", "-")
    rep = json.loads(proc.stdout)
    assert {"passed", "checks", "scenarios"} <= set(rep)
    assert all({"name", "passed", "detail"} <= set(c) for c in rep["checks"])
    failed = [c for c in rep["checks"] if not c["passed"]]
    assert [c["name"] for c in failed] == ["thesis-3.5: claim 'RDE ~2.0 s vs LMI > 7.0 s' "
                                           "verdict recorded"]
    assert failed[0]["detail"].startswith("NOT CHECKED")
    assert rep["passed"] is False and proc.returncode == 1
    s = rep["scenarios"]["thesis-3.5"]
    assert len(s["local_models"]["A"]) == 4 and len(s["local_models"]["B"]) == 4
    lmi = s["lmi_pdc"]
    assert {"status", "gains", "lyapunov", "decay_rate", "solve_time_s"} <= set(lmi)
    assert lmi["status"] == "feasible" and len(lmi["gains"]) == 4 and lmi["decay_rate"] > 0
    assert {"status", "t_event"} <= set(s["rde_as_printed"])
    assert s["rde_as_printed"]["status"] in ("ok", "finite_escape", "lost_positive_definiteness")
    for name in ("lmi_pdc", "thesis_pdc"):
        m = s["controllers"][name]
        for key in ("settling_time_s", "iae", "final_error", "control_energy", "max_gain_norm"):
            assert key in m
        assert m["codegen_deviation"]["c"] <= 1e-6 and m["codegen_deviation"]["numpy"] <= 1e-6
    assert (rep_dir / "report.json").is_file() and (rep_dir / "report.md").is_file()
    assert (rep_dir / "thesis-3.5-states.png").is_file()
    assert (rep_dir / "thesis-3.5-gain.png").is_file()
    assert (rep_dir / "thesis-3.5-states-thesis_pdc.png").is_file()
    assert (rep_dir / "thesis-3.5-eigP.png").is_file()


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
    assert "thesis-3.5.toml: [scenario] horizn: unknown key" in proc.stderr
