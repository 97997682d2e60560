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
