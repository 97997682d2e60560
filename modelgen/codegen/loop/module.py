"""A closed loop as a generated module: its functions in C and numpy, and its C driver.

:func:`render_loop` renders the loop's SymbolicFunctions (:mod:`~modelgen.codegen.loop.wiring`)
like any model's (the parameter vector ``p`` prepared once per set by ``<name>_prepare``), and
the simulation driver ``<name>_driver.c``/``.h`` from ``templates/c/loop_driver.*.jinja``:
fixed-step explicit Runge-Kutta (the tableaus of :mod:`modelgen.codegen.integrators`), an
adaptive Dormand-Prince 5(4) with dense output and event location, a Rosenbrock method on
``loop_jac`` for stiff loops, and the sampled-data loop, which also runs with injected faults
and the fault policy (``<name>_simulate_faults``: the policy's numbers and the fault windows
are data the caller passes, :mod:`modelgen.controllers.faults`). The driver's C takes
caller-owned arrays and allocates nothing (docs/codegen.md, "The closed-loop driver").

The sampled-data method holds the controller's signals (t, the plant and reference part of
``z``) over a sample, so its controller step is *staged* as a controller's ``*_step`` is
(:func:`~modelgen.codegen.staged.stage_split` over u and ``loop_controller_rhs``, the block
entries of ``z`` changing): ``loop_controller_invariants`` once a sample (the T-S memberships
and weights, everything that reads no block), ``loop_controller_first`` (u and the first
stage, both at the sample's state) and ``loop_controller_stage`` (a later stage). They are
public functions of the loop module (the driver is another translation unit; the numpy loop
calls the same three). The continuous methods are not staged: there the plant moves within a
step, so what the controller reads changes at every stage and nothing is invariant but what
``<name>_prepare`` already hoists.
"""

from __future__ import annotations

from pathlib import Path

from modelgen.codegen.backends import loop_backends
from modelgen.codegen.backends.c import DEFAULT_CONFIG, CConfig
from modelgen.codegen.controllers import functions_hash
from modelgen.codegen.function import SymbolicFunction
from modelgen.codegen.integrators import INTEGRATORS
from modelgen.codegen.loop.wiring import (
    DOMAIN_ROLE,
    LOOP_CONTROLLER_RHS,
    LOOP_OUTPUTS,
    LoopFunctions,
)
from modelgen.codegen.names import check_module_name
from modelgen.codegen.program import Program
from modelgen.codegen.render import ModelOutput, _model_programs, integrator_context, render_module
from modelgen.codegen.staged import StagedStep, StageNames, stage_split
from modelgen.codegen.templating import Code, render
from modelgen.controllers.faults import FAULT_KINDS, FAULT_STATUS, FLAGS

__all__ = ["DRIVER_HEADER_TEMPLATE", "DRIVER_SOURCE_TEMPLATE", "ESCAPE_NORM", "LOOP_STAGED",
           "SAMPLE_WORK_ROWS", "render_loop", "cached_loop_files", "loop_module_name",
           "output_offsets", "staged_controller"]  # fmt: skip

DRIVER_HEADER_TEMPLATE = "c/loop_driver.h.jinja"
DRIVER_SOURCE_TEMPLATE = "c/loop_driver.c.jinja"

#: ||P||_2 above which a monitored block has escaped (a finite escape time): the verifier's
#: threshold, written into the driver.
ESCAPE_NORM = 1e6
#: Rows of n_z reals that one sample of the sampled-data loop (``<name>_sample``) works in.
SAMPLE_WORK_ROWS = 14

#: The sampled-data method's staged controller step: its three public functions.
LOOP_STAGED = StageNames(
    "loop_controller_invariants",
    "loop_controller_first",
    "loop_controller_stage",
    "The sampled-data step's stage invariants: everything of u and loop_controller_rhs that "
    "reads no controller block (t, the plant and reference entries of z and p are held over "
    "the sample), once a sample.",
    "u and the block derivatives at the sample's state (the first stage), from the stage "
    "invariants at that sample.",
    "The block derivatives at a later stage of the sample (z's blocks at the stage, its plant "
    "and reference entries those of the sample), from the stage invariants at that sample.",
)
#: The law function fused into the staged step (internal: u is ``loop_outputs``' first output).
_LAW = "loop_control"
#: The sampled method's default tableau (the sweep's), whose stages decide whether staging pays.
_STAGES = 4


def loop_module_name(controller_module: str) -> str:
    """The loop module of a controller module: ``<module>_loop``."""
    return f"{controller_module}_loop"


def output_offsets(loop: LoopFunctions) -> dict[str, tuple[int, int]]:
    """``{output: (offset, size)}`` of ``loop_outputs`` in one flat row (the driver writes a
    row per sample, the outputs in order)."""
    out, k = {}, 0
    for o in loop.outputs.outputs:
        out[o.name] = (k, o.size)
        k += o.size
    return out


def _tableau_sums(method) -> dict:
    """What the driver's unrolled steps print of a tableau beyond its nonzero ``a`` terms:
    each stage's time ``c_s`` (the sum of its row, in order, in double: the C's) and every
    ``b`` (the zero ones too: the weighted sum adds every stage)."""
    times = []
    for row in method.a:
        c = 0.0
        for a in row:
            c += float(a)
        times.append(repr(c))
    return {
        "c": times,
        "b_all": [{"k": j + 1, "coef": repr(float(b))} for j, b in enumerate(method.b)],
    }


def staged_controller(loop: LoopFunctions, programs: list[Program]) -> StagedStep | None:
    """The sampled-data step's controller half, staged (the module docstring), from the loop
    module's C programs (``loop_outputs``' u and ``loop_controller_rhs``, in their prepared
    form); None for a loop without controller blocks, when nothing reads only held entries, or
    when staging saves no operation on the derivatives of an RK4 step."""
    if loop.controller_rhs is None:
        return None
    by_name = {p.name: p for p in programs}
    rhs, outs = by_name[LOOP_CONTROLLER_RHS], by_name[LOOP_OUTPUTS].function
    law = SymbolicFunction(_LAW, outs.inputs, outs.outputs[:1], "the output law",
                           outs.intermediates)  # fmt: skip
    blocks = [k for b in loop.layout.blocks for k in range(b.offset, b.offset + b.size)]
    staged = stage_split([law, rhs.function], [LOOP_CONTROLLER_RHS], _LAW, {"z": blocks},
                         LOOP_STAGED, [o.name for o in rhs.function.outputs])  # fmt: skip
    if staged is None or staged.derivative_operations(_STAGES) >= _STAGES * rhs.op_count.total:
        return None
    return staged


def _staged_context(module: str, staged: StagedStep | None) -> dict | None:
    """The driver's calls of the staged step: C names and the invariants' size."""
    if staged is None:
        return None
    return {
        "invariants": f"{module}_{staged.invariants.name}",
        "first": f"{module}_{staged.first.name}",
        "stage": f"{module}_{staged.stage.name}",
        "n_inv": staged.n_invariants,
    }


def _driver_context(loop: LoopFunctions, name: str, config: CConfig, has_prm: bool) -> dict:
    """What the driver templates print: sizes, where the monitors read, the tableaus."""
    L = loop.layout
    offsets = output_offsets(loop)
    domain = [offsets[f] for f in L.extra(DOMAIN_ROLE)]
    monitored = [{"name": b.name, "offset": b.offset, "n": b.rows}
                 for b in L.blocks if b.positive_definite]  # fmt: skip
    rows = max((m["n"] for m in monitored), default=0)
    n_z, n_out = L.n_z, sum(size for _, size in offsets.values())
    ch_size = max(1, rows * rows)
    return {
        "module": name,
        "MOD": Code(name.upper()),
        "real": f"{name}_real",
        "has_prm": has_prm,
        "has_p": L.n_p > 0,
        "n_z": n_z,
        "n_p": L.n_p,
        "n_plant": L.n_states + L.n_reference,
        "n_states": L.n_states,
        "n_inputs": L.n_inputs,
        "fault_kinds": dict(FAULT_KINDS),
        "fault_flags": dict(FLAGS),
        "fault_status": FAULT_STATUS,
        "n_out": n_out,
        "u_offset": offsets["u"][0],
        "output_offsets": [o for o, _ in offsets.values()],
        "monitored": monitored,
        "ch_size": ch_size,
        # k (7), y, z_new, z_old, e, f (3) rows; the outputs; the Cholesky buffer; J and W
        "work": 14 * n_z + n_out + ch_size + 2 * n_z * n_z,
        # one sample (<name>_sample) uses the stage rows only: the k, y, z_old, e and f rows
        "sample_work": SAMPLE_WORK_ROWS * n_z,
        "domain": [{"offset": o, "size": s} for o, s in domain],
        "has_controller_rhs": loop.controller_rhs is not None,
        "has_jac": loop.jac is not None,
        "escape_norm": Code(repr(ESCAPE_NORM)),
        "tableaus": [
            {"id": k, **integrator_context(t), **_tableau_sums(t)}
            for k, t in enumerate(INTEGRATORS.values())
        ],  # fmt: skip
    }


def render_loop(
    loop: LoopFunctions,
    name: str,
    origin: str,
    config: CConfig = DEFAULT_CONFIG,
    templates: Path | None = None,
    staged: bool = True,
) -> ModelOutput:
    """Every file of the loop module ``name`` in memory (bare file names): header, source and
    numpy module of the loop functions, and the driver's header and source. ``origin`` is the
    banner's provenance (the scenario case). ``staged=False`` keeps the sampled-data method on
    whole ``loop_outputs`` and ``loop_controller_rhs`` calls (the reference the staged step is
    compared with)."""
    check_module_name(name)
    functions = list(loop.functions)
    prepared, programs = _model_programs(name, functions)
    step = staged_controller(loop, programs) if staged else None
    if step is not None:
        programs = [*programs, step.invariants, step.first, step.stage]
    L = loop.layout
    defines = [("N_Z", L.n_z), ("N_P", L.n_p), ("N_STATES", L.n_states),
               ("N_REFERENCE", L.n_reference), ("N_INPUTS", L.n_inputs),
               ("N_PARAMETERS", L.n_p)]  # fmt: skip
    input_hash = functions_hash(functions)
    out = render_module("loop", name, programs, config=config, origin=origin,
                        input_hash=input_hash, templates=templates, defines=defines,
                        prepared=prepared, backends=loop_backends())  # fmt: skip
    context = _driver_context(loop, name, config, prepared is not None)
    context["banner"] = {"origin": origin, "input_hash": input_hash}
    context["staged"] = _staged_context(name, step)
    for rel, template in ((f"{name}_driver.h", DRIVER_HEADER_TEMPLATE),
                          (f"{name}_driver.c", DRIVER_SOURCE_TEMPLATE)):  # fmt: skip
        out.files[rel] = render(template, {**context, "template": template}, templates)
    return out


def cached_loop_files(loop: LoopFunctions, name: str, origin: str) -> dict[str, str]:
    """The files of :func:`render_loop` (default configuration and templates), from the build
    cache when the loop's functions, the name, the generator and the templates are unchanged."""
    from modelgen.codegen.cache import Cache, default_cache_dir, generator_hash, sha
    from modelgen.codegen.templating import templates_hash

    key = sha("\n".join((functions_hash(loop.functions), name, generator_hash(),
                         templates_hash(None, ("c", "numpy")))))  # fmt: skip
    cache = Cache(default_cache_dir())
    hit = cache.get("loop", key)
    if hit is not None:
        return hit["files"]
    files = render_loop(loop, name, origin).files
    cache.put("loop", key, {"files": files})
    return files
