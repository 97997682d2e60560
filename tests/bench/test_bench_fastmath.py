"""bench/fastmath.py --quick: the exhaustive check's smoke run, every function within bound."""

from __future__ import annotations

import shutil

import pytest

from modelgen.codegen.fastmath import FUNCTIONS

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")


def test_fastmath_quick_checks_every_function_within_its_bound(run_quick):
    result = run_quick("fastmath.py")
    assert result["stride"] == 65521
    assert set(result["rows"]) == {f.name for f in FUNCTIONS}
    for name, r in result["rows"].items():
        assert r["checked"] > 10_000 and r["met"] and r["over"] == 0, name
        assert 0 < r["approx_bound"] < r["bound_a"], name
