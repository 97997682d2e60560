"""FMI 2.0 and 3.0 export: each catalog model and each shipped controller in closed loop as an FMU.

``modelgen build --fmu`` writes, per catalog model ``M`` and per controller module ``C`` of
:func:`~modelgen.codegen.controllers.build_targets`, a Model Exchange + Co-Simulation FMI 2.0
FMU (``M.fmu``, ``C_loop.fmu``); ``--fmi-version 3`` makes them FMI 3.0 FMUs with the same
variables, value references and generated calls. An FMU holds ``modelDescription.xml``,
``sources/`` (the generated C of the model, or of the closed loop's loop module and its driver,
and the FMI wrapper rendered from ``templates/fmu/``; FMI 3.0 adds ``buildDescription.xml``)
and, when a C compiler is found, ``binaries/<platform>/<identifier>.so`` compiled with the
strict flags. Python passes the wrapper data (sizes, value references, which functions exist);
every C statement is in the templates (the model and loop parts are shared by both versions).

The FMI headers come from FMPy's package data (located without importing FMPy); they are only
needed to compile the binary and are not copied into the FMU (an importer brings its own).
An FMI 3.0 FMU also declares the independent variable ``time`` (the value reference after the
last variable), which FMI 3.0 requires.
The GUID is a hash of the inputs (the generated sources, the variable table, what the wrapper
calls and the integrator), and the zip archive has fixed timestamps, modes and member order,
so equal inputs give byte-identical FMUs on one machine (the binary depends on the compiler).

Variables (FMI structured names; a symbol name that is not an FMI identifier is mapped by
:func:`fmi_name` and the FMU's description lists every renamed symbol):

* a model FMU: states ``x_i`` with ``der(x_i)``, inputs ``u`` and ``d`` by symbol name,
  outputs ``y`` by output name, parameters with their units and the default parameter set's
  values as start values;
* a closed-loop FMU: the loop module's state z and parameter vector p
  (:mod:`modelgen.codegen.loop.wiring`) by name: ``plant.*`` (states, parameters, and the
  disturbance inputs that the loop adds to the scenario's d(t)), ``reference.*`` (a reference
  ODE's states, or, for a reference given as functions of t, outputs), ``controller.*`` (the
  state blocks' entries, started at the design's initial value, and the tunable design
  constants, started at the design's values), ``disturbance.amplitude``/``.phase`` (the
  knobs of a scenario disturbance) and ``control.*`` outputs (the control input u).

Model Exchange gives the continuous system (a closed loop: ``<loop>_loop_rhs`` and
``<loop>_loop_outputs``, as ``modelgen verify`` simulates it). Co-Simulation takes, for a model,
one step of the build's fixed-step integrator (the tableaus of
:mod:`modelgen.codegen.integrators`) per communication step, the inputs held; for a closed loop
one sample of the loop driver's sampled-data method (``<loop>_sample``): u from the output law,
the controller's blocks over the step by the integrator's tableau, the plant and reference by
RK4 with u held.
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
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sympy as sp

from modelgen.codegen import outdir
from modelgen.codegen.compile import compile_shared, find_compiler
from modelgen.codegen.controllers import (
    ControllerRecipe,
    build_targets,
    designed_controller,
    recipe_scenario,
)
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR, INTEGRATORS, tableau
from modelgen.codegen.loop import closed_loop_functions
from modelgen.codegen.loop.module import loop_module_name, output_offsets, render_loop
from modelgen.codegen.manifest import stale_files
from modelgen.codegen.outdir import BuildResult, write_tree
from modelgen.codegen.render import integrator_context, render_model
from modelgen.codegen.templating import Code, render, templates_hash
from modelgen.errors import ModelgenError
from modelgen.resources import repository_root

__all__ = [
    "FMI_HEADERS",
    "PLATFORM",
    "FmuOptions",
    "FmuVariable",
    "FmuSource",
    "ModelCalls",
    "LoopCalls",
    "FmuWarning",
    "MissingParameterValues",
    "FMI_VERSIONS",
    "FmiVersion",
    "fmi_version",
    "fmi_headers_dir",
    "fmi2_headers_dir",
    "fmi_name",
    "output_units",
    "derivative_unit",
    "default_fmu_dir",
    "model_fmu_source",
    "loop_fmu_source",
    "render_fmu",
    "plan_fmus",
    "run_fmu_build",
    "check_fmu_build",
]

MANIFEST = "manifest.json"
GENERATOR = "modelgen build --fmu"


@dataclass(frozen=True)
class FmiVersion:
    """What differs between the FMI versions: the templates, the headers the wrapper includes
    (from FMPy's ``c-code`` folder), the binaries' platform folder and the build description."""

    name: str
    xml_template: str
    c_template: str
    headers: tuple[str, ...]
    platform: str
    build_template: str | None = None


#: The FMI versions ``--fmi-version`` takes (``2``, the default, and ``3``; ``2.0``/``3.0``
#: are accepted as the same).
FMI_VERSIONS = {
    "2": FmiVersion("2.0", "fmu/modelDescription.xml.jinja", "fmu/fmi2.c.jinja",
                    ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
                    "linux64"),
    "3": FmiVersion("3.0", "fmu/modelDescription3.xml.jinja", "fmu/fmi3.c.jinja",
                    ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
                    "x86_64-linux", "fmu/buildDescription.xml.jinja"),
}  # fmt: skip
XML_TEMPLATE = FMI_VERSIONS["2"].xml_template
C_TEMPLATE = FMI_VERSIONS["2"].c_template
#: The FMI 2.0 headers the wrapper includes (from FMPy's ``c-code`` folder).
FMI_HEADERS = FMI_VERSIONS["2"].headers
#: The platform folder of an FMI 2.0 binary this build compiles.
PLATFORM = FMI_VERSIONS["2"].platform
#: Zip members' timestamp: the earliest a zip can hold, the same on every build.
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class MissingParameterValues(ModelgenError):
    """A model without values for all of its parameters: no FMU (a parameter needs a start)."""


class FmuWarning(UserWarning):
    """Something an FMU build did not do: no compiler (source-only FMUs), a model skipped."""


def fmi_version(value: str) -> FmiVersion:
    """The FmiVersion of ``--fmi-version``'s value (``2``, ``2.0``, ``3``, ``3.0``); a
    ModelgenError in one line naming the known ones."""
    key = value.strip().removesuffix(".0")
    if key not in FMI_VERSIONS:
        raise ModelgenError(f"--fmi-version {value!r}: unknown FMI version; known: 2, 3")
    return FMI_VERSIONS[key]


def fmi_headers_dir(version: FmiVersion | None = None) -> Path:
    """The folder of FMPy's headers of ``version`` (default FMI 2.0), found without importing
    FMPy; a ModelgenError saying how to install it when it is absent."""
    version = version or FMI_VERSIONS["2"]
    spec = importlib.util.find_spec("fmpy")
    folders = list(spec.submodule_search_locations or ()) if spec is not None else []
    for folder in folders:
        path = Path(folder) / "c-code"
        if all((path / h).is_file() for h in version.headers):
            return path
    raise ModelgenError(f"modelgen build --fmu needs the FMI {version.name} headers that FMPy "
                        "ships: pip install fmpy")  # fmt: skip


def fmi2_headers_dir() -> Path:
    """The folder of FMPy's FMI 2.0 headers (:func:`fmi_headers_dir` of FMI 2.0)."""
    return fmi_headers_dir(FMI_VERSIONS["2"])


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
    absent: source-only FMUs), a templates folder and the FMI version (``2`` or ``3``)."""

    out_dir: Path
    models: tuple[str, ...] = ()
    controllers: tuple[str, ...] | None = None
    integrator: str = DEFAULT_INTEGRATOR
    templates: Path | None = None
    compiler: str | None = None
    fmi_version: str = "2"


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


@dataclass(frozen=True)
class ModelCalls:
    """What the wrapper of a model FMU calls: ``<name>_rhs`` and ``<name>_output`` of the
    generated model on the states, the inputs u (``n_inputs``) and d (``n_disturbances``) and,
    for a model with parameters, its prepared parameters (``<name>_prepare``)."""

    name: str
    n_inputs: int
    n_disturbances: int
    has_parameters: bool


@dataclass(frozen=True)
class LoopCalls:
    """What the wrapper of a closed-loop FMU calls: the loop module ``module``
    (:func:`~modelgen.codegen.loop.module.render_loop`): ``<module>_loop_rhs`` and
    ``<module>_loop_outputs`` for Model Exchange, the driver's ``<module>_sample`` for
    Co-Simulation (the plant by ``substeps`` RK4 steps per communication step).

    ``p_sources`` gives, per entry of the loop parameter vector p, the FMU variable it is read
    from: ``("parameters", i)`` or ``("inputs", i)``, the i-th of that group.
    ``output_offsets`` is where each of ``<module>_loop_outputs``'s outputs starts in one row
    of ``n_row`` values, ``output_rows`` the entry of that row each FMU output shows."""

    module: str
    p_sources: tuple[tuple[str, int], ...]
    output_offsets: tuple[int, ...]
    n_row: int
    output_rows: tuple[int, ...]
    substeps: int = 1


@dataclass
class FmuSource:
    """Everything an FMU is rendered from: variables by group (in value-reference order:
    states, derivatives, inputs, outputs, parameters), the generated modules' sources, what the
    wrapper calls (``model`` for a model FMU, ``loop`` for a closed loop), the default
    experiment and the renamings."""

    identifier: str
    origin: str
    description: str
    states: list[FmuVariable]
    inputs: list[FmuVariable]
    outputs: list[FmuVariable]
    parameters: list[FmuVariable]
    modules: dict[str, str]
    stop_time: float
    step_size: float
    renamed: dict[str, str] = field(default_factory=dict)
    model: ModelCalls | None = None
    loop: LoopCalls | None = None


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
    """The C headers and sources among a module's rendered files, by file name."""
    return {Path(rel).name: text for rel, text in files.items() if rel.endswith((".h", ".c"))
            and Path(rel).name != "main.c"}  # fmt: skip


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


def output_units(model) -> list[str]:
    """The unit of each output ``y_i = h_i`` (the rule of docs/fmu.md): when every term of
    ``h_i`` is a number times one symbol and those symbols share one unit (a measured state,
    scaled or summed), that unit; otherwise ``""`` (no unit is derived, none is claimed)."""
    units = model.unit_map
    out = []
    for expr in model.h:
        found: set[str] = set()
        for term in sp.Add.make_args(sp.expand(expr)):
            _, rest = term.as_coeff_Mul()
            found.add(units.get(rest.name, "") if isinstance(rest, sp.Symbol) else "")
        out.append(found.pop() if len(found) == 1 else "")
    return out


def derivative_unit(unit: str) -> str:
    """The unit of the time derivative of a quantity in ``unit``: ``m`` -> ``m/s``,
    ``m/s`` -> ``m/s^2``, ``rad/s^2`` -> ``rad/s^3``; ``""`` (no unit) stays ``""``."""
    if not unit:
        return ""
    match = re.fullmatch(r"(.*)/s(?:\^(\d+))?", unit)
    if match is None:
        return f"{unit}/s"
    return f"{match.group(1)}/s^{int(match.group(2) or 1) + 1}"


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
    outputs = [FmuVariable(names(o), "output", "continuous", f"output {o}", None, unit)
               for o, unit in zip(model.outputs, output_units(model), strict=True)]  # fmt: skip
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
    calls = ModelCalls(name, model.n_inputs, model.n_disturbances, bool(model.parameters))
    return FmuSource(
        name, f"model {name}", model.description or f"model {name}", states, inputs, outputs,
        params, files, 1.0, 1e-3, names.renamed, model=calls,
    )  # fmt: skip


def _design(recipe: ControllerRecipe):
    """The case's Controller with its design numbers; a ModelgenError when it cannot run."""
    ctrl = designed_controller(recipe)
    reason = ctrl.not_runnable()
    if reason is not None:
        raise ModelgenError(f"controller {recipe.module!r}: no closed-loop FMU: {reason}")
    return ctrl


def _stored_values(what: str, args, values: dict, sizes: dict[str, int]) -> dict:
    """``{name: [(stored symbol, value), ...]}`` of the controller's state blocks or run-time
    parameters (``args``: (name, ArgSpec) pairs, ``values`` by name, in storage order),
    checked against the entries the loop gives each (``sizes``)."""
    out = {}
    for name, arg in args:
        vals = np.asarray(values[name], dtype=float).reshape(-1)
        stored = list(arg.stored())
        if len(stored) != sizes[name] or len(vals) < len(stored):
            raise ModelgenError(f"{what} {name!r}: {len(stored)} entries, the loop holds "
                                f"{sizes[name]} and the design gives {len(vals)}")  # fmt: skip
        out[name] = list(zip(stored, (float(v) for v in vals[: len(stored)]), strict=True))
    return out


def _loop_states(sc, case, ctrl, layout, names: _Names, units) -> list[FmuVariable]:
    """The continuous states in the loop's z order: ``plant.*`` (the case's x0, else the
    scenario's), ``reference.*`` (a reference ODE's, from xr0), ``controller.*`` (each state
    block's stored entries, from the design's initial value)."""
    model = sc.model()
    x0 = sc.x0 if case.x0 is None else case.x0
    states = [FmuVariable(names(s.name, "plant."), "local", "continuous",
                          f"plant state {s.name}", float(v), units.get(s.name, ""), "exact")
              for s, v in zip(model.states, x0, strict=True)]  # fmt: skip
    if layout.n_reference:
        states += [FmuVariable(names(s.name, "reference."), "local", "continuous",
                               f"reference state {s.name}", float(v), unit, "exact")
                   for s, v, unit in zip(sc.reference_states, sc.xr0, _reference_units(sc),
                                         strict=True)]  # fmt: skip
    blocks = [(b.name, b.arg) for b in ctrl.state_blocks]
    sizes = {b.name: b.size for b in layout.blocks}
    init = _stored_values("state block", blocks, ctrl.initial_state(), sizes)
    for b in layout.blocks:
        states += [FmuVariable(names(s.name, "controller."), "local", "continuous",
                               f"controller state {b.name}: {s.name}", v, "", "exact")
                   for s, v in init[b.name]]  # fmt: skip
    return states


def _reference_units(sc) -> list[str]:
    """The unit of each reference entry: that of the plant state it is compared with (the k-th
    of ``[reference] states``, else of all plant states, as the tracking metrics pair them);
    ``""`` for all when the counts differ (a reference ODE that is not one per state)."""
    model = sc.model()
    tracked = list(sc.tracked) if sc.tracked is not None else range(model.n_states)
    units = [model.unit_map.get(model.states[k].name, "") for k in tracked]
    return units if len(units) == len(sc.reference_states) else [""] * len(sc.reference_states)


def _loop_outputs(sc, loop, names: _Names, units) -> tuple[list[FmuVariable], tuple[int, ...]]:
    """``plant.<y>``, ``control.<u>`` and, for a reference given as functions of t,
    ``reference.<state>`` (a reference ODE's values are its states); with the entry of the
    loop outputs' row each one shows."""
    model = sc.model()
    offsets = output_offsets(loop)
    outputs, rows = [], []
    if "y" in offsets:
        outputs += [FmuVariable(names(o, "plant."), "output", "continuous", f"plant output {o}",
                                None, unit)
                    for o, unit in zip(model.outputs, output_units(model), strict=True)
                    ]  # fmt: skip
        rows += range(offsets["y"][0], offsets["y"][0] + offsets["y"][1])
    outputs += [FmuVariable(names(s.name, "control."), "output", "continuous",
                            f"control input {s.name}", None, units.get(s.name, ""))
                for s in model.inputs]  # fmt: skip
    rows += range(offsets["u"][0], offsets["u"][0] + offsets["u"][1])
    if not loop.layout.n_reference:
        outputs += [FmuVariable(names(s.name, "reference."), "output", "continuous",
                                f"reference {s.name} (a function of t)", None, unit)
                    for s, unit in zip(sc.reference_states, _reference_units(sc),
                                       strict=True)]  # fmt: skip
        rows += range(offsets["xr"][0], offsets["xr"][0] + offsets["xr"][1])
    return outputs, tuple(rows)


def _loop_parameters(sc, ctrl, layout, names: _Names, units) -> list[FmuVariable]:
    """The FMU parameters in the loop's p order: ``plant.*`` (the scenario's values),
    ``controller.*`` (the tunable design constants, the design's values) and
    ``disturbance.amplitude``/``.phase`` (the disturbance knobs: 1 and 0 are the scenario's
    d(t))."""
    model = sc.model()
    params = [FmuVariable(names(s.name, "plant."), "parameter", "tunable",
                          f"plant parameter {s.name}", float(sc.parameter_values[s.name]),
                          units.get(s.name, "")) for s in model.parameters]  # fmt: skip
    sizes = {name: size for name, _, size in layout.parameters}
    plant_units = {s.name: units.get(s.name, "") for s in model.parameters}
    args = [(a.name, a) for a in ctrl.parameters]
    design = _stored_values("controller parameter", args, ctrl.parameter_values(), sizes)
    for name, _, _ in layout.parameters:
        # a design constant named as a plant parameter is the design's copy of it (its unit)
        params += [FmuVariable(names(s.name, "controller."), "parameter", "tunable",
                               f"controller constant {name}: {s.name}", v,
                               plant_units.get(s.name, ""))
                   for s, v in design[name]]  # fmt: skip
    if layout.knobs is not None:
        params += [FmuVariable(names(k, "disturbance."), "parameter", "tunable", what, start)
                   for k, what, start in _KNOBS]  # fmt: skip
    return params


#: The disturbance knobs as FMU parameters (the loop's ``d_amplitude``, ``d_phase``).
_KNOBS = (("amplitude", "disturbance amplitude: d = amplitude d_scenario(t + phase) + plant "
           "disturbance inputs", 1.0),
          ("phase", "disturbance phase shift in s (see disturbance.amplitude)", 0.0))  # fmt: skip


def loop_fmu_source(recipe: ControllerRecipe, templates: Path | None = None) -> FmuSource:
    """The FMU of a controller in closed loop with its plant, the scenario's reference and
    disturbance: the generated loop module (:func:`~modelgen.codegen.loop.
    closed_loop_functions`, with the model's disturbances as inputs added to d(t)) and its
    driver. States are the loop's z, parameters its p (inputs: the disturbance entries of p),
    outputs y, u (and a reference of t) from ``loop_outputs``."""
    sc = recipe_scenario(recipe)
    ctrl = _design(recipe)
    loop = closed_loop_functions(sc, ctrl, disturbance_inputs=True)
    L = loop.layout
    model = sc.model()
    ident = loop_module_name(recipe.module)
    units = model.unit_map
    names = _Names()
    states = _loop_states(sc, sc.case(recipe.case), ctrl, L, names, units)
    inputs = [FmuVariable(names(s.name, "plant."), "input", "continuous",
                          f"plant disturbance {s.name} (added to the scenario's d(t))", 0.0,
                          units.get(s.name, "")) for s in model.disturbances]  # fmt: skip
    outputs, rows = _loop_outputs(sc, loop, names, units)
    params = _loop_parameters(sc, ctrl, L, names, units)
    n_params = L.n_p - len(inputs)
    if len(params) != n_params or len(states) != L.n_z:
        raise ModelgenError(f"{ident}: the FMU's variables do not cover the loop's z and p")
    sources = tuple(("parameters", k) for k in range(n_params))
    sources += tuple(("inputs", k) for k in range(len(inputs)))
    offsets = output_offsets(loop)
    calls = LoopCalls(ident, sources, tuple(o for o, _ in offsets.values()),
                      sum(size for _, size in offsets.values()), rows)  # fmt: skip
    origin = f"the closed loop of {recipe.origin}"
    files = render_loop(loop, ident, origin, templates=templates).files
    sim = sc.section("simulation")
    return FmuSource(
        ident, recipe.origin + ", in closed loop with " + f"model {model.name}",
        f"{recipe.module} in closed loop with {model.name} and the reference of {sc.name}",
        states, inputs, outputs, params, _module_c(files), sc.horizon,
        float(sim.get("rk4_dt", 1e-3)), names.renamed, loop=calls,
    )  # fmt: skip


def _variables(src: FmuSource) -> list[FmuVariable]:
    """Every variable in value-reference order: states, derivatives, inputs, outputs, params."""
    ders = [FmuVariable(f"der({s.name})", "local", "continuous", f"time derivative of {s.name}",
                        unit=derivative_unit(s.unit), derivative=i + 1)
            for i, s in enumerate(src.states)]  # fmt: skip
    return [*src.states, *ders, *src.inputs, *src.outputs, *src.parameters]


def _guid(src: FmuSource, variables: list[FmuVariable], integrator: str, tmpl_hash: str,
          version: str) -> str:  # fmt: skip
    """A hash of the inputs as a GUID: sources, variables, calls, integrator, templates and
    the FMI version (FMI 2.0's hash leaves the version out, as before FMI 3.0 was added)."""
    data = json.dumps({
        "identifier": src.identifier,
        "modules": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in src.modules.items()},
        "variables": [vars(v) for v in variables],
        "model": None if src.model is None else vars(src.model),
        "loop": None if src.loop is None else vars(src.loop),
        "integrator": integrator, "templates": tmpl_hash,
        **({} if version == "2.0" else {"fmi_version": version}),
    }, sort_keys=True)  # fmt: skip
    return "{" + str(uuid.UUID(bytes=hashlib.sha256(data.encode()).digest()[:16])) + "}"


def _layout(src: FmuSource) -> dict[str, int]:
    """Where each group of variables starts in the value references (and the wrapper's v[])."""
    n = len(src.states)
    return {"z": 0, "dz": n, "inputs": 2 * n, "outputs": 2 * n + len(src.inputs),
            "parameters": 2 * n + len(src.inputs) + len(src.outputs)}  # fmt: skip


def _calls_context(src: FmuSource, method, layout: dict[str, int]) -> dict:
    """What the wrapper template calls, as data: ``model`` or ``loop`` (the other None), the
    value reference from which a change needs the parameters prepared anew, the tableau."""
    if src.model is not None:
        m = src.model
        model = {"name": m.name, "n_u": m.n_inputs, "n_d": m.n_disturbances,
                 "has_p": m.has_parameters}  # fmt: skip
        return {"model": model, "closed": None, "prepare_from": layout["parameters"],
                **integrator_context(method)}  # fmt: skip
    c = src.loop
    loop = {
        "module": c.module, "MOD": Code(c.module.upper()), "n_p": len(c.p_sources),
        "p_refs": [layout[group] + k for group, k in c.p_sources], "n_row": c.n_row,
        "output_offsets": list(c.output_offsets), "output_rows": list(c.output_rows),
        "tableau": list(INTEGRATORS).index(method.name), "substeps": c.substeps,
    }  # fmt: skip
    return {"model": None, "closed": loop, "prepare_from": layout["inputs"],
            **integrator_context(method)}  # fmt: skip


def _wrapper_name(src: FmuSource, version: FmiVersion) -> str:
    """The wrapper's file name in ``sources/``: ``<identifier>_fmi2.c`` or ``_fmi3.c``."""
    return f"{src.identifier}_fmi{version.name[0]}.c"


def _c_sources(src: FmuSource, version: FmiVersion) -> list[str]:
    """The C files an importer compiles, sorted: the generated modules' and the wrapper."""
    return sorted([k for k in src.modules if k.endswith(".c")] + [_wrapper_name(src, version)])


def _xml(src: FmuSource, variables, ids: dict, templates: Path | None,
         version: FmiVersion) -> str:  # fmt: skip
    """modelDescription.xml (``ids``: identifier, origin, guid, input hash); FMI 3.0's
    independent variable ``time`` is in seconds."""
    n = len(src.states)
    index = {id(v): i + 1 for i, v in enumerate(variables)}
    description = src.description
    if src.renamed:
        description += "; renamed (fmi_name rule): " + ", ".join(
            f"{a} -> {b}" for a, b in sorted(src.renamed.items())
        )
    units = {v.unit for v in variables if v.unit} | ({"s"} if version.name == "3.0" else set())
    return render(version.xml_template, {
        **ids, "template": version.xml_template, "description": description,
        "sources": _c_sources(src, version),
        "units": sorted(units),
        "stop_time": repr(float(src.stop_time)), "step_size": repr(float(src.step_size)),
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


def render_fmu(src: FmuSource, integrator: str = DEFAULT_INTEGRATOR,
               templates: Path | None = None, fmi: str = "2") -> dict[str, str]:  # fmt: skip
    """The text files of an FMU, ``{path in the archive: text}``: modelDescription.xml and
    ``sources/*``. ``integrator`` is the Co-Simulation tableau: a model's whole step, a closed
    loop's controller blocks (its plant takes RK4 steps, as the loop driver's sampled method).
    ``fmi`` is the FMI version (:func:`fmi_version`)."""
    version = fmi_version(fmi)
    method = tableau(integrator)
    variables = _variables(src)
    tmpl_hash = templates_hash(templates)  # every folder: an FMU renders c/, numpy/ and fmu/
    guid = _guid(src, variables, method.name, tmpl_hash, version.name)
    ids = {"identifier": src.identifier, "origin": src.origin, "guid": guid,
           "input_hash": hashlib.sha256(guid.encode()).hexdigest()}  # fmt: skip
    layout = _layout(src)
    c_text = render(version.c_template, {
        **ids, "template": version.c_template,
        "includes": sorted(k for k in src.modules if k.endswith(".h")),
        "n_states": len(src.states), "n_inputs": len(src.inputs),
        "n_outputs": len(src.outputs), "n_parameters": len(src.parameters),
        "n_variables": len(variables), "layout": layout,
        "start_table": [{"value": Code(repr(float(v.start)) if v.start is not None else "0.0"),
                         "name": v.name} for v in variables],
        **_calls_context(src, method, layout),
    }, templates)  # fmt: skip
    files = {"modelDescription.xml": _xml(src, variables, ids, templates, version),
             f"sources/{_wrapper_name(src, version)}": c_text}  # fmt: skip
    if version.build_template is not None:
        files["sources/buildDescription.xml"] = render(version.build_template, {
            **ids, "template": version.build_template, "sources": _c_sources(src, version),
        }, templates)  # fmt: skip
    files.update({f"sources/{k}": v for k, v in src.modules.items()})
    return dict(sorted(files.items()))


def _compiler(name: str | None) -> str | None:
    if name is not None:
        return name if find_compiler(name) else None
    return next((c for c in ("gcc", "cc") if find_compiler(c)), None)


def compile_fmu(identifier: str, files: dict[str, str], compiler: str, fmi: str = "2") -> bytes:
    """The Linux x86-64 shared library of an FMU's sources, compiled strictly (``-O2``,
    relative paths in a temporary folder, so the binary does not depend on where it was
    built), against the headers of FMI version ``fmi``."""
    version = fmi_version(fmi)
    headers = fmi_headers_dir(version)
    with tempfile.TemporaryDirectory(prefix="modelgen-fmu-") as tmp:
        root = Path(tmp)
        for rel, text in files.items():
            if rel.startswith("sources/"):
                (root / rel).parent.mkdir(parents=True, exist_ok=True)
                (root / rel).write_text(text)
        for h in version.headers:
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
        out.append((loop_module_name(module),
                    lambda r=targets[module]: loop_fmu_source(r, options.templates)))  # fmt: skip
    return out


def plan_fmus(options: FmuOptions, warn: Callable[[str], None] | None = None,
              progress: Callable[[str, str], None] | None = None) -> dict[str, bytes]:  # fmt: skip
    """The output folder in memory: ``<identifier>.fmu`` per FMU, ``manifest.json`` and the
    marker. ``warn`` receives one line per model skipped (no parameter values) and for a
    missing compiler (source-only FMUs)."""
    from modelgen.codegen.cache import versions as tool_versions

    say = warn or (lambda _m: None)
    version = fmi_version(options.fmi_version)
    tableau(options.integrator)
    compiler = _compiler(options.compiler)
    if compiler is None:
        wanted = options.compiler or "gcc or cc"
        say(f"no C compiler ({wanted}) found: writing source-only FMUs "
            f"(no binaries/{version.platform})")  # fmt: skip
    else:
        fmi_headers_dir(version)  # fail before the slow part when FMPy is missing
    tree: dict[str, bytes] = {}
    entries: dict[str, dict] = {}
    explicit = bool(options.models)
    for label, make in _sources(options):
        if progress:
            progress(label, "generating")
        try:
            src = make()
        except MissingParameterValues as err:
            if explicit:
                raise
            say(f"{label}: no FMU: {err}")
            continue
        files = render_fmu(src, options.integrator, options.templates, options.fmi_version)
        members = {k: v.encode() for k, v in files.items()}
        if compiler is not None:
            if progress:
                progress(label, "compiling")
            members[f"binaries/{version.platform}/{src.identifier}.so"] = compile_fmu(
                src.identifier, files, compiler, options.fmi_version)  # fmt: skip
        data = zip_fmu(members)
        rel = f"{src.identifier}.fmu"
        tree[rel] = data
        guid = re.search(r'(?:guid|instantiationToken)="([^"]+)"',
                         files["modelDescription.xml"]).group(1)  # fmt: skip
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
        "fmi_version": version.name, "fmus": entries,
        "files": {rel: hashlib.sha256(d).hexdigest() for rel, d in tree.items()},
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
