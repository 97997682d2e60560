"""Appendix D: output-feedback backstepping with feedback linearisation (eqs. 8.56-8.63).

The earth-frame 4-DOF model (states x, y, z, psi and their rates; inputs X, Z, N) is split
into three parts, every piece taken from the model's own right-hand side (nothing typed in):

* x-y plane (eq. 8.56): [x'', y''] = f(psi, x', y') + G(psi, x', y') [psi', X], with f the
  accelerations at psi' = X = 0 and the columns of G their derivatives in psi' and X. The yaw
  rate is a virtual control V1 and V = G^-1 (x_d'' - f - K_p,xy e - K_d,xy e') (eq. 8.58).
* yaw (eqs. 8.59-8.60): e_V1 = psi' - V1 and N = g_4N^-1 (V1' - f4 - K_V1 e_V1), with V1'
  differentiated exactly along the closed loop (chain rule through the model's x-y
  accelerations with X = V2, and through the reference up to its third derivative).
* depth (eqs. 8.61-8.62): Z = g_3Z^-1 (z_d'' - f3 - K_p,z e_z - K_d,z e_z'); the printed
  "K_d,z z'_z" is read as e_z' (docs/errata.md).

det G = (Y_vdot - X_udot) (x' cos psi + y' sin psi) / ((m - X_udot)(m - Y_vdot)): G is singular
whenever the body-frame surge velocity is zero (not only at rest, as the thesis says), and for
every state when X_udot = Y_vdot. The vehicle starts at rest, so G^-1 is replaced by the damped
least-squares inverse (G^T G + eps^2 I)^-1 G^T, eps = ``regularisation`` * |g_X| (|g_X| is the
norm of G's X column, 1 / (m - X_udot)): equal to G^-1 up to a relative O(eps^2 / sigma_min^2),
defined at rest (there it gives V1 = 0 and the X that accelerates the vehicle along its heading).

``velocities = "sta"`` feeds x', y', z' from super-twisting differentiators of the measured
positions (eq. 8.63, :mod:`modelgen.controllers.sta`); psi' is measured (a gyroscope).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp

from modelgen.controllers.base import (
    MONITOR_ROLE,
    ArgSpec,
    CaseCheck,
    CaseRun,
    Controller,
    DesignContext,
    FunctionSpec,
    Role,
    Signal,
    StateBlock,
    signal_vector,
)
from modelgen.controllers.registry import register_kind
from modelgen.controllers.schema import Choice, Number, Text, Vector
from modelgen.controllers.sta import levant_gains, sigmoid_slope, sta_block
from modelgen.controllers.sta_implicit import replay_channels
from modelgen.errors import ModelgenError

__all__ = [
    "PlaneDecomposition",
    "decompose",
    "Backstepping",
    "MONITOR_FUNCTION",
    "GAIN_NAMES",
    "CLAIMS",
    "claim_verdicts",
]

#: The extra function that returns V1, V1', e_V1 and det G along a run (role ``monitor``).
MONITOR_FUNCTION = "appd_signals"
#: "after 10 seconds [the errors] converge to an acceptable region near the origin" (fig. 8.3).
CLAIM_TIME_S = 10.0
#: The run-time gains, in the order of the ``k`` argument.
GAIN_NAMES = ("kp_xy", "kd_xy", "k_v1", "kp_z", "kd_z", "eps")
_POSITIONS = ("x", "y", "z", "psi")
# intermediate symbols carry the code generator's reserved prefix (modelgen.codegen.function
# INTERMEDIATE_PREFIX: this layer may not import codegen)
_PREFIX = "_mg_"
_INPUTS = ("X", "Z", "N")


@dataclass(frozen=True)
class PlaneDecomposition:
    """The pieces of eqs. 8.56, 8.59 and 8.61, from a model's rhs (disturbances at zero).

    ``pos`` and ``vel`` are the x, y, z, psi symbols and their rates; ``acc`` the nominal
    accelerations [x'', y'', z'', psi''] as functions of states and inputs."""

    pos: tuple[sp.Symbol, ...]
    vel: tuple[sp.Symbol, ...]
    inputs: dict[str, sp.Symbol]
    acc: tuple[sp.Expr, ...]
    f: tuple[sp.Expr, ...]
    G: sp.ImmutableMatrix
    g3Z: sp.Expr
    g4N: sp.Expr

    @property
    def det_G(self) -> sp.Expr:
        """det G, factored."""
        return sp.factor(sp.simplify(self.G.det()))


def _fail(model, what: str) -> ModelgenError:
    return ModelgenError(f"model {model.name}: backstepping (appendix D) needs {what}")


def _second_order_states(model) -> tuple[tuple[sp.Symbol, ...], tuple[sp.Symbol, ...]]:
    by = {s.name: s for s in model.states}
    rhs = dict(zip(model.states, model.rhs, strict=True))
    missing = [n for n in ("psi", "x", "y", "z") if n not in by]  # yaw first: the design's core
    if missing:
        what = "a yaw state 'psi'" if missing[0] == "psi" else f"a position state {missing[0]!r}"
        raise _fail(model, what)
    pos, vel = [], []
    for name in _POSITIONS:
        label = "a yaw state 'psi'" if name == "psi" else f"a position state {name!r}"
        v = rhs[by[name]]
        if not (isinstance(v, sp.Symbol) and v in rhs):
            raise _fail(model, f"{label} whose derivative is a state (its rate)")
        pos.append(by[name])
        vel.append(v)
    return tuple(pos), tuple(vel)


def _constant(expr: sp.Expr, model) -> bool:
    return not (sp.sympify(expr).free_symbols & set(model.states))


def decompose(model, parameter_values: dict[str, float] | None = None) -> PlaneDecomposition:
    """Split ``model`` as appendix D does (eqs. 8.56, 8.59, 8.61); a ModelgenError naming what
    is missing when the model lacks the structure (no yaw state, an input not entering through
    a constant g_4N or g_3Z, G identically singular with the given parameter values)."""
    pos, vel = _second_order_states(model)
    ins = {s.name: s for s in model.inputs}
    for name in _INPUTS:
        if name not in ins:
            raise _fail(model, f"an input {name!r}")
    rhs = dict(zip(model.states, model.rhs, strict=True))
    zero_d = {d: 0 for d in model.disturbances}
    acc = tuple(sp.expand(sp.sympify(rhs[v]).subs(zero_d)) for v in vel)
    X, Z, N = (ins[n] for n in _INPUTS)
    psid = vel[3]
    for k in (0, 1):
        a = acc[k]
        if any(sp.simplify(sp.diff(a, *w)) != 0 for w in ((psid, 2), (X, 2), (psid, X))):
            raise _fail(model, f"{pos[k].name}'' affine in psi' and X (eq. 8.56)")
        if sp.diff(a, Z) != 0 or sp.diff(a, N) != 0:
            raise _fail(model, f"{pos[k].name}'' free of Z and N (eq. 8.56)")
    G = sp.ImmutableMatrix([[sp.diff(acc[k], psid), sp.diff(acc[k], X)] for k in (0, 1)])
    f12 = [acc[k].subs({psid: 0, X: 0}) for k in (0, 1)]
    g3Z, g4N = sp.diff(acc[2], Z), sp.diff(acc[3], N)
    for g, a, u, eq in ((g3Z, acc[2], Z, "8.61"), (g4N, acc[3], N, "8.59")):
        if not _constant(g, model) or sp.diff(a, u, 2) != 0:
            raise _fail(model, f"input {u.name} entering through a constant gain (eq. {eq})")
    given = parameter_values or {}
    values = {s: given[s.name] for s in model.parameters if s.name in given}
    for g, u in ((g3Z, Z), (g4N, N)):
        if sp.simplify(g.subs(values)) == 0:
            raise _fail(model, f"input {u.name} with a non-zero gain (it is 0)")
    if sp.simplify(G.det().subs(values)) == 0:
        raise _fail(model, "a G (eq. 8.56) that is not singular everywhere (det G = 0)")
    f3 = acc[2].subs(Z, 0)
    f4 = acc[3].subs(N, 0)
    return PlaneDecomposition(pos, vel, ins, acc, (*f12, f3, f4), G, g3Z, g4N)


def _syms(names, suffix: str = "") -> list[sp.Symbol]:
    return [sp.Symbol(f"{n}{suffix}", real=True) for n in names]


@register_kind
class Backstepping(Controller):
    """Appendix D's backstepping + feedback linearisation (eqs. 8.56-8.62), velocities true or
    from STA differentiators (eq. 8.63)."""

    kind = "backstepping"
    fields = {
        "velocities": Choice(default="true", choices=("true", "sta")),
        "kp_xy": Number(required=True, positive=True),
        "kd_xy": Number(required=True, positive=True),
        "k_v1": Number(required=True, positive=True),
        "kp_z": Number(required=True, positive=True),
        "kd_z": Number(required=True, positive=True),
        "regularisation": Number(default=0.01, positive=True),
        "sta_x0": Vector(length=3),
        "sta_resolution": Number(default=1e-3, positive=True),
        # why the verifier does not simulate this case (a finding established elsewhere, e.g.
        # by a test); empty: simulated
        "not_simulated": Text(default=""),
    }
    structural = ("velocities",)

    def __init__(
        self,
        name: str,
        model,
        parts: PlaneDecomposition,
        velocities: str,
        fields: dict[str, Any] | None,
        context: DesignContext | None,
    ) -> None:
        self.name, self.model, self.parts, self.velocities = name, model, parts, velocities
        self.values, self.context = fields, context
        self.description = f"appendix D backstepping, velocities: {velocities}"
        names = [s.name for s in parts.pos[:3]]
        self.r = [
            _syms(names, "_ref"),
            _syms(names, "_ref_dot"),
            _syms(names, "_ref_ddot"),
            _syms(names, "_ref_dddot"),
        ]
        self.k = _syms(GAIN_NAMES)
        self.p = list(model.parameters)
        if velocities == "sta":
            self.gamma = [sp.Symbol(f"gamma{j}_{n}", real=True) for n in names for j in (1, 2)]
            self.sta_k = [
                sp.Symbol(f"{g}_{n}", real=True) for n in names for g in ("k1", "k2", "b")
            ]
            self.vhat = [self.gamma[1], self.gamma[3], self.gamma[5]]
        else:
            self.gamma, self.sta_k, self.vhat = [], [], list(parts.vel[:3])
        self._law = self._derive()

    @classmethod
    def from_case(
        cls, name: str, fields: dict[str, Any], context: DesignContext, design: bool = True
    ) -> Backstepping:
        """The controller of one case, derived from the scenario's model."""
        model = context.model
        parts = context.cached(
            ("appD", model.content_hash), lambda: decompose(model, context.parameter_values)
        )
        return cls(name, model, parts, fields["velocities"], fields if design else None, context)

    # -- the derivation ---------------------------------------------------------------------
    def _derive(self) -> dict[str, sp.Expr]:
        """The law in intermediates: G, f, w, V (eq. 8.58) and V1' by the chain rule through
        them (the entries of G and f depend on psi, x', y'; w also on e, e' and x_d'')."""
        P = self.parts
        x, y, z, psi = P.pos
        xd, yd, zd, psid = P.vel
        kp, kd, kv1, kpz, kdz, eps = self.k
        r, rd, rdd, rddd = self.r
        vx, vy, vz = self.vhat
        sub = {xd: vx, yd: vy, zd: vz}
        defs: list[tuple[sp.Symbol, sp.Expr]] = []
        trig: dict[sp.Expr, sp.Symbol] = {}

        def let(name: str, expr: sp.Expr) -> sp.Symbol:
            sym = sp.Symbol(f"{_PREFIX}{name}", real=True)
            defs.append((sym, sp.sympify(expr).subs(trig)))
            return sym

        # cos psi and sin psi once: every piece below is full of them
        trig = {sp.cos(psi): let("cpsi", sp.cos(psi)), sp.sin(psi): let("spsi", sp.sin(psi))}

        Gx = [[sp.sympify(P.G[i, j]).subs(sub) for j in (0, 1)] for i in (0, 1)]
        fx = [sp.sympify(e).subs(sub) for e in P.f]
        G = sp.Matrix(2, 2, lambda i, j: let(f"G{i + 1}{j + 1}", Gx[i][j]))
        f = [let(f"f{i + 1}", fx[i]) for i in (0, 1)]
        e, ed = [x - r[0], y - r[1]], [vx - rd[0], vy - rd[1]]
        w = [let(f"w{i + 1}", rdd[i] - f[i] - kp * e[i] - kd * ed[i]) for i in (0, 1)]
        # the damped normal equations M V = G^T w, M = G^T G + eps^2 |g_X|^2 I, solved in
        # intermediates (Cramer's rule), and V1' from their derivative M V' = (G^T w)' - M' V:
        # the same exact V1' as differentiating M^-1 G^T w, at a fraction of the cost
        c = G[0, 1] ** 2 + G[1, 1] ** 2
        m11 = let("M11", G[0, 0] ** 2 + G[1, 0] ** 2 + eps**2 * c)
        m12 = let("M12", G[0, 0] * G[0, 1] + G[1, 0] * G[1, 1])
        m22 = let("M22", c * (1 + eps**2))
        det_m = let("detM", m11 * m22 - m12**2)
        b1 = let("b1", G[0, 0] * w[0] + G[1, 0] * w[1])
        b2 = let("b2", G[0, 1] * w[0] + G[1, 1] * w[1])
        V1 = let("V1", (m22 * b1 - m12 * b2) / det_m)
        X = let("X", (m11 * b2 - m12 * b1) / det_m)
        # the closed-loop rates: psi' measured, x'' = f1 + G11 psi' + G12 X (eq. 8.56, X = V2)
        acc = [let(f"a{i + 1}", f[i] + G[i, 0] * psid + G[i, 1] * X) for i in (0, 1)]
        rates = {psi: psid, vx: acc[0], vy: acc[1]}

        def dot(expr: sp.Expr) -> sp.Expr:
            return sum(sp.diff(expr, q) * dq for q, dq in rates.items())

        Gd = sp.Matrix(2, 2, lambda i, j: let(f"G{i + 1}{j + 1}_dot", dot(Gx[i][j])))
        wd = [
            let(f"w{i + 1}_dot", rddd[i] - dot(fx[i]) - kp * ed[i] - kd * (acc[i] - rdd[i]))
            for i in (0, 1)
        ]
        cd = 2 * (G[0, 1] * Gd[0, 1] + G[1, 1] * Gd[1, 1])
        m11d = 2 * (G[0, 0] * Gd[0, 0] + G[1, 0] * Gd[1, 0]) + eps**2 * cd
        m12d = Gd[0, 0] * G[0, 1] + G[0, 0] * Gd[0, 1] + Gd[1, 0] * G[1, 1] + G[1, 0] * Gd[1, 1]
        m22d = cd * (1 + eps**2)
        res1 = let("r1", Gd[0, 0] * w[0] + Gd[1, 0] * w[1] + G[0, 0] * wd[0] + G[1, 0] * wd[1]
                   - m11d * V1 - m12d * X)  # fmt: skip
        res2 = let("r2", Gd[0, 1] * w[0] + Gd[1, 1] * w[1] + G[0, 1] * wd[0] + G[1, 1] * wd[1]
                   - m12d * V1 - m22d * X)  # fmt: skip
        V1dot = let("V1_dot", (m22 * res1 - m12 * res2) / det_m)
        eV1 = psid - V1
        N = ((V1dot - fx[3] - kv1 * eV1) / P.g4N).subs(trig)
        Z = ((rdd[2] - fx[2] - kpz * (z - r[2]) - kdz * (vz - rd[2])) / P.g3Z).subs(trig)
        self._defs = tuple(defs)
        return {"X": X, "Z": Z, "N": N, "V1": V1, "V1dot": V1dot, "eV1": eV1, "detG": G.det()}

    @property
    def intermediates(self) -> tuple[tuple[sp.Symbol, sp.Expr], ...]:
        return self._defs

    # -- declared structure -----------------------------------------------------------------
    @property
    def signals(self) -> tuple[Signal, ...]:
        what = (
            "plant state (the STA variant reads only x, y, z, psi, psi')"
            if self.gamma
            else "plant state"
        )
        roles = (Role.REFERENCE, Role.REFERENCE_DOT, Role.REFERENCE_DDOT, Role.REFERENCE_DDDOT)
        labels = ("reference positions", "their first derivative", "second", "third")
        args = ("r", "rd", "rdd", "rddd")
        return (
            signal_vector("x", self.model.states, Role.PLANT_STATE, what),
            *(
                signal_vector(a, s, role, lab)
                for a, s, role, lab in zip(args, self.r, roles, labels, strict=True)
            ),
        )

    @property
    def parameters(self) -> tuple[ArgSpec, ...]:
        out = [
            ArgSpec("k", sp.ImmutableMatrix(self.k), "vector", "gains: " + ", ".join(GAIN_NAMES)),
            ArgSpec(
                "p",
                sp.ImmutableMatrix(self.p),
                "vector",
                "model parameters: " + ", ".join(s.name for s in self.p),
            ),
        ]
        if self.sta_k:
            out.append(
                ArgSpec(
                    "sta_k",
                    sp.ImmutableMatrix(self.sta_k),
                    "vector",
                    "STA gains per channel: k1, k2, b",
                )
            )
        return tuple(out)

    @property
    def state_blocks(self) -> tuple[StateBlock, ...]:
        if not self.gamma:
            return ()
        return (sta_block("sta", self.parts.pos[:3], self.gamma, self.sta_k),)

    @property
    def output(self) -> ArgSpec:
        law = self._law
        u = [law[s.name] for s in self.model.inputs]
        return ArgSpec(
            "u",
            sp.ImmutableMatrix(u),
            "vector",
            "control input: " + ", ".join(s.name for s in self.model.inputs),
        )

    @property
    def output_doc(self) -> str:
        return (
            "Backstepping with feedback linearisation (appendix D, eqs. 8.58, 8.60, 8.62), "
            f"velocities {'from STA differentiators (eq. 8.63)' if self.gamma else 'measured'}."
        )

    def extra_functions(self) -> tuple[FunctionSpec, ...]:
        """``appd_signals``: V1 (eq. 8.58), V1' (exact), e_V1 and det G (role ``monitor``)."""
        law = self._law
        out = ArgSpec(
            "s",
            sp.ImmutableMatrix([law[k] for k in ("V1", "V1dot", "eV1", "detG")]),
            "vector",
            "V1, dV1/dt, e_V1 = psi' - V1, det G",
        )
        return (
            FunctionSpec(
                MONITOR_FUNCTION,
                self.arguments(),
                (out,),
                "Virtual control V1, its exact time derivative along the closed "
                "loop, e_V1 and det G (appendix D).",
                self.intermediates,
                role=MONITOR_ROLE,
            ),
        )

    def structure(self) -> dict[str, Any]:
        return {"velocities": self.velocities}

    def not_runnable(self) -> str | None:
        """The case's ``not_simulated`` reason, if it gives one."""
        return (self.values or {}).get("not_simulated") or None

    # -- numbers from the design ------------------------------------------------------------
    def _need(self) -> dict[str, Any]:
        if self.values is None:
            raise ModelgenError(f"controller {self.name}: structure only (no design)")
        return self.values

    def sta_gains(self) -> list[dict[str, float]]:
        """Per channel x, y, z: L, k1, k2, b by the documented rules (docs/controllers.md):
        L = |x_i''(0)| the design demands at t = 0, |x_d''(0) - K_p e(0) - K_d e'(0)|, with
        e'(0) = x'(0) - x_d'(0); k1, k2 = Levant's gains; b from ``sta_resolution``."""
        v, ctx = self._need(), self.context
        sig = ctx.reference_t
        if sig is None or ctx.x0 is None:
            raise ModelgenError(f"controller {self.name}: the STA rule needs [reference] x(t)")
        from modelgen.controllers.signals import TIME

        r0 = [[float(e.subs(TIME, 0)) for e in sig.derivative(k)] for k in (0, 1, 2)]
        x0 = ctx.x0
        out = []
        for i in range(3):
            kp, kd = (v["kp_xy"], v["kd_xy"]) if i < 2 else (v["kp_z"], v["kd_z"])
            e0, ed0 = x0[i] - r0[0][i], x0[4 + i] - r0[1][i]
            L = abs(r0[2][i] - kp * e0 - kd * ed0)
            k1, k2 = levant_gains(L)
            out.append({"L": L, "k1": k1, "k2": k2, "b": sigmoid_slope(v["sta_resolution"])})
        return out

    def parameter_values(self) -> dict[str, np.ndarray]:
        v = self._need()
        p = self.context.parameter_values
        k = [v[n] for n in GAIN_NAMES[:-1]] + [v["regularisation"]]
        out = {"k": np.array(k), "p": np.array([p[s.name] for s in self.p])}
        if self.sta_k:
            out["sta_k"] = np.array([[c["k1"], c["k2"], c["b"]] for c in self.sta_gains()]).ravel()
        return out

    def initial_state(self) -> dict[str, np.ndarray]:
        if not self.gamma:
            return {}
        g1 = self._need()["sta_x0"]
        if g1 is None:
            raise ModelgenError(f"controller {self.name}: velocities = 'sta' needs sta_x0")
        # gamma2(0) = 0: the thesis prints only the position estimates x_p, y_p, z_p
        return {"sta": np.array([[g, 0.0] for g in g1]).ravel()}

    def example_inputs(self) -> dict[str, list[float]]:
        out = super().example_inputs()
        x = [0.5, -0.3, 1.0, 0.4, 1.0, 0.5, 0.1, 0.2]  # moving forward: det G != 0
        out["x"] = x[: self.model.n_states]
        out["k"] = [10.0, 8.0, 100.0, 20.0, 16.0, 0.01]
        if self.sta_k:
            out["sta_k"] = [40.0, 800.0, 100.0] * 3
            out["sta"] = [0.5, 1.0, -0.3, 0.5, 1.0, 0.1]
        return out

    # -- reports and checks ------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        """det G, its singular set, the printed claim about it, and the design rules."""
        P = self.parts
        out: dict[str, Any] = {
            "det_G": str(P.det_G),
            "singular_set": singular_set(P),
            "g3Z": str(P.g3Z),
            "g4N": str(P.g4N),
            "start_rule": "damped least-squares inverse (G^T G + eps^2 I)^-1 G^T, eps = "
            "regularisation * |g_X|",
        }
        if self.values is not None:
            out["regularisation"] = self.values["regularisation"]
            if self.sta_k:
                out["sta"] = {n: c for n, c in zip("xyz", self.sta_gains(), strict=True)}
        return out

    def run_metrics(self, run: CaseRun) -> dict[str, Any]:
        """Peaks of |V1| and of each input (|N| above all: K_V1 = 1000 is aggressive), and the
        verdicts on the appendix's claims (:func:`claim_verdicts`) under ``claims``."""
        mon = run.metrics.get("monitor", {}).get(MONITOR_FUNCTION, {})
        u = np.asarray(run.samples.get("u", np.zeros((0, len(_INPUTS)))), dtype=float)
        fin = u[np.all(np.isfinite(u), axis=1)]
        names = [s.name for s in self.model.inputs]
        peaks = {n: float(np.abs(fin[:, j]).max()) if len(fin) else None
                 for j, n in enumerate(names)}  # fmt: skip
        out = {
            "peak_abs_V1": (mon.get("peak_abs") or [None])[0],
            "peak_abs_input": peaks,
            "claims": claim_verdicts(run),
        }
        if self.gamma and len(run.samples.get("t", [])) > 2:
            out["sta_discretisations"] = self._sta_replay(run.samples)
        return out

    def _sta_replay(self, smp: dict) -> dict | None:
        """The run's x, y, z through the discrete STA, explicit and implicit (an open-loop
        replay: :func:`~modelgen.controllers.sta_implicit.replay_channels`)."""
        t, x = np.asarray(smp["t"], dtype=float), np.asarray(smp["x"], dtype=float)
        names = list(self.model.states)
        pos = x[:, [names.index(p) for p in self.parts.pos[:3]]]
        vel = x[:, [names.index(v) for v in self.parts.vel[:3]]]
        ok = np.all(np.isfinite(x), axis=1)
        g0 = np.asarray(self.initial_state()["sta"], dtype=float).reshape(3, 2)
        return replay_channels(t[ok], pos[ok], vel[ok], list("xyz"), self.sta_gains(), g0)

    def figures(self, sig: dict[str, Any]) -> list[dict[str, Any]]:
        """Figures 8.1-8.5 as data (drawn by the verifier's report): the STA estimates against
        the true velocities, the x-y path against the reference, the tracking errors, and V1,
        X, N, Z. ``sig``: a run's samples (``t``, ``x``, ``xr``, ``u``, ``blocks``,
        ``monitor``)."""
        t, x, xr, u = (np.asarray(sig[k], dtype=float) for k in ("t", "x", "xr", "u"))
        idx = [list(self.model.states).index(p) for p in self.parts.pos]
        pos, vel = x[:, idx[:3]], x[:, [list(self.model.states).index(v) for v in
                                        self.parts.vel[:3]]]  # fmt: skip
        ref = xr[:, idx[:3]]
        out = []
        if self.gamma and "sta" in sig.get("blocks", {}):
            est = np.asarray(sig["blocks"]["sta"], dtype=float)[:, 1::2]
            out.append({"file": "sta", "title": "STA velocity estimates (fig. 8.1)", "panels": [
                {"ylabel": f"{n}' [m/s]", "series": [("true", t, vel[:, i], "-"),
                                                     ("STA estimate", t, est[:, i], "--")]}
                for i, n in enumerate("xyz")]})  # fmt: skip
        out.append({"file": "path", "title": "x-y path (figs. 8.2, 8.5)", "xlabel": "x [m]",
                    "panels": [{"ylabel": "y [m]", "series": [
                        ("reference", ref[:, 0], ref[:, 1], "k--"),
                        ("vehicle", pos[:, 0], pos[:, 1], "-")]}]})  # fmt: skip
        out.append({"file": "errors", "title": "tracking errors (fig. 8.3)", "panels": [
            {"ylabel": f"e_{n} [m]", "series": [(f"e_{n}", t, pos[:, i] - ref[:, i], "-")]}
            for i, n in enumerate("xyz")]})  # fmt: skip
        v1 = np.asarray(sig.get("monitor", {}).get(MONITOR_FUNCTION, np.full((len(t), 4),
                                                                             np.nan)))  # fmt: skip
        names = [s.name for s in self.model.inputs]
        panels = [{"ylabel": "V1 [rad/s]", "series": [("V1", t, v1[:, 0], "-")]}]
        panels += [{"ylabel": n, "series": [(n, t, u[:, names.index(n)], "-")]}
                   for n in ("X", "N", "Z")]  # fmt: skip
        out.append({"file": "controls", "title": "V1, X, N, Z (fig. 8.4)", "panels": panels})
        return out

    def checks(self, run: CaseRun) -> list[CaseCheck]:
        """The run's outcome, and each claim's verdict recorded (:func:`claim_verdicts`; a
        finding passes when the run established it)."""
        m = run.metrics
        out = [
            CaseCheck(
                "outcome_reported",
                m["status"] in ("ok", "integration_failed"),
                _how(m),
                "closed-loop outcome reported (finding when it breaks down)",
            )
        ]
        claims = m.get("claims") or claim_verdicts(run)
        for cid, c in claims.items():
            out.append(
                CaseCheck(
                    f"claim_{cid}",
                    True,
                    f"'{c['text']}': {c['verdict']}: {c['evidence']}",
                    "claim verdict recorded",
                )
            )
        return out


def _how(m: dict[str, Any]) -> str:
    mon = m.get("monitor", {}).get(MONITOR_FUNCTION, {})
    peak = mon.get("peak_abs") or [float("nan")] * 4
    final = mon.get("final_abs") or [float("nan")] * 4
    min_det = (mon.get("min_abs") or [float("nan")] * 4)[3]
    return (
        f"status {m['status']}"
        + ("" if m["status"] == "ok" else f" at t = {m['t_event']:.4g} s")
        + f"; over [0, {m['t_end']:.4g}] s: peak |V1| = {peak[0]:.4g} rad/s, peak "
        f"|V1'| = {peak[1]:.4g} rad/s^2, min |det G| = {min_det:.3g}, "
        f"last |det G| = {final[3]:.3g}"
    )


#: The claims of appendix D's "Simulation Results", by id.
CLAIMS = {
    "near_origin": "the tracking errors converge near the origin",
    "robust": "robust under the disturbances",
    "eV1": "e_V1 -> 0",
}


def claim_verdicts(run: CaseRun) -> dict[str, dict[str, str]]:
    """Each claim's verdict (CONFIRMED, REFUTED or NOT CHECKED) and evidence, by the
    documented rules (docs/verification.md, appendix D):

    * "the tracking errors converge near the origin" (fig. 8.3: "after 10 seconds"): every
      sample of ||e_xyz|| from :data:`CLAIM_TIME_S` to the end of the run within 1 % of
      ||e(0)||; NOT CHECKED when the run ends before :data:`CLAIM_TIME_S`;
    * "robust under the disturbances": the same rule, on a run with tau_E acting (every
      scenario of the appendix has it);
    * "e_V1 -> 0": the final |e_V1| within 1 % of its peak over the run.

    A run that breaks down (non-finite, or the solver's step size vanishing) refutes all
    three."""
    m, smp = run.metrics, run.samples
    ok = m["status"] == "ok"
    t = np.asarray(smp.get("t", []), dtype=float)
    err = (
        np.asarray(smp.get("x", np.zeros((0, 3))), dtype=float)[:, :3]
        - np.asarray(smp.get("xr", np.zeros((0, 3))), dtype=float)[:, :3]
    )
    late = t >= CLAIM_TIME_S
    band = 0.01 * run.initial_error
    worst = float(np.linalg.norm(err[late], axis=1).max()) if late.any() else float("nan")
    if not ok:
        verdict = "REFUTED"
    elif m["t_end"] < CLAIM_TIME_S:
        verdict = f"NOT CHECKED (the run ends at {m['t_end']:.4g} s < {CLAIM_TIME_S:g} s)"
    else:
        verdict = "CONFIRMED" if worst <= band else "REFUTED"
    detail = (
        f"max ||e_xyz|| over [{CLAIM_TIME_S:g}, {m['t_end']:.4g}] s = {worst:.4g} m vs 1 % of "
        f"||e(0)|| = {band:.4g} m; final error {_fmt(m.get('final_error_vector'))} m; "
        f"per-axis IAE {_fmt(m.get('iae_vector'))}; {_how(m)}"
    )
    mon = m.get("monitor", {}).get(MONITOR_FUNCTION, {})
    peak = (mon.get("peak_abs") or [float("nan")] * 4)[2]
    final = (mon.get("final_abs") or [float("nan")] * 4)[2]
    ev = "CONFIRMED" if ok and final <= 0.01 * peak else "REFUTED"
    tau = " (tau_E = 0.001 sin(0.1 t) on all four channels in this run)"
    return {
        "near_origin": {"text": CLAIMS["near_origin"], "verdict": verdict, "evidence": detail},
        "robust": {"text": CLAIMS["robust"], "verdict": verdict, "evidence": detail + tau},
        "eV1": {
            "text": CLAIMS["eV1"],
            "verdict": ev,
            "evidence": f"final |e_V1| = {final:.3g} rad/s, peak {peak:.3g} rad/s (rule: final "
            f"<= 1 % of peak); {_how(m)}",
        },
    }


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]" if values else "n/a"


def singular_set(parts: PlaneDecomposition) -> list[str]:
    """Where det G = 0: each factor of det G that depends on the state, and each that is a
    parameter combination (G singular everywhere when it vanishes)."""
    det = parts.det_G
    num, _ = sp.fraction(sp.together(det))
    states = set(parts.pos) | set(parts.vel)
    out = []
    for fac, _mult in sp.factor_list(num)[1]:
        if fac.free_symbols & states:
            out.append(f"{fac} = 0")
        else:
            out.append(f"{fac} = 0 (parameters: G singular for every state)")
    return out
