"""Numbers a 32-bit build cannot hold: a build error naming the number, its file and its line.

A parameter value, a prepared value (an entry of ``<model>_prepare``, or an intermediate it
computes in the real type) or a constant of the code whose magnitude exceeds the largest float
(:data:`FLT_MAX`, 3.40282e38) becomes an infinity in a float build; a nonzero parameter value or
constant below half the smallest subnormal float becomes 0 (a prepared value that underflows is
not refused: a product of small factors often does, harmlessly, and the precision report shows
where it does harm). A double build holds them, so this
is checked only where the real type has 32 bits (a float build, and a double build for avr-gcc,
whose double is a float). gcc only warns about such a literal (``-1e+39f``), and the program
found out at run time; :func:`check_model` makes it a one-line error at build time that starts
with ``file:line: key`` where the number comes from a file.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np
import sympy as sp

from modelgen.errors import ModelgenError

__all__ = ["FLT_MAX", "outside_float", "check_values", "check_constants", "check_model"]

#: The largest finite float.
FLT_MAX = float(np.finfo(np.float32).max)
_RANGE = f"the float range (|x| <= {FLT_MAX:.6g})"
#: How many of the largest parameters behind a prepared value an error names.
_NAMED = 2


def outside_float(value: float, underflow: bool = True) -> bool:
    """Whether ``value`` (finite in double) is infinite as a float, or (``underflow``) nonzero
    and 0 as one."""
    with np.errstate(over="ignore", under="ignore"):
        single = np.float32(value)
    return bool(np.isinf(single) or (underflow and single == 0 and value != 0))


def _what(value: float) -> str:
    return "overflows to infinity" if abs(value) > 1 else "underflows to zero"


def check_values(model: str, values: Mapping[str, float], where: Callable[[str], str]) -> None:
    """A parameter value outside the float range is an error starting with ``where(name)``."""
    for name, value in values.items():
        if outside_float(value):
            raise ModelgenError(
                f"{where(name)}: {name} = {value!r} is outside {_RANGE}: it {_what(value)} in "
                f"the float build of model {model!r}"
            )


def _short(expr: sp.Expr, limit: int = 80) -> str:
    text = sp.sstr(expr)
    return text if len(text) <= limit else f"an expression of {sp.count_ops(expr)} operations"


def _sources(expr: sp.Expr, values: Mapping[sp.Symbol, float], where: Callable[[str], str],
             defs: Mapping[sp.Symbol, sp.Expr]) -> str:  # fmt: skip
    """The largest parameters ``expr`` depends on (through ``defs``), with their locations."""
    seen: set[sp.Symbol] = set()
    todo = list(expr.free_symbols)
    while todo:
        s = todo.pop()
        if s in seen:
            continue
        seen.add(s)
        todo += list(defs[s].free_symbols) if s in defs else []
    params = sorted((s for s in seen if s in values), key=lambda s: -abs(values[s]))[:_NAMED]
    return ", ".join(f"{s.name} = {values[s]:g} ({where(s.name)})" for s in params)


def _evaluate(defs: Iterable[tuple[sp.Symbol, sp.Expr]], env: dict) -> Iterable:
    """``(symbol, expr, value)`` of each definition in order, at 30 digits (no overflow)."""
    import mpmath

    from modelgen.codegen.function import numeric_value

    with mpmath.workdps(30):
        for s, e in defs:
            env[s] = numeric_value(e, env)
            yield s, e, env[s]


def _overflows(v) -> bool:
    """Whether an mpmath value (None: not computed) is real, finite and beyond a float."""
    import mpmath

    return (
        isinstance(v, mpmath.mpf)
        and bool(mpmath.isfinite(v))
        and outside_float(float(v), underflow=False)
    )


def _check_prepared(model: str, prepared, values: Mapping[sp.Symbol, float],
                    where: Callable[[str], str], intermediates: bool) -> None:  # fmt: skip
    """Every prepared entry (and, when ``prepare`` computes in the real type, every
    intermediate of its program) at the parameter values must be a float."""
    import mpmath

    env = {s: mpmath.mpf(v) for s, v in values.items()}
    defs = dict(prepared.entries)
    for j, (_, e, v) in enumerate(_evaluate(prepared.entries, dict(env))):
        if _overflows(v):
            names = {s: sp.Symbol(f"k[{i}]") for i, (s, _) in enumerate(prepared.entries)}
            raise ModelgenError(
                f"model {model!r}: the prepared value k[{j}] = {_short(e.xreplace(names))} is "
                f"{float(v):.6g} at the parameter values, outside {_RANGE} of its float build; "
                f"from {_sources(e, values, where, defs)}"
            )
    if not intermediates:
        return
    steps = [(a.symbol, a.expr) for a in prepared.program.assignments]
    memo = dict(env)  # numeric_value keeps every subexpression's value in it
    for _ in _evaluate(steps, memo):
        pass
    for _, e in steps:
        for node in sp.preorder_traversal(e):  # each operation the C code computes
            v = memo.get(node)
            if not node.is_Atom and _overflows(v):
                raise ModelgenError(
                    f"model {model!r}: {model}_prepare computes {_short(node)} = "
                    f"{float(v):.6g} at the parameter values, outside {_RANGE} of its float "
                    f"build; from {_sources(node, values, where, dict(steps))}"
                )


def check_constants(
    module: str, programs, locate: Callable[[sp.Number], str | None] = lambda num: None
) -> None:
    """Every number a program of ``module`` writes as a literal must be a float; the error
    starts with ``locate(number)`` where that finds the file and line."""
    for prog in programs:
        exprs = [a.expr for a in prog.assignments] + [st.expr for st in prog.stores]
        for e in exprs:
            for num in sorted(e.atoms(sp.Number), key=sp.default_sort_key):
                value = float(num)
                if outside_float(value):
                    at = locate(num) or f"{module}, function {prog.name!r}"
                    raise ModelgenError(f"{at}: the constant {value:.6g} is outside {_RANGE}: "
                                        f"it {_what(value)} in the float build")  # fmt: skip


def check_model(model, prepared, programs, pset, *, wide_prepare: bool) -> None:
    """The float-range checks of one model's build (see the module docstring): its default
    parameter set ``pset`` (None: no values to check), its prepared values, its constants.
    ``wide_prepare``: ``prepare`` computes in double, so only its stored entries must fit."""
    where = pset.where if pset is not None else (lambda name: f"model {model.name!r}: {name}")
    by_name = {s.name: s for s in model.parameters}
    if pset is not None:
        check_values(model.name, {n: pset.values[n] for n in by_name}, where)
    # the written numbers before what is computed from them: a literal names its own line
    programs = list(programs) + ([prepared.program] if prepared is not None else [])
    check_constants(f"model {model.name!r}", programs,
                    lambda num: _locate_constant(model, pset, num))  # fmt: skip
    if pset is not None and prepared is not None:
        values = {by_name[n]: float(pset.values[n]) for n in by_name}
        _check_prepared(model.name, prepared, values, where, not wide_prepare)


def _locate_constant(model, pset, number: sp.Number) -> str | None:
    """``file:line: key`` of a constant: a value of the set (a vehicle's numeric parameters),
    or the spec equation or output that writes it; None when no file says."""
    value = abs(float(number))
    for name, v in pset.values.items() if pset is not None else ():
        if abs(float(v)) == value:
            return pset.where(name)
    path = model.default_parameter_set
    from modelgen.model.spec import is_model_spec, key_lines

    if path is None or not str(path).endswith(".toml") or not is_model_spec(path):
        return None
    lines = key_lines(path)
    keyed = [(("equations", s.name), e) for s, e in zip(model.states, model.rhs, strict=True)]
    keyed += [(("outputs", o), e) for o, e in zip(model.outputs, model.h, strict=True)]
    for key, expr in keyed:
        if any(abs(float(a)) == value for a in expr.atoms(sp.Number)):
            return f"{path}:{lines.get(key, 0)}: [{key[0]}] {key[1]}"
    return None
