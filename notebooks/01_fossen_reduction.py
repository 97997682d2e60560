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
# # From Fossen's 6-DOF model to the thesis' reduced AUV models
#
# This notebook walks the derivation that `modelgen` performs: Fossen's equations of motion
#
# $$ M\dot\nu + C(\nu)\nu + D(\nu)\nu + g(\eta) = \tau + \tau_E, \qquad \dot\eta = J(\eta)\nu $$
#
# reduced by the thesis' assumptions A1-A4 (section 2.3), then transformed to the earth frame.
# Every model of chapter 2 comes out of these steps; nothing below is typed in from the thesis
# except the printed equations we compare against.

# %%
import sympy as sp

from modelgen.model import fossen, reduce
from modelgen.model.catalog import get_model, model_names, thesis_coefficients

# %% [markdown]
# ## 1. The 6-DOF ingredients
# The rigid-body mass matrix with the centre of gravity $r_G$, the (diagonal) added mass, and
# Fossen's skew-symmetric Coriolis matrix built from them.

# %%
M_RB = fossen.rigid_body_mass()
M_A = fossen.added_mass()
M_RB

# %%
C = fossen.coriolis_from_mass(M_RB) + fossen.coriolis_from_mass(M_A)
assert sp.simplify(C + C.T) == sp.zeros(6, 6)  # skew-symmetric for every nu
fossen.restoring_forces()

# %%
J = fossen.velocity_transform()
J[:3, :3]

# %% [markdown]
# ## 2. The assumptions, one at a time
# Each reduction is a named function; `apply` composes them and records what was assumed.

# %%
eq = fossen.fossen_equations(quadratic_damping=True)
for step in reduce.THESIS_ASSUMPTIONS:
    eq = step(eq)
    print(f"{eq.assumptions[-1]:<55} DOFs: {[s.name for s in eq.nu]}")
eq.M

# %% [markdown]
# After A1-A4 the mass and damping matrices are diagonal, only yaw and the three translations
# remain, and the Coriolis vector couples surge, sway and yaw:

# %%
sp.simplify(eq.C * sp.Matrix(eq.nu))

# %% [markdown]
# ## 3. Body frame to earth frame
# With $\dot\eta_k = J_k(\psi)\nu_k$, $\nu_k = J_k^{-1}\dot\eta_k$ and
# $\ddot\eta_k = J_k\dot\nu_k + \dot J_k\nu_k$: second-order equations in $(x, y, z, \psi)$.

# %%
earth = get_model("auv_earth_4dof_full")
for state, expr in zip(earth.states[4:], earth.rhs[4:], strict=True):
    print(f"d/dt {state} =", expr, "\n")

# %% [markdown]
# ## 4. The thesis' coefficients
# The thesis writes these equations with c1..c13; in modelgen they are derived quantities:

# %%
for name, expr in thesis_coefficients().items():
    print(f"{name:>4} = {expr}")

# %% [markdown]
# Substituting them into the printed eq. 2.8 gives back the derived heave equation exactly:

# %%
c = thesis_coefficients()
zd, Z, tE3 = (fossen.symbol(n) for n in ("zdot", "Z", "tau_E3"))
printed_2_8 = c["c7"] * zd + c["c8"] + c["c9"] * Z + c["c9"] * tE3
assert sp.simplify(printed_2_8 - earth.rhs[6]) == 0
printed_2_8

# %% [markdown]
# ## 5. Every catalog model

# %%
for name in model_names():
    m = get_model(name)
    print(f"{name:<22} {m.reference:<28} states={[s.name for s in m.states]}")
    if name != "fossen_6dof":
        for state, expr in zip(m.states, m.rhs, strict=True):
            if expr != 0 and not expr.is_Symbol:
                print(f"    d/dt {state} = {sp.simplify(expr)}")
