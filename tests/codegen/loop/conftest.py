"""Fixtures of the loop driver tests: thesis-3.5's rde_stable and the plug-in toy, each loop
module rendered staged and unstaged, compiled and loaded as numpy."""

from __future__ import annotations

from pathlib import Path

import pytest

from modelgen.codegen.loop.module import render_loop
from modelgen.codegen.loop.runtime import compile_loop
from modelgen.codegen.loop.vectorised import load_numpy_loop
from modelgen.verify import closed_loop as cl
from tests.codegen.conftest import require_compiler

TOY = Path(__file__).resolve().parents[2] / "verify" / "toy"


def _builds(setup, case, workdir: Path) -> dict:
    """Per rendering (True: staged) its files, compiled loop and numpy loop."""
    loop, name = cl.case_loop(setup, case), cl.loop_module_name(case)
    out = {}
    for staged in (True, False):
        files = render_loop(loop, name, "test", staged=staged).files
        out[staged] = (files, compile_loop(files, name, loop, workdir / f"staged_{staged}"),
                       load_numpy_loop(files, name, loop))  # fmt: skip
    return out


@pytest.fixture(scope="session")
def thesis_3_5_builds(tmp_path_factory):
    """thesis-3.5's rde_stable: setup, case and both builds."""
    from modelgen.controllers.scenario import load_scenario

    require_compiler("gcc")
    setup = cl.build_setup(load_scenario("thesis-3.5"), only=["rde_stable"])
    case = setup.cases[0]
    return setup, case, _builds(setup, case, tmp_path_factory.mktemp("staged-3.5"))


@pytest.fixture(scope="session")
def toy_builds(tmp_path_factory):
    """The plug-in toy's pd case: setup, case and both builds."""
    from modelgen.controllers.registry import load_plugin
    from modelgen.controllers.scenario import load_scenario

    require_compiler("gcc")
    load_plugin(TOY / "filtered_pd.py")
    setup = cl.build_setup(load_scenario(TOY / "toy-pd.toml"), only=["pd"])
    case = setup.cases[0]
    return setup, case, _builds(setup, case, tmp_path_factory.mktemp("staged-toy"))
