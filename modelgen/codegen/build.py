"""`modelgen build`: the build plan, the content-hash cache, atomic writes, the manifest, --check.

The output folder (``generated/`` by default) holds, per model ``M``::

    M/M.h  M/M.c      C99 header and source (the standard functions, see codegen.standard)
    M/M.py            the numpy module
    M/main.c          an example calling every function

per controller module ``C`` of :func:`modelgen.codegen.controllers.build_targets`
(only in a whole build; a ``--model`` build keeps the controllers already in the folder)::

    controllers/C/C.h  controllers/C/C.c  controllers/C/C.py  controllers/C/main.c

and at the top ``modelgen.cmake`` and ``modelgen.mk`` (build fragments listing the sources) and
``manifest.json`` (tool and library versions, input hashes, per-file SHA-256, op counts). No
generated file except the manifest contains a version or a timestamp, so equal inputs give
byte-identical files.

The build is computed in memory first. If nothing differs from the folder on disk, nothing is
written. Otherwise the new tree is written into a temporary sibling folder (unchanged files are
hard-linked, so they keep their inode and time stamp) and swapped in: one atomic exchange of
the two folders on Linux (``renameat2`` with ``RENAME_EXCHANGE``), elsewhere (or on a file
system without it) two renames with a short window in which the folder is absent. A failure
before the swap leaves the previous folder untouched.

Caching (``$MODELGEN_CACHE_DIR``, else ``.modelgen-cache/`` at the repository root, else
``~/.cache/modelgen`` when installed):
a *recipe key* (model name or spec file contents, the model layer's source, sympy and modelgen
versions) maps to the model's ``content_hash`` without deriving it; an *output key*
(``content_hash``, the code generator's source, the templates, the precision) maps to the rendered
files. So a rebuild with unchanged inputs neither derives nor renders anything. A controller's
output key covers the controllers, analysis and model layers' sources, the code generator, the
templates and the precision.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import shutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from sympy.core.parameters import distribute

from modelgen import __version__
from modelgen.codegen import outdir
from modelgen.codegen.c import MAIN_TEMPLATE, generate_c
from modelgen.codegen.controllers import (
    CONTROLLERS_DIR,
    ControllerRecipe,
    build_targets,
    controller_functions,
    controller_structure,
    functions_hash,
    module_input_hash,
)
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR, tableau
from modelgen.codegen.names import check_module_name
from modelgen.codegen.numpy import generate_numpy
from modelgen.codegen.prepared import prepare_functions
from modelgen.codegen.program import build_program
from modelgen.codegen.standard import STANDARD_FUNCTIONS, model_functions
from modelgen.codegen.targets import DEFAULT_TARGET, get_target, measure_module
from modelgen.codegen.templating import render, templates_hash
from modelgen.errors import ModelgenError
from modelgen.resources import repository_root

__all__ = [
    "BuildOptions",
    "BuildResult",
    "ModelOutput",
    "render_model",
    "bake_parameters",
    "bake_values",
    "baked_name",
    "render_controller",
    "render_functions",
    "render_controller_module",
    "plan_build",
    "run_build",
    "check_build",
    "stale_files",
    "write_tree",
    "integrator_context",
    "default_out_dir",
    "default_cache_dir",
]

MANIFEST = "manifest.json"
CMAKE_TEMPLATE = "c/modelgen.cmake.jinja"
MAKE_TEMPLATE = "c/modelgen.mk.jinja"
CONTROLLER_MAIN_TEMPLATE = "c/controller_main.c.jinja"
#: The template folders a build of ``generated/`` renders from (its manifest's templates hash).
BUILD_TEMPLATE_FOLDERS = ("c", "numpy")
_PACKAGE = Path(__file__).resolve().parents[1]

Progress = Callable[[str, str], None]  # (model, stage) -> None


def default_out_dir() -> Path:
    """``generated/`` at the repository root, or ``./generated`` when installed from a wheel."""
    root = repository_root()
    return (root / "generated") if root is not None else Path.cwd() / "generated"


def default_cache_dir() -> Path:
    """``$MODELGEN_CACHE_DIR`` if set, else ``.modelgen-cache/`` at the repository root, else
    ``$XDG_CACHE_HOME/modelgen`` (``~/.cache/modelgen``)."""
    if os.environ.get("MODELGEN_CACHE_DIR"):
        return Path(os.environ["MODELGEN_CACHE_DIR"])
    root = repository_root()
    if root is not None:
        return root / ".modelgen-cache"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "modelgen"


@dataclass(frozen=True)
class BuildOptions:
    """What to build. ``models`` holds catalog names or spec paths (empty: the whole catalog).

    ``controllers`` holds controller module names of
    :func:`~modelgen.codegen.controllers.build_targets`; None means all of them in a whole
    build (no ``models``) and none in a partial one (which keeps those already in the folder).
    ``integrator`` is the fixed-step method of every controller's ``*_step``
    (:mod:`modelgen.codegen.integrators`). ``bake_params`` (a parameter set's name or file)
    folds that set into each model as constants, written as ``<model>_<set>/`` (the
    :func:`baked_name`) beside the runtime-parameter models, which stay in the folder; it
    builds no controllers (``allow_unphysical`` as for every parameter set). ``target``
    (:mod:`modelgen.codegen.targets`): a cross target's build is compiled with its compiler
    and the manifest records each function's flash and stack.
    """

    out_dir: Path
    models: tuple[str, ...] = ()
    controllers: tuple[str, ...] | None = None
    precision: str = "double"
    templates: Path | None = None
    use_cache: bool = True
    cache_dir: Path | None = None
    integrator: str = DEFAULT_INTEGRATOR
    bake_params: str | None = None
    allow_unphysical: bool = False
    target: str = DEFAULT_TARGET


@dataclass
class ModelOutput:
    """The rendered files of one model (paths relative to the output folder) and its metadata."""

    name: str
    input_hash: str
    files: dict[str, str]
    functions: dict[str, dict]
    from_cache: bool = False


@dataclass
class BuildResult:
    """What a build did: files written, files unchanged, files removed, per-model seconds."""

    out_dir: Path
    written: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    cached: list[str] = field(default_factory=list)


# -- hashing ---------------------------------------------------------------------------------
def _sha(data: bytes | str) -> str:
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def _tree_hash(*roots: Path, suffixes: tuple[str, ...] = ()) -> str:
    h = hashlib.sha256()
    for root in roots:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for f in files:
            if "__pycache__" in f.parts or (suffixes and f.suffix not in suffixes):
                continue
            h.update(f.as_posix().split("modelgen/")[-1].encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def _versions() -> dict[str, str]:
    out = {"modelgen": __version__, "python": platform.python_version()}
    for dist in ("sympy", "numpy", "jinja2", "casadi"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "absent"
    return out


def _generator_hash() -> str:
    """The code generator's own source: a change to it invalidates every cached output."""
    return _tree_hash(_PACKAGE / "codegen", _PACKAGE / "analysis" / "riccati.py", suffixes=(".py",))


def _model_layer_hash() -> str:
    return _tree_hash(_PACKAGE / "model", _PACKAGE / "errors.py")


def _controller_layer_hash() -> str:
    """The sources a controller module is derived from (controllers, analysis, model)."""
    return _tree_hash(_PACKAGE / "controllers", _PACKAGE / "analysis", _PACKAGE / "model",
                      suffixes=(".py",))




# -- cache -----------------------------------------------------------------------------------
class _Cache:
    def __init__(self, root: Path | None) -> None:
        self.root = root

    def get(self, kind: str, key: str) -> dict | None:
        if self.root is None:
            return None
        path = self.root / f"{kind}-{key}.json"
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None

    def put(self, kind: str, key: str, value: dict) -> None:
        if self.root is None:
            return
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            tmp = self.root / f".{kind}-{key}.{os.getpid()}.tmp"
            tmp.write_text(json.dumps(value, sort_keys=True))
            os.replace(tmp, self.root / f"{kind}-{key}.json")
        except OSError:
            pass  # a cache that cannot be written is only slower


# -- rendering one model ---------------------------------------------------------------------
def _example_values(n: int, start: float, step: float) -> list[str]:
    return [repr(round(start + step * k, 6)) for k in range(n)]


def _default_parameters(model) -> tuple[str | None, list[str] | None]:
    """The model's own parameter values for the example main.c (its default set, for a spec
    the spec's values), with their source's name; (None, None) without a complete set."""
    import warnings

    from modelgen.model.params import PhysicalityWarning, parameters_for

    if not model.parameters or model.default_parameter_set is None:
        return None, None
    with warnings.catch_warnings():  # a thesis set as printed: documented, not news here
        warnings.simplefilter("ignore", PhysicalityWarning)
        try:
            values = parameters_for(model, None, allow_unphysical=True)
        except ModelgenError:
            return None, None
    if any(v is None for v in values.values()):
        return None, None
    source = Path(model.default_parameter_set).name
    return source, [repr(float(v)) for v in values.values()]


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
    return baked.replace(name=name, default_parameter_set=None,
                         description=f"{model.description} (parameters: {source})")


def render_model(model, precision: str = "double", templates: Path | None = None,
                 target: str = DEFAULT_TARGET) -> ModelOutput:
    """Generate every file of one model in memory. Errors name the model and the function.
    ``target`` (:mod:`modelgen.codegen.targets`) is stated in a cross target's header."""
    name = model.name
    check_module_name(name)
    origin = f"model {name}"
    content_hash = model.content_hash
    functions = []
    names = [f for f in STANDARD_FUNCTIONS if f != "rhs_jac_u" or model.inputs]
    for fn_name in names:
        try:
            (fn,) = model_functions(model, (fn_name,))
            functions.append(fn)
        except ModelgenError as err:
            raise ModelgenError(f"model {name!r}, function {fn_name!r}: {err}") from None
        except Exception as err:  # a sympy failure deep inside: still name the culprit
            raise ModelgenError(
                f"model {name!r}, function {fn_name!r}: {type(err).__name__}: {err}"
            ) from None
    try:
        # The C functions take the prepared struct; numpy's call prepare(p) and keep taking p.
        prepared = prepare_functions(functions)
        rewritten = prepared[1] if prepared is not None else functions
        c_programs = []
        for fn in rewritten:
            try:
                c_programs.append(build_program(fn))
            except ModelgenError as err:
                raise ModelgenError(f"function {fn.name!r}: {err}") from None
            except Exception as err:  # a sympy failure deep inside: still name the culprit
                raise ModelgenError(f"function {fn.name!r}: {type(err).__name__}: {err}"
                                    ) from None  # fmt: skip
        defines = [
            ("N_STATES", model.n_states),
            ("N_INPUTS", model.n_inputs),
            ("N_DISTURBANCES", model.n_disturbances),
            ("N_PARAMETERS", len(model.parameters)),
            ("N_OUTPUTS", model.n_outputs),
        ]
        c_files = generate_c(
            name, c_programs, precision=precision, origin=origin, input_hash=content_hash,
            templates=templates, defines=defines,
            prepared=prepared[0] if prepared is not None else None,
            target_note=get_target(target).header_note(precision),
        )  # fmt: skip
        py_files = generate_numpy(
            name, c_programs, origin=origin, input_hash=content_hash, templates=templates,
            prepared=prepared[0] if prepared is not None else None,
        )
    except ModelgenError as err:
        raise ModelgenError(f"model {name!r}, {err}") from None
    real = f"{name}_real"
    inputs_ctx = []
    p_source, p_values = _default_parameters(model)
    for a in functions[0].inputs:
        start, step = {"x": (0.1, 0.05), "u": (1.0, 0.5), "d": (0.0, 0.0)}.get(a.name, (1.5, 0.25))
        values = _example_values(a.size, start, step)
        if a.name == "p" and p_values is not None:
            values = p_values
        if precision == "float":
            values = [v + "f" for v in values]
        inputs_ctx.append({"name": a.name, "size": a.size, "init": values})
    fn_ctx, outs = [], []
    for fn in functions:
        (o,) = fn.outputs
        var = f"{fn.name}_out"
        outs.append({"var": var, "size": o.size})
        fn_ctx.append({"name": fn.name, "c_name": f"{name}_{fn.name}",
                       "args": ["&prm" if a["name"] == "p" else a["name"] for a in inputs_ctx],
                       "out_var": var, "out_size": o.size})  # fmt: skip
    main_c = render(
        MAIN_TEMPLATE,
        {
            "module": name, "banner": {"origin": origin, "input_hash": content_hash},
            "template": MAIN_TEMPLATE, "inputs": inputs_ctx, "outputs": outs, "functions": fn_ctx,
            "real": real, "has_p": bool(model.parameters), "p_source": p_source,
        },
        templates,
    )  # fmt: skip
    files = {f"{name}/{k}": v for k, v in {**c_files, **py_files, "main.c": main_c}.items()}
    # The C programs' counts: what a call costs (numpy's are in its module's docstrings).
    meta = {
        p.name: {
            "ops": p.op_count.as_dict(),
            "temporaries": len(p.assignments),
            "structural_zeros": p.structural_zeros,
        }
        for p in c_programs
    }
    if prepared is not None:
        meta["prepare"] = {"ops": prepared[0].program.op_count.as_dict(),
                           "entries": prepared[0].n_entries}
    return ModelOutput(name, content_hash, files, meta)


def _stateful_context(ctrl, method, suffix: str) -> dict | None:
    """The ``*_state_t`` / ``*_params_t`` / ``*_init`` / ``*_step`` of a controller with state
    blocks, as data for the templates (which hold the C and Python syntax): its signals,
    blocks, parameters, the argument sources of the output law and of every block's
    right-hand side, and the integrator's stages (coefficients as shortest round-trip
    decimals; ``suffix`` is the C literal suffix of the real type)."""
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
        "blocks": [{"name": b.name, "size": b.size, "doc": b.arg.doc,
                    "initial": initial_value_field(b.name)} for b in blocks],
        "params": [{"name": a.name, "size": a.size, "doc": a.doc} for a in ctrl.parameters],
        "output": {"name": ctrl.output.name, "size": ctrl.output.size},
        "control": CONTROL_FUNCTION,
        "control_args": args,
        "rhs": [{"function": derivative_function(b.name), "block": b.name, "args": args,
                 "size": b.size, "matrix": b.arg.layout == "matrix"} for b in blocks],
        "suffix": suffix,
        "staged": None,  # filled by render_controller_module (modelgen.codegen.staged)
        **integrator_context(method),
    }


#: On a target with little RAM, a step whose stage arrays ((stages + 1) x the blocks' reals)
#: take more than this part of it keeps its per-function calls: the fused stage's frame comes
#: on top of the arrays (thesis_5_7_neuro_fuzzy, 172 reals of blocks: 3.4 KB of arrays, and
#: its staged RK4 step overran the ATmega2560's 8 KB in bench/avr.py's firmware).
STAGED_RAM_SHARE = 0.25


def _staged(functions, programs, stateful: dict | None, method, target: str = DEFAULT_TARGET,
            precision: str = "double"):  # fmt: skip
    """The staged form of ``*_step`` (:mod:`modelgen.codegen.staged`) and its template data,
    or (None, None): when it has nothing to hoist, when it would not save operations per step
    over the per-function calls, or when its stage arrays take too much of a small target's
    RAM (:data:`STAGED_RAM_SHARE`)."""
    from modelgen.codegen.staged import staged_step

    if stateful is None:
        return None, None
    tgt = get_target(target)
    reals = (method.stages + 1) * sum(b["size"] for b in stateful["blocks"])
    real_bytes = 4 if precision == "float" or tgt.double_bits == 32 else 8
    if tgt.ram_bytes is not None and reals * real_bytes > STAGED_RAM_SHARE * tgt.ram_bytes:
        return None, None
    blocks = [b["name"] for b in stateful["blocks"]]
    staged = staged_step(functions, blocks, [r["function"] for r in stateful["rhs"]],
                         stateful["control"])
    if staged is None:
        return None, None
    ops = {p.name: p.op_count.total for p in programs}
    plain = ops[stateful["control"]] + method.stages * sum(ops[r["function"]]
                                                           for r in stateful["rhs"])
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
    stages = [{"index": k + 1,
               "terms": [{"k": j + 1, "coef": repr(float(c))} for j, c in enumerate(row) if c]}
              for k, row in enumerate(method.a)]
    return {
        "stages": stages,
        "final": [{"k": j + 1, "coef": repr(float(c))} for j, c in enumerate(method.b) if c],
        "integrator": {"name": method.name, "title": method.title, "order": method.order,
                       "stages": method.stages},
    }


def _programs(name: str, functions) -> list:
    programs = []
    for fn in functions:
        try:
            programs.append(build_program(fn))
        except ModelgenError as err:
            raise ModelgenError(f"controller {name!r}, function {fn.name!r}: {err}") from None
        except Exception as err:  # a sympy failure deep inside: still name the culprit
            raise ModelgenError(f"controller {name!r}, function {fn.name!r}: "
                                f"{type(err).__name__}: {err}") from None
    return programs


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


def _controller_main(name: str, ctrl, functions, stateful: dict | None, origin: str,
                     input_hash: str, suffix: str, templates: Path | None) -> str:
    examples = ctrl.example_inputs()
    inputs: dict[str, dict] = {}
    for fn in functions:
        for a in fn.inputs:
            inputs.setdefault(a.name, {"name": a.name, "size": a.size,
                                       "init": [f"{float(v)!r}{suffix}" for v in examples[a.name]]})
    fn_ctx = [{"name": fn.name, "c_name": f"{name}_{fn.name}",
               "inputs": [a.name for a in fn.inputs], "out_var": f"{fn.name}_out",
               "out_size": fn.outputs[0].size} for fn in functions]
    return render(CONTROLLER_MAIN_TEMPLATE, {
        "module": name, "banner": {"origin": origin, "input_hash": input_hash},
        "template": CONTROLLER_MAIN_TEMPLATE, "inputs": list(inputs.values()),
        "functions": fn_ctx, "real": f"{name}_real", "stateful": stateful,
        "dt": "0.001" + suffix, "signals": [s.arg.name for s in ctrl.signals],
        "parameters": [a.name for a in ctrl.parameters],
    }, templates)


def render_functions(name: str, functions, origin: str, precision: str = "double",
                     templates: Path | None = None) -> dict[str, str]:
    """The C header and source and the numpy module of any SymbolicFunctions (e.g. a
    scenario's reference generator), ``{file name: text}``."""
    programs = _programs(name, functions)
    input_hash = functions_hash(functions)
    c_files = generate_c(name, programs, precision=precision, origin=origin,
                         input_hash=input_hash, templates=templates)
    py_files = generate_numpy(name, programs, origin=origin, input_hash=input_hash,
                              templates=templates)
    return {**c_files, **py_files}


def render_controller(recipe: ControllerRecipe, precision: str = "double",
                      templates: Path | None = None,
                      integrator: str = DEFAULT_INTEGRATOR,
                      target: str = DEFAULT_TARGET) -> ModelOutput:
    """Generate every file of one controller module in memory (paths under
    ``controllers/<module>/``). Errors name the module and the function."""
    name = recipe.module
    try:
        ctrl = controller_structure(recipe)
        functions = controller_functions(recipe)
    except ModelgenError as err:
        raise ModelgenError(f"controller {name!r}: {err}") from None
    return render_controller_module(name, ctrl, functions, recipe.origin, precision, templates,
                                    integrator, target)


def render_controller_module(name: str, ctrl, functions, origin: str,
                             precision: str = "double", templates: Path | None = None,
                             integrator: str = DEFAULT_INTEGRATOR,
                             target: str = DEFAULT_TARGET) -> ModelOutput:
    """The files of controller module ``name`` from a Controller (its structure) and its
    SymbolicFunctions: header, source, numpy module, example ``main.c``."""
    method = tableau(integrator)
    programs = _programs(name, functions)
    suffix = "f" if precision == "float" else ""
    stateful = _stateful_context(ctrl, method, suffix)
    input_hash = module_input_hash(functions, ctrl, method.name)
    origin = origin + (f"; *_step: {method.title}" if stateful else "")
    try:
        staged, staged_data = _staged(functions, programs, stateful, method, target, precision)
        c_stateful = stateful if stateful is None else {**stateful, "staged": staged_data}
        c_files = generate_c(name, programs, precision=precision, origin=origin,
                             input_hash=input_hash, templates=templates,
                             defines=_controller_defines(ctrl, functions), stateful=c_stateful,
                             target_note=get_target(target).header_note(precision),
                             staged=staged)
        py_files = generate_numpy(name, programs, origin=origin, input_hash=input_hash,
                                  templates=templates, stateful=stateful)
    except ModelgenError as err:
        raise ModelgenError(f"controller {name!r}, {err}") from None
    main_c = _controller_main(name, ctrl, functions, stateful, origin, input_hash, suffix,
                              templates)
    files = {f"{CONTROLLERS_DIR}/{name}/{k}": v
             for k, v in {**c_files, **py_files, "main.c": main_c}.items()}
    meta = {p.name: {"ops": p.op_count.as_dict(), "temporaries": len(p.assignments),
                     "structural_zeros": p.structural_zeros} for p in programs}
    return ModelOutput(name, input_hash, files, meta)


# -- the plan ----------------------------------------------------------------------------------
def _resolve_models(models: Sequence[str]) -> list[str]:
    from modelgen.model.catalog import model_file, model_names

    if not models:
        return list(model_names())
    known = set(model_names())
    for m in models:
        path = model_file(m)
        if path is None and m not in known:
            raise ModelgenError(f"unknown model {m!r}; known models: {', '.join(model_names())}")
        if path is not None and not path.is_file():
            raise ModelgenError(f"spec file {str(path)!r} does not exist")
    return list(dict.fromkeys(models))


def _model_output(
    spec: str, options: BuildOptions, cache: _Cache, tmpl_hash: str, gen_hash: str,
    model_hash: str, progress: Progress | None,
) -> ModelOutput:  # fmt: skip
    from modelgen.model.catalog import load_model, model_file

    versions = _versions()
    path = model_file(spec)
    # A file's content, not its name, keys the cache; "#model" picks one of a vehicle's models.
    source = spec if path is None else _sha(path.read_bytes())
    if path is not None and str(path) != spec:
        source = json.dumps([source, spec])
    bake = None
    if options.bake_params is not None:
        import warnings

        from modelgen.model.params import PhysicalityWarning, load_parameter_set

        # the set's values, not its name, key the cache (a user's file may change); its
        # warning, if any, comes once, from the baking
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PhysicalityWarning)
            pset = load_parameter_set(options.bake_params, options.allow_unphysical)
        bake = [options.bake_params, options.allow_unphysical, repr(pset)]
    recipe_key = _sha(json.dumps([source, model_hash, versions["sympy"], __version__, bake]))

    def output_key(content_hash: str) -> str:
        # The recipe key too: the example main.c holds the model's parameter values.
        return _sha(json.dumps([content_hash, recipe_key, gen_hash, tmpl_hash, options.precision,
                                options.target, versions["sympy"], __version__]))  # fmt: skip

    recipe = cache.get("recipe", recipe_key)
    if recipe is not None:
        hit = cache.get("output", output_key(recipe["input_hash"]))
        if hit is not None:
            return ModelOutput(hit["name"], hit["input_hash"], hit["files"], hit["functions"], True)
    if progress:
        progress(spec, "deriving")
    model = load_model(spec)
    if options.bake_params is not None:
        model = bake_parameters(model, options.bake_params, options.allow_unphysical)
    content_hash = model.content_hash
    cache.put("recipe", recipe_key, {"input_hash": content_hash})
    key = output_key(content_hash)
    hit = cache.get("output", key)
    if hit is not None:
        return ModelOutput(hit["name"], hit["input_hash"], hit["files"], hit["functions"], True)
    if progress:
        progress(spec, "generating")
    out = render_model(model, options.precision, options.templates, options.target)
    cache.put("output", key, {"name": out.name, "input_hash": out.input_hash,
                              "files": out.files, "functions": out.functions})  # fmt: skip
    return out


def _controller_output(
    recipe: ControllerRecipe, options: BuildOptions, cache: _Cache, tmpl_hash: str,
    gen_hash: str, layer_hash: str, progress: Progress | None,
) -> ModelOutput:  # fmt: skip
    versions = _versions()
    key = _sha(json.dumps([recipe.module, recipe.to_dict(), recipe.scenario_hash(), layer_hash,
                           gen_hash, tmpl_hash, options.precision, options.target,
                           options.integrator,
                           versions["sympy"], __version__]))  # fmt: skip
    hit = cache.get("controller", key)
    if hit is not None:
        return ModelOutput(hit["name"], hit["input_hash"], hit["files"], hit["functions"], True)
    if progress:
        progress(recipe.module, "generating")
    out = render_controller(recipe, options.precision, options.templates, options.integrator,
                            options.target)
    cache.put("controller", key, {"name": out.name, "input_hash": out.input_hash,
                                  "files": out.files, "functions": out.functions})  # fmt: skip
    return out


def _read_manifest(out_dir: Path) -> dict | None:
    try:
        return json.loads((out_dir / MANIFEST).read_text())
    except (OSError, ValueError):
        return None


def plan_build(
    options: BuildOptions, progress: Progress | None = None, seconds: dict | None = None
) -> tuple[dict[str, bytes], list[str]]:
    """The complete output tree in memory, ``{relative path: bytes}``, and the cached models."""
    import time

    if options.precision not in ("double", "float"):
        raise ModelgenError(f"precision must be 'double' or 'float', got {options.precision!r}")
    tableau(options.integrator)
    specs = _resolve_models(options.models)
    cache = _Cache((options.cache_dir or default_cache_dir()) if options.use_cache else None)
    tmpl_hash = templates_hash(options.templates, BUILD_TEMPLATE_FOLDERS)
    gen_hash, model_hash = _generator_hash(), _model_layer_hash()
    outputs: dict[str, ModelOutput] = {}
    cached = []
    for spec in specs:
        t0 = time.perf_counter()
        out = _model_output(spec, options, cache, tmpl_hash, gen_hash, model_hash, progress)
        if seconds is not None:
            seconds[out.name] = time.perf_counter() - t0
        if out.name in outputs:
            raise ModelgenError(f"two of the requested models are named {out.name!r}")
        outputs[out.name] = out
        if out.from_cache:
            cached.append(out.name)
        if progress:
            progress(spec, "done")

    # Controllers are part of a whole build; a partial build (--model) keeps the ones on disk.
    ctrl_outputs: dict[str, ModelOutput] = {}
    wanted = options.controllers
    targets = build_targets()
    if wanted is None:
        wanted = () if options.models or options.bake_params is not None else tuple(targets)
    for module in wanted:
        if module not in targets:
            raise ModelgenError(f"unknown controller {module!r}; known controllers: "
                                + ", ".join(targets))
    if wanted:
        layer_hash = _controller_layer_hash()
        for module in dict.fromkeys(wanted):
            recipe = targets[module]
            t0 = time.perf_counter()
            out = _controller_output(recipe, options, cache, tmpl_hash, gen_hash, layer_hash,
                                     progress)
            if seconds is not None:
                seconds[f"{CONTROLLERS_DIR}/{module}"] = time.perf_counter() - t0
            ctrl_outputs[module] = out
            if out.from_cache:
                cached.append(f"{CONTROLLERS_DIR}/{module}")
            if progress:
                progress(module, "done")

    tree: dict[str, bytes] = {}
    manifest_models: dict[str, dict] = {}
    manifest_ctrls: dict[str, dict] = {}
    # A partial build (--model) keeps the other models (and the controllers) in the folder.
    partial = options.models or options.controllers is not None or options.bake_params
    previous = _read_manifest(options.out_dir) if partial else None
    if previous:
        for section, done, target in (("models", outputs, manifest_models),
                                      ("controllers", ctrl_outputs, manifest_ctrls)):
            for name, entry in previous.get(section, {}).items():
                if name in done:
                    continue
                for rel in entry.get("files", {}):
                    path = options.out_dir / rel
                    if path.is_file():
                        tree[rel] = path.read_bytes()
                target[name] = entry
    for done, target in ((outputs, manifest_models), (ctrl_outputs, manifest_ctrls)):
        for name, out in done.items():
            files = {rel: text.encode() for rel, text in out.files.items()}
            tree.update(files)
            target[name] = {
                "input_hash": out.input_hash,
                "precision": options.precision,
                "templates_hash": tmpl_hash,
                "functions": out.functions,
                "files": {rel: _sha(data) for rel, data in sorted(files.items())},
            }
            if target is manifest_ctrls:
                target[name]["recipe"] = targets[name].to_dict()
                target[name]["integrator"] = options.integrator
    manifest_fw = _firmware(options, bool(partial), previous, tree)
    models = sorted(manifest_models)
    ctrls = sorted(manifest_ctrls)
    modules = ([{"dir": m, "name": m} for m in models]
               + [{"dir": f"{CONTROLLERS_DIR}/{c}", "name": c} for c in ctrls])
    target = get_target(options.target)
    ctx = {"models": models, "controllers": ctrls, "modules": modules,
           "target": {"name": target.name, "cc": target.compiler,
                      "flags": " ".join(target.flags) if target.cross else ""}}  # fmt: skip
    top = {
        "modelgen.cmake": render(CMAKE_TEMPLATE, {**ctx, "template": CMAKE_TEMPLATE},
                                 options.templates),  # fmt: skip
        "modelgen.mk": render(MAKE_TEMPLATE, {**ctx, "template": MAKE_TEMPLATE},
                              options.templates),  # fmt: skip
    }
    for rel, text in top.items():
        tree[rel] = text.encode()
    manifest = {
        "generator": "modelgen build",
        "tools": _versions(),
        "models": {m: manifest_models[m] for m in models},
        "controllers": {c: manifest_ctrls[c] for c in ctrls},
        **({"firmware": manifest_fw} if manifest_fw else {}),
        "files": {rel: _sha(tree[rel]) for rel in sorted(top)},
        "target": {"name": target.name, "compiler": target.compiler, "flags": list(target.flags)},
    }
    if target.cross:
        manifest["sizes"] = _measure_sizes(target, tree, modules, options.precision)
    tree[MANIFEST] = (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()
    tree[outdir.MARKER] = outdir.marker_bytes()
    return tree, cached


def _firmware(options: BuildOptions, partial: bool, previous: dict | None,
              tree: dict[str, bytes]) -> dict:  # fmt: skip
    """The firmware modules (:mod:`modelgen.codegen.firmware`, always float) into ``tree``: a
    whole build renders them, a partial one keeps those on disk. Returns their manifest."""
    from modelgen.codegen.firmware import FIRMWARE_MODULE, firmware_hash, render_firmware

    if partial:
        kept = (previous or {}).get("firmware", {})
        for entry in kept.values():
            for rel in entry.get("files", {}):
                path = options.out_dir / rel
                if path.is_file():
                    tree[rel] = path.read_bytes()
        return kept
    files = {rel: text.encode() for rel, text in render_firmware(options.templates).items()}
    tree.update(files)
    return {FIRMWARE_MODULE: {"input_hash": firmware_hash(), "precision": "float",
                              "files": {rel: _sha(d) for rel, d in sorted(files.items())}}}


def _measure_sizes(target, tree: dict[str, bytes], modules: list[dict], precision: str
                   ) -> dict[str, dict]:  # fmt: skip
    """Flash and stack per function of every module, compiled for a cross target (they depend
    on the compiler's version, so ``--check`` leaves them out, as the tool versions)."""
    import tempfile

    sizes = {}
    with tempfile.TemporaryDirectory(prefix="modelgen-target-") as tmp:
        for m in modules:
            folder = Path(tmp) / m["dir"]
            folder.mkdir(parents=True, exist_ok=True)
            for ext in (".c", ".h"):
                rel = f"{m['dir']}/{m['name']}{ext}"
                (folder / f"{m['name']}{ext}").write_bytes(tree[rel])
            sizes[m["name"]] = measure_module(target, folder, m["name"], precision)
    return sizes


def _disk_files(out_dir: Path) -> set[str]:
    if not out_dir.is_dir():
        return set()
    return {
        p.relative_to(out_dir).as_posix()
        for p in out_dir.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }


def _comparable_manifest(data: bytes) -> dict | None:
    try:
        m = json.loads(data)
    except ValueError:
        return None
    m.pop("tools", None)  # versions may legitimately differ between machines
    m.pop("sizes", None)  # and so do the code sizes their compilers give
    return m


def stale_files(tree: dict[str, bytes], out_dir: Path) -> list[str]:
    """Paths whose content on disk differs from ``tree``, is missing, or is not in ``tree``."""
    stale = []
    for rel, data in sorted(tree.items()):
        path = out_dir / rel
        try:
            disk = path.read_bytes()
        except OSError:
            stale.append(f"{rel} (missing)")
            continue
        if rel == MANIFEST:
            if _comparable_manifest(disk) != _comparable_manifest(data):
                stale.append(rel)
        elif disk != data:
            stale.append(rel)
    for rel in sorted(_disk_files(out_dir) - set(tree)):
        stale.append(f"{rel} (not generated)")
    return stale


def check_build(options: BuildOptions, progress: Progress | None = None) -> list[str]:
    """Regenerate in memory and list the stale files in ``options.out_dir`` (empty: up to date)."""
    outdir.check_target(Path(options.out_dir))
    tree, _ = plan_build(options, progress)
    return stale_files(tree, options.out_dir)


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two existing paths (Linux ``renameat2(RENAME_EXCHANGE)``); False when
    the platform, libc or file system does not offer it (nothing was changed then)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]  # fmt: skip
    renameat2.restype = ctypes.c_int
    return renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def run_build(options: BuildOptions, progress: Progress | None = None) -> BuildResult:
    """Build into ``options.out_dir`` atomically (see the module docstring), only if the folder
    is modelgen's (:func:`.outdir.claim`), one build at a time (:func:`.outdir.lock`)."""
    out_dir = Path(options.out_dir)
    outdir.check_target(out_dir)
    with outdir.lock(out_dir):
        outdir.claim(out_dir)
        return _write_build(options, out_dir, progress)


def _write_build(options: BuildOptions, out_dir: Path, progress: Progress | None) -> BuildResult:
    result = BuildResult(out_dir)
    tree, result.cached = plan_build(options, progress, result.seconds)
    return write_tree(tree, out_dir, result)


def write_tree(tree: dict[str, bytes], out_dir: Path, result: BuildResult) -> BuildResult:
    """Make ``out_dir`` hold exactly ``tree`` (``{relative path: bytes}``): nothing is written
    when nothing differs, else a temporary sibling is filled (unchanged files hard-linked) and
    swapped in. The caller holds :func:`.outdir.lock` and has called :func:`.outdir.claim`."""
    existing = _disk_files(out_dir)
    changed = []
    for rel, data in tree.items():
        path = out_dir / rel
        try:
            same = path.read_bytes() == data
        except OSError:
            same = False
        (result.unchanged if same else changed).append(rel)
    result.removed = sorted(existing - set(tree))
    result.written = sorted(changed)
    if not changed and not result.removed:
        return result
    parent = out_dir.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = outdir.make_temp_dir(out_dir)
    except OSError as err:
        raise ModelgenError(f"cannot write the output folder {str(out_dir)!r}: {err}") from None
    try:
        for rel, data in tree.items():
            target = tmp / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            if rel in result.unchanged:
                try:
                    os.link(out_dir / rel, target)
                    continue
                except OSError:
                    pass
            target.write_bytes(data)
        if out_dir.exists() and _exchange(tmp, out_dir):
            shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the previous output
            return result
        old = None
        if out_dir.exists():
            old = parent / f".{out_dir.name}.old-{os.getpid()}"
            os.rename(out_dir, old)
        try:
            os.rename(tmp, out_dir)
        except OSError:
            if old is not None:
                os.rename(old, out_dir)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ModelgenError(f"cannot write the output folder {str(out_dir)!r}: {err}") from None
    return result

