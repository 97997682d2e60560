"""Ocean currents: nu_c in the body frame, its rate, and the reduction that puts a model in nu_r.

An irrotational current of speed V_c flowing toward the azimuth beta_c at the vertical angle
alpha_c has the NED velocity (Fossen 2011 section 8.3, from the flow axes)

    v_c^n = V_c [cos(alpha_c) cos(beta_c), sin(beta_c), sin(alpha_c) cos(beta_c)],

and in the body frame nu_c = [R(Theta)^T v_c^n; 0].  Constant in NED, it still varies in the
body frame as the vehicle turns: d/dt R^T = -S(omega) R^T, so nu_c_dot = [-omega x v_c; 0].
The hydrodynamic terms are written in nu_r = nu - nu_c and, by Fossen 2021 Property 10.1, so may
the rigid-body ones (docs/vehicle.md, "Currents").  ``horizontal`` is the yaw-only form of
Fossen's Python Vehicle Simulator.
"""

from __future__ import annotations

import math
from dataclasses import replace

import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.fossen import (
    CURRENT,
    CURRENT_VELOCITY,
    ETA,
    NU,
    VehicleEquations,
    rotation_zyx,
)

#: The current forms: the general 3-D one (the default) and the simulator's yaw-only one.
CURRENT_MODELS = ("general", "horizontal")
V_C, BETA_C, ALPHA_C = CURRENT
#: The angle units a current's direction may be given in, with their factor to radians.
ANGLE_UNITS = {"deg": math.pi / 180, "degree": math.pi / 180, "degrees": math.pi / 180,
               "rad": 1.0, "radian": 1.0, "radians": 1.0}  # fmt: skip


def current_parameters(form: str) -> tuple[sp.Symbol, ...]:
    """The model parameters a current form adds: V_c, beta_c (and alpha_c for ``general``)."""
    _check_form(form)
    return CURRENT if form == "general" else (V_C, BETA_C)


def ned_current(form: str) -> sp.Matrix:
    """v_c^n, the current's velocity in NED (alpha_c = 0 in the horizontal form)."""
    _check_form(form)
    alpha = ALPHA_C if form == "general" else 0
    return V_C * sp.Matrix(
        [sp.cos(alpha) * sp.cos(BETA_C), sp.sin(BETA_C), sp.sin(alpha) * sp.cos(BETA_C)]
    )


def body_current(form: str, eta=ETA) -> sp.Matrix:
    """[u_c, v_c, w_c] in the body frame: R(Theta)^T v_c^n (general), or the simulator's
    [V_c cos(beta_c - psi), V_c sin(beta_c - psi), 0], which ignores roll and pitch."""
    _, _, _, phi, theta, psi = eta
    if form == "horizontal":
        return V_C * sp.Matrix([sp.cos(BETA_C - psi), sp.sin(BETA_C - psi), 0])
    return rotation_zyx(phi, theta, psi).T * ned_current(form)


def current_rate(form: str, nu=NU) -> sp.Matrix:
    """nu_c_dot in the symbols u_c, v_c, w_c: [-omega x v_c; 0] for a current constant in NED
    (general), the simulator's [r v_c, -r u_c, 0, 0, 0, 0] (horizontal)."""
    _check_form(form)
    p, q, r = nu[3:]
    u_c, v_c, w_c = CURRENT_VELOCITY
    if form == "horizontal":
        return sp.Matrix([r * v_c, -r * u_c, 0, 0, 0, 0])
    linear = -sp.Matrix([p, q, r]).cross(sp.Matrix([u_c, v_c, w_c]))
    return linear.col_join(sp.zeros(3, 1))


def with_current(form: str):
    """The reduction that puts Fossen's 6-DOF equations in a current: C and D in nu_r, nu_c and
    its rate recorded.  It comes first, so that A1-A4 and the DOF selection act on nu_r."""
    _check_form(form)

    def reduction(eq: VehicleEquations) -> VehicleEquations:
        if eq.current is not None:
            raise ModelgenError(f"the equations already have a {eq.current} current")
        if eq.dofs != tuple(range(6)):
            raise ModelgenError("a current is added to the 6-DOF equations, before reductions")
        relative = {NU[i]: NU[i] - CURRENT_VELOCITY[i] for i in range(3)}
        return replace(
            eq,
            C=sp.ImmutableMatrix(eq.C.xreplace(relative)),
            D=sp.ImmutableMatrix(eq.D.xreplace(relative)),
            current=form,
            nu_c=sp.ImmutableMatrix(body_current(form)),
            nu_c_dot=sp.ImmutableMatrix(current_rate(form)),
            assumptions=(
                *eq.assumptions,
                f"{form} current: C(nu_r) nu_r and D(nu_r) nu_r, "
                "nu_r = nu - nu_c, nu_dot = nu_c_dot + M^-1 (...)",
            ),  # fmt: skip
        )

    reduction.__name__ = f"with_current({form})"
    return reduction


def current_needs(eq: VehicleEquations) -> tuple[sp.Symbol, ...]:
    """The attitude angles the (reduced) current's nu_c depends on: a body-frame model must not
    keep any, having no angle as a state."""
    if eq.nu_c is None:
        return ()
    used = eq.nu_c.free_symbols
    return tuple(s for s in ETA[3:] if s in used)


def _check_form(form: str) -> None:
    if form not in CURRENT_MODELS:
        raise ModelgenError(f"current_model must be one of {', '.join(CURRENT_MODELS)}, "
                            f"got {form!r}")  # fmt: skip


# -- values: a speed and a direction, checked -----------------------------------------------------
def current_values(speed: object, direction: object, unit: object = "deg") -> tuple[float, float]:
    """(V_c in m/s, beta_c in rad) from a speed >= 0 in m/s and a finite direction in ``unit``
    (an angle unit: deg or rad); a ValueError naming what is wrong otherwise."""
    if isinstance(speed, bool) or not isinstance(speed, (int, float)):
        raise ValueError(f"speed must be a number in m/s, got {speed!r}")
    if not math.isfinite(speed) or speed < 0:
        raise ValueError(f"speed must be finite and >= 0 m/s, got {speed!r}")
    if isinstance(direction, bool) or not isinstance(direction, (int, float)):
        raise ValueError(f"direction must be a number, got {direction!r}")
    if not math.isfinite(direction):
        raise ValueError(f"direction must be finite, got {direction!r}")
    if unit not in ANGLE_UNITS:
        raise ValueError(f"unit must be an angle unit ({', '.join(ANGLE_UNITS)}), got {unit!r}")
    return float(speed) + 0.0, float(direction) * ANGLE_UNITS[unit] + 0.0


def parse_current(text: str, option: str = "--current") -> tuple[float, float]:
    """``SPEED,DIR`` (m/s, degrees toward which the water flows) as (V_c, beta_c in rad)."""
    parts = text.split(",")
    if len(parts) != 2:
        raise ModelgenError(f"{option}: expected SPEED,DIR (m/s, degrees), got {text!r}")
    try:
        speed, direction = (float(x) for x in parts)
        return current_values(speed, direction, "deg")
    except ValueError as err:
        raise ModelgenError(f"{option} {text!r}: {_plain(err)}") from None


def _plain(err: ValueError) -> str:
    text = str(err)
    return text if not text.startswith("could not convert") else "SPEED and DIR must be numbers"


def apply_current(values: dict[str, float | None], parameters, current: tuple[float, float],
                  where: str) -> dict[str, float | None]:  # fmt: skip
    """``values`` with V_c and beta_c set: the model must have a current (``parameters``)."""
    names = {s.name for s in parameters}
    if V_C.name not in names:
        raise ModelgenError(
            f"{where}: the model has no current; derive one in it: current_model = 'general' "
            "or 'horizontal' in a vehicle file's model (docs/vehicle.md, 'Currents')"
        )
    return {**values, V_C.name: current[0], BETA_C.name: current[1]}
