"""Scenario files: a strict TOML format for a closed-loop design problem and its cases.

A scenario (``verify/scenarios/NAME.toml``) names a plant (a catalog model with its
parameters), a reference, the simulation and check settings, the thesis' claims and a list of
``[[case]]`` tables, one per controller. Each case has a ``name``, a ``kind`` (a registered
:class:`~modelgen.controllers.base.Controller`, see :mod:`modelgen.controllers.registry`) and
that kind's own fields, validated by the kind's schema. Every section and key is checked: an
unknown key, a missing field or a value of the wrong type or shape is a ModelgenError naming the
file and the field (``my-scenario.toml: [[case]] my_case A2: missing field``).

Sections (``*`` = required); the field classes are in :mod:`modelgen.controllers.schema`:

``[scenario]``\\*  name\\* (the file's stem), description\\*, model\\* (catalog name),
    params (a parameter set name, or a table: ``base`` set plus values by SNAME name),
    fuzzy_model (a T-S model name, for the cases that need one), horizon\\* (s), source,
    reference_name, part_of, variant (several references of one experiment: this file's
    results are reported inside scenario ``part_of``, see :mod:`modelgen.verify.parts`).
``[plant]``\\*  x0\\* (one value per state), disturbance (numbers or expressions in ``t``).
``[reference_model]``  states, rhs (expressions over the states), x0: x_ref' = s(x_ref); or
``[reference]``  x (numbers or expressions in ``t``, one per plant state, or one per entry of
    ``states``): x_ref(t), whose derivatives are taken symbolically; states (optional: the
    plant states the reference covers, e.g. positions only; tracking metrics are then read on
    these states). Exactly one of the two.
``[local_models]``  A, B: printed local matrices the T-S model must reproduce.
``[simulation]``  method (a solve_ivp method on the symbolic loop, or one of
    :data:`DRIVER_METHODS`: the generated driver), rtol, atol, rk4_dt, samples, rk4_horizon (the
    fixed-step runs that compare generated code with the symbolic loop cover only this much),
    max_steps (the driver's step budget).
``[checks]``  settling_band (fraction of ||Delta(0)||), codegen_deviation_tol,
    reference_deviation_tol (a driver method's run against CVODES on the symbolic loop).
``[experiment]``  a sampled-data experiment (loop rate, instruments, thruster curve; see
    :mod:`modelgen.verify.experiment`): its cases are simulated there.
``[claims]``  states (names the claim is read on), and one list of tables per claim type
    (``settling``, ``metric``, ``compare``, ``robustness``, a plug-in's): the types and their
    schemas are the verifier's (:mod:`modelgen.verify.claims`), which registers the parser
    of these lists with :func:`register_claims_parser`; without it they are kept as written.
``[faults]``  the fault policy's numbers (hold_samples, safe_output, range and rate tables by
    measured entry) and the faults a ``modelgen verify`` run injects (``inject``: name, kind,
    signal, start, duration, factor), the cases they run on and the recovery rule
    (:mod:`modelgen.controllers.faults`).
``[[case]]``\\*  name\\*, kind\\*, like (copy the fields of an earlier case, then override),
    build (``modelgen build`` ships it as firmware), module (the generated module's name
    inside ``<scenario>_``; cases with the same module must generate the same functions).
"""

from __future__ import annotations

import re
import tomllib
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from modelgen.controllers.faults import FaultsTable, parse_faults
from modelgen.controllers.schema import (
    Choice,
    Expressions,
    Field,
    Flag,
    Integer,
    Matrices,
    Names,
    Number,
    SchemaError,
    Text,
    Vector,
    validate_table,
)
from modelgen.controllers.signals import TimeSignal, time_signal
from modelgen.errors import ModelgenError
from modelgen.resources import scenarios_dir

__all__ = [
    "Scenario",
    "CaseSpec",
    "load_scenario",
    "scenario_names",
    "scenario_path",
    "module_name",
    "register_claims_parser",
]

# solve_ivp's method names (scipy keeps its table private).
_IVP_METHODS = ("RK23", "RK45", "DOP853", "Radau", "BDF", "LSODA")
#: The generated loop driver's adaptive methods (modelgen.codegen.loop): a scenario naming one
#: is integrated by the generated C, checked against CVODES on the symbolic loop.
DRIVER_METHODS = ("dopri5", "rosenbrock")

_SECTIONS: dict[str, dict[str, Field]] = {
    "scenario": {
        "name": Text(required=True, max_len=100),
        "description": Text(required=True),
        "model": Text(required=True, max_len=200),
        "fuzzy_model": Text(max_len=100),
        "horizon": Number(required=True, positive=True),
        "source": Text(default=""),
        # several references (or parameter variants) of one experiment: this file's run is
        # reported inside scenario ``part_of`` under its ``reference_name`` (and ``variant``)
        # (modelgen.verify.parts)
        "part_of": Text(default="", max_len=100),
        "reference_name": Text(default="", max_len=60),
        "variant": Text(default="", max_len=60),
    },
    "plant": {"x0": Vector(required=True), "disturbance": Expressions()},
    "reference_model": {
        "states": Names(required=True),
        "rhs": Names(required=True),
        "x0": Vector(required=True),
    },
    "reference": {"x": Expressions(required=True), "states": Names()},
    "local_models": {"A": Matrices(required=True), "B": Matrices(required=True, one_or_many=True)},
    "simulation": {
        "method": Choice(default="LSODA", choices=_IVP_METHODS + DRIVER_METHODS),
        "rtol": Number(default=1e-8, positive=True),
        "atol": Number(default=1e-10, positive=True),
        "rk4_dt": Number(default=1e-3, positive=True),
        "samples": Integer(default=2001, minimum=2),
        # the fixed-step (generated code vs symbolic) runs over this much of the horizon only
        "rk4_horizon": Number(positive=True),
        # the generated driver's step budget (a driver method only; none: unlimited)
        "max_steps": Integer(minimum=1),
    },
    "checks": {
        "settling_band": Number(default=0.02, positive=True),
        "codegen_deviation_tol": Number(default=1e-6, positive=True),
        # a driver method's run against CVODES on the symbolic loop, relative to max(1, |z|)
        "reference_deviation_tol": Number(default=1e-3, positive=True),
    },
    # a sampled-data experiment (thesis-6.6): the cases run in modelgen.verify.experiment's
    # loop (instruments, link delay, STA, thruster chain) instead of the continuous closed loop
    "experiment": {
        "loop_hz": Number(required=True, positive=True),
        "plant_substeps": Integer(default=4, minimum=1),
        "link_delay_samples": Integer(default=0, minimum=0),
        "seed": Integer(default=0),
        "camera_fps": Number(required=True, positive=True),
        "camera_pixels": Integer(required=True, minimum=2),
        "camera_span_m": Number(required=True, positive=True),
        "camera_jitter_px": Number(default=0.0),
        "pressure_rms_mbar": Number(required=True, positive=True),
        "pressure_step_mbar": Number(required=True, positive=True),
        "thruster_curve": Text(default="t100", max_len=300),
        "near_zero_from_s": Number(default=0.0),
        # the case whose firmware modelgen build ships (generated/firmware/), the numbers of
        # its example main.c, and their description (modelgen.codegen.firmware)
        "firmware_case": Text(default="", max_len=100),
        "firmware_about": Text(default="", max_len=200),
        # processor-in-the-loop (docs/pil.md): the serial link's baud rate, and the samples
        # without a valid frame after which the firmware's watchdog sets the thrusters neutral
        "baud": Integer(default=115200, minimum=300),
        "watchdog_samples": Integer(default=5, minimum=1),
    },
}
_CLAIMS: dict[str, Field] = {"states": Names()}
#: The parser of the claim lists of ``[claims]`` (every key but ``states``): the table and the
#: case names -> the validated lists. The verifier, which judges claims, registers it.
_CLAIMS_PARSER: list[Callable[[dict[str, Any], set[str]], dict[str, Any]]] = []
_CASE_COMMON: dict[str, Field] = {
    "build": Flag(default=False),
    "module": Text(max_len=60),
    "x0": Vector(doc="this case's plant initial state (default: [plant] x0)"),
}
_CASE_KEYS = ("name", "kind", "like")


@dataclass(frozen=True)
class CaseSpec:
    """One ``[[case]]`` table: its name, kind, validated kind fields and build settings."""

    name: str
    kind: str
    fields: dict[str, Any]
    build: bool = False
    module: str | None = None
    x0: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``data`` holds every section with defaults filled in."""

    name: str
    path: Path
    data: dict[str, Any]
    cases: tuple[CaseSpec, ...]
    local_A: tuple[np.ndarray, ...] = field(repr=False, default=())
    local_B: tuple[np.ndarray, ...] = field(repr=False, default=())
    parameter_values: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    reference_states: tuple[sp.Symbol, ...] = ()
    reference_rhs: tuple[sp.Expr, ...] | None = None
    reference_t: TimeSignal | None = None
    disturbance: TimeSignal | None = None
    tracked: tuple[int, ...] | None = None
    #: ``[environment] current``: (form, V_c m/s, beta_c rad) of the plant's current, or None.
    current: tuple[str, float, float] | None = None

    @property
    def faults(self) -> FaultsTable | None:
        """The ``[faults]`` table (the fault policy's numbers, the injected faults), or None."""
        return self.data.get("faults")

    def section(self, name: str) -> dict[str, Any]:
        """One section with defaults filled in (empty when an optional section is absent)."""
        return self.data.get(name) or {}

    @property
    def model_name(self) -> str:
        """The catalog model the scenario controls."""
        return self.data["scenario"]["model"]

    @property
    def horizon(self) -> float:
        """The simulation horizon in seconds."""
        return float(self.data["scenario"]["horizon"])

    @property
    def controllers(self) -> tuple[str, ...]:
        """The case names, in file order."""
        return tuple(c.name for c in self.cases)

    def case(self, name: str) -> CaseSpec:
        """The case called ``name``."""
        for c in self.cases:
            if c.name == name:
                return c
        raise ModelgenError(
            f"{self.path.name}: no case {name!r} (cases: {', '.join(self.controllers)})"
        )

    def model(self):
        """The plant model (its parameters stay symbols: see :meth:`parameter_vector`); in an
        ``[environment] current`` the catalog model derived in that current."""
        from modelgen.model.catalog import catalog_model_in_current, get_model

        if self.current is not None:
            return catalog_model_in_current(self.model_name, self.current[0])
        return get_model(self.model_name)

    def design_model(self):
        """The model the controllers are designed on: the catalog model, in still water (a
        plant in a current is a disturbance the design does not know of)."""
        from modelgen.model.catalog import get_model

        return get_model(self.model_name)

    @property
    def x0(self) -> np.ndarray:
        """The plant's initial state."""
        return np.array(self.data["plant"]["x0"], dtype=float)

    @property
    def xr0(self) -> np.ndarray:
        """The reference's initial value: the ODE's x0, or x_ref(0) of the functions of t."""
        if self.reference_t is None:
            return np.array(self.data["reference_model"]["x0"], dtype=float)
        from modelgen.controllers.signals import TIME

        return np.array([float(e.subs(TIME, 0)) for e in self.reference_t.exprs], dtype=float)

    def disturbance_function(self):
        """d(t) of the plant (``[plant] disturbance``) as a numpy function of t, one entry per
        model disturbance (zeros without one): what a harness outside the generated loop
        feeds the plant, the loop itself wiring d(t) symbolically."""
        from modelgen.controllers.signals import TIME

        nd = len(self.model().disturbances)
        exprs = list(self.disturbance.exprs) if self.disturbance is not None else []
        f = sp.lambdify(TIME, exprs or [0.0] * nd, "numpy")
        return lambda t: np.asarray(f(t), dtype=float) * np.ones(nd)

    def design_context(self, progress=None):
        """The :class:`~modelgen.controllers.base.DesignContext` its cases are designed in."""
        from modelgen.controllers.base import DesignContext
        from modelgen.controllers.registry import fuzzy_model

        fuzzy = self.data["scenario"].get("fuzzy_model")
        from modelgen.model.fossen import CURRENT_NAMES

        return DesignContext(
            model=self.design_model(),
            parameter_values={
                k: v for k, v in self.parameter_values.items() if k not in CURRENT_NAMES
            },  # fmt: skip
            fuzzy=(lambda: fuzzy_model(fuzzy)) if fuzzy else None,
            source=self.path.name,
            reference_states=self.reference_states,
            reference_rhs=self.reference_rhs,
            x0=self.x0,
            xr0=self.xr0,
            case_fields=lambda name: self.case(name).fields,
            progress=progress,
            case_x0=self._case_x0,
            reference_t=self.reference_t,
        )

    def _case_x0(self, name: str) -> np.ndarray:
        x0 = self.case(name).x0
        return self.x0 if x0 is None else np.array(x0, dtype=float)

    def tracked_states(self, x: np.ndarray) -> np.ndarray:
        """The entries of plant state(s) ``x`` (last axis) the reference covers: all, or those
        of ``[reference] states``."""
        x = np.asarray(x)
        return x if self.tracked is None else x[..., list(self.tracked)]

    def parameter_vector(self, model) -> np.ndarray:
        """The scenario's parameter values in the order of ``model.parameters``."""
        return np.array([self.parameter_values[s.name] for s in model.parameters], dtype=float)


def module_name(scenario: str, module: str) -> str:
    """The generated controller module of a case: ``<scenario>_<module>`` as a C identifier."""
    return "".join(c if c.isalnum() else "_" for c in f"{scenario}_{module}")


def scenario_names() -> tuple[str, ...]:
    """Names of the scenarios shipped in ``verify/scenarios/`` (sorted)."""
    return tuple(sorted(p.stem for p in scenarios_dir().glob("*.toml")))


def scenario_path(name_or_path: str | Path) -> Path:
    """The file of a shipped scenario name, or the given path when it ends in ``.toml``."""
    text = str(name_or_path)
    if text.endswith(".toml"):
        path = Path(text)
        if not path.is_file():
            raise ModelgenError(f"scenario file {text!r} does not exist")
        return path
    path = scenarios_dir() / f"{text}.toml"
    if not path.is_file():
        known = ", ".join(scenario_names()) or "none"
        raise ModelgenError(f"unknown scenario {text!r} (known: {known})")
    return path


def _read(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ModelgenError(f"{path.name}: invalid TOML: {err}") from None
    except UnicodeDecodeError as err:
        raise ModelgenError(f"{path.name}: not UTF-8 text ({err.reason} at byte {err.start})"
                            ) from None  # fmt: skip
    except OSError as err:
        raise ModelgenError(f"{path.name}: cannot read: {err}") from None


def _located(path: Path, raw: dict[str, Any], err: ModelgenError) -> ModelgenError:
    """``err`` as the file's one-line error: ``NAME.toml:LINE: where: message``, the line of
    the key a SchemaError names (else of its nearest table; none when the file has neither)."""
    line = 0
    if isinstance(err, SchemaError):
        from modelgen.model.toml_reader import toml_key_lines

        line = _line_of(err.where, raw, toml_key_lines(path.read_text(encoding="utf-8")))
    return ModelgenError(f"{path.name}:{line}: {err}" if line else f"{path.name}: {err}")


def _line_of(where: str, raw: dict[str, Any], lines: dict[tuple[str, ...], int]) -> int:
    """The line of ``where`` (``[plant] x0``, ``[[case]] rde_stable A2``, ``[claims]
    settling[2] cases``): the longest key path of it that ``lines`` knows."""
    head = re.match(r"(\[\[?)(.+?)\]\]? ?(.*)$", where)  # a section's name may hold spaces
    if head is None:
        return 0
    key = [head.group(2)]
    rest = head.group(3).split()
    if head.group(1) == "[[" and key == ["case"] and rest:
        cases = raw.get("case") if isinstance(raw.get("case"), list) else []
        names = [c.get("name") if isinstance(c, dict) else None for c in cases]
        if rest[0].isdigit():  # a case without a usable name is named by its position
            k = int(rest[0])
        else:
            k = names.index(rest[0]) + 1 if rest[0] in names else 0
        key.append(f"#{k}")
        rest = rest[1:]
    for word in rest:
        name, _, index = word.partition("[")
        key.append(name)
        if index.rstrip("]").isdigit():
            key.append(f"#{index.rstrip(']')}")
    for depth in range(len(key), 0, -1):
        if tuple(key[:depth]) in lines:
            return lines[tuple(key[:depth])]
    return 0


def _sections(raw: dict[str, Any]) -> dict[str, Any]:
    known = {*_SECTIONS, "claims", "case", "faults", "environment"}
    for key in raw:
        if key not in known:
            raise SchemaError(f"[{key}]", f"unknown section (known: {', '.join(sorted(known))})")
    for sec in ("scenario", "plant", "case"):
        if sec not in raw:
            raise SchemaError(f"[{sec}]" if sec != "case" else "[[case]]", "missing section")
    has_ode, has_t = "reference_model" in raw, "reference" in raw
    if has_ode == has_t:
        raise SchemaError(
            "[reference_model]",
            "give exactly one of [reference_model] (an ODE) and [reference] (functions of t)",
        )
    data: dict[str, Any] = {}
    for sec, fields in _SECTIONS.items():
        if sec in raw:
            table = dict(raw[sec]) if isinstance(raw[sec], dict) else raw[sec]
            params = (
                table.pop("params", None) if sec == "scenario" and isinstance(table, dict) else None
            )
            data[sec] = validate_table(table, fields, f"[{sec}]")
            if sec == "scenario":
                data[sec]["params"] = params
        elif sec in ("simulation", "checks"):
            data[sec] = validate_table({}, fields, f"[{sec}]")
    data["claims"] = _claims(raw.get("claims", {}))
    if "faults" in raw:
        data["faults"] = parse_faults(raw["faults"])
    return data


def register_claims_parser(parse: Callable[[dict[str, Any], set[str]], dict[str, Any]]) -> None:
    """Register the parser of ``[claims]``' claim lists (``modelgen.verify.claims`` does):
    ``parse(lists, case_names)`` validates every list and returns them by type."""
    _CLAIMS_PARSER[:] = [parse]


def _claims(table: Any) -> dict[str, Any]:
    """``[claims] states``, validated; the claim lists stay as written for :func:`_claim_lists`."""
    if not isinstance(table, dict):
        raise SchemaError("[claims]", "expected a table")
    lists = {k: v for k, v in table.items() if k not in _CLAIMS}
    out = validate_table({k: v for k, v in table.items() if k in _CLAIMS}, _CLAIMS, "[claims]")
    return {**out, **lists}


def _claim_lists(claims: dict[str, Any], cases: tuple[CaseSpec, ...]) -> dict[str, Any]:
    """``[claims]`` with its claim lists validated by the registered parser (as written
    without one: only the verifier reads them)."""
    if not _CLAIMS_PARSER:
        return claims
    lists = {k: v for k, v in claims.items() if k not in _CLAIMS}
    rest = {k: v for k, v in claims.items() if k in _CLAIMS}
    return {**rest, **_CLAIMS_PARSER[0](lists, {c.name for c in cases})}


def _cases(raw_cases: Any) -> tuple[CaseSpec, ...]:
    from modelgen.controllers.registry import case_kind

    if not isinstance(raw_cases, list) or not raw_cases:
        raise SchemaError("[[case]]", "expected at least one [[case]] table")
    seen: dict[str, dict[str, Any]] = {}
    out = []
    for k, table in enumerate(raw_cases):
        if not isinstance(table, dict):
            raise SchemaError(f"[[case]] {k + 1}", "expected a table")
        name = Text(required=True, max_len=60).parse(table.get("name"), f"[[case]] {k + 1} name")
        where = f"[[case]] {name}"
        if not name.isidentifier():
            raise SchemaError(f"{where} name", "must be an identifier (letters, digits, _)")
        if name in seen:
            raise SchemaError(f"{where} name", "two cases have this name")
        table = dict(table)
        like = table.get("like")
        if like is not None:
            # a list here is a schema error, not a TypeError of the lookup below
            like = Text(max_len=60).parse(like, f"{where} like")
            if like not in seen:
                raise SchemaError(f"{where} like", f"no earlier case {like!r}")
            table = {**seen[like], **table}
        if "kind" not in table:
            raise SchemaError(f"{where} kind", "missing field")
        # a kind that is not a string (a list: unhashable) is a schema error, not a TypeError
        Text(max_len=100).parse(table["kind"], f"{where} kind")
        try:
            cls = case_kind(table["kind"])
        except ModelgenError as err:
            raise SchemaError(f"{where} kind", str(err)) from None
        seen[name] = {kk: v for kk, v in table.items() if kk not in ("name", "like")}
        common = {kk: table[kk] for kk in _CASE_COMMON if kk in table}
        fields = {kk: v for kk, v in table.items() if kk not in _CASE_COMMON}
        settings = validate_table(common, _CASE_COMMON, where)
        values = validate_table(fields, cls.fields, where, ignore=_CASE_KEYS)
        x0 = tuple(settings["x0"]) if settings["x0"] is not None else None
        out.append(CaseSpec(name, cls.kind, values, settings["build"], settings["module"], x0))
    return tuple(out)


def _parameters(spec: Any, model) -> tuple[dict[str, float], tuple[str, ...]]:
    """The scenario's parameter values for ``model`` (see ``[scenario] params``)."""
    from modelgen.model.params import load_parameter_set, physical_violations
    from modelgen.model.validate import InvalidValue, check_keys

    if spec is None:
        if model.parameters:
            names = ", ".join(s.name for s in model.parameters)
            raise SchemaError(
                "[scenario] params",
                f"model {model.name} has parameters ({names}): give a parameter set or a table",
            )
        return {}, ()
    if isinstance(spec, str):
        spec = {"base": spec}
    if not isinstance(spec, dict):
        raise SchemaError("[scenario] params", "expected a parameter set name or a table")
    notes = []
    values: dict[str, float] = {}
    base = spec.get("base")
    if base is not None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                values = dict(load_parameter_set(base).values)
            except ModelgenError as err:
                raise SchemaError("[scenario] params", str(err)) from None
        notes += [str(w.message) for w in caught]
    names = {s.name for s in model.parameters}
    given = {k: v for k, v in spec.items() if k != "base"}
    try:
        check_keys(given, sorted(names), f"parameter of model {model.name}")
    except InvalidValue as err:
        raise SchemaError("[scenario] params", str(err)) from None
    base_violations = physical_violations(values)
    for key, value in given.items():
        values[key] = Number().parse(value, f"[scenario] params {key}")
    missing = sorted(names - set(values))
    if missing:
        raise SchemaError("[scenario] params", "no value for " + ", ".join(missing))
    # an override may not make the set unphysical where its base set was not (the shipped
    # sets' documented violations stay, with their warning in the notes)
    new = {k: v for k, v in physical_violations(values).items() if k not in base_violations}
    if new:
        raise SchemaError("[scenario] params", "unphysical: " + "; ".join(new.values()))
    return {k: values[k] for k in sorted(names)}, tuple(notes)


def _check_shapes(data: dict[str, Any], model, cases: tuple[CaseSpec, ...]) -> None:
    n, m = model.n_states, model.n_inputs
    if len(data["plant"]["x0"]) != n:
        raise SchemaError(
            "[plant] x0",
            f"has {len(data['plant']['x0'])} entries, model {model.name} has {n} states",
        )
    dist = data["plant"].get("disturbance")
    if dist is not None and len(dist) != model.n_disturbances:
        raise SchemaError("[plant] disturbance", f"expected {model.n_disturbances} entries")
    ref_sec = "reference_model" if "reference_model" in data else "reference"
    covered = data.get("reference", {}).get("states")
    if covered is not None:
        _check_covered(covered, model)
    for key in ("states", "rhs", "x0") if ref_sec == "reference_model" else ("x",):
        if covered is not None and key == "x":
            if len(data[ref_sec][key]) != len(covered):
                raise SchemaError("[reference] x", f"expected {len(covered)} entries (one per "
                                  "entry of [reference] states)")  # fmt: skip
        elif len(data[ref_sec][key]) != n:
            raise SchemaError(f"[{ref_sec}] {key}", f"expected {n} entries (one per state)")
    lm = data.get("local_models")
    if lm:
        if not data["scenario"].get("fuzzy_model"):
            raise SchemaError("[local_models]", "needs [scenario] fuzzy_model")
        for k, A in enumerate(lm["A"]):
            if A.shape != (n, n):
                raise SchemaError(
                    f"[local_models] A[{k + 1}]", f"shape {A.shape}, expected {(n, n)}"
                )
        if len(lm["B"]) not in (1, len(lm["A"])):
            raise SchemaError("[local_models] B", f"give one B or {len(lm['A'])}")
        for k, B in enumerate(lm["B"]):
            if B.shape != (n, m):
                raise SchemaError(
                    f"[local_models] B[{k + 1}]", f"shape {B.shape}, expected {(n, m)}"
                )
    for c in cases:
        if c.x0 is not None and len(c.x0) != n:
            raise SchemaError(f"[[case]] {c.name} x0", f"has {len(c.x0)} entries, model "
                              f"{model.name} has {n} states")  # fmt: skip
    states = [s.name for s in model.states]
    for s in data["claims"].get("states") or []:
        if covered is not None and s not in covered:
            raise SchemaError("[claims] states", f"state {s!r} is not in [reference] states")
        if s not in states:
            raise SchemaError(
                "[claims] states", f"unknown state {s!r} (model states: {', '.join(states)})"
            )
    names = {c.name for c in cases}
    if data.get("faults") is not None:
        _check_faults(data, model, names)


def _check_faults(data: dict[str, Any], model, names: set[str]) -> None:
    """The ``[faults]`` cases exist; a sensor fault names a plant state, an actuator fault an
    input of the model (an experiment's actuators are checked where its law is known)."""
    faults = data["faults"]
    for c in faults.cases or ():
        if c not in names:
            raise SchemaError("[faults] cases", f"no case {c!r}")
    states = [s.name for s in model.states]
    inputs = [s.name for s in model.inputs]
    for k, w in enumerate(faults.inject):
        where = f"[faults] inject[{k + 1}] signal"
        if w.on_sensor and w.signal not in states:
            raise SchemaError(where, f"a {w.kind} fault needs a plant state (model states: "
                              f"{', '.join(states)}), got {w.signal!r}")  # fmt: skip
        if not w.on_sensor and "experiment" not in data and w.signal not in inputs:
            raise SchemaError(where, f"a drop fault needs an input (model inputs: "
                              f"{', '.join(inputs)}), got {w.signal!r}")  # fmt: skip


def _check_covered(covered: list[str], model) -> None:
    states = [s.name for s in model.states]
    for s in covered:
        if s not in states:
            raise SchemaError(
                "[reference] states", f"unknown state {s!r} (model states: {', '.join(states)})"
            )
    if len(set(covered)) != len(covered):
        raise SchemaError("[reference] states", "a state is named twice")


def _check_fuzzy(data: dict[str, Any], model, cases: tuple[CaseSpec, ...]) -> None:
    from modelgen.controllers.registry import FUZZY_MODELS, case_kind

    fuzzy = data["scenario"].get("fuzzy_model")
    if fuzzy is not None and fuzzy not in FUZZY_MODELS:
        raise SchemaError(
            "[scenario] fuzzy_model",
            f"unknown fuzzy model {fuzzy!r} (known: {', '.join(FUZZY_MODELS)})",
        )
    for c in cases:
        if case_kind(c.kind).needs_fuzzy_model and fuzzy is None:
            raise SchemaError(
                f"[[case]] {c.name} kind",
                f"kind {c.kind!r} needs a T-S model: give [scenario] fuzzy_model",
            )


def scenario_cases(name_or_path: str | Path) -> tuple[str, tuple[CaseSpec, ...]]:
    """A scenario's name and its cases, validated as :func:`load_scenario` validates them, without
    deriving its model or checking the rest (what a build needs to list its modules; a case
    rendered is loaded in full)."""
    path = scenario_path(name_or_path)
    raw = _read(path)
    try:
        return _sections(raw)["scenario"]["name"], _cases(raw["case"])
    except (SchemaError, ModelgenError) as err:
        raise _located(path, raw, err) from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and strictly validate a scenario by shipped name or path."""
    from modelgen.model.catalog import get_model, model_names

    path = scenario_path(name_or_path)
    raw = _read(path)
    try:
        data = _sections(raw)
        name = data["scenario"]["name"]
        if name != path.stem:
            raise SchemaError(
                "[scenario] name", f"{name!r} does not match the file name {path.stem!r}"
            )
        model_name = data["scenario"]["model"]
        if model_name not in model_names():
            raise SchemaError(
                "[scenario] model",
                f"unknown model {model_name!r} (known: {', '.join(model_names())})",
            )
        model = get_model(model_name)
        values, notes = _parameters(data["scenario"]["params"], model)
        current = _environment(raw, model_name)
        if current is not None:
            values, notes = _with_current(values, notes, current)
        cases = _cases(raw["case"])
        data["claims"] = _claim_lists(data["claims"], cases)
        _check_fuzzy(data, model, cases)
        _check_shapes(data, model, cases)
        signals = _signals(data, model)
    except (SchemaError, ModelgenError) as err:
        raise _located(path, raw, err) from None
    lm = data.get("local_models") or {}
    A = tuple(lm.get("A", ()))
    B = tuple(lm.get("B", ()))
    if len(B) == 1:
        B = B * len(A)
    return Scenario(name, path, data, cases, A, B, values, notes, **signals, current=current)


#: ``[environment] current``'s keys: speed (m/s), direction (toward which it flows), its unit
#: (deg unless given) and the current form (modelgen.model.current; general unless given).
_CURRENT_KEYS = ("speed", "direction", "unit", "model")


def _environment(raw: dict[str, Any], model_name: str) -> tuple[str, float, float] | None:
    """``[environment] current = { speed, direction, unit, model }``: (form, V_c, beta_c)."""
    from modelgen.model.catalog import catalog_model_in_current
    from modelgen.model.current import CURRENT_MODELS, current_values

    env = raw.get("environment")
    if env is None:
        return None
    if not isinstance(env, dict):
        raise SchemaError("[environment]", "expected a table")
    for key in env:
        if key != "current":
            raise SchemaError(f"[environment] {key}", "unknown key (known: current)")
    table = env.get("current")
    if not isinstance(table, dict):
        raise SchemaError("[environment] current", "expected { speed = ..., direction = ..., "
                          "unit = ... }")  # fmt: skip
    for key in table:
        if key not in _CURRENT_KEYS:
            raise SchemaError(f"[environment] current {key}",
                              f"unknown key (known: {', '.join(_CURRENT_KEYS)})")  # fmt: skip
    for key in ("speed", "direction"):
        if key not in table:
            raise SchemaError(f"[environment] current {key}", "missing (m/s; degrees)")
    form = table.get("model", "general")
    if form not in CURRENT_MODELS:
        raise SchemaError("[environment] current model",
                          f"must be one of {', '.join(CURRENT_MODELS)}, got {form!r}")  # fmt: skip
    try:
        speed, direction = current_values(table["speed"], table["direction"],
                                          table.get("unit", "deg"))  # fmt: skip
    except ValueError as err:
        raise SchemaError(f"[environment] current {str(err).split()[0]}", str(err)) from None
    try:
        catalog_model_in_current(model_name, form)
    except ModelgenError as err:
        raise SchemaError("[environment] current", str(err)) from None
    return form, speed, direction


def _with_current(
    values: dict[str, float], notes: tuple[str, ...], current: tuple[str, float, float]
) -> tuple[dict[str, float], tuple[str, ...]]:
    """The plant's parameter values in the current, and the rule said in the notes."""
    from modelgen.model.current import current_parameters

    form, speed, direction = current
    given = dict(zip(("V_c", "beta_c", "alpha_c"), (speed, direction, 0.0), strict=True))
    values = {**values, **{s.name: given[s.name] for s in current_parameters(form)}}
    note = (f"the plant is in a {form} current of {speed:g} m/s toward {np.degrees(direction):g} "
            "deg ([environment] current); the controllers are designed in still water")  # fmt: skip
    return values, (*notes, note)


def _signals(data: dict[str, Any], model) -> dict[str, Any]:
    """The reference (an ODE or functions of t) and the disturbance, parsed."""
    from modelgen.model.spec import parse_expression

    out: dict[str, Any] = {}
    dist = data["plant"].get("disturbance")
    out["disturbance"] = time_signal(
        dist if dist is not None else [0.0] * model.n_disturbances, "[plant] disturbance"
    )
    ref = data.get("reference_model")
    if ref is None:
        covered = data["reference"].get("states")
        states = list(model.states)
        if covered is not None:
            names = [s.name for s in states]
            out["tracked"] = tuple(names.index(c) for c in covered)
            states = [states[k] for k in out["tracked"]]
        out["reference_states"] = tuple(sp.Symbol(f"{s.name}_ref", real=True) for s in states)
        out["reference_t"] = time_signal(data["reference"]["x"], "[reference] x")
        return out
    names = {nm: sp.Symbol(nm, real=True) for nm in ref["states"]}
    clash = set(names) & {s.name for s in model.states}
    if clash:
        raise SchemaError("[reference_model] states", f"reuse plant state names {sorted(clash)}")
    rhs = []
    for k, text in enumerate(ref["rhs"]):
        try:
            rhs.append(parse_expression(text, names))
        except ModelgenError as err:
            raise SchemaError(f"[reference_model] rhs[{k + 1}]", str(err)) from None
    out["reference_states"] = tuple(names[nm] for nm in ref["states"])
    out["reference_rhs"] = tuple(rhs)
    return out
