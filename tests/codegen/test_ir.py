"""The SymbolicFunction IR and program construction: validation, CSE, layouts, op counts."""

from __future__ import annotations

import importlib
import random
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.riccati import packed_index
from modelgen.codegen import (
    Argument,
    Layout,
    Output,
    SymbolicFunction,
    build_program,
    compile_c_module,
    generate_c,
    load_numpy_module,
    riccati_function,
    to_casadi,
    write_module,
)
from modelgen.codegen.program import LIBM_CALLS, count_ops
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model
from tests.codegen.conftest import MODELS, random_inputs, require_compiler

BENCH = Path(__file__).resolve().parents[2] / "bench"

a, b, c = sp.symbols("a b c", real=True)


def _fn(expr, name="f", arg="v", symbols=(a, b, c)):
    return SymbolicFunction(
        name, (Argument.vector(arg, symbols),), (Output("out", sp.Matrix([expr])),)
    )


def test_argument_validation_names_the_offender():
    with pytest.raises(ModelgenError, match="'2x' is not a valid"):
        Argument.vector("2x", (a,))
    with pytest.raises(ModelgenError, match="symbol 'a' appears in inputs 'v' and 'w'"):
        SymbolicFunction("f", (Argument.vector("v", (a,)), Argument.vector("w", (a, b))),
                         (Output("o", sp.Matrix([a])),))  # fmt: skip
    with pytest.raises(ModelgenError, match="output 'o' uses symbols that are not inputs: c"):
        SymbolicFunction("f", (Argument.vector("v", (a,)),), (Output("o", sp.Matrix([c])),))
    with pytest.raises(ModelgenError, match="argument name 'v' is used twice"):
        SymbolicFunction("f", (Argument.vector("v", (a,)),), (Output("v", sp.Matrix([a])),))


def test_temporary_name_clash_is_an_error_not_a_shadowing():
    # An argument named like a generated temporary must never be let through.
    fn = _fn(sp.sin(a) * sp.sin(a + b) + sp.sin(a + b) ** 2, arg="t0")
    with pytest.raises(ModelgenError, match="'t0' clashes with a generated temporary"):
        build_program(fn)
    with pytest.raises(ModelgenError, match="name 'sin' is reserved"):
        build_program(_fn(a + b, arg="sin"))


def test_shared_sin_cos_and_integer_powers():
    fn = _fn(sp.sin(a) ** 2 + sp.cos(a) ** 3 * b + 1 / sp.cos(a) ** 2)
    prog = build_program(fn)
    calls = [x for asg in prog.assignments for x in sp.preorder_traversal(asg.expr)
             if isinstance(x, (sp.sin, sp.cos))]  # fmt: skip
    assert sorted(type(x).__name__ for x in calls) == ["cos", "sin"]  # each computed once
    src = generate_c("m", [prog])["m.c"]
    assert "pow(" not in src and src.count("sin(") == 1 and src.count("cos(") == 1
    cos_t = re.search(r"(t\d+) = cos\(", src).group(1)
    sin_t = re.search(r"(t\d+) = sin\(", src).group(1)
    # cos^3, cos^2 and sin^2 as multiplications of the shared temporaries
    assert f"({cos_t}*{cos_t}*{cos_t})" in src and f"({sin_t}*{sin_t})" in src
    assert f"(1.0/({cos_t}*{cos_t}))" in src


def test_negated_symbols_are_not_given_temporaries(functions):
    # sympy.cse makes -p[0] a common subexpression of auv_earth_4dof's rhs; the program inlines
    # it, printing `t0 = 1.0/(p[0] - p[2]);` instead of `t0 = -p[0]; t1 = 1.0/(-p[2] - t0)`.
    prog = build_program(functions["auv_earth_4dof"]["rhs"])
    negations = [asg for asg in prog.assignments
                 if isinstance(asg.expr, sp.Mul) and asg.expr.args[0] == -1
                 and len(asg.expr.args) == 2 and asg.expr.args[1].is_Atom]  # fmt: skip
    assert negations == []
    src = generate_c("m", [prog])["m.c"]
    assert "= -p[" not in src and "= 1.0/(p[0] - p[2]);" in src


@pytest.mark.parametrize("model", MODELS)
def test_libm_calls_are_temporaries_computed_first(model, functions):
    """Each sin/cos/... call is its own temporary, and the calls (with what they need) come
    before every other temporary: a call clobbers the floating-point registers, so whatever
    was computed before it would be spilled to the stack."""
    for fn in functions[model].values():
        prog = build_program(fn)
        is_call = [isinstance(a.expr, LIBM_CALLS) for a in prog.assignments]
        for e in [a.expr for a, c in zip(prog.assignments, is_call, strict=True) if not c] + [
                st.expr for st in prog.stores]:  # fmt: skip
            assert not e.atoms(*LIBM_CALLS), f"{model}.{fn.name}: call inside {e}"
        if any(is_call):
            last_call = max(k for k, c in enumerate(is_call) if c)
            needed = set().union(*(a.expr.free_symbols for a in prog.assignments[:last_call]))
            for a in prog.assignments[:last_call]:
                assert isinstance(a.expr, LIBM_CALLS) or a.symbol in needed, (model, fn.name)


def test_a_sum_that_occurs_negated_reuses_its_temporary():
    """sympy writes -(a*b - c*d) as c*d - a*b, and negated symbols are inlined after cse (so
    cse never saw the pair): the program uses -t for the negated sum of a temporary t."""
    from modelgen.codegen.program import _reuse_negations

    a, b, c, d, z, t, u = sp.symbols("a b c d z t u", real=True)
    defs = {t: a * b - c * d, u: z * (c * d - a * b) + 1}
    (out,) = _reuse_negations([(c * d - a * b) * a + u], defs)
    assert out == -t * a + u and defs[u] == 1 - z * t and defs[t] == a * b - c * d


def test_a_product_that_occurs_negated_and_mutual_negations():
    """-a*b is Mul(-1, a, b), which cse does not match with a*b; of two temporaries that are
    each other's negation the later becomes -(the earlier), inlined, never a cycle."""
    from modelgen.codegen.program import _reuse_negations

    a, b, c, t, u = sp.symbols("a b c t u", real=True)
    defs = {t: a * b, u: c - a * b}
    (out,) = _reuse_negations([u - a * b], defs)
    assert out == u - t and defs == {t: a * b, u: c - t}
    defs = {t: a - b, u: b - a}
    (out,) = _reuse_negations([t * u + c], defs)
    assert out == c - t**2 and defs == {t: a - b}


def test_count_ops_counts_what_the_printer_emits():
    assert count_ops(a * b + c).as_dict() == {"add": 1, "mul": 1, "div": 0, "call": 0, "total": 2}
    assert count_ops(a**3).mul == 2
    assert count_ops(a / b).as_dict()["div"] == 1 and count_ops(a / b).mul == 0
    assert count_ops(-a * b).mul == 1
    assert count_ops(sp.sin(a) + sp.sqrt(b)).call == 2


def test_symmetric_outputs_are_computed_once_and_structural_zeros_written():
    M = sp.Matrix([[a * b, a + c, 0], [a + c, b, 0], [0, 0, c]])
    fn = SymbolicFunction("s", (Argument.vector("v", (a, b, c)),),
                          (Output("S", M, Layout.SYMMETRIC),))  # fmt: skip
    prog = build_program(fn)
    assert [s.index for s in prog.stores] == list(range(6))
    assert prog.structural_zeros == 2
    assert prog.op_count.total == 2  # a*b and a + c, nothing twice
    with pytest.raises(ModelgenError, match="symmetric output 'S' differs"):
        SymbolicFunction("s", (Argument.vector("v", (a, b, c)),),
                         (Output("S", sp.Matrix([[a, b], [c, a]]), Layout.SYMMETRIC),)
                         ).check_numerically()  # fmt: skip


def test_layouts_round_trip_through_c_and_numpy(tmp_path):
    """Matrix (row-major) and packed symmetric inputs and outputs, several outputs at once."""
    require_compiler("gcc")
    A = Argument.matrix("A", 2, 3)
    S = Argument.symmetric("S", 3)
    prod = sp.Matrix(A.symbols) * sp.Matrix(S.symbols)  # 2 x 3
    gram = sp.Matrix(A.symbols) * sp.Matrix(A.symbols).T  # 2 x 2 symmetric
    fn = SymbolicFunction(
        "mix", (A, S),
        (Output("AS", prod, Layout.MATRIX), Output("G", gram, Layout.SYMMETRIC)),
        "A S and A A^T",
    )  # fmt: skip
    paths = write_module("layouts", [fn], tmp_path)
    lib = compile_c_module(tmp_path, "layouts", [fn], tmp_path)
    mod = load_numpy_module(paths["layouts.py"])
    rng = np.random.default_rng(0)
    Am = rng.normal(size=(2, 3))
    Sm = rng.normal(size=(3, 3))
    Sm = Sm + Sm.T
    s_packed = [Sm[i, j] for i in range(3) for j in range(i, 3)]
    status, (as_c, g_c) = lib["mix"](Am.reshape(-1), s_packed)
    assert status == 0
    np.testing.assert_allclose(as_c.reshape(2, 3), Am @ Sm, rtol=1e-14)
    G = Am @ Am.T
    np.testing.assert_allclose(g_c, [G[0, 0], G[0, 1], G[1, 1]], rtol=1e-14)
    as_np, g_np = mod.mix(Am.reshape(-1), s_packed)
    np.testing.assert_allclose(as_np, Am @ Sm, rtol=1e-14)
    np.testing.assert_allclose(g_np, g_c, rtol=1e-14)


def _with_loops(fn, A, R, Q, inputs, forward=False):
    """``fn`` with the benchmarks' loop-shaped C kernel (bench/riccati_loops.py) from
    n = KERNEL_MIN_N on: the library never attaches it, the benchmark rows do."""
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    loops = importlib.import_module("riccati_loops")
    return loops.with_kernel(fn, A, R, Q, inputs, forward=forward), loops.KERNEL_MIN_N


@pytest.mark.parametrize("loops", [False, True], ids=["straight-line", "loop kernel"])
def test_riccati_function_for_auv_earth_4dof_full(tmp_path, loops):
    """The benchmark's packed 8x8 Riccati RHS: C and numpy equal the dense numpy formula, as
    the library's straight-line program and with the benchmarks' loop kernel."""
    require_compiler("gcc")
    model = get_model("auv_earth_4dof_full")
    n = model.n_states
    from modelgen.codegen.standard import model_inputs

    inputs = tuple(arg for arg in model_inputs(model) if arg.name in ("x", "u", "p"))
    A = model.rhs.jacobian(model.x).xreplace({s: 0 for s in model.disturbances})
    A = A + sp.Rational(1, 4) * sp.eye(n)
    B = model.G
    R = B * B.T + sp.eye(n)
    Q = sp.eye(n) / 10
    fn = riccati_function("riccati", A, R, Q, inputs)
    assert fn.c_kernel is None  # the library's C is the straight-line program
    if loops:
        fn, _ = _with_loops(fn, A, R, Q, inputs)
        assert fn.c_kernel is not None  # n = 8: the loop-shaped kernel
    fn.check_numerically()
    write_module("ric", [fn], tmp_path)
    lib = compile_c_module(tmp_path, "ric", [fn], tmp_path)
    mod = load_numpy_module(tmp_path / "ric.py")
    point = random_inputs("auv_earth_4dof_full", random.Random(5))
    rng = np.random.default_rng(1)
    Pm = rng.normal(size=(n, n))
    Pm = Pm @ Pm.T
    packed = [Pm[i, j] for i in range(n) for j in range(i, n)]
    subs = {s: v for arg in inputs for s, v in zip(arg.flat, point[arg.name], strict=True)}
    An = np.array(A.xreplace(subs).evalf(), dtype=float)
    Rn = np.array(R.xreplace(subs).evalf(), dtype=float)
    dense = Pm @ Rn @ Pm - Pm @ An - An.T @ Pm - 0.1 * np.eye(n)
    want = [dense[i, j] for i in range(n) for j in range(i, n)]
    status, (got,) = lib["riccati"](packed, point["x"], point["u"], point["p"])
    assert status == 0
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(mod.riccati(packed, point["x"], point["u"], point["p"]), got,
                               rtol=1e-12, atol=1e-12 * np.abs(want).max())  # fmt: skip
    assert len(got) == 36 and packed_index(7, 7, n) == 35
    # the status check: a NaN anywhere in P reaches some entry; compiled out, status is 0
    for k in (0, 17, 35):
        bad = list(packed)
        bad[k] = float("nan")
        assert lib["riccati"](bad, point["x"], point["u"], point["p"])[0] == 1, k
    off = compile_c_module(tmp_path, "ric", [fn], tmp_path / "off",
                           extra_flags=("-O2", "-DMODELGEN_NO_STATUS_CHECK"))  # fmt: skip
    status, (same,) = off["riccati"](packed, point["x"], point["u"], point["p"])
    assert status == 0 and np.array_equal(same, got)


@pytest.mark.parametrize("n", [4, 7, 8])
@pytest.mark.parametrize("forward", [False, True])
def test_riccati_function_dense_system_c_and_numpy_equal_the_dense_formula(tmp_path, forward, n):
    """A dense A(x) with a symbolic diagonal shift, R(x) with a zero row, a Q with a symbolic
    off-diagonal entry: the generated C and numpy equal P R P - P A - A^T P - Q (or its
    negation) evaluated densely in numpy. n = 4 is the straight-line program; n = 7 and 8 (odd
    and even packed rows) the benchmarks' loop-shaped kernel (the library's straight-line
    program is the n = 8 case of the 4-DOF test above), compiled with gcc and clang, double and
    float."""

    xs = sp.symbols("x0:3", real=True)
    alpha = sp.Symbol("alpha", real=True)
    x = Argument.vector("x", xs)
    q = Argument.vector("q", (alpha,))
    A = sp.Matrix(n, n, lambda i, j: sp.sin(xs[(i + j) % 3]) * (i + 1) - j * xs[i % 3])
    A = A + alpha / 2 * sp.eye(n)
    B = sp.Matrix(n, 2, lambda i, j: 0 if i == 0 else
                  [xs[0], 1, sp.cos(xs[1]), xs[2], 1, xs[0] * xs[1]][(2 * i + j) % 6])  # fmt: skip
    R = B * B.T + sp.diag(*range(n))
    Q = sp.diag(*range(1, n + 1)) / 10
    Q[0, 1] = Q[1, 0] = alpha / 7
    fn, kernel_min_n = _with_loops(riccati_function("ric", A, R, Q, (x, q), forward=forward),
                                   A, R, Q, (x, q), forward)  # fmt: skip
    assert (fn.c_kernel is not None) == (n >= kernel_min_n)
    fn.check_numerically()
    mod = load_numpy_module(write_module("ricd", [fn], tmp_path)["ricd.py"])
    rng = np.random.default_rng(7)
    points = []
    for _ in range(3):
        xv, av = rng.uniform(-1, 1, 3), rng.uniform(0, 1, 1)
        Pm = rng.normal(size=(n, n))
        Pm = Pm @ Pm.T
        packed = [Pm[i, j] for i in range(n) for j in range(i, n)]
        subs = {**dict(zip(xs, xv, strict=True)), alpha: av[0]}
        An = np.array(A.xreplace(subs).evalf(), dtype=float)
        Rn = np.array(R.xreplace(subs).evalf(), dtype=float)
        Qn = np.array(Q.xreplace(subs).evalf(), dtype=float)
        dense = Pm @ Rn @ Pm - Pm @ An - An.T @ Pm - Qn
        want = np.array([dense[i, j] for i in range(n) for j in range(i, n)])
        points.append((packed, xv, av, -want if forward else want))
    for packed, xv, av, want in points:
        tol = 1e-12 * np.abs(want).max()
        np.testing.assert_allclose(mod.ric(packed, xv, av), want, rtol=1e-12, atol=tol)
    for compiler in ("gcc", "clang"):
        require_compiler(compiler)
        for precision, rtol in (("double", 1e-12), ("float", 1e-5)):
            src = tmp_path / f"{compiler}_{precision}"
            write_module("ricd", [fn], src, precision=precision, backends=("c",))
            lib = compile_c_module(src, "ricd", [fn], src, compiler=compiler,
                                   precision=precision)  # fmt: skip
            for packed, xv, av, want in points:
                status, (got,) = lib["ric"](packed, xv, av)
                assert status == 0
                np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.abs(want).max(),
                                           err_msg=f"{compiler} {precision}")  # fmt: skip


@pytest.mark.parametrize("model", [m for m in MODELS if m != "fossen_6dof"] + ["fossen_6dof"])
def test_casadi_export_matches_numpy(model, functions, numpy_modules):
    mod = numpy_modules(model)
    point = random_inputs(model, random.Random(2))
    for name, fn in functions[model].items():
        cfun = to_casadi(fn)
        args = [np.array(point[arg.name]) for arg in fn.inputs]
        got = np.array(cfun(*args)).reshape(-1)
        np.testing.assert_allclose(got, getattr(mod, name)(**point).reshape(-1), rtol=1e-12,
                                   atol=1e-13)  # fmt: skip


def test_a_definition_holding_its_own_negation_is_not_rewritten_into_a_cycle():
    """t = -1/a contains 1/a, the negation it is looked up by: t must not become -(-t)."""
    from modelgen.codegen.program import _reuse_negations

    a, b, t = sp.symbols("a b t", real=True)
    defs = {t: -1 / a}
    (out,) = _reuse_negations([t + b / a], defs)
    assert defs == {t: -1 / a} and out == t - b * t


def test_shared_factors_are_pulled_out_of_sums():
    """a*b + a*c + d is a*(b + c) + d (cse only matches whole subtrees), the most shared factor
    first; the program keeps the factored form only when it has fewer operations."""
    from modelgen.codegen.program import _factor_out_common

    d, e = sp.symbols("d e", real=True)
    assert _factor_out_common(a * b + a * c + d, {}) == a * (b + c) + d
    assert _factor_out_common(a * b * c + a * b * d + a * e, {}) == a * (b * (c + d) + e)
    assert _factor_out_common(a**2 * b + a * c, {}) == a * (a * b + c)
    assert _factor_out_common(a * b + c * d, {}) == a * b + c * d  # nothing shared
    assert build_program(_fn(a * b + a * c)).op_count.total == 2
    # the new inner sums go through cse again: (b + c) is computed once
    prog = build_program(_fn(sp.sin(a * b + a * c) + sp.cos(b * c + c**2)))
    assert prog.op_count.add == 2 and prog.op_count.mul == 2


def test_a_tangent_beside_its_sine_and_cosine_is_their_quotient(tmp_path):
    """tan(a) next to sin(a) and cos(a) (one fused sincos call) costs a division, not a call of
    its own; a tangent without both companions stays a call (making it one would add a call)."""
    both = _fn(sp.tan(a) * b + sp.sin(a) + sp.cos(a) * c)
    src = generate_c("m", [build_program(both)])["m.c"]
    assert "tan(" not in src and src.count("sin(") == 1 and src.count("cos(") == 1
    alone = _fn(sp.tan(a) * b + sp.sin(a))
    assert "tan(" in generate_c("m", [build_program(alone)])["m.c"]
    write_module("m", [both], tmp_path, backends=("numpy",))
    mod = load_numpy_module(tmp_path / "m.py")
    v = np.array([0.7, -1.3, 2.1])
    expected = np.tan(v[0]) * v[1] + np.sin(v[0]) + np.cos(v[0]) * v[2]
    assert np.isclose(mod.f(v)[0], expected, rtol=1e-14)


@pytest.mark.parametrize("expr", [a * b + a * c, a * (b + c) ** 2 - a * b, sp.sin(a) * b + c])
def test_build_program_keeps_the_fewest_operations_of_the_rewrites(expr):
    """The rewrite search compiles the unrewritten function and every distinct rewrite and
    keeps the first with the fewest operations: skipping rewrites that changed nothing never
    changes which program that is."""
    from modelgen.codegen.program import RESERVED, _build_program, _rewrites

    fn = _fn(expr)
    progs = [_build_program(f, RESERVED) for f in [fn, *_rewrites(fn)]]
    best = min(progs, key=lambda p: p.op_count.total)  # min keeps the first of equals
    prog = build_program(fn)
    assert (prog.assignments, prog.stores) == (best.assignments, best.stores)


def test_an_unused_intermediate_negating_a_used_call_keeps_every_definition():
    """A function's intermediates need not all be used (a Jacobian's, reused by a floor that
    sums its calls): one that is only the negation of a call the outputs use (``d = -sin(a)``,
    which cse writes ``-t`` for ``t = sin(a)``) is an alias; the call must not be rewritten as
    ``-d`` once ``d`` is inlined away (the bench's libm floor of fossen_6dof_rhs_jac_x did)."""
    d = sp.Symbol("_mgtestd0", real=True)
    fn = SymbolicFunction(
        "f",
        (Argument.vector("v", (a, b, c)),),
        (Output("out", sp.Matrix([sp.sin(a) + sp.cos(b) * c])),),
        intermediates=((d, -sp.sin(a)),),
    )
    prog = build_program(fn)
    values: dict = {}
    for step in prog.assignments:  # each defined before use, from the inputs alone
        assert step.expr.free_symbols <= {a, b, c} | set(values)
        values[step.symbol] = step.expr.xreplace(values)
    (store,) = prog.stores
    assert sp.simplify(store.expr.xreplace(values) - fn.outputs[0].flat[0]) == 0
