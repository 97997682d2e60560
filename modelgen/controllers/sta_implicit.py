"""The implicit (backward) Euler STA differentiator (eq. 6.3): one update per sample, no sub-steps.

With the measurement y held over the sample period h, the implicit Euler step of

    gamma1' = gamma2 + k1 |e|^(1/2) s(e),    gamma2' = k2 s(e),    e = y - gamma1

evaluates the right-hand side at the *new* error e+ = y - gamma1+:

    gamma2+ = gamma2 + h k2 s(e+),    gamma1+ = gamma1 + h gamma2+ + h k1 |e+|^(1/2) s(e+).

Eliminating gamma1+ and gamma2+ leaves one scalar equation in e+, with z = y - gamma1 - h gamma2
the error the state would have if the sample moved it by its derivative estimate alone:

    F(e+) = e+ + (h k1 |e+|^(1/2) + h^2 k2) s(e+) - z = 0.                           (*)

**Sign form** (s = sign, set-valued at 0: the differentiator of Levant 1998): (*) has the closed
form of the implicit super-twisting differentiator of Mojallizadeh, Brogliato and Acary (2021,
"Time-discretizations of differentiators: design of implicit algorithms and comparative
analysis", Int. J. Robust Nonlinear Control 31(16)), the backward Euler STA of Brogliato,
Polyakov and Efimov (2020, IEEE TAC 65(8)) written for the differentiator. With q = h^2 k2,
c = h k1:

* |z| <= q: e+ = 0 (the estimate lands on the measurement; s = z / q in [-1, 1]);
* |z| > q: s = sign(z) and r = |e+|^(1/2) solves r^2 + c r + q - |z| = 0:
  r = (sqrt(c^2 + 4 (|z| - q)) - c) / 2, e+ = sign(z) r^2.

One square root, no division by a state, no chattering from the discretisation: inside the band
the update is exactly the linear map above. Their gains in Levant's notation
(z0' = -lambda1 L^(1/2) |z0 - f|^(1/2) sign(z0 - f) + z1, z1' = -lambda0 L sign(z0 - f)) are
lambda1 L^(1/2) = k1 and lambda0 L = k2 (the thesis' k1 multiplies the square-root term, k2
the sign term).

**Sigmoid form** (s(e) = tanh(b e / 2), the thesis' eq. 6.3): F is odd in (e, z), strictly
increasing (F' >= 1) and F(0) = -z, so (*) has one root, in [min(0, z), max(0, z)]. It is solved
by :data:`NEWTON_STEPS` safeguarded Newton steps from the sign form's root: a step that leaves
the current bracket is replaced by the bracket's midpoint (bisection), so every step keeps the
root bracketed. The derivative is F'(e) = 1 + c |t| / (2 r) + (c r + q) (b / 2) (1 - t^2) with
t = s(e), r = |e|^(1/2) (the term |t| / (2 r) is 0 at e = 0, its limit).

The C firmware (templates/c/firmware.c.jinja, ``*_sta_step`` with ``method`` 1 or 2) performs
the same operations in the same order as :func:`implicit_sign_step` and
:func:`implicit_sigmoid_step`. :func:`replay_channels` runs a continuous loop's recorded
positions through every discretisation (:data:`VARIANTS`) for the report's comparison.
"""

from __future__ import annotations

import math

import numpy as np

from modelgen.controllers.sta_discrete import (
    judge,
    rms_error,
    substeps,
    total_variation_ratio,
)

__all__ = [
    "NEWTON_STEPS",
    "DISCRETISATIONS",
    "FORMS",
    "METHODS",
    "method_code",
    "newton_steps_needed",
    "residual",
    "implicit_sign_step",
    "implicit_sigmoid_step",
    "implicit_step",
    "VARIANTS",
    "discrete_step",
    "replay",
    "replay_channels",
    "REPLAY_RULE",
]

#: Newton steps per sample of the sigmoid form: modelgen rule, the smallest count whose worst
#: relative residual |F(e+)| / |z| is at double rounding (< 1e-13) for |z| from 1e-7 to 1 m
#: with thesis-6.6's gains (k1 = 2.5, k2 = 1.5 sqrt(2.5)) and thesis-6.5's (85, 60), b from
#: 1 mm and 2.8 mm, h = 20 ms and 1 ms (:func:`newton_steps_needed`; docs/thrusters.md).
NEWTON_STEPS = 5

#: ``sta_discretisation``: today's explicit RK4 with sub-steps, or the implicit Euler update.
DISCRETISATIONS = ("explicit", "implicit")
#: ``sta_form``: the thesis' sigmoid s(e) = tanh(b e / 2), or Levant's sign.
FORMS = ("sigmoid", "sign")
#: The firmware's ``method`` code of each (discretisation, form) it implements.
METHODS = {("explicit", "sigmoid"): 0, ("implicit", "sigmoid"): 1, ("implicit", "sign"): 2}


def method_code(discretisation: str, form: str) -> int:
    """The firmware's ``sta[c].method`` of a (discretisation, form); ValueError for the
    explicit sign form (its RK4 step would need unbounded sub-steps: sign has no slope)."""
    try:
        return METHODS[(discretisation, form)]
    except KeyError:
        raise ValueError(
            f"sta_discretisation = {discretisation!r} with sta_form = {form!r} is not "
            "implemented: the sign form is discretised implicitly only (sta_discretisation = "
            "'implicit')"
        ) from None


def residual(e, z, k1, k2, b, h: float, form: str = "sigmoid"):
    """F(e) of the implicit equation (*) (module docstring); for the sign form s(0) = 0."""
    e = np.asarray(e, dtype=float)
    s = np.sign(e) if form == "sign" else np.tanh(0.5 * b * e)
    return e + (h * k1 * np.sqrt(np.abs(e)) + h * h * k2) * s - z


def _sign_root(z, q, c):
    """The sign form's e+ of (*) for z (q = h^2 k2, c = h k1)."""
    a = np.abs(z) - q
    r = 0.5 * (np.sqrt(c * c + 4.0 * np.maximum(a, 0.0)) - c)
    return np.where(a > 0.0, np.copysign(r * r, z), 0.0)


def implicit_sign_step(gamma: np.ndarray, y, k1, k2, h: float) -> np.ndarray:
    """One implicit Euler sample of the sign-form STA: ``gamma`` [..., 2] = (gamma1, gamma2)
    per channel, ``y`` the held measurement. Returns the new gamma (closed form)."""
    g1, g2 = np.asarray(gamma[..., 0], dtype=float), np.asarray(gamma[..., 1], dtype=float)
    q, c = h * h * k2, h * k1
    z = y - g1 - h * g2
    e = _sign_root(z, q, c)
    s = np.where(np.abs(z) - q > 0.0, np.sign(z), z / q)
    return np.stack([y - e, g2 + h * k2 * s], axis=-1)


def implicit_sigmoid_step(gamma: np.ndarray, y, k1, k2, b, h: float,
                          steps: int = NEWTON_STEPS) -> np.ndarray:  # fmt: skip
    """One implicit Euler sample of the sigmoid-form STA (eq. 6.3): (*) by ``steps``
    safeguarded Newton steps from the sign form's root (module docstring)."""
    g1, g2 = np.asarray(gamma[..., 0], dtype=float), np.asarray(gamma[..., 1], dtype=float)
    q, c = h * h * k2, h * k1
    z = np.asarray(y - g1 - h * g2, dtype=float)
    lo, hi = np.minimum(z, 0.0), np.maximum(z, 0.0)
    e = _sign_root(z, q, c)
    for _ in range(steps):
        t = np.tanh(0.5 * b * e)
        r = np.sqrt(np.abs(e))
        f = e + (c * r + q) * t - z
        lo, hi = np.where(f > 0.0, lo, e), np.where(f > 0.0, e, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            cusp = np.where(r > 0.0, np.abs(t) / (2.0 * r), 0.0)
        df = 1.0 + c * cusp + (c * r + q) * (0.5 * b) * (1.0 - t * t)
        en = e - f / df
        e = np.where((en >= lo) & (en <= hi), en, 0.5 * (lo + hi))
    return np.stack([y - e, g2 + h * k2 * np.tanh(0.5 * b * e)], axis=-1)


def newton_steps_needed(k1: float, k2: float, b: float, h: float, tol: float = 1e-13,
                        most: int = 12, seed: int = 0) -> int:  # fmt: skip
    """The fewest Newton steps of :func:`implicit_sigmoid_step` whose worst relative residual
    |F(e+)| / |z| is below ``tol`` over 20,000 z log-spread from 1e-7 to 1 (both signs)."""
    rng = np.random.default_rng(seed)
    z = rng.choice([-1.0, 1.0], 20000) * 10.0 ** rng.uniform(-7.0, 0.0, 20000)
    gamma = np.stack([-z, np.zeros_like(z)], axis=-1)  # y = 0, gamma2 = 0: z = -gamma1
    for n in range(1, most + 1):
        e = -implicit_sigmoid_step(gamma, 0.0, k1, k2, b, h, steps=n)[..., 0]
        if np.max(np.abs(residual(e, z, k1, k2, b, h)) / np.abs(z)) < tol:
            return n
    raise ValueError(f"Newton on the implicit STA did not reach {tol:g} in {most} steps")


def implicit_step(gamma: np.ndarray, y, k1, k2, b, h: float, form: str) -> np.ndarray:
    """One implicit Euler sample of the STA in ``form`` (``"sigmoid"`` or ``"sign"``)."""
    if form == "sign":
        return implicit_sign_step(gamma, y, k1, k2, h)
    return implicit_sigmoid_step(gamma, y, k1, k2, b, h)


#: The discretisations a replay compares: name -> (sta_discretisation, sta_form).
VARIANTS = {
    "explicit": ("explicit", "sigmoid"),
    "implicit_sigmoid": ("implicit", "sigmoid"),
    "implicit_sign": ("implicit", "sign"),
}


def discrete_step(gamma: np.ndarray, y, k1, k2, b, dt: float, variant: str) -> np.ndarray:
    """One sample of every channel (``gamma`` rows (gamma1, gamma2); ``y``, ``k1``, ``k2``,
    ``b`` per channel) in ``variant`` (:data:`VARIANTS`): RK4 with each channel's sub-step
    rule (:func:`~modelgen.controllers.sta_discrete.substeps`; channels with the same count in
    one call), or the implicit update."""
    discretisation, form = VARIANTS[variant]
    y, k1, k2, b = (np.broadcast_to(np.asarray(v, dtype=float), gamma.shape[:1])
                    for v in (y, k1, k2, b))  # fmt: skip
    if discretisation == "implicit":
        return implicit_step(gamma, y, k1, k2, b, dt, form)
    out = np.empty_like(gamma)
    for c in range(len(y)):
        n = substeps(k1[c], k2[c], b[c], dt)
        args = (float(v) for v in (gamma[c, 0], gamma[c, 1], y[c], k1[c], k2[c], b[c]))
        out[c] = _rk4_channel(*args, dt / n, n)
    return out


def _rk4_channel(g1: float, g2: float, y: float, k1: float, k2: float, b: float, h: float,
                 n: int) -> tuple[float, float]:  # fmt: skip
    """:func:`~modelgen.controllers.sta_discrete.sta_step` of one channel in Python floats:
    the same arithmetic in the same order (a replay runs it 10^5-10^6 times, and numpy's
    per-call cost on scalars is 20 x the arithmetic's; tests/controllers/test_sta_implicit.py
    checks the two agree)."""

    def rhs(a1: float, a2: float) -> tuple[float, float]:
        e = y - a1
        s = math.tanh(b * e / 2.0)
        return a2 + k1 * math.sqrt(abs(e)) * s, k2 * s

    for _ in range(n):
        a1, a2 = rhs(g1, g2)
        b1, b2 = rhs(g1 + h / 2 * a1, g2 + h / 2 * a2)
        c1, c2 = rhs(g1 + h / 2 * b1, g2 + h / 2 * b2)
        d1, d2 = rhs(g1 + h * c1, g2 + h * c2)
        g1, g2 = g1 + h / 6 * (a1 + 2 * b1 + 2 * c1 + d1), g2 + h / 6 * (a2 + 2 * b2 + 2 * c2 + d2)
    return g1, g2


def replay(t: np.ndarray, y: np.ndarray, true: np.ndarray, k1, k2, b,
           gamma0) -> dict[str, list[dict[str, float | None]]] | None:  # fmt: skip
    """Each variant of :data:`VARIANTS` fed the samples ``y`` (columns: channels, each held
    over its sample period, from ``gamma0`` rows (gamma1, gamma2)) and judged per channel
    against ``true``: the estimate's RMS error, its total-variation ratio, t_converged and
    chattering RMS (:func:`~modelgen.controllers.sta_discrete.judge`). None when ``t`` is not
    uniform (no sample period to discretise over)."""
    t = np.asarray(t, dtype=float)
    y, true = np.atleast_2d(np.asarray(y, dtype=float).T).T, np.asarray(true, dtype=float)
    true = true.reshape(y.shape)
    if len(t) < 3:
        return None
    dt = float(t[1] - t[0])
    if not dt > 0 or np.max(np.abs(np.diff(t) - dt)) > 1e-9 * dt:
        return None
    out = {}
    for name in VARIANTS:
        g, est = np.array(gamma0, dtype=float).reshape(-1, 2), np.empty(y.shape)
        for k in range(len(t)):
            # the estimate used at t_k: gamma2 after the sample fed with y_k (as performance())
            g = discrete_step(g, y[k], k1, k2, b, dt, name)
            est[k] = g[:, 1]
        rows = []
        for c in range(y.shape[1]):
            tc, chat = judge(t, est[:, c], true[:, c])
            rows.append({"rms_error": rms_error(est[:, c], true[:, c]),
                         "tv_ratio": total_variation_ratio(est[:, c], true[:, c]),
                         "t_converged": tc, "chattering_rms": chat})  # fmt: skip
        out[name] = rows
    return out


#: How a continuous loop's run is replayed (the report's ``rule``).
REPLAY_RULE = (
    "open-loop replay: each channel's true position on the run's output samples, held over "
    "each sample period, through the discrete STA in each discretisation (the case's gains, b "
    "and gamma(0)), gamma2 against the true velocity; the loop itself ran the continuous STA, "
    "so the closed-loop claims are the continuous form's"
)


def replay_channels(t: np.ndarray, pos: np.ndarray, vel: np.ndarray, names, gains, gamma0
                    ) -> dict | None:  # fmt: skip
    """:func:`replay` of the channels (columns of ``pos``, ``vel``; ``gains`` dicts with k1,
    k2, b; ``gamma0`` rows (gamma1, gamma2)), by variant and channel name, each variant with
    ``t_converged_max`` (None when a channel never converges); None when the samples are not
    uniform."""
    k1, k2, b = (np.array([g[key] for g in gains], dtype=float) for key in ("k1", "k2", "b"))
    r = replay(t, pos, vel, k1, k2, b, gamma0)
    if r is None:
        return None
    out: dict = {"dt": float(t[1] - t[0]), "rule": REPLAY_RULE}
    for v, rows in r.items():
        tcs = [row["t_converged"] for row in rows]
        out[v] = {**dict(zip(names, rows, strict=True)),
                  "t_converged_max": None if None in tcs else float(max(tcs))}  # fmt: skip
    return out
