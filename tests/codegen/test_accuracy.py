"""The float build's precision report: every output entry's error against the double code over a
sampled box, entry by entry, in the manifest; deterministic; a double build has none."""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from modelgen.codegen.accuracy import (
    SAMPLES,
    SIGNIFICAND_BITS,
    PrecisionToleranceError,
    check_tolerance,
    entry_statistics,
    lossy_entries,
    summary_line,
)
from modelgen.codegen.backends.c import CConfig
from modelgen.codegen.build import BuildOptions, check_build, run_build
from modelgen.codegen.render import render_model
from modelgen.model.spec import load_spec
from tests.codegen.conftest import require_compiler

# x (a y + c) - y (b x + c) with a = 2^24 + 2 and b = 2^24 (both exact in float) is
# 2 x y + c (x - y): the float code forms the two products of size 2^24 |x y| (they sit in
# different sums, so no factoring joins them) whose rounding errors, about |x y| each, survive
# their difference; the benign entry is an ordinary product. The [ranges] table bounds x.
CANCEL = """\
name = "cancel"
states = ["x", "y"]
inputs = ["f"]

[parameters]
a = 16777218.0
b = 16777216.0
c = 0.5

[equations]
x = "x*(a*y + c) - y*(b*x + c) + f"
y = "c*x*y - y"

[ranges]
x = [0.5, 1.0]
"""


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MODELGEN_CACHE_DIR", str(tmp_path / "modelgen-cache"))


@pytest.fixture
def spec(tmp_path) -> Path:
    path = tmp_path / "cancel.toml"
    path.write_text(textwrap.dedent(CANCEL))
    return path


def _report(spec: Path, **config) -> dict:
    require_compiler("cc")
    out = render_model(load_spec(spec), CConfig(precision="float", **config), measure=True)
    return out.accuracy


def _entry(report: dict, function: str, entry: str) -> dict:
    rep = report["functions"][function]
    k = rep["entries"].index(entry)
    return {key: rep[key][k] for key in ("magnitude", "max_error", "ulps", "relative",
                                         "bits_lost", "non_finite")}  # fmt: skip


def test_the_cancelling_entry_loses_its_bits_and_the_benign_one_does_not(spec):
    report = _report(spec)
    assert report["measured"] and report["samples"] == SAMPLES
    rhs = report["functions"]["rhs"]
    assert rhs["entries"] == ["xdot[0]", "xdot[1]"]
    assert rhs["element_names"] == ["dx/dt", "dy/dt"]
    lost = _entry(report, "rhs", "xdot[0]")
    # |2 x y + c (x - y) + f| reaches about 4 over the box, the rounding errors about 1
    assert lost["bits_lost"] >= 18 and lost["relative"] > 1e-3
    assert lost["ulps"] == pytest.approx(lost["max_error"] / np.spacing(
        np.float32(lost["magnitude"])), rel=0.01)  # fmt: skip
    fine = _entry(report, "rhs", "xdot[1]")
    assert fine["bits_lost"] <= 2 and fine["relative"] < 1e-6
    assert report["worst"] == {"function": "rhs", "entry": "xdot[0]",
                               "bits_lost": lost["bits_lost"]}  # fmt: skip
    # the Jacobian's entries (sympy's derivative joins (a - b) y) are fine; matrices name (i, j)
    jac = report["functions"]["rhs_jac_x"]
    assert jac["element_names"][1] == "row 0, column 1"
    assert max(jac["bits_lost"]) <= 2
    named = [(e["function"], e["entry"]) for e in lossy_entries(report, 12)]
    assert ("rhs", "xdot[0]") in named and ("rhs", "xdot[1]") not in named
    assert "worst rhs xdot[0] (dx/dt)" in summary_line("cancel", report)


def test_the_box_is_the_files_ranges_and_the_parameter_values(spec):
    report = _report(spec)
    assert report["box"]["ranges"] == {"x": [0.5, 1.0]}
    assert str(spec) in report["box"]["source"] and "cancel.toml" in report["box"]["source"]
    # y is in the default [-1, 1]: dy/dt = (c x - 1) y reaches (0.5 * 1 - 1) * 1 in magnitude
    # at most, x in [0.5, 1] keeps c x - 1 within [-0.75, -0.5]
    mag = _entry(report, "rhs", "xdot[1]")["magnitude"]
    assert 0.6 < mag <= 0.75


def test_the_report_is_deterministic_and_strict_json(spec):
    first, second = _report(spec), _report(spec)
    assert first == second
    json.dumps(first, allow_nan=False)


def test_combined_coefficients_remove_the_loss(spec):
    report = _report(spec, combine_coefficients=True)
    assert _entry(report, "rhs", "xdot[0]")["bits_lost"] <= 2
    assert lossy_entries(report, 12) == []


def test_entry_statistics_by_hand():
    ref = np.array([[1.0, 0.0, np.nan, 2.0], [0.5, 0.0, 1.0, 1.0]])
    flt = np.array([[1.0 + 2.0**-20, 0.0, 5.0, np.inf], [0.5, 0.0, 1.0, 1.0]])
    s = entry_statistics(flt, ref)
    assert s["magnitude"] == [1.0, 0.0, 1.0, 2.0]
    assert s["ulps"][0] == pytest.approx(8.0, rel=1e-3)  # 2^-20 in ulps of 1 (2^-23)
    assert s["bits_lost"][:3] == [3.0, 0.0, 0.0]  # a NaN reference point is skipped
    assert s["relative"][1] == 0.0
    # infinite in float where double is finite: all bits lost, counted
    assert s["bits_lost"][3] == SIGNIFICAND_BITS and s["non_finite"][3] == 1


def test_a_double_build_has_no_report_and_a_float_build_has_one(spec, tmp_path):
    require_compiler("cc")
    run_build(BuildOptions(out_dir=tmp_path / "d", models=(str(spec),)))
    double = json.loads((tmp_path / "d" / "manifest.json").read_text())["models"]["cancel"]
    assert set(double) == {"input_hash", "precision", "templates_hash", "functions", "files",
                           "source", "source_sha256"}  # fmt: skip
    result = run_build(BuildOptions(out_dir=tmp_path / "f", models=(str(spec),),
                                    precision="float"))  # fmt: skip
    single = json.loads((tmp_path / "f" / "manifest.json").read_text())["models"]["cancel"]
    assert single["precision"] == "float"  # the real type, as before
    assert single["accuracy"] == result.accuracy["cancel"]
    assert single["accuracy"]["functions"]["rhs"]["bits_lost"][0] >= 18


def test_float_rebuilds_are_byte_identical_and_check_ignores_nothing_else(spec, tmp_path):
    require_compiler("cc")
    trees = []
    for name in ("a", "b"):
        out = tmp_path / name
        run_build(BuildOptions(out_dir=out, models=(str(spec),), precision="float",
                               use_cache=False))  # fmt: skip
        trees.append({p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()})
    assert trees[0] == trees[1]
    options = BuildOptions(out_dir=tmp_path / "a", models=(str(spec),), precision="float")
    assert check_build(options) == []  # from the cache this time: the report included
    (tmp_path / "a" / "cancel" / "cancel.c").write_text("/* edited */\n")
    assert check_build(options) == ["cancel/cancel.c"]


def test_the_tolerance_fails_before_anything_is_written(spec, tmp_path):
    require_compiler("cc")
    out = tmp_path / "gen"
    with pytest.raises(PrecisionToleranceError) as err:
        run_build(BuildOptions(out_dir=out, models=(str(spec),), precision="float",
                               precision_tolerance=12))  # fmt: skip
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith("--precision-tolerance 12: ")
    assert "the worst cancel rhs xdot[0] (dx/dt)" in text and "nothing was written" in text
    assert not (out / "manifest.json").exists()
    assert err.value.accuracy["cancel"]["measured"]
    # combined coefficients meet it
    run_build(BuildOptions(out_dir=out, models=(str(spec),), precision="float",
                           precision_tolerance=12, combine_coefficients=True))  # fmt: skip
    assert (out / "manifest.json").exists()


def test_an_unmeasured_module_fails_the_tolerance():
    with pytest.raises(PrecisionToleranceError, match="m cannot be checked, its float accuracy "
                       r"was not measured \(no values\)"):  # fmt: skip
        check_tolerance({"m": {"measured": False, "reason": "no values"}}, 12)
    check_tolerance({}, 12)  # nothing built: nothing to fail
    assert math.isfinite(SIGNIFICAND_BITS)
