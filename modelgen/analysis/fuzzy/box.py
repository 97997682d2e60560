"""Box regions and the one search over them (samples, corners, L-BFGS-B) shared by all callers."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from modelgen.analysis.linearize import point_symbols
from modelgen.errors import ModelgenError
from modelgen.model.model import Model

Region = Mapping[str, tuple[float, float]]

#: A box of at most this many dimensions also searches its 2^n corners.
MAX_CORNER_DIMENSIONS = 12


def check_region(
    model: Model, region: Region, need: Sequence[str]
) -> dict[str, tuple[float, float]]:
    """``region`` as finite float intervals of ``model``'s symbols; ModelgenError naming the
    symbol if one is unknown or not an interval, or if a name in ``need`` is not bounded."""
    known = point_symbols(model)
    out: dict[str, tuple[float, float]] = {}
    for name, bounds in region.items():
        if name not in known:
            raise ModelgenError(f"region names {name!r}, which is not a symbol of {model.name!r}")
        lo, hi = (float(b) for b in bounds)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ModelgenError(f"region of {name!r} is not a finite interval: [{lo}, {hi}]")
        out[name] = (lo, hi)
    missing = [v for v in need if v not in out]
    if missing:
        raise ModelgenError(f"region must bound {', '.join(missing)}")
    return out


@dataclass(frozen=True, eq=False)
class Box:
    """The box prod_j [lo_j, hi_j] over the coordinates ``names``, in that order."""

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def over(cls, names: Sequence[str], region: Mapping[str, tuple[float, float]]) -> Box:
        """The box of ``region`` (a checked region) restricted to ``names``, in that order."""
        lo = np.array([region[n][0] for n in names])
        hi = np.array([region[n][1] for n in names])
        return cls(tuple(names), lo, hi)

    def samples(self, n: int, seed: int, corners: bool = True) -> np.ndarray:
        """``n`` uniform points (rows, from ``default_rng(seed)``), then the box's corners when
        ``corners`` and it has at most MAX_CORNER_DIMENSIONS dimensions."""
        rng = np.random.default_rng(seed)
        pts = self.lo + (self.hi - self.lo) * rng.random((n, len(self.names)))
        if corners and len(self.names) <= MAX_CORNER_DIMENSIONS:
            pts = np.vstack(
                [pts, np.array(list(itertools.product(*zip(self.lo, self.hi, strict=True))))]
            )
        return pts

    def polish_max(
        self, objective: Callable[[np.ndarray], float], starts: Iterable[np.ndarray]
    ) -> tuple[float, np.ndarray] | None:
        """The best of the L-BFGS-B local maximisations of ``objective`` (a point -> float, only
        ever called inside the box) from each of ``starts``: (value, point); None without starts.
        """
        from scipy.optimize import minimize

        bounds = list(zip(self.lo, self.hi, strict=True))
        best = None
        for start in starts:
            res = minimize(lambda v: -objective(np.clip(v, self.lo, self.hi)), start,
                           method="L-BFGS-B", bounds=bounds)  # fmt: skip
            x = np.clip(res.x, self.lo, self.hi)
            val = objective(x)
            if best is None or val > best[0]:
                best = (val, x)
        return best


def box_extrema(
    fn: Callable[..., np.ndarray],
    names: Sequence[str],
    box: Mapping[str, tuple[float, float]],
    samples: int,
    seed: int,
) -> tuple[float, float]:
    """min and max of a scalar numpy function ``fn(*coordinates)`` over a box: samples and
    corners, then L-BFGS-B polishing from the lowest and the highest of them."""
    space = Box.over(names, box)
    pts = space.samples(samples, seed)
    vals = np.broadcast_to(np.asarray(fn(*pts.T), dtype=float), (pts.shape[0],))
    low = space.polish_max(lambda v: -float(fn(*v)), [pts[int(np.argmin(vals))]])
    high = space.polish_max(lambda v: float(fn(*v)), [pts[int(np.argmax(vals))]])
    return min(float(vals.min()), -low[0]), max(float(vals.max()), high[0])
