"""Scenario closed loops: controllers from a scenario, three evaluation backends, simulation.

A *case* is one controller of a scenario as the SymbolicFunctions of its generated module
(``alpha``, ``gain``, ``control`` and, for the RDE controllers, ``p_rhs``; from
``modelgen.codegen.controllers.controller_functions``, exactly what ``modelgen build`` generates)
plus the run-time design inputs the scenario's design supplies (``c`` for the RDE constants,
``gains`` for PDC). The reference model x_ref' = s(x_ref) is the scenario's own function
``reference_rhs`` (always evaluated from its symbolic definition: it is the test signal, not
generated code); the controllers receive ``xrdot = s(x_ref)``. A *backend* evaluates the
functions: ``ReferenceBackend`` (sympy.lambdify of the symbolic definition, no code generator
involved), ``NumpyBackend`` (the generated numpy module) or ``CBackend`` (the generated C,
compiled and loaded with ctypes). The plant is the model's ``rhs`` in the same three forms.

The closed-loop state is ``z = [x, x_ref, P_packed]`` (P only for the RDE controllers).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy as sp

from modelgen.codegen.controllers import (
    ControllerRecipe,
    controller_functions,
    recipe_for,
)
from modelgen.codegen.function import Argument, Output, SymbolicFunction
from modelgen.controllers import FUZZY_MODELS, fuzzy_model
from modelgen.errors import ModelgenError
from modelgen.verify.scenario import Scenario
from modelgen.verify.simulate import (
    PMonitor,
    Trajectory,
    integrate_ivp,
    integrate_rk4,
    tracking_metrics,
)

__all__ = [
    "FUZZY_MODELS",
    "fuzzy_model",
    "ControllerCase",
    "call",
    "ScenarioSetup",
    "build_setup",
    "ReferenceBackend",
    "NumpyBackend",
    "CBackend",
    "closed_loop",
    "simulate",
    "evaluate_signals",
]

@dataclass
class ControllerCase:
    """One controller of a scenario: its generated module's recipe and functions, the run-time
    design inputs (``constants``: argument name -> values) and the numeric controller object."""

    name: str
    kind: str  # "rde" or "pdc"
    recipe: ControllerRecipe
    functions: tuple
    constants: dict[str, np.ndarray] = field(default_factory=dict)
    p0: np.ndarray | None = None
    monitor: PMonitor | None = None
    info: dict[str, Any] = field(default_factory=dict)
    controller: Any = None

    @property
    def module(self) -> str:
        """The generated module's name (``generated/controllers/<module>/`` when committed)."""
        return self.recipe.module

    def function(self, name: str):
        """The SymbolicFunction called ``name``."""
        for f in self.functions:
            if f.name == name:
                return f
        raise KeyError(name)


@dataclass
class ScenarioSetup:
    """Everything a scenario needs before simulating: T-S model, designs, LMI results, cases."""

    scenario: Scenario
    model: Any
    ts: Any
    ref_states: tuple[sp.Symbol, ...]
    ref_rhs: tuple[sp.Expr, ...]
    x0: np.ndarray
    xr0: np.ndarray
    d: np.ndarray
    cases: list[ControllerCase]
    lmi: dict[str, Any]
    design: Any = None
    notes: list[str] = field(default_factory=list)
    reference_fn: SymbolicFunction | None = None


def call(ctrl, case: ControllerCase, name: str, **values) -> np.ndarray:
    """Call function ``name`` of a case through backend ``ctrl``, its arguments taken by name
    from ``values`` and the case's run-time ``constants``."""
    fn = case.function(name)
    return ctrl(name, *[values[a.name] if a.name in values else case.constants[a.name]
                        for a in fn.inputs])


def _reference_function(states, rhs) -> SymbolicFunction:
    return SymbolicFunction("reference_rhs", (Argument.vector("xr", states, "reference state"),),
                            (Output("xrdot", sp.ImmutableMatrix(list(rhs)), doc="s(xr)"),),
                            "Reference model xr' = s(xr) (eq. 3.8).")


def build_setup(scenario: Scenario, progress: Callable[[str], None] | None = None) -> ScenarioSetup:
    """Build the T-S model, solve the LMIs, choose the RDE constants and form every controller."""
    from modelgen.controllers import pdc
    from modelgen.controllers.rde_tracking import RDETrackingController, design_constants
    from modelgen.model.catalog import get_model
    from modelgen.model.spec import parse_expression

    say = progress or (lambda _msg: None)
    sc = scenario.data
    model = get_model(scenario.model_name)
    if model.parameters:
        raise ModelgenError(f"{scenario.path.name}: model {model.name} has parameters; scenarios "
                            "support parameter-free models only")
    say("T-S model")
    fuzzy = sc["scenario"]["fuzzy_model"]
    ts = fuzzy_model(fuzzy)

    def pdc_recipe(feedforward: bool) -> ControllerRecipe:
        return recipe_for(fuzzy, "pdc", "feedforward" if feedforward else "plain")

    if ts.model.name != model.name:
        raise ModelgenError(f"{scenario.path.name}: [scenario] fuzzy_model {ts.model.name!r} "
                            f"models {ts.model.name}, not {model.name}")
    ref = sc["reference_model"]
    names = {nm: sp.Symbol(nm, real=True) for nm in ref["states"]}
    clash = set(names) & {s.name for s in model.states}
    if clash:
        raise ModelgenError(f"{scenario.path.name}: [reference_model] states reuse plant state "
                            f"names {sorted(clash)}")
    ref_states = tuple(names[nm] for nm in ref["states"])
    ref_rhs = []
    for k, text in enumerate(ref["rhs"]):
        try:
            ref_rhs.append(parse_expression(text, names))
        except ModelgenError as err:
            raise ModelgenError(f"{scenario.path.name}: [reference_model] rhs[{k + 1}]: "
                                f"{err}") from None
    x0 = np.array(sc["plant"]["x0"], dtype=float)
    xr0 = np.array(ref["x0"], dtype=float)
    d = np.array(sc["plant"]["disturbance"] or [0.0] * model.n_disturbances, dtype=float)
    A_loc = [np.asarray(a, dtype=float) for a in ts.numeric_locals()["A"]]
    B_loc = [np.asarray(b, dtype=float) for b in ts.numeric_locals()["B"]]
    cases: list[ControllerCase] = []
    lmi: dict[str, Any] = {}
    setup = ScenarioSetup(scenario, model, ts, ref_states, tuple(ref_rhs), x0, xr0, d, cases, lmi)
    wanted = scenario.controllers

    if "thesis_pdc" in wanted or "lmi_pdc" in wanted:
        tp = sc.get("thesis_pdc", {})
        printed = tp.get("K")
        if printed is not None:
            # modelgen's convention is u = -K Delta. The printed numbers stabilise the local
            # models only under that convention, so they are used as K_i directly; the printed
            # formula tau = +K Delta corresponds to K_i = -(printed) and is certified too, to
            # record that it fails (docs/errata.md).
            thesis_K = [np.asarray(k, dtype=float) for k in printed]
            sign = -1.0 if tp["printed_sign"] == "+" else 1.0
            minus_printed = [sign * k for k in thesis_K]
            say("certify the printed gains")
            lmi["thesis_gains_certified"] = pdc.certify_gains(
                A_loc, B_loc, thesis_K, sc["lmi"]["relaxation"])
            lmi["thesis_gains_as_printed_sign"] = pdc.certify_gains(
                A_loc, B_loc, minus_printed, sc["lmi"]["relaxation"], maximise_decay=False)
            lmi["thesis_gain_norms"] = [float(np.linalg.norm(k, 2)) for k in thesis_K]
        if "thesis_pdc" in wanted:
            ctrl = pdc.PDCController(ts, thesis_K, ref_states, name="thesis_pdc",
                                     feedforward=tp["feedforward"])
            cases.append(ControllerCase(
                "thesis_pdc", "pdc", pdc_recipe(tp["feedforward"]),
                (), {"gains": ctrl.gain_values().reshape(-1)}, controller=ctrl,
                info={"gains": [k.tolist() for k in thesis_K], "feedforward": tp["feedforward"],
                      "convention": "u = -sum alpha_i K_i Delta (+ v if feedforward) with K_i "
                      "the printed numbers"}))
        if "lmi_pdc" in wanted:
            lm = sc["lmi"]
            bound = lm["gain_bound"]
            if bound == "thesis":
                if printed is None:
                    raise ModelgenError(f"{scenario.path.name}: [lmi] gain_bound = 'thesis' "
                                        "needs [thesis_pdc] K")
                bound = max(lmi["thesis_gain_norms"])
            say("LMI PDC design")
            if lm["decay_rate"] == "max":
                res = pdc.max_decay_pdc(A_loc, B_loc, gain_bound=bound,
                                        relaxation=lm["relaxation"])
            else:
                res = pdc.solve_pdc(A_loc, B_loc, decay_rate=lm["decay_rate"],
                                    relaxation=lm["relaxation"], gain_bound=bound)
            lmi["lmi_pdc"] = res
            other = "tuan2001" if lm["relaxation"] == "tanaka-wang" else "tanaka-wang"
            if lm["decay_rate"] == "max":
                say(f"LMI PDC design ({other}, for comparison)")
                lmi[f"lmi_pdc_{other}"] = pdc.max_decay_pdc(A_loc, B_loc, gain_bound=bound,
                                                            relaxation=other)
            if res.feasible:
                ctrl = pdc.PDCController(ts, res.gains, ref_states, name="lmi_pdc",
                                         feedforward=lm["feedforward"])
                cases.append(ControllerCase(
                    "lmi_pdc", "pdc", pdc_recipe(lm["feedforward"]), (),
                    {"gains": ctrl.gain_values().reshape(-1)}, controller=ctrl,
                    info={"gains": [k.tolist() for k in res.gains],
                          "feedforward": lm["feedforward"]}))
            else:
                setup.notes.append(f"lmi_pdc not simulated: LMIs {res.status}")

    rde_modes = [(c, "as-printed" if c == "rde_as_printed" else "forward-flow")
                 for c in ("rde_as_printed", "rde_stable") if c in wanted]
    if rde_modes:
        rd = sc["rde"]
        for key in ("A2", "Q2", "R2"):
            if rd.get(key) is None:
                raise ModelgenError(f"{scenario.path.name}: [rde] {key}: missing field "
                                    "(an RDE controller is listed)")
        say("RDE design constants")
        design = design_constants(ts, rd["A2"], rd["Q2"], rd["R2"], rd["lambda"], rd["alpha"],
                                  rd["f1"], rd["p0_factor"])
        setup.design = design
        for name, mode in rde_modes:
            ctrl = RDETrackingController(ts, design, ref_states, ref_rhs, mode=mode, name=name)
            n = model.n_states
            cases.append(ControllerCase(
                name, "rde", recipe_for(fuzzy, "rde", mode), (), {"c": ctrl.constant_values()},
                p0=ctrl.packed_initial(), monitor=PMonitor(2 * n, n), controller=ctrl,
                info={"mode": mode}))
    order = {c: k for k, c in enumerate(wanted)}
    cases.sort(key=lambda c: order[c.name])
    for case in cases:  # the generated module's functions: what `modelgen build` generates
        case.functions = controller_functions(case.recipe)
    setup.reference_fn = _reference_function(ref_states, ref_rhs)
    return setup


# ----------------------------------------------------------------------------- backends


from modelgen.codegen.function import storage_positions  # noqa: E402


class ReferenceBackend:
    """Evaluates SymbolicFunctions straight from their sympy definition (lambdify, float64).

    Intermediates are substituted back, so no CSE or printer of the code generator is used.
    """

    def __init__(self, functions: Sequence) -> None:
        self._fns: dict[str, Callable] = {}
        for f in functions:
            outs = f.expanded_outputs()
            exprs = []
            for o, full in zip(f.outputs, outs, strict=True):
                exprs += [full[i, j] for i, j in storage_positions(o.shape, o.layout)]
            args = [list(a.flat) for a in f.inputs]
            lam = sp.lambdify(args, exprs, modules="numpy", cse=True)
            self._fns[f.name] = (lambda lam_: lambda *a: np.asarray(
                lam_(*a), dtype=float).ravel())(lam)

    def __call__(self, name: str, *args) -> np.ndarray:
        return self._fns[name](*args)


class NumpyBackend:
    """Evaluates the generated numpy module's functions (outputs flattened in storage order)."""

    def __init__(self, module) -> None:
        self.module = module

    def __call__(self, name: str, *args) -> np.ndarray:
        return np.asarray(getattr(self.module, name)(*args), dtype=float).reshape(-1)


class CBackend:
    """Evaluates the generated C through ctypes; a non-zero status is a ModelgenError."""

    def __init__(self, cmodule) -> None:
        self.cmodule = cmodule

    def __call__(self, name: str, *args) -> np.ndarray:
        status, outs = self.cmodule[name](*args)
        if status != 0:
            raise ModelgenError(f"generated C function {name} returned status {status}")
        return np.asarray(outs[0], dtype=float)


# ----------------------------------------------------------------------------- simulation


def closed_loop(setup: ScenarioSetup, case: ControllerCase, plant, ctrl):
    """``f(t, z)`` of the closed loop, plus z0 and the P monitor.

    The reference model is evaluated from its symbolic definition; the controller receives
    ``xrdot = s(x_ref)``.
    """
    n = setup.model.n_states
    d = setup.d
    has_p = case.kind == "rde"
    reference = ReferenceBackend([setup.reference_fn])

    if has_p:
        def f(t, z):
            x, xr, P = z[:n], z[n:2 * n], z[2 * n:]
            xrdot = reference("reference_rhs", xr)
            u = call(ctrl, case, "control", x=x, xr=xr, xrdot=xrdot, P=P)
            return np.concatenate([plant("rhs", x, u, d), xrdot,
                                   call(ctrl, case, "p_rhs", x=x, P=P)])
        z0 = np.concatenate([setup.x0, setup.xr0, case.p0])
    else:
        def f(t, z):
            x, xr = z[:n], z[n:2 * n]
            xrdot = reference("reference_rhs", xr)
            u = call(ctrl, case, "control", x=x, xr=xr, xrdot=xrdot)
            return np.concatenate([plant("rhs", x, u, d), xrdot])
        z0 = np.concatenate([setup.x0, setup.xr0])
    return f, z0, case.monitor


def simulate(setup: ScenarioSetup, case: ControllerCase, plant, ctrl, integrator: str = "ivp"
             ) -> Trajectory:
    """Simulate one controller over the scenario horizon with solve_ivp or RK4."""
    sim = setup.scenario.section("simulation")
    f, z0, mon = closed_loop(setup, case, plant, ctrl)
    T = setup.scenario.horizon
    if integrator == "ivp":
        return integrate_ivp(f, z0, T, method=sim["method"], rtol=sim["rtol"], atol=sim["atol"],
                             samples=sim["samples"], monitor=mon)
    dt = sim["rk4_dt"]
    every = max(1, int(round(T / dt / (sim["samples"] - 1))))
    return integrate_rk4(f, z0, T, dt, monitor=mon, sample_every=every)


def evaluate_signals(setup: ScenarioSetup, case: ControllerCase, traj: Trajectory, ctrl
                     ) -> dict[str, Any]:
    """u(t), K(t), ||K(t)||, eig P(t) and the tracking metrics along a trajectory."""
    n, m = setup.model.n_states, setup.model.n_inputs
    t, z = traj.t, traj.z
    x, xr = z[:, :n], z[:, n:2 * n]
    us, kn = [], []
    reference = ReferenceBackend([setup.reference_fn])
    for k in range(len(t)):
        P = z[k, 2 * n:] if case.kind == "rde" else None
        xrdot = reference("reference_rhs", xr[k])
        us.append(call(ctrl, case, "control", x=x[k], xr=xr[k], xrdot=xrdot, P=P))
        K = call(ctrl, case, "gain", x=x[k], P=P).reshape(m, n)
        kn.append(np.linalg.norm(K, 2) if np.all(np.isfinite(K)) else np.inf)
    u = np.array(us)
    sc = setup.scenario
    claim_states = sc.section("claims").get("states") or []
    names = [s.name for s in setup.model.states]
    idx = [names.index(s) for s in claim_states]
    metrics = tracking_metrics(t, x - xr, u, np.array(kn), sc.section("checks")["settling_band"],
                               idx or None)
    out = {"t": t, "x": x, "xr": xr, "u": u, "gain_norm": np.array(kn), "metrics": metrics}
    if case.monitor is not None:
        out["eig_P"] = case.monitor.eig(z)
    return out
