"""The STA differentiator (eq. 6.3) as a discrete estimator: a sample step, its sub-step rule.

The firmware receives one measurement y_k per sample period dt and holds it (zero-order hold);
the step integrates eq. 6.3 over dt with classic RK4 in n equal sub-steps. The sub-step rule
(:func:`substeps`) comes from the linear part of the sigmoid STA at e = 0: with
s(e) = tanh(b e / 2) ~ b e / 2, gamma2' = k2 s(e) and gamma1' = gamma2 + ... make an undamped
oscillator of frequency omega = sqrt(k2 b / 2) (:func:`linear_frequency`), and the term
k1 |e|^(1/2) s(e) has the largest slope k1 sqrt(b) C with C = max_u (u^(-1/2) tanh(u/2) / 2 +
u^(1/2) sech^2(u/2) / 2) = 0.6351 (at u = b e = 1.24; :data:`SLOPE_CONSTANT`), a real decay
rate. RK4 is stable up to h rate = 2.83 on the imaginary axis and 2.79 on the real one; modelgen
takes h max(omega, k1 sqrt(b) C) <= 1 (a margin of 2.8 on both, RK4's amplitude error per
sub-step (h omega)^6 / 144 < 0.7 %): n = ceil(dt max(omega, k1 sqrt(b) C)).

b is not printed: :func:`modelgen.controllers.sta.sigmoid_slope` (s(delta) = 0.99 at the
sensor's resolution delta) ties it to the instrument.

Convergence condition (:func:`convergence_warning`): Levant (1998, "Robust exact
differentiation via sliding mode technique", Automatica 34(3), condition (7)) for the sign
version with |y''| <= L: k2 > L and k1^2 >= 4 L (k2 + L) / (k2 - L). The sigmoid version
converges only to a band around e = 0 (of width ~ 1/b), so the condition is necessary
background rather than a proof; modelgen warns when it fails.

:func:`performance` measures the finite-time convergence and the chattering level of the
discrete estimator on a test signal (docs/thrusters.md, "STA as a discrete estimator").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from modelgen.analysis.metrics import settling_time

__all__ = [
    "SLOPE_CONSTANT",
    "linear_frequency",
    "damping_rate",
    "substeps",
    "sta_rhs_numpy",
    "sta_step",
    "convergence_warning",
    "Performance",
    "settle_band",
    "converged_at",
    "chattering",
    "judge",
    "total_variation_ratio",
    "rms_error",
    "performance",
    "performance_table",
    "TABLE_DTS",
    "TABLE_B_FACTORS",
    "DiscreteSta",
]

#: max over u > 0 of d/du [u^(1/2) tanh(u / 2)]: the steepest slope of |e|^(1/2) s(e) per
#: k1 sqrt(b) (u = b e).
SLOPE_CONSTANT = 0.6351247


def linear_frequency(k2: float, b: float) -> float:
    """omega = sqrt(k2 b / 2): the undamped oscillation of eq. 6.3 linearised at e = 0."""
    return math.sqrt(k2 * b / 2.0)


def damping_rate(k1: float, b: float) -> float:
    """k1 sqrt(b) C: the largest slope of k1 |e|^(1/2) s(e) (a real decay rate)."""
    return k1 * math.sqrt(b) * SLOPE_CONSTANT


def substeps(k1: float, k2: float, b: float, dt: float) -> int:
    """RK4 sub-steps per sample: n = ceil(dt max(omega, k1 sqrt(b) C)) (module docstring)."""
    rate = max(linear_frequency(k2, b), damping_rate(k1, b))
    return max(1, math.ceil(dt * rate - 1e-12))


def sta_rhs_numpy(
    y: np.ndarray, g1: np.ndarray, g2: np.ndarray, k1, k2, b
) -> tuple[np.ndarray, np.ndarray]:
    """(gamma1', gamma2') of eq. 6.3 per channel (numpy; s(e) = tanh(b e / 2))."""
    e = y - g1
    s = np.tanh(b * e / 2.0)
    return g2 + k1 * np.sqrt(np.abs(e)) * s, k2 * s


def sta_step(gamma: np.ndarray, y: np.ndarray, k1, k2, b, dt: float, n: int) -> np.ndarray:
    """One sample of the STA: ``gamma`` [..., 2] = (gamma1, gamma2) per channel, ``y`` held,
    RK4 in ``n`` sub-steps of dt / n. Returns the new gamma."""
    h = dt / n
    g1, g2 = np.array(gamma[..., 0], dtype=float), np.array(gamma[..., 1], dtype=float)
    for _ in range(n):
        a1, a2 = sta_rhs_numpy(y, g1, g2, k1, k2, b)
        b1, b2 = sta_rhs_numpy(y, g1 + h / 2 * a1, g2 + h / 2 * a2, k1, k2, b)
        c1, c2 = sta_rhs_numpy(y, g1 + h / 2 * b1, g2 + h / 2 * b2, k1, k2, b)
        d1, d2 = sta_rhs_numpy(y, g1 + h * c1, g2 + h * c2, k1, k2, b)
        g1 = g1 + h / 6 * (a1 + 2 * b1 + 2 * c1 + d1)
        g2 = g2 + h / 6 * (a2 + 2 * b2 + 2 * c2 + d2)
    return np.stack([g1, g2], axis=-1)


def convergence_warning(k1: float, k2: float, lipschitz: float, name: str = "STA") -> str | None:
    """One line when (k1, k2) violate Levant's (1998) sufficient condition for |y''| <= L
    (k1, k2 > 0, k2 > L, k1^2 >= 4 L (k2 + L) / (k2 - L)); None when they satisfy it."""
    L = lipschitz
    if not (k1 > 0 and k2 > 0):
        return f"{name}: gains k1 = {k1:g}, k2 = {k2:g} must be positive (eq. 6.3)"
    if not k2 > L:
        return (f"{name}: k2 = {k2:g} <= L = {L:g}: Levant's (1998) sufficient condition "
                "k2 > L fails")  # fmt: skip
    need = 4 * L * (k2 + L) / (k2 - L)
    if k1 * k1 < need:
        return (f"{name}: k1^2 = {k1 * k1:g} < 4 L (k2 + L) / (k2 - L) = {need:g} (L = {L:g}): "
                "Levant's (1998) sufficient condition fails")  # fmt: skip
    return None


@dataclass(frozen=True)
class Performance:
    """The discrete estimator on one signal: when the derivative error entered its band for
    good, and its RMS afterwards."""

    dt: float
    b: float
    substeps: int
    t_converged: float | None
    chattering_rms: float | None


def settle_band(error: np.ndarray, peak: float, rel: float = 0.1, spread: float = 4.0) -> float:
    """The convergence band: the larger of ``rel`` x the derivative's peak and ``spread`` x
    the error's RMS over the last half of the run (its steady chattering; a quantised
    measurement makes the estimate chatter, and a band below that level is never entered)."""
    tail = error[len(error) // 2 :]
    return max(rel * peak, spread * float(np.sqrt(np.mean(tail**2))))


def converged_at(t: np.ndarray, error: np.ndarray, band: float) -> float | None:
    """The first time after which |error| stays within ``band`` to the end (None: never)."""
    return settling_time(t, np.abs(error), band)


def chattering(t: np.ndarray, error: np.ndarray, t_conv: float | None) -> float | None:
    """RMS of ``error`` from ``t_conv`` on (None when it never converged)."""
    if t_conv is None:
        return None
    tail = error[t >= t_conv]
    return float(np.sqrt(np.mean(tail**2)))


def total_variation_ratio(estimate: np.ndarray, true: np.ndarray) -> float | None:
    """Chattering as the estimate's total variation sum |v_k+1 - v_k| over the true velocity's
    on the same samples (1: no more movement than the signal; None when the true velocity is
    constant)."""
    tv_true = float(np.sum(np.abs(np.diff(np.asarray(true, dtype=float)))))
    if tv_true == 0.0:
        return None
    return float(np.sum(np.abs(np.diff(np.asarray(estimate, dtype=float))))) / tv_true


def rms_error(estimate: np.ndarray, true: np.ndarray) -> float:
    """The RMS of estimate - true over the whole run (the transient included)."""
    return float(np.sqrt(np.mean((np.asarray(estimate) - np.asarray(true)) ** 2)))


def judge(
    t: np.ndarray, estimate: np.ndarray, true: np.ndarray
) -> tuple[float | None, float | None]:
    """(t_converged, chattering RMS) of a derivative estimate against the true derivative,
    with the band of :func:`settle_band`."""
    err = np.asarray(estimate) - np.asarray(true)
    tc = converged_at(t, err, settle_band(err, float(np.max(np.abs(true)))))
    return tc, chattering(t, err, tc)


def performance(
    k1: float,
    k2: float,
    b: float,
    dt: float,
    amplitude: float = 0.1,
    omega: float = 1.0,
    horizon: float = 20.0,
    quantum: float = 0.0,
) -> Performance:
    """Run the discrete STA (gamma(0) = 0, :func:`substeps` rule) on y = A sin(omega t)
    sampled every ``dt`` (quantised to ``quantum`` when positive; y'(0) = A omega, so there
    is a transient) and judge gamma2 against y' (:func:`judge`)."""
    n = substeps(k1, k2, b, dt)
    t = np.arange(int(round(horizon / dt)) + 1) * dt
    y = amplitude * np.sin(omega * t)
    if quantum > 0:
        y = np.round(y / quantum) * quantum
    gamma = np.zeros(2)
    est = np.empty(len(t))
    for k in range(len(t)):
        # the estimate the controller uses at t_k: gamma2 after the step fed with y_k
        gamma = sta_step(gamma, y[k], k1, k2, b, dt, n)
        est[k] = gamma[1]
    tc, rms = judge(t, est, amplitude * omega * np.cos(omega * t))
    return Performance(dt, b, n, tc, rms)


#: The sample periods (s) of :func:`performance_table`: 100 Hz, the 50 Hz loop, a 30 Hz camera,
#: a 20 Hz sensor.
TABLE_DTS = (0.01, 0.02, 1 / 30, 0.05)
#: The multiples of the documented b (s(resolution) = 0.99) in :func:`performance_table`.
TABLE_B_FACTORS = (0.1, 1.0, 10.0)


def performance_table(
    k1: float, k2: float, b_rule: float, quantum: float,
    dts: tuple[float, ...] = TABLE_DTS, factors: tuple[float, ...] = TABLE_B_FACTORS,
) -> list[dict]:  # fmt: skip
    """:func:`performance` over sample periods x multiples of b (rows as plain dicts)."""
    rows = []
    for dt in dts:
        for f in factors:
            p = performance(k1, k2, b_rule * f, dt, quantum=quantum)
            row = {"dt": dt, "b_factor": f, "b": p.b, "substeps": p.substeps}
            rows.append({**row, "t_converged": p.t_converged, "chattering_rms": p.chattering_rms})
    return rows


@dataclass(frozen=True)
class DiscreteSta:
    """The discrete STA inside a sampled-data law, as the report reads it: the gains, each
    channel's sigmoid slope and RK4 sub-steps, the plant state each channel estimates, the
    entry of the law's recorded state holding that estimate (gamma2), and its discretisation
    and form (:mod:`modelgen.controllers.sta_implicit`)."""

    k1: float
    k2: float
    b: tuple[float, ...]
    substeps: tuple[int, ...]
    estimates: tuple[str, ...]
    index: tuple[int, ...]
    discretisation: str = "explicit"
    form: str = "sigmoid"
