"""Controllers as generated code: FunctionSpec -> SymbolicFunction, the controller build list.

The controllers layer describes the functions of a controller as plain data
(:class:`modelgen.controllers.FunctionSpec`); :func:`symbolic_functions` is the one place that
turns it into the codegen IR. :data:`CONTROLLER_MODULES` lists the controllers ``modelgen
build`` writes into ``generated/controllers/<module>/`` (header, source, numpy module, example
``main.c``), the firmware-relevant controllers of the default scenario suite:

``thesis_3_5_rde_stable``
    Theorem 2's RDE tracking controller in modelgen's well-posed forward-flow mode, with the
    T-S blending of section 3.5 (27 rules, 4 local models). The as-printed mode is *not*
    shipped: eq. 3.27 run forward leaves the positive definite cone within milliseconds
    (docs/verification.md), so no firmware should run it; the verifier still generates it
    for its finding (:func:`recipe_for`).
``thesis_3_5_pdc``
    The PDC law u = -sum_i alpha_i(x) K_i (x - x_ref) (the thesis' printed form, without
    feed-forward) on the same T-S model. The gains are a run-time argument, so one module
    serves the LMI-designed gains and the printed ones.

Design numbers are never baked into the code: the RDE constants (alpha, Lambda_i, f1) and
the PDC gains are run-time inputs (``c``, ``gains``). So the build needs neither cvxpy nor the
sector-bound computation, stays deterministic across machines, and a re-design needs no
regeneration. The reference derivative ``xrdot`` is an input too (the feed-forward
v = B+ xrdot): the generated controller works with any reference generator. A controller with
internal state (``p_rhs``) also gets C ``*_state_t`` / ``*_params_t`` structs with ``*_init`` /
``*_step`` (see ``modelgen.codegen.build.render_controller``).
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
from modelgen.errors import ModelgenError

__all__ = [
    "ControllerRecipe",
    "CONTROLLER_MODULES",
    "CONTROLLERS_DIR",
    "symbolic_functions",
    "recipe_for",
    "controller_functions",
    "functions_hash",
]

#: Subfolder of the build output holding one folder per controller module.
CONTROLLERS_DIR = "controllers"


def symbolic_functions(specs) -> tuple[SymbolicFunction, ...]:
    """SymbolicFunctions (the codegen IR) from a controller's FunctionSpecs.

    Intermediate symbols are renamed with the code generator's reserved prefix.
    """
    out = []
    for spec in specs:
        ren = {s: sp.Symbol(f"{INTERMEDIATE_PREFIX}_{s.name}", real=True)
               for s, _ in spec.intermediates}
        inter = tuple((ren[s], e.xreplace(ren)) for s, e in spec.intermediates)
        ins = tuple(Argument(a.name, a.matrix, Layout(a.layout), a.doc) for a in spec.inputs)
        outs = tuple(Output(o.name, sp.ImmutableMatrix(o.matrix).xreplace(ren), Layout(o.layout),
                            o.doc) for o in spec.outputs)
        out.append(SymbolicFunction(spec.name, ins, outs, spec.doc, inter))
    return tuple(out)


@dataclass(frozen=True)
class ControllerRecipe:
    """What one controller module is: a T-S model name, a kind and its variant.

    ``kind`` is ``"rde"`` (variant: an RDE mode, ``"forward-flow"`` or ``"as-printed"``) or
    ``"pdc"`` (variant: ``"plain"`` or ``"feedforward"``).
    """

    fuzzy_model: str
    kind: str
    variant: str

    @property
    def module(self) -> str:
        """The module name: ``<fuzzy model>_<kind>_<variant>`` in C identifier form."""
        base = "".join(c if c.isalnum() else "_" for c in self.fuzzy_model)
        if self.kind == "rde":
            tail = "rde_stable" if self.variant == "forward-flow" else "rde_as_printed"
        else:
            tail = "pdc" if self.variant == "plain" else "pdc_feedforward"
        return f"{base}_{tail}"

    @property
    def origin(self) -> str:
        """The banner's provenance text."""
        what = {"rde": "RDE tracking controller (Theorem 2)", "pdc": "PDC law"}[self.kind]
        return f"controller {what}, {self.variant}, on T-S model {self.fuzzy_model}"

    def to_dict(self) -> dict[str, str]:
        """The recipe as written into the manifest."""
        return {"fuzzy_model": self.fuzzy_model, "kind": self.kind, "variant": self.variant}


def recipe_for(fuzzy_model: str, kind: str, variant: str) -> ControllerRecipe:
    """A validated recipe (any T-S model, kind and variant; not only the built ones)."""
    from modelgen.controllers import FUZZY_MODELS
    from modelgen.controllers.rde_tracking import MODES

    if fuzzy_model not in FUZZY_MODELS:
        raise ModelgenError(f"unknown fuzzy model {fuzzy_model!r} "
                            f"(known: {', '.join(FUZZY_MODELS)})")
    variants = {"rde": MODES, "pdc": ("plain", "feedforward")}
    if kind not in variants:
        raise ModelgenError(f"unknown controller kind {kind!r} (known: rde, pdc)")
    if variant not in variants[kind]:
        raise ModelgenError(f"unknown {kind} variant {variant!r} "
                            f"(known: {', '.join(variants[kind])})")
    return ControllerRecipe(fuzzy_model, kind, variant)


#: The controllers `modelgen build` generates (module name -> recipe); see the module docstring.
CONTROLLER_MODULES: dict[str, ControllerRecipe] = {
    r.module: r for r in (
        ControllerRecipe("thesis-3.5", "rde", "forward-flow"),
        ControllerRecipe("thesis-3.5", "pdc", "plain"),
    )
}


@lru_cache(maxsize=16)
def controller_functions(recipe: ControllerRecipe) -> tuple[SymbolicFunction, ...]:
    """The SymbolicFunctions of a recipe's controller (parametric: no design numbers).

    Memoised per recipe (the functions are immutable)."""
    from modelgen.controllers import fuzzy_model
    from modelgen.controllers.pdc import PDCController
    from modelgen.controllers.rde_tracking import RDETrackingController

    ts = fuzzy_model(recipe.fuzzy_model)
    if recipe.kind == "rde":
        specs = RDETrackingController(ts, None, mode=recipe.variant).functions()
    else:
        specs = PDCController(ts, feedforward=recipe.variant == "feedforward").functions()
    return symbolic_functions(specs)


def functions_hash(functions: Sequence[SymbolicFunction]) -> str:
    """The input hash of a generated controller module: SHA-256 over its functions' hashes."""
    return hashlib.sha256("\n".join(f.content_hash for f in functions).encode()).hexdigest()
