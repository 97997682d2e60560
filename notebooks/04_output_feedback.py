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
# # Section 4.5: output feedback with a T-S observer and two Riccati equations
#
# Chapter 4 closes the loop on $y = [q, w]$ only: an observer
# $\dot{\hat x} = A(y)\hat x + B u + L (y - C \hat x)$ whose gain
# $L = \tfrac12 P_1^{-1} C^\top \bar R_1^{-1}$ comes from the Riccati state $P_1$ (eq. 4.29),
# and a tracking gain $K = 2 \bar R_2 B^\top P_2$ from $P_2$ (eq. 4.30). As printed, $L$ and
# $\bar R_1$ define each other (eqs. 4.19, 4.22). This notebook derives the closed form of that
# fixed point, checks it against the printed definitions, and runs the observer alone
# (experiment (a) of section 4.5) from the scenario `verify/scenarios/thesis-4.5.toml`, with
# the case's symbolic closed loop evaluated by CasADi (`modelgen verify` checks the generated C
# and numpy against it).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

from modelgen.verify import closed_loop as cl  # noqa: E402
from modelgen.verify.scenario import load_scenario  # noqa: E402

OUT = Path(os.environ.get("MODELGEN_NOTEBOOK_OUT") or tempfile.mkdtemp(prefix="modelgen-nb04-"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## 1. The implicit observer gain has a closed-form fixed point
# With $W = C P_1^{-1} C^\top$ and $\mathcal K = 4\lambda_4(\lambda_3+\lambda_6) W^{-1} C C^\top
# W^{-1}$, the loop reduces to $(G' - I/2)^2 = I/4 - \mathcal K$: a fixed point exists iff
# $\lambda_{max}(\mathcal K) \le 1/4$. We evaluate the generated closed form at a small $P_1$ and
# substitute it back into the printed definitions.

# %%
scenario = load_scenario("thesis-4.5")
setup = cl.build_setup(scenario)
cases = {case.name: case for case in setup.cases}
printed = cases["rde_output_as_printed"].controller
c = printed.design.constants
vals = dict(zip(printed.c, map(sp.Float, c), strict=True))
P1 = np.diag([0.02, 0.03, 0.025])
vals.update({printed.P1[i, j]: sp.Float(P1[i, j]) for i in range(3) for j in range(3)})
vals.update(dict(zip(printed.y, (sp.Float(0.3), sp.Float(1.2)), strict=True)))
for sym, expr in printed.intermediates:
    vals[sym] = sp.N(expr.xreplace(vals))
L = np.array(sp.Matrix(printed.L_sym).xreplace(vals).tolist(), dtype=float)
C = np.array(printed.C.tolist(), dtype=float)
lam = c[1:9]
R1 = lam[3] * L @ L.T + (lam[2] + lam[5]) * np.eye(3)
Rbar1 = np.linalg.inv(C @ L) @ C @ R1 @ C.T @ np.linalg.inv((C @ L).T)
print("existence margin lambda_min(I/4 - K):", float(printed.fixed_point["margin"].xreplace(vals)))
print(
    "residual of eq. 4.22 at the fixed point:",
    np.abs(L - 0.5 * np.linalg.inv(P1) @ C.T @ np.linalg.inv(Rbar1)).max(),
)

# %% [markdown]
# ## 2. The design constants (documented rules)

# %%
design = cases["rde_output_stable"].controller.design.to_dict()
for k, v in design["constants"].items():
    print(f"{k:10s} = {v:.4g}")
for k, v in design["rules"].items():
    print(f"- {k}: {v}")

# %% [markdown]
# ## 3. Experiment (a): the observer alone, as printed and well-posed
# As printed, eq. 4.29's $-Q_1$ (with $Q_1 = (1 + 3\eta_1) I$) empties $P_1$ at once; the
# well-posed mode (the information form of the Kalman-Bucy equation) keeps it positive definite.

# %%
runs = {}
for name in ("observer_alone", "observer_as_printed"):
    case = cases[name]
    loop = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
    traj = cl.simulate_loop(setup, case, loop, "ivp")
    runs[name] = (traj, cl.loop_signals(setup, case, traj, loop))
    print(f"{name}: status {traj.status}, t_end {traj.t[-1]:.4g} s {traj.message[:80]}")

traj, sig = runs["observer_alone"]
fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
for k, ax in enumerate(axes):
    ax.plot(sig["t"], sig["x"][:, k], label=setup.model.states[k].name)
    ax.plot(sig["t"], sig["blocks"]["xhat"][:, k], "--", label="estimate")
    ax.legend(loc="upper right", fontsize=8)
axes[-1].set_xlabel("t [s]")
fig.suptitle("thesis-4.5 (a): states and T-S observer estimates (well-posed P1)")
fig.tight_layout()
fig.savefig(OUT / "04_observer.png", dpi=80)
err = sig["x"] - sig["blocks"]["xhat"]
late = sig["t"] >= sig["t"][-1] / 2
print("RMS estimation error over the second half:", np.sqrt((err[late] ** 2).mean(axis=0)))
