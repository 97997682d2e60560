"""User models from a TOML spec file; expressions are parsed by a whitelisted grammar, never eval'd.

A spec declares a model's ordered states, inputs, disturbances and parameters (with values and
units), one right-hand-side expression per state, and optionally named output expressions; the
format is documented in ``docs/spec.md``.  :func:`load_spec` turns it into a :class:`Model` with
``rhs = f(x) + G(x) u + E(x) d`` (the control-affine form every thesis model has), and
:func:`load_spec_with_values` also returns the parameter values and units, the model's default
parameter set.

Expressions are parsed with :func:`ast.parse` in ``eval`` mode and the resulting tree is walked
node by node: only declared names, ``int``/``float`` literals, ``+ - * / **``, unary ``+``/``-``
and calls (positional arguments only) to the functions in :data:`FUNCTIONS` are accepted, and
each accepted node is turned into a SymPy object directly.  Nothing in a spec is ever passed to
``eval``, ``exec``, ``sympify`` or ``parse_expr``, so a hostile spec can at most be rejected.
"""

from __future__ import annotations

import ast
import difflib
import keyword
import math
import re
import sys
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.fossen import symbol
from modelgen.model.limits import check_expression
from modelgen.model.model import Model, affine_split
from modelgen.model.params import ParameterSet
from modelgen.model.sources import LoadedModel, ModelSource, register_source
from modelgen.model.toml_reader import Where, parse_toml, read_text, toml_key_lines
from modelgen.model.validate import (
    MAX_UNIT_CHARS,
    InvalidValue,
    check_number,
    check_range,
    check_text,
)

#: The functions an expression may call: name -> (SymPy function, number of arguments).
FUNCTIONS: dict[str, tuple[Callable[..., sp.Expr], int]] = {
    "sin": (sp.sin, 1),
    "cos": (sp.cos, 1),
    "tan": (sp.tan, 1),
    "asin": (sp.asin, 1),
    "acos": (sp.acos, 1),
    "atan": (sp.atan, 1),
    "atan2": (sp.atan2, 2),
    "sinh": (sp.sinh, 1),
    "cosh": (sp.cosh, 1),
    "tanh": (sp.tanh, 1),
    "exp": (sp.exp, 1),
    "log": (sp.log, 1),
    "sqrt": (sp.sqrt, 1),
    "abs": (sp.Abs, 1),
    "sign": (sp.sign, 1),
}

#: Named constants an expression may use.
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}

#: The top-level keys a spec may have; the first three are required.
TOP_LEVEL_KEYS = (
    "name", "states", "equations",
    "description", "reference", "inputs", "disturbances", "parameters", "outputs", "ranges",
)  # fmt: skip
_REQUIRED_KEYS = ("name", "states", "equations")

#: Words that may not be symbol names: they would break the generated C or Python code.
RESERVED_NAMES = frozenset(
    {
        *keyword.kwlist,
        *keyword.softkwlist,
        # C99 keywords and the names generated code relies on
        "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
        "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
        "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch",
        "typedef", "union", "unsigned", "void", "volatile", "while", "real_t", "np", "numpy",
    }
)  # fmt: skip

_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_MAX_EXPRESSION_CHARS = 100_000
_RECURSION_LIMIT = 10_000
_MAX_POWER_BITS = 4096  # bound on exact integer powers of numbers (9**9**9 would never finish)

_OPERATORS: dict[type, tuple[str, Callable[[sp.Expr, sp.Expr], sp.Expr]]] = {
    ast.Add: ("+", lambda a, b: a + b),
    ast.Sub: ("-", lambda a, b: a - b),
    ast.Mult: ("*", lambda a, b: a * b),
    ast.Div: ("/", lambda a, b: a / b),
    ast.Pow: ("**", lambda a, b: a**b),
}
_CHAIN_OPS = (ast.Add, ast.Sub, ast.Mult, ast.Div)
_OPERATOR_HINTS = {ast.BitXor: " (use ** for powers)"}
_OPERATOR_SYMBOLS = {
    ast.FloorDiv: "//", ast.Mod: "%", ast.MatMult: "@", ast.BitXor: "^", ast.BitAnd: "&",
    ast.BitOr: "|", ast.LShift: "<<", ast.RShift: ">>", ast.Invert: "~", ast.Not: "not",
}  # fmt: skip

#: What each rejected node kind is called in an error message.
_NODE_NAMES: dict[type, str] = {
    ast.Attribute: "attribute access",
    ast.Subscript: "a subscript",
    ast.Lambda: "a lambda",
    ast.ListComp: "a comprehension",
    ast.SetComp: "a comprehension",
    ast.DictComp: "a comprehension",
    ast.GeneratorExp: "a comprehension",
    ast.Compare: "a comparison",
    ast.BoolOp: "a boolean operator",
    ast.IfExp: "a conditional expression",
    ast.JoinedStr: "an f-string",
    ast.NamedExpr: "an assignment expression",
    ast.Starred: "a starred argument",
    ast.List: "a list",
    ast.Tuple: "a tuple",
    ast.Set: "a set",
    ast.Dict: "a dict",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.YieldFrom: "yield",
    ast.Slice: "a slice",
}


# -- public API -----------------------------------------------------------------------------------
def load_spec(path: Path) -> Model:
    """The user model described by the TOML spec at ``path`` (format: ``docs/spec.md``).

    Raises :class:`ModelgenError` naming the file, line, key and offending text for any mistake.
    """
    return load_spec_with_values(path)[0]


def load_spec_with_values(path: Path) -> tuple[Model, dict[str, float], dict[str, str]]:
    """The model of a spec, its parameter values and its parameter units.

    The values (name -> float, in the order of ``model.parameters``) are the model's default
    parameter set; the units map parameter names to the unit strings the spec gives ("" where it
    gives none).  ``model.units`` additionally holds the units given for states, inputs and
    disturbances, and ``model.default_parameter_set`` is the spec's own path.
    """
    path = Path(path)
    text = read_text(path)
    data = parse_toml(path, text)
    lines = toml_key_lines(text)
    return _build(path, data, lines)


def spec_parameter_values(path: Path) -> dict[str, float]:
    """The parameter values a spec declares (name -> value, in declared order)."""
    return load_spec_with_values(path)[1]


def spec_parameter_set(path: Path) -> ParameterSet:
    """The spec's parameter values as a :class:`ParameterSet` named after the model.

    This is what ``params.load_parameter_set`` returns for a model spec file (through the
    ``spec`` model source), so that a spec model's ``default_parameter_set`` (its own path)
    works wherever a set is looked up.
    """
    return _loaded(Path(path)).parameter_set


def _loaded(path: Path) -> LoadedModel:
    """The spec's model and its values, the file read once."""
    text = read_text(path)
    lines = toml_key_lines(text)
    model, values, units = _build(path, parse_toml(path, text), lines)
    where = {n: (lines.get(("parameters", n), 0), f"parameters.{n}") for n in values}
    pset = ParameterSet(
        name=model.name, source=str(path), values=values, units=units, path=path, lines=where,
    )  # fmt: skip
    return LoadedModel(model, pset)


def _no_choice(path: Path, choice: str | None) -> None:
    if choice is not None:
        parse_toml(path, read_text(path))  # a syntax error is one, whatever the #MODEL
        raise ModelgenError(f"{path}: a spec file defines one model; drop '#{choice}'")


def _load_source(reference: str, choice: str | None, allow_unphysical: bool) -> LoadedModel:
    _no_choice(Path(reference), choice)
    return _loaded(Path(reference))


def _source_parameter_set(path: Path, choice: str | None, allow: bool) -> ParameterSet:
    if choice is not None:
        raise ModelgenError(f"{path}: not a vehicle file, so '#{choice}' names no model in it")
    return spec_parameter_set(path)


def _source_matrices(reference: str, choice: str | None, allow: bool):
    path = Path(reference)
    parse_toml(path, read_text(path))  # a syntax error is one, before what the file is
    raise ModelgenError(f"{path}: a spec file writes its equations directly: it has no M, C, D, "
                        "g, J or allocation (show it without --matrices)")  # fmt: skip


def key_lines(path: str | Path) -> dict[tuple[str, ...], int]:
    """The 1-based line of each key and table header of the TOML file at ``path`` (so that a
    later step, such as a float build's range check, can name where a value is written)."""
    return toml_key_lines(read_text(Path(path)))


def is_model_spec(path: str | Path) -> bool:
    """Whether ``path`` is a TOML file that reads as a model spec (it has states and equations),
    as opposed to a plain parameter-set file; False for anything unreadable."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return "states" in data and "equations" in data


def parse_expression(text: str, names: Mapping[str, sp.Symbol]) -> sp.Expr:
    """A SymPy expression from ``text`` in the spec grammar, over the symbols ``names``.

    Raises :class:`ModelgenError` (without file context) for anything outside the grammar.
    """
    where = Where(Path("<expression>"), "expression", 0)
    return _expression(text, names, where)


# -- building the model -------------------------------------------------------------------------
def _build(
    path: Path, data: dict[str, Any], lines: dict[tuple[str, ...], int]
) -> tuple[Model, dict[str, float], dict[str, str]]:
    def where(*key: str) -> Where:
        line = 0
        for depth in range(len(key), 0, -1):  # the key itself, else its nearest parent
            line = lines.get(tuple(key[:depth]), 0)
            if line:
                break
        label = key[0] if len(key) == 1 else f"[{key[0]}] {'.'.join(key[1:])}"
        return Where(path, label, line)

    unknown = [k for k in data if k not in TOP_LEVEL_KEYS]
    if unknown:
        raise where(unknown[0]).error(
            f"unknown top-level key; allowed keys are {', '.join(TOP_LEVEL_KEYS)}"
        )
    for key in _REQUIRED_KEYS:
        if key not in data:
            raise ModelgenError(f"{path}: missing required key {key!r}")

    name = _string(data["name"], where("name"))
    if not _NAME_RE.match(name):
        raise where("name").error(
            f"model name {name!r} must be a letter followed by letters, digits or underscores"
        )
    from modelgen.model.catalog import model_names

    if name in model_names():
        raise where("name").error(f"model name {name!r} is a catalog model's name; choose another")
    description = _text(data.get("description", ""), where("description"))
    reference = _text(data.get("reference", ""), where("reference"))

    declared: dict[str, str] = {}  # name -> what it is, to report clashes
    units: dict[str, str] = {}

    def declare(kind: str, entry_name: str, at: Where) -> sp.Symbol:
        _check_name(entry_name, at)
        if entry_name in declared:
            raise at.error(
                f"{entry_name!r} is declared twice (as {declared[entry_name]} and {kind})"
            )
        declared[entry_name] = kind
        return symbol(entry_name)

    def symbol_list(key: str, kind: str) -> tuple[sp.Symbol, ...]:
        at = where(key)
        raw = data.get(key, [])
        if not isinstance(raw, list):
            raise at.error(f"must be a list of names, got {_type_name(raw)}")
        out = []
        for i, entry in enumerate(raw):
            entry_name, unit = _list_entry(entry, i, at)
            out.append(declare(kind, entry_name, at))
            if unit is not None:
                units[entry_name] = unit
        return tuple(out)

    states = symbol_list("states", "a state")
    if not states:
        raise where("states").error("a model needs at least one state")
    inputs = symbol_list("inputs", "an input")
    disturbances = symbol_list("disturbances", "a disturbance")

    raw_params = _table(data.get("parameters", {}), where("parameters"))
    parameters: list[sp.Symbol] = []
    values: dict[str, float] = {}
    parameter_units: dict[str, str] = {}
    for pname, entry in raw_params.items():
        at = where("parameters", pname)
        parameters.append(declare("a parameter", pname, at))
        value, unit = _parameter_entry(entry, at)
        values[pname] = value
        parameter_units[pname] = unit
        if unit:
            units[pname] = unit

    by_name = {s.name: s for s in (*states, *inputs, *disturbances, *parameters)}
    state_names = [s.name for s in states]

    equations = _table(data["equations"], where("equations"))
    for key in equations:
        if key not in state_names:
            raise where("equations", key).error(
                f"equation for {key!r}, which is not a state{_suggest(key, state_names)}; "
                f"states are {', '.join(state_names)}"
            )
    rhs = []
    for s in states:
        if s.name not in equations:
            raise where("equations").error(f"state {s.name!r} has no equation")
        at = where("equations", s.name)
        rhs.append(_expression(_string(equations[s.name], at), by_name, at))

    rhs_matrix = sp.Matrix(rhs)
    f, G, E = affine_split(
        rhs_matrix, states, inputs, disturbances,
        lambda i, reason: where("equations", states[i].name).error(
            f"the equation of state {states[i].name!r} {reason}"
        ),
    )  # fmt: skip

    raw_outputs = _table(data.get("outputs", {}), where("outputs"))
    if raw_outputs:
        output_names, h_rows = [], []
        forbidden = set(inputs) | set(disturbances)
        for oname, text in raw_outputs.items():
            at = where("outputs", oname)
            _check_name(oname, at)
            if oname in declared:
                raise at.error(f"output name {oname!r} is already {declared[oname]}")
            expr = _expression(_string(text, at), by_name, at)
            direct = sorted(s.name for s in expr.free_symbols & forbidden)
            if direct:
                raise at.error(
                    f"outputs may depend only on states and parameters, not on "
                    f"{', '.join(direct)} (no direct feedthrough)"
                )
            output_names.append(oname)
            h_rows.append(expr)
        outputs, h = tuple(output_names), sp.ImmutableMatrix(h_rows)
    else:
        outputs, h = tuple(f"y_{s.name}" for s in states), sp.ImmutableMatrix(states)

    signals = [s.name for s in (*states, *inputs, *disturbances)]
    ranges = read_ranges(_table(data.get("ranges", {}), where("ranges")), signals,
                         lambda key: where("ranges", key))  # fmt: skip
    model = Model(
        name=name,
        states=states,
        inputs=inputs,
        disturbances=disturbances,
        parameters=tuple(parameters),
        f=f,
        G=G,
        E=E,
        h=h,
        outputs=outputs,
        description=description,
        reference=reference or f"user spec {path.name}",
        default_parameter_set=str(path),
        units=tuple(units.items()),
        ranges=ranges,
    )
    return model, values, parameter_units


def read_ranges(
    table: Mapping[str, object], allowed: Sequence[str], where: Callable[[str], Where]
) -> tuple[tuple[str, float, float], ...]:
    """A ``[ranges]`` table (``name = [low, high]``) as ``(name, low, high)`` in file order; a
    name not in ``allowed`` (the signals it may bound) or a bad range is an error at
    ``where(name)``. Shared by spec and vehicle files."""
    out = []
    for key, value in table.items():
        if key not in allowed:
            raise where(key).error(f"{key!r} is not a state, input or disturbance"
                                   f"{_suggest(key, list(allowed))}")  # fmt: skip
        try:
            low, high = check_range(value)
        except InvalidValue as err:
            raise where(key).error(str(err)) from None
        out.append((key, low, high))
    return tuple(out)


# -- value checks --------------------------------------------------------------------------------
def _type_name(value: object) -> str:
    return {
        bool: "a boolean", int: "an integer", float: "a number", str: "a string",
        list: "a list", dict: "a table",
    }.get(type(value), type(value).__name__)  # fmt: skip


def _string(value: object, at: Where) -> str:
    if not isinstance(value, str):
        raise at.error(f"must be a string, got {_type_name(value)}")
    return value


def _text(value: object, at: Where, limit: int | None = None) -> str:
    """Free text (description, reference, unit): the shared rule of :mod:`.validate`."""
    try:
        return check_text(value) if limit is None else check_text(value, limit)
    except InvalidValue as err:
        raise at.error(str(err)) from None


def _table(value: object, at: Where) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise at.error(f"must be a table, got {_type_name(value)}")
    return value


def _check_name(name: str, at: Where) -> None:
    if not _NAME_RE.match(name):
        raise at.error(
            f"{name!r} is not a valid name: use a letter followed by letters, digits or underscores"
        )
    if name in FUNCTIONS or name in CONSTANTS:
        raise at.error(f"{name!r} is the name of a built-in function or constant")
    if name in RESERVED_NAMES:
        raise at.error(f"{name!r} is a reserved word in Python or C")


def _list_entry(entry: object, index: int, at: Where) -> tuple[str, str | None]:
    """A states/inputs/disturbances entry: "name" or { name = "...", unit = "..." }."""
    if isinstance(entry, str):
        return entry, None
    if isinstance(entry, dict):
        extra = set(entry) - {"name", "unit"}
        if extra or "name" not in entry:
            raise at.error(
                f"entry {index + 1} must be a name or {{ name = ..., unit = ... }}, "
                f"got keys {sorted(entry)}"
            )
        name = entry["name"]
        unit = entry.get("unit", "")
        if not isinstance(name, str) or not isinstance(unit, str):
            raise at.error(f"entry {index + 1}: name and unit must be strings")
        return name, _text(unit, at, MAX_UNIT_CHARS)
    raise at.error(f"entry {index + 1} must be a name (a string), got {_type_name(entry)}")


def _number(value: object, at: Where) -> float:
    try:
        return check_number(value)
    except InvalidValue as err:
        raise at.error(str(err)) from None


def _parameter_entry(entry: object, at: Where) -> tuple[float, str]:
    """A parameter: a number, or { value = number, unit = "..." }."""
    if isinstance(entry, dict):
        extra = set(entry) - {"value", "unit"}
        if extra:
            raise at.error(f"unknown key(s) {sorted(extra)}; a parameter has value and unit")
        if "value" not in entry:
            raise at.error("a parameter needs a value")
        unit = _text(entry.get("unit", ""), at, MAX_UNIT_CHARS)
        return _number(entry["value"], at), unit
    return _number(entry, at), ""


def _suggest(name: str, candidates: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(candidates), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


# -- expressions ----------------------------------------------------------------------------------
def _expression(text: str, names: Mapping[str, sp.Symbol], at: Where) -> sp.Expr:
    """Parse ``text`` with the whitelisted grammar into a real SymPy expression."""
    if len(text) > _MAX_EXPRESSION_CHARS:
        raise at.error(f"expression longer than {_MAX_EXPRESSION_CHARS} characters")
    if "#" in text:
        raise at.error("comments ('#') are not allowed inside an expression")
    source = text.replace("\r", " ").replace("\n", " ").strip()
    if not source:
        raise at.error("empty expression")
    with _recursion_limit(_RECURSION_LIMIT):
        return _parse_and_build(text, source, names, at)


@contextmanager
def _recursion_limit(limit: int) -> Iterator[None]:
    """Raise the interpreter's recursion limit (never lower it) for the duration of a block.

    ``ast.parse`` builds its tree recursively, so a sum of a few thousand terms exceeds the default
    limit of 1000; the parser itself caps nesting depth and the expression length is capped.
    """
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, limit))
    try:
        yield
    finally:
        sys.setrecursionlimit(old)


def _short(text: str, limit: int = 80) -> str:
    flat = " ".join(text.split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def _parse_and_build(text: str, source: str, names: Mapping[str, sp.Symbol], at: Where) -> sp.Expr:
    try:
        tree = ast.parse(source, mode="eval")
    except SyntaxError as err:
        col = err.offset or 0
        bad = source[max(col - 1, 0) : col + 19] if col else source[:20]
        raise at.error(f"syntax error in expression {_short(text)!r} near {bad!r}") from None
    except (ValueError, RecursionError, MemoryError):
        raise at.error(
            f"cannot parse expression {_short(text)!r} (too long or nested too deeply?)"
        ) from None
    try:
        expr = _Builder(source, names, at).build(tree.body)
    except RecursionError:
        raise at.error("expression is nested too deeply") from None
    try:
        check_expression(expr, f"expression {_short(text, 40)!r}")
    except ModelgenError as err:
        raise at.error(str(err)) from None
    if expr.has(sp.nan, sp.zoo, sp.oo, -sp.oo):
        raise at.error(f"expression {_short(text)!r} is undefined (division by zero?)")
    if expr.has(sp.I) or _has_non_real_constant(expr):
        raise at.error(f"expression {_short(text)!r} is not real")
    return expr


def _has_non_real_constant(expr: sp.Expr) -> bool:
    """Whether a constant part of ``expr`` is known to be non-real, e.g. acos(2), (-8)**(1/3)."""
    walk = sp.preorder_traversal(expr)
    for sub in walk:
        if not sub.free_symbols:
            if not sub.is_Number and sub.is_real is False:
                return True
            walk.skip()
    return False


class _Builder:
    """Walks an expression's syntax tree, building SymPy objects for whitelisted nodes only."""

    def __init__(self, source: str, names: Mapping[str, sp.Symbol], at: Where) -> None:
        self.source = source
        self.names = names
        self.at = at

    def reject(self, node: ast.AST, what: str) -> ModelgenError:
        segment = ast.get_source_segment(self.source, node) or self.source
        return self.at.error(f"{what}: {_short(segment, 120)!r}")

    def build(self, node: ast.AST) -> sp.Expr:
        if isinstance(node, ast.BinOp):
            op = _OPERATORS.get(type(node.op))
            if op is None:
                hint = _OPERATOR_HINTS.get(type(node.op), "")
                symbol_ = _OPERATOR_SYMBOLS.get(type(node.op), type(node.op).__name__)
                raise self.reject(node, f"operator {symbol_} is not allowed{hint}")
            if not isinstance(node.op, ast.Pow):
                return self.chain(node)
            left, right = self.build(node.left), self.build(node.right)
            self.check_power(node, left, right)
            return op[1](left, right)
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return -self.build(node.operand)
            if isinstance(node.op, ast.UAdd):
                return self.build(node.operand)
            symbol_ = _OPERATOR_SYMBOLS.get(type(node.op), type(node.op).__name__)
            raise self.reject(node, f"operator {symbol_} is not allowed")
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        what = _NODE_NAMES.get(type(node), f"a {type(node).__name__} node")
        raise self.reject(node, f"{what} is not allowed")

    def chain(self, node: ast.BinOp) -> sp.Expr:
        """A left-nested run of + - * / (a long sum is a deep tree), built without recursion.

        Consecutive + and - become one ``Add``, consecutive * and / one ``Mul``: the same
        canonical objects as applying the operators one by one, in linear rather than
        quadratic time.
        """
        spine: list[tuple[type, ast.AST]] = []
        left: ast.AST = node
        while isinstance(left, ast.BinOp) and type(left.op) in _CHAIN_OPS:
            spine.append((type(left.op), left.right))
            left = left.left
        spine.reverse()
        value = self.build(left)
        group: list[sp.Expr] = []
        kind = None
        for op, right in spine:
            operand = self.build(right)
            op_kind = "add" if op in (ast.Add, ast.Sub) else "mul"
            if op_kind != kind:
                if kind is not None:
                    value = sp.Add(*group) if kind == "add" else sp.Mul(*group)
                group, kind = [value], op_kind
            if op is ast.Sub:
                operand = -operand
            elif op is ast.Div:
                operand = sp.Pow(operand, -1)
            group.append(operand)
        if kind is not None:
            value = sp.Add(*group) if kind == "add" else sp.Mul(*group)
        return value

    def constant(self, node: ast.Constant) -> sp.Expr:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            kind = {str: "a string", bytes: "bytes", complex: "a complex number"}.get(
                type(value), "a boolean" if isinstance(value, bool) else repr(value)
            )
            raise self.reject(node, f"{kind} is not allowed")
        if isinstance(value, int):
            return sp.Integer(value)
        if not math.isfinite(value):
            raise self.reject(node, "number out of range")
        # The decimal the user wrote, exactly (0.1 is 1/10, not the nearest double).
        text = (ast.get_source_segment(self.source, node) or repr(value)).replace("_", "")
        return sp.Rational(text)

    def name(self, node: ast.Name) -> sp.Expr:
        if node.id.startswith("__") or node.id.endswith("__"):
            raise self.reject(node, "a dunder name is not allowed")
        if node.id in self.names:
            return self.names[node.id]
        if node.id in CONSTANTS:
            return CONSTANTS[node.id]
        if node.id in FUNCTIONS:
            raise self.reject(node, f"function {node.id!r} must be called")
        candidates = [*self.names, *CONSTANTS]
        raise self.reject(node, f"undeclared name {node.id!r}{_suggest(node.id, candidates)}")

    def call(self, node: ast.Call) -> sp.Expr:
        if not isinstance(node.func, ast.Name):
            raise self.reject(node, "only calls of the listed functions are allowed")
        fname = node.func.id
        if fname not in FUNCTIONS:
            raise self.reject(
                node,
                f"unknown function {fname!r}; allowed functions are {', '.join(FUNCTIONS)}",
            )
        if node.keywords:
            raise self.reject(node, "keyword arguments are not allowed")
        if any(isinstance(a, ast.Starred) for a in node.args):
            raise self.reject(node, "starred arguments are not allowed")
        fn, arity = FUNCTIONS[fname]
        if len(node.args) != arity:
            raise self.reject(
                node,
                f"{fname} takes {arity} argument{'s' if arity > 1 else ''}, got {len(node.args)}",
            )
        return fn(*(self.build(a) for a in node.args))

    def check_power(self, node: ast.BinOp, base: sp.Expr, exponent: sp.Expr) -> None:
        """Refuse exact powers of numbers too large to compute (e.g. 9**9**9)."""
        if not (base.is_Number and exponent.is_Number):
            if exponent.is_Integer and abs(int(exponent)) > 1000:
                raise self.reject(node, "exponent too large")
            return
        if base.is_Rational and exponent.is_Rational and base not in (0, 1, -1):
            p, q = base.as_numer_denom()
            bits = max(math.log2(abs(int(p))), math.log2(int(q)))
            if bits * abs(float(exponent)) > _MAX_POWER_BITS:
                raise self.reject(node, "number too large")


register_source(
    ModelSource(
        "spec",
        accepts=is_model_spec,
        load=_load_source,
        parameter_set=_source_parameter_set,
        matrices=_source_matrices,
    )
)
