"""Fossen-form vehicle files (TOML) -> derived, reduced models (format: ``docs/vehicle.md``).

A vehicle file holds a vehicle's physical data: m, the inertia tensor, r_G, r_B, W, B, a full
added-mass matrix M_A and a linear damping matrix D_l (optionally quadratic damping, diagonal or
a 6x6 table), or the same as SNAME derivatives (X_udot, X_u, X_u|u|, Y_uv, ...), thrusters and
control surfaces, each with its unit (converted to SI).  The model is derived by the catalog's
own code, Fossen's equations (thesis eq. 2.5) through
:func:`~modelgen.model.fossen.equations_from_matrices`, then reduced by the assumptions A1-A4
of thesis section 2.3 and the DOF selection of :mod:`reduce`.

Every number in the file becomes a named SNAME parameter with that value, so that the model
stays symbolic in the vehicle's data exactly as the catalog models are; an off-diagonal added-mass
or damping entry that is exactly zero is a structural zero instead (no parameter, no code).
Values may be expressions of the file's ``[constants]`` in the spec grammar, and units any of
pint's registry (:mod:`.quantities`); nothing in the file is evaluated as Python.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model import reduce
from modelgen.model.current import CURRENT_MODELS, body_current, current_parameters, with_current
from modelgen.model.fossen import (
    ADDED_MASS_UNITS,
    CORIOLIS_CHOICES,
    DAMPING_UNITS,
    ENVIRONMENT_NAMES,
    ETA,
    FORCE_NAMES,
    POSITION_NAMES,
    UNITS,
    VELOCITY_NAMES,
    Coriolis,
    VehicleEquations,
    added_mass_name,
    damping_name,
    derivative_unit,
    equations_from_matrices,
    quadratic_name,
    rigid_body_mass,
    skew,
    symbol,
)
from modelgen.model.matrices import FossenMatrices, from_equations, selection
from modelgen.model.model import Model
from modelgen.model.params import ParameterSet, PhysicalityWarning
from modelgen.model.quantities import conversion, exact_value, finite, read_constants
from modelgen.model.sources import LoadedModel, ModelSource, register_source
from modelgen.model.spec import read_ranges
from modelgen.model.toml_reader import Where, parse_toml, read_text, toml_key_lines
from modelgen.model.validate import InvalidValue

_SECTIONS: dict[str, tuple[str, ...]] = {
    "vehicle": ("name", "description", "reference", "trimmed"),
    "rigid_body": ("m", "inertia", "r_G", "r_B", "W", "B"),
    "added_mass": ("M_A", "derivatives"),
    "damping": ("D_l", "quadratic", "derivatives"),
    "thrusters": (),  # one sub-table per thruster, any name
    "fins": (),  # one sub-table per control surface, any name
    "models": (),  # one sub-table per model, any name
    "ranges": (),  # name = [low, high] per state, input or disturbance (the operating box)
    "constants": (),  # name = number or expression: named numbers, not model parameters
}
_THRUSTER_KEYS = ("position", "direction", "note")
_FIN_KEYS = (*FORCE_NAMES, "note")
_REQUIRED: dict[str, tuple[str, ...]] = {
    "vehicle": ("name",),
    "rigid_body": ("m", "inertia", "r_G", "r_B", "W", "B"),
    "added_mass": (),  # M_A or derivatives, checked by the reader
    "damping": (),  # D_l or derivatives
}
_QUANTITY_KEYS = ("value", "unit", "note")
_MODEL_KEYS = (
    "description", "dofs", "assumptions", "frame", "inputs", "disturbances", "parameters",
    "thrusters", "fins", "overrides", "current_model", "coriolis",
)  # fmt: skip
#: "symbolic": the model keeps the file's numbers as named parameters (as the catalog does);
#: "numeric": they are substituted exactly, which a full M_A needs (its symbolic inverse is huge).
PARAMETER_MODES = ("symbolic", "numeric")

#: Assumptions by name (thesis section 2.3), applied in this order whatever the file's order.
ASSUMPTIONS: dict[str, reduce.Reduction] = {
    "A1": reduce.low_speed,
    "A2": reduce.three_plane_symmetry,
    "A3": reduce.no_roll_pitch,
    "A4": reduce.origin_at_cg,
}
#: The DOFs each assumption removes: a reduction may not keep them.
_REMOVES = {"A3": ("p", "q")}
FRAMES = ("position-velocity", "body", "earth")

# -- SNAME derivative names (Fossen 2011, section 6.4; SNAME 1950) --------------------------------
_F, _V = "([XYZKMN])", "([uvwpqr])"
_ADDED_MASS_RE = re.compile(rf"{_F}_{_V}dot")  # X_udot: force X per u_dot
_LINEAR_RE = re.compile(rf"{_F}_{_V}")  # X_u: force X per u
_ABS_RE = re.compile(rf"{_F}_{_V}\|{_V}\|")  # Y_v|r|: force Y per v |r|
_ABS_FIRST_RE = re.compile(rf"{_F}_\|{_V}\|{_V}")  # Y_|r|v, the same term
_PRODUCT_RE = re.compile(rf"{_F}_{_V}{_V}")  # Y_uv: force Y per u v (lift)
#: A quadratic term: (force i, velocity j, velocity k, |nu_k| or nu_k) -> its SNAME coefficient.
Quadratic = dict[tuple[int, int, int, bool], float]


def _unit_slot(units: int, index: tuple[int, ...]) -> int:
    """Which of a quantity's ``units`` an entry at ``index`` has: the only one; one per entry
    of a vector; for a 6x6 matrix three (translation, coupling, rotation blocks) or four (tt,
    tr, rt, rr)."""
    if units == 1:
        return 0
    if len(index) == 1:
        return index[0]
    rotation_row, rotation_column = index[0] >= 3, index[1] >= 3
    if units == 3:
        return rotation_row + rotation_column
    return 2 * rotation_row + rotation_column


# -- the vehicle ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModelChoice:
    """One reduction chosen in the file's ``[models.NAME]`` table."""

    name: str
    description: str = ""
    dofs: tuple[str, ...] = VELOCITY_NAMES
    assumptions: tuple[str, ...] = ()
    frame: str = "position-velocity"
    inputs: tuple[str, ...] | None = None
    disturbances: tuple[str, ...] | None = None
    parameters: str = "symbolic"
    thrusters: bool = False
    fins: tuple[str, ...] = ()
    #: ``[models.NAME.overrides]``: values for this model alone (0 drops a hydrodynamic term).
    overrides: tuple[Override, ...] = ()
    #: ``current_model``: a current form of modelgen.model.current, or None (still water).
    current: str | None = None
    #: ``coriolis``: full, rigid-body, none, or the (row, column) entries of C_A to drop.
    coriolis: Coriolis = "full"


@dataclass(frozen=True)
class Override:
    """One entry of ``[models.NAME.overrides]``: parameter ``name`` has ``value`` (SI) in this
    model, written at ``line`` under the dotted ``key``."""

    name: str
    value: float
    line: int
    key: str


@dataclass(frozen=True)
class Fin:
    """A control surface: deflection ``name`` (rad) gives the force c_i u^2 delta in row i
    (SNAME Y_uudr: ``coefficients`` maps a force index to the name of its parameter)."""

    name: str
    coefficients: tuple[tuple[int, str], ...]


@dataclass(frozen=True)
class Thruster:
    """A thruster: its position r in body axes and the unit direction d of its force f."""

    name: str
    position: tuple[float, float, float]
    direction: tuple[float, float, float]


@dataclass(frozen=True)
class Vehicle:
    """A vehicle file, read and checked: symbolic matrices, parameter values, chosen models."""

    name: str
    description: str
    reference: str
    path: Path
    M_RB: sp.ImmutableMatrix
    M_A: sp.ImmutableMatrix
    D: sp.ImmutableMatrix
    values: dict[str, float]
    units: dict[str, str]
    models: tuple[ModelChoice, ...] = field(default=())
    thrusters: tuple[Thruster, ...] = field(default=())
    fins: tuple[Fin, ...] = field(default=())
    #: ``[ranges]``: (name, low, high); each model keeps those of its own signals.
    ranges: tuple[tuple[str, float, float], ...] = field(default=())
    #: Where each value is written: parameter name -> (line, dotted TOML key).
    lines: dict[str, tuple[int, str]] = field(default_factory=dict)

    def allocation_matrix(self) -> sp.Matrix:
        """T (6 x thrusters), tau = T f: column i is [d_i; r_i x d_i] (Fossen 2011, eq. 11.11).

        Exact rationals of the file's decimals, so that the derivation adds no rounding.
        """
        columns = []
        for t in self.thrusters:
            d = sp.Matrix([sp.Rational(repr(x)) for x in t.direction])
            r = sp.Matrix([sp.Rational(repr(x)) for x in t.position])
            columns.append(sp.Matrix.vstack(d, r.cross(d)))
        return sp.Matrix.hstack(*columns)

    def equations(self, choice: ModelChoice | None = None) -> VehicleEquations:
        """Fossen's 6-DOF equations of this vehicle, in its named parameters; with ``choice``,
        its Coriolis terms and its current (in nu_r, before any reduction)."""
        if choice is None:
            return equations_from_matrices(self.M_RB, self.M_A, self.D)
        eq = equations_from_matrices(self.M_RB, self.M_A, self.D, coriolis=choice.coriolis)
        return eq if choice.current is None else with_current(choice.current)(eq)

    def model(self, name: str | None = None) -> Model:
        """The chosen model ``name`` (default: the file's first), derived and reduced, with its
        overrides; its default parameter set is then ``FILE#NAME`` (the file's values with them)."""
        choice = self._choice(name)
        if not choice.overrides:
            return self._model(choice)
        model = self.overridden(choice)._model(choice)
        return model.replace(default_parameter_set=f"{self.path}#{choice.name}")

    def overridden(self, choice: ModelChoice) -> Vehicle:
        """This vehicle with the values of ``choice.overrides``; an added-mass, damping or fin
        coefficient overridden to 0 becomes a structural zero (its term is dropped), while the
        rigid-body parameters (m, r_G, r_B, W, B, inertia) stay parameters whatever their value."""
        values = {**self.values, **{o.name: o.value for o in choice.overrides}}
        zero = {symbol(o.name): 0 for o in choice.overrides if o.value == 0}
        zero = {s: 0 for s in zero if s not in self.M_RB.free_symbols}
        fins = tuple(
            dc_replace(f, coefficients=tuple(c for c in f.coefficients if symbol(c[1]) not in zero))
            for f in self.fins
        )
        lines = {**self.lines, **{o.name: (o.line, o.key) for o in choice.overrides}}
        return dc_replace(
            self, values=values, M_A=self.M_A.xreplace(zero), D=self.D.xreplace(zero), fins=fins,
            lines=lines,
        )  # fmt: skip

    def _model(self, choice: ModelChoice) -> Model:
        build = {
            "position-velocity": reduce.position_velocity_model,
            "body": reduce.body_frame_model,
            "earth": reduce.earth_frame_model,
        }[choice.frame]
        if choice.fins:
            return self._with_ranges(self._fin_model(choice, build))
        model = self._derive(choice, build)
        return self._with_ranges(self._thruster_inputs(model) if choice.thrusters else model)

    def matrices(self, name: str | None = None) -> FossenMatrices:
        """The chosen model's M, C, D, g, J and allocation T (tau = T u over the kept DOFs:
        the chosen forces, the thrusters' rows, then a column c u^2 per fin), not derived."""
        choice = self._choice(name)
        eq = self.reduced_equations(choice)
        T, inputs = selection(eq), tuple(FORCE_NAMES[i] for i in eq.inputs)
        if choice.thrusters:  # the rows of the kept DOFs
            T = self.allocation_matrix().extract(list(eq.dofs), list(range(len(self.thrusters))))
            inputs = tuple(t.name for t in self.thrusters)
        by_name = {fin.name: dict(fin.coefficients) for fin in self.fins}
        for fin in choice.fins:
            c = by_name[fin]
            column = [
                (sp.Rational(repr(self.values[c[i]])) if choice.parameters == "numeric"
                 else symbol(c[i])) * symbol("u") ** 2 if i in c else 0
                for i in eq.dofs
            ]  # fmt: skip
            T, inputs = sp.Matrix(T).row_join(sp.Matrix(column)), (*inputs, fin)
        return from_equations(eq, choice.name, T, inputs, parameter_set=str(self.path),
                              frame=choice.frame)  # fmt: skip

    def _with_ranges(self, model: Model) -> Model:
        """The model with the file's ranges of its own states, inputs and disturbances."""
        own = {s.name for s in (*model.states, *model.inputs, *model.disturbances)}
        return model.replace(ranges=tuple(r for r in self.ranges if r[0] in own))

    def _derive(self, choice: ModelChoice, build) -> Model:
        return build(
            self.reduced_equations(choice),
            choice.name,
            description=choice.description or self.description,
            reference=self.reference,
            default_parameter_set=str(self.path),
        )

    def _fin_model(self, choice: ModelChoice, build) -> Model:
        """The model with the fin deflections as further inputs: G gets M^-1 c u^2 per fin.

        Derived once with every kept force as an input, whose columns of G then give the chosen
        inputs (or the thrusters, through T) and the fins' forces c u^2 (rows of kept DOFs).
        """
        kept = tuple(FORCE_NAMES[VELOCITY_NAMES.index(d)] for d in choice.dofs)
        full = self._derive(dc_replace(choice, inputs=kept, thrusters=False, fins=()), build)
        G = sp.Matrix(full.G)
        dropped = set(kept)
        if choice.thrusters:
            T = self.allocation_matrix()
            rows = [FORCE_NAMES.index(f) for f in kept]
            columns = G * T.extract(rows, list(range(T.cols)))
            inputs = [symbol(t.name) for t in self.thrusters]
            units = {t.name: "N" for t in self.thrusters}
        else:
            chosen = choice.inputs if choice.inputs is not None else kept
            columns = G.extract(list(range(G.rows)), [kept.index(f) for f in chosen])
            inputs = [symbol(f) for f in chosen]
            units = {}
            dropped -= set(chosen)
        numeric = choice.parameters == "numeric"
        fin_parameters = []
        by_name = {fin.name: fin for fin in self.fins}
        for name in choice.fins:
            coefficients = dict(by_name[name].coefficients)
            force = sp.zeros(len(kept), 1)
            for row, f in enumerate(kept):
                if (i := FORCE_NAMES.index(f)) in coefficients:
                    c = coefficients[i]
                    value = sp.Rational(repr(self.values[c])) if numeric else symbol(c)
                    force[row] = value * symbol("u") ** 2
                    fin_parameters += [] if numeric else [symbol(c)]
            columns = columns.row_join(G * force)
            inputs.append(symbol(name))
            units[name] = "rad"
        units.update({c.name: self.units[c.name] for c in fin_parameters})
        G_new = sp.ImmutableMatrix(columns)
        parameters = reduce.ordered_parameters(full.f, G_new, full.E) + tuple(fin_parameters)
        kept_units = tuple((k, v) for k, v in full.units if k not in dropped)
        return full.replace(
            inputs=tuple(inputs), G=G_new, parameters=parameters,
            units=kept_units + tuple(units.items()),
        )  # fmt: skip

    def reduced_equations(self, choice: ModelChoice) -> VehicleEquations:
        """Fossen's equations under the choice's assumptions, DOFs, inputs and disturbances."""
        eq = self.equations(choice)
        for key in ("A1", "A2", "A3", "A4"):
            if key in choice.assumptions:
                eq = ASSUMPTIONS[key](eq)
        if tuple(VELOCITY_NAMES[i] for i in eq.dofs) != choice.dofs:
            eq = reduce.select_dofs(choice.dofs)(eq)
        if choice.parameters == "numeric":
            # After the assumptions, which act on the symbols (A4 sets r_G = 0 whatever its
            # value); decimal text -> exact rationals, so that the derivation adds no rounding.
            exact = {symbol(k): sp.Rational(repr(v)) for k, v in self.values.items()}
            eq = eq.substitute(exact, "parameters substituted")
        kept_forces = [FORCE_NAMES[VELOCITY_NAMES.index(d)] for d in choice.dofs]
        kept_env = [ENVIRONMENT_NAMES[VELOCITY_NAMES.index(d)] for d in choice.dofs]
        return reduce.apply(
            eq,
            reduce.actuate(choice.inputs if choice.inputs is not None else kept_forces),
            reduce.disturb(choice.disturbances if choice.disturbances is not None else kept_env),
        )

    def _thruster_inputs(self, model: Model) -> Model:
        """The model with the thruster forces f as inputs: G u with u = tau_kept = T_kept f.

        The rows of T for dropped DOFs go with their equations (A3 drops the roll moment too).
        """
        T = self.allocation_matrix()
        rows = [FORCE_NAMES.index(s.name) for s in model.inputs]
        forces = tuple(symbol(t.name) for t in self.thrusters)
        force_units = {t.name: "N" for t in self.thrusters}
        taus = {s.name for s in model.inputs}
        units = tuple((k, v) for k, v in model.units if k not in taus)
        return model.replace(
            inputs=forces,
            G=sp.ImmutableMatrix(sp.Matrix(model.G) * T.extract(rows, list(range(T.cols)))),
            units=units + tuple(force_units.items()),
        )

    def parameter_set(self, model: str | None = None) -> ParameterSet:
        """The file's values as a parameter set (what ``--params FILE`` gives); with ``model``,
        that model's, its overrides applied (``--params FILE#MODEL``)."""
        fins = frozenset(c for fin in self.fins for _, c in fin.coefficients)
        if model is not None and (choice := self._choice(model)).overrides:
            pset = self.overridden(choice).parameter_set()  # a dropped fin term: still optional
            return dc_replace(pset, name=f"{self.name}#{model}", source=f"{self.path}#{model}",
                              optional=fins | pset.optional)  # fmt: skip
        values, units = dict(self.values), dict(self.units)
        # A model in a current takes V_c, beta_c (, alpha_c) through p; the file's set gives
        # still water, so that a value is known until --current or a scenario sets one.
        current = {s.name for c in self.models if c.current for s in current_parameters(c.current)}
        values.update({n: 0.0 for n in sorted(current)})
        units.update({n: UNITS[n] for n in current})
        return ParameterSet(
            name=self.name, source=str(self.path), values=values, units=units,
            path=self.path, optional=fins | current, lines=dict(self.lines),
        )  # fmt: skip

    def _choice(self, name: str | None) -> ModelChoice:
        if name is None:
            return self.models[0]
        for choice in self.models:
            if choice.name == name:
                return choice
        known = ", ".join(c.name for c in self.models)
        raise ModelgenError(f"{self.path}: no model {name!r}; the file defines {known}")


# -- public API -----------------------------------------------------------------------------------
def read_vehicle(path: str | Path, allow_unphysical: bool = False) -> Vehicle:
    """Read and check a vehicle file; any mistake is a one-line ModelgenError naming file and key.

    ``allow_unphysical`` turns a mass matrix that is not positive definite into a warning. A
    vehicle out of trim at rest (:func:`trim_findings`) is a :class:`TrimWarning` per finding,
    or an error if the file declares ``[vehicle] trimmed = true``.
    """
    path = Path(path)
    text = read_text(path)
    reader = _Reader(path, parse_toml(path, text), toml_key_lines(text))
    vehicle = reader.vehicle(allow_unphysical)
    reader.check_trim(vehicle)
    return vehicle


#: The trim warnings this process has given (each is given once).
_TRIM_WARNED: set[str] = set()


class TrimWarning(UserWarning):
    """A vehicle file whose restoring forces are not zero at rest (see :func:`trim_findings`)."""


@dataclass(frozen=True)
class TrimFinding:
    """A non-zero entry of g(0) at rest: which force, its formula, g(0)'s entry (the net force
    on the vehicle is minus it), its unit, the key to look at and a hint."""

    force: str
    formula: str
    g0: float
    unit: str
    key: str
    hint: str

    def message(self) -> str:
        """The net force at rest and g(0)'s entry, with the hint."""
        return (f"net {self.force} = {self.formula} = {-self.g0:.6g} {self.unit} "
                f"(g(0) has {self.g0:.6g}; {self.hint})")  # fmt: skip


def _differ(a: float, b: float) -> bool:
    """Whether a and b differ beyond the rounding of the file's decimals (relative 1e-9)."""
    return abs(a - b) > 1e-9 * max(abs(a), abs(b))


def trim_findings(values: dict[str, float]) -> list[TrimFinding]:
    """The net forces on the vehicle at rest (eta = 0, nu = 0, tau = 0): the non-zero entries of
    -g(0) (Fossen's restoring forces, :func:`~modelgen.model.fossen.restoring_forces`), that is
    the heave force W - B and the moments of W at r_G against B at r_B.

    ``values`` are a vehicle's parameter values (m, W, B, xg, ..., zb). The signs are the force
    on the vehicle (z down: a positive Z sinks it, a positive M pitches the nose up).
    """
    W, B = values["W"], values["B"]
    xg, yg, xb, yb = (values[k] for k in ("xg", "yg", "xb", "yb"))
    found = []
    if _differ(W, B):
        hint = "W != B: heavier than buoyant, it sinks" if W > B else "W != B: buoyant, it rises"
        found.append(TrimFinding("Z (heave force)", "W - B", B - W, "N", "rigid_body.B", hint))
    # g(0)[3] = -(y_G W - y_B B), g(0)[4] = x_G W - x_B B (phi = theta = 0)
    moments = (("K (roll moment)", "y_G W - y_B B", yg, yb, -1),
               ("M (pitch moment)", "x_B B - x_G W", xg, xb, 1))  # fmt: skip
    for force, formula, g, b, sign in moments:
        if _differ(g * W, b * B):
            axis = formula[0]
            hint = f"{axis}_B != {axis}_G" if _differ(g, b) else "W != B, CG off the origin"
            g0 = sign * (g * W - b * B)
            found.append(TrimFinding(force, formula, g0, "N m", "rigid_body.r_G", hint))
    return found


def load_vehicle(
    path: str | Path, model: str | None = None, allow_unphysical: bool = False
) -> Model:
    """The model ``model`` (default: the first) of the vehicle file at ``path``."""
    return read_vehicle(path, allow_unphysical).model(model)


def is_vehicle_file(path: str | Path) -> bool:
    """Whether ``path`` is a TOML file that reads as a vehicle file (it has [rigid_body])."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return "rigid_body" in data


# -- reading --------------------------------------------------------------------------------------
def _smallest_eigenvalue(A: np.ndarray, at: Where, what: str) -> float:
    """The smallest eigenvalue of the symmetric part of ``A``; an error naming ``what`` when
    the values overflow it (entries near the largest double: LAPACK does not converge on
    infinities)."""
    with np.errstate(all="ignore"):
        S = A / 2 + A.T / 2
        if np.all(np.isfinite(S)):
            try:
                smallest = float(np.min(np.linalg.eigvalsh(S)))
            except np.linalg.LinAlgError:
                smallest = math.nan
            if math.isfinite(smallest):
                return smallest
    raise at.error(f"{what} overflows at these values (an entry or an eigenvalue is beyond "
                   "the largest double): use smaller units")  # fmt: skip


class _Reader:
    """Walks the parsed TOML, checking every key, shape, unit and physical property."""

    def __init__(self, path: Path, data: dict[str, Any], lines: dict[tuple[str, ...], int]):
        self.path, self.data, self.lines = path, data, lines
        #: parameter name -> the key that gives its value (for build errors naming the line)
        self.origins: dict[str, tuple[str, ...]] = {}
        #: ``[constants]``: name -> exact value, what the file's expressions may use
        self.constants: dict[str, sp.Expr] = {}

    def at(self, *key: str) -> Where:
        line = 0
        for depth in range(len(key), 0, -1):  # the key itself, else its nearest parent
            line = self.lines.get(tuple(key[:depth]), 0)
            if line:
                break
        return Where(self.path, ".".join(key), line)

    def table(self, *key: str) -> dict[str, Any]:
        value: Any = self.data
        for k in key:
            value = value.get(k, {}) if isinstance(value, dict) else None
        if not isinstance(value, dict):
            raise self.at(*key).error("must be a table")
        return value

    def check_keys(self, key: tuple[str, ...], allowed: Sequence[str], required=()) -> None:
        table = self.table(*key) if key else self.data
        for k in table:
            if k not in allowed:
                raise self.at(*key, k).error(f"unknown key; allowed: {', '.join(allowed)}")
        for k in required:
            if k not in table:
                where = self.at(*key) if key else Where(self.path, k, 0)
                raise where.error(f"missing required key {k!r}")

    def vehicle(self, allow_unphysical: bool) -> Vehicle:
        self.check_keys((), tuple(_SECTIONS), tuple(_REQUIRED))
        for section, keys in _SECTIONS.items():
            if keys and section in self.data:  # (thrusters and models: one sub-table each)
                self.check_keys((section,), keys, _REQUIRED.get(section, ()))
        if "constants" in self.data:
            self.constants = read_constants(self.table("constants"),
                                            lambda key: self.at("constants", key))  # fmt: skip
        values: dict[str, float] = {}
        M_RB = self.rigid_body(values)
        M_A = self.added_mass(values)
        D = self.damping(values)
        self.check_positive_definite(M_RB, M_A, values, allow_unphysical)
        units = {n: UNITS[n] for n in values}
        thrusters = self.thrusters()
        fins = self.fins(values, units, {t.name for t in thrusters})
        ranges = self.ranges({t.name for t in thrusters} | {f.name for f in fins})
        info = self.table("vehicle")
        name = self.string(info, "vehicle", "name")
        models = self.models(name, values, units)
        for choice in models:
            if choice.overrides:
                self.check_overrides(choice, M_RB, M_A, values, allow_unphysical)
        if not name.isidentifier():
            raise self.at("vehicle", "name").error(f"{name!r} must be a letter followed by "
                                                   "letters, digits or underscores")  # fmt: skip
        return Vehicle(
            name=name,
            description=self.string(info, "vehicle", "description", ""),
            reference=self.string(info, "vehicle", "reference", ""),
            path=self.path,
            M_RB=sp.ImmutableMatrix(M_RB),
            M_A=sp.ImmutableMatrix(M_A),
            D=sp.ImmutableMatrix(D),
            values=values,
            units=units,
            models=models,
            thrusters=thrusters,
            fins=fins,
            ranges=ranges,
            lines={n: self.line_of(n) for n in values},
        )

    def check_trim(self, vehicle: Vehicle) -> None:
        """Warn (stderr, one line each) of every :func:`trim_findings` entry; with
        ``[vehicle] trimmed = true`` the first is an error naming its key (all in one line)."""
        trimmed = self.table("vehicle").get("trimmed", False)
        if not isinstance(trimmed, bool):
            raise self.at("vehicle", "trimmed").error("must be true or false")
        found = trim_findings(vehicle.values)
        if found and trimmed:
            rest = "; ".join(f.message() for f in found)
            raise self.at(*found[0].key.split(".")).error(
                f"[vehicle] trimmed = true, but out of trim at rest: {rest}"
            )
        for f in found:
            loc = self.at(*f.key.split("."))
            text = f"{loc.path}:{loc.line}: {loc.key}: out of trim at rest: {f.message()}"
            # once per process: a command reads its file more than once, and the registry that
            # would deduplicate is reset whenever a catch_warnings block changes the filters
            if text not in _TRIM_WARNED:
                _TRIM_WARNED.add(text)
                warnings.warn(text, TrimWarning, 2)

    def line_of(self, name: str) -> tuple[int, str]:
        """(line, dotted key) of the entry that gives parameter ``name``."""
        where = self.at(*self.origins.get(name, ()))
        return where.line, where.key

    def ranges(self, actuators: set[str]) -> tuple[tuple[str, float, float], ...]:
        """``[ranges]``: a state (in any frame), force, disturbance, thruster or fin name."""
        if "ranges" not in self.data:
            return ()
        rates = [f"{n}dot" for n in POSITION_NAMES]
        allowed = [*POSITION_NAMES, *rates, *VELOCITY_NAMES, *FORCE_NAMES, *ENVIRONMENT_NAMES,
                   *sorted(actuators)]  # fmt: skip
        return read_ranges(self.table("ranges"), allowed, lambda key: self.at("ranges", key))

    def string(self, table: dict, section: str | tuple[str, ...], key: str,
               default: str | None = None) -> str:  # fmt: skip
        """``table[key]`` as a string; ``section`` is the table's name or key path (its line
        is the error's)."""
        path = (section,) if isinstance(section, str) else section
        if key not in table:
            if default is None:
                raise self.at(*path).error(f"missing required key {key!r}")
            return default
        if not isinstance(table[key], str):
            raise self.at(*path, key).error("must be a string")
        return table[key]

    # -- quantities: { value = ..., unit = "..." } --------------------------------------------
    def quantity(
        self,
        section: str | tuple[str, ...],
        key: str,
        shape: tuple[int, ...],
        units,
        extra: Sequence[str] = (),
    ) -> np.ndarray:
        """The value of ``section.key`` as an array of ``shape``, its unit(s) checked.

        ``section`` is a table name or a path of them (``("thrusters", "T1")``); ``units`` is
        the expected unit, or a tuple of them (one per block or entry); ``extra`` names further
        keys the entry may have.
        """
        path = (section,) if isinstance(section, str) else section
        at = self.at(*path, key)
        entry = self.table(*path)[key]
        if not isinstance(entry, dict) or "value" not in entry or "unit" not in entry:
            raise at.error('must be { value = ..., unit = "..." }')
        allowed = (*_QUANTITY_KEYS, *extra)
        for k in entry:
            if k not in allowed:
                raise self.at(*path, key, k).error(f"unknown key; allowed: {', '.join(allowed)}")
        factors = self.check_units(entry["unit"], units, at)
        return self.array(entry["value"], shape, at, factors)

    def array(
        self,
        raw: object,
        shape: tuple[int, ...],
        at: Where,
        factors: Sequence[sp.Expr] = (sp.Integer(1),),
        index: tuple[int, ...] = (),
    ) -> np.ndarray:
        """``raw`` as an array of ``shape``: each entry a number or an expression (of the file's
        constants), times its unit's exact factor to SI (``factors``: one per unit given, see
        :func:`_unit_slot`), rounded to a double once."""

        def bad(what: str) -> ModelgenError:
            want = "x".join(map(str, shape)) if shape else "a number"
            return at.error(f"must be {want}{' matrix' if len(shape) == 2 else ''}, got {what}")

        if not shape:
            if isinstance(raw, bool) or not isinstance(raw, int | float | str):
                raise bad(type(raw).__name__)
            factor = factors[_unit_slot(len(factors), index)]
            return np.array(finite(exact_value(raw, self.constants, at) * factor, at, raw))
        if not isinstance(raw, list) or len(raw) != shape[0]:
            raise bad(f"{len(raw)} rows" if isinstance(raw, list) else type(raw).__name__)
        return np.array([self.array(r, shape[1:], at, factors, (*index, i))
                         for i, r in enumerate(raw)], dtype=float)  # fmt: skip

    def check_units(self, given: object, expected, at: Where) -> list[sp.Expr]:
        """The exact factors from the units ``given`` (one, or a list: per block or entry) to
        the SI units ``expected``, each read by pint and checked by dimension."""
        expected = (expected,) if isinstance(expected, str) else tuple(expected)
        if len(expected) == 1 and isinstance(given, str):
            given = [given]
        if not isinstance(given, list) or len(given) != len(expected):
            want = f'"{expected[0]}"' if len(expected) == 1 else f"a list of {len(expected)}"
            raise at.error(f"unit must be {want}, got {given!r}")
        try:
            return [conversion(got, want) for got, want in zip(given, expected, strict=True)]
        except InvalidValue as err:
            raise at.error(str(err)) from None

    # -- the sections -------------------------------------------------------------------------
    def rigid_body(self, values: dict[str, float]) -> sp.Matrix:
        """M_RB (Fossen 2011, eq. 3.44) in the parameters m, r_G, I_o; fills ``values``."""
        q = self.quantity
        m = float(q("rigid_body", "m", (), "kg"))
        if m <= 0:
            raise self.at("rigid_body", "m").error(f"mass must be > 0, got {m:g}")
        rG = q("rigid_body", "r_G", (3,), "m")
        rB = q("rigid_body", "r_B", (3,), "m")
        values.update(m=m, **dict(zip(("xg", "yg", "zg"), map(float, rG), strict=True)))
        values.update(dict(zip(("xb", "yb", "zb"), map(float, rB), strict=True)))
        for key in ("W", "B"):
            values[key] = float(q("rigid_body", key, (), "N"))
            if values[key] < 0:
                raise self.at("rigid_body", key).error(f"must be >= 0, got {values[key]:g}")
        I_o = self.inertia_about_origin(m, rG)
        values.update(Ix=I_o[0, 0], Iy=I_o[1, 1], Iz=I_o[2, 2])
        # Fossen's convention: I_o = [[Ix, -Ixy, -Ixz], [-Ixy, Iy, -Iyz], [-Ixz, -Iyz, Iz]].
        values.update(Ixy=-I_o[0, 1], Ixz=-I_o[0, 2], Iyz=-I_o[1, 2])
        values.update({k: float(v) + 0.0 for k, v in values.items()})  # + 0.0: no -0.0
        for keys, names in ((("m",), ("m",)), (("r_G",), ("xg", "yg", "zg")),
                            (("r_B",), ("xb", "yb", "zb")), (("W",), ("W",)), (("B",), ("B",)),
                            (("inertia",), ("Ix", "Iy", "Iz", "Ixy", "Ixz", "Iyz"))):  # fmt: skip
            self.origins.update({n: ("rigid_body", *keys) for n in names})
        return rigid_body_mass()

    def inertia_about_origin(self, m: float, rG: np.ndarray) -> np.ndarray:
        """I_o from the file's tensor, moved from the CG by Huygens-Steiner if ``about = "cg"``
        (Fossen 2011, eq. 3.37: I_o = I_g - m S(r_G)^2)."""
        at = self.at("rigid_body", "inertia")
        inertia = self.quantity("rigid_body", "inertia", (3, 3), "kg m^2", extra=("about",))
        about = self.table("rigid_body")["inertia"].get("about")
        if about not in ("origin", "cg"):
            raise at.error(f'needs about = "origin" or about = "cg", got {about!r}')
        self.check_symmetric(inertia, at)
        if about == "cg":
            S = np.array(skew(rG).tolist(), dtype=float)
            with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below
                inertia = inertia - m * S @ S
        if _smallest_eigenvalue(inertia, at, "the inertia tensor about the origin") <= 0:
            raise at.error("the inertia tensor must be positive definite")
        return inertia

    def one_of(self, section: str, keys: tuple[str, str]) -> str:
        """The one of ``keys`` that ``section`` gives (a matrix or its SNAME derivatives)."""
        given = [k for k in keys if k in self.table(section)]
        if len(given) != 1:
            what = "gives both" if given else "needs one of"
            raise self.at(section).error(f"{what} {keys[0]} and {keys[1]}")
        return given[0]

    def added_mass(self, values: dict[str, float]) -> sp.Matrix:
        """M_A: diagonal entries always parameters, off-diagonal ones when non-zero."""
        at = self.at("added_mass", "M_A")
        if self.one_of("added_mass", ("M_A", "derivatives")) == "M_A":
            MA = self.quantity("added_mass", "M_A", (6, 6), ADDED_MASS_UNITS)
            self.check_symmetric(MA, at)
        else:
            MA = self.added_mass_derivatives()
        out = sp.zeros(6, 6)
        given_by = ("added_mass", "M_A" if "M_A" in self.table("added_mass") else "derivatives")
        for i in range(6):
            for j in range(i, 6):
                if i == j or MA[i, j] != 0:
                    name = added_mass_name(i, j)
                    self.origins.setdefault(name, given_by)
                    values[name] = -float(MA[i, j]) + 0.0  # SNAME: -X_udot, ...; no -0.0
                    out[i, j] = out[j, i] = -symbol(name)
        return out

    def derivatives(self, section: str) -> dict[str, Any]:
        table = self.table(section).get("derivatives")
        if not isinstance(table, dict) or not table:
            raise self.at(section, "derivatives").error("must be a table of SNAME derivatives")
        return table

    def added_mass_derivatives(self) -> np.ndarray:
        """M_A from ``[added_mass.derivatives]``: M_A[i][j] = -(force i)_(velocity j dot).

        M_A is symmetric, so Y_rdot also gives M_A[5][1]; N_vdot, if given too, must equal it.
        """
        key = ("added_mass", "derivatives")
        MA, given = np.zeros((6, 6)), {}
        for name in self.derivatives("added_mass"):
            match = _ADDED_MASS_RE.fullmatch(name)
            if not match:
                raise self.at(*key, name).error(
                    "not an added-mass derivative: write force (X Y Z K M N), '_', velocity "
                    "(u v w p q r) and 'dot', e.g. X_udot or Y_rdot"
                )
            i, j = FORCE_NAMES.index(match[1]), VELOCITY_NAMES.index(match[2])
            unit = derivative_unit(i, j, acceleration=True)
            value = float(self.quantity(key, name, (), unit))
            other = f"{FORCE_NAMES[j]}_{VELOCITY_NAMES[i]}dot"
            if other in given and abs(given[other] - value) > 1e-12 * max(1, abs(value)):
                raise self.at(*key, name).error(
                    f"M_A must be symmetric: {name} = {value:g} but {other} = {given[other]:g}"
                )
            given[name] = value
            MA[i, j] = MA[j, i] = -value
            self.origins.setdefault(added_mass_name(min(i, j), max(i, j)), (*key, name))
        return MA

    def damping(self, values: dict[str, float]) -> sp.Matrix:
        """D(nu) = D_l + the quadratic terms (Fossen 2011, eqs. 6.59-6.62), from the matrices or
        from ``[damping.derivatives]``; D(nu) nu is then minus the hydrodynamic force."""
        table = self.table("damping")
        if "D_l" not in table and "derivatives" not in table:
            raise self.at("damping").error("needs D_l or derivatives")
        DL = np.zeros((6, 6))
        if "D_l" in table:
            DL = self.quantity("damping", "D_l", (6, 6), DAMPING_UNITS)
        quadratic = self.quadratic_matrix() if "quadratic" in table else {}
        if "derivatives" in table:
            self.damping_derivatives(DL, quadratic, linear_given="D_l" in table)
        out = sp.zeros(6, 6)
        for i in range(6):
            for j in range(6):
                if i == j or DL[i, j] != 0:
                    name = damping_name(i, j)
                    self.origins.setdefault(name, ("damping", "D_l") if "D_l" in table
                                            else ("damping", "derivatives"))  # fmt: skip
                    values[name] = -float(DL[i, j]) + 0.0  # no -0.0
                    out[i, j] = -symbol(name)
        for (i, j, k, absolute), coefficient in quadratic.items():
            name = quadratic_name(i, j, k, absolute)
            self.origins.setdefault(name, ("damping", "quadratic"))
            values[name] = coefficient
            if absolute:  # coefficient * nu_j |nu_k|
                out[i, j] -= symbol(name) * sp.Abs(symbol(VELOCITY_NAMES[k]))
            else:  # coefficient * nu_j nu_k, put in the column of the later velocity
                first, second = sorted((j, k))
                out[i, second] -= symbol(name) * symbol(VELOCITY_NAMES[first])
        return out

    def quadratic_matrix(self) -> Quadratic:
        """``quadratic``: 6 coefficients d_i of d_i |nu_i| nu_i, or a 6x6 table whose [i][j] is
        minus force i's coefficient of nu_j |nu_j| (its diagonal always kept)."""
        raw = self.table("damping")["quadratic"]
        value = raw.get("value") if isinstance(raw, dict) else None
        if isinstance(value, list) and value and isinstance(value[0], list):
            units = ("kg/m", "kg m", "kg", "kg m^2")  # the blocks tt, tr, rt, rr
            Q = self.quantity("damping", "quadratic", (6, 6), units)
            return {(i, j, j, True): -float(Q[i, j]) + 0.0
                    for i in range(6) for j in range(6) if i == j or Q[i, j] != 0}  # fmt: skip
        units = ("kg/m",) * 3 + ("kg m^2",) * 3
        quad = self.quantity("damping", "quadratic", (6,), units)
        return {(k, k, k, True): -float(quad[k]) + 0.0 for k in range(6)}

    def damping_derivatives(self, DL: np.ndarray, quadratic: Quadratic, linear_given: bool):
        """Fill D_l (D_l[i][j] = -X_u, ...) and the quadratic terms from the SNAME derivatives
        X_u (linear), X_u|u| or Y_v|r| or Y_|r|v (nu_j |nu_k|), and Y_uv (the product u v)."""
        key = ("damping", "derivatives")
        seen: dict[str, str] = {}
        for name in self.derivatives("damping"):
            term, unit = self.damping_term(name)
            value = float(self.quantity(key, name, (), unit))
            i, j, k, absolute = term
            canonical = damping_name(i, j) if k < 0 else quadratic_name(i, j, k, absolute)
            if canonical in seen:
                raise self.at(*key, name).error(f"the same term as {seen[canonical]}")
            seen[canonical] = name
            self.origins[canonical] = (*key, name)
            if k < 0:
                if linear_given:
                    raise self.at(*key, name).error(
                        "a linear derivative besides damping.D_l: give D_l one way"
                    )
                DL[i, j] = -value
            elif (i, j, k, absolute) in quadratic or (i, k, j, absolute) in quadratic:
                raise self.at(*key, name).error("also given by damping.quadratic")
            else:
                quadratic[(i, j, k, absolute)] = value

    def damping_term(self, name: str) -> tuple[tuple[int, int, int, bool], str]:
        """(force i, velocity j, velocity k or -1 if linear, |nu_k|?) of a derivative, its unit."""
        force, vel = FORCE_NAMES.index, VELOCITY_NAMES.index
        if match := _LINEAR_RE.fullmatch(name):
            i, j = force(match[1]), vel(match[2])
            return (i, j, -1, False), derivative_unit(i, j)
        if (match := _ABS_RE.fullmatch(name)) or (match := _ABS_FIRST_RE.fullmatch(name)):
            i, a, b = force(match[1]), vel(match[2]), vel(match[3])
            j, k = (a, b) if _ABS_RE.fullmatch(name) else (b, a)
            return (i, j, k, True), derivative_unit(i, j, k)
        if (match := _PRODUCT_RE.fullmatch(name)) and match[2] != match[3]:
            i, j, k = force(match[1]), vel(match[2]), vel(match[3])
            return (i, j, k, False), derivative_unit(i, j, k)
        at = self.at("damping", "derivatives", name)
        if match:
            raise at.error(f"{name} would be a square; write {match[1]}_{match[2]}|{match[2]}| "
                           f"for {match[2]}|{match[2]}|")  # fmt: skip
        raise at.error(
            "not a damping derivative: write force (X Y Z K M N), '_' and velocity (u v w p q r) "
            "as in X_u, X_u|u|, Y_v|r| or Y_uv"
        )

    def check_symmetric(self, A: np.ndarray, at: Where) -> None:
        i, j = np.unravel_index(np.argmax(np.abs(A - A.T)), A.shape)
        if abs(A[i, j] - A[j, i]) > 1e-12 * max(1.0, float(np.max(np.abs(A)))):
            raise at.error(
                f"must be symmetric: entry [{i}][{j}] = {A[i, j]:g} but [{j}][{i}] = {A[j, i]:g}"
            )

    def check_positive_definite(
        self,
        M_RB: sp.Matrix,
        M_A: sp.Matrix,
        values: dict[str, float],
        allow: bool,
        at: Where | None = None,
    ) -> None:
        """M = M_RB + M_A must be positive definite (kinetic energy > 0 for every motion);
        ``at`` is where a violation is reported (default: added_mass.M_A)."""
        loc = at or self.at("added_mass", "M_A")
        subs = {symbol(k): v for k, v in values.items()}
        M = np.array((M_RB + M_A).xreplace(subs).tolist(), dtype=float)
        smallest = _smallest_eigenvalue(M, loc, "M = M_RB + M_A")
        if smallest > 0:
            return
        message = f"M = M_RB + M_A is not positive definite (smallest eigenvalue {smallest:.6g})"
        if not allow:
            raise loc.error(message + "; pass --allow-unphysical to use it")
        warnings.warn(f"{loc.path}:{loc.line}: {loc.key}: {message}", PhysicalityWarning, 2)

    def fins(self, values: dict[str, float], units: dict[str, str], taken: set[str]):
        """``[fins.NAME]``: a control surface with deflection NAME (rad) whose force in row i
        is c_i u^2 NAME (Prestero's Y_uudr); each c_i becomes the parameter ``Y_uuNAME``."""
        tables = self.data.get("fins", {})
        if not isinstance(tables, dict):
            raise self.at("fins").error("must hold [fins.NAME] tables")
        reserved = {*POSITION_NAMES, *VELOCITY_NAMES, *FORCE_NAMES, *ENVIRONMENT_NAMES, *UNITS}
        out = []
        for name in tables:
            key = ("fins", name)
            self.check_keys(key, _FIN_KEYS)
            if not name.isidentifier() or name in reserved | taken or re.fullmatch(r"t\d+", name):
                raise self.at(*key).error(
                    f"fin name {name!r} must be an identifier that names no state, force, "
                    "parameter or thruster (nor t1, t2, ...: the generated code's temporaries)"
                )
            coefficients = []
            for i, force in enumerate(FORCE_NAMES):
                if force in self.table(*key):
                    parameter = f"{force}_uu{name}"
                    unit = derivative_unit(i, 0, 0)  # force per u^2 rad (rad = 1)
                    values[parameter] = float(self.quantity(key, force, (), unit))
                    self.origins[parameter] = (*key, force)
                    units[parameter] = unit
                    coefficients.append((i, parameter))
            if not coefficients:
                raise self.at(*key).error("gives no force (X, Y, Z, K, M or N)")
            out.append(Fin(name, tuple(coefficients)))
        return tuple(out)

    def thrusters(self) -> tuple[Thruster, ...]:
        tables = self.data.get("thrusters", {})
        if not isinstance(tables, dict):
            raise self.at("thrusters").error("must hold [thrusters.NAME] tables")
        return tuple(self.thruster(name) for name in tables)

    def thruster(self, name: str) -> Thruster:
        key = ("thrusters", name)
        self.check_keys(key, _THRUSTER_KEYS, ("position", "direction"))
        if not name.isidentifier():
            raise self.at(*key).error("a thruster name must be a letter followed by letters, "
                                      "digits or underscores")  # fmt: skip
        if re.fullmatch(r"t\d+", name):
            # The code generator names its temporaries t1, t2, ... (codegen/program.py), and an
            # input of that name would be shadowed in the generated C.
            raise self.at(*key).error(f"thruster name {name!r} clashes with the generated "
                                      "code's temporaries t1, t2, ...; choose another")  # fmt: skip
        position = self.quantity(key, "position", (3,), "m")
        at = self.at(*key, "direction")
        direction = self.array(self.table(*key)["direction"], (3,), at)
        norm = float(np.linalg.norm(direction))
        if abs(norm - 1) > 1e-9:
            raise at.error(f"must be a unit vector, got length {norm:.6g}")
        return Thruster(name, tuple(map(float, position)), tuple(map(float, direction)))

    # -- the reductions -----------------------------------------------------------------------
    def models(self, vehicle_name: str, values: dict[str, float], units: dict[str, str]
               ) -> tuple[ModelChoice, ...]:  # fmt: skip
        tables = self.data.get("models")
        if tables is None:
            return (ModelChoice(name=vehicle_name),)
        if not isinstance(tables, dict) or not tables:
            raise self.at("models").error("must hold at least one [models.NAME] table")
        return tuple(self.model_choice(name, values, units) for name in tables)

    def overrides(self, key: tuple[str, ...], values: dict[str, float], units: dict[str, str]
                  ) -> tuple[Override, ...]:  # fmt: skip
        """``[models.NAME.overrides]``: parameter = number, expression or ``{ value = ...,
        unit = "..." }`` (a bare number is in the parameter's SI unit)."""
        if "overrides" not in self.table(*key):
            return ()
        key = (*key, "overrides")
        out = []
        for name, raw in self.table(*key).items():
            at = self.at(*key, name)
            if name not in values:
                close = difflib.get_close_matches(name, sorted(values), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise at.error(f"{name!r} is not a parameter of this vehicle{hint}; an override "
                               "changes a value the file gives (a structural zero cannot be "
                               "given one here)")  # fmt: skip
            if isinstance(raw, dict):
                value = float(self.quantity(key, name, (), units[name]))
            else:
                value = float(self.array(raw, (), at)) + 0.0  # no -0.0
            out.append(Override(name, value, at.line, at.key))
        return tuple(out)

    def check_overrides(self, choice: ModelChoice, M_RB: sp.Matrix, M_A: sp.Matrix,
                        values: dict[str, float], allow: bool) -> None:  # fmt: skip
        """A model's overridden values pass the file's checks: m > 0, W and B >= 0, and
        M = M_RB + M_A positive definite."""
        new = {**values, **{o.name: o.value for o in choice.overrides}}
        at = self.at("models", choice.name, "overrides")
        for o in choice.overrides:
            if o.name == "m" and o.value <= 0:
                raise self.at("models", choice.name, "overrides", "m").error(
                    f"mass must be > 0, got {o.value:g}")  # fmt: skip
            if o.name in ("W", "B") and o.value < 0:
                raise self.at("models", choice.name, "overrides", o.name).error(
                    f"must be >= 0, got {o.value:g}")  # fmt: skip
        self.check_positive_definite(M_RB, M_A, new, allow, at)

    def model_choice(self, name: str, values: dict[str, float], units: dict[str, str]
                     ) -> ModelChoice:  # fmt: skip
        key = ("models", name)
        self.check_keys(key, _MODEL_KEYS)
        table = self.table(*key)
        if not name.isidentifier():
            raise self.at(*key).error("a model name must be a letter followed by letters, "
                                      "digits or underscores")  # fmt: skip
        assumptions = self.names(key, "assumptions", tuple(ASSUMPTIONS), ())
        default_dofs = ("u", "v", "w", "r") if "A3" in assumptions else VELOCITY_NAMES
        dofs = self.names(key, "dofs", VELOCITY_NAMES, default_dofs)
        for a in assumptions:
            for dof in _REMOVES.get(a, ()):
                if dof in dofs:
                    raise self.at(*key, "dofs").error(
                        f"keeps {dof}, which assumption {a} sets to zero"
                    )
        frame = self.choose(key, "frame", FRAMES)
        kept_forces = [FORCE_NAMES[VELOCITY_NAMES.index(d)] for d in dofs]
        kept_env = [ENVIRONMENT_NAMES[VELOCITY_NAMES.index(d)] for d in dofs]
        return ModelChoice(
            name=name,
            description=self.string(table, key, "description", ""),
            dofs=tuple(d for d in VELOCITY_NAMES if d in dofs),
            assumptions=assumptions,
            frame=frame,
            inputs=self.names(key, "inputs", kept_forces, None),
            disturbances=self.names(key, "disturbances", kept_env, None),
            parameters=self.choose(key, "parameters", PARAMETER_MODES),
            thrusters=self.thruster_flag(key),
            fins=self.fin_choice(key, dofs, frame),
            overrides=self.overrides(key, values, units),
            current=self.current_choice(key, dofs, frame),
            coriolis=self.coriolis_choice(key),
        )

    def current_choice(self, key: tuple[str, ...], dofs, frame: str) -> str | None:
        """``current_model``: general or horizontal (modelgen.model.current), or still water."""
        table = self.table(*key)
        if "current_model" not in table:
            return None
        form = self.choose(key, "current_model", CURRENT_MODELS)
        at = self.at(*key, "current_model")
        if self.table(*key).get("fins"):
            raise at.error("fins under a current need the fin's relative speed, not modelled "
                           "yet (issue 33, item 4): drop fins or the current")  # fmt: skip
        frozen = {ETA[i]: 0 for i in range(3, 6) if VELOCITY_NAMES[i] not in dofs}
        used = body_current(form).xreplace(frozen).free_symbols
        if frame == "body" and (needs := [s for s in ETA[3:] if s in used]):
            raise at.error(f"the current's body-frame velocity depends on "
                           f"{', '.join(map(str, needs))}, which a body-frame model has not as "
                           "a state: use frame position-velocity or earth")  # fmt: skip
        return form

    def coriolis_choice(self, key: tuple[str, ...]) -> Coriolis:
        """``coriolis``: full, rigid-body, none, or a list of [row, column] C_A entries to drop."""
        raw = self.table(*key).get("coriolis", "full")
        at = self.at(*key, "coriolis")
        if isinstance(raw, str):
            if raw not in CORIOLIS_CHOICES:
                raise at.error(f"must be one of {', '.join(CORIOLIS_CHOICES)} or a list of "
                               f"[row, column] C_A entries, got {raw!r}")  # fmt: skip
            return raw
        ok = isinstance(raw, list) and raw and all(
            isinstance(e, list) and len(e) == 2
            and all(isinstance(k, int) and not isinstance(k, bool) and 0 <= k < 6 for k in e)
            for e in raw
        )  # fmt: skip
        if not ok:
            raise at.error("a list of C_A entries is [[row, column], ...], 0-based indices 0..5")
        entries = tuple((i, j) for i, j in raw)
        if len(set(entries)) != len(entries):
            raise at.error("names an entry twice")
        return entries

    def fin_choice(self, key: tuple[str, ...], dofs, frame: str) -> tuple[str, ...]:
        names = self.names(key, "fins", tuple(self.data.get("fins", {})), ())
        if names and "u" not in dofs:
            raise self.at(*key, "fins").error("a fin's force needs the surge speed u: keep u")
        if names and frame == "earth":
            raise self.at(*key, "fins").error("fins need u as a state: frame body or "
                                              "position-velocity")  # fmt: skip
        return names

    def thruster_flag(self, key: tuple[str, ...]) -> bool:
        table = self.table(*key)
        flag = table.get("thrusters", False)
        if not isinstance(flag, bool):
            raise self.at(*key, "thrusters").error("must be true or false")
        if flag and "inputs" in table:
            raise self.at(*key, "inputs").error("with thrusters = true the inputs are the "
                                                "thruster forces; drop inputs")  # fmt: skip
        if flag and not self.data.get("thrusters"):
            raise self.at(*key, "thrusters").error("the file has no [thrusters.NAME] tables")
        return flag

    def choose(self, key: tuple[str, ...], item: str, allowed: Sequence[str]) -> str:
        value = self.table(*key).get(item, allowed[0])
        if value not in allowed:
            raise self.at(*key, item).error(f"must be one of {', '.join(allowed)}, got {value!r}")
        return value

    def names(self, key: tuple[str, ...], item: str, allowed: Sequence[str], default):
        table = self.table(*key)
        if item not in table:
            return default
        raw = table[item]
        at = self.at(*key, item)
        if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
            raise at.error("must be a list of names")
        for x in raw:
            if x not in allowed:
                raise at.error(f"{x!r} is not one of {', '.join(allowed)}")
        if len(set(raw)) != len(raw):
            raise at.error("names a value twice")
        return tuple(raw)


def _load_source(reference: str, choice: str | None, allow_unphysical: bool) -> LoadedModel:
    vehicle = read_vehicle(reference, allow_unphysical)  # read once: the model and its values
    return LoadedModel(vehicle.model(choice), vehicle.parameter_set(choice))


register_source(
    ModelSource(
        "vehicle",
        accepts=is_vehicle_file,
        load=_load_source,
        parameter_set=lambda path, choice, allow: read_vehicle(path, allow).parameter_set(choice),
        matrices=lambda path, choice, allow: read_vehicle(path, allow).matrices(choice),
        several_models=True,
    )
)
