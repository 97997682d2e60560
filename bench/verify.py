"""Time `modelgen verify --jobs auto` (target: at most 150 s on the 2-core CI machine) and CI.

Usage: python bench/verify.py [--json FILE] [--generated DIR] [--ci] [--quick]
                              [-- extra verify args]

Runs the real command line in a subprocess (as CI does: the default suite, one worker per core),
then prints the wall time against :data:`TARGET_S` and the per-job timing the report records
(the equivalence of generated/, each scenario). ``--ci`` also clones the repository's HEAD into
a temporary folder and runs ``bash .ci/run`` there (a clean clone, as CI does: it installs its
own venv and runs the README's test command), against :data:`CI_TARGET_S`.

``--quick`` times a small run instead (one model, QUICK_MODEL, built into a temporary folder and
verified with ``--equivalence-only --no-float``): a smoke run of this script, not the target.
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

ROOT = Path(__file__).resolve().parents[1]
#: The issue's targets (issue 27): the default verify on 2 cores, and CI on a clean clone.
TARGET_S = 150.0
CI_TARGET_S = 12 * 60.0
QUICK_MODEL = "auv_lateral_2dof"


def _verify(exe: str, tmp: Path, args) -> dict:
    """One ``modelgen verify`` run: wall time, exit code, the report's timing and verdict."""
    rep = tmp / "report.json"
    if args.quick:
        args.generated = str(tmp / "generated")
        subprocess.run([exe, "build", "--out", args.generated, "--model", QUICK_MODEL],
                       check=True, capture_output=True)  # fmt: skip
        args.extra = ["--equivalence-only", "--no-float", *args.extra]
    jobs = [] if any(a.startswith("--jobs") for a in args.extra) else ["--jobs", "auto"]
    cmd = [exe, "verify", *jobs, "--json", str(rep),
           *(["--generated", args.generated] if args.generated else []), *args.extra]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "Agg"})  # fmt: skip
    wall = time.perf_counter() - t0
    report = json.loads(rep.read_text()) if rep.is_file() else {}
    if proc.returncode != 0:
        print(proc.stderr[-2000:])
    return {"wall_s": wall, "exit_code": proc.returncode, "passed": report.get("passed"),
            "timing": report.get("timing", {})}  # fmt: skip


def _ci(tmp: Path) -> dict:
    """``bash .ci/run`` in a clean clone of HEAD: wall time and exit code."""
    clone = tmp / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    t0 = time.perf_counter()
    proc = subprocess.run(["bash", ".ci/run"], cwd=clone, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        print(proc.stdout[-2000:], proc.stderr[-2000:])
    return {"wall_s": wall, "exit_code": proc.returncode, "target_s": CI_TARGET_S,
            "met": proc.returncode == 0 and wall <= CI_TARGET_S}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON here")
    ap.add_argument("--generated", metavar="DIR", help="verify this generated/ folder")
    ap.add_argument("--ci", action="store_true", help="also time `bash .ci/run` on a clean clone")
    ap.add_argument("--quick", action="store_true",
                    help=f"verify a fresh build of {QUICK_MODEL} only (a smoke run)")  # fmt: skip
    ap.add_argument("extra", nargs="*", help="extra arguments for modelgen verify")
    args = ap.parse_args()
    exe = str(Path(sys.executable).parent / "modelgen")
    with tempfile.TemporaryDirectory() as tmp:
        result = _verify(exe, Path(tmp), args)
        result.update({"target_s": TARGET_S, "quick": args.quick,
                       "met": None if args.quick else result["wall_s"] <= TARGET_S})  # fmt: skip
        if args.ci:
            result["ci"] = _ci(Path(tmp))
    verdict = "not judged (--quick)" if args.quick else "met" if result["met"] else "NOT MET"
    print(f"modelgen verify --jobs auto: {result['wall_s']:.1f} s wall (target <= "
          f"{TARGET_S:.0f} s: {verdict}); exit {result['exit_code']}, "
          f"passed={result['passed']}")  # fmt: skip
    for k, v in result["timing"].items():
        print(f"  {k:32s} {v:7.1f} s")
    if "ci" in result:
        ci = result["ci"]
        print(f"bash .ci/run on a clean clone: {ci['wall_s']:.0f} s (target <= "
              f"{CI_TARGET_S:.0f} s: {'met' if ci['met'] else 'NOT MET'}); exit "
              f"{ci['exit_code']}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return result["exit_code"]


if __name__ == "__main__":
    raise SystemExit(main())
