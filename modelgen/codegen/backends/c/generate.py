"""The C99 backend: a header and a source file for a set of SymbolicFunctions.

Each function ``f`` of a module ``name`` becomes ::

    int name_f(const name_real *MODELGEN_RESTRICT in1, ..., name_real *MODELGEN_RESTRICT out1, ...);

inputs first (``const``), outputs last, every pointer ``restrict``; ``name_real`` is the module's
one real type (``double`` or ``float``, fixed at generation time). The functions use no heap, no
globals and no statics (re-entrant). They return 0, or 1 when the sum of the computed
(non-constant) output entries is not finite, i.e. an entry is NaN or infinite (or the entries are
so large that their sum overflows): a singularity (a division by zero, a call off its domain), an
overflow (``exp``, a product of large numbers) or a non-finite input. Every function with a
computed entry checks, whether or not it divides: status 0 means every output is finite. One
addition per entry and one test: cheaper than testing every entry.
Define ``MODELGEN_NO_STATUS_CHECK`` to compile the check out, or generate without it
(``CConfig(status_check=False)``, :mod:`.config`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import sympy as sp

from modelgen.codegen.backends.c.config import DEFAULT_CONFIG, CConfig
from modelgen.codegen.backends.c.printer import CPrinter
from modelgen.codegen.function import Layout, SymbolicFunction
from modelgen.codegen.prepared import PREPARE_FUNCTION, PREPARED_ARG, PreparedParams
from modelgen.codegen.program import OpCount, Program, build_program
from modelgen.codegen.templating import Code, render
from modelgen.errors import ModelgenError

__all__ = ["generate_c", "c_function_context", "function_context", "CHECK_SUM",
           "HEADER_TEMPLATE", "SOURCE_TEMPLATE", "MAIN_TEMPLATE"]  # fmt: skip

HEADER_TEMPLATE = "c/header.h.jinja"
SOURCE_TEMPLATE = "c/source.c.jinja"
MAIN_TEMPLATE = "c/main.c.jinja"


#: The running sum of the computed entries that the status check tests (reserved name).
CHECK_SUM = "check_sum_"
#: The status the certified functions OR their domain flags into (reserved name).
FM_STATUS = "fm_status_"


def _wrap(text: str, width: int = 92) -> list[str]:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if cur and len(cur) + 1 + len(w) > width:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}" if cur else w
    if cur:
        lines.append(cur)
    return lines


def _element_docs(names: Sequence[str], arg: str) -> list[str]:
    items = [f"{arg}[{k}] = {n}" for k, n in enumerate(names)]
    return _wrap(", ".join(items))


def c_function_context(
    module: str, program: Program, config: CConfig = DEFAULT_CONFIG,
    prepared: PreparedParams | None = None, fills_prepared: bool = False,
) -> dict:  # fmt: skip
    """The template context for one function (names, declarations, documented body lines),
    in ``config``'s real type, with the status check unless ``config.status_check`` is False.

    With ``prepared``, an input named ``prm`` is the module's prepared-parameter struct
    (``prm->p[i]``, ``prm->k[j]``); ``fills_prepared`` marks the ``prepare`` function itself,
    whose output is stored into that struct."""
    fn = program.function
    if fn.c_kernel is not None:  # its own C body (SymbolicFunction.c_kernel)
        return fn.c_kernel.c_context(module, program, config)
    real = f"{module}_real"
    c_name = f"{module}_{fn.name}"
    names: dict[sp.Symbol, str] = {}
    for a in fn.inputs:
        for k, s in enumerate(a.flat):
            names[s] = f"{a.name}[{k}]"
    if prepared is not None and not fills_prepared:
        names.update(prepared.c_names())
    for asg in program.assignments:
        names[asg.symbol] = asg.symbol.name
    printer = CPrinter(names, precision=config.precision, context=f"function {c_name!r}")
    body: list[str] = []
    stores = list(program.stores)
    lvalue = {o.name: o.name for o in fn.outputs}
    if fills_prepared:
        assert prepared is not None
        body += [f"{PREPARED_ARG}->p[{i}] = {prepared.arg.name}[{i}];"
                 for i in range(prepared.n_parameters)]  # fmt: skip
        lvalue = {fn.outputs[0].name: f"{PREPARED_ARG}->k"}
        stores = stores if prepared.n_entries else []
    fast = _fast_calls(program, config)
    if fast:
        body.append(f"uint8_t {FM_STATUS} = 0U;")
    for asg in program.assignments:
        if asg.symbol in fast:
            arg = printer.doprint(asg.expr.args[0])
            expr = f"modelgen_fm_{fast[asg.symbol]}f({arg}, &{FM_STATUS})"
        else:
            expr = printer.doprint(asg.expr)
        body.append(f"const {real} {asg.symbol.name} = {expr};")
    # Constants (structural zeros included) cannot be non-finite: check computed entries only.
    # Every function with one checks, not only those that divide: a NaN input, exp() or a
    # product overflowing makes a non-finite output too, and status 0 promises finite outputs
    # (the fuzz harness found auv_earth_4dof_output returning 0 with y = NaN).
    checked = [f"{lvalue[st.output]}[{st.index}]" for st in stores if not st.is_constant]
    check = bool(checked) and config.status_check
    for st in stores:
        entry = f"{lvalue[st.output]}[{st.index}]"
        body.append(f"{entry} = {printer.doprint(st.expr)};")
        # The check's sum is accumulated as the entries are stored, so that no entry stays
        # live in a register until the end (a sum after the last store made GCC keep them all
        # and spill: 285 instead of 198 instructions for auv_earth_4dof_rhs).
        if check and not st.is_constant:
            if entry == checked[0]:
                body.append(f"{real} {CHECK_SUM} = {entry};")
            else:
                body.append(f"{CHECK_SUM} += {entry};")
    used = {a.name for a in fn.inputs if program.used_inputs.get(a.name) or fills_prepared}
    ctx = function_context(module, fn, body, check, used, program.op_count, _ops_text(program),
                           prepared=prepared is not None,
                           fills_prepared=fills_prepared)  # fmt: skip
    ctx["fm_status"] = FM_STATUS if fast else None
    return ctx


def _fast_calls(program: Program, config: CConfig) -> dict[sp.Symbol, str]:
    """The program's temporaries whose call ``config.fast_calls`` gives the certified
    function (:mod:`modelgen.codegen.fastmath.budget`), with that function's name: a call's
    temporary is matched by its call over the inputs (earlier temporaries substituted)."""
    from modelgen.codegen.fastmath.budget import site_function

    wanted = {call for name, call in config.fast_calls if name == program.function.name}
    if not wanted:
        return {}
    full: dict[sp.Symbol, sp.Expr] = {}
    out = {}
    for asg in program.assignments:
        full[asg.symbol] = asg.expr.xreplace(full)
        name = site_function(asg.expr)
        if name is not None and str(full[asg.symbol]) in wanted:
            out[asg.symbol] = name
    missing = wanted - {str(full[s]) for s in out}
    if missing:  # the budget's choice must be the C's: never record a call the C does not make
        raise ModelgenError(f"fast math: the chosen call {sorted(missing)[0]} is not one "
                            "temporary of the generated program")  # fmt: skip
    return out


def _ops_text(program: Program) -> str:
    """The cost line of a function's comment."""
    ops = program.op_count
    return (
        f"{ops.total} operations after CSE ({ops.add} add, {ops.mul} mul, {ops.div} div, "
        f"{ops.call} calls); {len(program.assignments)} temporaries; "
        f"{program.structural_zeros} structural zeros written as constants"
    )


#: The double copy of ``p`` in a float module's ``prepare`` computed in double.
WIDE_PARAMETERS = "p_wide_"


def wide_prepare_context(module: str, prepared: PreparedParams, config: CConfig) -> dict:
    """The template context of a float module's ``prepare`` computed in double
    (``CConfig.wide_prepare``): expressions printed in double over a double copy of ``p``;
    the template declares the copy and the temporaries and rounds each entry to the real type
    once, as it is stored. Its status is 1 when an entry is not finite as a real (a singular
    set, or one whose entry overflows the real type)."""
    program = prepared.program
    names = {s: f"{WIDE_PARAMETERS}[{k}]" for k, s in enumerate(prepared.arg.flat)}
    names.update({a.symbol: a.symbol.name for a in program.assignments})
    printer = CPrinter(names, precision="double", context=f"function {module}_prepare")
    temps = [{"name": a.symbol.name, "expr": Code(printer.doprint(a.expr))}
             for a in program.assignments]  # fmt: skip
    stores = [{"index": st.index, "expr": Code(printer.doprint(st.expr))}
              for st in (program.stores if prepared.n_entries else ())]  # fmt: skip
    ctx = function_context(module, program.function, [], config.status_check and bool(stores),
                           {prepared.arg.name}, program.op_count, _ops_text(program),
                           prepared=True, fills_prepared=True)  # fmt: skip
    ctx["wide"] = {"p": WIDE_PARAMETERS, "n_p": prepared.n_parameters, "temps": temps,
                   "stores": stores, "source": prepared.arg.name,
                   "struct": PREPARED_ARG}  # fmt: skip
    return ctx


def function_context(module: str, fn: SymbolicFunction, body: list[str], check: bool,
                     used: set[str], ops: OpCount, ops_text: str, uses_memcpy: bool = False,
                     prepared: bool = False, fills_prepared: bool = False) -> dict:  # fmt: skip
    """The template context of a C function from its body lines: its declarations and
    documentation; ``check`` adds the status test of :data:`CHECK_SUM`, ``used`` names the
    inputs the body reads (the others are cast to void)."""
    real = f"{module}_real"
    c_name = f"{module}_{fn.name}"
    struct = f"{module}_params_t"
    args = []
    for a in fn.inputs:
        if prepared and a.name == PREPARED_ARG and not fills_prepared:
            args.append({"name": a.name, "decl": f"const {struct} *MODELGEN_RESTRICT {a.name}",
                         "size": a.size, "used": a.name in used,
                         "doc": [f"{a.name}: the prepared parameters, filled by "
                                 f"{module}_{PREPARE_FUNCTION} (see {struct})"]})  # fmt: skip
            continue
        doc = [f"{a.name}: {a.layout_description}" + (f"; {a.doc}" if a.doc else "")]
        if a.layout is Layout.VECTOR:
            doc += _element_docs([s.name for s in a.flat], a.name)
        args.append(
            {
                "name": a.name,
                "decl": f"const {real} *MODELGEN_RESTRICT {a.name}",
                "size": a.size,
                "doc": doc,
                "used": a.name in used,
            }
        )
    if fills_prepared:
        args.append(
            {
                "name": PREPARED_ARG,
                "decl": f"{struct} *MODELGEN_RESTRICT {PREPARED_ARG}",
                "size": 0,
                "used": True,
                "doc": [f"{PREPARED_ARG} (output): the prepared parameters ({struct})"],
            }
        )
    for o in fn.outputs if not fills_prepared else ():
        doc = [f"{o.name} (output): {o.layout_description}" + (f"; {o.doc}" if o.doc else "")]
        if o.element_names:
            doc += _element_docs(list(o.element_names), o.name)
        args.append(
            {
                "name": o.name,
                "decl": f"{real} *MODELGEN_RESTRICT {o.name}",
                "size": o.size,
                "doc": doc,
                "used": True,
            }
        )
    return {
        "name": fn.name,
        "c_name": c_name,
        "doc": _wrap(fn.doc or fn.name),
        "args": args,
        "inputs": [a for a in args if a["decl"].startswith("const")],
        "outputs": [{"name": o.name, "size": o.size} for o in fn.outputs if not fills_prepared],
        "signature": Code(f"int {c_name}(\n    " + ",\n    ".join(a["decl"] for a in args) + ")"),
        "body": [Code(line) for line in body],
        "check_finite": check,
        "check_sum": CHECK_SUM,
        "ops": ops.as_dict(),
        "ops_text": ops_text,
        "uses_memcpy": uses_memcpy,
        "wide": None,  # a float module's prepare computed in double: wide_prepare_context
        "fm_status": None,  # a fast-math function's domain status: c_function_context
    }


def _guard(module: str) -> str:
    return re.sub(r"[^A-Z0-9_]", "_", module.upper()) + "_H"


def generate_c(
    module: str,
    functions: Sequence[SymbolicFunction] | Sequence[Program],
    *,
    config: CConfig = DEFAULT_CONFIG,
    origin: str = "",
    input_hash: str = "",
    templates: str | Path | None = None,
    defines: Sequence[tuple[str, int | str]] = (),
    stateful: dict | None = None,
    prepared: PreparedParams | None = None,
    staged=None,
    notes: Sequence[str] = (),
) -> dict[str, str]:
    """Render ``{module}.h`` and ``{module}.c`` for ``functions`` (SymbolicFunctions or Programs)
    as ``config`` (:class:`.config.CConfig`: real type, target, status check) says; ``notes``
    are lines of prose for the header's banner.

    ``origin`` (e.g. ``"model auv_earth_4dof"``) and ``input_hash`` go into the banner;
    ``defines`` adds ``#define MODULE_NAME value`` lines (sizes) to the header. ``stateful``
    (a controller with internal state; see :func:`modelgen.codegen.render.render_controller`)
    adds ``{module}_state_t`` / ``{module}_params_t`` structs and ``{module}_init`` /
    ``{module}_step`` functions that call the generated functions. ``prepared``
    (:func:`modelgen.codegen.prepared.prepare_functions`; the functions then take ``prm``) adds
    the ``{module}_params_t`` struct and ``{module}_prepare``. A cross target's
    :meth:`modelgen.codegen.targets.Target.header_note` goes into the header's banner.
    ``staged`` (:class:`modelgen.codegen.staged.StagedStep`) gives ``{module}_step``
    its private (static) functions: the stage invariants, the output law with the first
    stage, one later stage. Returns
    ``{filename: text}``.
    Errors name the function being generated.
    """
    from modelgen.codegen.function import check_identifier

    check_identifier(module, "module name")
    contexts = []
    for f in functions:
        program = f if isinstance(f, Program) else None
        name = f.name
        try:
            if program is None:
                program = build_program(f)
            contexts.append(c_function_context(module, program, config, prepared))
        except ModelgenError as err:
            raise ModelgenError(f"function {name!r}: {err}") from None
    prepared_ctx = None
    if prepared is not None:
        prepare = (wide_prepare_context(module, prepared, config) if config.wide_prepare
                   else c_function_context(module, prepared.program, config, prepared,
                                           fills_prepared=True))  # fmt: skip
        prepared_ctx = {
            "struct": f"{module}_params_t",
            "n_p": prepared.n_parameters,
            "n_k": prepared.n_entries,
            "p_docs": _element_docs([s.name for s in prepared.arg.flat], "p"),
            "k_docs": prepared.entry_docs(),
            "singularities": prepared.singularities(),
            "function": prepare,
        }
    private = []
    if staged is not None:
        later = stateful is not None and len(stateful["stages"]) > 1  # Euler has none
        for program in (staged.invariants, staged.first, *((staged.stage,) if later else ())):
            fctx = c_function_context(module, program, config)
            fctx["signature"] = Code("static " + fctx["signature"])
            private.append(fctx)
    banner = {
        "origin": origin or f"module {module}",
        "input_hash": input_hash,
        "precision": config.precision,
        "target_note": config.header_note(),
        "notes": list(notes),
    }
    ctx = {
        "module": module,
        "guard": _guard(module),
        "real": f"{module}_real",
        "real_type": config.precision,
        "functions": contexts,
        "private_functions": private,
        "uses_memcpy": any(c["uses_memcpy"] for c in contexts),
        "uses_fastmath": any(c.get("fm_status") for c in contexts),
        "banner": banner,
        "defines": [
            (f"{module.upper()}_{k}", v)
            for k, v in [
                *defines,
                *((("N_PREPARED", prepared.n_entries),) if prepared is not None else ()),
            ]
        ],
        # identifiers, numbers and prose only (the C syntax is in the templates): escaped as
        # every other value
        "stateful": stateful,
        "prepared": prepared_ctx,
        "status_check": config.status_check,
        "check_sum": CHECK_SUM,
    }
    header = render(HEADER_TEMPLATE, {**ctx, "template": HEADER_TEMPLATE}, templates)
    source = render(SOURCE_TEMPLATE, {**ctx, "template": SOURCE_TEMPLATE}, templates)
    return {f"{module}.h": header, f"{module}.c": source}
