"""The generated ``*_step`` of a controller with several state blocks of every layout, with
every integrator, in C (gcc and clang) and numpy, against the symbolic tableau step."""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp

from modelgen.codegen.backends.c import CConfig
from modelgen.codegen.build import render_controller_module
from modelgen.codegen.controllers import symbolic_functions
from modelgen.codegen.integrators import INTEGRATORS
from modelgen.controllers.base import ArgSpec, Controller, Role, Signal, StateBlock
from modelgen.verify.stepping import check_steps
from tests.codegen.conftest import require_compiler


def _sym(name, n):
    return sp.ImmutableMatrix(
        n, n, lambda i, j: sp.Symbol(f"{name}_{min(i, j)}{max(i, j)}", real=True)
    )


class ThreeBlocks(Controller):
    """v (vector), M (2 x 2 row-major), P (symmetric, positive definite), coupled."""

    kind = "three_blocks_test"

    def __init__(self):
        self.name = "three"
        self.x = sp.ImmutableMatrix(sp.symbols("x0 x1", real=True))
        self.r = sp.ImmutableMatrix(sp.symbols("r0 r1", real=True))
        self.v = sp.ImmutableMatrix(sp.symbols("v0 v1", real=True))
        self.M = sp.ImmutableMatrix(2, 2, sp.symbols("m0:4", real=True))
        self.P = _sym("P", 2)
        self.k = sp.ImmutableMatrix(sp.symbols("k0 k1", real=True))

    @classmethod
    def from_case(cls, name, fields, context, design=True):
        return cls()

    @property
    def signals(self):
        return (
            Signal(ArgSpec("x", self.x, "vector"), Role.PLANT_STATE),
            Signal(ArgSpec("r", self.r, "vector"), Role.REFERENCE),
        )

    @property
    def parameters(self):
        return (ArgSpec("k", self.k, "vector"),)

    @property
    def state_blocks(self):
        e = sp.Matrix(self.x) - sp.Matrix(self.r)
        M, P, v = sp.Matrix(self.M), sp.Matrix(self.P), sp.Matrix(self.v)
        dP = -self.k[0] * P + M * M.T + e * e.T - P * P / 10
        return (
            StateBlock(ArgSpec("v", self.v, "vector"), -self.k[1] * v + M * e),
            StateBlock(ArgSpec("M", self.M, "matrix"), -M + v * e.T + sp.sin(P[0, 1]) * sp.eye(2)),
            StateBlock(
                ArgSpec("P", self.P, "symmetric"), dP.applyfunc(sp.expand), positive_definite=True
            ),
        )

    @property
    def output(self):
        e = sp.Matrix(self.x) - sp.Matrix(self.r)
        return ArgSpec(
            "u", sp.ImmutableMatrix(-sp.Matrix(self.P) * e + sp.Matrix(self.v)), "vector"
        )


def _render(tmp_path: Path, integrator: str, precision: str = "double") -> tuple[Path, tuple]:
    ctrl = ThreeBlocks()
    fns = symbolic_functions(ctrl.functions())
    out = render_controller_module("three", ctrl, fns, "a test",
                                   CConfig(precision=precision, integrator=integrator))
    src = tmp_path / f"{integrator}-{precision}"
    src.mkdir()
    for rel, text in out.files.items():
        (src / rel.rsplit("/", 1)[1]).write_text(text)
    return src, fns


@pytest.mark.parametrize("integrator", sorted(INTEGRATORS))
def test_every_layout_and_integrator_steps_like_the_symbolic_tableau(tmp_path, integrator):
    for cc in ("gcc", "clang"):
        require_compiler(cc)
    src, fns = _render(tmp_path, integrator)
    header = (src / "three.h").read_text()
    assert "real v[2];" in header and "real M[4];" in header and "real P[3];" in header
    assert "real P0[3];" in header and "real k[2];" in header
    checks = check_steps(
        src,
        "three",
        ThreeBlocks(),
        fns,
        integrator,
        ["gcc", "clang"],
        tmp_path / "work",
        "test/step",
    )
    # one check per step implementation, in the backend registry's order
    want = ["test/step/c-clang", "test/step/c-gcc", "test/step/numpy"]
    assert sorted(c.id for c in checks) == want
    assert all(c.passed for c in checks), [c.detail for c in checks]


def test_a_float_build_steps_within_the_float_tolerance(tmp_path):
    require_compiler("gcc")
    src, fns = _render(tmp_path, "rk4", "float")
    (check,) = check_steps(
        src, "three", ThreeBlocks(), fns, "rk4", ["gcc"], tmp_path / "w", "t", precision="float"
    )[1:]
    assert check.passed, check.detail


def test_a_wrong_step_is_caught(tmp_path):
    require_compiler("gcc")
    src, fns = _render(tmp_path, "heun")
    c_file = src / "three.c"
    text = c_file.read_text()
    assert "0.5 * k2_M[i]" in text
    c_file.write_text(text.replace("0.5 * k2_M[i]", "0.25 * k2_M[i]"))
    checks = {
        c.id: c
        for c in check_steps(src, "three", ThreeBlocks(), fns, "heun", ["gcc"], tmp_path / "w", "t")
    }
    assert checks["t/numpy"].passed and not checks["t/c-gcc"].passed
    assert "worst scaled difference" in checks["t/c-gcc"].detail


def test_every_backend_that_runs_closed_loops_has_a_step_check():
    """The step checks iterate the backend registry: no loop backend goes unchecked."""
    from modelgen.codegen.backends import loop_backends
    from modelgen.verify.stepping import STEPPERS

    assert loop_backends() and set(STEPPERS) == set(loop_backends())
