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
# # Section 5.7: the neuro-fuzzy adaptive controller (Theorem 15)
#
# One differential neural network per T-S rule identifies the AUV on line (eq. 5.20); its
# weights follow the learning law of eq. 5.32, driven by the Riccati solution $P_1$ of
# eq. 5.27; the control law of eq. 5.29 acts through the pseudo-inverse of the known input
# matrix $g(x_a)$. This notebook derives $g$ and $g^+$ from the catalog model, shows why
# eq. 5.27 with $\Lambda_i = I$ has no positive definite solution (erratum E30) and what the
# well-posed rule for $\lambda_1$ changes, then runs the first seconds of the scenario
# `verify/scenarios/thesis-5.7.toml` with the symbolic reference (`modelgen verify` runs the
# 40 s experiment and checks the generated C and numpy against the same reference).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

from modelgen.controllers.neuro_fuzzy import attracting_equilibrium  # noqa: E402
from modelgen.verify import closed_loop as cl  # noqa: E402
from modelgen.verify.scenario import load_scenario  # noqa: E402

OUT = Path(os.environ.get("MODELGEN_NOTEBOOK_OUT") or tempfile.mkdtemp(prefix="modelgen-nb05-"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## 1. The input matrix and its pseudo-inverse, derived
# $g$ is the Jacobian of the accelerations in $u = [X, Y, Z, N]$; it depends on $\psi$ only, so
# the fuzzy premises (positions) and $g$ live on the same variables. For a square $g$ the
# printed $g^\top (g g^\top)^{-1}$ is $g^{-1}$.

# %%
scenario = load_scenario("thesis-5.7")
setup = cl.build_setup(scenario)
cases = {case.name: case for case in setup.cases}
ctrl = cases["neuro_fuzzy"].controller
sp.pprint(ctrl.g)
print("det g =", ctrl.det_g)
G = sp.Matrix(ctrl.g)
check = (sp.Matrix(ctrl.g_plus) - G.T * (G * G.T).inv()).applyfunc(sp.simplify)
print("g^+ - g^T (g g^T)^-1 simplifies to zero:", check == sp.zeros(4, 4))

# %% [markdown]
# ## 2. Eq. 5.27 as printed has no positive definite solution (E30)
# Its equilibria solve $\bar A_1^\top P + P \bar A_1 + P \bar R_1 P + \bar Q_1 = 0$. With
# $\Lambda_i = I$ and the printed $K_{id}$, $\bar Q_1 \sim 10^4$ and the Hamiltonian
# $[[\bar A_1, \bar R_1], [-\bar Q_1, -\bar A_1^\top]]$ has eigenvalues on the imaginary axis.

# %%
d = ctrl.design
for label, lam in (("Lambda_i = I", (1.0,) * 5), ("well-posed", d.lambdas[:5])):
    A, R, Q = ctrl.riccati_matrices(
        np.eye(8)[0], d.alpha_b, lam, d.constants["L_sigma"], d.constants["f1"], d.gains
    )
    H = np.block([[A, R], [-Q, -A.T]])
    P = attracting_equilibrium(A, R, Q)
    print(
        f"{label:14s} lambda_1 = {lam[0]:.4g}: min |Re eig H| = "
        f"{np.abs(np.linalg.eigvals(H).real).min():.3g}, equilibrium "
        + (
            "none"
            if P is None
            else f"eig in [{np.linalg.eigvalsh(P)[0]:.3g}, {np.linalg.eigvalsh(P)[-1]:.3g}]"
        )
    )
print("alpha_B =", round(d.alpha_b, 4), "(", d.alpha_b_rule, ")")

# %% [markdown]
# ## 3. The first seconds of the experiment
# RK4 with the scenario's step on the symbolic loop (CasADi), as-printed and well-posed: the
# identification error $\|\Delta_{id}\| = \|x - \hat x\|$ and the weight norms of Fig. 5.8.

# %%
horizon = float(os.environ.get("MODELGEN_NB05_HORIZON", "6.0"))
setup.scenario.data["scenario"]["horizon"] = horizon
runs = {}
for name in ("neuro_fuzzy_as_printed", "neuro_fuzzy"):
    case = cases[name]
    loop = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
    traj = cl.simulate_loop(setup, case, loop, "rk4")
    runs[name] = traj
    print(f"{name}: status {traj.status}, t_end {traj.t[-1]:.4g} s")

traj = runs["neuro_fuzzy"]
x, z = traj.z[:, :8], traj.z[:, 8:]
did = np.linalg.norm(x - z[:, :8], axis=1)
W = z[:, 8 : 8 + 128].reshape(len(traj.t), 8, 4, 4)
fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
axes[0].plot(traj.t, did)
axes[0].set_ylabel("||Delta_id||")
for j in (0, 1):
    axes[1].plot(traj.t, np.linalg.norm(W[:, j], axis=(1, 2)), label=f"||W^[{j + 1}]||_F")
axes[1].legend()
axes[1].set_xlabel("t [s]")
fig.suptitle(f"thesis-5.7, well-posed: first {horizon:g} s")
fig.tight_layout()
fig.savefig(OUT / "05_identification.png", dpi=80)
print(f"||Delta_id||: {did[0]:.3g} at t = 0, {did[-1]:.3g} at t = {traj.t[-1]:.3g} s")
