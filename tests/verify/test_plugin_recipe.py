"""The recipe of docs/controllers.md, proved: a controller and a scenario defined only in this
test's own files (``toy/``) build, compile and pass ``modelgen verify --scenario FILE``.

The toy controller (a PD law with a first-order filter state) runs on a model with parameters
(``params = "thesis-5.7"``), against a reference and a disturbance given as functions of t.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

TOY = Path(__file__).parent / "toy"
MODELGEN = [str(Path(sys.executable).parent / "modelgen")]


def _verify(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [*MODELGEN, "verify", *args], capture_output=True, text=True, env=env, timeout=600
    )


def test_a_plugin_controller_passes_verify_with_no_library_edit(tmp_path):
    report = tmp_path / "report"
    proc = _verify(
        "--plugin",
        str(TOY / "filtered_pd.py"),
        "--scenario",
        str(TOY / "toy-pd.toml"),
        "--scenarios-only",
        "--no-float",
        "--report",
        str(report),
        "--json",
        "-",
    )
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    ids = {c["id"]: c["passed"] for c in rep["checks"]}
    for cid in (
        "toy-pd/pd/codegen_numpy",
        "toy-pd/pd/codegen_c",
        "toy-pd/pd/simulated",
        "toy-pd/pd/step/numpy",
        "toy-pd/pd/step/c-gcc",
    ):
        assert ids[cid] is True, cid
    # the closed loop (with r(t) and its symbolic derivatives inside), generated and checked
    # pointwise at states of the case's run
    for fn in ("loop_rhs", "loop_outputs", "loop_plant_rhs"):
        for impl in ("numpy", "c:gcc"):
            assert ids[f"equivalence/loop_pd/toy_pd_pd_loop.{fn}/{impl}/double"], (fn, impl)
    case = rep["scenarios"]["toy-pd"]["cases"]["pd"]
    assert case["metrics"]["status"] == "ok" and case["source"]["committed"] is False
    # the model measures its whole state (y = x): the case reading the output runs the same loop
    by_output = rep["scenarios"]["toy-pd"]["cases"]["pd_output"]["metrics"]
    assert by_output["final_error"] == case["metrics"]["final_error"]
    assert ids["toy-pd/pd_output/codegen_c"] and ids["toy-pd/pd_output/simulated"]
    # the module was generated, compiled and checked function by function
    generated = report / "generated" / "toy-pd" / "toy_pd_pd"
    assert {p.name for p in generated.iterdir()} >= {
        "toy_pd_pd.c",
        "toy_pd_pd.h",
        "toy_pd_pd.py",
        "main.c",
    }
    header = (generated / "toy_pd_pd.h").read_text()
    assert "} toy_pd_pd_state_t;" in header and "classic Runge-Kutta 4" in header


def _bad_plugin(tmp_path: Path, old: str, new: str) -> Path:
    text = (TOY / "filtered_pd.py").read_text()
    assert old in text
    path = tmp_path / "bad_pd.py"
    path.write_text(text.replace(old, new))
    return path


def test_a_state_block_derivative_of_the_wrong_shape_is_one_line_and_writes_nothing(tmp_path):
    plugin = _bad_plugin(tmp_path, "(ev - sp.Matrix(self.f)) / tau", "sp.Matrix([1, 2, 3])")
    report = tmp_path / "report"
    proc = _verify(
        "--plugin",
        str(plugin),
        "--scenario",
        str(TOY / "toy-pd.toml"),
        "--scenarios-only",
        "--report",
        str(report),
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "modelgen: error: toy-pd.toml: [[case]] pd: state block 'f': derivative has shape "
        "(3, 1), the block has shape (2, 1)"
    ]
    assert not report.exists()


def test_an_unknown_case_kind_is_one_line_and_writes_nothing(tmp_path):
    scenario = tmp_path / "toy-pd.toml"
    scenario.write_text((TOY / "toy-pd.toml").read_text())
    report = tmp_path / "report"
    proc = _verify("--scenario", str(scenario), "--scenarios-only", "--report", str(report))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    kind = 1 + (TOY / "toy-pd.toml").read_text().splitlines().index('kind = "toy_filtered_pd"')
    assert line == (
        f"modelgen: error: toy-pd.toml:{kind}: [[case]] pd kind: unknown case kind "
        "'toy_filtered_pd' (known: backstepping, neuro_fuzzy, pd_deadzone, pdc, pdc_observer, "
        "rde_output, rde_tracking)"
    )
    assert not report.exists()


def test_a_reference_with_an_unknown_function_is_one_line(tmp_path):
    scenario = tmp_path / "toy-pd.toml"
    scenario.write_text(
        (TOY / "toy-pd.toml").read_text().replace('"sin(0.5*t)"', '"wobble(0.5*t)"')
    )
    proc = _verify(
        "--plugin", str(TOY / "filtered_pd.py"), "--scenario", str(scenario), "--scenarios-only"
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert re.match(r"modelgen: error: toy-pd.toml:\d+: \[reference\] x\[1\]: ", line), line
    assert "wobble" in line


def test_a_missing_parameter_set_is_one_line(tmp_path):
    scenario = tmp_path / "toy-pd.toml"
    scenario.write_text((TOY / "toy-pd.toml").read_text().replace('"thesis-5.7"', '"nope"'))
    proc = _verify(
        "--plugin", str(TOY / "filtered_pd.py"), "--scenario", str(scenario), "--scenarios-only"
    )
    assert proc.returncode == 1
    (line,) = proc.stderr.strip().splitlines()
    assert re.match(r"modelgen: error: toy-pd.toml:\d+: \[scenario\] params: ", line), line
    assert "nope" in line
