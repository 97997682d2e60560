"""Membership functions: one small frozen class per family, each symbolic and vectorised in numpy.

Every family implements the :class:`MembershipFunction` base: :meth:`~MembershipFunction.expr`
gives a SymPy expression (printable as C through ``fmax``/``fmin``/``exp``) and calling the
object evaluates it vectorised in numpy; the two are implemented independently so that tests can
check one against the other. A family is a class, so an unknown family cannot be constructed;
bad parameters are a :class:`~modelgen.errors.ModelgenError` naming the family. The older call
``MembershipFunction(kind, params)`` still works: it looks the family class up by its name.
"""

from __future__ import annotations

from abc import ABCMeta, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np
import sympy as sp

from modelgen.errors import ModelgenError

ArrayLike = float | np.ndarray | Sequence[float]


class _FamilyMeta(ABCMeta):
    """Lets ``MembershipFunction(kind, params)`` build the family named ``kind`` (older API)."""

    def __call__(cls, *args: object, **kwargs: object) -> MembershipFunction:
        if cls is MembershipFunction:
            return MembershipFunction.of(*args, **kwargs)
        return super().__call__(*args, **kwargs)


class MembershipFunction(metaclass=_FamilyMeta):
    """A membership function mu(z) of one family; subclasses are frozen dataclasses of floats.

    ``MembershipFunction(kind, params)`` is :meth:`of`: the family ``kind`` with ``params``.
    """

    #: The family's name, for messages and displays (never switched on).
    kind: ClassVar[str]

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            object.__setattr__(self, f.name, float(getattr(self, f.name)))
        p = self.params
        if not all(np.isfinite(p)):
            raise ModelgenError(f"{self.kind} membership function has non-finite parameters {p}")
        self._validate(p)

    @staticmethod
    def of(kind: str, params: Sequence[float]) -> MembershipFunction:
        """The family named ``kind`` (e.g. ``"triangular"``) with the parameters ``params`` in
        constructor order; ModelgenError for an unknown family or a wrong number of parameters."""
        if kind not in _FAMILIES:
            raise ModelgenError(f"unknown membership family {kind!r}; known: {tuple(_FAMILIES)}")
        family = _FAMILIES[kind]
        p = tuple(float(v) for v in params)
        want = len(fields(family))
        if len(p) != want:
            raise ModelgenError(f"{kind} membership function needs {want} parameters, got {p}")
        return family(*p)

    @abstractmethod
    def _validate(self, p: tuple[float, ...]) -> None:
        """Raise ModelgenError if the (finite) parameters ``p`` do not define a valid function."""

    @property
    def params(self) -> tuple[float, ...]:
        """The parameters in constructor order."""
        return tuple(getattr(self, f.name) for f in fields(self))  # type: ignore[arg-type]

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """The kinks of a piecewise-linear function (empty for the smooth families)."""
        return ()

    def monotone_peak(self, lo: float, hi: float) -> float | None:
        """Where a monotone function peaks on [lo, hi]; None if its peak is interior."""
        return None

    @abstractmethod
    def expr(self, z: sp.Expr) -> sp.Expr:
        """The membership function as a SymPy expression in ``z``."""

    @abstractmethod
    def __call__(self, z: ArrayLike) -> np.ndarray:
        """Vectorised numpy evaluation (any array shape)."""


class _PiecewiseLinear(MembershipFunction):
    """A trapezoid (a, b, c, d): 0 left of a, rising to 1 on [b, c], falling to 0 at d."""

    @property
    @abstractmethod
    def corners(self) -> tuple[float, float, float, float]:
        """The trapezoid's (a, b, c, d)."""

    def _validate(self, p: tuple[float, ...]) -> None:
        if list(p) != sorted(p):
            raise ModelgenError(f"{self.kind} breakpoints must be non-decreasing, got {p}")

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """The distinct corners, sorted."""
        return tuple(sorted(set(self.corners)))

    def expr(self, z: sp.Expr) -> sp.Expr:
        """``Max(0, Min(rising, falling[, 1]))`` with exact rational corners."""
        a, b, c, d = (sp.nsimplify(v) for v in self.corners)
        parts: list[sp.Expr] = []
        if b > a:
            parts.append((z - a) / (b - a))
        if d > c:
            parts.append((d - z) / (d - c))
        if not parts:
            return sp.Integer(1)
        if len(parts) == 1 or c > b:  # a shoulder or a plateau: cap at 1
            parts.append(sp.Integer(1))
        return sp.Max(0, sp.Min(*parts))

    def __call__(self, z: ArrayLike) -> np.ndarray:
        """Vectorised numpy evaluation (any array shape)."""
        z = np.asarray(z, dtype=float)
        a, b, c, d = self.corners
        out = np.ones_like(z)
        if b > a:
            out = np.minimum(out, (z - a) / (b - a))
        if d > c:
            out = np.minimum(out, (d - z) / (d - c))
        return np.maximum(out, 0.0)


@dataclass(frozen=True)
class Trapezoidal(_PiecewiseLinear):
    """Trapezoid with feet a, d and plateau [b, c]; ``a == b`` is a left shoulder (1 for every
    z <= c), ``c == d`` a right shoulder."""

    kind: ClassVar[str] = "trapezoidal"
    a: float
    b: float
    c: float
    d: float

    @property
    def corners(self) -> tuple[float, float, float, float]:
        """(a, b, c, d) as given."""
        return (self.a, self.b, self.c, self.d)


@dataclass(frozen=True)
class Triangular(_PiecewiseLinear):
    """Triangle with feet a, c and peak b: the trapezoid (a, b, b, c)."""

    kind: ClassVar[str] = "triangular"
    a: float
    b: float
    c: float

    def _validate(self, p: tuple[float, ...]) -> None:
        super()._validate(p)
        if p[0] == p[1] == p[2]:
            raise ModelgenError(f"triangular membership function is degenerate: {p}")

    @property
    def corners(self) -> tuple[float, float, float, float]:
        """(a, b, b, c)."""
        return (self.a, self.b, self.b, self.c)


@dataclass(frozen=True)
class Sigmoid(MembershipFunction):
    """Logistic 1 / (1 + exp(-slope (z - centre))); a negative slope falls."""

    kind: ClassVar[str] = "sigmoid"
    slope: float
    centre: float

    def _validate(self, p: tuple[float, ...]) -> None:
        if p[0] == 0:
            raise ModelgenError("sigmoid membership function needs a non-zero slope")

    def monotone_peak(self, lo: float, hi: float) -> float | None:
        """The end of [lo, hi] the sigmoid rises towards."""
        return float(hi if self.slope > 0 else lo)

    def expr(self, z: sp.Expr) -> sp.Expr:
        """``1 / (1 + exp(-slope (z - centre)))``."""
        slope, centre = (sp.nsimplify(v) for v in self.params)
        return 1 / (1 + sp.exp(-slope * (z - centre)))

    def __call__(self, z: ArrayLike) -> np.ndarray:
        """Vectorised numpy evaluation, overflow-free (through tanh)."""
        z = np.asarray(z, dtype=float)
        return 0.5 * (1.0 + np.tanh(0.5 * self.slope * (z - self.centre)))


@dataclass(frozen=True)
class Gaussian(MembershipFunction):
    """Gaussian exp(-(z - centre)^2 / (2 sigma^2))."""

    kind: ClassVar[str] = "gaussian"
    centre: float
    sigma: float

    def _validate(self, p: tuple[float, ...]) -> None:
        if p[1] <= 0:
            raise ModelgenError(f"gaussian membership function needs sigma > 0, got {p[1]}")

    def expr(self, z: sp.Expr) -> sp.Expr:
        """``exp(-(z - centre)^2 / (2 sigma^2))``."""
        centre, sigma = (sp.nsimplify(v) for v in self.params)
        return sp.exp(-((z - centre) ** 2) / (2 * sigma**2))

    def __call__(self, z: ArrayLike) -> np.ndarray:
        """Vectorised numpy evaluation (any array shape)."""
        z = np.asarray(z, dtype=float)
        return np.exp(-((z - self.centre) ** 2) / (2.0 * self.sigma**2))


@dataclass(frozen=True)
class Bell(MembershipFunction):
    """Generalised bell 1 / (1 + |(z - c) / a|^(2 b))."""

    kind: ClassVar[str] = "bell"
    a: float
    b: float
    c: float

    def _validate(self, p: tuple[float, ...]) -> None:
        if p[0] == 0 or p[1] <= 0:
            raise ModelgenError(f"bell membership function needs a != 0 and b > 0, got {p}")

    def expr(self, z: sp.Expr) -> sp.Expr:
        """``1 / (1 + Abs((z - c) / a)^(2 b))``."""
        a, b, c = (sp.nsimplify(v) for v in self.params)
        return 1 / (1 + sp.Abs((z - c) / a) ** (2 * b))

    def __call__(self, z: ArrayLike) -> np.ndarray:
        """Vectorised numpy evaluation (any array shape)."""
        z = np.asarray(z, dtype=float)
        return 1.0 / (1.0 + np.abs((z - self.c) / self.a) ** (2.0 * self.b))


#: The families by name, for :meth:`MembershipFunction.of` (construction only, never behaviour).
_FAMILIES: dict[str, type[MembershipFunction]] = {
    f.kind: f for f in (Triangular, Trapezoidal, Sigmoid, Gaussian, Bell)
}


def triangular(a: float, b: float, c: float) -> Triangular:
    """Triangle with feet a, c and peak b (``a == b`` or ``b == c`` gives a shoulder)."""
    return Triangular(a, b, c)


def trapezoidal(a: float, b: float, c: float, d: float) -> Trapezoidal:
    """Trapezoid with feet a, d and plateau [b, c] (``a == b``/``c == d``: shoulders)."""
    return Trapezoidal(a, b, c, d)


def sigmoid(slope: float, centre: float) -> Sigmoid:
    """Logistic 1 / (1 + exp(-slope (z - centre)))."""
    return Sigmoid(slope, centre)


def gaussian(centre: float, sigma: float) -> Gaussian:
    """Gaussian exp(-(z - centre)^2 / (2 sigma^2))."""
    return Gaussian(centre, sigma)


def bell(a: float, b: float, c: float) -> Bell:
    """Generalised bell 1 / (1 + |(z - c) / a|^(2 b))."""
    return Bell(a, b, c)
