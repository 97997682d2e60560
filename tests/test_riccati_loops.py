"""bench/riccati_loops.py, the benchmarks' loop-shaped Riccati kernel: what its definition
refuses, the shape of its loops and of its status sum (its values against the dense formula
are checked in tests/codegen/test_ir.py, beside the library's straight-line program)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
import sympy as sp

from modelgen.errors import ModelgenError

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from riccati_loops import _two_chain_sum, kernel_c_lines, riccati_kernel  # noqa: E402


def test_riccati_kernel_rejects_what_the_definition_rejects():
    asym = sp.eye(6) + sp.Matrix(6, 6, lambda i, j: i)
    with pytest.raises(ModelgenError, match="R is not symmetric"):
        riccati_kernel(sp.eye(6), asym, sp.eye(6))
    with pytest.raises(ModelgenError, match=r"Q has shape \(5, 5\)"):
        riccati_kernel(sp.eye(6), sp.eye(6), sp.eye(5))


def test_kernel_check_sum_is_two_chains_of_stored_entries():
    assert _two_chain_sum(["a", "b", "c", "d", "e"]) == "(a + b + c) + (d + e)"
    assert _two_chain_sum(["a", "b"]) == "a + b"


@pytest.mark.parametrize("n", [7, 8])
def test_riccati_kernel_loops_have_two_lanes_per_iteration_and_store_every_entry(n):
    """Every loop runs an even number of lanes two at a time; a row of odd packed length starts
    one lane early and the row before it (same loop, later statement) stores over that lane;
    only for odd n is row 0's diagonal straight-line code."""
    xs = sp.symbols("x0:2", real=True)
    A = sp.Matrix(n, n, lambda i, j: xs[(i + j) % 2] if (i + j) % 3 else 0)
    k = riccati_kernel(A, sp.eye(n) + sp.diag(*xs, *([0] * (n - 2))), sp.eye(n))
    lines, _, _ = kernel_c_lines(k, "P", "dP", "double", lambda e: f"{float(e)!r}")
    loops = [ln for ln in lines if ln.lstrip().startswith("for (j = ")]
    body_loops = [ln for ln in loops if "j += 2" in ln]
    assert len(body_loops) == n // 2
    for ln in body_loops:
        lo, hi = map(int, re.search(r"j = (\d+); j < (\d+)", ln).groups())
        assert (hi - lo) % 2 == 0
    # straight-line stores (not the Q corrections, which are "-=" or "+=")
    stored = {int(m.group(1)) for ln in lines if (m := re.match(r"dP\[(\d+)\] = ", ln))}
    assert len(stored) == n % 2  # odd n: dP(0, 0)
    # simulate the loops' stores in program order: the last write of every entry is the one
    # of its own packed row
    n_packed = n * (n + 1) // 2
    owner: dict[int, int] = {}
    row_start = [sum(n - r for r in range(i)) for i in range(n + 1)]
    block = None
    for ln in lines:
        m = re.search(r"j = (\d+); j < (\d+); j \+= 2", ln)
        if m:
            block = (int(m.group(1)), int(m.group(2)), [])
            continue
        m = re.match(r"\s+dP\[(\d+) \+ j\] = ", ln)
        if m and block is not None:
            block[2].append(int(m.group(1)))
            continue
        if ln.strip() == "}" and block is not None and block[2]:
            lo, hi, offsets = block
            for j in range(lo, hi, 2):
                for off in offsets:
                    for lane in (j, j + 1):
                        owner[off + lane] = off
            block = None
    for i in range(n):
        for idx in range(row_start[i], row_start[i + 1]):
            if idx in stored:
                continue
            assert owner[idx] == row_start[i] - i, (i, idx)
    assert set(owner) | stored == set(range(n_packed))
