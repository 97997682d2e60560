"""Time-series metrics of sampled signals (settling time, integrals), shared by every layer."""

from __future__ import annotations

import numpy as np

__all__ = ["settling_time", "integral"]


def settling_time(t: np.ndarray, err_norm: np.ndarray, band: float) -> float | None:
    """First time after which err_norm stays <= band until the end; None if it never does."""
    outside = np.nonzero(err_norm > band)[0]
    if len(outside) == 0:
        return float(t[0])
    last = outside[-1]
    if last == len(t) - 1:
        return None
    return float(t[last + 1])


def integral(y: np.ndarray, t: np.ndarray) -> float:
    """The trapezoidal integral of samples y(t) (0 for a single sample)."""
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if len(t) > 1 else 0.0
