"""The certified fast-math functions: the committed table, the generated C, its bounds."""

from __future__ import annotations

import ctypes
import json
import math
import shutil
import struct
import subprocess
from pathlib import Path

import pytest

from modelgen.codegen.compile import compile_shared
from modelgen.codegen.fastmath import FUNCTIONS, TABLE_PATH, load_table
from modelgen.codegen.fastmath import derive as derive_mod
from modelgen.codegen.fastmath.check import build_check, run_check
from modelgen.codegen.fastmath.derive import derive_table
from modelgen.codegen.fastmath.render import FASTMATH_FILES, render_fastmath

ROOT = Path(__file__).resolve().parents[2]
#: A prime stride over the bit patterns: about 500,000 inputs per function, every binade and
#: every piece's index bits sampled (the full sweep, stride 1, is bench/fastmath.py).
CI_STRIDE = 4099
FLT_MAX = struct.unpack("<f", struct.pack("<I", 0x7F7FFFFF))[0]


@pytest.fixture(scope="module")
def lib(tmp_path_factory) -> ctypes.CDLL:
    """The generated functions as a shared library (strict flags, float)."""
    folder = tmp_path_factory.mktemp("fastmath")
    for name, text in render_fastmath().items():
        (folder / name).write_text(text)
    so = compile_shared([folder / "modelgen_fastmath.c"], folder / "libfm.so", precision="float")
    cdll = ctypes.CDLL(str(so))
    for f in FUNCTIONS:
        fn = getattr(cdll, f"modelgen_fm_{f.name}f")
        fn.restype, fn.argtypes = ctypes.c_float, [ctypes.c_float, ctypes.POINTER(ctypes.c_uint8)]
    return cdll


def call(lib, name: str, x: float, status: int = 0) -> tuple[float, int]:
    st = ctypes.c_uint8(status)
    y = getattr(lib, f"modelgen_fm_{name}f")(x, ctypes.byref(st))
    return y, st.value


def test_generated_files_are_the_committed_tables_rendering():
    rendered = render_fastmath()
    for name in FASTMATH_FILES:
        assert (ROOT / "generated" / name).read_text() == rendered[name], name


def test_every_function_is_declared_with_its_bound_from_the_table():
    header = render_fastmath()["modelgen_fastmath.h"]
    for f in FUNCTIONS:
        bound = load_table()["functions"][f.name]["bound"]
        assert f"float modelgen_fm_{f.name}f(float x, uint8_t *status);" in header
        line = next(ln for ln in header.splitlines() if f"FM_{f.name.upper()}_BOUND_A" in ln)
        assert float(line.split()[-1]) >= bound["a"] > bound["approx"] > 0


@pytest.mark.parametrize("compiler", ["gcc", "clang", "avr-gcc", "arm-none-eabi-gcc"])
def test_the_c_compiles_warning_free_for_every_target(tmp_path, compiler):
    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} is not installed (.ci/run installs it)")
    for name, text in render_fastmath().items():
        (tmp_path / name).write_text(text)
    target = {
        "avr-gcc": ["-mmcu=atmega2560", "-Os"],
        "arm-none-eabi-gcc": ["-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"],
    }
    cmd = [compiler, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
           "-Wdouble-promotion", "-Wconversion", *target.get(compiler, ["-O2"]), "-c",
           "modelgen_fastmath.c", "-o", "fm.o"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@pytest.fixture(scope="module")
def subset(tmp_path_factory) -> dict[str, dict]:
    exe = build_check(tmp_path_factory.mktemp("check"))
    return run_check(exe, CI_STRIDE)


@pytest.mark.parametrize("name", [f.name for f in FUNCTIONS])
def test_a_subset_of_every_domain_stays_inside_the_certified_bound(subset, name):
    r = subset[name]
    assert r["checked"] > 400_000
    assert r["over"] == 0 and r["max_ratio"] <= 1.0, r
    assert r["flagged"] == 0, "no input of the domain sets a status flag"
    # the bound is not vacuous: the measured error uses a fair part of it
    assert r["max_ratio"] > 0.1, r


def test_the_check_catches_a_wrong_coefficient(tmp_path):
    table = json.loads(TABLE_PATH.read_text())
    row = table["functions"]["tanh"]["rows"][150]
    wrong = float.fromhex(row["c"][1]) * (1 + 2.0**-10)
    row["c"][1] = float.hex(struct.unpack("<f", struct.pack("<f", wrong))[0])
    exe = build_check(tmp_path, files=render_fastmath(table=table))
    assert run_check(exe, 97, "tanh")["tanh"]["over"] > 0


def test_tanh_saturates_to_one_beyond_its_domain_within_its_bound(lib):
    a = load_table()["functions"]["tanh"]["bound"]["a"]
    for x in (9.0, 20.0, 1e30, FLT_MAX):
        assert call(lib, "tanh", x) == (1.0, 0) and call(lib, "tanh", -x) == (-1.0, 0)
    assert abs(call(lib, "tanh", 8.999)[0] - math.tanh(8.999)) <= a
    assert call(lib, "tanh", math.nan)[1] == 1


def test_exp_overflow_and_underflow_are_flagged(lib):
    assert call(lib, "exp", 89.0) == (FLT_MAX, 2)
    assert call(lib, "exp", math.inf) == (FLT_MAX, 2)
    assert call(lib, "exp", -88.0) == (0.0, 1)
    assert call(lib, "exp", -math.inf) == (0.0, 1)
    assert call(lib, "exp", math.nan)[1] == 1
    y, st = call(lib, "exp", 88.0)
    assert st == 0 and abs(y / math.exp(88.0) - 1) < 1e-5


def test_the_status_is_sticky_and_only_ors(lib):
    assert call(lib, "exp", 1.0, status=2)[1] == 2
    assert call(lib, "sqrt", -1.0, status=2) == (0.0, 3)


def test_sqrt_and_reciprocal_outside_their_domains(lib):
    assert call(lib, "sqrt", 0.0) == (0.0, 0)
    assert call(lib, "sqrt", -1.0) == (0.0, 1)
    assert call(lib, "sqrt", math.inf) == (FLT_MAX, 1)
    assert call(lib, "recip", 0.0) == (FLT_MAX, 1)
    assert call(lib, "recip", -0.0) == (-FLT_MAX, 1)
    assert call(lib, "recip", 2.0**127) == (0.0, 1)
    assert call(lib, "recip", 2.0**126) == (2.0**-126, 0)


def test_sin_and_cos_beyond_four_are_reduced_and_flagged(lib):
    y, st = call(lib, "sin", 10.0)
    assert st == 1 and abs(y - math.sin(10.0)) < 1e-5
    y, st = call(lib, "cos", -10.0)
    assert st == 1 and abs(y - math.cos(10.0)) < 1e-5
    assert call(lib, "sin", 1e6) == (0.0, 1)


@pytest.mark.skipif(shutil.which("sollya") is None,
                    reason="needs Sollya (Debian sollya; .ci/run installs it)")  # fmt: skip
def test_sollya_rederives_the_committed_table():
    """Every 61st piece of each function (and its last), re-derived from scratch."""
    committed = load_table()["functions"]
    derived = derive_table(stride=61)["functions"]
    for name, entry in derived.items():
        old = {r["row"]: r for r in committed[name]["rows"]}
        assert json.loads(json.dumps(entry["spec"])) == committed[name]["spec"], name
        for r in entry["rows"]:
            assert r == old[r["row"]], f"{name} row {r['row']}"


def test_the_horner_rounding_bound_covers_float32_evaluations():
    """Random float32 polynomials at random exact float32 points: the float Horner result is
    never further from the exact value than the a-priori bound."""
    from fractions import Fraction

    import numpy as np

    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(300):
        coeffs = rng.uniform(-2, 2, 4).astype(np.float32)
        t_max = np.float32(rng.uniform(0.01, 2))
        t = np.float32(rng.uniform(0, float(t_max)))
        p = coeffs[3]
        for c in coeffs[2::-1]:
            p = np.float32(c + np.float32(t * p))
        exact = sum(Fraction(float(c)) * Fraction(float(t)) ** i for i, c in enumerate(coeffs))
        bound = derive_mod.horner_bound(
            [Fraction(float(c)) for c in coeffs], Fraction(float(t_max))
        )
        assert abs(Fraction(float(p)) - exact) <= bound
        worst = max(worst, float(abs(Fraction(float(p)) - exact) / bound))
    assert worst > 0.05  # the bound is not orders of magnitude loose


def test_a_partial_build_keeps_the_files_on_disk_and_a_whole_build_renders_them(tmp_path):
    from modelgen.codegen.plan import BuildOptions, _fastmath

    options = BuildOptions(out_dir=tmp_path)
    assert _fastmath(options, partial=True) == {}  # nothing on disk: nothing to keep
    (tmp_path / "modelgen_fastmath.h").write_text("kept\n")
    assert _fastmath(options, partial=True) == {"modelgen_fastmath.h": "kept\n"}
    assert _fastmath(options, partial=False) == render_fastmath()
