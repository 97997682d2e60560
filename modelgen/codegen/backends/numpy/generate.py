"""The numpy backend: one Python module per set of SymbolicFunctions, importing only numpy.

Every generated function takes its inputs as arrays whose *last* axis holds the stored entries
(``x.shape == (..., n)``); leading axes are batch axes and broadcast against each other (a
parameter vector of shape ``(k,)`` serves a whole batch of states). Each output comes back with
shape ``batch + (n,)`` for a vector, ``batch + (r, c)`` for a matrix and ``batch + (n(n+1)/2,)``
for a packed symmetric matrix. A function with several outputs returns a tuple.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from collections.abc import Sequence
from pathlib import Path

import sympy as sp

from modelgen.codegen.backends.numpy.printer import NumpyPrinter
from modelgen.codegen.function import Layout, SymbolicFunction
from modelgen.codegen.prepared import PREPARE_FUNCTION, PREPARED_ARG, PreparedParams
from modelgen.codegen.program import Program, build_program
from modelgen.codegen.templating import Code, render
from modelgen.errors import ModelgenError

__all__ = ["generate_numpy", "load_numpy_module", "MODULE_TEMPLATE"]

MODULE_TEMPLATE = "numpy/module.py.jinja"


def _function_context(program: Program, prepared: PreparedParams | None = None) -> dict:
    fn = program.function
    names: dict[sp.Symbol, str] = {}
    loads = []
    uses = _symbol_uses(program)
    inputs = list(fn.inputs)
    for a in fn.inputs:
        used = program.used_inputs.get(a.name, ())
        if prepared is not None and a.name == PREPARED_ARG:
            # the module's functions take p; the entries prepare(p) gives are read like an input
            n_p = prepared.n_parameters
            inputs[inputs.index(a)] = prepared.arg
            for k, s in enumerate(a.flat[:n_p]):
                names[s] = f"p_{k}"
            for j, s in enumerate(a.flat[n_p:]):
                names[s] = f"k_{j}"
            if any(k < n_p for k in used):
                loads.append("p_ = _entries(p, False)")
            if any(k >= n_p for k in used):
                loads.append(f"k_ = _entries({PREPARE_FUNCTION}(p), False)")
            loads += [f"p_{k} = p_[{k}]" if k < n_p else f"k_{k - n_p} = k_[{k - n_p}]"
                      for k in used]  # fmt: skip
            continue
        if used:
            # Entry k is read as e[k] of _entries(a): a numpy scalar for an unbatched input (not
            # the 0-d array a[..., k] is), and for a batch a contiguous copy when its entries are
            # used at least twice as often as the input has entries (a copy is one pass over it;
            # arithmetic on strided views is slower); see docs/codegen.md.
            contiguous = sum(uses.get(s, 0) for s in a.flat) >= 2 * a.size
            loads.append(f"{a.name}_ = _entries({a.name}, {contiguous})")
        for k, s in enumerate(a.flat):
            local = f"{a.name}_{k}"
            names[s] = local
            if k in used:
                loads.append(f"{local} = {a.name}_[{k}]")
    for asg in program.assignments:
        names[asg.symbol] = asg.symbol.name
    locals_ = set(names.values()) | {f"{a.name}_" for a in inputs}
    if prepared is not None:
        locals_ |= {"k_", "p_"}
    clash = locals_ & ({a.name for a in inputs} | {fn.name})
    if clash:
        raise ModelgenError(f"function {fn.name!r}: local name {sorted(clash)[0]!r} clashes")
    printer = NumpyPrinter(names, context=f"function {fn.name!r}")
    body = [f"{a.symbol.name} = {printer.doprint(a.expr)}" for a in program.assignments]
    stores = []
    outputs = []
    for o in fn.outputs:
        if o.layout is Layout.MATRIX:
            shape = f"({o.shape[0]}, {o.shape[1]})"
            index = [f"{k // o.shape[1]}, {k % o.shape[1]}" for k in range(o.size)]
        else:
            shape = f"({o.size},)"
            index = [str(k) for k in range(o.size)]
        outputs.append({"name": o.name, "shape": shape, "doc": o.layout_description,
                        "what": o.doc})  # fmt: skip
        for st in program.stores:
            if st.output == o.name:
                stores.append(f"{o.name}[..., {index[st.index]}] = {printer.doprint(st.expr)}")
    ops = program.op_count
    return {
        "name": fn.name,
        "doc": fn.doc or fn.name,
        "inputs": [
            {"name": a.name, "size": a.size, "doc": a.layout_description, "what": a.doc}
            for a in inputs
        ],
        "loads": [Code(line) for line in loads],
        "body": [Code(line) for line in body],
        "stores": [Code(line) for line in stores],
        "outputs": outputs,
        "ops_text": f"{ops.total} operations after CSE",
    }


def _symbol_uses(program: Program) -> dict[sp.Symbol, int]:
    """How many times each symbol occurs in the program's expressions (as tree leaves)."""
    uses: dict[sp.Symbol, int] = {}
    for e in [a.expr for a in program.assignments] + [s.expr for s in program.stores]:
        for node in sp.preorder_traversal(e):
            if isinstance(node, sp.Symbol):
                uses[node] = uses.get(node, 0) + 1
    return uses


def generate_numpy(
    module: str,
    functions: Sequence[SymbolicFunction] | Sequence[Program],
    *,
    origin: str = "",
    input_hash: str = "",
    templates: str | Path | None = None,
    stateful: dict | None = None,
    prepared: PreparedParams | None = None,
    parameters: dict | None = None,
) -> dict[str, str]:
    """Render ``{module}.py`` for ``functions``; returns ``{filename: text}``. ``stateful`` (a
    controller with state blocks, see :func:`modelgen.codegen.render.render_controller`) adds
    ``init(params)`` and ``step(state, params, *signals, dt)``. With ``prepared``
    (:func:`modelgen.codegen.prepared.prepare_functions`, the functions taking ``prm``) the
    module's functions still take ``p``: they call the module's ``prepare(p)``, which returns
    the derived entries ``k`` the C struct holds, and read those. ``parameters`` (a model's:
    ``{"names", "default", "source"}``, default None for no complete default set) adds the
    module's ``PARAMETERS`` and ``DEFAULT_P``."""
    contexts = []
    if prepared is not None:
        contexts.append(_function_context(prepared.program))
    for f in functions:
        try:
            program = f if isinstance(f, Program) else build_program(f)
            contexts.append(_function_context(program, prepared))
        except ModelgenError as err:
            raise ModelgenError(f"function {f.name!r}: {err}") from None
    ctx = {
        "module": module,
        "functions": contexts,
        "banner": {"origin": origin or f"module {module}", "input_hash": input_hash},
        "template": MODULE_TEMPLATE,
        "stateful": stateful,
        "parameters": parameters,
    }
    return {f"{module}.py": render(MODULE_TEMPLATE, ctx, templates)}


def load_numpy_module(path: str | Path, name: str | None = None) -> types.ModuleType:
    """Import a generated numpy module from its file (without touching ``sys.path``)."""
    path = Path(path)
    mod_name = name or f"modelgen_generated_{path.stem}_{abs(hash(str(path.resolve())))}"
    spec = importlib.util.spec_from_file_location(mod_name, path)
    if spec is None or spec.loader is None:
        raise ModelgenError(f"cannot import generated module {str(path)!r}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module
    spec.loader.exec_module(module)
    return module
