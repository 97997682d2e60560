"""The MATLAB/Octave backend: one vectorised ``.m`` function file per function of a module.

``<module>_<function>.m`` takes each input as a matrix whose *column* holds one point's stored
entries (``n x N``: N columns evaluate N points in one call; a column ``n x 1`` is one point,
as a Simulink MATLAB Function block passes it; an input with one column serves every point)
and returns each output as ``n x N`` for a vector or a packed symmetric matrix, ``r x c x N``
for a matrix (``r x c`` for one point), then ``status`` (``1 x N``: 0, or 1 where an output
entry is not finite, the C functions' status). Stored entries are the C
layouts: a matrix input row-major, a symmetric one its packed upper triangle. A model's
functions take the parameter vector ``p`` and call ``<module>_prepare(p)`` for the derived
entries, as the numpy module does.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import sympy as sp

from modelgen.codegen.backends.matlab.printer import MATLAB_FUNCTIONS, MatlabPrinter
from modelgen.codegen.function import Layout, SymbolicFunction
from modelgen.codegen.prepared import PREPARE_FUNCTION, PREPARED_ARG, PreparedParams
from modelgen.codegen.program import Program, build_program
from modelgen.codegen.templating import Code, render
from modelgen.errors import ModelgenError

__all__ = ["FUNCTION_TEMPLATE", "MAX_NAME", "generate_matlab", "matlab_name"]

FUNCTION_TEMPLATE = "matlab/function.m.jinja"
#: MATLAB's ``namelengthmax``: a longer function name cannot be called.
MAX_NAME = 63
#: Builtins a generated function calls: no argument or local may shadow them.
_CALLED = frozenset({"zeros", "max", "size", "isfinite", "any", "all", "reshape", "double",
                     "permute", "numel"}) | frozenset(MATLAB_FUNCTIONS.values())  # fmt: skip


def matlab_name(module: str, function: str, kind: str = "module") -> str:
    """``<module>_<function>``, refused when MATLAB cannot call it (over :data:`MAX_NAME`
    characters), naming the module."""
    name = f"{module}_{function}"
    if len(name) > MAX_NAME:
        raise ModelgenError(
            f"{kind} {module!r}: MATLAB function name {name!r} has {len(name)} characters, "
            f"over MATLAB's {MAX_NAME}: rename the {kind}"
        )
    return name


def _shape_doc(shape: tuple[int, int], layout: Layout, arg: bool) -> str:
    """The storage of one argument in MATLAB's 1-based terms (the C layouts' words are
    0-based offsets)."""
    r, c = shape
    if layout is Layout.MATRIX and arg:
        return f"the {r} x {c} matrix's entries row by row: (i, j) in row (i-1)*{c} + j"
    if layout is Layout.MATRIX:
        return f"{r} x {c} matrix, (i, j) = entry (i, j)"
    if layout is Layout.SYMMETRIC:
        return f"the {r} x {r} symmetric matrix's packed upper triangle, row by row"
    return f"vector of {r}"


def _wrapped(text: str) -> list[str]:
    return textwrap.wrap(text, 80, break_long_words=False, break_on_hyphens=False) or [""]


def _element_docs(a, names: Sequence[str]) -> list[str]:
    """``x(1) = u_b, x(2) = v_b, ...`` (1-based rows, as MATLAB indexes)."""
    return _wrapped(", ".join(f"{a}({k + 1}) = {n}" for k, n in enumerate(names))) if names else []


def _function_context(module: str, program: Program, kind: str,
                      prepared: PreparedParams | None = None) -> dict:  # fmt: skip
    fn = program.function
    names: dict[sp.Symbol, str] = {}
    loads: list[str] = []
    inputs = list(fn.inputs)
    for a in fn.inputs:
        used = program.used_inputs.get(a.name, ())
        if prepared is not None and a.name == PREPARED_ARG:
            n_p = prepared.n_parameters
            inputs[inputs.index(a)] = prepared.arg
            for k, s in enumerate(a.flat):
                names[s] = f"p_{k}" if k < n_p else f"k_{k - n_p}"
            if any(k >= n_p for k in used):
                loads.append(f"k_ = {matlab_name(module, PREPARE_FUNCTION, kind)}(p);")
            loads += [f"p_{k} = p({k + 1},:);" if k < n_p else f"k_{k - n_p} = k_({k - n_p + 1},:);"
                      for k in used]  # fmt: skip
            continue
        for k, s in enumerate(a.flat):
            names[s] = f"{a.name}_{k}"
            if k in used:
                loads.append(f"{a.name}_{k} = {a.name}({k + 1},:);")
    for asg in program.assignments:
        names[asg.symbol] = asg.symbol.name
    taken = {a.name for a in inputs} | {o.name for o in fn.outputs} | set(names.values())
    clash = sorted(taken & (_CALLED | {"status", "N_", "k_"}))
    if clash:
        raise ModelgenError(f"function {fn.name!r}: name {clash[0]!r} would shadow a MATLAB "
                            "builtin or local the generated function uses")  # fmt: skip
    printer = MatlabPrinter(names, context=f"function {fn.name!r}")
    body = [f"{a.symbol.name} = {printer.doprint(a.expr)};" for a in program.assignments]
    stores, outputs = [], []
    for o in fn.outputs:
        if o.layout is Layout.MATRIX:
            r, c = o.shape
            shape, size = f"{r} x {c} x N", f"{r}, {c}, N_"
            index = [f"{k // c + 1}, {k % c + 1}, :" for k in range(o.size)]
        else:
            shape, size = f"{o.size} x N", f"{o.size}, N_"
            index = [f"{k + 1}, :" for k in range(o.size)]
        doc = f"{o.name}: {shape}, {_shape_doc(o.shape, o.layout, False)}"
        elements = _element_docs(o.name, list(o.element_names or ()))
        outputs.append({"name": o.name, "size": Code(size), "elements": elements,
                        "doc": _wrapped(doc + (f"; {o.doc}" if o.doc else ""))})  # fmt: skip
        # the output starts as zeros: a structural zero needs no store
        stores += [f"{o.name}({index[st.index]}) = {printer.doprint(st.expr)};"
                   for st in program.stores if st.output == o.name and st.expr != 0]  # fmt: skip
    return {
        "name": matlab_name(module, fn.name, kind),
        "doc": _wrapped(fn.doc or fn.name),
        "inputs": [
            {
                "name": a.name,
                "doc": _wrapped(
                    f"{a.name}: {a.size} x N, {_shape_doc(a.shape, a.layout, True)}"
                    + (f"; {a.doc}" if a.doc else "")
                ),
                "elements": _element_docs(a.name, [s.name for s in a.flat])
                if a.layout is Layout.VECTOR
                else [],
            }
            for a in inputs
        ],  # fmt: skip
        "loads": [Code(line) for line in loads],
        "body": [Code(line) for line in body],
        "stores": [Code(line) for line in stores],
        "outputs": outputs,
        "ops_text": f"{program.op_count.total} operations after CSE",
    }


def generate_matlab(
    module: str,
    functions: Sequence[SymbolicFunction] | Sequence[Program],
    *,
    kind: str = "module",
    origin: str = "",
    input_hash: str = "",
    templates: str | Path | None = None,
    prepared: PreparedParams | None = None,
) -> dict[str, str]:
    """``{<module>_<function>.m: text}`` for ``functions`` (and ``<module>_prepare.m`` with
    ``prepared``, whose functions then take ``p``, as in numpy). A name MATLAB cannot call
    is refused naming the ``kind`` (``"model"``, ``"controller"``) and module."""
    contexts = []
    if prepared is not None:
        contexts.append(_function_context(module, prepared.program, kind))
    for f in functions:
        try:
            program = f if isinstance(f, Program) else build_program(f)
            contexts.append(_function_context(module, program, kind, prepared))
        except ModelgenError as err:
            if str(err).startswith(f"{kind} {module!r}"):
                raise
            raise ModelgenError(f"function {f.name!r}: {err}") from None
    banner = {"origin": origin or f"module {module}", "input_hash": input_hash}
    return {
        f"{c['name']}.m": render(FUNCTION_TEMPLATE, {"f": c, "banner": banner,
                                                     "template": FUNCTION_TEMPLATE}, templates)
        for c in contexts
    }  # fmt: skip
