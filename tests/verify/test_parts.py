"""Scenario parts: several references of one experiment, merged into the parent's report."""

from modelgen.verify.parts import merge_parts, parts_of, with_parts


def test_the_appendix_d_scenario_runs_with_its_parts():
    assert parts_of("thesis-appD") == ("thesis-appD-corrected", "thesis-appD-spiral")
    assert with_parts(["thesis-appD"]) == [
        "thesis-appD",
        "thesis-appD-corrected",
        "thesis-appD-spiral",
    ]
    # a part named on its own runs alone; a name is never run twice
    assert with_parts(["thesis-appD-spiral"]) == ["thesis-appD-spiral"]
    assert with_parts(["thesis-appD-spiral", "thesis-appD"]).count("thesis-appD-spiral") == 1
    assert parts_of("thesis-3.5") == ()


def _metrics(tag):
    claim = {"text": "claim one", "verdict": f"REFUTED {tag}", "evidence": f"because {tag}"}
    return {"iae": tag, "claims": {"one": claim}}


def test_the_parent_gets_metrics_per_reference_variants_and_claims_per_run():
    report = {
        "scenarios": {
            "thesis-appD": {
                "cases": {"bs": {"design": {"singular_set": ["u = 0"]}}, "skipped": {}},
                "controllers": {"bs": _metrics("c"), "sta": _metrics("cs")},
            },
            "thesis-appD-spiral": {"controllers": {"bs": _metrics("s")}},
            "thesis-appD-corrected": {"controllers": {"bs": _metrics("cc")}},
        }
    }
    merge_parts(report)
    out = report["scenarios"]["thesis-appD"]
    assert out["references"] == ["circular", "spiral"]
    assert out["singular_set"] == ["u = 0"]
    assert out["controllers"]["bs"]["circular"]["iae"] == "c"
    assert out["controllers"]["bs"]["spiral"]["iae"] == "s"
    assert set(out["controllers"]["sta"]) == {"circular"}
    corrected = out["variants"]["corrected parameters"]["controllers"]
    assert corrected == {"bs": {"circular": _metrics("cc")}}
    runs = out["claims"]["one"]["runs"]
    assert out["claims"]["one"]["text"] == "claim one"
    assert runs["circular, corrected parameters"]["bs"]["verdict"] == "REFUTED cc"
    assert runs["spiral"]["bs"] == {"verdict": "REFUTED s", "evidence": "because s"}
    # the parts keep their own sections
    assert report["scenarios"]["thesis-appD-spiral"]["controllers"]["bs"]["iae"] == "s"
