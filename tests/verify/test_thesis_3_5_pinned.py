"""thesis-3.5 through the Controller protocol gives the numbers recorded before it existed.

``data/thesis_3_5_baseline.json`` was recorded from main at aba1f71 (the if-chain runner) with
``modelgen verify --scenario thesis-3.5 --json``. The LMI decay rates, the certificate of the
printed gains and the RDE design constants must agree within 1e-9 relative (numbers that are
zero up to rounding within 1e-12 absolute), as before.

The run metrics are read on a closed loop that is now generated once (modelgen.codegen.loop)
and evaluated by CasADi, not by lambdify of each function wired in Python: the same
mathematics, rounded in another order. The scenario's LSODA at rtol 1e-8 amplifies that: a
one-ulp perturbation of the right-hand side moves the metrics by up to ~5e-8 relative
(:func:`test_the_metrics_floor_is_the_integrators_not_the_evaluation`), so 1e-9 cannot hold
for any change of evaluation order. They must agree within RUN_REL (relative) or RUN_ABS
(absolute), two orders of magnitude above that floor and far below the tolerances' own size.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from modelgen.verify.runner import VerifyOptions, run_verify

BASELINE = json.loads((Path(__file__).parent / "data" / "thesis_3_5_baseline.json").read_text())
REL, ABS = 1e-9, 1e-12
RUN_REL, RUN_ABS = 1e-6, 1e-7


@pytest.fixture(scope="module")
def scenario() -> dict:
    report = run_verify(
        VerifyOptions(
            scenarios=("thesis-3.5",), compilers=("gcc",), float_builds=False, skip_equivalence=True
        )
    )
    return report["scenarios"]["thesis-3.5"]


def _same(new, old, where: str, rel: float = REL, abs_: float = ABS) -> None:
    if isinstance(old, dict):
        assert set(old) <= set(new), f"{where}: missing {set(old) - set(new)}"
        for k, v in old.items():
            _same(new[k], v, f"{where}.{k}", rel, abs_)
    elif isinstance(old, list):
        assert len(new) == len(old), where
        for k, (a, b) in enumerate(zip(new, old, strict=True)):
            _same(a, b, f"{where}[{k}]", rel, abs_)
    elif isinstance(old, float):
        assert new == pytest.approx(old, rel=rel, abs=abs_), where
    else:
        assert new == old, where


@pytest.mark.parametrize("case", sorted(BASELINE["controllers"]))
def test_every_metric_of_every_case_is_unchanged(scenario, case):
    _same(scenario["cases"][case]["metrics"], BASELINE["controllers"][case], case, RUN_REL,
          RUN_ABS)  # fmt: skip


def test_the_as_printed_escape_is_unchanged(scenario):
    m = scenario["cases"]["rde_as_printed"]["metrics"]
    old = BASELINE["as_printed_event"]
    assert m["status"] == old["status"] == "lost_positive_definiteness"
    assert m["t_event"] == pytest.approx(old["t_event"], rel=RUN_REL)
    _same(m["integrator"]["event"], old["event"], "event", RUN_REL, RUN_ABS)


def test_the_metrics_floor_is_the_integrators_not_the_evaluation():
    """Why RUN_REL: the same loop, its right-hand side perturbed by one ulp, under the
    scenario's LSODA, moves rde_stable's final error by more than 1e-9 relative."""
    import numpy as np

    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify import closed_loop as cl
    from modelgen.verify.simulate import integrate_ivp

    setup = cl.build_setup(load_scenario("thesis-3.5"), only=["rde_stable"])
    (case,) = setup.cases
    ref = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
    sim = setup.scenario.section("simulation")
    finals = []
    for factor in (1.0, 1.0 - 2.0**-53):
        traj = integrate_ivp(lambda t, z, f=factor: ref.rhs(t, z) * f,
                             cl.loop_initial_state(setup, case), setup.scenario.horizon,
                             method=sim["method"], rtol=sim["rtol"], atol=sim["atol"],
                             samples=sim["samples"])  # fmt: skip
        finals.append(traj.z[-1, :3])
    moved = float(np.max(np.abs(finals[1] - finals[0])) / np.max(np.abs(finals[0])))
    assert 1e-9 < moved < RUN_REL / 10


def test_the_lmi_designs_are_unchanged(scenario):
    design = scenario["cases"]["lmi_pdc"]["design"]
    assert design["decay_rate"] == pytest.approx(BASELINE["lmi_decay_rate"], rel=REL)
    assert design["comparison"]["decay_rate"] == pytest.approx(
        BASELINE["tuan2001_decay_rate"], rel=REL
    )
    _same(design["gains"], BASELINE["lmi_gains"], "lmi gains")


def test_the_printed_gains_certificate_is_unchanged(scenario):
    design = scenario["cases"]["thesis_pdc"]["design"]
    assert design["certified"]["decay_rate"] == pytest.approx(
        BASELINE["thesis_gains_certified_decay_rate"], rel=REL
    )
    assert design["certified"]["status"] == BASELINE["thesis_gains_status"]["minus_convention"]
    assert design["as_printed_sign"]["status"] == BASELINE["thesis_gains_status"]["plus_as_printed"]


def test_the_rde_design_constants_are_unchanged(scenario):
    _same(scenario["cases"]["rde_stable"]["design"], BASELINE["rde_design"], "rde design")


def test_the_claim_verdict_is_unchanged(scenario):
    # recorded as "NOT CONFIRMED (the LMI half holds, the RDE half does not)"
    assert BASELINE["claim_overall"].startswith("NOT CONFIRMED (the LMI half holds")
    holds = {tuple(p["cases"]): p["holds"] for p in scenario["claim"]["parts"]}
    assert holds == {("rde_stable",): False, ("lmi_pdc", "thesis_pdc"): True}
