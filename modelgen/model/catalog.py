"""The thesis' AUV models, derived from Fossen's equations by the reductions, registered by name."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from pathlib import Path

import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model import sources
from modelgen.model.current import with_current
from modelgen.model.fossen import P, VehicleEquations, fossen_equations
from modelgen.model.matrices import FossenMatrices, from_equations
from modelgen.model.model import Model
from modelgen.model.reduce import (
    THESIS_ASSUMPTIONS,
    UNIT_INERTIA_WITHOUT_DAMPING,
    actuate,
    apply,
    body_frame_model,
    disturb,
    earth_frame_model,
    position_velocity_model,
    rename,
    select_dofs,
    unit_inertia_without_damping,
    with_outputs,
)
from modelgen.model.sources import LoadedModel, ModelSource, register_source

_BUILDERS: dict[str, Callable[..., Model]] = {}


def _register(fn: Callable[..., Model]) -> Callable[..., Model]:
    _BUILDERS[fn.__name__] = fn
    return fn


def _fossen(current: str | None) -> VehicleEquations:
    """Fossen's 6-DOF equations, in still water or (``current``: a form of
    modelgen.model.current) in nu_r, before the reductions so that they act on the current too."""
    eq = fossen_equations()
    return eq if current is None else with_current(current)(eq)


@_register
def fossen_6dof(current: str | None = None) -> Model:
    """Fossen's 6-DOF model (eq. 2.5): states [eta, nu], all six forces and disturbances."""
    return position_velocity_model(
        _fossen(current),
        "fossen_6dof",
        description="Fossen's 6-DOF marine-vehicle model, linear diagonal damping",
        reference="thesis eq. 2.5; Fossen (2002)",
    )


def _body_3dof_equations(current: str | None = None) -> VehicleEquations:
    return apply(
        _fossen(current),
        *THESIS_ASSUMPTIONS,
        select_dofs(("u", "v", "r")),
        actuate(("X", "N")),
        disturb(("tau_E1",)),
    )


#: The thesis' names in section 2.1: p surge, q sway, w yaw rate.
_BODY_3DOF_NAMES = {"u": "p", "v": "q", "r": "w", "X": "tau_p", "N": "tau_w", "tau_E1": "xi"}


@_register
def auv_body_3dof(current: str | None = None) -> Model:
    """Section 2.1, eq. 2.1: surge, sway, yaw in the body frame with M = I and no damping."""
    eq = _body_3dof_equations(current)
    model = unit_inertia_without_damping(body_frame_model(eq, "auv_body_3dof"))
    return rename(
        model,
        _BODY_3DOF_NAMES,
        description="Body-frame 3-DOF AUV (p surge, q sway, w yaw rate), M = I, no damping",
        reference="thesis eq. 2.1",
    )


@_register
def auv_body_3dof_output(current: str | None = None) -> Model:
    """Section 2.2, eq. 2.3: the body-frame 3-DOF model measuring y = [q, w]."""
    model = with_outputs(auv_body_3dof(current), ("q", "w"))
    return model.replace(
        name="auv_body_3dof_output",
        description="Body-frame 3-DOF AUV with output y = [q, w]",
        reference="thesis eq. 2.3",
    )


def _earth_4dof_equations(inputs: tuple[str, ...], current: str | None = None
                          ) -> VehicleEquations:  # fmt: skip
    return apply(
        _fossen(current),
        *THESIS_ASSUMPTIONS,
        actuate(inputs),
        disturb(("tau_E1", "tau_E2", "tau_E3", "tau_E6")),
    )


def _earth_4dof(inputs: tuple[str, ...], name: str, description: str, reference: str,
                current: str | None) -> Model:  # fmt: skip
    return earth_frame_model(
        _earth_4dof_equations(inputs, current),
        name,
        description=description,
        reference=reference,
        default_parameter_set="thesis-5.7",
    )


@_register
def auv_earth_4dof(current: str | None = None) -> Model:
    """Section 2.3, eqs. 2.6-2.9: earth-frame x, y, z, psi, under-actuated (no sway thrust)."""
    return _earth_4dof(
        ("X", "Z", "N"),
        "auv_earth_4dof",
        "Earth-frame 4-DOF AUV (x, y, z, psi), under-actuated: inputs X, Z, N",
        "thesis eqs. 2.6-2.9",
        current,
    )


@_register
def auv_earth_4dof_full(current: str | None = None) -> Model:
    """Section 2.4, eqs. 2.10-2.11 with 2.8-2.9: the fully-actuated earth-frame 4-DOF model."""
    return _earth_4dof(
        ("X", "Y", "Z", "N"),
        "auv_earth_4dof_full",
        "Earth-frame 4-DOF AUV (x, y, z, psi), fully actuated: inputs X, Y, Z, N",
        "thesis eqs. 2.8-2.11",
        current,
    )


def _lateral_2dof_equations(current: str | None = None) -> VehicleEquations:
    return apply(
        _fossen(current),
        *THESIS_ASSUMPTIONS,
        select_dofs(("u", "w"), "lateral motion: v = r = 0, psi = 0"),
        actuate(("X", "Z")),
        disturb(("tau_E1", "tau_E3")),
    )


@_register
def auv_lateral_2dof(current: str | None = None) -> Model:
    """Section 2.5, eqs. 2.12-2.13: x-z motion at zero heading, inputs X and Z."""
    return earth_frame_model(
        _lateral_2dof_equations(current),
        "auv_lateral_2dof",
        description="Earth-frame 2-DOF lateral AUV model (x, z), inputs X, Z",
        reference="thesis eqs. 2.12-2.13",
        default_parameter_set="thesis-5.7",
    )


def _body_3dof_matrices(name: str) -> FossenMatrices:
    """Section 2.1's matrices: the thesis' normalisation M = I, D = 0, in its names."""
    eq = _body_3dof_equations()
    eq = eq.substitute({P[k]: sp.Integer(v) for k, v in UNIT_INERTIA_WITHOUT_DAMPING.items()
                        if k in P}, "M = I, no damping (thesis section 2.1)")  # fmt: skip
    return from_equations(eq, name, rename=_BODY_3DOF_NAMES, frame="body")


#: Each catalog model's reduced equations, as its Fossen matrices (``show --matrices``).
_MATRICES: dict[str, Callable[[], FossenMatrices]] = {
    "fossen_6dof": lambda: from_equations(fossen_equations(), "fossen_6dof"),
    "auv_body_3dof": lambda: _body_3dof_matrices("auv_body_3dof"),
    "auv_body_3dof_output": lambda: _body_3dof_matrices("auv_body_3dof_output"),
    "auv_earth_4dof": lambda: from_equations(_earth_4dof_equations(("X", "Z", "N")),
                                             "auv_earth_4dof", parameter_set="thesis-5.7",
                                             frame="earth"),
    "auv_earth_4dof_full": lambda: from_equations(_earth_4dof_equations(("X", "Y", "Z", "N")),
                                                  "auv_earth_4dof_full",
                                                  parameter_set="thesis-5.7", frame="earth"),
    "auv_lateral_2dof": lambda: from_equations(_lateral_2dof_equations(), "auv_lateral_2dof",
                                               parameter_set="thesis-5.7", frame="earth"),
}  # fmt: skip


def catalog_matrices(name: str) -> FossenMatrices:
    """A catalog model's M, C, D, g, J and allocation, without deriving the model."""
    if name not in _MATRICES:
        get_model(name)  # the unknown-model error, naming the known ones
        raise ModelgenError(f"catalog model {name!r} has no Fossen matrices recorded")
    return _MATRICES[name]()


def model_matrices(reference: str | Path, allow_unphysical: bool = False) -> FossenMatrices:
    """The Fossen matrices of a catalog model or a vehicle file's model (``FILE.toml#NAME``);
    a spec file writes its equations directly and has none (a ModelgenError saying so)."""
    return sources.matrices(reference, allow_unphysical)


def model_names() -> tuple[str, ...]:
    """The catalog's model names, in registration order."""
    return tuple(_BUILDERS)


@cache
def get_model(name: str) -> Model:
    """A catalog model by name (derived once per process, then cached)."""
    try:
        builder = _BUILDERS[name]
    except KeyError:
        raise ModelgenError(
            f"unknown model {name!r}; known models: {', '.join(_BUILDERS)}"
        ) from None
    return builder()


@cache
def catalog_model_in_current(name: str, form: str) -> Model:
    """A catalog model derived under a current of ``form`` (modelgen.model.current): the same
    reductions acting on nu_r, with V_c, beta_c (, alpha_c) as further parameters.  The catalog's
    own models stay in still water; a body-frame model that keeps the heading is refused."""
    get_model(name)  # the unknown-model error
    return _BUILDERS[name](current=form)


def model_file(name_or_file: str | Path) -> Path | None:
    """The file a model reference names (a spec, a vehicle file, ``vehicle.toml#model``), or None
    for a catalog name."""
    path, _ = sources.split_model_reference(str(name_or_file))
    return Path(path) if path.endswith(".toml") else None


def load_model(name_or_spec: str | Path, allow_unphysical: bool = False) -> Model:
    """A catalog model by name, a user model from a TOML spec file, or a vehicle file's model
    (through the registered :mod:`~modelgen.model.sources`).

    A vehicle file (docs/vehicle.md) gives its first model, ``vehicle.toml#NAME`` the one named
    NAME; ``allow_unphysical`` lets a vehicle whose M is not positive definite through (warning).
    """
    return sources.load(name_or_spec, allow_unphysical).model


def _load_catalog(name: str, choice: str | None, allow_unphysical: bool) -> LoadedModel:
    # a catalog model's values are its default set, read on request (LoadedModel's docstring)
    return LoadedModel(get_model(name), None)


register_source(
    ModelSource(
        "catalog",
        accepts=lambda reference: not reference.endswith(".toml"),
        load=_load_catalog,
        matrices=lambda name, choice, allow: catalog_matrices(name),
    )
)


def thesis_coefficients() -> dict[str, sp.Expr]:
    """The thesis' c1..c13 (section 2.3) in terms of the SNAME parameters.

    The thesis' damping elements tau_Dx, tau_Dy, tau_Dz, tau_Dpsi are X_u, Y_v, Z_w, N_r, and
    F_WB = W - B.
    """
    m, Xud, Yvd, Zwd, Iz, Nrd = (P[n] for n in ("m", "X_udot", "Y_vdot", "Z_wdot", "Iz", "N_rdot"))
    Xu, Yv, Zw, Nr, W, B = (P[n] for n in ("X_u", "Y_v", "Z_w", "N_r", "W", "B"))
    m11, m22, m33, m66 = m - Xud, m - Yvd, m - Zwd, Iz - Nrd
    return {
        "c1": Xu / m11,
        "c2": Yv / m22,
        "c3": (Yvd - m) / m11,
        "c4": m11 / m22,
        "c5": 1 / m11,
        "c6": 1 / m22,
        "c7": Zw / m33,
        "c8": (W - B) / m33,
        "c9": 1 / m33,
        "c10": m22 / m66,
        "c11": (Xud - m) / m66,
        "c12": Nr / m66,
        "c13": 1 / m66,
    }
