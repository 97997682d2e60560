"""`modelgen build --fast-math BUDGET`: each call site's choice and bound in the C, the header
and the manifest, the sites no approximation meets named, bad budgets refused in one line, and
the measured float error within the float build's own plus the recorded propagated bound."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from modelgen.cli import main
from tests.codegen.conftest import require_compiler

MODEL = "auv_earth_4dof"


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MODELGEN_CACHE_DIR", str(tmp_path / "modelgen-cache"))


@pytest.fixture(scope="module")
def builds(tmp_path_factory) -> dict:
    """The model built in float with libm and with ``--fast-math 1e-5`` (once for the module:
    each build is seconds): ``{"plain": (result, folder), "fast": (result, folder)}``."""
    require_compiler("cc")
    root = tmp_path_factory.mktemp("fast-math")
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MODELGEN_CACHE_DIR", str(root / "modelgen-cache"))
        for label, extra in (("plain", ()), ("fast", ("--fast-math", "1e-5"))):
            result = run("--precision", "float", *extra, "--out", str(root / label))
            assert result.exit_code == 0, result.output
            out[label] = (result, root / label)
    return out


def run(*args: str):
    return CliRunner().invoke(main, ["build", "--model", MODEL, *args])


def _manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())


@pytest.mark.parametrize("budget", ["0", "-1e-5", "nan", "inf", "tight"])
def test_a_budget_that_is_not_a_positive_finite_number_is_one_line_and_writes_nothing(
    budget, tmp_path
):
    out = tmp_path / "gen"
    result = run("--precision", "float", "--fast-math", budget, "--out", str(out))
    assert result.exit_code != 0
    (line,) = result.output.strip().splitlines()
    assert f"--fast-math {budget}" in line and "positive finite" in line
    assert not out.exists()


def test_fast_math_needs_a_float_build(tmp_path):
    result = run("--fast-math", "1e-5", "--out", str(tmp_path / "gen"))
    assert result.exit_code != 0 and "needs a float build" in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_each_site_within_the_budget_calls_the_certified_function_and_records_its_bound(builds):
    result, out = builds["fast"]
    source = (out / MODEL / f"{MODEL}.c").read_text()
    header = (out / MODEL / f"{MODEL}.h").read_text()
    assert '#include "modelgen_fastmath.h"' in source
    fns = _manifest(out)["models"][MODEL]["functions"]
    for name in ("rhs", "rhs_jac_x", "rhs_jac_u"):
        sites = fns[name]["fast_math"]["sites"]
        assert {s["call"] for s in sites} == {"sin(psi)", "cos(psi)"}
        assert all(s["choice"] == f"modelgen_fm_{s['function']}f" for s in sites)
        assert 0 < sum(s["propagated_bound"] for s in sites) <= 1e-5
        for s in sites:
            assert f"{name}: {s['call']} -> {s['choice']}, bound" in header
    assert source.count("modelgen_fm_cosf(x[3], &fm_status_)") == 3
    assert "modelgen_fastmath.c" in (out / "modelgen.mk").read_text()
    assert (out / "modelgen_fastmath.c").is_file()
    assert f"modelgen: fast-math: {MODEL}_rhs: 2 of 2 call sites certified" in result.stderr


def test_the_measured_error_stays_within_the_float_error_plus_the_propagated_bound(builds):
    # The precision report compares the float C (here calling the certified functions) with
    # the double code at the same points; the libm float build's error there plus the recorded
    # first-order bound (relative to the entry's magnitude) must cover the fast build's error.
    plain, fast = builds["plain"][1], builds["fast"][1]
    assert "modelgen_fm_" not in (plain / MODEL / f"{MODEL}.c").read_text()
    base, with_fm = _manifest(plain)["models"][MODEL], _manifest(fast)["models"][MODEL]
    checked = 0
    for name, after in with_fm["accuracy"]["functions"].items():
        sites = with_fm["functions"][name]["fast_math"]["sites"]
        bound = sum(s["propagated_bound"] for s in sites if s["choice"] != "libm")
        before = base["accuracy"]["functions"][name]
        assert after["entries"] == before["entries"]
        for k, entry in enumerate(after["entries"]):
            allowed = before["max_error"][k] + bound * after["magnitude"][k]
            assert after["max_error"][k] <= allowed, (name, entry)
            checked += 1
    assert checked > 0


def test_a_site_no_approximation_meets_keeps_libm_and_the_build_names_it(tmp_path):
    require_compiler("cc")
    out = tmp_path / "gen"
    result = run("--precision", "float", "--fast-math", "1e-12", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert (f"modelgen: fast-math: {MODEL}_rhs: cos(psi) keeps libm: its propagated bound "
            in result.stderr)  # fmt: skip
    assert "alone exceeds the budget 1e-12" in result.stderr
    source = (out / MODEL / f"{MODEL}.c").read_text()
    assert "modelgen_fm_" not in source and "modelgen_fastmath.h" not in source


def test_the_atmega2560_build_compiles_the_fast_math_module_for_the_target(tmp_path):
    if shutil.which("avr-gcc") is None:
        pytest.skip("avr-gcc is not installed (.ci/run installs it)")
    out = tmp_path / "avr"
    result = run("--target", "atmega2560", "--fast-math", "1e-5", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert _manifest(out)["sizes"][MODEL]["rhs"]["flash"] > 0
