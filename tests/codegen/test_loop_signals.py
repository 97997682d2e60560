"""loop_signals: the closed loop's values of the signal roles a sampled-data step reads."""

from __future__ import annotations

import math

import pytest

from modelgen.codegen.loop import LOOP_SIGNALS, closed_loop_functions
from modelgen.controllers.base import Role
from modelgen.controllers.sampled import case_controller
from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError


@pytest.fixture(scope="module")
def case():
    sc = load_scenario("thesis-6.6")
    return sc, case_controller(sc, sc.case("pd_2d"))


def test_signals_are_only_there_on_request(case):
    sc, ctrl = case
    assert closed_loop_functions(sc, ctrl).signals is None
    loop = closed_loop_functions(sc, ctrl, signals=(Role.REFERENCE, Role.REFERENCE_DOT))
    assert loop.signals.name == LOOP_SIGNALS and loop.signals in loop.functions
    assert [o.name for o in loop.signals.outputs] == ["reference", "reference_dot"]


def test_the_signals_are_the_reference_and_its_derivative(case):
    sc, ctrl = case
    loop = closed_loop_functions(sc, ctrl, signals=(Role.REFERENCE, Role.REFERENCE_DOT))
    L = loop.layout
    for t in (0.0, 9.7, 31.0):
        got = loop.signals.evaluate({"t": [t], "z": [0.0] * L.n_z, "p": [1.0] * L.n_p})
        s = lambda a, t0, t=t: 1 / (1 + math.exp(-a * (t - t0)))  # noqa: E731
        r = [1.2 * (s(0.15, 20) - 1), 0.4 * (s(1, 10) - 1) - 0.4 * (s(1, 30) - 1)]
        rd = [1.2 * 0.15 * s(0.15, 20) * (1 - s(0.15, 20)),
              0.4 * s(1, 10) * (1 - s(1, 10)) - 0.4 * s(1, 30) * (1 - s(1, 30))]  # fmt: skip
        assert [float(v) for v in got["reference"]] == pytest.approx(r, rel=1e-12, abs=1e-15)
        assert [float(v) for v in got["reference_dot"]] == pytest.approx(rd, rel=1e-12, abs=1e-15)


def test_a_role_asked_twice_is_refused(case):
    sc, ctrl = case
    with pytest.raises(ModelgenError, match="asks a role twice"):
        closed_loop_functions(sc, ctrl, signals=(Role.REFERENCE, Role.REFERENCE))
