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
# # Chapter 6: the lateral vehicle in the tank, with super-twisting velocity estimates
#
# Section 6.3 reduces the AUV to its x-z motion (eqs. 2.12-2.13), partitions the tank's
# movement space into four squares (Fig. 6.9) and runs the chapter 5 neuro-fuzzy controller on
# it; the velocities are not measured but estimated from the positions by super-twisting
# differentiators with a sigmoid (eq. 6.3). This notebook derives the lateral model's $f$ and
# $g$, shows what the STA's sigmoid changes near $e = 0$, and why the printed STA gains cannot
# follow the accelerations the printed controller gains demand at $t = 0$; then it runs the
# first second of `verify/scenarios/thesis-6.5.toml` on the symbolic closed loop, evaluated by
# CasADi (`modelgen verify --scenario thesis-6.5` runs the scenario and checks the generated
# code).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

from modelgen.controllers.sta import sta_rhs  # noqa: E402
from modelgen.verify import closed_loop as cl  # noqa: E402
from modelgen.verify.scenario import load_scenario  # noqa: E402

OUT = Path(os.environ.get("MODELGEN_NOTEBOOK_OUT") or tempfile.mkdtemp(prefix="modelgen-nb06-"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## 1. The lateral model and its input matrix, derived
# Section 6.3 prints $f_1 = c_1 x_3$, $f_2 = c_7 x_4 + c_8$ and $g = \mathrm{diag}(c_5, c_9)$;
# the catalog derives them from Fossen's 6-DOF model (assumptions A1-A4, v = r = 0, psi = 0).

# %%
scenario = load_scenario("thesis-6.5")
setup = cl.build_setup(scenario)
cases = {case.name: case for case in setup.cases}
ctrl = cases["neuro_fuzzy"].controller
model = setup.model
print("states:", [s.name for s in model.states], "inputs:", [s.name for s in model.inputs])
sp.pprint(ctrl.g)
pv = scenario.parameter_values
g0 = np.array(ctrl.g.xreplace({s: pv[s.name] for s in model.parameters}), dtype=float)
print("g with the section 5.7 parameters:", np.diag(g0).round(4).tolist())

# %% [markdown]
# ## 2. The STA with a sigmoid (eq. 6.3)
# With $s(e) = 2 / (1 + e^{-b e}) - 1 = \tanh(b e / 2)$ in place of $\mathrm{sign}(e)$, near
# $e = 0$ the correction $k_1 |e|^{1/2} s(e)$ is $O(|e|^{3/2})$ and $k_2 s(e) \approx k_2 b e / 2$:
# the error dynamics are locally a lightly damped oscillator of frequency
# $\sqrt{k_2 b / 2}$, and $\dot\gamma_2 = k_2 s(e)$ can never exceed $k_2$ in magnitude: the
# estimate follows an acceleration of at most $k_2$.

# %%
e, g1, g2, k1, k2, b = sp.symbols("e gamma1 gamma2 k1 k2 b", real=True)
y = sp.Symbol("y", real=True)
d1, d2 = sta_rhs(y, g1, g2, k1, k2, b)
lin = sp.series(d2.subs(y, g1 + e), e, 0, 2).removeO()
print("d gamma2/dt near e = 0:", sp.simplify(lin))
sta = ctrl.sta_gains()[0]
print(f"k1 = {sta['k1']:g}, k2 = {sta['k2']:g}, b = {sta['b']:.5g} (s(1 mm) = 0.99)")
print(f"local frequency sqrt(k2 b / 2) = {np.sqrt(sta['k2'] * sta['b'] / 2):.4g} rad/s")
print(f"largest acceleration the estimate can follow: k2 = {sta['k2']:g} m/s^2")

# %% [markdown]
# ## 3. What the printed gains demand at t = 0
# The reference of eq. 6.2 starts at $x_{ref}(0) = 1.2 (1 / (1 + e^{3}) - 1) = -1.14$ m while
# the vehicle rests at $x = 0$: the tracking term $K_{p,tr} \Delta_{tr}$ of eq. 5.29 asks for
# an acceleration of about $17712 \times 1.14$ m/s$^2$, far above $k_2 = 60$.

# %%
case = cases["neuro_fuzzy"]
loop = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
xr0 = loop.outputs_at(0.0, cl.loop_initial_state(setup, case))["xr"]  # the loop's reference
d = ctrl.design
acc0 = d.gains["Kp_tr"] * np.abs(0.0 - xr0)
print("x_ref(0) =", np.round(xr0, 4).tolist(), "; K_p,tr |Delta_tr(0)| =", acc0.round(1).tolist())
print("ratio to k2:", (acc0 / sta["k2"]).round(0).tolist())

# %% [markdown]
# ## 4. The first second of the experiment
# RK4 with the scenario's step on the symbolic loop, the STA-fed controller against the
# same controller fed the plant's velocities: positions, and the STA's velocity estimates.

# %%
horizon = float(os.environ.get("MODELGEN_NB06_HORIZON", "1.0"))
setup.scenario.data["scenario"]["horizon"] = horizon
setup.scenario.data["simulation"]["rk4_horizon"] = horizon
runs = {}
for name in ("neuro_fuzzy", "neuro_fuzzy_true_velocity"):
    case = cases[name]
    loop = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
    traj = cl.simulate_loop(setup, case, loop, "rk4")
    runs[name] = (loop, traj)
    print(f"{name}: status {traj.status}, t_end {traj.t[-1]:.4g} s, "
          f"max |x| {np.abs(traj.z[:, 0]).max():.3g} m")  # fmt: skip

loop, traj = runs["neuro_fuzzy"]
off = loop.loop.layout.block("sta").offset
fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
for name, (_, tr) in runs.items():
    axes[0].plot(tr.t, tr.z[:, 0], label=f"x, {name}")
axes[0].set_ylabel("x [m]")
axes[0].legend(fontsize=8)
for i, lab in enumerate(("x'", "z'")):
    axes[1 + i].plot(traj.t, traj.z[:, 2 + i], label=f"{lab} (plant)")
    axes[1 + i].plot(traj.t, traj.z[:, off + 2 * i + 1], "--", label=f"{lab} (STA)")
    axes[1 + i].set_ylabel(f"{lab} [m/s]")
    axes[1 + i].legend(fontsize=8)
axes[-1].set_xlabel("t [s]")
fig.suptitle(f"thesis-6.5: first {horizon:g} s")
fig.tight_layout()
fig.savefig(OUT / "06_sta.png", dpi=80)
err = np.abs(traj.z[:, off + 1] - traj.z[:, 2])
print(f"STA x' estimate error: peak {err.max():.3g} m/s, final {err[-1]:.3g} m/s")
