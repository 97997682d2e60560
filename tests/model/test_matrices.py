"""Fossen's matrices on their own: put back into M nu_dot + C nu + D nu + g = T u, they give the
derived model's rhs, for the catalog and for vehicle files with thrusters and fins."""

import warnings
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.catalog import load_model, model_matrices
from modelgen.model.vehicle import read_vehicle

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _values(model, fm, rng) -> dict[str, float]:
    """The file's values, or random positive ones (masses dominating) for a catalog model."""
    if fm.parameter_set and fm.parameter_set.endswith(".toml"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return dict(read_vehicle(fm.parameter_set).values)
    return {s.name: float(rng.uniform(5, 10)) if s.name in ("m", "Ix", "Iy", "Iz")
            else float(rng.uniform(-0.3, 0.3)) for s in model.parameters}  # fmt: skip


def rhs_from_matrices(fm, values, state: dict[str, float], u: np.ndarray) -> np.ndarray:
    """[J nu; M^-1 (T u - C nu - D nu - g)] (J nu only for a model with positions as states)."""
    num = fm.at(state, values).numeric()
    nu = np.array([state.get(n, 0.0) for n in fm.velocities])
    nu_dot = np.linalg.solve(num["M"], num["T"] @ u - num["C"] @ nu - num["D"] @ nu
                             - num["g"].ravel())  # fmt: skip
    return nu_dot if fm.frame == "body" else np.concatenate([num["J"] @ nu, nu_dot])


@pytest.mark.parametrize(
    "reference",
    [
        "fossen_6dof",
        "auv_body_3dof",
        f"{EXAMPLES / 'remus100.toml'}#remus100_horizontal",  # a fin: T's column depends on u
        f"{EXAMPLES / 'bluerov2_heavy.toml'}#bluerov2_body_4dof",  # 8 thrusters
        f"{EXAMPLES / 'bluerov2_wu2018.toml'}#bluerov2_wu_body_4dof",
    ],
)
def test_the_matrices_give_back_the_derived_models_rhs(reference):
    rng = np.random.default_rng(34)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model, fm = load_model(reference), model_matrices(reference)
    values = _values(model, fm, rng)
    params = [values[s.name] for s in model.parameters]
    args = [*model.states, *model.inputs, *model.disturbances, *model.parameters]
    rhs = sp.lambdify(args, list(model.rhs), modules="numpy", cse=True)
    for _ in range(3):
        state = {s.name: float(rng.uniform(-0.6, 0.6)) for s in model.states}
        u = rng.normal(0, 5, model.n_inputs)
        got = np.array(rhs(*state.values(), *u, *np.zeros(model.n_disturbances), *params), float)
        np.testing.assert_allclose(rhs_from_matrices(fm, values, state, u), got, rtol=1e-9,
                                   atol=1e-9)  # fmt: skip


def test_the_body_3dof_matrices_are_the_thesis_normalisation_in_its_names():
    fm = model_matrices("auv_body_3dof")
    assert fm.velocities == ("p", "q", "w") and fm.inputs == ("tau_p", "tau_w")
    assert fm.get("M") == sp.eye(3) and fm.get("D").is_zero_matrix and fm.get("g").is_zero_matrix
    assert fm.frame == "body"


def test_a_spec_file_has_no_matrices_and_an_unknown_point_name_is_refused():
    with pytest.raises(ModelgenError, match="spec file writes its equations directly"):
        model_matrices(EXAMPLES / "planar_vehicle.toml")
    with pytest.raises(ModelgenError, match="'X_u' is not a position or velocity"):
        model_matrices("auv_lateral_2dof").at({"X_u": 1.0}, {})
    with pytest.raises(ModelgenError, match="still depend on .*X_u"):
        model_matrices("auv_lateral_2dof").at({}, {}).numeric()
