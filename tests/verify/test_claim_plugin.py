"""Claim types by registry, proved: a claim type defined only in this test's plug-in file
(``toy/within_claim.py``) is validated by scenario parsing through its own schema and judged
by ``modelgen verify``, with no library file changed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.controllers.registry import load_plugin
from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError
from modelgen.verify.claims import BUILT_IN, claim_types

TOY = Path(__file__).parent / "toy"
MODELGEN = [str(Path(sys.executable).parent / "modelgen")]
WITHIN = """
[claims]
within = [
  { text = "pd's final error is below a billion", cases = ["pd"], metric = "final_error", low = 0, high = 1e9 },
  { text = "pd's final error is above a billion", cases = ["pd"], metric = "final_error", low = 1e9, high = 2e9 },
]
"""  # noqa: E501


def _scenario(tmp_path: Path, claims: str = WITHIN) -> Path:
    path = tmp_path / "toy-pd.toml"  # a scenario is named like its file
    path.write_text((TOY / "toy-pd.toml").read_text() + claims)
    return path


def _verify(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [*MODELGEN, "verify", *args], capture_output=True, text=True, env=env, timeout=600
    )


def test_the_built_in_claim_types_are_one_module_each():
    import importlib

    for name in BUILT_IN:
        module = importlib.import_module(f"modelgen.verify.claims.{name}")
        assert claim_types()[name].judge.__module__ == module.__name__


def test_a_plugin_claim_type_is_judged_by_verify(tmp_path):
    proc = _verify(
        "--plugin", str(TOY / "filtered_pd.py"), "--plugin", str(TOY / "within_claim.py"),
        "--scenario", str(_scenario(tmp_path)), "--scenarios-only", "--no-float", "--json", "-",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    sc = rep["scenarios"]["toy-pd"]
    final = sc["cases"]["pd"]["metrics"]["final_error"]
    parts = sc["claim"]["parts"]
    # the verdict agrees with the metric the report records, read here on its own
    assert [p["holds"] for p in parts] == [0 <= final <= 1e9, 1e9 <= final <= 2e9]
    assert all(p["cases"] == ["pd"] for p in parts)
    assert sc["claim"]["overall"].startswith("NOT CONFIRMED")
    assert {c["id"]: c["passed"] for c in rep["checks"]}["toy-pd/claim"] is True


def test_a_claim_type_without_its_plugin_is_one_line_and_writes_nothing(tmp_path):
    path = _scenario(tmp_path)
    report = tmp_path / "report"
    proc = _verify("--plugin", str(TOY / "filtered_pd.py"), "--scenario", str(path),
                   "--scenarios-only", "--report", str(report))  # fmt: skip
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    n = 1 + path.read_text().splitlines().index("within = [")
    known = ", ".join(["states", *BUILT_IN])
    assert (
        line == f"modelgen: error: toy-pd.toml:{n}: [claims] within: unknown key (known: {known})"
    )
    assert not report.exists()


def test_a_plugin_claim_part_is_validated_through_its_schema(tmp_path):
    load_plugin(TOY / "filtered_pd.py")
    assert load_plugin(TOY / "within_claim.py") == []  # a plug-in may register claim types only
    sc = load_scenario(_scenario(tmp_path))
    assert [p["high"] for p in sc.section("claims")["within"]] == [1e9, 2e9]
    bad = _scenario(tmp_path, WITHIN.replace("low = 1e9", "low = 3e9"))
    with pytest.raises(ModelgenError, match=r"toy-pd.toml:\d+: \[claims\] within\[2\] low: must"):
        load_scenario(bad)
    with pytest.raises(ModelgenError, match=r"within\[1\] cases: no case 'nope'"):
        load_scenario(_scenario(tmp_path, WITHIN.replace('["pd"]', '["nope"]', 1)))


def test_a_claim_type_name_already_taken_is_refused_naming_both(tmp_path):
    plugin = tmp_path / "dup.py"
    text = (TOY / "within_claim.py").read_text()
    plugin.write_text(text.replace('register_claim("within"', 'register_claim("metric"'))
    with pytest.raises(ModelgenError) as err:
        load_plugin(plugin)
    assert str(err.value) == (
        "claim type 'metric' is registered twice "
        "(modelgen.verify.claims.metric and modelgen_plugin_dup)"
    )
