"""Benchmark: modelgen's generated C and numpy against CasADi's and SymForce's C and lambdify.

    python bench/codegen.py [--json FILE] [--models NAME ...] [--no-callgrind] [--no-build]
                            [--no-baked] [--no-symforce] [--riccati-only] [--quick]

``--quick`` runs every row (every model, function, floor, baked row and numpy batch) timed
briefly (:data:`QUICK_TIMING`), without callgrind or the cold build: a check that the benchmark
runs, whose figures are not measurements (``tests/test_bench.py`` runs it in CI).

For every catalog model: rhs, rhs_jac_x, rhs_jac_u; plus the packed 8x8 Riccati RHS
``dP = P R P - P Abar - Abar^T P - Q`` with ``Abar = A(x, u) + 0.25 I`` (A = d rhs/dx at d = 0),
``R = B B^T + I`` (B = G(x)), ``Q = 0.1 I`` for auv_earth_4dof_full (``--riccati-only``: just
that row, no numpy or build timings).

C timing: each function in its own translation unit, a harness in another, both ``-O2``; the
harness perturbs an input before every call and reports the mean ns per call over ~20 ms. Each
executable is linked in three code layouts (``Timing.pads`` bytes of padding code in front), since
where straight-line code lands can change its time by half; a round's time is the median over
the layouts. The modelgen and CasADi executables of one function are run in turns, 7 rounds,
and compared by the median of the per-round ratios; a function counts as slower only when that
is above 1 and a one-sided Wilcoxon signed-rank test on the paired rounds gives p < ALPHA
(functions of a few nanoseconds sit at the harness's floor, where the ratios scatter around 1 by
noise). CasADi's baseline is an SX Function of the same expressions generated with ``cse=True``
and writing the same output as modelgen's function (checked numerically): CasADi computes its
own Jacobians with ``casadi.jacobian`` and ``casadi.densify`` makes them the dense row-major
matrix of modelgen's contract (CasADi's sparse output, which writes only the nonzeros, is timed
too and kept under ``casadi_sparse_*``); the Riccati RHS is written with CasADi matrix
operations on a symmetric P and returns the full 8 x 8 dP. Instruction counts per call come from
``valgrind --tool=callgrind --toggle-collect=<function>``. A modelgen function that carries the
NaN/inf status check (CasADi's have none) is also timed in the same rounds compiled with
``-DMODELGEN_NO_STATUS_CHECK`` (``nocheck_*``), so the table shows what the check costs.

SymForce, the second peer (``pip install 'modelgen[bench]'`` and Eigen's headers; without them
the column is one line saying why): each C row's function is handed to SymForce's SymPy API as
the same expressions (modelgen's outputs with the intermediates substituted back, in storage
order, so its ``res`` column holds what modelgen's buffer holds; SymForce runs its own CSE), its
C++ (an explicit ``double`` instantiation in its own translation unit) compiled by the same GCC
at ``-O2`` and timed in the same rounds as the modelgen and CasADi executables, by the same
rule (``symforce_*``; a function SymForce cannot express gets ``symforce_cannot``: why).

numpy: the generated module against ``sympy.lambdify(..., "numpy", cse=True)`` of the same
outputs, per call (one state) and over a batch of 10,000 states (best of 9); the baseline returns
the same thing as the generated function, one array of shape batch + (n,) (``np.stack`` of
lambdify's list; the unstacked time is recorded too). build_s: per-model seconds of a cold build
(derivation included), the whole catalog cold as ``modelgen build`` runs it (``--jobs auto``:
one worker process per core; the target's number) and in one process (``--jobs 1``), each with
an empty cache, and a no-change rebuild (a fresh process, ``modelgen build`` with its cache).
C rows also carry floors timed in the same rounds: ``harness_floor_ns`` (a call that does
nothing), ``libm_floor_ns`` (the function's libm calls alone) and ``floor_ratio``; and, for a
model with parameters, ``baked``: the baked build (the benchmark's values folded in, as
``--bake-params`` does) against CasADi on the same constants.

The run ends with the issue's speed targets, each marked met or NOT MET from this run's
numbers (:func:`targets`; also under ``"targets"`` in the JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from riccati_loops import with_kernel  # noqa: E402  (bench/riccati_loops.py)

from modelgen.codegen import Argument, build_program, to_casadi, write_module  # noqa: E402
from modelgen.codegen.backends.c import c_function_context  # noqa: E402
from modelgen.codegen.backends.numpy import load_numpy_module  # noqa: E402
from modelgen.codegen.build import bake_values, render_model  # noqa: E402
from modelgen.codegen.casadi import sympy_to_sx  # noqa: E402
from modelgen.codegen.function import storage_positions  # noqa: E402
from modelgen.codegen.prepared import prepare_functions  # noqa: E402
from modelgen.codegen.standard import model_functions, model_inputs, riccati_function  # noqa: E402
from modelgen.model.catalog import get_model, model_names  # noqa: E402

CFLAGS = ["-O2", "-std=c99"]
#: SymForce's C++ (header-only Eigen code): the same GCC (g++) at the same -O2.
CXXFLAGS = ["-O2", "-std=c++17", "-I/usr/include/eigen3"]


@dataclass(frozen=True)
class Timing:
    """How long the benchmark times each case: ``reps`` paired rounds, each executable linked
    in the code layouts ``pads`` (bytes of padding code in front: where a function's code lands
    can change its time by half with the same instructions, fossen_6dof's rhs_jac_x: 240 ns in
    one layout, 390 ns in another), ``repetition_ns`` of calls per repetition, and the numpy
    rows' rounds."""

    reps: int = 7
    pads: tuple[int, ...] = (0, 1344, 2752)
    repetition_ns: float = 2e7
    numpy_rounds: int = 9


#: ``--quick``: every row, timed just enough to run end to end (a smoke run: no figure of it
#: is a measurement).
QUICK_TIMING = Timing(reps=3, pads=(0,), repetition_ns=1e6, numpy_rounds=3)

#: The timing of this run (``main`` sets :data:`QUICK_TIMING` for ``--quick``).
TIMING = Timing()
#: A C function counts as slower than CasADi's when its median ratio is above 1 and the
#: one-sided Wilcoxon signed-rank test over the paired rounds gives p below this (the usual 5 %).
ALPHA = 0.05
BATCH = 10_000

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
{decls}
static double now_ns(void) {{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}}
static int cmp(const void *a, const void *b) {{
    double d = *(const double *)a - *(const double *)b;
    return (d > 0) - (d < 0);
}}
int main(int argc, char **argv) {{
    long n = argc > 1 ? atol(argv[1]) : 1000, i;
    int reps = argc > 2 ? atoi(argv[2]) : 5, r;
    double times[16], sink = 0.0;
{setup}
    for (r = 0; r < reps; ++r) {{
        double t0 = now_ns();
        for (i = 0; i < n; ++i) {{
            {perturb} += 1e-9;
            {call};
            sink += out0[0];
        }}
        times[r] = (now_ns() - t0) / (double)n;
    }}
    qsort(times, (size_t)reps, sizeof(double), cmp);
    printf("%.4f\n", times[reps / 2]);
    fprintf(stderr, "%g\n", sink);
    return 0;
}}
"""


def _values(n: int, start: float) -> str:
    return ", ".join(repr(start + 0.01 * k) for k in range(max(n, 1)))


def _param_values(names) -> list[float]:
    out = []
    for n in names:
        if n.endswith("dot") or n in ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r"):
            out.append(-1.0 - 0.1 * (len(out) % 3))
        elif n in ("m", "Ix", "Iy", "Iz", "W", "B"):
            out.append(10.0 + 0.5 * (len(out) % 3))
        elif n in ("Ixy", "Ixz", "Iyz", "xg", "yg", "zg", "xb", "yb", "zb"):
            out.append(0.05)
        else:
            out.append(1.0)
    return out


def _setup(inputs: list[tuple[str, list[float]]], out_size: int) -> str:
    lines = []
    for name, vals in inputs:
        init = ", ".join(map(repr, vals)) or "0.0"
        lines.append(f"    double {name}[{max(len(vals), 1)}] = {{{init}}};")
    lines.append(f"    double out0[{max(out_size, 1)}];")
    return "\n".join(lines)


def compile_case(workdir: Path, tag: str, harness: str, impl: Path, include: Path | None,
                 impl_flags: tuple[str, ...] = (), pads: tuple[int, ...] = (0,),
                 cxx: bool = False) -> list[Path]:  # fmt: skip
    """The harness and ``impl`` in separate translation units, ``-O2`` (``impl_flags`` added
    for ``impl`` only), linked once per entry of ``pads`` behind that many bytes of padding
    code; returns the executables in the order of ``pads``. ``cxx``: both are C++ (g++, the
    same GCC at ``-O2``, :data:`CXXFLAGS`), the harness included (SymForce's peer)."""
    hfile = workdir / f"harness_{tag}.{'cc' if cxx else 'c'}"
    hfile.write_text(harness)
    inc = [f"-I{include}"] if include else []
    compiler, flags = ("g++", CXXFLAGS) if cxx else ("gcc", CFLAGS)
    objs = []
    for src, extra in ((impl, impl_flags), (hfile, ())):
        obj = workdir / f"{src.stem}_{tag}.o"
        subprocess.run([compiler, *flags, *extra, *inc, "-c", str(src), "-o", str(obj)],
                       check=True, capture_output=True)  # fmt: skip
        objs.append(str(obj))
    exes = []
    for pad in pads:
        exe = workdir / (f"bench_{tag}" + (f"_pad{pad}" if pad else ""))
        first = [str(_padding_object(workdir, pad))] if pad else []
        subprocess.run([compiler, *first, *objs, "-o", str(exe), "-lm"], check=True,
                       capture_output=True)  # fmt: skip
        exes.append(exe)
    return exes


def _padding_object(workdir: Path, pad: int) -> Path:
    """An object holding ``pad`` bytes of code; linked first, it moves everything after it."""
    obj = workdir / f"layout_pad_{pad}.o"
    if not obj.exists():
        src = workdir / f"layout_pad_{pad}.c"
        src.write_text(f'void bench_layout_pad_{pad}(void) {{ __asm__ volatile (".skip {pad}, '
                       f'0x90"); }}\n')  # fmt: skip
        subprocess.run(["gcc", *CFLAGS, "-c", str(src), "-o", str(obj)], check=True,
                       capture_output=True)  # fmt: skip
    return obj


def _ns_per_call(exe: Path, n: int, reps: int) -> float:
    out = subprocess.run([str(exe), str(n), str(reps)], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    return float(out)


def instructions_per_call(workdir: Path, exe: Path, function: str) -> float | None:
    """callgrind's instruction count per call of ``function`` (None without valgrind)."""
    if not shutil.which("valgrind"):
        return None
    out = workdir / f"callgrind_{exe.name}.out"
    calls = 1000
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    f"--toggle-collect={function}", str(exe), str(calls), "1"],
                   check=True, capture_output=True)  # fmt: skip
    m = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.M)
    return int(m.group(1)) / calls if m else None


def _measure(workdir: Path, cases: list[tuple[list[Path], str]], use_callgrind: bool,
             ) -> list[tuple[list[float], float | None]]:  # fmt: skip
    """``(ns per call in each round, Ir per call)`` for each ``(executables, function)``, the
    executables being one function's code layouts (``TIMING.pads``). Every layout of every
    case is timed in turns (one repetition each, ``TIMING.reps`` rounds), so that load from
    other users of the machine falls on all of them alike; a round's time is the median over
    the layouts. Ir is the first layout's (it does not depend on the layout)."""
    # calibrate each to TIMING.repetition_ns per repetition (~20 ms)
    budget = TIMING.repetition_ns
    calls = [int(max(200, min(5_000_000, budget / max(_ns_per_call(exes[0], 2000, 1), 1.0))))
             for exes, _ in cases]  # fmt: skip
    rounds: list[list[float]] = [[] for _ in cases]
    for _ in range(TIMING.reps):
        for k, ((exes, _), n) in enumerate(zip(cases, calls, strict=True)):
            rounds[k].append(float(np.median([_ns_per_call(exe, n, 1) for exe in exes])))
    out = []
    for (exes, fn), times in zip(cases, rounds, strict=True):
        ir = instructions_per_call(workdir, exes[0], fn) if use_callgrind else None
        out.append((times, ir))
    return out


def _slower(a: list[float], b: list[float]) -> float:
    """p-value of "a is slower than b": one-sided Wilcoxon signed-rank test on the per-round
    log ratios (round r of a and of b ran back to back, so their ratio cancels the load that
    drifts from round to round)."""
    from scipy.stats import wilcoxon

    d = np.log(np.asarray(a)) - np.log(np.asarray(b))
    if not np.any(d):
        return 1.0
    return float(wilcoxon(d, alternative="greater").pvalue)


def _modelgen_exe(workdir: Path, module: str, fn_name: str, inputs, out_size: int,
                  status_check: bool = True) -> tuple[list[Path], str]:  # fmt: skip
    """The harness around ``{module}_{fn_name}``; ``status_check=False`` compiles the module
    with ``-DMODELGEN_NO_STATUS_CHECK``."""
    c_name = f"{module}_{fn_name}"
    decls = f'#include "{module}.h"'
    setup = _setup(inputs, out_size)
    prepared = f"int {module}_prepare(" in (workdir / f"{module}.h").read_text()
    if prepared:
        # parameters prepared once per set, outside the timed loop (the C contract)
        setup += (f"\n    {module}_params_t prm;\n"
                  f"    if ({module}_prepare(p, &prm) != 0) return 1;")  # fmt: skip
    args = ", ".join("&prm" if prepared and name == "p" else name for name, _ in inputs)
    harness = HARNESS.format(decls=decls, setup=setup, perturb=f"{inputs[0][0]}[0]",
                             call=f"{c_name}({args}, out0)")  # fmt: skip
    tag, flags = (f"mg_{c_name}", ()) if status_check else (
        f"mgnc_{c_name}", ("-DMODELGEN_NO_STATUS_CHECK",))  # fmt: skip
    exes = compile_case(workdir, tag, harness, workdir / f"{module}.c", workdir, flags,
                        TIMING.pads)  # fmt: skip
    return exes, c_name


def _casadi_exe(workdir: Path, fun: ca.Function, inputs, out_size: int,
                ) -> tuple[list[Path], str]:  # fmt: skip
    name = fun.name()
    cg = ca.CodeGenerator(f"cas_{name}.c", {"with_header": False})
    cg.add(fun)
    cg.generate(str(workdir) + os.sep)
    sz_w, sz_iw = max(fun.sz_w(), 1), max(fun.sz_iw(), 1)
    decls = (
        f"int {name}(const double** arg, double** res, long long int* iw, double* w, int mem);\n"
        f"static double w_[{sz_w}]; static long long int iw_[{sz_iw}];"
    )
    setup = _setup(inputs, out_size)
    setup += (
        "\n    const double *arg_["
        + str(max(fun.sz_arg(), 1))
        + "] = {"
        + ", ".join(n for n, _ in inputs)
        + "};\n    double *res_["
        + str(max(fun.sz_res(), 1))
        + "] = {out0};"
    )
    harness = HARNESS.format(decls=decls, setup=setup, perturb=f"{inputs[0][0]}[0]",
                             call=f"{name}(arg_, res_, iw_, w_, 0)")  # fmt: skip
    exes = compile_case(workdir, f"cas_{name}", harness, workdir / f"cas_{name}.c", None, (),
                        TIMING.pads)  # fmt: skip
    return exes, name


#: Where SymForce's C++ finds Eigen (its generated code is Eigen; Debian's libeigen3-dev).
EIGEN_HEADER = Path("/usr/include/eigen3/Eigen/Core")


def symforce_unavailable() -> str | None:
    """Why the SymForce column cannot run here, in one line (None when it can): SymForce is
    an optional extra and its C++ needs Eigen's headers."""
    try:
        import symforce  # noqa: F401
    except ImportError:
        return "symforce is not installed (pip install 'modelgen[bench]')"
    if not EIGEN_HEADER.exists():
        return f"Eigen's headers are missing ({EIGEN_HEADER}; Debian package libeigen3-dev)"
    return None


class SymforceCannot(Exception):
    """SymForce cannot express (or generate) one benchmarked function; the message says why."""


def _symforce_codegen(fn, workdir: Path, tag: str) -> tuple[Path, str]:
    """SymForce's C++ for ``fn``: the same expressions (modelgen's outputs with the
    intermediates substituted back, :meth:`SymbolicFunction.expanded_outputs`, in storage
    order) handed to SymForce's SymPy API, one Eigen column per input and a column ``res`` of
    the stored outputs (so ``res`` holds what modelgen's output buffer holds); SymForce runs
    its own CSE. Returns the ``.cc`` of its explicit ``double`` instantiation and the
    function's C++ name."""
    import symforce

    symforce.set_symbolic_api("sympy")  # before symforce.symbolic is first imported
    symforce.set_log_level("error")  # its warning that epsilon is 0: we use no epsilon
    import symforce.symbolic as sf
    from symforce import codegen
    from symforce.values import Values

    (out,) = fn.outputs
    (expanded,) = fn.expanded_outputs()
    flat = [expanded[i, j] for i, j in storage_positions(out.shape, out.layout)]
    inputs = Values(**{a.name: sf.Matrix(list(a.flat)) for a in fn.inputs})
    config = codegen.CppConfig(explicit_template_instantiation_types=["double"])
    try:
        cg = codegen.Codegen(inputs, Values(res=sf.Matrix(flat)), config, name=f"sf_{tag}")
        data = cg.generate_function(output_dir=workdir / "symforce", skip_directory_nesting=True)
    except Exception as exc:  # SymForce's own refusal, whatever its type: reported per function
        raise SymforceCannot(f"{type(exc).__name__}: {str(exc).splitlines()[0]}") from exc
    (cc,) = [f for f in data.generated_files if f.suffix == ".cc"]
    m = re.search(r"^void (\w+)\(", cc.with_suffix(".h").read_text(), re.M)
    return cc, f"sym::{m.group(1)}"


SYMFORCE_CHECK = r"""
#include <cstdio>
#include "{header}"
int main() {{
{setup}
    {call};
    for (int k = 0; k < {size}; ++k) std::printf("%.17g\n", out0[k]);
    return 0;
}}
"""


def _check_symforce_output(workdir: Path, fn, tag: str, impl_obj: Path, header: Path,
                           setup: str, call: str, inputs) -> None:  # fmt: skip
    """SymForce's compiled function computes what modelgen's stores (as the CasADi baseline is
    checked): one call at the benchmark's point against ``fn.evaluate`` (mpmath, the
    independent reference), the harness's setup and call as they are timed."""
    src = workdir / f"check_sf_{tag}.cc"
    exe = workdir / f"check_sf_{tag}"
    src.write_text(SYMFORCE_CHECK.format(header=header.name, setup=setup, call=call,
                                         size=fn.outputs[0].size))  # fmt: skip
    subprocess.run(["g++", *CXXFLAGS, f"-I{header.parent}", str(src), str(impl_obj), "-o",
                    str(exe), "-lm"], check=True, capture_output=True)  # fmt: skip
    got = [float(v) for v in subprocess.run([str(exe)], capture_output=True, text=True,
                                            check=True).stdout.split()]  # fmt: skip
    (ref,) = fn.evaluate(dict(inputs), dps=20).values()
    if not np.allclose(got, np.array(ref, dtype=float), rtol=1e-12, atol=1e-14):
        raise AssertionError(f"SymForce's {tag} differs from modelgen's {fn.name}")


def _symforce_exe(workdir: Path, fn, tag: str, inputs, out_size: int,
                  ) -> tuple[list[Path], str]:  # fmt: skip
    """The harness (as C++: SymForce's arguments are Eigen matrices, the storage a SymForce
    user holds) around SymForce's function for ``fn``, in its own translation unit (the
    header's ``extern template`` keeps the harness from inlining it)."""
    cc, cxx_name = _symforce_codegen(fn, workdir, tag)
    setup = []
    for name, vals in inputs:
        setup.append(f"    Eigen::Matrix<double, {len(vals)}, 1> {name};")
        setup.append(f"    {name} << {', '.join(map(repr, vals))};")
    setup.append(f"    Eigen::Matrix<double, {out_size}, 1> res;")
    setup.append("    const double *out0 = res.data();")
    args = ", ".join(n for n, _ in inputs)
    harness = HARNESS.format(decls=f'#include "{cc.with_suffix(".h").name}"',
                             setup="\n".join(setup), perturb=f"{inputs[0][0]}(0)",
                             call=f"{cxx_name}({args}, &res)")  # fmt: skip
    try:
        exes = compile_case(workdir, f"sf_{tag}", harness, cc, cc.parent, (), TIMING.pads, True)
    except subprocess.CalledProcessError as exc:
        first = next((ln for ln in exc.stderr.decode().splitlines() if "error" in ln), "")
        raise SymforceCannot(f"g++ rejects its C++: {first.strip()}") from exc
    call = f"{cxx_name}({args}, &res)"
    _check_symforce_output(workdir, fn, tag, workdir / f"{cc.stem}_sf_{tag}.o",
                           cc.with_suffix(".h"), "\n".join(setup), call, inputs)  # fmt: skip
    # callgrind names C++ functions demangled, with return type and arguments: a pattern
    return exes, f"*{cxx_name}<double>(*"


def _add_symforce(cases: dict, row_notes: dict, workdir: Path, fn, tag: str, inputs,
                  out_size: int) -> None:  # fmt: skip
    """``cases["symforce"]`` for ``fn``, or, when SymForce cannot express it,
    ``row_notes["symforce_cannot"]``: why (the table says so)."""
    try:
        cases["symforce"] = _symforce_exe(workdir, fn, tag, inputs, out_size)
    except SymforceCannot as exc:
        row_notes["symforce_cannot"] = str(exc)
        print(f"  {tag}: SymForce cannot: {exc}", file=sys.stderr)


def _casadi_model_functions(model, fns: dict) -> tuple[dict, dict]:
    """CasADi's natural baseline: rhs as SX, Jacobians by casadi.jacobian, cse on.

    Returns ``(same_output, sparse)``: the first writes what modelgen's functions write (the
    dense row-major matrix, ``casadi.densify``: the contract of ``<model>_rhs_jac_*``); the
    second, for a Jacobian with structural zeros, is CasADi's own sparse output (only the
    nonzeros are written), kept for information."""
    rhs = to_casadi(fns["rhs"])
    syms = [ca.SX.sym(a.name, a.size) for a in fns["rhs"].inputs]
    xdot = rhs(*syms)
    prefix = f"cas_{model.name}"
    dense = {"rhs": ca.Function(f"{prefix}_rhs", syms, [xdot], {"cse": True})}
    sparse = {}
    wrt = {"rhs_jac_x": syms[0]}
    if model.inputs:
        wrt["rhs_jac_u"] = syms[1]
    for name, var in wrt.items():
        jac = ca.jacobian(xdot, var)
        # CasADi's densify writes column-major; modelgen's matrices are row-major: transpose
        dense[name] = ca.Function(f"{prefix}_{name}", syms, [ca.densify(jac.T)], {"cse": True})
        if jac.nnz() < jac.numel():
            sparse[name] = ca.Function(f"{prefix}_{name}_sparse", syms, [jac], {"cse": True})
    return dense, sparse


def _riccati(model):
    """The issue's packed 8x8 Riccati RHS, as a SymbolicFunction and as CasADi SX."""
    n = model.n_states
    inputs = tuple(a for a in model_inputs(model) if a.name in ("x", "u", "p"))
    no_d = {s: 0 for s in model.disturbances}
    A = model.rhs.jacobian(model.x).xreplace(no_d) + sp.Rational(1, 4) * sp.eye(n)
    R = model.G * model.G.T + sp.eye(n)
    Q = sp.eye(n) / 10
    # the loop-shaped kernel of bench/riccati_loops.py, as the rows in docs/codegen.md measured
    fn = with_kernel(riccati_function("riccati", A, R, Q, inputs), A, R, Q, inputs)
    # CasADi: the same mathematics written the CasADi way, dense matrix products.
    Pp = ca.SX.sym("P", n * (n + 1) // 2)
    P = ca.SX(n, n)
    k = 0
    for i in range(n):
        for j in range(i, n):
            P[i, j] = Pp[k]
            P[j, i] = Pp[k]
            k += 1
    xs, us, ps = (ca.SX.sym(a.name, a.size) for a in inputs)
    memo = {}
    for arg, sx in zip(inputs, (xs, us, ps), strict=True):
        for idx, s in enumerate(arg.flat):
            memo[s] = sx[idx]
    d0 = {s: 0 for s in model.disturbances}
    xdot = ca.vertcat(*[sympy_to_sx(e.xreplace(d0), memo) for e in model.rhs])
    Acas = ca.jacobian(xdot, xs) + 0.25 * ca.SX.eye(n)
    Bcas = ca.vertcat(*[ca.horzcat(*[sympy_to_sx(model.G[i, j], memo) for j in
                                     range(model.n_inputs)]) for i in range(n)])  # fmt: skip
    Rcas = ca.mtimes(Bcas, Bcas.T) + ca.SX.eye(n)
    dP = ca.mtimes([P, Rcas, P]) - ca.mtimes(P, Acas) - ca.mtimes(Acas.T, P) - 0.1 * ca.SX.eye(n)
    cfun = ca.Function(f"cas_{model.name}_riccati", [Pp, xs, us, ps], [dP], {"cse": True})
    return fn, cfun


def _c_context(fn) -> dict:
    """The generated C's template context: its operation count (the Riccati kernel's own) and
    whether it carries the status check."""
    return c_function_context("m", build_program(fn))


def _model_c_contexts(fns: dict) -> dict[str, dict]:
    """:func:`_c_context` of a model's functions as the C backend emits them: rewritten to
    read the prepared parameters (their per-call operations and checks)."""
    found = prepare_functions(list(fns.values()))
    if found is None:
        return {name: _c_context(fn) for name, fn in fns.items()}
    prepared, rewritten = found
    return {fn.name: c_function_context("m", build_program(fn), prepared=prepared)
            for fn in rewritten}  # fmt: skip


def _check_same_output(fn, cas_fn: ca.Function, inputs) -> None:
    """The CasADi baseline computes what modelgen's function stores, in the same order."""
    point = dict(inputs)
    (ref,) = fn.evaluate(point, dps=20).values()
    got = np.array(cas_fn(*[point[a.name] for a in fn.inputs])).ravel(order="F")
    if not np.allclose(got, np.array(ref, dtype=float), rtol=1e-12, atol=1e-14):
        raise AssertionError(f"CasADi baseline {cas_fn.name()} differs from {fn.name}")


FLOOR_TU = r"""
/* the harness floor: a call with the same arguments that only writes out[0] */
int bench_floor({params}, double *out);
int bench_floor({params}, double *out)
{{
    out[0] = {first}[0];
    return 0;
}}
"""


def _harness_floor_exe(workdir: Path, tag: str, inputs, out_size: int,
                       ) -> tuple[list[Path], str]:  # fmt: skip
    """The harness around a function of the same arguments that does nothing: the time no
    implementation can go below in this harness (the call, the perturbation, the loop)."""
    names = [n for n, _ in inputs]
    src = workdir / f"floor_{tag}.c"
    src.write_text(FLOOR_TU.format(params=", ".join(f"const double *{n}" for n in names),
                                   first=names[0]))  # fmt: skip
    harness = HARNESS.format(decls=f"int bench_floor({', '.join('const double *' for _ in names)}"
                                   ", double *);",
                             setup=_setup(inputs, out_size), perturb=f"{names[0]}[0]",
                             call=f"bench_floor({', '.join(names)}, out0)")  # fmt: skip
    return compile_case(workdir, f"floor_{tag}", harness, src, None, (), TIMING.pads), "bench_floor"


def libm_floor_function(fn):
    """The function's libm calls alone (summed into one output, so none is dead code), with the
    arguments they need: a floor for any implementation of ``fn`` that makes the same calls
    (the tangent rule of the program included). None when ``fn`` makes no call."""
    from modelgen.codegen.function import Output, SymbolicFunction
    from modelgen.codegen.program import LIBM_CALLS

    exprs = [e for o in fn.outputs for e in o.flat] + [e for _, e in fn.intermediates]
    calls: dict = {}
    for e in exprs:
        calls.update(dict.fromkeys(sorted(e.atoms(*LIBM_CALLS), key=sp.default_sort_key)))
    if not calls:
        return None
    # the intermediates kept as definitions (a call's argument may name one, which may name an
    # earlier one); the program computes only those the calls need
    return SymbolicFunction(
        "libm_floor",
        fn.inputs,
        (Output("out", sp.Matrix([sp.Add(*calls)])),),
        intermediates=fn.intermediates,
    )


def _floor_cases(workdir: Path, tag: str, fn, inputs, out_size: int) -> dict:
    """The ``harness`` and, when ``fn`` calls libm, ``libm`` floor cases of :func:`_timed_row`."""
    cases = {"harness": _harness_floor_exe(workdir, tag, inputs, out_size)}
    floor = libm_floor_function(fn)
    if floor is not None:
        module = f"floor_{tag}"
        write_module(module, [floor], workdir, backends=("c",))
        cases["libm"] = _modelgen_exe(workdir, module, "libm_floor", inputs, 1)
    return cases


def _write_c_sources(work: Path, model) -> None:
    """The model's generated C header and source (as ``modelgen build`` renders them) in
    ``work``, beside the harnesses."""
    for rel, text in render_model(model).files.items():
        if rel.endswith((".c", ".h")) and not rel.endswith("main.c"):
            (work / Path(rel).name).write_text(text)


def _baked_model(model):
    """The model with the benchmark's parameter values folded in as constants (the baked build
    of ``modelgen build --bake-params``, with the values the runtime rows use)."""
    values = dict(zip((s.name for s in model.parameters),
                      _param_values([s.name for s in model.parameters]), strict=True))  # fmt: skip
    return bake_values(model, values, f"{model.name}_baked", "the benchmark's values")


def _bench_baked(work: Path, model, names, inputs, use_callgrind: bool) -> dict:
    """``{function: row}`` of the baked build against CasADi on the same baked expressions."""
    baked = _baked_model(model)
    _write_c_sources(work, baked)
    fns = {f.name: f for f in model_functions(baked, names)}
    cas, _ = _casadi_model_functions(baked, fns)
    contexts = _model_c_contexts(fns)
    no_p = [(k, v) for k, v in inputs if k != "p"]
    rows = {}
    for fn_name, fn in fns.items():
        size = fn.outputs[0].size
        _check_same_output(fn, cas[fn_name], no_p)
        cases = {"modelgen": _modelgen_exe(work, baked.name, fn_name, no_p, size),
                 "casadi": _casadi_exe(work, cas[fn_name], no_p, size)}  # fmt: skip
        rows[fn_name] = _timed_row(work, cases, use_callgrind, contexts[fn_name]["ops"]["total"])
    return rows


def bench_c(models, use_callgrind: bool, baked: bool = True, symforce: bool = False) -> dict:
    """Rows ``{function: _row(...)}``: each model's rhs and Jacobians and the Riccati RHS; with
    ``baked``, a model's rows carry ``"baked"``: the same function of the baked build against
    CasADi on the same constants; with ``symforce``, SymForce's C++ of the same expressions is
    timed in the same rounds (``symforce_*``, or ``symforce_cannot``: why not)."""
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in models:  # an empty list: the Riccati RHS only
            model = get_model(name)
            _write_c_sources(work, model)
            fns = {f.name: f for f in model_functions(
                model, [f for f in ("rhs", "rhs_jac_x", "rhs_jac_u") if f != "rhs_jac_u"
                        or model.inputs])}  # fmt: skip
            inputs = [("x", [0.1 + 0.01 * k for k in range(model.n_states)])]
            if model.inputs:
                inputs.append(("u", [1.0 + 0.1 * k for k in range(model.n_inputs)]))
            if model.disturbances:
                inputs.append(("d", [0.01 * k for k in range(model.n_disturbances)]))
            if model.parameters:
                inputs.append(("p", _param_values([s.name for s in model.parameters])))
            cas, cas_sparse = _casadi_model_functions(model, fns)
            contexts = _model_c_contexts(fns)
            for fn_name, fn in fns.items():
                size = fn.outputs[0].size
                _check_same_output(fn, cas[fn_name], inputs)
                cases = {"modelgen": _modelgen_exe(work, name, fn_name, inputs, size),
                         "casadi": _casadi_exe(work, cas[fn_name], inputs, size)}  # fmt: skip
                if fn_name in cas_sparse:
                    cases["sparse"] = _casadi_exe(work, cas_sparse[fn_name], inputs, size)
                context = contexts[fn_name]
                if context["check_finite"]:
                    cases["nocheck"] = _modelgen_exe(work, name, fn_name, inputs, size, False)
                cases.update(_floor_cases(work, f"{name}_{fn_name}", fn, inputs, size))
                notes: dict = {}
                if symforce:
                    _add_symforce(cases, notes, work, fn, f"{name}_{fn_name}", inputs, size)
                row = _timed_row(work, cases, use_callgrind, context["ops"]["total"]) | notes
                results[f"{name}_{fn_name}"] = row
                print(f"  {name}_{fn_name}: {row['modelgen_ns']:.1f} ns vs "
                      f"{row['casadi_ns']:.1f} ns", file=sys.stderr)  # fmt: skip
            if baked and model.parameters:
                for fn_name, row in _bench_baked(work, model, list(fns), inputs,
                                                 use_callgrind).items():  # fmt: skip
                    results[f"{name}_{fn_name}"]["baked"] = row
                    print(f"  {name}_{fn_name} baked: {row['modelgen_ns']:.1f} ns vs "
                          f"{row['casadi_ns']:.1f} ns", file=sys.stderr)  # fmt: skip
        model = get_model("auv_earth_4dof_full")
        fn, cfun = _riccati(model)
        module = "ric_auv_earth_4dof_full"
        write_module(module, [fn], work, backends=("c",))
        n = model.n_states
        Pm = np.eye(n) + 0.1 * np.ones((n, n))
        packed = [float(Pm[i, j]) for i in range(n) for j in range(i, n)]
        inputs = [("P", packed), ("x", [0.1 + 0.01 * k for k in range(n)]),
                  ("u", [1.0 + 0.1 * k for k in range(model.n_inputs)]),
                  ("p", _param_values([s.name for s in model.parameters]))]  # fmt: skip
        cases = {"modelgen": _modelgen_exe(work, module, "riccati", inputs, len(packed)),
                 "casadi": _casadi_exe(work, cfun, inputs, n * n)}  # fmt: skip
        context = _c_context(fn)
        if context["check_finite"]:
            cases["nocheck"] = _modelgen_exe(work, module, "riccati", inputs, len(packed), False)
        cases.update(_floor_cases(work, "riccati", fn, inputs, len(packed)))
        notes = {}
        if symforce:
            _add_symforce(cases, notes, work, fn, RICCATI, inputs, len(packed))
        results[RICCATI] = _timed_row(work, cases, use_callgrind, context["ops"]["total"]) | notes
    return results


def _timed_row(workdir: Path, cases: dict[str, tuple[list[Path], str]], use_callgrind: bool,
               ops: int) -> dict:  # fmt: skip
    """Time ``cases`` (``modelgen``, ``casadi``, optionally ``nocheck`` and ``sparse``) in
    turns and make the row: :func:`_row`, plus the ``nocheck_*`` entries when modelgen's
    function was also timed compiled without its status check and the ``casadi_sparse_*``
    ones when CasADi's sparse output was timed too."""
    timed = dict(zip(cases, _measure(workdir, list(cases.values()), use_callgrind),
                     strict=True))  # fmt: skip
    (mg, mg_ir), (cs, cs_ir) = timed["modelgen"], timed["casadi"]
    row = _row(mg, cs, mg_ir, cs_ir, ops)
    if "nocheck" in timed:
        row.update(_nocheck_fields(*timed["nocheck"], cs))
    if "harness" in timed:
        row.update(_floor_fields(timed, cs))
    if "symforce" in timed:
        row.update(_symforce_fields(timed, mg, mg_ir))
    if "sparse" in timed:
        sp_rounds, sp_ir = timed["sparse"]
        sp_ns = float(np.median(sp_rounds))
        row["casadi_sparse_ns"], row["casadi_sparse_ir"] = round(sp_ns, 2), sp_ir
        row["sparse_ratio"] = round(row["modelgen_ns"] / sp_ns, 3)
        row["sparse_ir_ratio"] = round(mg_ir / sp_ir, 3) if mg_ir and sp_ir else None
    return row


def _symforce_fields(timed: dict, mg: list[float], mg_ir) -> dict:
    """The ``symforce_*`` entries of a row: SymForce's function timed in the same rounds as
    modelgen's, by CasADi's column's rule (median of the per-round ratios, one-sided Wilcoxon
    p of modelgen being slower), its callgrind count and the libm floor against it."""
    sf_rounds, sf_ir = timed["symforce"]
    out = {
        "symforce_ns": round(float(np.median(sf_rounds)), 2),
        "symforce_rounds_ns": [round(t, 2) for t in sf_rounds],
        "symforce_ratio": _median_ratio(mg, sf_rounds),
        "symforce_p_slower": round(_slower(mg, sf_rounds), 4),
        "symforce_ir": sf_ir,
        "symforce_ir_ratio": round(mg_ir / sf_ir, 3) if mg_ir and sf_ir else None,
    }
    if "harness" in timed:
        libm = timed["libm"][0] if "libm" in timed else timed["harness"][0]
        out["symforce_floor_ratio"] = _median_ratio(libm, sf_rounds)
    if "nocheck" in timed:
        out["nocheck_symforce_ratio"] = _median_ratio(timed["nocheck"][0], sf_rounds)
    return out


def _floor_fields(timed: dict, cs: list[float]) -> dict:
    """``harness_floor_ns`` (a call that does nothing), ``libm_floor_ns`` (the function's libm
    calls alone; the harness floor when it makes none) and ``floor_ratio``: the libm floor
    against CasADi's time in the same rounds, the ratio no implementation making those calls
    can beat in this harness."""
    harness = timed["harness"][0]
    libm = timed["libm"][0] if "libm" in timed else harness
    return {
        "harness_floor_ns": round(float(np.median(harness)), 2),
        "libm_floor_ns": round(float(np.median(libm)), 2),
        "floor_ratio": _median_ratio(libm, cs),
    }


def _row(mg: list[float], cs: list[float], mg_ir, cs_ir, ops) -> dict:
    """One function's results: medians of the rounds, the median of the per-round ratios, the
    p-value of modelgen being slower, instruction counts and their ratio, the operation
    count."""
    mg_ns, cs_ns = float(np.median(mg)), float(np.median(cs))
    return {
        "modelgen_ns": round(mg_ns, 2),
        "casadi_ns": round(cs_ns, 2),
        "ratio": _median_ratio(mg, cs),
        "modelgen_rounds_ns": [round(t, 2) for t in mg],
        "casadi_rounds_ns": [round(t, 2) for t in cs],
        "p_slower": round(_slower(mg, cs), 4),
        "modelgen_ir": mg_ir,
        "casadi_ir": cs_ir,
        "ir_ratio": round(mg_ir / cs_ir, 3) if mg_ir and cs_ir else None,
        "modelgen_ops": ops,
    }


def _median_ratio(a: list[float], b: list[float]) -> float:
    """The median of the per-round ratios a / b (rounds paired: they ran back to back)."""
    return round(float(np.median(np.asarray(a) / np.asarray(b))), 3)


def _nocheck_fields(nc: list[float], nc_ir, cs: list[float]) -> dict:
    """The ``nocheck_*`` entries of a row: modelgen's function compiled without its status
    check, against the same rounds of CasADi's (``cs``)."""
    return {
        "nocheck_ns": round(float(np.median(nc)), 2),
        "nocheck_rounds_ns": [round(t, 2) for t in nc],
        "nocheck_ratio": _median_ratio(nc, cs),
        "nocheck_p_slower": round(_slower(nc, cs), 4),
        "nocheck_ir": nc_ir,
    }


def _paired_rounds(a, b) -> tuple[list[float], list[float]]:
    """Seconds of ``a()`` and ``b()`` in ``TIMING.numpy_rounds`` rounds, the two back to back
    in each (as the C rows: the load that drifts between rounds falls on both)."""
    ta, tb = [], []
    for _ in range(TIMING.numpy_rounds):
        for fn, out in ((a, ta), (b, tb)):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
    return ta, tb


def _best(fn) -> float:
    times = []
    for _ in range(TIMING.numpy_rounds):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _numpy_case(name: str, tmp: Path, rng: np.random.Generator) -> dict:
    model = get_model(name)
    out = render_model(model)
    path = tmp / f"{name}.py"
    path.write_text(out.files[f"{name}/{name}.py"])
    mod = load_numpy_module(path)
    (fn,) = model_functions(model, ("rhs",))
    args: list[Argument] = list(fn.inputs)
    point = {a.name: rng.uniform(0.5, 1.0, a.size) for a in args}
    if "p" in point:
        point["p"] = np.array(_param_values([s.name for s in model.parameters]))
    batch = {k: (np.tile(v, (BATCH, 1)) + rng.normal(0, 0.01, (BATCH, v.size)))
             if k != "p" else v for k, v in point.items()}  # fmt: skip
    syms = [s for a in args for s in a.flat]
    t0 = time.perf_counter()
    # lambdify as a sympy user would vectorise it: one array per symbol, a list of output
    # arrays; sympy's own cse=True is used (without it fossen_6dof's tree of ~500k operations
    # takes minutes to print and evaluate), which only makes the baseline faster.
    lam = sp.lambdify(syms, list(fn.outputs[0].flat), "numpy", cse=True)
    lam_setup = time.perf_counter() - t0

    def lam_raw(vals):
        return lam(*[vals[a.name][..., k] for a in args for k in range(a.size)])

    def lam_call(vals):
        # the same contract as the generated function: one array of shape batch + (n,)
        return np.stack(np.broadcast_arrays(*lam_raw(vals)), axis=-1)

    gen_call = mod.rhs
    assert np.allclose(gen_call(**batch), lam_call(batch), rtol=1e-10, atol=1e-12), name
    n_single = 200
    single_gen = _best(lambda: [gen_call(**point) for _ in range(n_single)]) / n_single
    single_lam = _best(lambda: [lam_call(point) for _ in range(n_single)]) / n_single
    gen_rounds, lam_rounds = _paired_rounds(lambda: gen_call(**batch), lambda: lam_call(batch))
    batch_gen, batch_lam = min(gen_rounds), min(lam_rounds)
    batch_raw = _best(lambda: lam_raw(batch))
    print(f"  numpy {name}: batch {batch_gen*1e3:.2f} ms vs {batch_lam*1e3:.2f} ms",
          file=sys.stderr)  # fmt: skip
    return {
        "generated_call_us": round(single_gen * 1e6, 2),
        "lambdify_call_us": round(single_lam * 1e6, 2),
        "generated_batch_ms": round(batch_gen * 1e3, 3),
        "lambdify_batch_ms": round(batch_lam * 1e3, 3),
        "batch_ratio": _median_ratio(gen_rounds, lam_rounds),
        "batch_p_slower": round(_slower(gen_rounds, lam_rounds), 4),
        "lambdify_unstacked_batch_ms": round(batch_raw * 1e3, 3),
        "lambdify_setup_s": round(lam_setup, 3),
    }


def bench_numpy(models) -> dict:
    """Generated numpy rhs against vectorised ``sympy.lambdify``, per model."""
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        return {f"{name}_rhs": _numpy_case(name, Path(tmp), rng) for name in models}


def bench_build() -> dict:
    """Seconds: each model cold, the whole catalog cold, and a no-change rebuild."""
    results: dict[str, float] = {}
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    code = "import sys; from modelgen.cli import main; sys.exit(main())"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "gen"
        cache = Path(tmp) / "cache"
        # per model, cold (derivation + generation), each in its own process
        for name in model_names():
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code, "build", "--no-cache", "--out",
                            str(Path(tmp) / f"m_{name}"), "--model", name], check=True,
                           capture_output=True, env=env)  # fmt: skip
            results[name] = round(time.perf_counter() - t0, 2)
        # the whole catalog as `modelgen build` runs it (--jobs auto: one worker per core) and
        # in one process (--jobs 1); each cold, with its own empty cache
        for key, jobs in (("catalog_cold_total", "auto"), ("catalog_cold_one_process", "1")):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code, "build", "--out", str(out / key),
                            "--jobs", jobs], check=True, capture_output=True,
                           env={**env, "MODELGEN_CACHE_DIR": str(cache / key)})  # fmt: skip
            results[key] = round(time.perf_counter() - t0, 2)
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-c", code, "build", "--out", str(out / "catalog_cold_total")],
            check=True,
            capture_output=True,
            env={**env, "MODELGEN_CACHE_DIR": str(cache / "catalog_cold_total")},
        )
        results["catalog_no_change_rebuild"] = round(time.perf_counter() - t0, 2)
        results["cores"] = os.cpu_count() or 1
    return results


RICCATI = "auv_earth_4dof_full_riccati"
FOSSEN_RHS = "fossen_6dof_rhs"


def _geomean(values) -> float:
    return float(np.exp(np.mean(np.log(np.asarray(values, dtype=float)))))


def targets(result: dict) -> dict[str, dict]:
    """The issue's speed targets, each ``{"met": bool | None, "detail": str}`` computed from
    this run's numbers (``None``: not measured in this run). C functions are judged by time
    and, when callgrind ran, by instruction count (the steadier of the two on a shared
    machine)."""
    out: dict[str, dict] = {}
    fns = {k: v for k, v in result["functions"].items() if k != RICCATI}
    if fns:
        slow = sorted(k for k, v in fns.items() if v["ratio"] > 1.0 and v["p_slower"] < ALPHA)
        above = sorted(f"{k} {v['ratio']} (p {v['p_slower']})" for k, v in fns.items()
                       if v["ratio"] > 1.0 and v["p_slower"] >= ALPHA)  # fmt: skip
        out["c_time_vs_casadi<=1"] = {
            "met": not slow,
            "detail": "slower: " + (", ".join(slow) or "none")
            + (f"; median above 1 but not significantly (p >= {ALPHA}): " + ", ".join(above)
               if above else ""),
        }  # fmt: skip
        # Not one of the targets: the same rule for the functions compiled without their
        # status check (CasADi's functions have none), which shows what the check costs.
        nc = {k: (v["nocheck_ratio"], v["nocheck_p_slower"]) if "nocheck_ratio" in v
              else (v["ratio"], v["p_slower"]) for k, v in fns.items()}  # fmt: skip
        nc_slow = sorted(k for k, (r, p) in nc.items() if r > 1.0 and p < ALPHA)
        out["ours:c_time_vs_casadi<=1_without_status_check"] = {
            "met": not nc_slow,
            "detail": "slower: " + (", ".join(nc_slow) or "none"),
        }
        more_ir = sorted(f"{k} {v['ir_ratio']}" for k, v in fns.items()
                         if v["ir_ratio"] and v["ir_ratio"] > 1.0)  # fmt: skip
        if any(v["ir_ratio"] for v in fns.values()):
            # not one of the targets: our own stricter check (Ir is steady, time is not)
            out["ours:c_ir_vs_casadi<=1"] = {
                "met": not more_ir,
                "detail": "more Ir: " + (", ".join(more_ir) or "none"),
            }
    every = result["functions"]
    if every:
        gm = _geomean([v["ratio"] for v in every.values()])
        detail = f"{gm:.3f} over {len(every)} functions"
        floors = [v["floor_ratio"] for v in every.values() if "floor_ratio" in v]
        if len(floors) == len(every):
            # what the target asks of the arithmetic: the best any code making the same libm
            # calls could reach in this harness (its arithmetic free) is the floors' mean
            at_floor = sorted(k for k, v in every.items()
                              if v["modelgen_ns"] <= 1.2 * v["libm_floor_ns"])  # fmt: skip
            detail += (
                f"; floor (libm calls and harness alone) {_geomean(floors):.3f}; "
                f"{len(at_floor)} functions within 20 % of their floor: "
                + (", ".join(at_floor) or "none")
            )
        out["c_time_geometric_mean<=0.65"] = {"met": gm <= 0.65, "detail": detail}
        baked = {k: v["baked"] for k, v in every.items() if "baked" in v}
        if baked:
            # the second column: the baked build against CasADi on the same constants,
            # by the first column's rule
            slow = sorted(k for k, b in baked.items() if b["ratio"] > 1 and b["p_slower"] < ALPHA)
            gmb = _geomean([b["ratio"] for b in baked.values()])
            out["baked_c_time_vs_casadi<=1"] = {
                "met": not slow,
                "detail": "slower: "
                + (", ".join(slow) or "none")
                + f"; geometric mean {gmb:.3f} over {len(baked)} functions",
            }
    out.update(_symforce_targets(result))
    six = every.get(FOSSEN_RHS)
    if six:
        # judged like the Riccati RHS: above 0.3 of CasADi's time only if significantly
        p_above = _slower(six["modelgen_rounds_ns"], [0.3 * t for t in six["casadi_rounds_ns"]])
        detail = f"ratio {six['ratio']} (p of being above 0.3: {p_above:.4f})"
        if "floor_ratio" in six:
            budget = 0.3 * six["casadi_ns"] - six["libm_floor_ns"]
            detail += (
                f"; its libm calls and the harness alone take {six['libm_floor_ns']} ns "
                f"= {six['floor_ratio']} of CasADi's time, leaving {budget:.1f} ns for "
                f"its {six['modelgen_ops']} arithmetic operations"
            )
        out["fossen_6dof_rhs_time_vs_casadi<=0.3"] = {
            "met": six["ratio"] <= 0.3 or p_above >= ALPHA,
            "detail": detail,
        }
    ric = result["functions"].get(RICCATI)
    if ric:
        # judged like the other functions: above half CasADi's time only if significantly
        p_half = _slower(ric["modelgen_rounds_ns"], [t / 2 for t in ric["casadi_rounds_ns"]])
        out["riccati_time_vs_casadi<=0.5"] = {
            "met": ric["ratio"] <= 0.5 or p_half >= ALPHA,
            "detail": f"ratio {ric['ratio']} (p of being above 0.5: {p_half:.4f})",
        }  # fmt: skip
        if ric["ir_ratio"]:
            out["riccati_ir_vs_casadi<=0.5"] = {
                "met": ric["ir_ratio"] <= 0.5,
                "detail": f"Ir ratio {ric['ir_ratio']}",
            }
    if result["numpy"]:
        # the C rows' rule: slower only when the median paired ratio is above 1 and
        # significantly so (a 0.1 ms batch scatters by a few per cent)
        slow = sorted(k for k, v in result["numpy"].items() if v["batch_ratio"] > 1.0
                      and v.get("batch_p_slower", 0.0) < ALPHA)  # fmt: skip
        out["numpy_10k_vs_lambdify<=1"] = {
            "met": not slow,
            "detail": "slower: " + (", ".join(slow) or "none"),
        }
    build = result["build_s"]
    if build:
        cold, warm = build["catalog_cold_total"], build["catalog_no_change_rebuild"]
        one = build.get("catalog_cold_one_process")
        out["catalog_build<15s"] = {
            "met": cold < 15,
            "detail": f"{cold} s (`modelgen build`, {build.get('cores', '?')} worker processes)"
            + (f"; {one} s in one process" if one is not None else ""),
        }
        out["no_change_rebuild<3s"] = {"met": warm < 3, "detail": f"{warm} s"}
    return out


def _symforce_targets(result: dict) -> dict[str, dict]:
    """The SymForce column's targets, by CasADi's column's rule, over every function SymForce
    expressed (the Riccati RHS included: it has no SymForce target of its own); the detail
    names the functions SymForce could not express and, as for CasADi, the libm floor."""
    peer = result.get("symforce", {})
    keys = ("c_time_vs_symforce<=1", "c_time_geometric_mean_vs_symforce<=0.8")
    if not peer.get("available"):
        return {k: {"met": None, "detail": f"not run: {peer.get('reason', '?')}"} for k in keys}
    every = result["functions"]
    rows = {k: v for k, v in every.items() if "symforce_ratio" in v}
    cannot = sorted(f"{k} ({v['symforce_cannot']})" for k, v in every.items()
                    if "symforce_cannot" in v)  # fmt: skip
    tail = "; SymForce cannot express: " + ", ".join(cannot) if cannot else ""
    if not rows:
        return {k: {"met": False, "detail": "no function timed" + tail} for k in keys}
    slow = sorted(k for k, v in rows.items()
                  if v["symforce_ratio"] > 1.0 and v["symforce_p_slower"] < ALPHA)  # fmt: skip
    gm = _geomean([v["symforce_ratio"] for v in rows.values()])
    detail = f"{gm:.3f} over {len(rows)} functions"
    floors = [v["symforce_floor_ratio"] for v in rows.values() if "symforce_floor_ratio" in v]
    if len(floors) == len(rows):
        detail += f"; floor (libm calls and harness alone) {_geomean(floors):.3f}"
    more_ir = sorted(f"{k} {v['symforce_ir_ratio']}" for k, v in rows.items()
                     if v["symforce_ir_ratio"] and v["symforce_ir_ratio"] > 1.0)  # fmt: skip
    if any(v["symforce_ir_ratio"] for v in rows.values()):
        detail += "; more Ir than SymForce: " + (", ".join(more_ir) or "none")
    return {
        keys[0]: {"met": not slow and not cannot,
                  "detail": "slower: " + (", ".join(slow) or "none") + tail},
        keys[1]: {"met": gm <= 0.8, "detail": detail + tail},
    }  # fmt: skip


def _print_symforce(result: dict) -> None:
    """The SymForce column: one line when it did not run, else a row per function."""
    peer = result["symforce"]
    if not peer["available"]:
        print(f"SymForce column not run: {peer['reason']}")
        return
    print(f"{'against SymForce ' + peer['version']:40s} {'modelgen ns':>11s} "
          f"{'symforce ns':>11s} {'ratio':>6s} {'p slower':>8s} {'modelgen Ir':>11s} "
          f"{'symforce Ir':>11s} {'Ir ratio':>8s} {'floor':>6s}")  # fmt: skip
    for name, r in result["functions"].items():
        if "symforce_cannot" in r:
            print(f"{name:40s} SymForce cannot express it: {r['symforce_cannot']}")
            continue
        mir = f"{r['modelgen_ir']:.0f}" if r["modelgen_ir"] else "-"
        sir = f"{r['symforce_ir']:.0f}" if r["symforce_ir"] else "-"
        irr = f"{r['symforce_ir_ratio']:.3f}" if r["symforce_ir_ratio"] else "-"
        fl = f"{r['symforce_floor_ratio']:.3f}" if "symforce_floor_ratio" in r else "-"
        print(f"{name:40s} {r['modelgen_ns']:11.1f} {r['symforce_ns']:11.1f} "
              f"{r['symforce_ratio']:6.3f} {r['symforce_p_slower']:8.4f} {mir:>11s} "
              f"{sir:>11s} {irr:>8s} {fl:>6s}")  # fmt: skip


def _symforce_peer(skip: bool) -> dict:
    """``{"available", "reason", "version"}`` of the SymForce column in this run."""
    if skip:
        return {"available": False, "reason": "--no-symforce", "version": None}
    reason = symforce_unavailable()
    if reason:
        return {"available": False, "reason": reason, "version": None}
    from importlib.metadata import version

    return {"available": True, "reason": None, "version": version("symforce")}


def main() -> int:
    """Run the benchmark, print the tables and the targets, optionally write --json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None, help="write the results as JSON here")
    ap.add_argument("--models", nargs="*", default=None, help="models (default: the catalog)")
    ap.add_argument("--no-callgrind", action="store_true", help="skip the valgrind counts")
    ap.add_argument("--no-build", action="store_true", help="skip the build timings")
    ap.add_argument("--no-baked", action="store_true", help="skip the baked-build rows")
    ap.add_argument("--no-symforce", action="store_true", help="skip the SymForce column")
    ap.add_argument(
        "--riccati-only",
        action="store_true",
        help="only the packed 8x8 Riccati RHS (no model functions, numpy or build)",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="every row timed briefly, no callgrind, no cold build (a smoke run)",
    )
    args = ap.parse_args()
    if args.quick:
        global TIMING
        TIMING = QUICK_TIMING
        args.no_callgrind = args.no_build = True
    models = [] if args.riccati_only else (args.models or list(model_names()))
    peer = _symforce_peer(args.no_symforce)
    print("C functions ...", file=sys.stderr)
    functions = bench_c(models, not args.no_callgrind, not args.no_baked, peer["available"])
    print("numpy ...", file=sys.stderr)
    numpy_results = bench_numpy(models)
    build = {} if args.no_build or args.riccati_only else bench_build()
    result = {"functions": functions, "numpy": numpy_results, "build_s": build,
              "quick": args.quick, "symforce": peer}  # fmt: skip
    result["targets"] = targets(result)
    if args.quick:  # three rounds cannot make a Wilcoxon test significant: nothing is judged
        result["targets"] = {k: {"met": None, "detail": f"not judged (--quick): {t['detail']}"}
                             for k, t in result["targets"].items()}  # fmt: skip
    print(f"{'function':40s} {'modelgen ns':>11s} {'casadi ns':>10s} {'ratio':>6s} "
          f"{'modelgen Ir':>11s} {'casadi Ir':>10s} {'Ir ratio':>8s} {'ops':>6s} "
          f"{'no-check ns':>11s} {'ratio':>6s} {'Ir':>6s}")  # fmt: skip
    for name, r in functions.items():
        mir = f"{r['modelgen_ir']:.0f}" if r["modelgen_ir"] else "-"
        cir = f"{r['casadi_ir']:.0f}" if r["casadi_ir"] else "-"
        irr = f"{r['ir_ratio']:.3f}" if r["ir_ratio"] else "-"
        ncn = f"{r['nocheck_ns']:.1f}" if "nocheck_ns" in r else "-"
        ncr = f"{r['nocheck_ratio']:.3f}" if "nocheck_ratio" in r else "-"
        nci = f"{r['nocheck_ir']:.0f}" if r.get("nocheck_ir") else "-"
        print(f"{name:40s} {r['modelgen_ns']:11.1f} {r['casadi_ns']:10.1f} {r['ratio']:6.3f} "
              f"{mir:>11s} {cir:>10s} {irr:>8s} {r['modelgen_ops']:6d} "
              f"{ncn:>11s} {ncr:>6s} {nci:>6s}")  # fmt: skip
    print()
    print(f"{'floors and the baked build':40s} {'harness ns':>10s} {'libm ns':>8s} "
          f"{'floor ratio':>11s} {'baked ns':>9s} {'casadi ns':>10s} {'ratio':>6s}")  # fmt: skip
    for name, r in functions.items():
        b = r.get("baked")
        tail = (f"{b['modelgen_ns']:9.1f} {b['casadi_ns']:10.1f} {b['ratio']:6.3f}" if b
                else f"{'-':>9s} {'-':>10s} {'-':>6s}")  # fmt: skip
        if "harness_floor_ns" in r:
            print(f"{name:40s} {r['harness_floor_ns']:10.1f} {r['libm_floor_ns']:8.1f} "
                  f"{r['floor_ratio']:11.3f} {tail}")  # fmt: skip
    print()
    _print_symforce(result)
    print()
    print(f"{'numpy rhs':40s} {'gen us':>8s} {'lamb us':>8s} {'gen 10k ms':>10s} "
          f"{'lamb 10k ms':>11s} {'ratio':>6s} {'unstacked ms':>12s}")  # fmt: skip
    for name, r in numpy_results.items():
        print(f"{name:40s} {r['generated_call_us']:8.1f} {r['lambdify_call_us']:8.1f} "
              f"{r['generated_batch_ms']:10.3f} {r['lambdify_batch_ms']:11.3f} "
              f"{r['batch_ratio']:6.3f} {r['lambdify_unstacked_batch_ms']:12.3f}")  # fmt: skip
    if build:
        print()
        for name, s in build.items():
            if name != "cores":
                print(f"build {name:34s} {s:8.2f} s")
    print()
    for name, t in result["targets"].items():
        verdict = "info" if t["met"] is None else "met" if t["met"] else "NOT MET"
        print(f"target {name:34s} {verdict:8s} {t['detail']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
