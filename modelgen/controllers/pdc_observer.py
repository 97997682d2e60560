"""The LMI baseline of chapter 4: a PDC controller with a T-S observer (section 4.5).

u = -sum_i alpha_i(y) K_i (x̂ - x_ref) and x̂' = sum_i alpha_i(y) (A_i x̂ + B_i u + L_i (y - C_i x̂)),
the weights on the measured premises. The gains are run-time parameters (``gains`` stacks the
K_i as in :mod:`modelgen.controllers.pdc`, ``observer_gains`` stacks the L_i, n x p each), so
one generated module serves printed and LMI-designed families alike.

Printed gains are certified (a common Lyapunov matrix for the controller and, separately, for
the observer, each with its largest certified decay rate) and the poles of every local closed
loop A_i - B_i K_i and A_i - L_i C_i are reported. LMI gains: the controller by
:func:`~modelgen.controllers.pdc.max_decay_pdc` and the observer by the dual conditions
(:func:`~modelgen.controllers.pdc.max_decay_observer`), each under the largest printed gain
norm (the separation principle: each is designed alone).
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np
import sympy as sp

from modelgen.controllers.base import (
    GAIN_ROLE,
    ArgSpec,
    CaseCheck,
    Controller,
    DesignContext,
    FunctionSpec,
    LMIStep,
    Role,
    Signal,
    StateBlock,
    signal_vector,
)
from modelgen.controllers.pdc import (
    _RELAXATIONS,
    GainFamily,
    _as_family,
    certify_gains,
    max_decay_observer,
    max_decay_pdc,
    printed_gain_norms,
)
from modelgen.controllers.rde_output import premise_outputs
from modelgen.controllers.registry import register_kind
from modelgen.controllers.schema import Choice, Text
from modelgen.controllers.tracking import reference_symbols
from modelgen.errors import ModelgenError

__all__ = ["PDCObserverController"]

CASE_FIELDS = {
    "gains": GainFamily(required=True, doc="'lmi' or the printed K_i (m x n each)"),
    "observer_gains": GainFamily(required=True, doc="'lmi' or the printed L_i (n x p each)"),
    "relaxation": Choice(default="tanaka-wang", choices=_RELAXATIONS, doc="LMI conditions"),
    "gain_bound_from": Text(max_len=60, doc="a printed-gains case: bounds = its largest norms"),
    "printed_sign": Choice(
        default="-", choices=("+", "-"), doc="the sign of the printed law tau = +/- K Delta"
    ),
}


@register_kind
class PDCObserverController(Controller):
    """PDC control on a T-S observer's estimate; case kind ``pdc_observer``."""

    kind = "pdc_observer"
    fields = CASE_FIELDS
    needs_fuzzy_model = True

    def __init__(self, ts_model, name: str, reference_states=None) -> None:
        self.ts, self.model, self.name = ts_model, ts_model.model, name
        m = self.model
        self.n, self.m, self.p = m.n_states, m.n_inputs, m.n_outputs
        self.premises = premise_outputs(m, ts_model)
        self.description = "PDC controller with a T-S observer (LMI baseline, section 4.5)"
        self.r = len(ts_model.local_models)
        self.y = sp.ImmutableMatrix([sp.Symbol(o, real=True) for o in m.outputs])
        self.x_hat = sp.ImmutableMatrix([sp.Symbol(f"{s.name}_hat", real=True) for s in m.states])
        self.xr, _ = reference_symbols(m.states, reference_states)
        self.alpha_symbols = tuple(
            sp.Symbol(f"alpha_{lm.name}", real=True) for lm in ts_model.local_models
        )
        n, mm, p, r = self.n, self.m, self.p, self.r
        self.G = sp.ImmutableMatrix(
            r * mm, n, lambda i, j: sp.Symbol(f"K{i // mm + 1}_{i % mm}_{j}", real=True)
        )
        self.H = sp.ImmutableMatrix(
            r * n, p, lambda i, j: sp.Symbol(f"L{i // n + 1}_{i % n}_{j}", real=True)
        )
        self.gains: list[np.ndarray] | None = None
        self.observer_gains: list[np.ndarray] | None = None
        self.design_result: dict[str, Any] = {}
        self._checks: list[CaseCheck] = []
        self.skip_reason: str | None = None

    @classmethod
    def from_case(
        cls, name: str, fields: dict[str, Any], context: DesignContext, design: bool = True
    ) -> PDCObserverController:
        """Printed gains certified, or LMI gains designed (see the module docstring)."""
        ctrl = cls(context.ts_model, name, context.reference_states)
        if design:
            ctrl._design(fields, context)
        return ctrl

    # -- design -------------------------------------------------------------------------------
    def local_matrices(self):
        """The local A^i, B^i, C^i as float arrays."""
        loc = self.ts.numeric_locals()
        return ([np.asarray(a, float) for a in loc["A"]], [np.asarray(b, float) for b in
                loc["B"]], [np.asarray(c, float) for c in loc["C"]])  # fmt: skip

    def gain_bounds(self, fields, context) -> tuple[float | None, float | None]:
        """(||K_i|| bound, ||L_i|| bound) from the printed case ``gain_bound_from`` names."""
        src = fields["gain_bound_from"]
        if src is None:
            return None, None
        other = context.case_fields(src)
        if isinstance(other.get("gains"), str) or isinstance(other.get("observer_gains"), str):
            raise ModelgenError(
                f"case {self.name}: gain_bound_from names {src!r}, which has no printed gains"
            )
        return max(printed_gain_norms(other["gains"])), max(
            printed_gain_norms(other["observer_gains"])
        )

    def _design(self, fields: dict[str, Any], context: DesignContext) -> None:
        A, B, C = self.local_matrices()
        rel = fields["relaxation"]
        kb, lb = self.gain_bounds(fields, context)
        if isinstance(fields["gains"], str):
            if kb is None:
                raise ModelgenError(f"case {self.name}: an LMI design needs gain_bound_from")
            context.say(f"{self.name}: LMI PDC gains ({rel})")
            ctrl = max_decay_pdc(A, B, gain_bound=kb, relaxation=rel)
            K = ctrl.gains
        else:
            K = [np.asarray(k, float) for k in fields["gains"]]
            context.say(f"{self.name}: certify the printed K_i")
            ctrl = certify_gains(A, B, K, rel)
        if isinstance(fields["observer_gains"], str):
            if lb is None:
                raise ModelgenError(f"case {self.name}: an LMI design needs gain_bound_from")
            context.say(f"{self.name}: LMI observer gains ({rel})")
            obs = max_decay_observer(A, C, gain_bound=lb, relaxation=rel)
            L = obs.gains
        else:
            L = [np.asarray(v, float) for v in fields["observer_gains"]]
            context.say(f"{self.name}: certify the printed L_i")
            obs = max_decay_observer(A, C, relaxation=rel, fixed_gains=L)
        self._record(A, B, C, K, L, ctrl, obs, fields)

    def _record(self, A, B, C, K, L, ctrl, obs, fields) -> None:
        designed = isinstance(fields["gains"], str)
        if K is None or L is None:
            self.skip_reason = f"LMIs: controller {ctrl.status}, observer {obs.status}"
        else:
            self.gains = [_as_family([k], "K", self.m, self.n)[0] for k in K]
            self.observer_gains = [_as_family([v], "L", self.n, self.p)[0] for v in L]
        poles = [np.linalg.eigvals(a - b @ k) for a, b, k in zip(A, B, K or [], strict=False)]
        opoles = [np.linalg.eigvals(a - v @ c) for a, c, v in zip(A, C, L or [], strict=False)]
        out: dict[str, Any] = {
            "controller": ctrl.to_dict(),
            "observer": obs.to_dict(),
            "poles": [_complex_list(e) for e in poles],
            "observer_poles": [_complex_list(e) for e in opoles],
            "convention": "u = -sum alpha_i K_i (xhat - x_ref); xhat' = sum alpha_i (A_i xhat + "
            "B_i u + L_i (y - C_i xhat))",
        }
        if not designed and fields["printed_sign"] == "+":
            neg = certify_gains(A, B, [-k for k in K], fields["relaxation"], maximise_decay=False)
            out["as_printed_sign"] = neg.to_dict()
            out["as_printed_sign_poles"] = [
                _complex_list(np.linalg.eigvals(a + b @ k)) for a, b, k in zip(A, B, K, strict=True)
            ]
        self.design_result = out
        worst = max((float(e.real.max()) for e in poles + opoles), default=np.nan)
        what = "designed" if designed else "printed"
        ok = (
            (ctrl.feasible and obs.feasible and worst < 0)
            if designed
            else ctrl.status in ("feasible", "infeasible")
            and obs.status in ("feasible", "infeasible")
        )
        self._checks = [
            CaseCheck(
                "gains_certified",
                bool(ok),
                f"{what} K_i: common P {ctrl.status}, decay rate {ctrl.decay_rate}; {what} L_i: "
                f"common P {obs.status}, decay rate {obs.decay_rate}; max Re of the local poles "
                f"(A_i - B_i K_i and A_i - L_i C_i) = {worst:.4g}",
                f"{what} controller-observer gains certified" + ("" if designed else " (finding)"),
            )
        ]

    def design_checks(self) -> list[CaseCheck]:
        return list(self._checks)

    def report(self) -> dict[str, Any]:
        return dict(self.design_result)

    def not_runnable(self) -> str | None:
        return self.skip_reason

    def scenario_entries(self, run) -> dict[str, Any]:
        """``printed_gains`` for the printed family: its certificates and local poles."""
        if "as_printed_sign" not in self.design_result and not self._printed:
            return {}
        d = self.design_result
        return {
            "printed_gains": {
                "case": self.name,
                "common_lyapunov": bool(d["controller"]["feasible"]),
                "observer_common_lyapunov": bool(d["observer"]["feasible"]),
                "poles": d["poles"],
                "observer_poles": d["observer_poles"],
                "as_printed_sign_common_lyapunov": d.get("as_printed_sign", {}).get("feasible"),
                "as_printed_sign_poles": d.get("as_printed_sign_poles"),
            }
        }

    @property
    def _printed(self) -> bool:
        return self.design_result.get("controller", {}).get("method") == "certify"

    # -- the Controller protocol -------------------------------------------------------------
    @cached_property  # built once: the weights' and blocks' sympy work takes a second
    def intermediates(self):
        """alpha_i(y): the weights on the measured premises."""
        sub = {self.ts.premise_symbols[v]: y for v, y in self.premises.items()}
        return tuple(
            (a, e.xreplace(sub))
            for a, e in zip(self.alpha_symbols, self.ts.alpha_exprs, strict=True)
        )

    def _family(self, M: sp.ImmutableMatrix, rows: int) -> sp.Matrix:
        out = sp.zeros(rows, M.cols)
        for k, a in enumerate(self.alpha_symbols):
            out += a * sp.Matrix(M[k * rows : (k + 1) * rows, :])
        return out

    @property
    def K(self) -> sp.Matrix:
        """K(y) = sum alpha_i K_i."""
        return self._family(self.G, self.m)

    @property
    def L(self) -> sp.Matrix:
        """L(y) = sum alpha_i L_i."""
        return self._family(self.H, self.n)

    @property
    def u(self) -> sp.Matrix:
        return -self.K * (sp.Matrix(self.x_hat) - sp.Matrix(self.xr))

    @property
    def signals(self) -> tuple[Signal, ...]:
        return (
            signal_vector("y", list(self.y), Role.PLANT_OUTPUT, "measured output"),
            signal_vector("xr", list(self.xr), Role.REFERENCE, "reference state"),
        )

    @property
    def parameters(self) -> tuple[ArgSpec, ...]:
        m, n, p, r = self.m, self.n, self.p, self.r
        return (
            ArgSpec("gains", self.G, "matrix", f"K_1..K_{r} stacked ({m} x {n} each)"),
            ArgSpec("observer_gains", self.H, "matrix", f"L_1..L_{r} stacked ({n} x {p} each)"),
        )

    @cached_property  # built once: the weights' and blocks' sympy work takes a second
    def state_blocks(self) -> tuple[StateBlock, ...]:
        loc = self.ts.numeric_locals()
        xh, y = sp.Matrix(self.x_hat), sp.Matrix(self.y)
        d = sp.zeros(self.n, 1)
        H = self.H
        for k, a in enumerate(self.alpha_symbols):
            Ak, Bk, Ck = (
                sp.Matrix(np.asarray(loc[key][k], float).tolist()).applyfunc(sp.nsimplify)
                for key in ("A", "B", "C")
            )
            Lk = sp.Matrix(H[k * self.n : (k + 1) * self.n, :])
            d += a * (Ak * xh + Bk * self.u + Lk * (y - Ck * xh))
        return (
            StateBlock(
                ArgSpec("xhat", sp.ImmutableMatrix(self.x_hat), "vector", "observer state"),
                sp.ImmutableMatrix(d),
                derivative_doc="T-S observer with PDC gains L_i.",
            ),
        )

    @property
    def output(self) -> ArgSpec:
        return ArgSpec(
            "u",
            sp.ImmutableMatrix(self.u),
            "vector",
            "control input: " + ", ".join(s.name for s in self.model.inputs),
        )

    @property
    def output_doc(self) -> str:
        return "PDC control u = -K(y) (xhat - xr) on the observer's estimate."

    def extra_functions(self) -> tuple[FunctionSpec, ...]:
        args = self.arguments()
        inter = self.intermediates
        return (
            FunctionSpec(
                "gain",
                args,
                (ArgSpec("K", sp.ImmutableMatrix(self.K), "matrix", f"K(y), {self.m} x {self.n}"),),
                "PDC gain K(y) = sum alpha_i K_i.",
                inter,
                role=GAIN_ROLE,
            ),
            FunctionSpec(
                "observer_gain",
                args,
                (ArgSpec("L", sp.ImmutableMatrix(self.L), "matrix", f"L(y), {self.n} x {self.p}"),),
                "Observer gain L(y) = sum alpha_i L_i.",
                inter,
                role=GAIN_ROLE,
            ),
        )

    def parameter_values(self) -> dict[str, np.ndarray]:
        if self.gains is None or self.observer_gains is None:
            raise ModelgenError(f"controller {self.name}: no gains")
        return {
            "gains": np.vstack(self.gains).reshape(-1),
            "observer_gains": np.vstack(self.observer_gains).reshape(-1),
        }

    def initial_state(self) -> dict[str, np.ndarray]:
        return {"xhat": np.zeros(self.n)}

    def run_metrics(self, run) -> dict[str, Any]:
        from modelgen.controllers.rde_output import estimation_metrics

        return estimation_metrics(self.model, self.premises, run)

    lmi_design = True

    @classmethod
    def lmi_step(
        cls,
        scenario,
        spec,
        title: str,
        *,
        decay_rate: float | None = None,
        relaxation: str | None = None,
        gain_bound: float | None = None,
    ) -> LMIStep | None:
        """``modelgen lmi pdc`` on a controller-observer case with LMI gains (chapter 4): the
        PDC gains and the observer gains of the dual conditions, each with its largest decay
        rate."""
        if spec.fields["gains"] != "lmi":
            return None
        if decay_rate is not None:
            raise ModelgenError("--decay-rate: the controller-observer design maximises both rates")
        context = scenario.design_context()
        ctrl = cls(context.ts_model, spec.name, context.reference_states)
        A, B, C = ctrl.local_matrices()
        rel = relaxation or spec.fields["relaxation"]
        kb, lb = ctrl.gain_bounds(spec.fields, context)
        if gain_bound is not None:
            if gain_bound <= 0:
                raise ModelgenError(f"--gain-bound must be > 0, got {gain_bound}")
            kb = gain_bound
        if kb is None or lb is None:
            raise ModelgenError(f"{scenario.path.name}: [[case]] {spec.name} needs gain_bound_from")
        res = max_decay_pdc(A, B, gain_bound=kb, relaxation=rel)
        obs = max_decay_observer(A, C, gain_bound=lb, relaxation=rel)
        data = {"controller": res.to_dict(), "observer": obs.to_dict()}
        return LMIStep(data, res.feasible and obs.feasible,
                       lambda: _lmi_lines(scenario.name, res, obs))  # fmt: skip


def _lmi_lines(name: str, res, obs) -> tuple[str, ...]:
    """What ``modelgen lmi pdc`` prints of a controller-observer design (Rich markup)."""
    lines = []
    for label, r, sym in (("controller", res, "K"), ("observer", obs, "L")):
        lines.append(
            f"[bold]{name}[/] {label}: {r.method} ({r.relaxation}) -> "
            f"{r.status} with {r.solver}, decay rate {r.decay_rate}"
        )
        lines += [f"{sym}_{i + 1} = {np.array2string(G, precision=4)}"
                  for i, G in enumerate(r.gains or [])]  # fmt: skip
    return tuple(lines)


def _complex_list(e: np.ndarray) -> list[list[float]]:
    """Eigenvalues as [re, im] pairs, sorted by real part (JSON has no complex numbers)."""
    e = sorted(np.asarray(e, complex), key=lambda v: (v.real, v.imag))
    return [[float(v.real), float(v.imag)] for v in e]
