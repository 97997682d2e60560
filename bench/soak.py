"""Benchmark: soak runs of every shipped controller's float build, on the host and on the AVR.

    python bench/soak.py [--json FILE] [--controllers NAME ...] [--steps N] [--avr-steps N]
                         [--bound B] [--seed S] [--values design|example] [--double] [--no-avr]
                         [--quick]

Each controller module (``modelgen build``'s, with the integrator of ``generated/``) is
rendered in float (``CConfig(precision="float")``) and driven by the soak harness of
:mod:`modelgen.codegen.soak` (``templates/soak/soak.c.jinja``): ``*_init``, then ``--steps``
(default 10,000,000) calls of ``*_step`` (a law without state: ``*_control``) on measurements
drawn anew every step, each entry uniformly in ``[-B, B)`` (``--bound``, default 1 in SI units),
with the parameters, initial states and dt of the case's design (``--values example``: the
example ``main.c``'s). It reports the largest norm the state reached (all blocks, and each
block), the largest output norm, the steps that returned status 1, and the first step with a
non-finite value. ``--double`` runs the double build too, side by side: a divergence that
both show is the law's, not float's.

Then, unless ``--no-avr`` or the tools are missing (avr-gcc, libsimavr: ``.ci/run`` installs
them; the run says it skipped), the same harness on the simulated ATmega2560 for
``--avr-steps`` (default 10,000) steps, the stack painted: the deepest the stack went during the
steps, against the manifest's stack figure of the function called (its own frame, and with its
deepest callee), and the whole program's RAM.

``--quick`` (CI): :data:`QUICK` controllers, 100,000 host steps and 100 AVR steps of the first.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from modelgen.codegen.controllers import build_targets  # noqa: E402
from modelgen.codegen.manifest import read_manifest  # noqa: E402
from modelgen.codegen.soak import (  # noqa: E402
    BOUND,
    SEED,
    avr_missing,
    run_avr,
    run_host,
    soak_target,
)

STEPS = 10_000_000
AVR_STEPS = 10_000
#: ``--quick``: two controllers whose designs take about a second, one with state (run on the
#: AVR too) and one without.
QUICK = ("thesis_appD_backstepping_sta", "thesis_appD_backstepping_true_velocity")
QUICK_STEPS, QUICK_AVR_STEPS = 100_000, 100


def _integrator(module: str) -> str:
    """The integrator of the module in generated/ (rk4 when it is not there)."""
    entry = (read_manifest(ROOT / "generated") or {}).get("controllers", {}).get(module, {})
    return entry.get("integrator", "rk4")


def _line(name: str, r: dict) -> str:
    verdict = "finite" if r["finite"] else f"NON-FINITE at step {r['first_nonfinite']}"
    blocks = ", ".join(f"{k} {v:.4g}" for k, v in r["block_norms"].items()) or "no state"
    return (f"{name:44s} {r['steps']:>9d} steps {r['seconds']:7.1f} s  max |state| "
            f"{r['max_state_norm']:<10.4g} ({blocks})  max |u| {r['max_output_norm']:.4g}  "
            f"status 1: {r['status_1']}  {verdict}")  # fmt: skip


def _avr_line(name: str, a: dict) -> str:
    m = a["manifest_stack"]
    return (f"{name:44s} stack of the steps {a['step_stack_bytes']} B; manifest {m['function']} "
            f"frame {m['frame']} B, with its deepest callee {m['frame_plus_deepest_callee']} B;"
            f" RAM {a['data_bss_bytes']} + {a['stack_peak_bytes']} of {a['ram_bytes']} B; "
            f"{a['cycles_per_step']:.0f} cycles/step")  # fmt: skip


def main() -> int:
    """Run the soak of every controller asked for; print one line each; optionally --json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--controllers", nargs="*", default=None, help="default: every shipped one")
    ap.add_argument("--steps", type=int, default=None, help=f"host steps (default {STEPS})")
    ap.add_argument("--avr-steps", type=int, default=None, help=f"default {AVR_STEPS}")
    ap.add_argument("--bound", type=float, default=BOUND, help="measurements in [-B, B)")
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--values", choices=("design", "example"), default="design")
    ap.add_argument("--double", action="store_true", help="the double build side by side")
    ap.add_argument("--no-avr", action="store_true", help="skip the simulated ATmega2560")
    ap.add_argument("--quick", action="store_true", help="two controllers, 100,000 steps")
    args = ap.parse_args()
    names = list(args.controllers or (QUICK if args.quick else build_targets()))
    steps = args.steps or (QUICK_STEPS if args.quick else STEPS)
    avr_steps = args.avr_steps or (QUICK_AVR_STEPS if args.quick else AVR_STEPS)
    on_avr = [] if args.no_avr else names[:1] if args.quick else names
    skipped = None if args.no_avr else avr_missing()
    result = {"steps": steps, "avr_steps": avr_steps, "bound": args.bound, "seed": args.seed,
              "values": args.values, "host": {}, "double": {}, "avr": {},
              "avr_skipped": skipped or ("--no-avr" if args.no_avr else None)}  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="mg-soak-") as tmp:
        for name in names:
            target = soak_target(build_targets()[name], _integrator(name), args.values == "design")
            r = run_host(target, Path(tmp), steps, args.seed, args.bound).as_dict()
            result["host"][name] = r
            print(_line(name, r), flush=True)
            if args.double:
                r = run_host(target, Path(tmp), steps, args.seed, args.bound,
                             precision="double").as_dict()  # fmt: skip
                result["double"][name] = r
                print(_line(f"  {name} (double)", r), flush=True)
            if name in on_avr and skipped is None:
                r = run_avr(target, Path(tmp), avr_steps, args.seed, args.bound).as_dict()
                result["avr"][name] = r
                print(_line(f"  {name} (avr)", r), flush=True)
                print(_avr_line(f"  {name} (avr)", r["avr"]), flush=True)
    if skipped and not args.no_avr:
        print(f"AVR soak skipped: {skipped}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
