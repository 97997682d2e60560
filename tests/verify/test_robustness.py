"""Robustness claims in scenario files: schema, the campaign verdict, and not-run listing."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError
from modelgen.verify.claims.robustness import robustness_part

ROOT = Path(__file__).resolve().parents[2]
CLAIM = ('robustness = [{ text = "converges from nearby starts", case = "rde_stable", '
         'samples = 6, seed = 3, vary_x0 = ["p=+-0.5"], metric = "final_error", '
         'fraction = 0.5, below = LIMIT }]\n')  # fmt: skip


def _scenario(tmp_path: Path, claim: str) -> Path:
    text = (ROOT / "verify" / "scenarios" / "thesis-3.5.toml").read_text()
    text = text.replace("[claims]\n", "[claims]\n" + claim, 1)
    path = tmp_path / "thesis-3.5.toml"  # a scenario is named like its file
    path.write_text(text)
    return path


def test_verdict_is_the_share_of_samples_within_the_bound(tmp_path):
    # the same campaign through `modelgen sweep --table` (an independent reading of the
    # per-sample rows): the claim holds iff the share within the bound reaches `fraction`
    table = tmp_path / "rows.csv"
    path = _scenario(tmp_path, CLAIM.replace("LIMIT", "1.0"))
    subprocess.run([sys.executable, "-m", "modelgen", "sweep", str(path), "--case", "rde_stable",
                    "--samples", "6", "--seed", "3", "--vary-x0", "p=+-0.5", "--workers", "0",
                    "--table", str(table), "--format", "csv"], check=True, capture_output=True)
    finals = sorted(float(r["final_error"]) for r in csv.DictReader(table.open()))
    for limit, want in ((finals[-1] * 1.01, True), (finals[0] * 0.99, False)):
        sc = load_scenario(_scenario(tmp_path, CLAIM.replace("LIMIT", repr(limit))))
        part = sc.section("claims")["robustness"][0]
        got = robustness_part(part, sc, lambda _m: None)
        assert got["holds"] is want
        assert f"of {len(finals)} samples" in got["evidence"]


@pytest.mark.parametrize("claim, message", [
    (CLAIM.replace("samples = 6", "samples = 5000").replace("LIMIT", "1"), "at most 2000"),
    (CLAIM.replace('vary_x0 = ["p=+-0.5"], ', "").replace("LIMIT", "1"), "nothing varies"),
    (CLAIM.replace('case = "rde_stable"', 'case = "nope"').replace("LIMIT", "1"), "no case"),
    (CLAIM.replace("below = LIMIT", "below = 1, above = 0"), "exactly one of"),
])
def test_bad_robustness_claims_are_one_clear_error(tmp_path, claim, message):
    with pytest.raises(ModelgenError, match=message):
        load_scenario(_scenario(tmp_path, claim))


def test_with_no_robustness_the_claims_are_listed_as_not_checked():
    from modelgen.verify import closed_loop as cl
    from modelgen.verify.phases import ScenarioEnv
    from modelgen.verify.phases.claims import Robustness
    from modelgen.verify.runner import VerifyOptions

    sc = load_scenario("thesis-5.7")
    report: dict = {}
    env = ScenarioEnv(sc.name, Path("."), Path("."), [], False, report, lambda _m: None, None,
                      False)  # fmt: skip
    setup = cl.build_setup(sc, only=("pdc",))
    assert Robustness().run(env, setup) == []
    assert [r["holds"] for r in env.out["robustness"]] == [None, None]
    assert all("robustness" in line for line in report["not_checked"])
    assert VerifyOptions().robustness is True  # run by default
