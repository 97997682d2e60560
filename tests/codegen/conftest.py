"""Shared fixtures for the code generation tests: one fresh build per precision per session."""

from __future__ import annotations

import random
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from modelgen.codegen.backends.numpy import load_numpy_module
from modelgen.codegen.build import BuildOptions, run_build
from modelgen.codegen.compile import compile_c_module
from modelgen.codegen.standard import model_functions
from modelgen.model.catalog import get_model, model_names

MODELS = model_names()
COMPILERS = ("gcc", "clang")


def require_compiler(name: str) -> None:
    if shutil.which(name) is None:
        pytest.skip(f"{name} is not installed (.ci/run installs Debian's clang package)")


@pytest.fixture(scope="session")
def builds(tmp_path_factory) -> dict[str, Path]:
    """The whole catalog generated from scratch (no cache), once per precision."""
    root = tmp_path_factory.mktemp("builds")
    out = {}
    for precision in ("double", "float"):
        run_build(BuildOptions(out_dir=root / precision, precision=precision, use_cache=False))
        out[precision] = root / precision
    return out


@pytest.fixture(scope="session")
def functions() -> dict[str, dict]:
    """Each catalog model's standard SymbolicFunctions by name."""
    return {m: {f.name: f for f in model_functions(get_model(m), _names(m))} for m in MODELS}


def _names(model: str) -> tuple[str, ...]:
    names = ("rhs", "rhs_jac_x", "rhs_jac_u", "output")
    return names if get_model(model).inputs else tuple(n for n in names if n != "rhs_jac_u")


@pytest.fixture(scope="session")
def c_modules(builds, functions, tmp_path_factory):
    """A loader of compiled modules, compiled once per (model, compiler, precision)."""
    cache: dict = {}
    work = tmp_path_factory.mktemp("so")

    def load(model: str, compiler: str, precision: str):
        key = (model, compiler, precision)
        if key not in cache:
            require_compiler(compiler)
            cache[key] = compile_c_module(
                builds[precision] / model, model, list(functions[model].values()), work,
                compiler=compiler, precision=precision,
            )  # fmt: skip
        return cache[key]

    return load


@pytest.fixture(scope="session")
def numpy_modules(builds):
    cache: dict = {}

    def load(model: str):
        if model not in cache:
            cache[model] = load_numpy_module(builds["double"] / model / f"{model}.py")
        return cache[model]

    return load


def parameter_values(names, rng: random.Random) -> list[float]:
    """Plausible vehicle parameters by SNAME name: positive masses and inertias dominating small
    products of inertia and centre offsets, negative added-mass and damping derivatives."""
    values = []
    for n in names:
        if n.endswith("dot") or n in ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r"):
            values.append(-rng.uniform(0.5, 3.0))
        elif n in ("m", "Ix", "Iy", "Iz", "W", "B"):
            values.append(rng.uniform(5.0, 15.0))
        elif n in ("Ixy", "Ixz", "Iyz", "xg", "yg", "zg", "xb", "yb", "zb"):
            values.append(rng.uniform(-0.2, 0.2))
        else:
            values.append(rng.uniform(0.5, 1.5))
    return values


def random_inputs(model: str, rng: random.Random) -> dict[str, list[float]]:
    """A random point for a model's standard functions (states within +-1, so |theta| < pi/2)."""
    m = get_model(model)
    point = {"x": [rng.uniform(-1, 1) for _ in m.states]}
    if m.inputs:
        point["u"] = [rng.uniform(-2, 2) for _ in m.inputs]
    if m.disturbances:
        point["d"] = [rng.uniform(-0.5, 0.5) for _ in m.disturbances]
    if m.parameters:
        point["p"] = parameter_values([s.name for s in m.parameters], rng)
    return point


def assert_close(got, ref, rtol: float, what: str) -> None:
    """Normwise relative agreement: max |got - ref| <= rtol * max(1e-300, max |ref|)."""
    got = np.asarray(got, dtype=float).reshape(-1)
    ref = np.asarray([complex(v).real for v in ref], dtype=float).reshape(-1)
    assert got.shape == ref.shape, what
    scale = max(float(np.max(np.abs(ref))) if ref.size else 0.0, 1e-300)
    err = float(np.max(np.abs(got - ref))) if ref.size else 0.0
    assert err <= rtol * scale, f"{what}: max error {err:.3e} > {rtol:g} * {scale:.3e}"


STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror")


def example_inputs(main_c: str) -> dict[str, np.ndarray]:
    """The input arrays an example main.c declares (``const real x[8] = { ... };``)."""
    found = re.findall(r"const \w+ (\w+)\[\d+\] = \{ (.*?) \};", main_c)
    return {n: np.array([float(v.rstrip("f")) for v in vals.split(", ")]) for n, vals in found}


def run_example(
    compiler: str, src: Path, module: str, exe: Path, extra_flags: tuple[str, ...] = ()
) -> dict[str, list[float]]:
    """Compile ``src/main.c`` with ``src/<module>.c`` at the strict flags (plus ``extra_flags``),
    run it, require exit status 0 and return what it printed, ``{name: [values...]}``."""
    cmd = [compiler, *STRICT_FLAGS, *extra_flags, "-O1", f"-I{src}", str(src / "main.c"),
           str(src / f"{module}.c"), "-o", str(exe), "-lm"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True)
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout
    printed: dict[str, list[float]] = {}
    for line in run.stdout.splitlines():
        name, value = re.match(r"(\w+)\[\d+\] = (\S+)", line).groups()
        printed.setdefault(name, []).append(float(value))
    return printed


GENERATED = Path(__file__).resolve().parents[2] / "generated"


@pytest.fixture(scope="session")
def harness(tmp_path_factory):
    """``harness(module)`` -> (target, precision, build): the fuzz harness of a module of the
    committed generated/ (modelgen.codegen.fuzz), built once per session for test_memory.py and
    test_fuzz.py alike: with libFuzzer (clang) when it links here, else its replay build
    alone (gcc, else clang)."""
    from modelgen.codegen.fuzz import build_harness, libfuzzer_missing, targets_in_build

    work = tmp_path_factory.mktemp("harness")
    targets: dict = {}
    built: dict = {}

    def get(module: str):
        if not targets:
            targets.update({t.module: (t, p) for t, p in targets_in_build(GENERATED)})
        if module not in built:
            target, precision = targets[module]
            fuzzer = libfuzzer_missing() is None
            cc = "clang" if fuzzer or shutil.which("gcc") is None else "gcc"
            if shutil.which(cc) is None:
                pytest.skip("no C compiler")
            built[module] = (target, precision, build_harness(
                target, GENERATED, work / module, precision=precision, compiler=cc,
                fuzzer=fuzzer))  # fmt: skip
        return built[module]

    return get
