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
# # Section 3.5: the T-S Riccati tracking controller against LMI-designed PDC
#
# The thesis (section 3.5) controls the body-frame AUV of eq. 2.1 with the Theorem 2 controller
#
# $$ u = -K(t)\,\Delta + v, \qquad K(t) = 2 (B^\top B)^{-1} B^\top R_1(t) P(t), \qquad
#    v = B^+ s(x_{ref}), $$
#
# where $P(t)$ runs the Riccati differential equation (3.27), and compares it with a PDC
# controller whose gains come from LMIs. It claims the RDE controller converges in about 2 s and
# the LMI one in more than 7 s. This notebook rebuilds the comparison from the scenario file
# `verify/scenarios/thesis-3.5.toml`, the analysis layer's T-S model and modelgen's controllers,
# simulating each case's closed loop as SymbolicFunctions evaluated by CasADi (the reference
# path, no generated code: `modelgen verify` checks that the generated C and numpy reproduce
# these trajectories).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from modelgen.verify import closed_loop as cl  # noqa: E402
from modelgen.verify.runner import claim_verdict  # noqa: E402
from modelgen.verify.scenario import load_scenario  # noqa: E402

OUT = Path(os.environ.get("MODELGEN_NOTEBOOK_OUT") or tempfile.mkdtemp(prefix="modelgen-nb03-"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## 1. The scenario, the T-S model and the designs
# `build_setup` designs every `[[case]]` of the scenario through its case kind: the RDE cases
# (kind `rde_tracking`) choose their constants by the documented rules on the 27-rule /
# 4-local-model T-S model of the analysis layer; the PDC cases (kind `pdc`) certify the printed
# gains and design modelgen's own LMI gains (Tanaka-Wang, maximal decay rate under the printed
# gains' norm bound).

# %%
scenario = load_scenario("thesis-3.5")
setup = cl.build_setup(scenario)
loc = setup.ts.numeric_locals()
print("local models reproduce the printed A^i:",
      all(np.allclose(a, p) for a, p in zip(loc["A"], scenario.local_A, strict=True)))
cases = {case.name: case for case in setup.cases}
lmi = cases["lmi_pdc"].controller.report()
print(f"LMI PDC: {lmi['status']} ({lmi['solver']}), decay rate {lmi['decay_rate']:.4f}, "
      f"{lmi['solve_time_s']:.2f} s")
printed = cases["thesis_pdc"].controller.report()
cert, plus = printed["certified"], printed["as_printed_sign"]
print(f"printed K_i with u = -K Delta: {cert['status']}, certified decay rate "
      f"{cert['decay_rate']:.4f}")
print(f"printed K_i with tau = +K Delta (as printed): {plus['status']}")
d = cases["rde_stable"].controller.design
print(f"alpha = {d.alpha:.4f} ({d.alpha_rule}); f1 = {d.f1:.3f}; P2 = {d.P2[0, 0]:.5f} I; "
      f"P(0) = {d.P0[0, 0]:.5f} I")

# %% [markdown]
# ## 2. Closed loops (solve_ivp, LSODA) on the symbolic loop
# Every RDE simulation monitors $P$: a loss of positive definiteness or a finite escape stops
# the integration and is reported with its time.

# %%
signals, metrics = {}, {}
for case in setup.cases:
    loop = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
    traj = cl.simulate_loop(setup, case, loop, "ivp")
    sig = cl.loop_signals(setup, case, traj, loop)
    signals[case.name] = sig
    metrics[case.name] = {**sig["metrics"], "status": traj.status, "t_event": traj.t_event}
    print(f"{case.name:15s} {traj.status:28s} t_end {sig['t'][-1]:6.3f} s  "
          f"final |Delta| {sig['metrics']['final_error']:.3f}  IAE {sig['metrics']['iae']:.3f}  "
          f"settling(p,q) {sig['metrics']['settling_time_claim_states_s']}  "
          f"max|K| {sig['metrics']['max_gain_norm']:.1f}")

# %% [markdown]
# ## 3. Figures 3.3-3.5: gain norm, and the tracking of p and q

# %%
fig, ax = plt.subplots(figsize=(7, 3))
for name, sig in signals.items():
    ax.semilogy(sig["t"], sig["gain_norm"], label=name)
ax.set_xlabel("t [s]")
ax.set_ylabel("||K(t)||")
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(OUT / "gain_norm.png", dpi=80)

for k, state in enumerate(("p", "q")):
    fig, ax = plt.subplots(figsize=(7, 3))
    ref = signals["rde_stable"]
    ax.plot(ref["t"], ref["xr"][:, k], "k--", label="reference")
    for name, sig in signals.items():
        if len(sig["t"]) > 10:
            ax.plot(sig["t"], sig["x"][:, k], label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(state)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / f"tracking_{state}.png", dpi=80)

fig, ax = plt.subplots(figsize=(7, 3))
ax.plot(signals["rde_stable"]["t"], signals["rde_stable"]["eig_P"])
ax.set_title("well-posed RDE: eigenvalues of P(t)")
ax.set_xlabel("t [s]")
fig.tight_layout()
fig.savefig(OUT / "eig_P.png", dpi=80)
print("figures in", OUT)

# %% [markdown]
# ## 4. The verdict on the thesis' claim

# %%
verdict = claim_verdict(scenario.section("claims"), metrics)
print("verdict:", verdict["verdict"])
