"""Time `modelgen show --matrices` against `modelgen show` (the whole rhs), side by side.

Usage: python bench/show.py [--json FILE] [--quick] [--repeat N] [MODEL ...]

Each model is shown both ways in fresh subprocesses (as a user runs them: imports, loading,
printing), ``--repeat`` times each, alternating; the script prints the best wall time of each
and their ratio. The issue's target: ``show --matrices`` is faster than ``show``. Default
models: the 6-DOF REMUS 100 (a 212 KB rhs) and the catalog's fossen_6dof; ``--quick`` times
one small model once (a smoke run of this script, not the target).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODELS = (str(ROOT / "examples" / "remus100.toml#remus100_6dof"), "fossen_6dof")
QUICK_MODELS = ("auv_lateral_2dof",)


def _wall(args: list[str]) -> float:
    """The wall time of one ``modelgen show`` run (it must exit 0)."""
    cmd = [sys.executable, "-m", "modelgen", "show", *args]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
    return wall


def measure(model: str, repeat: int) -> dict:
    """Best-of-``repeat`` wall times of ``show MODEL`` and ``show MODEL --matrices``."""
    full, matrices = [], []
    for _ in range(repeat):  # alternating, so that a busy moment hits both
        full.append(_wall([model]))
        matrices.append(_wall([model, "--matrices"]))
    return {"model": model, "show_s": min(full), "matrices_s": min(matrices),
            "ratio": min(full) / min(matrices)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*")
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeat", type=int, default=None)
    args = parser.parse_args()
    models = args.models or (QUICK_MODELS if args.quick else MODELS)
    repeat = args.repeat or (1 if args.quick else 3)
    rows = [measure(m, repeat) for m in models]
    print(f"{'model':<60} {'show [s]':>9} {'--matrices [s]':>15} {'ratio':>7}")
    for r in rows:
        print(f"{Path(r['model']).name:<60} {r['show_s']:9.2f} {r['matrices_s']:15.2f} "
              f"{r['ratio']:6.1f}x")  # fmt: skip
    result = {"quick": args.quick, "repeat": repeat, "models": rows,
              "faster": all(r["ratio"] > 1 for r in rows)}  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
