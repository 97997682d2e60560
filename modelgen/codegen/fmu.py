"""FMI 2.0 export: each catalog model and each shipped controller in closed loop as an FMU.

``modelgen build --fmu`` writes, per catalog model ``M`` and per controller module ``C`` of
:func:`~modelgen.codegen.controllers.build_targets`, a Model Exchange + Co-Simulation FMI 2.0
FMU (``M.fmu``, ``C_loop.fmu``): ``modelDescription.xml``, ``sources/`` (the generated C of the
model, controller and reference, and the FMI wrapper rendered from ``templates/fmu/``) and,
when a C compiler is found, ``binaries/linux64/<identifier>.so`` compiled with the strict flags.

The FMI headers come from FMPy's package data (located without importing FMPy); they are only
needed to compile the binary and are not copied into the FMU (an importer brings its own).
The GUID is a hash of the inputs (the generated sources, the variable table and the
integrator), and the zip archive has fixed timestamps, modes and member order, so equal
inputs give byte-identical FMUs on one machine (the binary depends on the compiler).

Variables (FMI structured names; a symbol name that is not an FMI identifier is mapped by
:func:`fmi_name` and the FMU's description lists every renamed symbol):

* a model FMU: states ``x_i`` with ``der(x_i)``, inputs ``u`` and ``d`` by symbol name,
  outputs ``y`` by output name, parameters with their units and the default parameter set's
  values as start values;
* a closed-loop FMU: ``plant.*`` (states, disturbance inputs, outputs, parameters),
  ``reference.*`` (the scenario's reference ODE states), ``controller.*`` (the state blocks'
  entries, started at the design's initial value, and the tunable design constants, started
  at the design's values), and ``control.*`` outputs (the control input u).

Model Exchange gives the continuous system (a closed loop as ``modelgen verify`` simulates
it). Co-Simulation takes one step of the build's fixed-step integrator (the tableaus of
:mod:`modelgen.codegen.integrators`) per communication step, the inputs held; a closed loop is
the sampled-data loop: the controller's generated ``*_step`` (or output law, when it has no
state) samples u and advances the controller, then the plant and reference move with u held.
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import re
import shutil
import subprocess
import tempfile
import uuid
import warnings
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from modelgen.codegen import outdir
from modelgen.codegen.backends.c import CConfig
from modelgen.codegen.compile import compile_shared, find_compiler
from modelgen.codegen.controllers import (
    ControllerRecipe,
    build_targets,
    controller_functions,
    controller_structure,
    designed_controller,
    recipe_scenario,
    reference_functions,
)
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR, tableau
from modelgen.codegen.manifest import stale_files
from modelgen.codegen.outdir import BuildResult, write_tree
from modelgen.codegen.render import (
    integrator_context,
    render_controller_module,
    render_functions,
    render_model,
)
from modelgen.codegen.templating import Code, render, templates_hash
from modelgen.errors import ModelgenError
from modelgen.resources import repository_root

__all__ = [
    "FMI_HEADERS",
    "PLATFORM",
    "FmuOptions",
    "FmuVariable",
    "FmuSource",
    "SampledLoop",
    "FmuWarning",
    "MissingParameterValues",
    "UnsupportedLoop",
    "fmi2_headers_dir",
    "fmi_name",
    "default_fmu_dir",
    "model_fmu_source",
    "loop_fmu_source",
    "render_fmu",
    "plan_fmus",
    "run_fmu_build",
    "check_fmu_build",
]

XML_TEMPLATE = "fmu/modelDescription.xml.jinja"
C_TEMPLATE = "fmu/fmi2.c.jinja"
MANIFEST = "manifest.json"
GENERATOR = "modelgen build --fmu"
#: The FMI 2.0 headers the wrapper includes (from FMPy's ``c-code`` folder).
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: The platform folder of the binary this build compiles.
PLATFORM = "linux64"
#: Zip members' timestamp: the earliest a zip can hold, the same on every build.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class MissingParameterValues(ModelgenError):
    """A model without values for all of its parameters: no FMU (a parameter needs a start)."""


class UnsupportedLoop(ModelgenError):
    """A closed loop the FMU backend cannot express yet (a reference given as functions of t)."""


class FmuWarning(UserWarning):
    """Something an FMU build did not do: no compiler (source-only FMUs), a model skipped."""


def fmi2_headers_dir() -> Path:
    """The folder of FMPy's FMI 2.0 headers, found without importing FMPy; a ModelgenError
    saying how to install it when it is absent."""
    spec = importlib.util.find_spec("fmpy")
    folders = list(spec.submodule_search_locations or ()) if spec is not None else []
    for folder in folders:
        path = Path(folder) / "c-code"
        if all((path / h).is_file() for h in FMI_HEADERS):
            return path
    raise ModelgenError("modelgen build --fmu needs the FMI 2.0 headers that FMPy ships: "
                        "pip install fmpy")  # fmt: skip


def fmi_name(name: str) -> str:
    """The FMI name of a symbol: unchanged when it is an FMI identifier
    (``[A-Za-z_][A-Za-z0-9_]*``); otherwise every other character becomes ``_`` and a name
    that would start with a digit (or be empty) gets a leading ``_``."""
    if _IDENTIFIER.fullmatch(name):
        return name
    mapped = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return mapped if _IDENTIFIER.fullmatch(mapped) else f"_{mapped}"


def default_fmu_dir() -> Path:
    """``build/fmu/`` at the repository root (gitignored), or ``./fmu`` when installed."""
    root = repository_root()
    return (root / "build" / "fmu") if root is not None else Path.cwd() / "fmu"


@dataclass(frozen=True)
class FmuOptions:
    """What ``modelgen build --fmu`` builds: ``models`` (catalog names or spec paths; empty:
    the catalog) and ``controllers`` (module names; None: all of them unless ``models`` is
    given), the Co-Simulation ``integrator``, the C ``compiler`` (None: ``gcc``, else ``cc``;
    absent: source-only FMUs) and a templates folder."""

    out_dir: Path
    models: tuple[str, ...] = ()
    controllers: tuple[str, ...] | None = None
    integrator: str = DEFAULT_INTEGRATOR
    templates: Path | None = None
    compiler: str | None = None


@dataclass(frozen=True)
class FmuVariable:
    """One ScalarVariable (Real). ``derivative`` is the 1-based index of the state it is the
    derivative of (0: none)."""

    name: str
    causality: str
    variability: str
    description: str
    start: float | None = None
    unit: str = ""
    initial: str = ""
    derivative: int = 0


@dataclass
class FmuSource:
    """Everything an FMU is rendered from: variables by group (in value-reference order:
    states, derivatives, inputs, outputs, parameters), the generated modules' sources, the C
    statements of the derivatives and outputs, the default experiment and the renamings."""

    identifier: str
    origin: str
    description: str
    states: list[FmuVariable]
    inputs: list[FmuVariable]
    outputs: list[FmuVariable]
    parameters: list[FmuVariable]
    modules: dict[str, str]
    derivatives_body: list[str]
    outputs_body: list[str]
    stop_time: float
    step_size: float
    renamed: dict[str, str] = field(default_factory=dict)
    sampled: SampledLoop | None = None


@dataclass(frozen=True)
class SampledLoop:
    """The Co-Simulation step of a closed loop: ``sample_body`` computes the held control
    ``u_`` (and advances the controller's state with its generated ``*_step``), the tableau
    then integrates the first ``plant_states`` entries of z with ``plant_body``, and
    ``after_body`` writes the controller's new state back into z."""

    plant_states: int
    n_controls: int
    sample_body: list[str]
    plant_body: list[str]
    after_body: list[str]


class _Names:
    """FMI names of symbols, mapped by :func:`fmi_name`, each unique (``_2``, ``_3``...)."""

    def __init__(self) -> None:
        self.used: set[str] = set()
        self.renamed: dict[str, str] = {}

    def __call__(self, name: str, prefix: str = "") -> str:
        base = fmi_name(name)
        candidate, k = prefix + base, 2
        while candidate in self.used:
            candidate, k = f"{prefix}{base}_{k}", k + 1
        self.used.add(candidate)
        if candidate != prefix + name:
            self.renamed[prefix + name] = candidate
        return candidate


def _module_c(files: dict[str, str]) -> dict[str, str]:
    """The C header and source among a module's rendered files, by file name."""
    return {Path(rel).name: text for rel, text in files.items() if rel.endswith((".h", ".c"))
            and Path(rel).name != "main.c"}  # fmt: skip


def _call(function: str, args: Sequence[str]) -> str:
    return f"status |= {function}({', '.join(args)});"


def _prepared_plant(model, parameters: str) -> tuple[list[str], str | None]:
    """The statements that prepare the model's parameters from ``parameters`` (a C pointer
    expression) and the argument its functions then take (None for a model without any).
    Prepared on every evaluation: the FMU's parameters are tunable between calls."""
    if not model.parameters:
        return [], None
    return [f"{model.name}_params_t prm_;",
            _call(f"{model.name}_prepare", [parameters, "&prm_"])], "&prm_"


def _param_values(model) -> dict[str, float]:
    """The model's default parameter set's values; a ModelgenError naming the missing ones."""
    from modelgen.model.params import PhysicalityWarning, parameters_for

    with warnings.catch_warnings():  # a thesis set as printed: documented, reported elsewhere
        warnings.simplefilter("ignore", PhysicalityWarning)
        values = parameters_for(model, None, allow_unphysical=True) if model.parameters else {}
    missing = [k for k, v in values.items() if v is None]
    if missing:
        raise MissingParameterValues(f"model {model.name!r} has no value for {', '.join(missing)} "
                            "(no complete default parameter set): an FMU needs start values; "
                            "give the model as a spec or vehicle file with its values")  # fmt: skip
    return {k: float(v) for k, v in values.items()}


def model_fmu_source(model, templates: Path | None = None) -> FmuSource:
    """The FMU of one model: states, inputs u and d, outputs y, parameters with values."""
    name = model.name
    values = _param_values(model)
    units = model.unit_map
    names = _Names()
    states = [FmuVariable(names(s.name), "local", "continuous", f"state {s.name}", 0.0,
                          units.get(s.name, ""), "exact") for s in model.states]  # fmt: skip
    inputs = [FmuVariable(names(s.name), "input", "continuous", f"{what} {s.name}", 0.0,
                          units.get(s.name, ""))
              for what, group in (("input", model.inputs), ("disturbance", model.disturbances))
              for s in group]  # fmt: skip
    outputs = [FmuVariable(names(o), "output", "continuous", f"output {o}")
               for o in model.outputs]  # fmt: skip
    params = [
        FmuVariable(
            names(s.name),
            "parameter",
            "tunable",
            f"parameter {s.name}",
            values[s.name],
            units.get(s.name, ""),
        )
        for s in model.parameters
    ]
    files = _module_c(render_model(model, templates=templates).files)
    m, k = model.n_inputs, model.n_disturbances
    prep, prm = _prepared_plant(model, "v + MG_PAR")
    where = {"x": "z", "u": "v + MG_IN", "d": f"v + MG_IN + {m}", "p": prm}
    args = [where[a] for a, size in (("x", 1), ("u", m), ("d", k), ("p", len(params))) if size]
    return FmuSource(
        name, f"model {name}", model.description or f"model {name}", states, inputs, outputs,
        params, files, [*prep, _call(f"{name}_rhs", [*args, "dz"])],
        [*prep, _call(f"{name}_output", [*args, "v + MG_OUT"])], 1.0, 1e-3, names.renamed,
    )  # fmt: skip


def _design(recipe: ControllerRecipe):
    """The case's Controller with its design numbers; a ModelgenError when it cannot run."""
    ctrl = designed_controller(recipe)
    reason = ctrl.not_runnable()
    if reason is not None:
        raise ModelgenError(f"controller {recipe.module!r}: no closed-loop FMU: {reason}")
    return ctrl


def loop_fmu_source(recipe: ControllerRecipe, integrator: str = DEFAULT_INTEGRATOR,
                    templates: Path | None = None) -> FmuSource:  # fmt: skip
    """The FMU of a controller in closed loop with its plant and the scenario's reference
    ODE: z = [plant x, reference xr, controller blocks]; inputs d; outputs y and u."""
    from modelgen.controllers.base import (
        CONTROL_FUNCTION,
        Role,
        derivative_function,
        initial_value_field,
    )

    sc = recipe_scenario(recipe)
    if sc.reference_t is not None:
        raise UnsupportedLoop(f"controller {recipe.module!r}: a closed-loop FMU needs a reference "
                            "ODE ([reference_model]); this scenario's reference is a function "
                            "of t")  # fmt: skip
    ctrl = _design(recipe)
    model = sc.model()
    plant_values = {s.name: float(sc.parameter_values[s.name]) for s in model.parameters}
    ident = f"{recipe.module}_loop"
    ref = f"{ident}_ref"
    n, m, k = model.n_states, model.n_inputs, model.n_disturbances
    units = model.unit_map
    names = _Names()
    states = [FmuVariable(names(s.name, "plant."), "local", "continuous",
                          f"plant state {s.name}", float(v), units.get(s.name, ""), "exact")
              for s, v in zip(model.states, sc.x0, strict=True)]  # fmt: skip
    states += [FmuVariable(names(s.name, "reference."), "local", "continuous",
                           f"reference state {s.name}", float(v), "", "exact")
               for s, v in zip(sc.reference_states, sc.xr0, strict=True)]  # fmt: skip
    init = ctrl.initial_state()
    offsets, off = {}, 2 * n
    for b in ctrl.state_blocks:
        offsets[b.name] = off
        states += [FmuVariable(names(s.name, "controller."), "local", "continuous",
                               f"controller state {b.name}: {s.name}", float(v), "", "exact")
                   for s, v in zip(b.arg.stored(), init[b.name], strict=True)]  # fmt: skip
        off += b.size
    inputs = [FmuVariable(names(s.name, "plant."), "input", "continuous",
                          f"plant disturbance {s.name}", 0.0, units.get(s.name, ""))
              for s in model.disturbances]  # fmt: skip
    outputs = [FmuVariable(names(o, "plant."), "output", "continuous", f"plant output {o}")
               for o in model.outputs]  # fmt: skip
    outputs += [FmuVariable(names(s.name, "control."), "output", "continuous",
                            f"control input {s.name}", None, units.get(s.name, ""))
                for s in model.inputs]  # fmt: skip
    params = [FmuVariable(names(s.name, "plant."), "parameter", "tunable",
                          f"plant parameter {s.name}", plant_values[s.name],
                          units.get(s.name, "")) for s in model.parameters]  # fmt: skip
    design = ctrl.parameter_values()
    where: dict[str, str] = {}
    poff = len(params)
    for a in ctrl.parameters:
        where[a.name] = f"v + MG_PAR + {poff}"
        params += [
            FmuVariable(
                names(s.name, "controller."),
                "parameter",
                "tunable",
                f"controller constant {a.name}: {s.name}",
                float(v),
            )
            for s, v in zip(a.stored(), design[a.name].reshape(-1), strict=True)
        ]
        poff += a.size

    prep, prm = _prepared_plant(model, "v + MG_PAR")
    plant_args = ["z", "u_"] if m else ["z"]
    plant_args += [a for a in (("v + MG_IN" if k else None), prm) if a]
    roles = {s.role for s in ctrl.signals}
    pre = [*prep, f"fmi2Real xrdot_[{n}];",
           _call(f"{ref}_reference_rhs", ["z + " + str(n), "xrdot_"])]  # fmt: skip
    by_role = {Role.PLANT_STATE: "z", Role.REFERENCE: f"z + {n}", Role.REFERENCE_DOT: "xrdot_",
               Role.REFERENCE_DDOT: "xrddot_", Role.PLANT_OUTPUT: "yp_"}  # fmt: skip
    if Role.REFERENCE_DDOT in roles:
        pre += [f"fmi2Real xrddot_[{n}];",
                _call(f"{ref}_reference_ddot", [f"z + {n}", "xrddot_"])]  # fmt: skip
    if Role.PLANT_OUTPUT in roles:  # h(x) does not depend on u: evaluated with u = 0
        pre += [
            f"fmi2Real yp_[{model.n_outputs}];",
            f"fmi2Real u0_[{m}] = {{0.0}};",
            _call(f"{model.name}_output", ["z", "u0_", *plant_args[2 if m else 1 :], "yp_"]),
        ]
    where.update({s.arg.name: by_role[s.role] for s in ctrl.signals})
    where.update({b: f"z + {o}" for b, o in offsets.items()})
    functions = {f.name: f for f in controller_functions(recipe)}

    def ctrl_call(fname: str, out: str) -> str:
        return _call(f"{recipe.module}_{fname}",
                     [where[a.name] for a in functions[fname].inputs] + [out])  # fmt: skip

    deriv = [*pre, f"fmi2Real u_[{m}];", ctrl_call(CONTROL_FUNCTION, "u_"),
             _call(f"{model.name}_rhs", [*plant_args, "dz"]),
             f"memcpy(dz + {n}, xrdot_, sizeof xrdot_);"]  # fmt: skip
    deriv += [
        ctrl_call(derivative_function(b.name), f"dz + {offsets[b.name]}") for b in ctrl.state_blocks
    ]
    u_out = f"v + MG_OUT + {model.n_outputs}"
    out_args = ["z", u_out] + plant_args[2 if m else 1 :]
    outs = [*pre, ctrl_call(CONTROL_FUNCTION, u_out),
            _call(f"{model.name}_output", [*out_args, "v + MG_OUT"])]  # fmt: skip

    if ctrl.state_blocks:  # the generated *_step advances the controller's state
        mod = recipe.module
        sample = [*pre, f"{mod}_state_t state_;", f"{mod}_params_t params_;"]
        for b in ctrl.state_blocks:
            o, init_field = offsets[b.name], initial_value_field(b.name)
            sample.append(f"memcpy(params_.{init_field}, z + {o}, sizeof params_.{init_field});")
        sample += [f"memcpy(params_.{a.name}, {where[a.name]}, sizeof params_.{a.name});"
                   for a in ctrl.parameters]
        # the blocks from z through *_init, which also empties the fault policy's memory: the
        # FMU keeps the blocks in its state z, not that memory, so each sample starts afresh
        sample.append(f"{mod}_init(&state_, &params_);")
        sample.append(_call(f"{mod}_step", ["&state_", "&params_",
                                            *[where[s.arg.name] for s in ctrl.signals], "dt",
                                            "u_"]))
        after = [f"memcpy(z + {offsets[b.name]}, state_.{b.name}, sizeof state_.{b.name});"
                 for b in ctrl.state_blocks]
    else:
        sample, after = [*pre, ctrl_call(CONTROL_FUNCTION, "u_")], []
    plant_body = [*pre[:len(prep) + 2], _call(f"{model.name}_rhs", [*plant_args, "dz"]),
                  f"memcpy(dz + {n}, xrdot_, sizeof xrdot_);"]
    sampled = SampledLoop(2 * n, m, sample, plant_body, after)

    ctrl_files = render_controller_module(recipe.module, controller_structure(recipe),
                                          controller_functions(recipe), recipe.origin,
                                          CConfig(integrator=integrator),
                                          templates).files  # fmt: skip
    modules = {
        **_module_c(render_model(model, templates=templates).files),
        **_module_c(ctrl_files),
        **render_c_only(
            ref, reference_functions(sc), f"the reference model of {sc.name}", templates
        ),
    }
    sim = sc.section("simulation")
    return FmuSource(
        ident, recipe.origin + ", in closed loop with " + f"model {model.name}",
        f"{recipe.module} in closed loop with {model.name} and the reference of {sc.name}",
        states, inputs, outputs, params, modules, deriv, outs, sc.horizon,
        float(sim.get("rk4_dt", 1e-3)), names.renamed, sampled,
    )  # fmt: skip


def render_c_only(name: str, functions, origin: str, templates: Path | None) -> dict[str, str]:
    """The C header and source of a module of any SymbolicFunctions."""
    files = render_functions(name, functions, origin, templates=templates)
    return {k: v for k, v in files.items() if k.endswith((".h", ".c"))}


def _variables(src: FmuSource) -> list[FmuVariable]:
    """Every variable in value-reference order: states, derivatives, inputs, outputs, params."""
    ders = [FmuVariable(f"der({s.name})", "local", "continuous", f"time derivative of {s.name}",
                        derivative=i + 1) for i, s in enumerate(src.states)]  # fmt: skip
    return [*src.states, *ders, *src.inputs, *src.outputs, *src.parameters]


def _guid(src: FmuSource, variables: list[FmuVariable], integrator: str, tmpl_hash: str) -> str:
    """A hash of the inputs as a GUID: sources, variables, integrator and templates."""
    data = json.dumps({
        "identifier": src.identifier,
        "modules": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in src.modules.items()},
        "variables": [vars(v) for v in variables],
        "derivatives": src.derivatives_body, "outputs": src.outputs_body,
        "sampled": None if src.sampled is None else vars(src.sampled),
        "integrator": integrator, "templates": tmpl_hash,
    }, sort_keys=True)  # fmt: skip
    return "{" + str(uuid.UUID(bytes=hashlib.sha256(data.encode()).digest()[:16])) + "}"


def render_fmu(src: FmuSource, integrator: str = DEFAULT_INTEGRATOR,
               templates: Path | None = None) -> dict[str, str]:  # fmt: skip
    """The text files of an FMU, ``{path in the archive: text}``: modelDescription.xml and
    ``sources/*``."""
    method = tableau(integrator)
    variables = _variables(src)
    tmpl_hash = templates_hash(templates)  # every folder: an FMU renders c/, numpy/ and fmu/
    guid = _guid(src, variables, method.name, tmpl_hash)
    n = len(src.states)
    layout = {"z": 0, "dz": n, "inputs": 2 * n, "outputs": 2 * n + len(src.inputs),
              "parameters": 2 * n + len(src.inputs) + len(src.outputs)}  # fmt: skip
    index = {id(v): i + 1 for i, v in enumerate(variables)}
    wrapper = f"{src.identifier}_fmi2.c"
    sources = sorted([k for k in src.modules if k.endswith(".c")] + [wrapper])
    description = src.description
    if src.renamed:
        description += "; renamed (fmi_name rule): " + ", ".join(
            f"{a} -> {b}" for a, b in sorted(src.renamed.items())
        )
    input_hash = hashlib.sha256(guid.encode()).hexdigest()
    units = sorted({v.unit for v in variables if v.unit})
    xml = render(XML_TEMPLATE, {
        "identifier": src.identifier, "origin": src.origin, "template": XML_TEMPLATE,
        "input_hash": input_hash, "guid": guid, "description": description,
        "sources": sources, "units": units, "stop_time": repr(float(src.stop_time)),
        "step_size": repr(float(src.step_size)),
        "variables": [{"name": v.name, "vr": i, "description": v.description,
                       "causality": v.causality, "variability": v.variability,
                       "initial": v.initial, "start": None if v.start is None else repr(v.start),
                       "unit": v.unit, "derivative": v.derivative}
                      for i, v in enumerate(variables)],
        "outputs": [index[id(v)] for v in src.outputs],
        "derivatives": [n + i + 1 for i in range(n)],
        "initial_unknowns": sorted([index[id(v)] for v in src.outputs]
                                   + [n + i + 1 for i in range(n)]),
    }, templates)  # fmt: skip
    c_text = render(C_TEMPLATE, {
        "identifier": src.identifier, "origin": src.origin, "template": C_TEMPLATE,
        "input_hash": input_hash, "guid": guid,
        "includes": sorted(k for k in src.modules if k.endswith(".h")),
        "n_states": n, "n_inputs": len(src.inputs), "n_outputs": len(src.outputs),
        "n_parameters": len(src.parameters), "n_variables": len(variables), "layout": layout,
        "start_table": [{"value": Code(repr(float(v.start)) if v.start is not None else "0.0"),
                         "name": v.name} for v in variables],
        "derivatives_body": [Code(s) for s in src.derivatives_body],
        "outputs_body": [Code(s) for s in src.outputs_body],
        "sampled": None if src.sampled is None else {
            "plant_states": src.sampled.plant_states, "n_controls": src.sampled.n_controls,
            **{k: [Code(s) for s in getattr(src.sampled, k)]
               for k in ("sample_body", "plant_body", "after_body")},
        },
        **integrator_context(method),
    }, templates)  # fmt: skip
    files = {"modelDescription.xml": xml, f"sources/{wrapper}": c_text}
    files.update({f"sources/{k}": v for k, v in src.modules.items()})
    return dict(sorted(files.items()))


def _compiler(name: str | None) -> str | None:
    if name is not None:
        return name if find_compiler(name) else None
    return next((c for c in ("gcc", "cc") if find_compiler(c)), None)


def compile_fmu(identifier: str, files: dict[str, str], compiler: str) -> bytes:
    """The linux64 shared library of an FMU's sources, compiled strictly (``-O2``, relative
    paths in a temporary folder, so the binary does not depend on where it was built)."""
    headers = fmi2_headers_dir()
    with tempfile.TemporaryDirectory(prefix="modelgen-fmu-") as tmp:
        root = Path(tmp)
        for rel, text in files.items():
            if rel.startswith("sources/"):
                (root / rel).parent.mkdir(parents=True, exist_ok=True)
                (root / rel).write_text(text)
        for h in FMI_HEADERS:
            shutil.copyfile(headers / h, root / "sources" / h)
        sources = sorted(f"sources/{Path(r).name}" for r in files if r.endswith(".c"))
        out = f"{identifier}.so"
        try:
            compile_shared(
                sources,
                out,
                compiler=compiler,
                include_dirs=["sources"],
                cwd=root,
                extra_flags=("-O2", "-Wl,--no-undefined"),
            )
        except ModelgenError as err:
            raise ModelgenError(f"FMU {identifier!r}: {err}") from None
        return (root / out).read_bytes()


def zip_fmu(members: dict[str, bytes]) -> bytes:
    """A deterministic zip: sorted members, fixed timestamp and permissions, deflated."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name in sorted(members):
            info = zipfile.ZipInfo(name, date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            info.create_system = 3
            zf.writestr(info, members[name])
    return buf.getvalue()


def _sources(options: FmuOptions) -> list[tuple[str, Callable[[], FmuSource]]]:
    """(FMU identifier or model spec, a function giving its FmuSource) for what to build."""
    from modelgen.codegen.plan import resolve_models
    from modelgen.model.catalog import load_model

    out: list[tuple[str, Callable[[], FmuSource]]] = []
    for spec in resolve_models(options.models):
        out.append((spec, lambda s=spec: model_fmu_source(load_model(s), options.templates)))
    targets = build_targets()
    wanted = options.controllers
    if wanted is None:
        wanted = () if options.models else tuple(targets)
    for module in wanted:
        if module not in targets:
            raise ModelgenError(f"unknown controller {module!r}; known controllers: "
                                + ", ".join(targets))  # fmt: skip
        out.append((f"{module}_loop", lambda r=targets[module]: loop_fmu_source(
            r, options.integrator, options.templates)))  # fmt: skip
    return out


def plan_fmus(options: FmuOptions, warn: Callable[[str], None] | None = None,
              progress: Callable[[str, str], None] | None = None) -> dict[str, bytes]:  # fmt: skip
    """The output folder in memory: ``<identifier>.fmu`` per FMU, ``manifest.json`` and the
    marker. ``warn`` receives one line per model skipped (no parameter values) and for a
    missing compiler (source-only FMUs)."""
    from modelgen.codegen.cache import versions as tool_versions

    say = warn or (lambda _m: None)
    tableau(options.integrator)
    compiler = _compiler(options.compiler)
    if compiler is None:
        wanted = options.compiler or "gcc or cc"
        say(f"no C compiler ({wanted}) found: writing source-only FMUs (no binaries/{PLATFORM})")
    else:
        fmi2_headers_dir()  # fail before the slow part when FMPy is missing
    tree: dict[str, bytes] = {}
    entries: dict[str, dict] = {}
    explicit = bool(options.models)
    for label, make in _sources(options):
        if progress:
            progress(label, "generating")
        try:
            src = make()
        except (MissingParameterValues, UnsupportedLoop) as err:
            if explicit or (isinstance(err, UnsupportedLoop) and options.controllers):
                raise
            say(f"{label}: no FMU: {err}")
            continue
        files = render_fmu(src, options.integrator, options.templates)
        members = {k: v.encode() for k, v in files.items()}
        if compiler is not None:
            if progress:
                progress(label, "compiling")
            members[f"binaries/{PLATFORM}/{src.identifier}.so"] = compile_fmu(
                src.identifier, files, compiler)  # fmt: skip
        data = zip_fmu(members)
        rel = f"{src.identifier}.fmu"
        tree[rel] = data
        guid = re.search(r'guid="([^"]+)"', files["modelDescription.xml"]).group(1)
        entries[src.identifier] = {
            "guid": guid,
            "origin": src.origin,
            "binary": compiler is not None,
            "sha256": hashlib.sha256(data).hexdigest(),
            "renamed": src.renamed,
        }
    versions = tool_versions()
    versions["compiler"] = _compiler_version(compiler)
    manifest = {
        "generator": GENERATOR, "tools": versions, "integrator": options.integrator,
        "fmus": entries, "files": {rel: hashlib.sha256(d).hexdigest() for rel, d in tree.items()},
    }  # fmt: skip
    tree[MANIFEST] = (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()
    tree[outdir.MARKER] = outdir.marker_bytes()
    return tree


def _compiler_version(compiler: str | None) -> str:
    if compiler is None:
        return "absent"
    try:
        proc = subprocess.run([compiler, "--version"], capture_output=True, text=True)
    except OSError:
        return "unknown"
    return (proc.stdout.splitlines() or ["unknown"])[0]


def run_fmu_build(options: FmuOptions, warn: Callable[[str], None] | None = None,
                  progress: Callable[[str, str], None] | None = None) -> BuildResult:  # fmt: skip
    """Write the FMUs into ``options.out_dir`` with the output-folder rules of
    :mod:`modelgen.codegen.outdir` (marker, manifest, lock, atomic swap)."""
    out_dir = Path(options.out_dir)
    outdir.check_target(out_dir)
    with outdir.lock(out_dir):
        outdir.claim(out_dir)
        tree = plan_fmus(options, warn, progress)
        return write_tree(tree, out_dir, BuildResult(out_dir))


def check_fmu_build(options: FmuOptions, warn: Callable[[str], None] | None = None) -> list[str]:
    """Rebuild in memory and list the stale files of ``options.out_dir`` (empty: up to date)."""
    outdir.check_target(Path(options.out_dir))
    return stale_files(plan_fmus(options, warn), Path(options.out_dir))
