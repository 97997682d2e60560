"""Benchmark: the chapter 5 neuro-fuzzy controller's generated C against CasADi's C.

    python bench/neuro_fuzzy.py [--json FILE] [--no-callgrind] [--quick]

The controller of ``thesis-5.7``'s well-posed case (8 rules, 8x8 packed P1, 8 weight matrices):
the four functions one ``*_step`` stage evaluates (``control``, ``rhs_xhat``, ``rhs_W``,
``rhs_P1``) and their sum, "the step's right-hand side". Each is timed like the rows of
``bench/codegen.py`` (its harness, code layouts, paired rounds and Wilcoxon test, reused from
there): modelgen's C from ``generated/controllers/thesis_5_7_neuro_fuzzy`` against a CasADi SX
Function of the same SymPy expressions (``modelgen.codegen.casadi.sympy_to_sx``, inputs and
output as the C contract's flat buffers, ``cse=True``), checked to compute the same numbers
first. Operation counts are those of the generated code's header.
Target (the chapter 5 issue): the step's right-hand side at most 0.5 of CasADi's time.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import codegen as cg  # noqa: E402  (bench/codegen.py: the shared timing machinery)

from modelgen.codegen.casadi import sympy_to_sx  # noqa: E402
from modelgen.codegen.controllers import controller_functions, recipe_for  # noqa: E402

SCENARIO, CASE = "thesis-5.7", "neuro_fuzzy"
MODULE = "thesis_5_7_neuro_fuzzy"
FUNCTIONS = ("control", "rhs_xhat", "rhs_W", "rhs_P1")
TARGET = 0.5


def flat_casadi(fn, name: str) -> ca.Function:
    """``fn`` as a CasADi SX Function whose inputs and output are the flat buffers of the C
    contract (each argument a vector in modelgen's storage order), ``cse=True``."""
    memo: dict = {}
    xs = []
    for a in fn.inputs:
        sx = ca.SX.sym(a.name, len(a.flat))
        xs.append(sx)
        memo.update({s: sx[k] for k, s in enumerate(a.flat)})
    for s, e in fn.intermediates:
        memo[s] = sympy_to_sx(e, memo)
    out = ca.vertcat(*[sympy_to_sx(e, memo) for e in fn.outputs[0].flat])
    return ca.Function(name, xs, [out], {"cse": True})


def _inputs(fn, example: dict[str, list[float]]) -> list[tuple[str, list[float]]]:
    # the harness's C variables; prefixed, since the harness uses short names of its own
    return [(f"in_{a.name}", [float(v) for v in example[a.name]]) for a in fn.inputs]


def closed_loop_run() -> tuple[float, float, str]:
    """The scenario's fixed-step closed loop (plant, reference, controller) over its 40 s
    horizon, run entirely in the case's generated loop driver as the verifier runs it (C, RK4
    at ``rk4_dt``, the verifier's sample count, compilation excluded): its wall time, the time
    it reached and its status. The run stops where the driver's monitor does (the well-posed
    case's P1 leaves the cone under RK4 at 5 ms before 40 s), so the time it reached is part of
    the result."""
    import time

    from modelgen.verify import closed_loop as cl
    from modelgen.verify.scenario import load_scenario

    setup = cl.build_setup(load_scenario(SCENARIO), only=[CASE])
    case = setup.cases[0]
    sim = setup.scenario.section("simulation")
    dt, horizon = sim["rk4_dt"], setup.scenario.horizon
    steps = int(round(horizon / dt))
    # the sample times on the step grid, as many as the verifier's run records
    t_out = dt * np.unique(np.round(np.linspace(0, steps, sim["samples"])))
    p, z0 = cl.loop_parameters(setup, case), cl.loop_initial_state(setup, case)
    with tempfile.TemporaryDirectory(prefix="modelgen-bench-nf-loop-") as tmp:
        compiled = cl.compiled_loop(setup, case, Path(tmp))
        start = time.perf_counter()
        run = compiled.simulate(p, z0, t_out, method="rk4", dt=dt, outputs=False)
        seconds = time.perf_counter() - start
    status = run.status + (f" ({run.what})" if run.what else "")
    return seconds, float(run.t_end), status


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-callgrind", action="store_true")
    ap.add_argument(
        "--quick",
        action="store_true",
        help="every row timed briefly, no callgrind (a smoke run, nothing judged)",
    )
    args = ap.parse_args()
    if args.quick:
        cg.TIMING = cg.QUICK_TIMING
        args.no_callgrind = True
    src = ROOT / "generated" / "controllers" / MODULE
    if not (src / f"{MODULE}.c").is_file():
        print(f"bench: {src} is missing: run modelgen build first", file=sys.stderr)
        return 1
    recipe = recipe_for(SCENARIO, CASE)
    fns = {f.name: f for f in controller_functions(recipe)}
    from modelgen.codegen.controllers import designed_controller

    example = designed_controller(recipe).example_inputs()
    rows, totals = {}, {"modelgen": None, "casadi": None}
    with tempfile.TemporaryDirectory(prefix="modelgen-bench-nf-") as tmp:
        work = Path(tmp)
        for f in src.iterdir():
            if f.suffix in (".c", ".h"):
                (work / f.name).write_text(f.read_text())
        for name in FUNCTIONS:
            fn = fns[name]
            inputs = _inputs(fn, example)
            out_size = fn.outputs[0].size
            cas = flat_casadi(fn, f"cas_{MODULE}_{name}")
            cg._check_same_output(fn, cas, [(n[3:], v) for n, v in inputs])
            cases = [
                cg._modelgen_exe(work, MODULE, name, inputs, out_size),
                cg._casadi_exe(work, cas, inputs, out_size),
            ]
            (mg, mg_ir), (cs, cs_ir) = cg._measure(work, cases, not args.no_callgrind)
            ops = cg._c_context(fn).get("ops")
            rows[name] = cg._row(mg, cs, mg_ir, cs_ir, ops)
            for key, times in (("modelgen", mg), ("casadi", cs)):
                arr = np.asarray(times)
                totals[key] = arr if totals[key] is None else totals[key] + arr
            print(
                f"{name:10s} modelgen {np.median(mg):9.1f} ns  casadi {np.median(cs):9.1f} ns  "
                f"ratio {rows[name]['ratio']:.3f}  ops {ops}"
            )
    loop_s, loop_t_end, loop_status = closed_loop_run()
    ratio = float(np.median(totals["modelgen"] / totals["casadi"]))
    met = None if args.quick else ratio <= TARGET
    verdict = "not judged (--quick)" if met is None else "met" if met else "NOT MET"
    print(
        f"step right-hand side (sum of the four, paired rounds): ratio {ratio:.3f} "
        f"(target <= {TARGET}: {verdict})"
    )
    print(
        f"closed loop (40 s horizon) at the scenario's RK4 step in the generated C driver: "
        f"{loop_s:.2f} s (target < 60 s: {'met' if loop_s < 60 else 'NOT MET'}); the run "
        f"reached t = {loop_t_end:g} s: {loop_status}"
    )
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "rows": rows,
                    "step_rhs_ratio": ratio,
                    "target": TARGET,
                    "met": met,
                    "closed_loop_c_s": loop_s,
                    "closed_loop_t_end": loop_t_end,
                    "closed_loop_status": loop_status,
                    "quick": args.quick,
                },
                indent=2,
                allow_nan=False,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
