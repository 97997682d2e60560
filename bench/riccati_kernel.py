"""Benchmark: the loop-shaped Riccati kernel against the straight-line program, by size.

    python bench/riccati_kernel.py [N ...] [--json FILE] [--quick]     (default N: 3 4 5 6 8 10)

``--quick`` measures n = 3 and n = 8 only (one size on each side of KERNEL_MIN_N): a smoke run.

For each n, a vehicle-like n x n system (A = [[0, I], [A21, A22]] with trigonometric entries
and a symbolic diagonal shift, R = B B^T + I with B acting on the velocities, Q = 0.1 I) is
generated both ways, compiled with gcc -O2 (each function in its own translation unit) and
measured with callgrind (instructions per call, the sin/cos calls included). The C backend uses
the kernel (bench/riccati_loops.py) from n = KERNEL_MIN_N on; this run shows why.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import sympy as sp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from codegen import compile_case, instructions_per_call  # noqa: E402  (bench/codegen.py)
from riccati_loops import KERNEL_MIN_N, riccati_c_kernel  # noqa: E402  (bench/riccati_loops.py)

from modelgen.codegen import Argument, write_module  # noqa: E402
from modelgen.codegen.standard import riccati_function  # noqa: E402

HARNESS = """#include <stdio.h>
#include <stdlib.h>
#include "ric.h"
int main(int argc, char **argv) {{
    long calls = argc > 1 ? atol(argv[1]) : 1000, i;
    double P[{m}], x[3] = {{0.1, 0.2, 0.3}}, q[1] = {{0.5}}, out[{m}], sink = 0.0;
    int k;
    for (k = 0; k < {m}; ++k) P[k] = 0.1 + 0.01 * k;
    for (i = 0; i < calls; ++i) {{ P[0] += 1e-9; ric_ric(P, x, q, out); sink += out[1]; }}
    printf("%g\\n", sink);
    return 0;
}}
"""


SIZES = (3, 4, 5, 6, 8, 10)
QUICK_SIZES = (3, 8)


def system(n: int, kernel: bool):
    """The test system's Riccati function, with the kernel attached or not."""
    xs = sp.symbols("x0:3", real=True)
    alpha = sp.Symbol("alpha", real=True)
    h = n // 2
    A = sp.zeros(n, n)
    for i in range(h):
        A[i, h + i] = 1
    for i in range(h, n):
        for j in range(h, n):
            if (i + j) % 3:
                A[i, j] = sp.sin(xs[(i + j) % 3]) * (i - j + 1)
        A[i, h - 1] = sp.cos(xs[i % 3]) * xs[(i + 1) % 3]
    A = A + alpha / 2 * sp.eye(n)
    B = sp.zeros(n, max(h, 1))
    for i in range(h):
        B[h + i, i] = 1 + sp.cos(xs[i % 3]) ** 2
    R = B * B.T + sp.eye(n)
    Q = sp.eye(n) / 10
    args = (Argument.vector("x", xs), Argument.vector("q", (alpha,)))
    fn = riccati_function("ric", A, R, Q, args)
    return replace(fn, c_kernel=riccati_c_kernel(A, R, Q, args) if kernel else None)


def instructions(fn, n: int, work: Path) -> float:
    """callgrind instructions per call of the generated ric_ric."""
    write_module("ric", [fn], work, backends=("c",))
    (exe,) = compile_case(work, "ric", HARNESS.format(m=n * (n + 1) // 2), work / "ric.c", work)
    return instructions_per_call(work, exe, "ric_ric")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "sizes",
        nargs="*",
        type=int,
        default=None,
        help=f"sizes n (default: {' '.join(map(str, SIZES))})",
    )
    ap.add_argument("--json", type=Path, default=None, help="write the rows as JSON here")
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"sizes {' '.join(map(str, QUICK_SIZES))} only (a smoke run)",
    )
    args = ap.parse_args()
    sizes = args.sizes or (QUICK_SIZES if args.quick else SIZES)
    if not shutil.which("valgrind"):
        print("valgrind is not installed", file=sys.stderr)
        return 1
    print(f"{'n':>3s} {'straight Ir':>12s} {'kernel Ir':>10s} {'ratio':>6s}  used")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            ir = {}
            for kernel in (False, True):
                work = Path(tmp) / f"{n}_{kernel}"
                work.mkdir()
                ir[kernel] = instructions(system(n, kernel), n, work)
            used = "kernel" if n >= KERNEL_MIN_N else "straight-line"
            rows[str(n)] = {
                "straight_ir": ir[False],
                "kernel_ir": ir[True],
                "ratio": round(ir[True] / ir[False], 3),
                "used": used,
            }
            print(f"{n:3d} {ir[False]:12.0f} {ir[True]:10.0f} {ir[True] / ir[False]:6.3f}  {used}")
    if args.json:
        args.json.write_text(json.dumps({"sizes": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
