"""The modes of a local linear model: eigenvalues of A with damping, frequency, time constant.

For an eigenvalue lambda = sigma + j omega of A (``docs/analysis.md``, "Modes"):

* natural frequency ``omega_n = |lambda|`` (rad/s);
* damping ratio ``zeta = -sigma / |lambda|`` (1 for a stable real mode, negative for a growing
  one; undefined, None, for lambda = 0);
* time constant ``tau = -1 / sigma`` (s): the time the mode takes to decay by 1/e, negative for a
  growing mode (the growth's e-folding time), None (infinite) when sigma = 0.

A complex-conjugate pair is one mode, represented by its eigenvalue with omega > 0. The dominant
states of a mode come from its eigenvectors, by the participation factors
``p_k = |v_k w_k| / |w^H v|`` (right eigenvector v, left eigenvector w: Perez-Arriaga, Verghese
and Schweppe 1982): dimensionless, independent of the states' units, and 1 in total for a real
mode. The dominant states are those with at least :data:`DOMINANCE` times the largest factor,
largest first. A defective eigenvalue (a Jordan block: x' = u, u' = 0) has w^H v = 0 and no
participation factors; its dominant states are then read from |v_k| by the same rule.

Real and imaginary parts within :func:`tolerance` of zero are zero: a position that only
integrates a velocity gives an eigenvalue 0 whose computed value is a rounding error, and a
Jordan block (x' = u, u' = 0) spreads it to about the square root of the machine epsilon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from modelgen.errors import ModelgenError

#: A state is dominant in a mode when its participation factor is at least this fraction of the
#: largest one.
DOMINANCE = 0.5

#: The three verdicts: every mode decays; some mode lies on the imaginary axis (the linear model
#: does not decide: bounded at best, and growing if such an eigenvalue is defective); some grows.
STABLE, MARGINAL, UNSTABLE = "stable", "marginal", "unstable"


@dataclass(frozen=True)
class Mode:
    """One mode: a real eigenvalue, or a complex-conjugate pair given by its member with Im > 0."""

    eigenvalue: complex
    damping_ratio: float | None
    natural_frequency: float
    time_constant: float | None
    dominant_states: tuple[str, ...]

    def to_json(self) -> dict:
        """The mode as strict JSON: the eigenvalue as ``[re, im]``, None for undefined values."""
        return {
            "eigenvalue": [self.eigenvalue.real, self.eigenvalue.imag],
            "damping_ratio": self.damping_ratio,
            "natural_frequency": self.natural_frequency,
            "time_constant": self.time_constant,
            "dominant_states": list(self.dominant_states),
        }


@dataclass(frozen=True)
class ModalAnalysis:
    """The modes of A (slowest first), the stability verdict and the zero tolerance used."""

    modes: tuple[Mode, ...]
    stability: str
    tol: float

    @property
    def stable(self) -> bool:
        """True when every mode decays (asymptotic stability of the local linear model)."""
        return self.stability == STABLE

    def to_json(self) -> dict:
        """``{"modes": [...], "stable": bool, "stability": verdict}``."""
        return {
            "modes": [m.to_json() for m in self.modes],
            "stable": self.stable,
            "stability": self.stability,
        }


def tolerance(A: np.ndarray) -> float:
    """The magnitude below which a part of an eigenvalue of ``A`` counts as zero:
    ``sqrt(eps) * max(1, ||A||_inf)`` (a defective zero eigenvalue is off by about sqrt(eps))."""
    scale = float(np.max(np.sum(np.abs(A), axis=1))) if A.size else 0.0
    return math.sqrt(np.finfo(float).eps) * max(1.0, scale)


def _snap(value: float, tol: float) -> float:
    return 0.0 if abs(value) <= tol else float(value)


def participation(right: np.ndarray, left: np.ndarray) -> np.ndarray:
    """The participation factors |v_k w_k| / |w^H v| of one mode; |v_k| / max |v| when the
    eigenvalue is defective (w^H v = 0 up to rounding: no factors exist)."""
    v = right / np.linalg.norm(right)
    w = left / np.linalg.norm(left)
    overlap = abs(np.vdot(w, v))
    if overlap <= math.sqrt(np.finfo(float).eps):
        return np.abs(v) / np.max(np.abs(v))
    return np.abs(v * np.conj(w)) / overlap


def mode_of(eigenvalue: complex, weights: np.ndarray, states: tuple[str, ...]) -> Mode:
    """The mode of one eigenvalue (parts already snapped to zero), given the states' weights in
    it (:func:`participation`)."""
    sigma = eigenvalue.real
    wn = abs(eigenvalue)
    top = float(np.max(weights)) if weights.size else 0.0
    order = sorted(range(len(states)), key=lambda k: -weights[k])
    dominant = tuple(states[k] for k in order if top > 0 and weights[k] >= DOMINANCE * top)
    return Mode(
        eigenvalue=complex(sigma, eigenvalue.imag),
        damping_ratio=None if wn == 0 else -sigma / wn + 0.0,
        natural_frequency=wn,
        time_constant=None if sigma == 0 else -1.0 / sigma,
        dominant_states=dominant,
    )


def modes(A: np.ndarray, states: tuple[str, ...] | list[str]) -> ModalAnalysis:
    """The modes of the square matrix ``A`` whose rows and columns are ``states``, slowest
    (smallest natural frequency) first, and the stability verdict (see the module docstring)."""
    A = np.asarray(A, dtype=float)
    states = tuple(states)
    if A.shape != (len(states), len(states)):
        raise ModelgenError(f"A is {A.shape[0]}x{A.shape[1]} but names {len(states)} states")
    if not np.all(np.isfinite(A)):
        raise ModelgenError("A has an entry that is not a finite number: no modes")
    tol = tolerance(A)
    if not states:
        return ModalAnalysis(modes=(), stability=STABLE, tol=tol)
    values, left, right = scipy.linalg.eig(A, left=True, right=True)
    found: list[Mode] = []
    for k, lam in enumerate(values):
        lam = complex(_snap(lam.real, tol), _snap(lam.imag, tol))
        if lam.imag < 0:  # its conjugate, with the conjugate eigenvectors, is the mode
            continue
        found.append(mode_of(lam, participation(right[:, k], left[:, k]), states))
    found.sort(key=lambda m: (m.natural_frequency, m.eigenvalue.real, m.eigenvalue.imag))
    reals = [m.eigenvalue.real for m in found]
    stability = STABLE
    if any(r == 0 for r in reals):
        stability = MARGINAL
    if any(r > 0 for r in reals):
        stability = UNSTABLE
    return ModalAnalysis(modes=tuple(found), stability=stability, tol=tol)
