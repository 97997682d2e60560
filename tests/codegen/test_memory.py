"""Memory safety of the generated C: AddressSanitizer + UBSan on random and edge inputs, and the
example main.c programs under valgrind memcheck. Every model and every shipped controller.

The sanitizer driver is written here from the functions' declared inputs and outputs: each
array is exactly its declared size (so a read or write past it is an ASan error), filled from
seeded random values and from edge values (zeros, +-1e30, NaN, infinities, subnormals); a
model's parameters go through ``<model>_prepare`` first, and its functions are called even when
prepare reported a singular set (their code must stay in bounds whatever the numbers are).
"""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest

from modelgen.codegen.controllers import build_targets, controller_functions
from tests.codegen.conftest import MODELS

SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer")
FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-g", "-O1")
EDGES = ("0.0", "-0.0", "1e30", "-1e30", "NAN", "INFINITY", "-INFINITY", "4.9e-324", "1.0")
CONTROLLERS = tuple(build_targets())


def _compiler() -> str:
    for cc in ("gcc", "clang"):
        if shutil.which(cc):
            return cc
    pytest.skip("no C compiler")


def _driver(module: str, functions, prepared: bool, real: str, points: int = 6,
            short: int = 0) -> str:  # fmt: skip
    """A C program calling every function at ``points`` random points and at every edge
    (``short``: every output array that many entries too small, to see the check fail)."""
    rng = random.Random(20)
    lines = ["#include <math.h>", "#include <stdio.h>", f'#include "{module}.h"', "",
             f"static void fill({real} *a, int n, int set, int salt)", "{",
             f"    static const double edges[] = {{{', '.join(EDGES)}}};",
             f"    static const double rnd[] = {{{', '.join(repr(rng.uniform(-3, 3)) for _ in range(97))}}};",  # noqa: E501
             f"    const int ne = {len(EDGES)};",
             "    int i;",
             "    for (i = 0; i < n; ++i) {",
             f"        a[i] = ({real})(set < ne ? edges[(set + i * salt) % ne]"
             " : rnd[(set * 31 + i * 7 + salt) % 97]);",
             "    }", "}", "", "int main(void)", "{", "    int set, status = 0;",
             f"    for (set = 0; set < {len(EDGES) + points}; ++set) {{"]  # fmt: skip
    for k, fn in enumerate(functions):
        lines.append("        {")
        args = []
        for j, a in enumerate(fn.inputs):
            lines.append(f"            {real} {a.name}[{a.size}];")
            lines.append(f"            fill({a.name}, {a.size}, set, {k * 5 + j + 1});")
            args.append(a.name)
        if prepared and "p" in args:
            lines.append(f"            {module}_params_t prm;")
            lines.append(f"            status |= {module}_prepare(p, &prm);")
            args = ["&prm" if a == "p" else a for a in args]
        for o in fn.outputs:
            lines.append(f"            {real} {o.name}[{max(o.size - short, 1)}];")
            args.append(o.name)
        lines.append(f"            status |= {module}_{fn.name}({', '.join(args)});")
        lines.append("        }")
    lines += ["    }", '    printf("status %d\\n", status);', "    return 0;", "}", ""]
    return "\n".join(lines)


def _modules(builds) -> list[tuple[str, Path, tuple, bool]]:
    from modelgen.codegen.standard import model_functions
    from modelgen.model.catalog import get_model

    out = []
    for m in MODELS:
        model = get_model(m)
        names = [n for n in ("rhs", "rhs_jac_x", "rhs_jac_u", "output")
                 if n != "rhs_jac_u" or model.inputs]  # fmt: skip
        out.append((m, builds["double"] / m, model_functions(model, names),
                    bool(model.parameters)))  # fmt: skip
    for c in CONTROLLERS:
        out.append((c, builds["double"] / "controllers" / c,
                    controller_functions(build_targets()[c]), False))  # fmt: skip
    return out


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def test_sanitizers_are_clean_on_random_and_edge_inputs(builds, tmp_path):
    cc = _compiler()
    for module, src, functions, prepared in _modules(builds):
        driver = tmp_path / f"drive_{module}.c"
        driver.write_text(_driver(module, functions, prepared, f"{module}_real"))
        exe = tmp_path / f"drive_{module}"
        proc = _run([cc, *FLAGS, *SANITIZE, f"-I{src}", str(driver), str(src / f"{module}.c"),
                     "-o", str(exe), "-lm"])  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        run = _run([str(exe)], env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                                    "UBSAN_OPTIONS": "print_stacktrace=1"})  # fmt: skip
        assert run.returncode == 0 and "runtime error" not in run.stderr, (module, run.stderr)
        assert run.stdout.startswith("status "), module


def test_sanitizer_driver_catches_an_output_one_entry_short(builds, tmp_path):
    """The driver's check can fail: with every output array one entry short, ASan stops it."""
    cc = _compiler()
    module, src, functions, prepared = _modules(builds)[MODELS.index("auv_lateral_2dof")]
    driver = tmp_path / "short.c"
    driver.write_text(_driver(module, functions, prepared, f"{module}_real", short=1))
    exe = tmp_path / "short"
    proc = _run([cc, *FLAGS, *SANITIZE, f"-I{src}", str(driver), str(src / f"{module}.c"),
                 "-o", str(exe), "-lm"])  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    run = _run([str(exe)])
    assert run.returncode != 0 and "AddressSanitizer" in run.stderr


def test_example_programs_are_clean_under_asan_and_valgrind(builds, tmp_path):
    """Each example main.c (models: prepare then every function; controllers: every function,
    then init and one step) under ASan+UBSan and, built plainly, under valgrind memcheck."""
    cc = _compiler()
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind is not installed (.ci/run installs Debian's valgrind)")
    for module, src, _, _ in _modules(builds):
        sources = [str(src / "main.c"), str(src / f"{module}.c")]
        for tag, extra in (("asan", SANITIZE), ("plain", ())):
            exe = tmp_path / f"main_{module}_{tag}"
            proc = _run([cc, *FLAGS, *extra, f"-I{src}", *sources, "-o", str(exe), "-lm"])
            assert proc.returncode == 0, proc.stderr
        run = _run([str(tmp_path / f"main_{module}_asan")])
        assert "ERROR: AddressSanitizer" not in run.stderr and "runtime error" not in run.stderr
        assert run.returncode == 0, (module, run.stderr)
        mem = _run([valgrind, "--error-exitcode=99", "--leak-check=full", "-q",
                    str(tmp_path / f"main_{module}_plain")])  # fmt: skip
        assert mem.returncode == 0, (module, mem.stderr)
