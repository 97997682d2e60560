"""The verifier's closed loops come from the backend registry: one runner per registered code
backend that declares closed loops, opened in registry order, none left silently unchecked."""

from __future__ import annotations

import pytest

from modelgen.codegen.backends import BACKENDS, get_backend, loop_backends
from modelgen.errors import ModelgenError
from modelgen.verify import closed_loop as cl
from modelgen.verify.scenario import load_scenario


@pytest.fixture(scope="module")
def pdc():
    """thesis-3.5's printed PDC gains (no design step): the cheapest case with a loop."""
    setup = cl.build_setup(load_scenario("thesis-3.5"), only=["thesis_pdc"])
    return setup, next(c for c in setup.cases if c.name == "thesis_pdc")


def test_every_backend_that_declares_loops_has_a_runner_and_no_other_does():
    assert loop_backends() and set(cl.LOOP_RUNNERS) == set(loop_backends())
    assert all(get_backend(name).loop for name in cl.LOOP_RUNNERS)
    assert any(not b.loop for b in BACKENDS.values())  # matlab: no stateful init/step
    assert all(r.label == name for name, r in cl.LOOP_RUNNERS.items())


def test_a_runner_for_a_taken_or_loopless_backend_is_refused_naming_both():
    class Again(cl.NumpyLoop):
        pass

    with pytest.raises(ModelgenError, match=r"Again for backend 'numpy': already registered "
                       r"by modelgen\.verify\.closed_loop\.NumpyLoop"):  # fmt: skip
        cl.register_loop_runner(Again)
    loopless = next(n for n, b in BACKENDS.items() if not b.loop)

    class NoLoop(cl.NumpyLoop):
        label = loopless

    with pytest.raises(ModelgenError, match=f"backend '{loopless}' does not declare closed"):
        cl.register_loop_runner(NoLoop)
    assert cl.LOOP_RUNNERS["numpy"] is cl.NumpyLoop


class _ToyBackend:
    """Just what the loop registry reads of a code backend."""

    name = "toy_loop"
    loop = True


class _ToyLoop(cl.LoopBackend):
    label = "toy_loop"

    @classmethod
    def open(cls, setup, case, workdir, compiler):
        return cls(cl.case_loop(setup, case), cl.loop_parameters(setup, case))


def test_loop_backends_open_each_registered_loop_backend_in_registry_order(
    pdc, tmp_path, monkeypatch
):
    setup, case = pdc
    monkeypatch.setitem(BACKENDS, "toy_loop", _ToyBackend())
    # a backend that declares closed loops but has no runner: an error naming it
    with pytest.raises(ModelgenError, match="backend 'toy_loop' declares closed loops but no "
                       "loop runner"):  # fmt: skip
        cl.loop_backends(setup, case, tmp_path, None)
    monkeypatch.setattr(cl, "LOOP_RUNNERS", dict(cl.LOOP_RUNNERS))
    cl.register_loop_runner(_ToyLoop)
    loops = cl.loop_backends(setup, case, tmp_path, None)
    # without a compiler the runner with a generated driver (C) cannot open; the rest do
    opened = [n for n in loop_backends() if not cl.LOOP_RUNNERS[n].driver]
    assert list(loops) == [cl.ReferenceLoop.label, *opened]
    assert opened[-1] == "toy_loop" and isinstance(loops["toy_loop"], _ToyLoop)
    assert isinstance(loops["numpy"], cl.NumpyLoop)
