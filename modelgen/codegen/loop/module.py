"""A closed loop as a generated module: its functions in C and numpy, and its C driver.

:func:`render_loop` renders the loop's SymbolicFunctions (:mod:`~modelgen.codegen.loop.wiring`)
like any model's (the parameter vector ``p`` prepared once per set by ``<name>_prepare``), and
the simulation driver ``<name>_driver.c``/``.h`` from ``templates/c/loop_driver.*.jinja``:
fixed-step explicit Runge-Kutta (the tableaus of :mod:`modelgen.codegen.integrators`), an
adaptive Dormand-Prince 5(4) with dense output and event location, a Rosenbrock method on
``loop_jac`` for stiff loops, and the sampled-data loop. The driver's C takes caller-owned
arrays and allocates nothing (docs/codegen.md, "The closed-loop driver").
"""

from __future__ import annotations

from pathlib import Path

from modelgen.codegen.backends.c import DEFAULT_CONFIG, CConfig
from modelgen.codegen.controllers import functions_hash
from modelgen.codegen.integrators import INTEGRATORS
from modelgen.codegen.loop.wiring import DOMAIN_ROLE, LoopFunctions
from modelgen.codegen.names import check_module_name
from modelgen.codegen.render import ModelOutput, _model_programs, integrator_context, render_module
from modelgen.codegen.templating import Code, render

__all__ = ["DRIVER_HEADER_TEMPLATE", "DRIVER_SOURCE_TEMPLATE", "ESCAPE_NORM", "SAMPLE_WORK_ROWS",
           "render_loop", "loop_module_name", "output_offsets"]  # fmt: skip

DRIVER_HEADER_TEMPLATE = "c/loop_driver.h.jinja"
DRIVER_SOURCE_TEMPLATE = "c/loop_driver.c.jinja"

#: ||P||_2 above which a monitored block has escaped (a finite escape time): the verifier's
#: threshold, written into the driver.
ESCAPE_NORM = 1e6
#: Rows of n_z reals that one sample of the sampled-data loop (``<name>_sample``) works in.
SAMPLE_WORK_ROWS = 14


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


def _tableau_rows(method) -> dict:
    """A tableau as full rows for a C array initialiser."""
    n = method.stages
    rows = [[repr(float(row[j])) if j < len(row) else "0.0" for j in range(n)] for row in method.a]
    return {"a_rows": rows, "b_row": [repr(float(b)) for b in method.b]}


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
            {"id": k, **integrator_context(t), **_tableau_rows(t)}
            for k, t in enumerate(INTEGRATORS.values())
        ],  # fmt: skip
    }


def render_loop(
    loop: LoopFunctions,
    name: str,
    origin: str,
    config: CConfig = DEFAULT_CONFIG,
    templates: Path | None = None,
) -> ModelOutput:
    """Every file of the loop module ``name`` in memory (bare file names): header, source and
    numpy module of the loop functions, and the driver's header and source. ``origin`` is the
    banner's provenance (the scenario case)."""
    check_module_name(name)
    functions = list(loop.functions)
    prepared, programs = _model_programs(name, functions)
    L = loop.layout
    defines = [("N_Z", L.n_z), ("N_P", L.n_p), ("N_STATES", L.n_states),
               ("N_REFERENCE", L.n_reference), ("N_INPUTS", L.n_inputs),
               ("N_PARAMETERS", L.n_p)]  # fmt: skip
    input_hash = functions_hash(functions)
    out = render_module("loop", name, programs, config=config, origin=origin,
                        input_hash=input_hash, templates=templates, defines=defines,
                        prepared=prepared)  # fmt: skip
    context = _driver_context(loop, name, config, prepared is not None)
    context["banner"] = {"origin": origin, "input_hash": input_hash}
    for rel, template in ((f"{name}_driver.h", DRIVER_HEADER_TEMPLATE),
                          (f"{name}_driver.c", DRIVER_SOURCE_TEMPLATE)):  # fmt: skip
        out.files[rel] = render(template, {**context, "template": template}, templates)
    return out
