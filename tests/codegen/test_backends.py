"""Generated C (gcc and clang, double and float) and numpy agree with the symbolic functions."""

from __future__ import annotations

import random
import re

import mpmath
import numpy as np
import pytest
import sympy as sp

from modelgen.codegen.compile import compile_c_module
from modelgen.model.catalog import get_model
from tests.codegen.conftest import (
    COMPILERS,
    MODELS,
    assert_close,
    random_inputs,
    require_compiler,
)

POINTS = 4


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("compiler", COMPILERS)
@pytest.mark.parametrize("model", MODELS)
def test_c_matches_symbolic_reference(model, compiler, precision, c_modules, functions):
    """Every generated C function, compiled with -Werror (and -Wdouble-promotion -Wconversion
    for float), matches the mpmath evaluation of its symbolic definition: 1e-12 normwise relative
    in double, 1e-5 in float, and reports success."""
    lib = c_modules(model, compiler, precision)
    rtol = 1e-12 if precision == "double" else 1e-5
    dtype = np.float64 if precision == "double" else np.float32
    rng = random.Random(f"{model}-{compiler}-{precision}")  # the same points in every run
    for _ in range(POINTS):
        point = random_inputs(model, rng)
        # the reference sees exactly the (rounded) inputs the C code sees
        point = {k: [float(dtype(v)) for v in vals] for k, vals in point.items()}
        for name, fn in functions[model].items():
            status, (got,) = lib[name](**point)
            (ref,) = fn.evaluate(point).values()
            assert status == 0, f"{model}_{name} reported a singularity"
            assert_close(got, ref, rtol, f"{compiler} {precision} {model}_{name}")


@pytest.mark.parametrize("model", MODELS)
def test_numpy_matches_reference_and_broadcasts(model, numpy_modules, functions):
    """The numpy module matches the reference at 1e-12, over a batch equals point-by-point
    evaluation, and broadcasts one parameter vector over a batch of states."""
    mod = numpy_modules(model)
    rng = random.Random(7)
    points = [random_inputs(model, rng) for _ in range(POINTS)]
    for name, fn in functions[model].items():
        f = getattr(mod, name)
        for point in points:
            got = f(**point)
            (ref,) = fn.evaluate(point).values()
            assert_close(got, ref, 1e-12, f"numpy {model}.{name}")
        batch = {k: np.array([p[k] for p in points]) for k in points[0]}
        if "p" in batch:
            batch["p"] = batch["p"][0]  # shared parameters, shape (n_p,)
            singles = [f(**{**p, "p": points[0]["p"]}) for p in points]
        else:
            singles = [f(**p) for p in points]
        stacked = f(**batch)
        assert stacked.shape == (POINTS, *singles[0].shape)
        np.testing.assert_array_equal(stacked, np.stack(singles))
        grid = {k: v.reshape(2, 2, -1) if k != "p" else v for k, v in batch.items()}
        gridded = f(**grid)
        assert gridded.shape == (2, 2, *singles[0].shape)
        np.testing.assert_array_equal(gridded.reshape(stacked.shape), stacked)
        # the values do not depend on the memory layout of the inputs
        views = {k: np.asfortranarray(v) if v.ndim > 1 else v for k, v in batch.items()}
        np.testing.assert_array_equal(f(**views), stacked)
        flipped = {k: v[::-1] if v.ndim > 1 else v for k, v in batch.items()}
        np.testing.assert_array_equal(f(**flipped)[::-1], stacked)


def test_numpy_rejects_wrong_shapes(numpy_modules):
    mod = numpy_modules("auv_body_3dof")
    with pytest.raises(ValueError, match="x must have shape"):
        mod.rhs(np.zeros(4), np.zeros(2), np.zeros(1))


@pytest.mark.parametrize("model", MODELS)
def test_state_jacobian_matches_complex_step(model, functions):
    """rhs_jac_x, differentiated on the CSE DAG, equals the complex-step derivative of the rhs
    reference (exact to rounding at 40 digits), for every catalog model including fossen_6dof."""
    rhs, jac = functions[model]["rhs"], functions[model]["rhs_jac_x"]
    n = get_model(model).n_states
    point = random_inputs(model, random.Random(11))
    (J,) = jac.evaluate(point).values()
    h = mpmath.mpf("1e-30")
    for j in range(n):
        x = [mpmath.mpc(v) for v in point["x"]]
        x[j] += mpmath.mpc(0, h)
        (col,) = rhs.evaluate({**point, "x": x}).values()
        with mpmath.workdps(40):
            for i in range(n):
                cs = mpmath.im(col[i]) / h
                assert abs(J[i * n + j] - cs) <= mpmath.mpf("1e-25") * (1 + abs(cs)), (model, i, j)


@pytest.mark.parametrize("model", [m for m in MODELS if m != "fossen_6dof"])
def test_jacobians_equal_sympy_jacobians(model, functions):
    """On the smaller models the generated Jacobians equal sympy's Matrix.jacobian (evaluated by
    sympy at 40 digits) at a random point."""
    m = get_model(model)
    rng = random.Random(3)
    point = random_inputs(model, rng)
    subs = {}
    for arg in functions[model]["rhs"].inputs:
        subs.update({s: sp.Float(v, 50) for s, v in zip(arg.flat, point[arg.name], strict=True)})
    cases = [("rhs_jac_x", m.rhs.jacobian(m.x))]
    if m.inputs:
        cases.append(("rhs_jac_u", m.rhs.jacobian(m.u)))
    for name, J in cases:
        (got,) = functions[model][name].evaluate(point).values()
        want = [J[i, j].xreplace(subs).evalf(40) for i in range(J.rows) for j in range(J.cols)]
        with mpmath.workdps(40):
            for g, w in zip(got, want, strict=True):
                assert abs(g - mpmath.mpf(str(w))) < 1e-30, (model, name)


def test_fossen_jacobian_exploits_parameter_only_subexpressions(builds):
    """fossen_6dof's Jacobian stays within a few thousand operations (the mass-matrix inverse is
    computed once from parameters, not differentiated), and the cost is in the code."""
    import json

    manifest = json.loads((builds["double"] / "manifest.json").read_text())
    ops = manifest["models"]["fossen_6dof"]["functions"]
    assert ops["rhs_jac_x"]["ops"]["total"] < 2 * ops["rhs"]["ops"]["total"]
    source = (builds["double"] / "fossen_6dof" / "fossen_6dof.c").read_text()
    assert f"{ops['rhs_jac_x']['ops']['total']} operations after CSE" in source


@pytest.mark.parametrize("model", MODELS)
def test_c_text_contract(model, builds, functions):
    """Headers: extern "C" guards, one real typedef, const inputs and restrict outputs, every
    argument documented; sources: no heap, no statics, no pow() of integers, structural zeros
    written as constants; float sources use only the f-suffixed math functions."""
    header = (builds["double"] / model / f"{model}.h").read_text()
    source = (builds["double"] / model / f"{model}.c").read_text()
    fsource = (builds["float"] / model / f"{model}.c").read_text()
    assert 'extern "C" {' in header and f"typedef double {model}_real;" in header
    assert f"typedef float {model}_real;" in (builds["float"] / model / f"{model}.h").read_text()
    has_p = any(a.name == "p" for fn in functions[model].values() for a in fn.inputs)
    # the real type, and the prepared-parameter struct of a model with parameters
    assert len(re.findall(r"^typedef ", header, re.M)) == 1 + has_p
    assert ("} " + f"{model}_params_t;" in header) == has_p
    for name, fn in functions[model].items():
        decl = re.search(rf"int {model}_{name}\((.*?)\);", header, re.S)
        assert decl, f"{model}_{name} not declared"
        params = [p.strip() for p in decl.group(1).split(",")]
        names = ["prm" if a.name == "p" else a.name for a in fn.inputs]
        assert [p.split()[-1] for p in params] == names + ["xdot" if
               name == "rhs" else "y" if name == "output" else "jac"]  # fmt: skip
        for p, nm in zip(params[:-1], names, strict=True):
            kind = f"{model}_params_t" if nm == "prm" else f"{model}_real"
            assert p.startswith(f"const {kind} *MODELGEN_RESTRICT"), p
        assert params[-1].startswith(f"{model}_real *MODELGEN_RESTRICT")
        for a in fn.inputs:
            if a.name != "p":
                assert f" * {a.name}: vector of {a.size}" in header
    if has_p:
        assert f" * prm: the prepared parameters, filled by {model}_prepare" in header
        assert f" * p: the parameter vector as given, {fn.input('p').size} values:" in header
        decl = re.search(rf"int {model}_prepare\((.*?)\);", header, re.S).group(1)
        assert [p.split()[-1] for p in decl.split(",")] == ["p", "prm"]
    for banned in ("malloc", "static ", "pow(", "powf("):
        assert banned not in source and banned not in fsource
    for fn_name in ("sin", "cos", "sqrt", "fabs", "tan"):
        assert not re.search(rf"\b{fn_name}\(", fsource), fn_name
    code = fsource.split("#include <math.h>")[1]
    assert re.search(r"\b\d+\.\d+f\b", code)  # literals are float literals ...
    assert not re.search(r"\b\d+(?:\.\d+(?:e[-+]?\d+)?|e[-+]?\d+)(?![\w.])", code)  # ... all


def test_structural_zeros_are_written_as_constants(builds):
    source = (builds["double"] / "auv_earth_4dof" / "auv_earth_4dof.c").read_text()
    body = source.split("int auv_earth_4dof_rhs_jac_x(")[1].split("return 0;")[0]
    assert "jac[0] = 0.0;" in body and "jac[4] = 1.0;" in body
    assert len(re.findall(r"^    jac\[\d+\] = ", body, re.M)) == 64  # fully written


def test_generated_files_carry_no_versions_or_timestamps(builds):
    from modelgen import __version__

    for path in builds["double"].rglob("*"):
        if path.is_file() and path.name != "manifest.json":
            text = path.read_text()
            assert __version__ not in text, path
            assert not re.search(r"20\d\d-\d\d-\d\d|\d\d:\d\d:\d\d", text), path
            banner_free = path.suffix in (".cmake", ".mk") or path.name == ".modelgen-output"
            assert "Input hash:" in text or banner_free, path


@pytest.mark.parametrize("compiler", COMPILERS)
def test_status_reports_nonfinite_entries_unless_compiled_out(builds, functions, compiler,
                                                              tmp_path):  # fmt: skip
    """A singular parameter set (a zero mass difference) makes prepare return 1 (the ctypes
    wrapper prepares p before the call); a function whose only divisions were by parameters
    still checks its outputs, so a NaN state gives status 1 there (it gave a silent 0 until the
    fuzz harness found it); -DMODELGEN_NO_STATUS_CHECK compiles the checks out, warning-free
    under the strict flags."""
    require_compiler(compiler)
    model = "auv_lateral_2dof"  # divides by the masses m - X_udot and m - Z_wdot
    fns = list(functions[model].values())
    checked = compile_c_module(builds["double"] / model, model, fns, tmp_path / "on",
                               compiler=compiler)  # fmt: skip
    unchecked = compile_c_module(builds["double"] / model, model, fns, tmp_path / "off",
                                 compiler=compiler,
                                 extra_flags=("-O2", "-DMODELGEN_NO_STATUS_CHECK"))  # fmt: skip
    point = random_inputs(model, random.Random(3))
    singular = {**point, "p": [1.0] * len(point["p"])}  # every mass difference is zero
    with_nan = {**point, "x": [float("nan")] * len(point["x"])}
    for name in ("rhs", "rhs_jac_x", "rhs_jac_u"):
        assert checked[name](**point)[0] == 0
        assert checked[name](**singular)[0] == 1, name
        # only p divides, yet the outputs are checked: 1 unless they do not read x
        status, (got,) = checked[name](**with_nan)
        assert status == (0 if np.all(np.isfinite(got)) else 1), name
        status, (got,) = unchecked[name](**singular)
        assert status == 0 and not np.all(np.isfinite(got)), name
    assert checked["rhs"](**with_nan)[0] == 1


@pytest.mark.parametrize("model", MODELS)
def test_a_function_that_does_not_divide_reports_a_nan_input_and_an_overflow(
    model, builds, functions, tmp_path
):
    """Status 0 means finite outputs in every function, not only in those that divide: a NaN
    state gives 1, and so do finite states whose products overflow (found by the fuzz
    harness: auv_earth_4dof_output returned 0 with y = NaN, auv_earth_4dof_full_rhs 0 with
    xdot = inf)."""
    require_compiler("gcc")
    fns = list(functions[model].values())
    lib = compile_c_module(builds["double"] / model, model, fns, tmp_path, compiler="gcc")
    point = random_inputs(model, random.Random(5))
    huge = {**point, "x": [1e200] * len(point["x"])}
    for name in functions[model]:
        assert lib[name](**point)[0] == 0, name
        nan = {**point, "x": [float("nan")] + point["x"][1:]}
        status, outs = lib[name](**nan)
        assert status == 1 or all(np.all(np.isfinite(o)) for o in outs), name
        status, outs = lib[name](**huge)
        assert status == 1 or all(np.all(np.isfinite(o)) for o in outs), name
    status, (y,) = lib["output"](**{**point, "x": [float("nan")] * len(point["x"])})
    assert status == 1 and not np.all(np.isfinite(y))
