"""Prepared parameters: the parameter-only work moves into <model>_prepare, exactly."""

from __future__ import annotations

import os
import random
import re
import subprocess
import sys

import mpmath
import numpy as np
import pytest
import sympy as sp

from modelgen.codegen import Argument, Layout, Output, SymbolicFunction
from modelgen.codegen.prepared import prepare_functions
from modelgen.codegen.program import build_program
from modelgen.codegen.standard import model_functions
from modelgen.model.catalog import get_model
from tests.codegen.conftest import random_inputs


def _toy() -> tuple[SymbolicFunction, tuple[sp.Symbol, ...]]:
    x, y = sp.symbols("x y", real=True)
    m, c, g = sp.symbols("m c g", real=True)
    xs = Argument.vector("x", (x, y))
    ps = Argument.vector("p", (m, c, g))
    exprs = sp.Matrix([2 * m * x * y / (m - c) + g * sp.sin(x) + m + c, x / (m - c) - g])
    fn = SymbolicFunction("f", (xs, ps), (Output("y", exprs, Layout.VECTOR),))
    return fn, (m, c, g)


def test_parameter_only_subexpressions_become_entries():
    """Products and sums are split into their parameter-only part (one entry, the numeric
    coefficient included) and the rest; the rewritten function reads no division."""
    fn, (m, c, g) = _toy()
    prepared, (new,) = prepare_functions([fn])
    values = {e for _, e in prepared.entries}
    assert 2 * m / (m - c) in values and 1 / (m - c) in values and m + c in values
    assert not build_program(new).has_division
    assert build_program(prepared.prepare).has_division
    assert prepared.singularities() == ["-c + m = 0"]
    assert [a.name for a in new.inputs] == ["x", "prm"]


def test_rewritten_function_equals_the_original():
    """Evaluated at random points with the entries computed from p, the rewritten function
    gives the original's values (mpmath, 30 digits)."""
    fn, _ = _toy()
    prepared, (new,) = prepare_functions([fn])
    rng = random.Random(5)
    for _ in range(5):
        x = [rng.uniform(-2, 2) for _ in range(2)]
        p = [rng.uniform(2, 3), rng.uniform(-1, 0), rng.uniform(-1, 1)]
        (ref,) = fn.evaluate({"x": x, "p": p}, dps=30).values()
        (k,) = prepared.prepare.evaluate({"p": p}, dps=30).values()
        (got,) = new.evaluate({"x": x, "prm": list(p) + list(k)}, dps=30).values()
        for a, b in zip(ref, got, strict=True):
            assert abs(mpmath.mpf(a) - mpmath.mpf(b)) < mpmath.mpf(10) ** -25


def test_model_without_parameters_is_not_prepared(functions):
    assert prepare_functions(list(functions["auv_body_3dof"].values())) is None


def test_generated_prepare_names_its_singularities(builds):
    """The header documents the struct and the singular sets; rhs reads the struct and no
    longer divides (its only divisions were by parameters), yet keeps the status check of its
    outputs (a NaN or overflowing state); prepare checks."""
    model = "auv_lateral_2dof"
    header = (builds["double"] / model / f"{model}.h").read_text()
    source = (builds["double"] / model / f"{model}.c").read_text()
    assert "-X_udot + m = 0" in header and "-Z_wdot + m = 0" in header
    rhs = source.split(f"int {model}_rhs(")[1].split("return 0;")[0]
    assert "prm->k[" in rhs and "isfinite(check_sum_)" in rhs
    assert "/" not in rhs.split("*/", 1)[1].split("/* status check")[0]
    prepare = source.split(f"int {model}_prepare(")[1].split("return 0;")[0]
    assert "isfinite" in prepare
    assert re.search(r"prm->p\[0\] = p\[0\];", prepare)


def test_prepare_reports_one_singular_mass_only(c_modules, functions):
    """m = X_udot alone (the other effective masses fine) is reported by every function."""
    lib = c_modules("auv_lateral_2dof", "gcc", "double")
    fn = functions["auv_lateral_2dof"]["rhs"]
    point = random_inputs("auv_lateral_2dof", random.Random(1))
    names = [s.name for s in fn.input("p").flat]
    p = list(point["p"])
    p[names.index("X_udot")] = p[names.index("m")]
    assert lib["rhs"](**point)[0] == 0
    assert lib["rhs"](**{**point, "p": p})[0] == 1


def _cli(tmp_path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MODELGEN_CACHE_DIR": str(tmp_path / "cache")}
    return subprocess.run(
        [sys.executable, "-m", "modelgen", *args], capture_output=True, text=True, env=env
    )


def test_baked_build_equals_the_prepared_build_with_the_set(tmp_path, c_modules, functions):
    """`build --bake-params thesis-5.7` writes auv_lateral_2dof_thesis_5_7/ (no parameter
    argument, no struct) whose C gives what the runtime-parameter build gives with the set."""
    from modelgen.codegen.build import bake_parameters
    from modelgen.codegen.compile import compile_c_module
    from modelgen.model.params import parameters_for

    out = tmp_path / "gen"
    proc = _cli(tmp_path, "build", "--out", str(out), "--model", "auv_lateral_2dof",
                "--bake-params", "thesis-5.7")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    name = "auv_lateral_2dof_thesis_5_7"
    header = (out / name / f"{name}.h").read_text()
    assert "params_t" not in header and "prm" not in header
    model = get_model("auv_lateral_2dof")
    with pytest.warns(UserWarning):  # the thesis set as printed
        values = parameters_for(model, "thesis-5.7")
        baked = bake_parameters(model, "thesis-5.7")
    fns = model_functions(baked, ("rhs", "rhs_jac_x", "rhs_jac_u"))
    lib = compile_c_module(out / name, name, fns, tmp_path / "so")
    runtime = c_modules("auv_lateral_2dof", "gcc", "double")
    point = random_inputs("auv_lateral_2dof", random.Random(2))
    point["p"] = [values[s.name] for s in model.parameters]
    for fn in fns:
        args = {k: v for k, v in point.items() if k != "p"}
        status, (got,) = lib[fn.name](**args)
        status_rt, (want,) = runtime[fn.name](**point)
        assert status == status_rt == 0
        assert np.allclose(got, want, rtol=1e-13, atol=1e-15), fn.name


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (("--model", "auv_lateral_2dof", "--bake-params", "nope"), 1, "unknown parameter set"),
        (("--model", "auv_body_3dof", "--bake-params", "thesis-5.7"), 1, "no parameters to bake"),
        (("--model", "fossen_6dof", "--bake-params", "thesis-5.7"), 1, "gives no value for"),
        (("--bake-params", "thesis-5.7"), 2, "--bake-params needs --model"),
    ],
)
def test_bake_params_bad_input(tmp_path, args, code, message):
    proc = _cli(tmp_path, "build", "--out", str(tmp_path / "gen"), *args)
    errors = [line for line in proc.stderr.splitlines() if "error" in line.lower()]
    assert proc.returncode == code and len(errors) == 1 and message in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "gen").exists()


def test_bake_params_unphysical_user_set_needs_the_flag(tmp_path):
    bad = tmp_path / "bad.toml"
    values = "\n".join(f"{s.name} = 1.0" for s in get_model("auv_lateral_2dof").parameters)
    bad.write_text(f'name = "bad"\n[parameters]\n{values}\n')  # m = X_udot: singular
    base = ("build", "--out", str(tmp_path / "gen"), "--model", "auv_lateral_2dof")
    refused = _cli(tmp_path, *base, "--bake-params", str(bad))
    assert refused.returncode == 1 and "--allow-unphysical" in refused.stderr, refused.stderr


def test_a_subset_of_functions_reads_the_modules_own_struct(builds, functions, tmp_path):
    """Loading only rhs (as the verifier's plant does) still sizes the struct as the module
    declares it (N_PARAMETERS + N_PREPARED from the header, not from the subset's entries)."""
    from modelgen.codegen.compile import compile_c_module

    model = "auv_earth_4dof"
    every = list(functions[model].values())
    prepared, _ = prepare_functions(every)
    only = [functions[model]["rhs"]]
    assert prepare_functions(only)[0].n_entries < prepared.n_entries  # the trap
    lib = compile_c_module(builds["double"] / model, model, only, tmp_path)
    point = random_inputs(model, random.Random(4))
    status, struct = lib.prepare(np.asarray(point["p"], dtype=float))
    assert status == 0 and struct.size == prepared.n_parameters + prepared.n_entries
    (ref,) = only[0].evaluate(point, dps=30).values()
    status, (got,) = lib["rhs"](**point)
    assert status == 0 and np.allclose(got, np.array(ref, dtype=float), rtol=1e-12, atol=1e-14)


# -- collect: each monomial's parameter-only coefficients summed into one entry ----------------
def _coriolis() -> tuple[SymbolicFunction, dict[str, sp.Symbol]]:
    """A yaw moment shaped as Fossen's C(nu) nu gives it: the p q coefficient Ix - Iy sits in
    two different products, and m zg p u cancels exactly across two others."""
    names = "p q r s u Ix Iy m zg"
    S = dict(zip(names.split(), sp.symbols(names, real=True), strict=True))
    p, q, r, s, u, Ix, Iy, m, zg = S.values()
    e = -p * (Iy * q + m * zg * u + r) - q * (-Ix * p + s) - u * (-m * zg * p) + sp.sin(r) * Ix
    xs = Argument.vector("x", (p, q, r, s, u))
    ps = Argument.vector("p", (Ix, Iy, m, zg))
    return SymbolicFunction("f", (xs, ps), (Output("y", sp.Matrix([e]), Layout.VECTOR),)), S


def test_collect_sums_the_coefficients_of_each_monomial_into_one_entry():
    fn, S = _coriolis()
    prepared, (new,) = prepare_functions([fn], collect=True)
    entries = dict(prepared.entries)
    (y,) = new.outputs[0].exprs
    (term,) = [t for t in sp.Add.make_args(y) if t.has(S["p"]) and t.has(S["q"])]
    assert entries[term / (S["p"] * S["q"])] == S["Ix"] - S["Iy"]  # one entry, in prepare
    assert not any(t.has(S["u"]) for t in sp.Add.make_args(y))  # m zg p u - m zg p u = 0
    assert y.has(sp.sin(S["r"]))
    # without collect the two halves of Ix - Iy stay in their products
    _, (plain,) = prepare_functions([fn])
    assert plain.outputs[0].exprs[0].has(S["u"])


def _assert_equal(fn, new, prepared, points: int = 5, seed: int = 3) -> None:
    rng = random.Random(seed)
    for _ in range(points):
        values = {a.name: [rng.uniform(0.5, 2) for _ in range(a.size)] for a in fn.inputs}
        (k,) = prepared.prepare.evaluate({"p": values["p"]}, dps=30).values()
        ref = fn.evaluate(values, dps=30)
        got = new.evaluate({**values, "prm": [*values["p"], *k[: prepared.n_entries]]}, dps=30)
        for name in ref:
            for a, b in zip(ref[name], got[name], strict=True):
                assert abs(mpmath.mpf(a) - mpmath.mpf(b)) < mpmath.mpf(10) ** -24


@pytest.mark.parametrize("make", [_toy, _coriolis])
def test_collected_functions_equal_the_original(make):
    fn = make()[0]
    prepared, (new,) = prepare_functions([fn], collect=True)
    _assert_equal(fn, new, prepared)


def test_a_product_with_too_many_monomials_stays_a_product(monkeypatch):
    from modelgen.codegen import prepared as module

    x, y, a, b = sp.symbols("x y a b", real=True)
    e = (x + y + a) * (x - y + b) * (x + 2 * y)
    fn = SymbolicFunction("f", (Argument.vector("x", (x, y)), Argument.vector("p", (a, b))),
                          (Output("y", sp.Matrix([e]), Layout.VECTOR),))  # fmt: skip
    monkeypatch.setattr(module, "MAX_MONOMIALS", 4)
    prepared, (new,) = prepare_functions([fn], collect=True)
    assert isinstance(new.outputs[0].exprs[0], sp.Mul)  # not expanded
    _assert_equal(fn, new, prepared)
    monkeypatch.setattr(module, "MAX_MONOMIALS", 512)
    prepared, (new,) = prepare_functions([fn], collect=True)
    assert isinstance(new.outputs[0].exprs[0], sp.Add)
    _assert_equal(fn, new, prepared)


def test_combined_model_functions_equal_the_standard_ones():
    """auv_earth_4dof's functions with combined coefficients (the Jacobians differentiated from
    the collected rhs) give the standard functions' values, at its own parameter values."""
    from modelgen.codegen.render import _combined
    from modelgen.model.params import parameters_for

    model = get_model("auv_earth_4dof")
    functions = model_functions(model)
    prepared, new = _combined(functions)
    p = [float(v) for v in parameters_for(model, None, allow_unphysical=True).values()]
    (k,) = prepared.prepare.evaluate({"p": p}, dps=30).values()
    rng = random.Random(11)
    for fn, got_fn in zip(functions, new, strict=True):
        assert got_fn.name == fn.name and [a.name for a in got_fn.inputs][-1] == "prm"
        for _ in range(3):
            values = {a.name: [rng.uniform(-1, 1) for _ in range(a.size)]
                      for a in fn.inputs if a.name != "p"}  # fmt: skip
            (ref,) = fn.evaluate({**values, "p": p}, dps=30).values()
            (got,) = got_fn.evaluate({**values, "prm": p + list(k)}, dps=30).values()
            for a, b in zip(ref, got, strict=True):
                assert abs(mpmath.mpf(a) - mpmath.mpf(b)) < mpmath.mpf(10) ** -20


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_a_float_prepare_in_double_keeps_a_cancelling_combination(tmp_path, compiler):
    """(a^2 - b^2 - c) x with a = 2^24, b = 2^24 - 1, c = 2^25 is -x: in float b^2 rounds by 1
    whatever the order, so a float prepare loses the -1; computed in double it is exact. The
    generated C passes the strict float flags (-Wdouble-promotion -Wconversion)."""
    from modelgen.codegen.backends.c import CConfig
    from modelgen.codegen.compile import compile_c_module
    from modelgen.codegen.render import render_model
    from modelgen.model.spec import load_spec
    from tests.codegen.conftest import require_compiler

    require_compiler(compiler)
    spec = tmp_path / "wide.toml"
    spec.write_text(
        'name = "wide"\nstates = ["x"]\n[parameters]\na = 16777216.0\n'
        'b = 16777215.0\nc = 33554432.0\n[equations]\nx = "(a**2 - b**2 - c)*x"\n'
    )
    model = load_spec(spec)
    functions = model_functions(model, ("rhs",))
    p = np.array([16777216.0, 16777215.0, 33554432.0], dtype=np.float32)
    got = {}
    for combine in (False, True):
        out = render_model(model, CConfig(precision="float", combine_coefficients=combine))
        folder = tmp_path / f"c{int(combine)}"
        folder.mkdir()
        for rel in ("wide/wide.c", "wide/wide.h"):
            (folder / rel.split("/")[1]).write_text(out.files[rel])
        lib = compile_c_module(folder, "wide", functions, folder / "so", compiler=compiler,
                               precision="float")  # fmt: skip
        status, struct = lib.prepare(p)
        got[combine] = (status, struct[3], lib["rhs"](np.ones(1), p)[1][0][0])
    assert got[True] == (0, -1.0, -1.0)
    assert got[False][1] != -1.0  # the float prepare's answer (0 or -2^25, by its order)
