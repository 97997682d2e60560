"""Time `modelgen verify` on the default suite (target: < 5 min on the 2-core CI machine, aim < 2).

Usage: python bench/verify.py [--json FILE] [--generated DIR] [--quick] [-- extra verify args]

``--quick`` times a small run instead (one model, QUICK_MODEL, built into a temporary folder and
verified with ``--equivalence-only --no-float``): a smoke run of this script, not the target.

Runs the real command line in a subprocess (as CI does), then prints the wall time, the target
and the per-phase timing the report records (equivalence of generated/, each scenario).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 300.0
AIM_S = 120.0
QUICK_MODEL = "auv_lateral_2dof"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="write {wall_s, target_s, timing, passed}")
    ap.add_argument("--generated", metavar="DIR", help="verify this generated/ folder")
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"verify a fresh build of {QUICK_MODEL} only (a smoke run)",
    )
    ap.add_argument("extra", nargs="*", help="extra arguments for modelgen verify")
    args = ap.parse_args()
    exe = str(Path(sys.executable).parent / "modelgen")
    with tempfile.TemporaryDirectory() as tmp:
        rep = Path(tmp) / "report.json"
        if args.quick:
            args.generated = str(Path(tmp) / "generated")
            subprocess.run(
                [exe, "build", "--out", args.generated, "--model", QUICK_MODEL],
                check=True,
                capture_output=True,
            )
            args.extra = ["--equivalence-only", "--no-float", *args.extra]
        cmd = [
            exe,
            "verify",
            "--json",
            str(rep),
            *(["--generated", args.generated] if args.generated else []),
            *args.extra,
        ]
        t0 = time.perf_counter()
        proc = subprocess.run(
            cmd, capture_output=True, text=True, env={**os.environ, "MPLBACKEND": "Agg"}
        )
        wall = time.perf_counter() - t0
        report = json.loads(rep.read_text()) if rep.is_file() else {}
    timing = report.get("timing", {})
    print(
        f"modelgen verify: {wall:.1f} s wall (target < {TARGET_S:.0f} s, aim < {AIM_S:.0f} s)"
        f" -> {'OK' if wall < TARGET_S else 'TOO SLOW'}; exit {proc.returncode}, "
        f"passed={report.get('passed')}"
    )
    for k, v in timing.items():
        print(f"  {k:32s} {v:7.1f} s")
    if proc.returncode != 0:
        print(proc.stderr[-2000:])
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "wall_s": wall,
                    "target_s": TARGET_S,
                    "aim_s": AIM_S,
                    "timing": timing,
                    "passed": report.get("passed"),
                    "exit_code": proc.returncode,
                    "quick": args.quick,
                },
                indent=2,
            )
            + "\n"
        )
    if args.quick:
        return proc.returncode
    return 0 if wall < TARGET_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
