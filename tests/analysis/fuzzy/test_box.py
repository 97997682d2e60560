"""Box regions and the one search over them: samples, corners, L-BFGS-B polishing."""

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.fuzzy.box import (
    MAX_CORNER_DIMENSIONS,
    Box,
    box_extrema,
    check_region,
)
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model


def test_check_region_gives_float_intervals_and_names_what_is_wrong():
    m = get_model("auv_body_3dof")
    box = check_region(m, {"p": (-1, 1), "q": (0, 0), "w": (2, 3), "tau_p": (0, 1)}, ["p", "q"])
    assert box == {"p": (-1.0, 1.0), "q": (0.0, 0.0), "w": (2.0, 3.0), "tau_p": (0.0, 1.0)}
    with pytest.raises(ModelgenError, match="'r', which is not a symbol"):
        check_region(m, {"r": (0, 1)}, [])
    with pytest.raises(ModelgenError, match="'p' is not a finite interval"):
        check_region(m, {"p": (1, -1)}, [])
    with pytest.raises(ModelgenError, match="'q' is not a finite interval"):
        check_region(m, {"q": (0, np.inf)}, [])
    with pytest.raises(ModelgenError, match="region must bound q, w"):
        check_region(m, {"p": (0, 1)}, ["p", "q", "w"])


def test_samples_are_seeded_uniform_points_then_the_corners():
    space = Box.over(["b", "a"], {"a": (0.0, 1.0), "b": (-2.0, 2.0)})
    assert space.names == ("b", "a") and list(space.lo) == [-2.0, 0.0]
    pts = space.samples(50, seed=3)
    assert pts.shape == (54, 2)
    np.testing.assert_array_equal(pts, space.samples(50, seed=3))
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(pts[:50], space.lo + (space.hi - space.lo) * rng.random((50, 2)))
    assert {tuple(c) for c in pts[50:]} == {(-2, 0), (-2, 1), (2, 0), (2, 1)}
    assert space.samples(50, seed=3, corners=False).shape == (50, 2)
    n = MAX_CORNER_DIMENSIONS + 1
    big = Box.over([f"x{j}" for j in range(n)], {f"x{j}": (0, 1) for j in range(n)})
    assert big.samples(5, seed=0).shape == (5, n)  # too many corners: none


def test_polish_max_climbs_to_the_best_local_maximum_inside_the_box():
    space = Box.over(["x", "y"], {"x": (-1.0, 1.0), "y": (-1.0, 2.0)})
    assert space.polish_max(lambda v: 0.0, []) is None

    def bump(v):  # maximum 1 at (0.3, 2): on the boundary in y
        assert np.all(v >= space.lo) and np.all(v <= space.hi)
        return float(1.0 - (v[0] - 0.3) ** 2 - (v[1] - 2.0) ** 2 / 10)

    val, pt = space.polish_max(bump, [np.array([-0.9, 0.0]), np.array([0.9, -0.9])])
    assert val == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(pt, [0.3, 2.0], atol=1e-5)


def test_box_extrema_finds_interior_and_corner_extremes():
    x, y = sp.symbols("x y")
    fn = sp.lambdify([x, y], (x - 0.2) ** 2 - y, "numpy")
    lo, hi = box_extrema(fn, ["x", "y"], {"x": (-1, 1), "y": (0, 2)}, samples=200, seed=0)
    assert lo == pytest.approx(-2.0, abs=1e-9)  # at x = 0.2, y = 2 (an edge)
    assert hi == pytest.approx(1.44)  # at the corner x = -1, y = 0
    const = sp.lambdify([x, y], sp.Integer(3) + 0 * x, "numpy")  # a constant broadcasts
    assert box_extrema(const, ["x", "y"], {"x": (0, 1), "y": (0, 1)}, 10, 0) == (3.0, 3.0)
