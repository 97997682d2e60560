# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Takagi-Sugeno models of the body-frame AUV (thesis sections 3.5 and 4.5)
#
# The thesis approximates eq. 2.1,
#
# $$ \dot p = q w + \tau_p + \xi, \qquad \dot q = -p w, \qquad \dot w = \tau_w, $$
#
# by T-S fuzzy models: rules over the signs (N/Z/P) of premise variables, Jacobian local models
# $A^i$, and centre-average blending $A(z) = \sum_i \alpha_i(z) A^i$ (eqs. 3.4, 3.5). This
# notebook builds both models with `modelgen.analysis`, plots the membership functions and the
# weights $\alpha_i$ along a simulated trajectory, bounds the modelling error and checks
# observability. Figures go to `$MODELGEN_NOTEBOOK_OUT` (a temporary folder by default).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from modelgen.analysis import (  # noqa: E402
    linearize,
    observability,
    orthogonal_decomposition,
    sector_nonlinearity_model,
    thesis_3_5_fuzzy_model,
    thesis_4_5_fuzzy_model,
    ts_error_bounds,
    ts_rank_tests,
    two_set_partition,
)
from modelgen.model.catalog import get_model  # noqa: E402

OUT = Path(os.environ.get("MODELGEN_NOTEBOOK_OUT") or tempfile.mkdtemp(prefix="modelgen-nb02-"))
OUT.mkdir(parents=True, exist_ok=True)
print("figures go to", OUT)

# %% [markdown]
# ## 1. Local models are Jacobians at operating points
# The Jacobian of eq. 2.1 is $[[0, w, q], [-w, 0, -p], [0, 0, 0]]$, so each printed $A^i$ names
# its operating point: $w = A_{12}$, $q = A_{13}$, $p = -A_{23}$.

# %%
ts35 = thesis_3_5_fuzzy_model()
for lm in ts35.local_models:
    pt = {k: lm.point[k] for k in ("p", "q", "w")}
    print(f"A^{lm.name} at {pt}:", np.array(lm.A, dtype=float).tolist())
assert np.allclose(
    np.array(linearize(get_model("auv_body_3dof"), {"p": 3.5, "q": 1.2, "w": 5.3}).A, dtype=float),
    [[0, 5.3, 1.2], [-5.3, 0, -3.5], [0, 0, 0]],
)

# %% [markdown]
# ## 2. Membership functions
# Fig. 3.2 (N/Z/P, here triangular on [-6, 6]) and Figs. 5.3/6.10 (two sets POS1/POS2 of a
# position range, sigmoid or trapezoid). Each set is a SymPy expression and a numpy function.

# %%
part = ts35.rule_base.partitions[0]
z = np.linspace(-8, 8, 801)
pos_sig = two_set_partition("x", 0.0, 2.0, shape="sigmoid")
pos_trap = two_set_partition("x", 0.0, 2.0, shape="trapezoidal")
zx = np.linspace(-0.5, 2.5, 601)
fig, axes = plt.subplots(1, 3, figsize=(12, 3))
for lab, mu in zip(part.labels, part.evaluate(z), strict=True):
    axes[0].plot(z, mu, label=lab)
axes[0].axvspan(part.lo, part.hi, color="0.9", zorder=-1)
axes[0].set_title("N/Z/P (Fig. 3.2)")
for ax, pp, title in ((axes[1], pos_sig, "POS1/POS2 sigmoid"), (axes[2], pos_trap, "trapezoid")):
    for lab, mu in zip(pp.labels, pp.evaluate(zx), strict=True):
        ax.plot(zx, mu, label=lab)
    ax.set_title(title)
for ax in axes:
    ax.legend()
fig.tight_layout()
fig.savefig(OUT / "memberships.png", dpi=80)
print(sp.ccode(part.exprs(sp.Symbol("w", real=True))[1]))

# %% [markdown]
# ## 3. Rule bases and the rule -> local model mapping
# 27 rules over (p, q, w) map onto 4 local models (section 3.5), 9 rules over the measured
# (q, w) onto 6 (section 4.5). The thesis gives no mapping; ours minimises the Jacobian misfit
# at each rule's modal point with every local model used (see docs/analysis.md).

# %%
ts45 = thesis_4_5_fuzzy_model()
for row in ts45.mapping_table():
    print(row)
print("section 3.5 mapping:", [row["local_model"] for row in ts35.mapping_table()])

# %% [markdown]
# ## 4. The weights along a simulated trajectory
# The open-loop AUV of section 4.5 with $\tau_p = 0.1\sin(0.55t)$, $\tau_w = 0.3\sin t$ and
# $\chi_0 = [-1, 0, 1]$; the weights of both models sum to one at every instant.

# %%
model = get_model("auv_body_3dof")
rhs = sp.lambdify([sp.Symbol("t"), *model.states, *model.inputs, *model.disturbances],
                  list(model.rhs), "numpy")


def simulate(t_end=20.0):
    def fun(t, x):
        return rhs(t, *x, 0.1 * np.sin(0.55 * t), 0.3 * np.sin(t), 0.0)

    t = np.linspace(0, t_end, 801)
    sol = solve_ivp(fun, (0, t_end), [-1.0, 0.0, 1.0], t_eval=t, rtol=1e-9, atol=1e-12)
    return sol.t, sol.y


t, x = simulate()
al35 = ts35.alpha({"p": x[0], "q": x[1], "w": x[2]})
al45 = ts45.alpha({"q": x[1], "w": x[2]})
assert np.allclose(al35.sum(axis=0), 1) and np.allclose(al45.sum(axis=0), 1)
fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
axes[0].plot(t, x.T)
axes[0].legend(["p", "q", "w"])
axes[0].set_title("open-loop trajectory")
for i, a in enumerate(al35):
    axes[1].plot(t, a, label=f"alpha_{i + 1} (3.5)")
for i, a in enumerate(al45):
    axes[2].plot(t, a, label=f"alpha_{i + 1} (4.5)")
for ax in axes[1:]:
    ax.legend(ncol=3, fontsize=7)
axes[2].set_xlabel("t [s]")
fig.tight_layout()
fig.savefig(OUT / "alphas.png", dpi=80)

# %% [markdown]
# ## 5. How good is the blended model along the trajectory?
# $\eta = f(x) + g u - A(z)x - B(z)u$ is the integrated modelling error of eq. 3.5. The thesis'
# local models carry no affine term, so for this bilinear $f$ the error at an operating point is
# $-f(x_0)$, not zero.

# %%
blend = ts35.blended_numeric({"p": x[0], "q": x[1], "w": x[2]})
f_true = np.array([x[1] * x[2], -x[0] * x[2], 0 * x[0]]).T
f_ts = np.einsum("kij,kj->ki", blend["A"], x.T)
eta = np.linalg.norm(f_true - f_ts, axis=1)
print(f"max ||eta|| along the trajectory: {eta.max():.3f}, mean {eta.mean():.3f}")

# %% [markdown]
# ## 6. Modelling-error bounds (eqs. 3.3, 3.15)
# Dense sampling plus L-BFGS-B on the box $|p|, |q|, |w| \le 3$.

# %%
bounds = ts_error_bounds(ts35, {"p": (-3, 3), "q": (-3, 3), "w": (-3, 3)}, samples=3000)
for b in bounds.local:
    print(f"{b.label}: f0 = {b.f0:.4g}, f1 = {b.f1:.4g}; worst at {b.worst_point}")
print(f"sum (eq. 3.15): f0 = {bounds.f0:.4g}, f1 = {bounds.f1:.4g}")
print(f"integrated eta: f0 = {bounds.integrated.f0:.4g}, f1 = {bounds.integrated.f1:.4g}")
print(bounds.integrated.method)

# %% [markdown]
# ## 7. An exact alternative: sector nonlinearity
# Writing $f(x) = A(x)x$ with $A(x) = [[0, w, 0], [-w, 0, 0], [0, 0, 0]]$ leaves one nonlinear
# term, $w$; on $|w| \le 3$ two rules reproduce eq. 2.1 exactly.

# %%
p_, q_, w_ = model.states
sec = sector_nonlinearity_model(model, {"p": (-3, 3), "q": (-3, 3), "w": (-3, 3)},
                                state_matrix=sp.Matrix([[0, w_, 0], [-w_, 0, 0], [0, 0, 0]]))
print(sec.n_rules, "rules; terms", sec.terms, "bounds", sec.bounds)
assert sp.simplify(sec.rhs() - model.rhs) == sp.zeros(3, 1)

# %% [markdown]
# ## 8. Controllability and observability
# Kalman tests for every local pair, and the Lie-derivative test of eq. 2.3 with $y = [q, w]$:
# rank 3 except on $w = 0$.

# %%
for row in ts_rank_tests(ts45):
    print(row)
out_model = get_model("auv_body_3dof_output")
generic = observability(out_model)
print(generic.matrix)
print("generic rank", generic.rank, "singular set", generic.singular_set)
print("rank at w = 0:", observability(out_model, at={"p": 0.7, "q": -0.4, "w": 0}).rank)
print("rank at w = 0.9:", observability(out_model, at={"p": 0.7, "q": -0.4, "w": 0.9}).rank)

# %% [markdown]
# ## 9. Orthogonal decomposition of the reference dynamics (eqs. 3.10-3.12)
# $s(x_{ref}) = [2 + q w, -p w, 2]$ splits into $B v + B_\perp r$ with $v = B^+ s$ and
# $r = B_\perp s$ (the printed $[(B_\perp)^T B_\perp]^{-1}$ does not exist; the
# pseudo-inverse gives this).

# %%
dec = orthogonal_decomposition(ts35.B)
s_ref = sp.Matrix([2 + q_ * w_, -p_ * w_, 2])
print("v =", list(dec.feedforward(s_ref)), " r =", list(dec.residual(s_ref)))
assert sp.simplify(dec.reconstruct(s_ref) - s_ref) == sp.zeros(3, 1)
