"""Reductions of Fossen's equations: assumptions A1-A4 (thesis section 2.3), DOF selection, frames.

Each reduction is a named function ``VehicleEquations -> VehicleEquations``; they compose with
:func:`apply`.  :func:`body_frame_model` and :func:`earth_frame_model` turn the reduced equations
into a :class:`~modelgen.model.model.Model`, the latter by the body-to-earth transformation that
gives second-order equations in the kept positions (x, y, z, psi).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace

import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.current import current_needs
from modelgen.model.fossen import (
    CROSS_TERMS,
    CURRENT,
    ENVIRONMENT_NAMES,
    ETA,
    FORCE_NAMES,
    NU,
    QUADRATIC,
    QUADRATIC_CROSS_TERMS,
    SNAME,
    TAU,
    TAU_E,
    UNITS,
    VELOCITY_NAMES,
    P,
    VehicleEquations,
    symbol,
)
from modelgen.model.model import Model, affine_split

Reduction = Callable[[VehicleEquations], VehicleEquations]


def apply(eq: VehicleEquations, *reductions: Reduction) -> VehicleEquations:
    """Apply reductions left to right."""
    for reduction in reductions:
        eq = reduction(eq)
    return eq


def low_speed(eq: VehicleEquations) -> VehicleEquations:
    """A1, relative low speed: quadratic damping is negligible, D(nu) is linear.

    Every term of second order in nu goes, the cross-flow and lift terms of a vehicle file too.
    """
    subs = {s: 0 for s in (*QUADRATIC, *QUADRATIC_CROSS_TERMS)}
    return eq.substitute(subs, "A1 low speed: linear damping")


def three_plane_symmetry(eq: VehicleEquations) -> VehicleEquations:
    """A2, symmetry about the three planes: the products of inertia vanish, M and D diagonal.

    The cross added-mass and damping derivatives (Y_rdot, N_v, ...) vanish too, and so does
    every quadratic term but the six nu_i |nu_i| of force i (N_vv, Y_uv, ...); the catalog's
    model has none, a vehicle file's may.
    """
    subs = {P["Ixy"]: 0, P["Ixz"]: 0, P["Iyz"]: 0}
    subs.update({s: 0 for s in (*CROSS_TERMS, *QUADRATIC_CROSS_TERMS)})
    return eq.substitute(subs, "A2 symmetry about three planes: diagonal M and D")


def origin_at_cg(eq: VehicleEquations) -> VehicleEquations:
    """A4, the body frame sits at the centre of gravity: r_G = 0."""
    return eq.substitute({P["xg"]: 0, P["yg"]: 0, P["zg"]: 0}, "A4 r_G = 0")


def select_dofs(names: Sequence[str], assumption: str | None = None) -> Reduction:
    """Keep only the named body velocities (from u, v, w, p, q, r) and their positions.

    Dropped velocities are zero and dropped angles frozen at zero (body axes level and, when
    yaw is dropped, aligned with the earth axes); the equations of dropped DOFs are discarded.
    """
    unknown = [n for n in names if n not in VELOCITY_NAMES]
    if unknown:
        raise ModelgenError(f"unknown degree(s) of freedom {unknown}; choose from {VELOCITY_NAMES}")

    def reduction(eq: VehicleEquations) -> VehicleEquations:
        keep = tuple(i for i in eq.dofs if VELOCITY_NAMES[i] in names)
        if len(keep) != len(names):
            raise ModelgenError(f"degrees of freedom {list(names)} are not all in {eq.nu}")
        dropped = [i for i in range(6) if i not in keep]
        subs = {NU[i]: 0 for i in dropped}
        subs.update({ETA[i]: 0 for i in dropped if i >= 3})
        reduced = eq.substitute(subs, assumption or f"keep DOFs {', '.join(names)}")
        rows = [eq.dofs.index(i) for i in keep]
        return replace(
            reduced,
            dofs=keep,
            M=reduced.M.extract(rows, rows),
            C=reduced.C.extract(rows, rows),
            D=reduced.D.extract(rows, rows),
            g=reduced.g.extract(rows, [0]),
            J=reduced.J.extract(rows, rows),
            nu_c_dot=None if eq.nu_c_dot is None else reduced.nu_c_dot.extract(rows, [0]),
        )

    reduction.__name__ = f"select_dofs({', '.join(names)})"
    return reduction


#: A3: the aligning moment keeps the vehicle level: phi, theta ~ 0 and p, q dropped.
no_roll_pitch: Reduction = select_dofs(
    ("u", "v", "w", "r"), "A3 roll and pitch neglected: phi = theta = 0, p = q = 0"
)

#: The thesis' four assumptions of section 2.3, in order.
THESIS_ASSUMPTIONS: tuple[Reduction, ...] = (
    low_speed,
    three_plane_symmetry,
    no_roll_pitch,
    origin_at_cg,
)


def actuate(names: Iterable[str]) -> Reduction:
    """Keep only the named generalised forces (from X, Y, Z, K, M, N) as control inputs."""
    names = tuple(names)

    def reduction(eq: VehicleEquations) -> VehicleEquations:
        idx = tuple(FORCE_NAMES.index(n) for n in names)
        return replace(eq, inputs=idx, assumptions=eq.assumptions + (f"inputs {', '.join(names)}",))

    return reduction


def disturb(names: Iterable[str]) -> Reduction:
    """Keep only the named environmental forces (tau_E1 .. tau_E6) as disturbances."""
    names = tuple(names)

    def reduction(eq: VehicleEquations) -> VehicleEquations:
        idx = tuple(ENVIRONMENT_NAMES.index(n) for n in names)
        note = f"disturbances {', '.join(names)}"
        return replace(eq, disturbances=idx, assumptions=eq.assumptions + (note,))

    return reduction


# -- from equations to a Model -----------------------------------------------------------------
def ordered_parameters(*mats: sp.MatrixBase) -> tuple[sp.Symbol, ...]:
    """The Fossen parameters the matrices use, in the catalog's order."""
    used = set().union(*(m.free_symbols for m in mats))
    order = (*SNAME, *QUADRATIC, *CROSS_TERMS, *QUADRATIC_CROSS_TERMS, *CURRENT)
    return tuple(s for s in order if s in used)


def _units(*names: str) -> tuple[tuple[str, str], ...]:
    return tuple((n, UNITS[n]) for n in names if n in UNITS)


def _model_from_rhs(
    eq: VehicleEquations,
    name: str,
    states: tuple[sp.Symbol, ...],
    rhs: sp.Matrix,
    extra_units: dict[str, str] | None = None,
    **meta,
) -> Model:
    """The Model for ``rhs`` over ``states``, with eq's acting inputs and disturbances."""
    inputs = tuple(TAU[i] for i in eq.inputs if i in eq.dofs)
    dist = tuple(TAU_E[i] for i in eq.disturbances if i in eq.dofs)
    f, G, E = affine_split(rhs, states, inputs, dist)
    params = ordered_parameters(f, G, E)
    units = dict(_units(*(s.name for s in (*states, *inputs, *dist, *params))))
    units.update(extra_units or {})
    return Model(
        name=name,
        states=states,
        inputs=inputs,
        disturbances=dist,
        parameters=params,
        f=f,
        G=G,
        E=E,
        h=sp.Matrix(states),
        outputs=tuple(f"y_{s.name}" for s in states),
        units=tuple(units.items()),
        **meta,
    )


def body_frame_model(eq: VehicleEquations, name: str, **meta) -> Model:
    """Body-frame model in the kept velocities: nu_dot = M^-1 (tau + tau_E - C nu - D nu - g).

    Under a current, nu_c depends on the attitude: a body-frame model keeping an angle (a body
    rate whose angle is not frozen) has none as a state, and is refused.
    """
    if needs := current_needs(eq):
        raise ModelgenError(
            f"{name}: the current's body-frame velocity depends on {', '.join(map(str, needs))}, "
            "which a body-frame model has not as a state; use frame position-velocity or earth"
        )
    return _model_from_rhs(eq, name, eq.nu, eq.nu_dot(), **meta)


def position_velocity_model(eq: VehicleEquations, name: str, **meta) -> Model:
    """States [eta; nu]: eta_dot = J(eta) nu plus the body-frame kinetics (eq. 2.5)."""
    rhs = sp.Matrix.vstack(sp.Matrix(eq.J) * sp.Matrix(eq.nu), eq.nu_dot())
    return _model_from_rhs(eq, name, (*eq.eta, *eq.nu), rhs, **meta)


def rate_symbol(position: sp.Symbol) -> sp.Symbol:
    """The earth-frame rate state for a position: x -> xdot, psi -> psidot."""
    return symbol(f"{position.name}dot")


def earth_frame_model(eq: VehicleEquations, name: str, **meta) -> Model:
    """Second-order earth-frame model in the kept positions eta_k (thesis eqs. 2.6-2.13).

    With eta_k_dot = J_k(eta) nu_k and J_k invertible, nu_k = J_k^-1 eta_k_dot and
    eta_k_ddot = J_k nu_k_dot + (d/dt J_k) nu_k; the states are [eta_k, eta_k_dot].
    """
    eta = eq.eta
    rates = tuple(rate_symbol(s) for s in eta)
    J = sp.Matrix(eq.J)
    if J.free_symbols - set(eta):
        raise ModelgenError("J(eta) depends on dropped states; apply the reductions first")
    Jinv = J.inv().applyfunc(sp.trigsimp)
    nu_of_rates = dict(zip(eq.nu, list(Jinv * sp.Matrix(rates)), strict=True))
    nu_dot = eq.nu_dot().xreplace(nu_of_rates)
    J_dot = sum((J.diff(s) * r for s, r in zip(eta, rates, strict=True)), sp.zeros(*J.shape))
    # The transport term (d/dt J) J^-1 eta_dot collapses under sin^2 + cos^2 = 1 (to -psidot ydot
    # and psidot xdot); the kinetic term is kept expanded, in the printed equations' sin/cos form.
    transport = (J_dot * sp.Matrix(list(nu_of_rates.values()))).applyfunc(
        lambda e: sp.trigsimp(sp.expand(e))
    )
    eta_ddot = (J * nu_dot).applyfunc(sp.expand) + transport
    grouping = [*rates, *(TAU[i] for i in eq.inputs), *(TAU_E[i] for i in eq.disturbances)]
    eta_ddot = eta_ddot.applyfunc(lambda e: sp.collect(sp.expand(e), grouping))
    rhs = sp.Matrix.vstack(sp.Matrix(rates), eta_ddot)
    rate_units = {r.name: UNITS[p.name] + "/s" for p, r in zip(eta, rates, strict=True)}
    return _model_from_rhs(eq, name, (*eta, *rates), rhs, rate_units, **meta)


#: The thesis' normalisation of section 2.1: m = 1, Ix = Iy = Iz = 1, every added-mass
#: derivative and every damping coefficient 0.
UNIT_INERTIA_WITHOUT_DAMPING: dict[str, int] = {
    "m": 1, "Ix": 1, "Iy": 1, "Iz": 1,
    **{n: 0 for n in ("X_udot", "Y_vdot", "Z_wdot", "K_pdot", "M_qdot", "N_rdot")},
    **{n: 0 for n in ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r")},
    **{s.name: 0 for s in QUADRATIC},
}  # fmt: skip


def unit_inertia_without_damping(model: Model) -> Model:
    """The thesis' normalisation of section 2.1: M = I and no hydrodynamic damping
    (:data:`UNIT_INERTIA_WITHOUT_DAMPING`), which leaves a parameter-free model."""
    values = UNIT_INERTIA_WITHOUT_DAMPING
    by_name = {s.name: s for s in model.parameters}
    subs = {by_name[k]: sp.Integer(v) for k, v in values.items() if k in by_name}
    return model.replace(
        parameters=tuple(s for s in model.parameters if s not in subs),
        f=model.f.xreplace(subs).applyfunc(sp.simplify),
        G=model.G.xreplace(subs).applyfunc(sp.simplify),
        E=model.E.xreplace(subs).applyfunc(sp.simplify),
        units=tuple((k, v) for k, v in model.units if k not in {s.name for s in subs}),
    )


def rename(model: Model, mapping: dict[str, str], **changes) -> Model:
    """A copy with symbols renamed simultaneously (e.g. the thesis' p, q, w for u, v, r)."""
    table = {
        s: symbol(mapping[s.name]) for s in model.symbols_by_name.values() if s.name in mapping
    }

    def r(seq):
        return tuple(table.get(s, s) for s in seq)

    units = tuple((mapping.get(k, k), v) for k, v in model.units)
    fields = dict(
        states=r(model.states),
        inputs=r(model.inputs),
        disturbances=r(model.disturbances),
        parameters=r(model.parameters),
        f=model.f.xreplace(table),
        G=model.G.xreplace(table),
        E=model.E.xreplace(table),
        h=model.h.xreplace(table),
        outputs=tuple(
            "y_" + mapping.get(o[2:], o[2:]) if o.startswith("y_") else o for o in model.outputs
        ),
        units=units,
        ranges=tuple((mapping.get(n, n), low, high) for n, low, high in model.ranges),
    )
    fields.update(changes)
    return model.replace(**fields)


def with_outputs(model: Model, states: Sequence[str]) -> Model:
    """A copy measuring only the named states, y = [states...]."""
    by_name = {s.name: s for s in model.states}
    missing = [n for n in states if n not in by_name]
    if missing:
        raise ModelgenError(f"model {model.name!r} has no state(s) {missing}")
    return model.replace(
        h=sp.ImmutableMatrix([by_name[n] for n in states]),
        outputs=tuple(f"y_{n}" for n in states),
    )
