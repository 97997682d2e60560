"""A toy controller, defined only here, that proves the plug-in recipe of docs/controllers.md.

A PD law on the positions of a plant whose state (or measured output, ``reads = "output"``) is
[positions, velocities] (one input per position), with a first-order filter on the velocity
error as its internal state:

    f' = ((v_ref - v) - f) / tau,        u = kp (p_ref - p) + kd f.
"""

from __future__ import annotations

import sympy as sp

from modelgen.controllers import ArgSpec, Controller, Role, Signal, StateBlock, register_kind
from modelgen.controllers.schema import Choice, Number


@register_kind
class FilteredPD(Controller):
    """PD with a filtered derivative: one state block (a vector), one parameter vector."""

    kind = "toy_filtered_pd"
    fields = {
        "kp": Number(required=True, positive=True),
        "kd": Number(required=True, positive=True),
        "tau": Number(required=True, positive=True),
        "reads": Choice(default="state", choices=("state", "output")),
    }
    structural = ("reads",)

    def __init__(self, name: str, model, values: dict | None, reads: str = "state") -> None:
        self.name, self.values, self.reads = name, values, reads
        n, m = model.n_states, model.n_inputs
        if n != 2 * m:
            raise ValueError("the toy PD needs a [positions, velocities] state, one input each")
        self.x = sp.ImmutableMatrix(model.states)
        self.r = sp.ImmutableMatrix([sp.Symbol(f"{s.name}_ref", real=True) for s in model.states])
        self.f = sp.ImmutableMatrix([sp.Symbol(f"f_{k}", real=True) for k in range(m)])
        self.g = sp.ImmutableMatrix(sp.symbols("kp kd tau", real=True))
        self.m = m

    @classmethod
    def from_case(cls, name, fields, context, design=True):
        return cls(name, context.model, fields if design else None, fields["reads"])

    @property
    def signals(self):
        role = Role.PLANT_STATE if self.reads == "state" else Role.PLANT_OUTPUT
        return (
            Signal(ArgSpec("x", self.x, "vector", f"plant {self.reads}"), role),
            Signal(ArgSpec("r", self.r, "vector", "reference state"), Role.REFERENCE),
        )

    @property
    def parameters(self):
        return (ArgSpec("g", self.g, "vector", "kp, kd, tau"),)

    @property
    def state_blocks(self):
        m = self.m
        kp, kd, tau = self.g
        ev = sp.Matrix(self.r[m:, 0]) - sp.Matrix(self.x[m:, 0])
        return (
            StateBlock(
                ArgSpec("f", self.f, "vector", "filtered velocity error"),
                (ev - sp.Matrix(self.f)) / tau,
            ),
        )

    @property
    def output(self):
        m = self.m
        kp, kd, _ = self.g
        e = sp.Matrix(self.r[:m, 0]) - sp.Matrix(self.x[:m, 0])
        return ArgSpec(
            "u", sp.ImmutableMatrix(kp * e + kd * sp.Matrix(self.f)), "vector", "control input"
        )

    def parameter_values(self):
        v = self.values
        return {"g": [v["kp"], v["kd"], v["tau"]]}

    def initial_state(self):
        return {"f": [0.0] * self.m}
