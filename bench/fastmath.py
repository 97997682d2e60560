"""Benchmark: the exhaustive check of the fast-math functions over every float32 input.

    python bench/fastmath.py [--json FILE] [--jobs N] [--functions NAME ...] [--quick]

Builds the check program (``templates/fastmath/check.c.jinja``, host ``cc -O2
-ffp-contract=off``) against ``generated/``'s functions as the committed table renders them, and
runs it over every float32 input of each function's checked range (about 2**31 inputs for tanh,
sqrt and the reciprocal, 2**32 patterns in all), one process per function, ``--jobs`` at a
time. Prints, per function, the inputs checked, the largest measured error (relative, absolute
for sin and cos) and its argument, Sollya's certified approximation bound, the total certified
bound ``A + B*|x|`` (rounding included), the largest measured/bound ratio and the verdict.
``--quick`` checks every 65,521st input (a smoke run for CI; the CI test of the functions
themselves, tests/codegen/test_fastmath.py, checks every 4,099th).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from modelgen.codegen.fastmath import FUNCTIONS, load_table  # noqa: E402
from modelgen.codegen.fastmath.check import build_check, run_check  # noqa: E402

QUICK_STRIDE = 65521


def main() -> int:
    """Run the sweep, print the table, optionally write --json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--functions", nargs="*", default=[f.name for f in FUNCTIONS])
    ap.add_argument("--quick", action="store_true", help=f"every {QUICK_STRIDE}th input only")
    args = ap.parse_args()
    stride = QUICK_STRIDE if args.quick else 1
    table = load_table()["functions"]
    rows: dict[str, dict] = {}
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mg-fastmath-") as tmp:
        exe = build_check(Path(tmp))

        def one(name: str) -> dict:
            t0 = time.perf_counter()
            r = run_check(exe, stride, name)[name]
            r["seconds"] = round(time.perf_counter() - t0, 1)
            print(f"  {name}: {r['checked']} inputs, {r['seconds']} s", file=sys.stderr)
            return r

        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            for name, r in zip(args.functions, pool.map(one, args.functions), strict=True):
                r["approx_bound"] = table[name]["bound"]["approx"]
                r["metric"] = table[name]["spec"]["metric"]
                r["met"] = r["over"] == 0 and r["max_ratio"] <= 1.0
                rows[name] = r
    print(f"{'function':8s} {'metric':8s} {'inputs':>11s} {'max error':>10s} {'at':>13s} "
          f"{'Sollya':>9s} {'bound A':>9s} {'bound B':>9s} {'err/bound':>9s}")  # fmt: skip
    for name, r in rows.items():
        print(f"{name:8s} {r['metric']:8s} {r['checked']:11d} {r['max_err']:10.3e} "
              f"{r['at']:13.6g} {r['approx_bound']:9.3e} {r['bound_a']:9.3e} "
              f"{r['bound_b']:9.3e} {r['max_ratio']:9.3f}  "
              f"{'within bound' if r['met'] else 'OVER THE BOUND'}")  # fmt: skip
    result = {"stride": stride, "rows": rows, "seconds": round(time.perf_counter() - start, 1)}
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0 if all(r["met"] for r in rows.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
