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
# # Appendix D: backstepping with feedback linearisation and STA velocity estimates
#
# The x-y plane of `auv_earth_4dof` is written as $[\ddot x, \ddot y] = f + G [\dot\psi, X]$
# (eq. 8.56), with the yaw rate as the virtual control $V_1$ (eq. 8.58); yaw tracks $V_1$
# through $N$ (eq. 8.60), which needs $\dot V_1$. This notebook derives $\det G$ and its
# singular set from the model, checks the exact $\dot V_1$ (chain rule through the model and
# the reference) against a finite difference along a simulated run, and runs the first
# milliseconds of the scenario `verify/scenarios/thesis-appD.toml` (`modelgen verify
# --scenario thesis-appD` runs its parts too, and checks the generated C and numpy).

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

from modelgen.controllers.backstepping import MONITOR_FUNCTION, singular_set  # noqa: E402
from modelgen.verify import closed_loop as cl  # noqa: E402
from modelgen.verify.scenario import load_scenario  # noqa: E402
from modelgen.verify.simulate import integrate_rk4  # noqa: E402

OUT = Path(os.environ.get("MODELGEN_NOTEBOOK_OUT") or tempfile.mkdtemp(prefix="modelgen-nb07-"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## 1. G and its singular set, derived
# The thesis says $G$ is singular only when $\dot x = \dot y = 0$. The derivation says: whenever
# the body-frame surge velocity $u = \dot x \cos\psi + \dot y \sin\psi$ vanishes (erratum E17),
# e.g. a vehicle moving sideways, and everywhere if $X_{\dot u} = Y_{\dot v}$.

# %%
scenario = load_scenario("thesis-appD")
setup = cl.build_setup(scenario)
cases = {case.name: case for case in setup.cases}
ctrl = cases["backstepping_true_velocity"].controller
parts = ctrl.parts
sp.pprint(parts.G)
print("det G =", parts.det_G)
print("singular set:", "; ".join(singular_set(parts)))
x, y, z, psi = parts.pos
xd, yd, _, _ = parts.vel
sideways = parts.det_G.subs({psi: 0, xd: 0, yd: 1})
print("det G moving sideways at 1 m/s:", sideways)

# %% [markdown]
# ## 2. The exact V1' against a finite difference along a run
# Start near the reference, moving along the heading (away from the singular set), integrate
# the true-velocity loop accurately, and compare $\dot V_1$ with a central difference of $V_1$.
# The law differentiates the nominal model, so this run has no disturbance ($\tau_E$ would
# add its own, unmodelled, share to the true derivative).

# %%
case = cases["backstepping_true_velocity"]
# the disturbance knobs (amplitude, phase) at (0, 0): d(t) = 0 * d_scenario(t)
calm = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case, knobs=(0, 0)))
x0 = np.array([0.5, 50.5, 2.0, 0.0, 5.0, 0.0, 0.0, 0.0])
sol = solve_ivp(calm.rhs, (0, 0.25), x0, method="LSODA", rtol=1e-11, atol=1e-12, dense_output=True)


def v1(t: float) -> np.ndarray:
    """The monitor function's outputs (V1, V1', ...) along the run, as the loop gives them."""
    return calm.outputs_at(t, sol.sol(t))[MONITOR_FUNCTION]


h, worst = 1e-5, 0.0
for t in np.linspace(0.03, 0.22, 6):
    fd = (v1(t + h)[0] - v1(t - h)[0]) / (2 * h)
    exact = v1(t)[1]
    worst = max(worst, abs(fd - exact) / max(1.0, abs(exact)))
print(f"V1' exact vs central difference: worst relative gap {worst:.2e}")

# %% [markdown]
# ## 3. The first milliseconds from the printed start
# The printed start is at rest, on the singular set: the damped inverse keeps $V_1$ finite but
# $\dot V_1$ is huge. The STA variant from the printed estimator states ($x_p(0) = 2$,
# $y_p(0) = 3$, $z_p(0) = 4$) breaks down within 1 ms; with the start-up rule (each
# differentiator starts at its first measurement, E40) it runs, its estimates following the
# true velocities.

# %%
horizon = float(os.environ.get("MODELGEN_NB07_HORIZON", "0.02"))
runs = {}
for name in ("backstepping_true_velocity", "backstepping_sta"):
    c = cases[name]
    loop = cl.ReferenceLoop(cl.case_loop(setup, c), cl.loop_parameters(setup, c))
    runs[name] = integrate_rk4(loop.rhs, cl.loop_initial_state(setup, c), horizon, 1e-5,
                               sample_every=10)  # fmt: skip
    print(f"{name}: status {runs[name].status}, t_end {runs[name].t[-1]:.4g} s")
traj = runs["backstepping_sta"]
o = cl.case_loop(setup, cases["backstepping_sta"]).layout.block("sta").offset
fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
for i, n in enumerate("xyz"):
    axes[i].plot(traj.t, traj.z[:, 4 + i], label=f"{n}' true")
    axes[i].plot(traj.t, traj.z[:, o + 2 * i + 1], "--", label=f"{n}' STA")
    axes[i].legend(fontsize=7)
axes[-1].set_xlabel("t [s]")
fig.suptitle(f"thesis-appD, STA with the start-up rule: first {horizon:g} s")
fig.tight_layout()
fig.savefig(OUT / "07_sta.png", dpi=80)
gap = np.linalg.norm(traj.z[-1, o + 1 : o + 6 : 2] - traj.z[-1, 4:7])
print(f"STA estimate gap at t = {traj.t[-1]:.3g} s: {gap:.3g} m/s")
