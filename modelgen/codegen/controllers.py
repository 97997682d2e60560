"""Controllers as generated code: the Controller protocol -> SymbolicFunctions, the build list.

A controller (:class:`modelgen.controllers.base.Controller`) describes its functions as plain
data; :func:`symbolic_functions` is the one place that turns them into the codegen IR. A
*recipe* names one case of one scenario; :func:`build_targets` lists the controller modules
``modelgen build`` writes into ``generated/controllers/<module>/`` (header, source, numpy
module, example ``main.c``): the cases marked ``build = true`` in the shipped scenarios. Cases
that share a ``module`` must generate identical functions (e.g. one PDC module serves the LMI
gains and the printed ones: the gains are a run-time parameter).

Design numbers are never baked into the code: they are the controller's run-time parameters
(``*_params_t``), so the build needs neither cvxpy nor any design computation, stays
deterministic across machines, and a re-design needs no regeneration. A controller's state
blocks become ``*_state_t``; ``*_init`` / ``*_step`` integrate them with the build's
fixed-step integrator (:mod:`modelgen.codegen.integrators`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from modelgen.codegen.function import (
    INTERMEDIATE_PREFIX,
    Argument,
    Layout,
    Output,
    SymbolicFunction,
)
from modelgen.codegen.names import REFERENCE_DDOT, REFERENCE_RHS, reference_function
from modelgen.errors import ModelgenError

__all__ = [
    "ControllerRecipe",
    "CONTROLLERS_DIR",
    "symbolic_functions",
    "recipe_for",
    "build_targets",
    "controller_structure",
    "designed_controller",
    "recipe_scenario",
    "controller_functions",
    "functions_hash",
    "module_input_hash",
    "recipe_policy",
    "reference_functions",
]

#: Subfolder of the build output holding one folder per controller module.
CONTROLLERS_DIR = "controllers"


def symbolic_functions(specs) -> tuple[SymbolicFunction, ...]:
    """SymbolicFunctions (the codegen IR) from a controller's FunctionSpecs.

    Intermediate symbols are renamed with the code generator's reserved prefix.
    """
    out = []
    for spec in specs:
        ren = {
            s: sp.Symbol(f"{INTERMEDIATE_PREFIX}_{s.name}", real=True)
            for s, _ in spec.intermediates
        }
        inter = tuple((ren[s], e.xreplace(ren)) for s, e in spec.intermediates)
        ins = tuple(Argument(a.name, a.matrix, Layout(a.layout), a.doc) for a in spec.inputs)
        outs = tuple(
            Output(o.name, sp.ImmutableMatrix(o.matrix).xreplace(ren), Layout(o.layout), o.doc)
            for o in spec.outputs
        )
        out.append(SymbolicFunction(spec.name, ins, outs, spec.doc, inter))
    return tuple(out)


@dataclass(frozen=True)
class ControllerRecipe:
    """One controller module: a case of a scenario (a shipped name or a ``.toml`` path)."""

    scenario: str
    case: str

    def spec(self):
        """The scenario's :class:`~modelgen.controllers.scenario.CaseSpec` of this case."""
        return _scenario(self.scenario).case(self.case)

    @property
    def module(self) -> str:
        """The module name: ``<scenario>_<case module or name>`` in C identifier form."""
        from modelgen.controllers.scenario import module_name

        title, cases = _scenario_cases(self.scenario)
        spec = next((c for c in cases if c.name == self.case), None)
        if spec is None:  # the full load names the known cases
            spec = self.spec()
        return module_name(title, spec.module or spec.name)

    @property
    def origin(self) -> str:
        """The banner's provenance text."""
        spec = self.spec()
        sc = _scenario(self.scenario)
        return f"case {spec.name} (kind {spec.kind}) of scenario {sc.name} ({sc.path.name})"

    def to_dict(self) -> dict[str, str]:
        """The recipe as written into the manifest."""
        return {"scenario": self.scenario, "case": self.case}

    def scenario_hash(self) -> str:
        """SHA-256 of the scenario file (part of a build's cache key)."""
        from modelgen.controllers.scenario import scenario_path

        return hashlib.sha256(scenario_path(self.scenario).read_bytes()).hexdigest()


@lru_cache(maxsize=32)
def _scenario_cases(name: str):
    from modelgen.controllers.scenario import scenario_cases

    return scenario_cases(name)


@lru_cache(maxsize=32)
def _scenario(name: str):
    from modelgen.controllers.scenario import load_scenario

    return load_scenario(name)


def recipe_for(scenario: str, case: str) -> ControllerRecipe:
    """A validated recipe: the scenario loads and has the case."""
    recipe = ControllerRecipe(str(scenario), str(case))
    recipe.spec()
    return recipe


def build_targets() -> dict[str, ControllerRecipe]:
    """The controller modules ``modelgen build`` generates: module name -> recipe of the first
    ``build = true`` case that uses it, over the shipped scenarios."""
    from modelgen.controllers.scenario import module_name, scenario_names

    out: dict[str, ControllerRecipe] = {}
    for name in scenario_names():
        # the cases only: deriving every scenario's model here would cost a no-change rebuild
        # most of its time (a module rendered loads its scenario in full)
        title, cases = _scenario_cases(name)
        for spec in cases:
            if spec.build:
                module = module_name(title, spec.module or spec.name)
                out.setdefault(module, ControllerRecipe(name, spec.name))
    return dict(sorted(out.items()))


@lru_cache(maxsize=32)
def _structure_context(scenario: str):
    """One design context per scenario for the structure-only derivations, so that its cases
    share what the context caches by content (appendix D's decomposition of the model, derived
    once for both backstepping cases; the T-S model)."""
    return _scenario(scenario).design_context()


def _controller(recipe: ControllerRecipe, design: bool):
    from modelgen.controllers.registry import case_kind

    sc = _scenario(recipe.scenario)
    spec = sc.case(recipe.case)
    context = sc.design_context() if design else _structure_context(recipe.scenario)
    try:
        return case_kind(spec.kind).from_case(spec.name, spec.fields, context, design=design)
    except ModelgenError as err:
        raise ModelgenError(f"{sc.path.name}: [[case]] {spec.name}: {err}") from None


@lru_cache(maxsize=32)
def controller_structure(recipe: ControllerRecipe):
    """The case's Controller, structure only (no design numbers)."""
    return _controller(recipe, design=False)


def designed_controller(recipe: ControllerRecipe):
    """The case's Controller with its design numbers (the FMU export's start values); slow
    (a sector bound LP, an LMI bisection) and solver-dependent in the last bits."""
    return _controller(recipe, design=True)


def recipe_scenario(recipe: ControllerRecipe):
    """The loaded scenario of a recipe."""
    return _scenario(recipe.scenario)


@lru_cache(maxsize=32)
def controller_functions(recipe: ControllerRecipe) -> tuple[SymbolicFunction, ...]:
    """The SymbolicFunctions of a recipe's controller (parametric: no design numbers)."""
    return symbolic_functions(controller_structure(recipe).functions())


def functions_hash(functions: Sequence[SymbolicFunction], integrator: str = "") -> str:
    """The input hash of a generated controller module: SHA-256 over its functions' hashes
    (and the integrator of its ``*_step``, when it has state)."""
    text = "\n".join(f.content_hash for f in functions) + (f"\n{integrator}" if integrator else "")
    return hashlib.sha256(text.encode()).hexdigest()


def module_input_hash(functions: Sequence[SymbolicFunction], controller, integrator: str,
                      policy=None) -> str:  # fmt: skip
    """The input hash of a controller module: its functions, and the integrator and fault
    policy of its ``*_step`` when the controller has state blocks (a stateless one has no
    step); ``policy`` None: the kind's default (:meth:`~modelgen.controllers.base.Controller.
    fault_policy`)."""
    if not controller.state_blocks:
        return functions_hash(functions, "")
    policy = controller.fault_policy() if policy is None else policy
    return functions_hash(functions, f"{integrator}\nfaults {policy.content_hash()}")


@lru_cache(maxsize=32)
def recipe_policy(recipe: ControllerRecipe):
    """The fault policy of a recipe's step: its kind's, with the numbers of its scenario's
    ``[faults]`` table (:mod:`modelgen.controllers.faults`)."""
    return controller_structure(recipe).fault_policy(_scenario(recipe.scenario).faults)


def reference_functions(scenario) -> tuple[SymbolicFunction, ...]:
    """The reference signals of a scenario as SymbolicFunctions of ``xr``: for a reference ODE
    xr' = s(xr), ``reference_rhs`` (s) and ``reference_ddot`` (J_s s); for functions of t,
    ``reference_0`` .. ``reference_<MAX_ORDER>`` (r and its derivatives) of ``t``."""
    from modelgen.controllers.signals import MAX_ORDER, TIME

    if scenario.reference_t is None:
        states = scenario.reference_states
        s = sp.ImmutableMatrix(list(scenario.reference_rhs))
        ddot = sp.ImmutableMatrix(s.jacobian(list(states)) * s)
        xr = Argument.vector("xr", states, "reference state")
        return (
            SymbolicFunction(REFERENCE_RHS, (xr,), (Output("xrdot", s, doc="s(xr)"),),
                             "Reference model xr' = s(xr) (eq. 3.8)."),
            SymbolicFunction(REFERENCE_DDOT, (xr,), (Output("xrddot", ddot),),
                             "Second derivative J_s(xr) s(xr)."),
        )  # fmt: skip
    sig = scenario.reference_t
    targ = Argument.vector("t", [TIME], "time")
    return tuple(
        SymbolicFunction(reference_function(k), (targ,),
                         (Output("r", sp.ImmutableMatrix(list(sig.derivative(k)))),),
                         f"d^{k}/dt^{k} r(t)")
        for k in range(MAX_ORDER + 1)
    )  # fmt: skip
