"""What a tuning run asks for: decision variables, objective, constraints, robust set; parsed
and checked against the scenario before anything runs (one-line ModelgenErrors)."""

from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError

__all__ = [
    "Range",
    "Expression",
    "Constraint",
    "TuneSpec",
    "parse_range",
    "parse_expression",
    "parse_constraint",
    "parse_robust",
    "check_ranges",
    "with_fields",
]

_RANGE = re.compile(
    r"^\s*(?P<field>[A-Za-z_]\w*)(?:\[(?P<index>[\d\s,]+)\])?\s*=\s*(?P<lo>[^:]+):"
    r"(?P<hi>[^,]+?)\s*(?P<log>,\s*log)?\s*$"
)


@dataclass(frozen=True)
class Range:
    """One decision variable: a case field (an entry of it by 0-based ``index`` when it is a
    vector or matrix), its bounds and whether it is searched on a log scale."""

    text: str
    field: str
    index: tuple[int, ...]
    lo: float
    hi: float
    log: bool

    @property
    def name(self) -> str:
        """``kp_x``, ``lambda[0]``, ``W0[0,0]``."""
        return self.field + (f"[{','.join(map(str, self.index))}]" if self.index else "")

    def to_unit(self, value: float) -> float:
        """The value on the optimiser's [0, 1] scale (log or linear)."""
        if self.log:
            return (math.log(value) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (value - self.lo) / (self.hi - self.lo)

    def from_unit(self, u: float) -> float:
        """The field value of a point ``u`` of the optimiser's [0, 1] scale (clipped to it)."""
        u = min(max(float(u), 0.0), 1.0)
        if self.log:
            return math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        return self.lo + u * (self.hi - self.lo)


def _number(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ModelgenError(f"{where}: {text.strip()!r} is not a number") from None
    if not math.isfinite(v):
        raise ModelgenError(f"{where}: {text.strip()!r} is not finite")
    return v


def parse_range(text: str) -> Range:
    """``FIELD=LO:HI`` or ``FIELD=LO:HI,log``; ``FIELD`` may be ``name[i]`` or ``name[i,j]``."""
    m = _RANGE.match(text)
    where = f"--range {text!r}"
    if m is None:
        raise ModelgenError(f"{where}: expected FIELD=LO:HI or FIELD=LO:HI,log "
                            "(e.g. kp_x=0.01:2,log)")  # fmt: skip
    index = tuple(int(i) for i in m["index"].split(",")) if m["index"] else ()
    lo, hi = _number(m["lo"], where), _number(m["hi"], where)
    if lo >= hi:
        raise ModelgenError(f"{where}: LO {lo:g} must be below HI {hi:g}")
    if m["log"] and lo <= 0:
        raise ModelgenError(f"{where}: a log scale needs LO > 0, got {lo:g}")
    return Range(text, m["field"], index, lo, hi, bool(m["log"]))


_BINOPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}  # fmt: skip


@dataclass(frozen=True)
class Expression:
    """A weighted sum (any +, -, *, / of numbers and run metrics) of one run's metrics."""

    text: str
    names: tuple[str, ...]

    def __call__(self, metrics: dict[str, float]) -> float:
        """The expression's value on one run's metrics (NaN when a metric is NaN)."""
        return float(_evaluate(ast.parse(self.text, mode="eval").body, metrics))


def _dotted(node: ast.AST) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        head = _dotted(node.value)
        return None if head is None else f"{head}.{node.attr}"
    return None


def _evaluate(node: ast.AST, metrics: dict[str, float]) -> float:
    name = _dotted(node)
    if name is not None:
        return float(metrics[name])
    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.UnaryOp):
        v = _evaluate(node.operand, metrics)
        return -v if isinstance(node.op, ast.USub) else v
    a, b = _evaluate(node.left, metrics), _evaluate(node.right, metrics)
    with np.errstate(all="ignore"):
        return float(_BINOPS[type(node.op)](np.float64(a), np.float64(b)))


def _names(node: ast.AST, where: str) -> list[str]:
    """The metric names of an expression; anything but numbers, names and + - * / refused."""
    name = _dotted(node)
    if name is not None:
        return [name]
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return []
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        return _names(node.operand, where)
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        return _names(node.left, where) + _names(node.right, where)
    raise ModelgenError(f"{where}: only numbers, metric names and + - * / are allowed")


def parse_expression(text: str, where: str = "--objective") -> Expression:
    """An objective expression such as ``iae + 0.01*control_energy``."""
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError:
        raise ModelgenError(f"{where} {text!r}: not an expression") from None
    names = _names(tree.body, f"{where} {text!r}")
    if not names:
        raise ModelgenError(f"{where} {text!r}: names no run metric")
    return Expression(text.strip(), tuple(dict.fromkeys(names)))


@dataclass(frozen=True)
class Constraint:
    """``EXPR<=VALUE``: its robust quantile must not exceed ``limit``."""

    text: str
    expr: Expression
    limit: float


def parse_constraint(text: str) -> Constraint:
    """``settling_time_s<=2``, ``peak_abs_input<=40``."""
    parts = text.split("<=")
    if len(parts) != 2:
        raise ModelgenError(f"--constraint {text!r}: expected EXPR<=VALUE")
    limit = _number(parts[1], f"--constraint {text!r}")
    return Constraint(text, parse_expression(parts[0], f"--constraint {text!r}"), limit)


def parse_robust(text: str | None) -> tuple[int, float]:
    """``samples=N,quantile=Q`` (None: one nominal closed loop, quantile 1)."""
    if text is None:
        return 1, 1.0
    out: dict[str, str] = {}
    for part in text.split(","):
        key, eq, value = part.partition("=")
        if not eq or key.strip() not in ("samples", "quantile") or key.strip() in out:
            raise ModelgenError(f"--robust {text!r}: expected samples=N,quantile=Q")
        out[key.strip()] = value
    if set(out) != {"samples", "quantile"}:
        raise ModelgenError(f"--robust {text!r}: expected samples=N,quantile=Q")
    try:
        n = int(out["samples"])
    except ValueError:
        raise ModelgenError(f"--robust {text!r}: samples must be an integer") from None
    q = _number(out["quantile"], f"--robust {text!r}")
    if not 1 <= n <= 10_000:
        raise ModelgenError(f"--robust {text!r}: samples must be in 1 .. 10000, got {n}")
    if not 0 < q <= 1:
        raise ModelgenError(f"--robust {text!r}: quantile must be in (0, 1], got {q:g}")
    return n, q


@dataclass(frozen=True)
class TuneSpec:
    """A tuning run as the user asked for it (picklable: what each Dask task receives)."""

    scenario: str
    case: str
    ranges: tuple[Range, ...]
    objective: Expression
    constraints: tuple[Constraint, ...] = ()
    samples: int = 1
    quantile: float = 1.0
    vary: tuple[str, ...] = ()
    vary_x0: tuple[str, ...] = ()
    vary_disturbance: tuple[str, ...] = ()
    seed: int = 0
    budget: int = 100
    plugins: tuple[str, ...] = ()


def _entry(value: Any, r: Range, case: str) -> float:
    """The current value of a range's entry in a case field (refused when not numeric)."""
    if value is None or isinstance(value, (str, bool)):
        raise ModelgenError(f"--range {r.text!r}: field {r.field!r} of case {case} is not "
                            f"numeric (it is {value!r})")  # fmt: skip
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelgenError(f"--range {r.text!r}: field {r.field!r} of case {case} is not "
                            "numeric") from None  # fmt: skip
    if arr.ndim != len(r.index):
        want = "no index" if arr.ndim == 0 else f"{arr.ndim} 0-based indices"
        raise ModelgenError(f"--range {r.text!r}: field {r.field!r} has shape {arr.shape}: "
                            f"give {want}")  # fmt: skip
    if any(i >= n for i, n in zip(r.index, arr.shape, strict=True)):
        raise ModelgenError(f"--range {r.text!r}: index out of the shape {arr.shape} of "
                            f"{r.field!r}")  # fmt: skip
    return float(arr[r.index])


def check_ranges(fields: dict[str, Any], ranges: tuple[Range, ...], case: str) -> list[float]:
    """The case's current values of the ranges' entries; unknown, non-numeric, repeated or
    out-of-bounds entries refused."""
    if not ranges:
        raise ModelgenError("nothing to tune: give --range FIELD=LO:HI at least once")
    seen = [r.name for r in ranges]
    twice = sorted({n for n in seen if seen.count(n) > 1})
    if twice:
        raise ModelgenError(f"--range: {twice[0]} given twice")
    out = []
    for r in ranges:
        if r.field not in fields:
            raise ModelgenError(f"--range {r.text!r}: case {case} has no field {r.field!r} "
                                f"(fields: {', '.join(sorted(fields))})")  # fmt: skip
        v = _entry(fields[r.field], r, case)
        if not r.lo <= v <= r.hi:
            raise ModelgenError(f"--range {r.text!r}: the case's {r.name} = {v:g} is outside "
                                f"{r.lo:g}:{r.hi:g}")  # fmt: skip
        out.append(v)
    return out


def with_fields(scenario, case: str, ranges: tuple[Range, ...], values) -> Any:
    """The scenario with case ``case``'s range entries set to ``values`` (a vector or matrix
    field is copied, its entry set, and kept as nested lists as the file gives it)."""
    spec = scenario.case(case)
    fields = dict(spec.fields)
    for r, v in zip(ranges, values, strict=True):
        if r.index:
            arr = np.array(fields[r.field], dtype=float)
            arr[r.index] = v
            fields[r.field] = arr.tolist()
        else:
            fields[r.field] = float(v)
    new = replace(spec, fields=fields)
    return replace(scenario, cases=tuple(new if c.name == case else c for c in scenario.cases))
