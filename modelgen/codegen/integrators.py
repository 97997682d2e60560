"""Fixed-step explicit Runge-Kutta integrators for a controller's ``*_step``: Butcher tableaus.

``modelgen build --integrator`` picks one; the generated ``*_step`` (C and numpy) integrates the
controller's state blocks over one sample with it, the signals held over the sample (a
zero-order hold, as a sampled controller sees them). The verifier steps the symbolic
reference with the same tableau (:func:`reference_step`), so the generated step is checked
against mathematics, not against itself.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from modelgen.errors import ModelgenError

__all__ = ["Tableau", "INTEGRATORS", "DEFAULT_INTEGRATOR", "tableau", "reference_step"]


@dataclass(frozen=True)
class Tableau:
    """An explicit Runge-Kutta method: stage ``s`` evaluates the right-hand side at
    ``y + dt * sum_j a[s][j] k_j`` (j < s); the step is ``y + dt * sum_s b[s] k_s``."""

    name: str
    title: str
    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    order: int

    @property
    def stages(self) -> int:
        """Right-hand-side evaluations per step."""
        return len(self.b)


INTEGRATORS: Mapping[str, Tableau] = {
    t.name: t for t in (
        Tableau("euler", "explicit Euler", ((),), (1.0,), 1),
        Tableau("heun", "Heun (explicit trapezoidal)", ((), (1.0,)), (0.5, 0.5), 2),
        Tableau("rk4", "classic Runge-Kutta 4", ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)),
                (1 / 6, 1 / 3, 1 / 3, 1 / 6), 4),
    )
}  # fmt: skip

#: The integrator of a build that names none.
DEFAULT_INTEGRATOR = "rk4"


def tableau(name: str) -> Tableau:
    """The tableau called ``name``; a ModelgenError listing the known ones."""
    if name not in INTEGRATORS:
        raise ModelgenError(f"unknown integrator {name!r} (known: {', '.join(INTEGRATORS)})")
    return INTEGRATORS[name]


def reference_step(
    method: Tableau,
    rhs: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]],
    state: dict[str, np.ndarray],
    dt: float,
) -> dict[str, np.ndarray]:
    """One step of ``method`` on named blocks: ``rhs(blocks) -> derivatives`` by block name.

    The generated steps compute ``y + dt * (sum of coefficient * k)`` in the same order."""
    ks: list[dict[str, np.ndarray]] = []
    for row in method.a:
        stage = {
            name: y
            + dt * sum((c * k[name] for c, k in zip(row, ks, strict=False) if c), np.zeros_like(y))
            if any(row)
            else y
            for name, y in state.items()
        }
        ks.append(rhs(stage))
    return {
        name: y
        + dt * sum((c * k[name] for c, k in zip(method.b, ks, strict=True) if c), np.zeros_like(y))
        for name, y in state.items()
    }
