"""bench/riccati_kernel.py --quick: one size on each side of the kernel's threshold."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(
    shutil.which("valgrind") is None or shutil.which("gcc") is None,
    reason="needs gcc and valgrind",
)


def test_riccati_kernel_quick_measures_both_forms(run_quick):
    sizes = run_quick("riccati_kernel.py")["sizes"]
    assert set(sizes) == {"3", "8"}
    assert sizes["3"]["used"] == "straight-line" and sizes["8"]["used"] == "kernel"
    assert all(r["straight_ir"] > 0 and r["kernel_ir"] > 0 for r in sizes.values())
