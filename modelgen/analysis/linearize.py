"""Jacobian linearisation of a Model and evaluation at named operating points.

For ``rhs = f(x) + G(x) u + E(x) d`` and ``y = h(x)`` the symbolic Jacobians are

    A = d rhs / dx,   B = d rhs / du,   E = d rhs / dd,   C = d h / dx

(thesis eqs. 3.2 and 4.8 take A^i, B^i, C^i as such Jacobians at operating points). They stay
functions of states, inputs, disturbances and parameters; :func:`linearize` substitutes an
operating point (names not given default to 0) and, optionally, parameter values.

Parameters without a value stay symbolic in the local matrices: :class:`LocalModel` then reports
``is_numeric == False`` and :meth:`LocalModel.numeric` raises a ModelgenError naming them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.model import Model, check_denominators


@dataclass(frozen=True)
class Jacobians:
    """Symbolic Jacobians of a model: A (n x n), B (n x m), E (n x q), C (p x n)."""

    A: sp.ImmutableMatrix
    B: sp.ImmutableMatrix
    E: sp.ImmutableMatrix
    C: sp.ImmutableMatrix


def _jac(expr: sp.MatrixBase, symbols: tuple[sp.Symbol, ...], rows: int) -> sp.ImmutableMatrix:
    if not symbols:
        return sp.ImmutableMatrix.zeros(rows, 0)
    if rows == 0:
        return sp.ImmutableMatrix.zeros(0, len(symbols))
    return sp.ImmutableMatrix(sp.Matrix(expr).jacobian(sp.Matrix(symbols)))


@lru_cache(maxsize=64)
def jacobians(model: Model) -> Jacobians:
    """The symbolic Jacobians of ``model.rhs`` w.r.t. x, u, d and of ``model.h`` w.r.t. x."""
    n = model.n_states
    return Jacobians(
        A=_jac(model.rhs, model.states, n),
        B=_jac(model.rhs, model.inputs, n),
        E=_jac(model.rhs, model.disturbances, n),
        C=_jac(model.h, model.states, model.n_outputs),
    )


def point_symbols(model: Model) -> dict[str, sp.Symbol]:
    """The symbols an operating point may name: states, inputs and disturbances, by name."""
    return {s.name: s for s in (*model.states, *model.inputs, *model.disturbances)}


def parse_assignments(text: str | None, what: str = "--at") -> dict[str, float]:
    """Parse ``"name=value,name=value"`` into a dict (empty or None gives {}).

    A malformed item, an empty or repeated name, or a value that is not a finite number is a
    ModelgenError naming the item.
    """
    out: dict[str, float] = {}
    if not text:
        return out
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        name, eq, value = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise ModelgenError(f"{what}: expected name=value, got {item!r}")
        if name in out:
            raise ModelgenError(f"{what}: {name!r} is given twice")
        try:
            out[name] = float(value)
        except ValueError:
            raise ModelgenError(f"{what}: value of {name!r} is not a number: {value!r}") from None
        if not np.isfinite(out[name]):
            raise ModelgenError(f"{what}: value of {name!r} is not finite: {value!r}")
    return out


def operating_point(model: Model, values: Mapping[str, float] | None = None) -> dict[str, float]:
    """A complete operating point: every state, input and disturbance name with a value.

    Names not given default to 0; a name that is not a state, input or disturbance of the model
    (parameters are set through a parameter set, not here) or a value that is not a finite number
    is a ModelgenError naming it.
    """
    known = point_symbols(model)
    values = dict(values or {})
    for name, value in values.items():
        if name not in known:
            hint = " (it is a parameter: use --params)" if name in model.symbols_by_name else ""
            raise ModelgenError(
                f"model {model.name!r} has no state, input or disturbance named {name!r}{hint}; "
                f"known: {', '.join(known)}"
            )
        if not np.isfinite(float(value)):
            raise ModelgenError(f"operating point: {name} = {value} is not a finite number")
    return {name: float(values.get(name, 0.0)) for name in known}


def resolve_parameter_values(
    model: Model,
    params: str | Mapping[str, float] | None = None,
    allow_unphysical: bool = False,
) -> dict[str, float | None]:
    """Values for every parameter of ``model`` (None where no value is known).

    ``params`` is a parameter-set name or TOML path (through
    ``modelgen.model.params.parameters_for``), a mapping, or None for the model's
    ``default_parameter_set`` (for a user spec: the spec's own values, physically checked like
    any set). Without a set the values are None and the parameters stay symbolic in the
    Jacobians. A model without parameters gives {}.
    """
    if not model.parameters:
        return {}
    if isinstance(params, Mapping):
        values = {str(k): float(v) for k, v in params.items()}
        return {s.name: values.get(s.name) for s in model.parameters}
    from modelgen.model.params import parameters_for

    return dict(parameters_for(model, params, allow_unphysical))


@dataclass(frozen=True)
class LocalModel:
    """A local linear model (A, B, E, C) at an operating point, with the affine offset.

    ``offset = rhs(x0, u0, d0) - A x0 - B u0 - E d0`` so that
    ``A x + B u + E d + offset`` is the first-order Taylor model of rhs at the point;
    the thesis' local models (eqs. 3.2, 4.8) use only ``A x + B u`` and leave the offset in the
    modelling error f~.
    """

    name: str
    point: dict[str, float]
    A: sp.ImmutableMatrix
    B: sp.ImmutableMatrix
    E: sp.ImmutableMatrix
    C: sp.ImmutableMatrix
    offset: sp.ImmutableMatrix
    parameters: dict[str, float] = field(default_factory=dict)
    #: signal names, in the order of the matrices' rows and columns (the model's)
    states: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    disturbances: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()

    @property
    def free_symbols(self) -> set[sp.Symbol]:
        """Symbols left in A, B, E, C or the offset (parameters without values)."""
        out: set[sp.Symbol] = set()
        for m in (self.A, self.B, self.E, self.C, self.offset):
            out |= m.free_symbols
        return out

    @property
    def is_numeric(self) -> bool:
        """True when no symbol (e.g. a parameter without value) remains in the matrices."""
        return not self.free_symbols

    def numeric(self) -> dict[str, np.ndarray]:
        """The matrices as float arrays; ModelgenError naming any symbol left in them."""
        if not self.is_numeric:
            names = ", ".join(sorted(s.name for s in self.free_symbols))
            raise ModelgenError(
                f"local model {self.name!r} still depends on {names}: give parameter values"
            )
        return {
            k: np.array(getattr(self, k).tolist(), dtype=float).reshape(getattr(self, k).shape)
            for k in ("A", "B", "E", "C", "offset")
        }

    def to_json(self) -> dict:
        """``{"point", "A", "B", "E", "C"}`` with float entries (requires numeric matrices)."""
        num = self.numeric()
        return {"point": dict(self.point), **{k: num[k].tolist() for k in ("A", "B", "E", "C")}}

    def to_statespace(self, disturbances: bool = False):
        """The local model as a python-control ``StateSpace`` (``pip install modelgen[control]``).

        ``x' = A x + B u``, ``y = C x`` (D = 0) with the model's state, input and output names;
        with ``disturbances`` the disturbances follow the inputs as further inputs (columns of
        E). The affine offset is left out, as in the thesis' local models (eqs. 3.2, 4.8).
        """
        from modelgen.analysis.control_interop import statespace

        return statespace(self, disturbances)


def linearize(
    model: Model,
    point: Mapping[str, float] | None = None,
    parameters: Mapping[str, float | None] | None = None,
    name: str | None = None,
) -> LocalModel:
    """Jacobian linearisation of ``model`` at ``point`` (names not given are 0).

    ``parameters`` maps parameter names to values; parameters left out (or None) stay
    symbolic, which :attr:`LocalModel.is_numeric` reports.
    """
    full = operating_point(model, point)
    known = {s.name: s for s in model.parameters}
    for pname in parameters or {}:
        if pname not in known:
            raise ModelgenError(f"model {model.name!r} has no parameter {pname!r}")
    # Integer-valued coordinates go in as SymPy Integers: Float(0.0) != 0 and Float(1.0) != 1 in
    # SymPy, and exact entries let TSModel blending recognise entries shared by all local models.
    subs: dict[sp.Symbol, sp.Expr] = {
        sym: sp.Float(full[nm]) if full[nm] != int(full[nm]) else sp.Integer(int(full[nm]))
        for nm, sym in point_symbols(model).items()
    }
    for pname, value in (parameters or {}).items():
        if value is not None:
            subs[known[pname]] = sp.Float(float(value))
    check_denominators((*model.rhs, *model.h), subs, f"model {model.name!r} at this point")
    jac = jacobians(model)

    def ev(m: sp.ImmutableMatrix) -> sp.ImmutableMatrix:
        return sp.ImmutableMatrix(m.xreplace(subs))

    A, B, E, C = (ev(jac.A), ev(jac.B), ev(jac.E), ev(jac.C))
    x0 = sp.ImmutableMatrix([subs[s] for s in model.states])
    u0 = sp.ImmutableMatrix(model.n_inputs, 1, [subs[s] for s in model.inputs])
    d0 = sp.ImmutableMatrix(model.n_disturbances, 1, [subs[s] for s in model.disturbances])
    offset = ev(model.rhs) - A * x0
    if model.n_inputs:
        offset -= B * u0
    if model.n_disturbances:
        offset -= E * d0
    return LocalModel(
        name=name or model.name,
        point=full,
        A=A,
        B=B,
        E=E,
        C=C,
        offset=sp.ImmutableMatrix(offset.applyfunc(sp.expand)),
        parameters={k: float(v) for k, v in (parameters or {}).items() if v is not None},
        states=tuple(s.name for s in model.states),
        inputs=tuple(s.name for s in model.inputs),
        disturbances=tuple(s.name for s in model.disturbances),
        outputs=tuple(model.outputs),
    )
