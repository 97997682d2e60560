"""Rendering one module's files in memory: a model's, a controller's, any functions'.

A module is a C header and source (:mod:`modelgen.codegen.backends.c`), a numpy module
(:mod:`modelgen.codegen.backends.numpy`) and, for models and controllers, an example
``main.c``; :func:`render_module` renders them alike for both, from the programs, the
:class:`~modelgen.codegen.backends.c.CConfig` and what differs (sizes, state, main.c).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar

from sympy.core.parameters import distribute

from modelgen.codegen.accuracy import controller_box, measure_module, model_box, not_measured
from modelgen.codegen.backends import ModuleRequest, get_backend, resolve_backends
from modelgen.codegen.backends.c import DEFAULT_CONFIG, MAIN_TEMPLATE, CConfig
from modelgen.codegen.controllers import (
    CONTROLLERS_DIR,
    ControllerRecipe,
    controller_functions,
    controller_structure,
    functions_hash,
    module_input_hash,
    recipe_policy,
)
from modelgen.codegen.floatrange import check_constants, check_model
from modelgen.codegen.integrators import tableau
from modelgen.codegen.names import RHS, check_module_name
from modelgen.codegen.prepared import prepare_functions
from modelgen.codegen.program import build_program
from modelgen.codegen.standard import (
    JACOBIANS,
    jacobian_of_rhs,
    model_functions,
    standard_function_names,
)
from modelgen.codegen.templating import render
from modelgen.errors import ModelgenError

__all__ = [
    "ModelOutput",
    "render_module",
    "render_model",
    "bake_parameters",
    "baked_name",
    "render_controller",
    "render_functions",
    "render_controller_module",
    "integrator_context",
    "STAGED_RAM_SHARE",
    "STATELESS_NOTE",
    "bake_values",
]

CONTROLLER_MAIN_TEMPLATE = "c/controller_main.c.jinja"
T = TypeVar("T")


@dataclass
class ModelOutput:
    """The rendered files of one model (paths relative to the output folder) and its metadata."""

    name: str
    input_hash: str
    files: dict[str, str]
    functions: dict[str, dict]
    from_cache: bool = False
    #: a float build's precision report (:mod:`modelgen.codegen.accuracy`), else None
    accuracy: dict | None = None


def _example_values(n: int, start: float, step: float) -> list[str]:
    return [repr(round(start + step * k, 6)) for k in range(n)]


def _default_set(model):
    """The model's default parameter set (for a spec or a vehicle file, the file's values) when
    it gives every parameter, else None."""
    import warnings

    from modelgen.model.params import PhysicalityWarning, load_parameter_set

    if not model.parameters or model.default_parameter_set is None:
        return None
    with warnings.catch_warnings():  # a thesis set as printed: documented, not news here
        warnings.simplefilter("ignore", PhysicalityWarning)
        try:
            pset = load_parameter_set(model.default_parameter_set, allow_unphysical=True)
            pset.vector_for(model)
        except ModelgenError:
            return None
    return pset


def _default_parameters(model, pset=None) -> tuple[str | None, list[str] | None]:
    """The model's own parameter values for the example main.c (``pset``, its default set,
    looked up when not given), with their source's name; (None, None) without a complete set."""
    pset = _default_set(model) if pset is None else pset
    if pset is None:
        return None, None
    source = Path(model.default_parameter_set).name
    return source, [repr(float(v)) for v in pset.vector_for(model)]


def _parameter_context(model, pset) -> dict:
    """The numpy module's ``PARAMETERS`` and ``DEFAULT_P`` as data: the parameter names, their
    values in ``pset`` (the default set; None without a complete one) as round-trip decimals."""
    source, values = _default_parameters(model, pset) if pset is not None else (None, None)
    if not model.parameters:
        values = []
    return {"names": [s.name for s in model.parameters], "default": values, "source": source}


def baked_name(model_name: str, parameter_set: str) -> str:
    """``<model>_<set>``: the module of a model with a parameter set baked in (the set's name,
    or its file's stem, with every character that is not a letter or digit made ``_``)."""
    stem = Path(parameter_set).stem if parameter_set.endswith(".toml") else parameter_set
    return f"{model_name}_{re.sub(r'[^A-Za-z0-9]', '_', stem)}"


def bake_parameters(model, parameter_set: str, allow_unphysical: bool = False):
    """The model with every parameter replaced by its value in ``parameter_set``, renamed
    :func:`baked_name`. A ModelgenError when the model has no parameters, the set is
    unknown, unphysical (unless ``allow_unphysical``) or lacks one of them."""
    from modelgen.model.params import parameters_for

    if not model.parameters:
        raise ModelgenError(f"model {model.name!r} has no parameters to bake")
    values = parameters_for(model, parameter_set, allow_unphysical)  # every one, or an error
    return bake_values(model, values, baked_name(model.name, parameter_set), parameter_set)


def bake_values(model, values, name: str, source: str):
    """The model with ``values`` (parameter name -> number) folded in as constants, named
    ``name``; ``source`` says where the values come from (in the description)."""
    check_module_name(name)
    # sympy distributes a number over a sum (2*(a + b) -> 2*a + 2*b): with the parameters
    # numbers, every M^-1 entry times a force would be spread over the force's terms
    # (fossen_6dof's rhs: 565 operations instead of 318)
    with distribute(False):
        baked = model.substitute_parameters(values)
    return baked.replace(
        name=name,
        default_parameter_set=None,
        description=f"{model.description} (parameters: {source})",
    )


def render_module(kind: str, name: str, programs, *, config: CConfig, origin: str,
                  input_hash: str, templates: Path | None = None, folder: str | None = None,
                  defines=(), main_c: str | None = None, stateful: dict | None = None,
                  staged=None, staged_data: dict | None = None,
                  prepared=None, notes=(), parameters: dict | None = None,
                  backends: Sequence[str] | None = None
                  ) -> ModelOutput:  # fmt: skip
    """The files of one module (a ``kind`` ``"model"``, ``"controller"``, ...) from its
    programs: every backend's of ``backends`` (names of :data:`~modelgen.codegen.backends.
    BACKENDS`, in registry order; None: :func:`~modelgen.codegen.backends.build_backends`),
    the C header and source as ``config`` says (with ``main_c`` as ``main.c``), paths under
    ``folder`` (None: bare file names). ``stateful`` (a controller's
    :func:`_stateful_context`) adds the state, init and step, ``staged``/``staged_data``
    (:func:`_staged`) the C step's private functions, ``prepared`` (a model's
    :func:`~modelgen.codegen.prepared.prepare_functions`) the prepared struct, ``notes``
    lines of the C header's banner, ``parameters`` (:func:`_parameter_context`) the numpy
    module's ``PARAMETERS`` and ``DEFAULT_P``. The
    functions' metadata are the C programs' counts: what a call costs (numpy's are in its
    module's docstrings). Errors name the module."""
    request = ModuleRequest(kind, name, programs, config, origin, input_hash, templates,
                            defines, stateful, staged, staged_data, prepared, notes,
                            main_c, parameters)  # fmt: skip
    files: dict[str, str] = {}
    try:
        for backend in resolve_backends(backends):
            files.update(get_backend(backend).generate(request))
    except ModelgenError as err:
        raise ModelgenError(f"{kind} {name!r}, {err}") from None
    if folder is not None:
        files = {f"{folder}/{k}": v for k, v in files.items()}
    meta = {p.name: {"ops": p.op_count.as_dict(), "temporaries": len(p.assignments),
                     "structural_zeros": p.structural_zeros} for p in programs}  # fmt: skip
    if prepared is not None:
        meta["prepare"] = {"ops": prepared.program.op_count.as_dict(),
                           "entries": prepared.n_entries}  # fmt: skip
    return ModelOutput(name, input_hash, files, meta)


def _named(where: str, make: Callable[[], T]) -> T:
    """``make()``, a failure raised as a ModelgenError that starts with ``where``."""
    try:
        return make()
    except ModelgenError as err:
        raise ModelgenError(f"{where}: {err}") from None
    except Exception as err:  # a sympy failure deep inside: still name the culprit
        raise ModelgenError(f"{where}: {type(err).__name__}: {err}") from None


def _model_functions(model) -> list:
    """The model's standard functions (``rhs_jac_u`` only with inputs), errors naming them."""
    return [_named(f"model {model.name!r}, function {fn_name!r}",
                   lambda n=fn_name: model_functions(model, (n,))[0])
            for fn_name in standard_function_names(model)]  # fmt: skip


def _model_programs(name: str, functions, collect: bool = False) -> tuple:
    """The prepared parameters (or None) and the C programs of a model's functions: the C
    functions take the prepared struct; numpy's call prepare(p) and keep taking p. ``collect``
    combines each monomial's coefficients into one entry (``CConfig.combine_coefficients``)."""
    try:
        prepared = (_combined(functions) if collect
                    else prepare_functions(functions))  # fmt: skip
        rewritten = prepared[1] if prepared is not None else functions
        c_programs = [_named(f"function {fn.name!r}", lambda f=fn: build_program(f))
                      for fn in rewritten]  # fmt: skip
    except ModelgenError as err:
        raise ModelgenError(f"model {name!r}, {err}") from None
    return (prepared[0] if prepared is not None else None), c_programs


def _combined(functions):
    """:func:`prepare_functions` with ``collect`` over the functions that are not Jacobians of
    ``rhs``; the Jacobians then differentiate the collected ``rhs``, so that their entries use
    its combined coefficients (a Jacobian derived on the rhs's CSE DAG would keep the
    cancellation spread over its intermediates)."""
    base = [f for f in functions if f.name not in JACOBIANS]
    result = prepare_functions(base, collect=True)
    if result is None:
        return None
    prepared, rewritten = result
    by_name = {f.name: f for f in rewritten}
    out = tuple(jacobian_of_rhs(by_name[RHS], f) if f.name in JACOBIANS else by_name[f.name]
                for f in functions)  # fmt: skip
    return prepared, out


def _model_main(model, functions, origin: str, config: CConfig,
                templates: Path | None, pset=None) -> str:  # fmt: skip
    """The example ``main.c`` of a model: every function on example inputs and, when the
    model has a complete default set ``pset``, its parameter values."""
    name = model.name
    inputs_ctx = []
    p_source, p_values = _default_parameters(model, pset)
    for a in functions[0].inputs:
        start, step = {"x": (0.1, 0.05), "u": (1.0, 0.5), "d": (0.0, 0.0)}.get(a.name, (1.5, 0.25))
        values = _example_values(a.size, start, step)
        if a.name == "p" and p_values is not None:
            values = p_values
        values = [v + config.suffix for v in values]
        inputs_ctx.append({"name": a.name, "size": a.size, "init": values})
    fn_ctx, outs = [], []
    for fn in functions:
        (o,) = fn.outputs
        var = f"{fn.name}_out"
        outs.append({"var": var, "size": o.size})
        fn_ctx.append({"name": fn.name, "c_name": f"{name}_{fn.name}",
                       "args": ["&prm" if a["name"] == "p" else a["name"] for a in inputs_ctx],
                       "out_var": var, "out_size": o.size})  # fmt: skip
    return render(
        MAIN_TEMPLATE,
        {
            "module": name, "banner": {"origin": origin, "input_hash": model.content_hash},
            "template": MAIN_TEMPLATE, "inputs": inputs_ctx, "outputs": outs, "functions": fn_ctx,
            "real": f"{name}_real", "has_p": bool(model.parameters), "p_source": p_source,
        },
        templates,
    )  # fmt: skip


def render_model(model, config: CConfig = DEFAULT_CONFIG, templates: Path | None = None,
                 measure: bool = False, backends: Sequence[str] | None = None
                 ) -> ModelOutput:  # fmt: skip
    """Generate every file of one model in memory (paths under ``<model>/``), as ``config``
    says. Errors name the model and the function. A ``"baked"`` config takes a model whose
    parameters :func:`bake_parameters` substituted. Where the real type has 32 bits, a value
    outside its range is an error (:mod:`modelgen.codegen.floatrange`); ``measure`` adds a
    float build's precision report (:mod:`modelgen.codegen.accuracy`); ``backends`` as for
    :func:`render_module`."""
    name = model.name
    check_module_name(name)
    if config.parameters == "baked" and model.parameters:
        raise ModelgenError(f"model {name!r} still has {len(model.parameters)} parameter(s): "
                            "a baked build takes the model bake_parameters made")  # fmt: skip
    origin = f"model {name}"
    functions = _model_functions(model)
    prepared, c_programs = _model_programs(name, functions, config.combine_coefficients)
    pset = _default_set(model)
    if config.real_bytes == 4:
        check_model(model, prepared, c_programs, pset, wide_prepare=config.wide_prepare)
    defines = [
        ("N_STATES", model.n_states),
        ("N_INPUTS", model.n_inputs),
        ("N_DISTURBANCES", model.n_disturbances),
        ("N_PARAMETERS", len(model.parameters)),
        ("N_OUTPUTS", model.n_outputs),
    ]
    fast = _fast_sites(model, functions, pset, config.fast_math)
    if fast is not None:
        config = replace(config, fast_calls=tuple((f, str(s.call)) for f, sites in fast.items()
                                                  for s in sites if s.fast))  # fmt: skip
    main_c = _model_main(model, functions, origin, config, templates, pset)
    out = render_module("model", name, c_programs, config=config, origin=origin,
                        input_hash=model.content_hash, templates=templates, folder=name,
                        defines=defines, main_c=main_c, prepared=prepared,
                        parameters=_parameter_context(model, pset),
                        notes=_fast_notes(fast, config.fast_math),
                        backends=backends)  # fmt: skip
    for fn_name, sites in (fast or {}).items():
        out.functions[fn_name]["fast_math"] = {
            "budget": config.fast_math,
            "sites": [s.as_dict() for s in sites],
        }
    if measure and config.precision == "float":
        out.accuracy = _model_accuracy(model, functions, pset, out)
    return out


def _fast_sites(model, functions, pset, budget: float | None) -> dict | None:
    """Per function, its call sites with their fast-math choice (:mod:`modelgen.codegen.
    fastmath.budget`), at the precision report's box; None without a budget."""
    from modelgen.codegen.fastmath.budget import function_sites, unmeasured_sites

    if budget is None:
        return None
    values = pset.vector_for(model) if pset is not None else None
    box = model_box(model, functions, values, Path(model.default_parameter_set or "").name)
    if box is None:
        why = "the model has no complete default parameter set to bound the derivatives at"
        return {fn.name: unmeasured_sites(fn, why) for fn in functions}
    return {fn.name: _named(f"model {model.name!r}, function {fn.name!r}, fast math",
                            lambda f=fn: function_sites(f, box, budget))
            for fn in functions}  # fmt: skip


def _fast_notes(fast: dict | None, budget: float | None) -> list[str]:
    """The header banner's lines on the fast-math choices (none without a budget)."""
    if fast is None:
        return []
    lines = [
        f"Fast math, budget {budget:g}: a relative error of each output entry (to its",
        "largest magnitude over the precision report's box); each call site's choice and its",
        "first-order propagated bound. A function also returns 1 when a certified function's",
        "argument left its domain (its result is then saturated, outside that bound):",
    ]
    for fn_name, sites in fast.items():
        lines += [f"  {fn_name}: {s.call} -> "
                  + (f"modelgen_fm_{s.function}f, bound {s.bound:.3g}" if s.fast
                     else f"libm ({s.reason})") for s in sites]  # fmt: skip
    return lines


def _model_accuracy(model, functions, pset, out: ModelOutput) -> dict:
    """The float precision report of a rendered model, at its default parameter values."""
    values = pset.vector_for(model) if pset is not None else None
    source = Path(model.default_parameter_set or "").name
    box = model_box(model, functions, values, source)
    if box is None:
        return not_measured(f"model {model.name!r} has {len(model.parameters)} parameters and "
                            "no complete default parameter set to measure at")  # fmt: skip
    return _named(
        f"model {model.name!r}, accuracy",
        lambda: measure_module(model.name, out.files, functions, box),
    )


def _stateful_context(ctrl, method, suffix: str, policy=None) -> dict | None:
    """The ``*_state_t`` / ``*_params_t`` / ``*_init`` / ``*_step`` of a controller with state
    blocks, as data for the templates (which hold the C and Python syntax): its signals,
    blocks, parameters, the argument sources of the output law and of every block's
    right-hand side, the integrator's stages (coefficients as shortest round-trip decimals;
    ``suffix`` is the C literal suffix of the real type) and the step's fault policy
    (:func:`~modelgen.codegen.faults.policy_context`; ``policy`` None: the kind's default)."""
    from modelgen.codegen.faults import policy_context
    from modelgen.controllers.base import (
        CONTROL_FUNCTION,
        derivative_function,
        initial_value_field,
    )

    blocks = ctrl.state_blocks
    if not blocks:
        return None
    kinds = {s.arg.name: "signal" for s in ctrl.signals}
    kinds.update({b.name: "state" for b in blocks})
    kinds.update({a.name: "param" for a in ctrl.parameters})
    args = [{"name": a.name, "kind": kinds[a.name]} for a in ctrl.arguments()]
    return {
        "signals": [{"name": s.arg.name, "size": s.arg.size} for s in ctrl.signals],
        "blocks": [
            {
                "name": b.name,
                "size": b.size,
                "doc": b.arg.doc,
                "initial": initial_value_field(b.name),
            }
            for b in blocks
        ],
        "params": [{"name": a.name, "size": a.size, "doc": a.doc} for a in ctrl.parameters],
        "output": {"name": ctrl.output.name, "size": ctrl.output.size},
        "control": CONTROL_FUNCTION,
        "control_args": args,
        "rhs": [
            {
                "function": derivative_function(b.name),
                "block": b.name,
                "args": args,
                "size": b.size,
                "matrix": b.arg.layout == "matrix",
            }
            for b in blocks
        ],
        "suffix": suffix,
        "faults": policy_context(
            ctrl, policy if policy is not None else ctrl.fault_policy(), suffix
        ),
        "staged": None,  # filled by render_controller_module (modelgen.codegen.staged)
        **integrator_context(method),
    }


#: On a target with little RAM, a step whose stage arrays ((stages + 1) x the blocks' reals)
#: take more than this part of it keeps its per-function calls: the fused stage's frame comes
#: on top of the arrays (thesis_5_7_neuro_fuzzy, 172 reals of blocks: 3.4 KB of arrays, and
#: its staged RK4 step overran the ATmega2560's 8 KB in bench/avr.py's firmware).
STAGED_RAM_SHARE = 0.25


def _staged(functions, programs, stateful: dict | None, method,
            config: CConfig = DEFAULT_CONFIG):  # fmt: skip
    """The staged form of ``*_step`` (:mod:`modelgen.codegen.staged`) and its template data,
    or (None, None): when it has nothing to hoist, when it would not save operations per step
    over the per-function calls, or when its stage arrays take too much of a small target's
    RAM (:data:`STAGED_RAM_SHARE`, ``config``'s target and real type)."""
    from modelgen.codegen.staged import staged_step

    if stateful is None:
        return None, None
    ram = config.platform.ram_bytes
    reals = (method.stages + 1) * sum(b["size"] for b in stateful["blocks"])
    if ram is not None and reals * config.real_bytes > STAGED_RAM_SHARE * ram:
        return None, None
    blocks = [b["name"] for b in stateful["blocks"]]
    staged = staged_step(
        functions, blocks, [r["function"] for r in stateful["rhs"]], stateful["control"]
    )
    if staged is None:
        return None, None
    ops = {p.name: p.op_count.total for p in programs}
    plain = ops[stateful["control"]] + method.stages * sum(
        ops[r["function"]] for r in stateful["rhs"]
    )
    later = staged.stage.op_count.total * (method.stages - 1)
    if staged.invariants.op_count.total + staged.first.op_count.total + later >= plain:
        return None, None
    kinds = {a["name"]: a["kind"] for a in stateful["control_args"]}
    data = {
        "n_inv": staged.n_invariants,
        "invariants": staged.invariants.name,
        "first": staged.first.name,
        "stage": staged.stage.name,
        "invariant_args": [{"name": n, "kind": kinds[n]} for n in staged.invariant_inputs],
        "args": [{"name": n, "kind": kinds[n]} for n in staged.stage_inputs],
        "outputs": list(staged.outputs),
    }
    return staged, data


def integrator_context(method) -> dict:
    """A tableau as data for the templates: ``stages`` (index, nonzero ``a`` terms), ``final``
    (the nonzero ``b`` terms) and ``integrator`` (name, title, order, stage count);
    coefficients as shortest round-trip decimals."""
    stages = [
        {
            "index": k + 1,
            "terms": [{"k": j + 1, "coef": repr(float(c))} for j, c in enumerate(row) if c],
        }
        for k, row in enumerate(method.a)
    ]
    return {
        "stages": stages,
        "final": [{"k": j + 1, "coef": repr(float(c))} for j, c in enumerate(method.b) if c],
        "integrator": {
            "name": method.name,
            "title": method.title,
            "order": method.order,
            "stages": method.stages,
        },
    }


def _programs(name: str, functions) -> list:
    """The programs of a controller's (or any) functions, errors naming the function."""
    return [_named(f"controller {name!r}, function {fn.name!r}", lambda f=fn: build_program(f))
            for fn in functions]  # fmt: skip


def _controller_defines(ctrl, functions) -> list[tuple[str, int]]:
    from modelgen.controllers.base import Role

    defines = []
    plant = [s for s in ctrl.signals if s.role is Role.PLANT_STATE]
    if plant:
        defines.append(("N_STATES", plant[0].arg.size))
    defines.append(("N_INPUTS", ctrl.output.size))
    sizes: dict[str, int] = {}
    for fn in functions:
        for a in fn.inputs:
            sizes.setdefault(a.name, a.size)
    return defines + [(f"{nm.upper()}_SIZE", size) for nm, size in sizes.items()]


def _controller_main(
    name: str,
    ctrl,
    functions,
    stateful: dict | None,
    origin: str,
    input_hash: str,
    suffix: str,
    templates: Path | None,
) -> str:
    examples = ctrl.example_inputs()
    inputs: dict[str, dict] = {}
    for fn in functions:
        for a in fn.inputs:
            inputs.setdefault(
                a.name,
                {
                    "name": a.name,
                    "size": a.size,
                    "init": [f"{float(v)!r}{suffix}" for v in examples[a.name]],
                },
            )
    fn_ctx = [
        {
            "name": fn.name,
            "c_name": f"{name}_{fn.name}",
            "inputs": [a.name for a in fn.inputs],
            "out_var": f"{fn.name}_out",
            "out_size": fn.outputs[0].size,
        }
        for fn in functions
    ]
    return render(
        CONTROLLER_MAIN_TEMPLATE,
        {
            "module": name,
            "banner": {"origin": origin, "input_hash": input_hash},
            "template": CONTROLLER_MAIN_TEMPLATE,
            "inputs": list(inputs.values()),
            "functions": fn_ctx,
            "real": f"{name}_real",
            "stateful": stateful,
            "dt": "0.001" + suffix,
            "signals": [s.arg.name for s in ctrl.signals],
            "parameters": [a.name for a in ctrl.parameters],
        },
        templates,
    )


def render_functions(
    name: str,
    functions,
    origin: str,
    config: CConfig = DEFAULT_CONFIG,
    templates: Path | None = None,
) -> dict[str, str]:
    """The C header and source and the numpy module of any SymbolicFunctions (e.g. a
    scenario's reference generator), ``{file name: text}``."""
    programs = _programs(name, functions)
    return render_module(
        "module",
        name,
        programs,
        config=config,
        origin=origin,
        input_hash=functions_hash(functions),
        templates=templates,
    ).files


def render_controller(
    recipe: ControllerRecipe,
    config: CConfig = DEFAULT_CONFIG,
    templates: Path | None = None,
    measure: bool = False,
    backends: Sequence[str] | None = None,
) -> ModelOutput:
    """Generate every file of one controller module in memory (paths under
    ``controllers/<module>/``), as ``config`` says (its integrator gives ``*_step``). Errors
    name the module and the function. ``measure`` adds a float build's precision report;
    ``backends`` as for :func:`render_module`."""
    name = recipe.module
    try:
        ctrl = controller_structure(recipe)
        functions = controller_functions(recipe)
        policy = recipe_policy(recipe)
    except ModelgenError as err:
        raise ModelgenError(f"controller {name!r}: {err}") from None
    return render_controller_module(name, ctrl, functions, recipe.origin, config, templates,
                                    measure, policy, backends)  # fmt: skip


#: The header note of a controller without state (lines): where its fault policy lives.
STATELESS_NOTE = (
    "Fault policy: none in this module. The law has no state, so no memory to hold an output",
    "in: its functions are pure (status 1 for a non-finite input or output, as every",
    'function\'s). The loop that calls it holds the fault policy (docs/security.md, "Faults"):',
    "the loop driver's sampled-data method does; a firmware that calls *_control must validate",
    "the measurement and hold the last good output itself.",
)


def render_controller_module(name: str, ctrl, functions, origin: str,
                             config: CConfig = DEFAULT_CONFIG, templates: Path | None = None,
                             measure: bool = False, policy=None,
                             backends: Sequence[str] | None = None) -> ModelOutput:  # fmt: skip
    """The files of controller module ``name`` from a Controller (its structure) and its
    SymbolicFunctions: header, source, numpy module, example ``main.c``; ``measure``: with a
    float build's precision report, sampled around the example inputs; ``policy``: its
    step's fault policy (None: the kind's default, :meth:`~modelgen.controllers.base.
    Controller.fault_policy`); ``backends`` as for :func:`render_module`."""
    method = tableau(config.integrator)
    programs = _programs(name, functions)
    if config.real_bytes == 4:
        check_constants(f"controller {name!r}", programs)
    policy = ctrl.fault_policy() if policy is None else policy
    try:
        stateful = _stateful_context(ctrl, method, config.suffix, policy)
    except ModelgenError as err:
        raise ModelgenError(f"controller {name!r}, {err}") from None
    input_hash = module_input_hash(functions, ctrl, method.name, policy)
    origin = origin + (f"; *_step: {method.title}" if stateful else "")
    try:
        staged, staged_data = _staged(functions, programs, stateful, method, config)
    except ModelgenError as err:
        raise ModelgenError(f"controller {name!r}, {err}") from None
    main_c = _controller_main(name, ctrl, functions, stateful, origin, input_hash, config.suffix,
                              templates)  # fmt: skip
    out = render_module("controller", name, programs, config=config, origin=origin,
                        input_hash=input_hash, templates=templates,
                        folder=f"{CONTROLLERS_DIR}/{name}",
                        defines=_controller_defines(ctrl, functions), main_c=main_c,
                        stateful=stateful, staged=staged, staged_data=staged_data,
                        notes=() if stateful else STATELESS_NOTE,
                        backends=backends)  # fmt: skip
    if measure and config.precision == "float":
        box = controller_box(ctrl.example_inputs())
        out.accuracy = _named(
            f"controller {name!r}, accuracy",
            lambda: measure_module(name, out.files, functions, box),
        )
    return out
