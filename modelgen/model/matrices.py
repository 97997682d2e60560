"""Fossen's matrices of a model, M, C(nu), D(nu), g(eta), J(eta) and the allocation, on their own.

They come from the same reduced :class:`~modelgen.model.fossen.VehicleEquations` the model is
derived from (the catalog's reductions, a vehicle file's ``[models.NAME]`` choice), without the
derivation itself (M^-1 and the frame change), which is what makes ``show --matrices`` fast.
The allocation T maps the model's inputs to the generalised forces on the kept DOFs,
tau = T u: a selection of forces, a thruster configuration, or fin columns c u^2.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.fossen import FORCE_NAMES, VehicleEquations

#: The matrices, in print order: key, what it is.
MATRICES: tuple[tuple[str, str], ...] = (
    ("M", "mass M = M_RB + M_A"),
    ("C", "Coriolis-centripetal C(nu) = C_RB(nu) + C_A(nu)"),
    ("D", "damping D(nu)"),
    ("g", "restoring forces g(eta)"),
    ("J", "kinematics J(eta), eta_dot = J(eta) nu"),
    ("T", "allocation T, tau = T u"),
)


@dataclass(frozen=True)
class FossenMatrices:
    """The matrices of one model over its kept DOFs (rows: ``velocities``; g and J in
    ``positions``), with the assumptions that reduced them."""

    model: str
    velocities: tuple[str, ...]
    positions: tuple[str, ...]
    inputs: tuple[str, ...]
    matrices: tuple[tuple[str, sp.ImmutableMatrix], ...]
    assumptions: tuple[str, ...] = ()
    #: the parameter set that gives the model's default values (as Model.default_parameter_set)
    parameter_set: str | None = None
    #: how the model uses them: "position-velocity" (states [eta, nu]), "body" (states nu: J is
    #: not in it) or "earth" (states eta and eta_dot, through J and its derivative)
    frame: str = "position-velocity"

    def get(self, key: str) -> sp.ImmutableMatrix:
        """One matrix by key (M, C, D, g, J, T)."""
        return dict(self.matrices)[key]

    @property
    def symbols(self) -> dict[str, sp.Symbol]:
        """Every symbol the matrices use, by name (positions, velocities, parameters)."""
        found: set[sp.Symbol] = set()
        for _, mat in self.matrices:
            found |= mat.free_symbols
        return {s.name: s for s in sorted(found, key=lambda s: s.name)}

    def check_point(self, point: Mapping[str, float]) -> None:
        """A ModelgenError naming a point name that is no position or velocity of these."""
        known = {*self.positions, *self.velocities}
        for name in point:
            if name not in known:
                shown = ", ".join(sorted(known))
                raise ModelgenError(f"--at: {name!r} is not a position or velocity of the "
                                    f"matrices of {self.model!r}; known: {shown}")  # fmt: skip

    def at(self, point: Mapping[str, float], values: Mapping[str, float | None]) -> FossenMatrices:
        """The matrices with ``point`` (positions and velocities; others are 0) and the
        parameter ``values`` substituted; a name that is neither is a ModelgenError."""
        self.check_point(point)
        known = {*self.positions, *self.velocities}
        subs = {sp.Symbol(n, real=True): sp.Float(point.get(n, 0.0)) for n in known}
        subs.update({sp.Symbol(k, real=True): sp.Float(v) for k, v in values.items()
                     if v is not None})  # fmt: skip
        return FossenMatrices(
            self.model, self.velocities, self.positions, self.inputs,
            tuple((k, sp.ImmutableMatrix(m.xreplace(subs))) for k, m in self.matrices),
            self.assumptions, self.parameter_set, self.frame,
        )  # fmt: skip

    def numeric(self) -> dict[str, np.ndarray]:
        """Float arrays; a ModelgenError naming the symbols left (parameters without values)."""
        left = sorted(self.symbols)
        if left:
            raise ModelgenError(f"the matrices of {self.model!r} still depend on "
                                f"{', '.join(left)}: give values (--params SET)")  # fmt: skip
        return {k: np.array(m.tolist(), dtype=float).reshape(m.shape) for k, m in self.matrices}


def selection(eq: VehicleEquations) -> sp.ImmutableMatrix:
    """T for generalised forces as inputs: column j is the unit vector of input force j."""
    T = sp.zeros(len(eq.dofs), len(eq.inputs))
    for j, force in enumerate(eq.inputs):
        if force in eq.dofs:
            T[eq.dofs.index(force), j] = 1
    return sp.ImmutableMatrix(T)


def from_equations(
    eq: VehicleEquations,
    model: str,
    allocation: sp.MatrixBase | None = None,
    inputs: tuple[str, ...] | None = None,
    rename: Mapping[str, str] | None = None,
    parameter_set: str | None = None,
    frame: str = "position-velocity",
) -> FossenMatrices:
    """The matrices of reduced equations; ``allocation`` and ``inputs`` default to the acting
    forces; ``rename`` maps symbol names as :func:`~modelgen.model.reduce.rename` does."""
    T = selection(eq) if allocation is None else sp.ImmutableMatrix(allocation)
    names = inputs if inputs is not None else tuple(FORCE_NAMES[i] for i in eq.inputs)
    # under a current, C and D are in nu_r: u_c, v_c, w_c shown as what they are in eta
    nu_c = eq.current_values()
    C, D = eq.C.xreplace(nu_c), eq.D.xreplace(nu_c)
    mats = [("M", eq.M), ("C", C), ("D", D), ("g", eq.g), ("J", eq.J), ("T", T)]
    velocities = tuple(s.name for s in eq.nu)
    positions = tuple(s.name for s in eq.eta)
    if rename:
        table = {sp.Symbol(k, real=True): sp.Symbol(v, real=True) for k, v in rename.items()}
        mats = [(k, m.xreplace(table)) for k, m in mats]
        velocities = tuple(rename.get(n, n) for n in velocities)
        positions = tuple(rename.get(n, n) for n in positions)
        names = tuple(rename.get(n, n) for n in names)
    return FossenMatrices(
        model=model,
        velocities=velocities,
        positions=positions,
        inputs=names,
        matrices=tuple((k, sp.ImmutableMatrix(m)) for k, m in mats),
        assumptions=eq.assumptions,
        parameter_set=parameter_set,
        frame=frame,
    )
