"""Benchmark: processor-in-the-loop runs on the simulated ATmega2560 (docs/pil.md).

    python bench/pil.py [--json FILE] [--seconds S] [--cases SCENARIO:CASE ...] [--quick]

For every case with a firmware step (the cases of the scenarios with an ``[experiment]``), one
``modelgen pil`` run of ``--seconds`` simulated seconds (default 60): the sample's cycles, the
CPU load, whether it fits its period, the deviation from the host run, and the cost side by
side: simulated seconds over wall seconds and over the harness's CPU seconds (the target: 60
simulated s in at most 6 s wall, 10 times faster than real time; a shared machine's wall time
says more about its load than about the harness, so both are printed).

``--quick`` (CI): thesis-6.6 pd_2d for 2 simulated seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from modelgen.controllers.scenario import load_scenario, scenario_names  # noqa: E402
from modelgen.rig.pil import build_elf, pil_case, pil_missing, run_pil  # noqa: E402

QUICK = ("thesis-6.6:pd_2d",)
QUICK_SECONDS = 2.0
SECONDS = 60.0


def _cases() -> list[str]:
    out = []
    for name in scenario_names():
        sc = load_scenario(name)
        if sc.section("experiment"):
            out += [f"{name}:{c.name}" for c in sc.cases]
    return out


def _row(ref: str, seconds: float, work: Path) -> dict:
    scenario, case_name = ref.split(":")
    case = pil_case(scenario, case_name)
    elf = build_elf(case, work / case.name)
    r = run_pil(case, elf, work / f"{case.name}_run", seconds=seconds).report
    return {
        "samples": r["samples"],
        "simulated_s": r["simulated_s"],
        "wall_s": r["wall_s"],
        "cpu_s": r["cpu_s"],
        "cycles_max": r["cycles"]["max"],
        "cycles_p99": r["cycles"]["p99"],
        "period_cycles": r["period_cycles"],
        "deadline_cycles": r["deadline_cycles"],
        "cpu_load": r["cpu_load"],
        "deadline_misses": r["deadline_misses"],
        "fits": r["deadline_misses"] == 0,
        "pulse_mismatches": r["pulse_mismatches"],
        "max_deviation": max(r["deviation"].values()),
        "realtime_x_wall": r["simulated_s"] / r["wall_s"],
        "realtime_x_cpu": r["simulated_s"] / r["cpu_s"],
    }


def main() -> int:
    """Run the cases; print one line each; optionally --json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--cases", nargs="*", default=None, metavar="SCENARIO:CASE")
    ap.add_argument("--quick", action="store_true", help="thesis-6.6 pd_2d, 2 simulated s")
    args = ap.parse_args()
    why = pil_missing()
    if why is not None:
        raise SystemExit(f"bench/pil.py: {why}")
    refs = args.cases or (list(QUICK) if args.quick else _cases())
    seconds = args.seconds or (QUICK_SECONDS if args.quick else SECONDS)
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench-pil-") as tmp:
        for ref in refs:
            row = rows[ref] = _row(ref, seconds, Path(tmp))
            print(
                f"{ref:26s} cycles max {row['cycles_max']:7d} of {row['period_cycles']} "
                f"(load {row['cpu_load']:.3f}, {'fits' if row['fits'] else 'MISSES'}); "
                f"{row['simulated_s']:.0f} s simulated in {row['wall_s']:.2f} s wall "
                f"({row['realtime_x_wall']:.1f}x real time), {row['cpu_s']:.2f} s CPU "
                f"({row['realtime_x_cpu']:.1f}x); deviation {row['max_deviation']:.3g}"
            )
    if args.json:
        args.json.write_text(json.dumps({"seconds": seconds, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
