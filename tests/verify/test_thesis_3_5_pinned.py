"""thesis-3.5 through the Controller protocol gives the numbers recorded before it existed.

``data/thesis_3_5_baseline.json`` was recorded from main at aba1f71 (the if-chain runner) with
``modelgen verify --scenario thesis-3.5 --json``. Every metric of every case, the as-printed
escape time, the LMI decay rates and the certificate of the printed gains must agree within
1e-9 relative (numbers that are zero up to rounding, like lambda_min(P) at the escape, within
1e-12 absolute).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from modelgen.verify.runner import VerifyOptions, run_verify

BASELINE = json.loads((Path(__file__).parent / "data" / "thesis_3_5_baseline.json").read_text())
REL, ABS = 1e-9, 1e-12


@pytest.fixture(scope="module")
def scenario() -> dict:
    report = run_verify(
        VerifyOptions(
            scenarios=("thesis-3.5",), compilers=("gcc",), float_builds=False, skip_equivalence=True
        )
    )
    return report["scenarios"]["thesis-3.5"]


def _same(new, old, where: str) -> None:
    if isinstance(old, dict):
        assert set(old) <= set(new), f"{where}: missing {set(old) - set(new)}"
        for k, v in old.items():
            _same(new[k], v, f"{where}.{k}")
    elif isinstance(old, list):
        assert len(new) == len(old), where
        for k, (a, b) in enumerate(zip(new, old, strict=True)):
            _same(a, b, f"{where}[{k}]")
    elif isinstance(old, float):
        assert new == pytest.approx(old, rel=REL, abs=ABS), where
    else:
        assert new == old, where


@pytest.mark.parametrize("case", sorted(BASELINE["controllers"]))
def test_every_metric_of_every_case_is_unchanged(scenario, case):
    _same(scenario["cases"][case]["metrics"], BASELINE["controllers"][case], case)


def test_the_as_printed_escape_is_unchanged(scenario):
    m = scenario["cases"]["rde_as_printed"]["metrics"]
    old = BASELINE["as_printed_event"]
    assert m["status"] == old["status"] == "lost_positive_definiteness"
    assert m["t_event"] == pytest.approx(old["t_event"], rel=REL)
    _same(m["integrator"]["event"], old["event"], "event")


def test_the_lmi_designs_are_unchanged(scenario):
    design = scenario["cases"]["lmi_pdc"]["design"]
    assert design["decay_rate"] == pytest.approx(BASELINE["lmi_decay_rate"], rel=REL)
    assert design["comparison"]["decay_rate"] == pytest.approx(
        BASELINE["tuan2001_decay_rate"], rel=REL
    )
    _same(design["gains"], BASELINE["lmi_gains"], "lmi gains")


def test_the_printed_gains_certificate_is_unchanged(scenario):
    design = scenario["cases"]["thesis_pdc"]["design"]
    assert design["certified"]["decay_rate"] == pytest.approx(
        BASELINE["thesis_gains_certified_decay_rate"], rel=REL
    )
    assert design["certified"]["status"] == BASELINE["thesis_gains_status"]["minus_convention"]
    assert design["as_printed_sign"]["status"] == BASELINE["thesis_gains_status"]["plus_as_printed"]


def test_the_rde_design_constants_are_unchanged(scenario):
    _same(scenario["cases"]["rde_stable"]["design"], BASELINE["rde_design"], "rde design")


def test_the_claim_verdict_is_unchanged(scenario):
    # recorded as "NOT CONFIRMED (the LMI half holds, the RDE half does not)"
    assert BASELINE["claim_overall"].startswith("NOT CONFIRMED (the LMI half holds")
    holds = {tuple(p["cases"]): p["holds"] for p in scenario["claim"]["parts"]}
    assert holds == {("rde_stable",): False, ("lmi_pdc", "thesis_pdc"): True}
