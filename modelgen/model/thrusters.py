"""The thruster chain of the chapter 6 vehicle: force -> ESC pulse width -> thrust, allocation.

A thruster is an ESC driven by a pulse width in microseconds (1500 us = stop; above turns one
way, below the other, thesis section 6.6.1) and a thrust-vs-pulse curve with a dead zone (fig.
6.21: no thrust between about 1498 and 1550 us). The curve is user data: a CSV table
``pulse_us,thrust_N`` (:func:`load_curve`; the shipped T100 curve is
``modelgen/model/thruster_curves/t100.csv``, its sources in its header and docs/thrusters.md).

Dead-zone compensation (section 6.6.1 prints only the constants c1, c2; modelgen's documented
reading, docs/thrusters.md and errata E34): a force F on one thruster becomes

    p = 1500 + c1 + F / k+   (F > 0),    p = 1500 - c2 + F / k-   (F < 0),    p = 1500 (F = 0),

with k+, k- the secant slopes of the curve from each dead-zone edge to the end of the ESC
range (N/us), then saturated to the ESC range and rounded to the nearest microsecond (half up),
the integer the firmware writes to its timer. c1 and c2 are the distances from 1500 us to the
dead-zone edges, which is what the printed values measure (c1 = 51, 55 against the upper edge
at 1550; c2 = 2 against the lower edge at 1498).

Allocation of the thesis AUV (section 6.1): the port and starboard thrusters share X equally,
the vertical thruster gives Z.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.errors import ModelgenError

__all__ = [
    "STOP_US",
    "ThrusterCurve",
    "DeadZoneCompensation",
    "load_curve",
    "t100_curve",
    "T100_CURVE",
    "allocate",
    "body_forces",
]

#: The ESC's stop pulse (thesis section 6.6.1).
STOP_US = 1500.0
#: The shipped T100 curve.
T100_CURVE = Path(__file__).resolve().parent / "thruster_curves" / "t100.csv"


@dataclass(frozen=True)
class ThrusterCurve:
    """Thrust (N) against pulse width (us), piecewise linear between the table's rows; the
    ESC range is the table's first and last pulse."""

    pulse_us: tuple[float, ...]
    thrust_n: tuple[float, ...]
    source: str = ""

    @property
    def esc_range(self) -> tuple[float, float]:
        """(lowest, highest) pulse the ESC accepts: commands beyond are saturated."""
        return self.pulse_us[0], self.pulse_us[-1]

    @property
    def dead_zone(self) -> tuple[float, float]:
        """(lower, upper) edge of the zero-thrust interval around the stop pulse."""
        zero = [p for p, t in zip(self.pulse_us, self.thrust_n, strict=True) if t == 0.0]
        return zero[0], zero[-1]

    def thrust(self, pulse: np.ndarray | float) -> np.ndarray:
        """Thrust (N) at ``pulse`` (us), saturated at the ESC range."""
        lo, hi = self.esc_range
        return np.interp(np.clip(pulse, lo, hi), self.pulse_us, self.thrust_n)

    def slopes(self) -> tuple[float, float]:
        """(k+, k-): secant slopes (N/us) from the upper / lower dead-zone edge to the end of
        the ESC range on that side (the compensation's inverse gains)."""
        (lo, hi), (dlo, dhi) = self.esc_range, self.dead_zone
        k_pos = self.thrust_n[-1] / (hi - dhi)
        k_neg = self.thrust_n[0] / (lo - dlo)
        return k_pos, k_neg


def _number(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ModelgenError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ModelgenError(f"{where}: {text!r} is not a finite number")
    return v


def _rows(path: Path) -> list[tuple[int, float, float]]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise ModelgenError(f"{path.name}: cannot read: {err}") from None
    body = [(k + 1, ln) for k, ln in enumerate(lines) if ln.strip() and not ln.startswith("#")]
    if not body or [c.strip() for c in body[0][1].split(",")] != ["pulse_us", "thrust_N"]:
        raise ModelgenError(f"{path.name}: the first non-comment row must be 'pulse_us,thrust_N'")
    rows = []
    for lineno, line in body[1:]:
        cells = next(csv.reader([line]))
        where = f"{path.name}:{lineno}"
        if len(cells) != 2:
            raise ModelgenError(f"{where}: expected 2 columns (pulse_us, thrust_N)")
        rows.append((lineno, _number(cells[0], where), _number(cells[1], where)))
    return rows


def _check_curve(name: str, rows: list[tuple[int, float, float]]) -> None:
    """Pulses strictly increasing; a zero-thrust run around the stop pulse; thrust strictly
    increasing outside it (negative below, positive above)."""
    if len(rows) < 3:
        raise ModelgenError(f"{name}: a curve needs at least 3 rows, got {len(rows)}")
    for (_, p0, _), (ln, p1, _) in zip(rows, rows[1:], strict=False):
        if not p1 > p0:
            raise ModelgenError(f"{name}:{ln}: pulse {p1:g} us does not increase")
    zero = [k for k, (_, _, t) in enumerate(rows) if t == 0.0]
    if not zero or zero != list(range(zero[0], zero[-1] + 1)):
        raise ModelgenError(f"{name}: the zero-thrust rows (the dead zone) must be one run")
    if not rows[zero[0]][1] <= STOP_US <= rows[zero[-1]][1]:
        raise ModelgenError(f"{name}: the dead zone must contain the stop pulse {STOP_US:g} us")
    for k in range(1, len(rows)):
        (_, _, t0), (ln, p1, t1) = rows[k - 1], rows[k]
        inside = zero[0] <= k - 1 and k <= zero[-1]
        if not inside and not t1 > t0:
            raise ModelgenError(
                f"{name}:{ln}: thrust {t1:g} N at {p1:g} us is not above {t0:g} N: the curve "
                "must be strictly increasing outside the dead zone"
            )
    if zero[0] == 0 or zero[-1] == len(rows) - 1:
        raise ModelgenError(f"{name}: the curve needs thrust on both sides of the dead zone")


def load_curve(path: str | Path) -> ThrusterCurve:
    """A thrust-vs-pulse table, strictly checked (errors name the file and row)."""
    path = Path(path)
    rows = _rows(path)
    _check_curve(path.name, rows)
    return ThrusterCurve(
        tuple(p for _, p, _ in rows), tuple(t for _, _, t in rows), source=str(path)
    )


def t100_curve() -> ThrusterCurve:
    """The shipped Blue Robotics T100 curve (:data:`T100_CURVE`)."""
    return load_curve(T100_CURVE)


@dataclass(frozen=True)
class DeadZoneCompensation:
    """Force (N) on one thruster -> integer ESC pulse (us), the reading of the module
    docstring: offsets c1 (F > 0) and c2 (F < 0), inverse gains 1/k+ and 1/k-, saturation at
    ``esc_range``, rounding half up."""

    c1: float
    c2: float
    k_pos: float
    k_neg: float
    esc_range: tuple[float, float] = (1100.0, 1900.0)

    @classmethod
    def for_curve(cls, curve: ThrusterCurve, c1: float, c2: float) -> DeadZoneCompensation:
        """The compensation with the curve's secant slopes and ESC range."""
        k_pos, k_neg = curve.slopes()
        return cls(c1, c2, k_pos, k_neg, curve.esc_range)

    def pulse_real(self, force: np.ndarray | float, dtype=np.float64) -> np.ndarray:
        """The pulse before saturation and rounding (us), computed in ``dtype`` (float32
        mirrors the firmware's arithmetic operation by operation)."""
        f = np.asarray(force, dtype=dtype)
        stop, c1, c2, kp, kn = (dtype(v) for v in (STOP_US, self.c1, self.c2, self.k_pos,
                                                    self.k_neg))  # fmt: skip
        with np.errstate(invalid="ignore"):
            pos, neg = stop + c1 + f / kp, stop - c2 + f / kn
        return np.where(f > 0, pos, np.where(f < 0, neg, stop))

    def pulse(self, force: np.ndarray | float, dtype=np.float64) -> np.ndarray:
        """The integer pulse (us) the firmware writes: saturated, then rounded half up."""
        lo, hi = (dtype(v) for v in self.esc_range)
        p = np.clip(self.pulse_real(force, dtype), lo, hi)
        return np.floor(p + dtype(0.5)).astype(np.int64)

    def saturated(self, force: np.ndarray | float) -> np.ndarray:
        """True where the command lies outside the ESC range (it is clipped)."""
        lo, hi = self.esc_range
        p = self.pulse_real(force)
        return (p < lo) | (p > hi)


def allocate(X: np.ndarray | float, Z: np.ndarray | float) -> np.ndarray:
    """Thrust per thruster [port, starboard, vertical] for body forces X, Z (section 6.1)."""
    X, Z = np.asarray(X, dtype=float), np.asarray(Z, dtype=float)
    return np.stack([X / 2, X / 2, Z], axis=-1)


def body_forces(thrusts: np.ndarray) -> np.ndarray:
    """[X, Z] from the thrusts [port, starboard, vertical] (the inverse of :func:`allocate`)."""
    t = np.asarray(thrusts, dtype=float)
    return np.stack([t[..., 0] + t[..., 1], t[..., 2]], axis=-1)
