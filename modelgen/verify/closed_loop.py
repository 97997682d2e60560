"""The scenario setup, its designed cases, each case's generated closed loop, its runs.

* :func:`build_setup` gives a :class:`ScenarioSetup`: the plant (model, parameter vector,
  initial states) and every ``[[case]]`` designed through its kind (:class:`ControllerCase`:
  the Controller, the recipe and SymbolicFunctions of its generated module, exactly what
  ``modelgen build`` generates, and the design's run-time parameters and initial state), with
  the cases the design says cannot be simulated and why.
* The case's loop: :func:`case_loop` wires it once (:func:`modelgen.codegen.loop.
  closed_loop_functions`: ``loop_rhs(t, z, p)``, ``loop_outputs(t, z, p)``, ... and the
  :class:`~modelgen.codegen.loop.wiring.LoopLayout` of z, p and the outputs);
  :func:`loop_parameters` and :func:`loop_initial_state` give its p and z0;
  :func:`loop_files` renders its module (cached) and :func:`compiled_loop` builds its C with
  the simulation driver.
* The backends of that one loop (:class:`LoopBackend`, all from :func:`loop_backends`):
  :class:`ReferenceLoop`, the symbolic loop evaluated by CasADi (no code of modelgen's
  generators: the mathematics the others are compared with), and one per registered code
  backend that runs closed loops (:func:`modelgen.codegen.backends.loop_backends`), by the
  runner registered under its name (:data:`LOOP_RUNNERS`): :class:`NumpyLoop`, the generated
  numpy module; :class:`CLoop`, the generated C and its driver.
* The runs: :func:`simulate_loop` (solve_ivp with the scenario's method, or RK4, in the
  driver for a :class:`CLoop`), :func:`simulate_driver` (the driver's adaptive methods) and
  :func:`cvodes_trajectory` (CasADi's CVODES on the symbolic loop, the long runs' evidence);
  :func:`loop_monitor` stops them at their events; :func:`loop_signals` gives what a run
  shows (u, the reference, gain norms, monitor values, eigenvalues, the tracking metrics).

:class:`ReferenceBackend` (sympy.lambdify of SymbolicFunctions) evaluates one set of functions
alone: :mod:`modelgen.verify.stepping` checks the controller's generated step with it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.codegen.controllers import (
    ControllerRecipe,
    controller_functions,
)
from modelgen.codegen.names import LOOP_OUTPUTS, LOOP_RHS
from modelgen.controllers.base import (
    DOMAIN_ROLE,
    GAIN_ROLE,
    MONITOR_ROLE,
    Controller,
    Role,
)
from modelgen.controllers.registry import case_kind
from modelgen.controllers.scenario import DRIVER_METHODS, CaseSpec, Scenario
from modelgen.errors import ModelgenError
from modelgen.verify.simulate import (
    MonitorSet,
    PMonitor,
    Trajectory,
    integrate_ivp,
    integrate_rk4,
    state_settling,
    tracking_metrics,
)

__all__ = [
    "ControllerCase",
    "ScenarioSetup",
    "build_setup",
    "design_case",
    "recipe_source",
    "ReferenceBackend",
    "run_signals",
    "case_loop",
    "case_signals",
    "loop_parameters",
    "loop_initial_state",
    "loop_module_name",
    "loop_files",
    "compiled_loop",
    "LoopBackend",
    "LOOP_RUNNERS",
    "register_loop_runner",
    "ReferenceLoop",
    "NumpyLoop",
    "CLoop",
    "loop_backends",
    "loop_monitor",
    "simulate_loop",
    "loop_signals",
    "DRIVER_METHODS",
    "simulate_driver",
    "cvodes_trajectory",
    "cvodes_reference",
    "CVODES_STARTS",
    # the old Python loop, for tests/codegen/test_fmu.py until the FMU runs on the loop
]


@dataclass
class ControllerCase:
    """One case of a scenario: its spec, designed Controller, generated module's recipe and
    functions, the design's run-time parameters and initial state, the case's own plant
    initial state if it has one, and its loop (:func:`case_loop`, wired on first use).

    ``monitor``, ``signal_roles``, ``roles``, ``block_slices`` and ``arguments`` (and
    :attr:`domain_function`) are read by the old Python loop at the end of this module only,
    and go with it; the generated loop takes all of that from its layout."""

    spec: CaseSpec
    controller: Controller
    recipe: ControllerRecipe
    functions: tuple
    params: dict[str, np.ndarray] = field(default_factory=dict)
    init: dict[str, np.ndarray] = field(default_factory=dict)
    monitor: MonitorSet | None = None
    # the declarations the old loop reads every evaluation, taken once (a controller may
    # build its properties anew on each access: the RDE's P block checks its symmetry)
    signal_roles: tuple[tuple[str, Role], ...] = ()
    roles: frozenset[Role] = frozenset()
    block_slices: tuple[tuple[str, int, int], ...] = ()
    arguments: dict[str, tuple[str, ...]] = field(default_factory=dict)
    x0: np.ndarray | None = None  # the case's own plant initial state ([[case]] x0)
    _loop: Any = None  # its LoopFunctions, wired on first use (case_loop)

    @property
    def name(self) -> str:
        """The case name."""
        return self.spec.name

    @property
    def kind(self) -> str:
        """The case kind."""
        return self.spec.kind

    @property
    def module(self) -> str:
        """The generated module's name (``generated/controllers/<module>/`` when committed)."""
        return self.recipe.module

    @property
    def gain_functions(self) -> tuple[str, ...]:
        """The extra functions with role ``gain`` (their norms are metrics)."""
        return tuple(f.name for f in self.controller.extra_functions() if f.role == GAIN_ROLE)

    @property
    def gain_function(self) -> str | None:
        """The first extra function with role ``gain`` (``max_gain_norm``), if any."""
        return next(iter(self.gain_functions), None)

    @property
    def domain_function(self) -> str | None:
        """The extra function with role ``domain`` (margins that must stay positive), if any."""
        return next(
            (f.name for f in self.controller.extra_functions() if f.role == DOMAIN_ROLE), None
        )


@dataclass
class ScenarioSetup:
    """Everything a scenario needs before its runs: the plant (model, initial state, the
    reference model's initial state, parameter vector), the designed cases, the cases not
    simulated (and why), notes for the report, and the design context (its T-S model...)."""

    scenario: Scenario
    model: Any
    x0: np.ndarray
    xr0: np.ndarray
    p: np.ndarray | None
    cases: list[ControllerCase]
    skipped: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    context: Any = None

    @property
    def ts(self):
        """The scenario's T-S model (a ModelgenError when it names none)."""
        return self.context.ts_model


def recipe_source(scenario: Scenario) -> str:
    """A shipped scenario by name (the build's recipes: one structure, computed once), any
    other by its path."""
    from modelgen.resources import scenarios_dir

    shipped = scenario.path.resolve().parent == scenarios_dir().resolve()
    return scenario.name if shipped else str(scenario.path)


def design_case(
    spec: CaseSpec, scenario: Scenario, context, offset: int
) -> tuple[ControllerCase, str | None]:
    """Design one case: ``(case, None)``, or ``(case, reason)`` without its run-time
    parameters and initial state when the design says it cannot be simulated. ``offset`` is
    where its first state block sits in the old loop's z (``block_slices``, ``monitor``)."""
    cls = case_kind(spec.kind)
    try:
        ctrl = cls.from_case(spec.name, spec.fields, context, design=True)
    except ModelgenError as err:
        raise ModelgenError(f"{scenario.path.name}: [[case]] {spec.name}: {err}") from None
    recipe = ControllerRecipe(recipe_source(scenario), spec.name)
    case = ControllerCase(spec, ctrl, recipe, controller_functions(recipe))
    if spec.x0 is not None:
        case.x0 = np.asarray(spec.x0, dtype=float)
    reason = ctrl.not_runnable()
    if reason is not None:
        return case, reason
    case.params = {
        k: np.asarray(v, dtype=float).reshape(-1) for k, v in ctrl.parameter_values().items()
    }
    case.init = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in ctrl.initial_state().items()}
    monitors, slices = [], []
    for b in ctrl.state_blocks:
        slices.append((b.name, offset, b.size))
        if b.positive_definite:
            monitors.append((b.name, PMonitor(offset, b.arg.matrix.rows)))
        offset += b.size
    case.monitor = MonitorSet(tuple(monitors)) if monitors else None
    case.block_slices = tuple(slices)
    case.signal_roles = tuple((s.arg.name, s.role) for s in ctrl.signals)
    case.roles = frozenset(role for _, role in case.signal_roles)
    case.arguments = {f.name: tuple(a.name for a in f.inputs) for f in case.functions}
    return case, None


def build_setup(
    scenario: Scenario,
    progress: Callable[[str], None] | None = None,
    only: Sequence[str] | None = None,
) -> ScenarioSetup:
    """Design every case of the scenario (through its kind), or the cases named in ``only``,
    with the plant's parameters and initial states."""
    say = progress or (lambda _msg: None)
    model = scenario.model()
    context = scenario.design_context(progress=say)
    p = scenario.parameter_vector(model) if model.parameters else None
    setup = ScenarioSetup(
        scenario=scenario,
        model=model,
        x0=scenario.x0,
        xr0=scenario.xr0,
        p=p,
        cases=[],
        context=context,
    )
    setup.notes += list(scenario.notes)
    # the first state block follows x and a reference ODE's state, as in the loop's z
    ode = scenario.reference_t is None
    base = model.n_states + (len(scenario.reference_states) if ode else 0)
    for spec in scenario.cases:
        if only is not None and spec.name not in only:
            continue
        case, reason = design_case(spec, scenario, context, base)
        if reason is not None:
            setup.skipped[spec.name] = reason
            setup.notes.append(f"{spec.name} not simulated: {reason}")
        setup.cases.append(case)
    return setup


# ----------------------------------------------------------------------------- backends


class ReferenceBackend:
    """Evaluates SymbolicFunctions straight from their definition, on CasADi (float64): each
    function's SX graph (its intermediates in order, as defined) run by CasADi's virtual
    machine. No CSE, printer or compiler of modelgen's code generators is involved, so the
    generated code is checked against mathematics; a value off the real domain (the square
    root of a negative number) is NaN."""

    def __init__(self, functions: Sequence) -> None:
        from modelgen.codegen.casadi import to_casadi
        from modelgen.codegen.function import Layout

        self._fns = {f.name: to_casadi(f) for f in functions}
        # a matrix argument is an (r, c) SX in CasADi; its values come row-major
        self._shapes = {f.name: [a.shape if a.layout is Layout.MATRIX else (-1,)
                                 for a in f.inputs] for f in functions}  # fmt: skip

    def __call__(self, name: str, *args) -> np.ndarray:
        shapes = self._shapes[name]
        ins = [np.asarray(a, dtype=float).reshape(s) for a, s in zip(args, shapes, strict=True)]
        outs = self._fns[name](*ins)
        outs = outs if isinstance(outs, (list, tuple)) else [outs]
        # an (r, c) result as a numpy array reads row-major, as modelgen stores it
        return np.concatenate([np.array(o, dtype=float).reshape(-1) for o in outs])


# ----------------------------------------------------------------------------- signals


def _by_name(names: list[str], count: int, metrics: dict, *keys: str) -> dict[str, dict]:
    """Per-state entries of the ``<key>_vector`` metrics, by state name."""
    return {names[k]: {key: metrics[f"{key}_vector"][k] for key in keys} for k in range(count)}


def run_signals(
    setup: ScenarioSetup, case: ControllerCase, traj: Trajectory, outs: dict[str, np.ndarray]
) -> dict[str, Any]:
    """u(t), the norm of every ``gain`` function (``gain_norm`` is the first one's), the
    outputs of its ``monitor`` functions, the eigenvalues of every monitored block, the tracking
    metrics (for a case that tracks the reference) and the samples a
    :class:`~modelgen.controllers.base.CaseRun` carries, from the loop's outputs at the run's
    samples (``outs``: ``u``, ``xr`` and each gain and monitor function, one row per sample),
    the state blocks where the case's loop layout puts them in z. A reference that covers
    some states only (``[reference] states``) is compared with those;
    ``xr`` has NaN in the columns of the others."""
    n, m = setup.model.n_states, setup.model.n_inputs
    t, z = traj.t, traj.z
    x = z[:, :n]
    gains = case.gain_functions
    monitors = [f.name for f in case.controller.extra_functions() if f.role == MONITOR_ROLE]
    norms: dict[str, list[float]] = {g: [] for g in gains}
    for g in gains:
        for K in outs[g]:
            K = K.reshape(m, -1) if K.size % m == 0 else K
            norms[g].append(np.linalg.norm(K, 2) if np.all(np.isfinite(K)) else np.inf)
    u, xr = outs["u"], outs["xr"]
    kn = np.array(norms[gains[0]]) if gains else np.array([])
    sc = setup.scenario
    claim_states = sc.section("claims").get("states") or []
    names = list(sc.tracked_states(np.array([s.name for s in setup.model.states])))
    idx = [names.index(s) for s in claim_states]
    tracked = sc.tracked_states(x)
    err = tracked - xr if case.controller.tracks_reference else np.zeros_like(tracked)
    band_fraction = sc.section("checks")["settling_band"]
    metrics = tracking_metrics(t, err, u, kn, band_fraction, idx or None)
    if case.controller.tracks_reference:
        metrics["by_state"] = _by_name(
            names, tracked.shape[1], metrics, "iae", "final_error", "total_variation"
        )
        rms = np.sqrt(np.mean(err**2, axis=0))
        for k, nm in enumerate(names):
            metrics["by_state"][nm]["rms_error"] = float(rms[k])
            metrics["by_state"][nm].update(state_settling(t, err[:, k], xr[:, k], band_fraction))
    else:
        metrics = {
            k: metrics[k]
            for k in ("control_energy", "max_gain_norm", "t_end", "control_energy_vector")
        }
    inputs = [s.name for s in setup.model.inputs]
    metrics["by_input"] = {
        nm: {"control_energy": metrics["control_energy_vector"][j]} for j, nm in enumerate(inputs)
    }
    for g in gains[1:]:
        metrics[f"max_norm_{g}"] = float(np.max(norms[g])) if norms[g] else None
    if sc.tracked is not None:
        full = np.full_like(x, np.nan)
        full[:, list(sc.tracked)] = xr
        xr = full
    out = {
        "t": t,
        "x": x,
        "xr": xr,
        "u": u,
        "gain_norm": kn,
        "metrics": metrics,
        "gain_norms": {g: np.array(v) for g, v in norms.items()},
    }
    blocks = case_loop(setup, case).layout.blocks
    out["blocks"] = {b.name: z[:, b.offset : b.offset + b.size] for b in blocks}
    if monitors:
        values = {name: np.asarray(outs[name]) for name in monitors}
        out["monitor"] = values
        # over the finite samples (a run that breaks down ends in a non-finite one)
        metrics["monitor"] = {}
        for name, v in values.items():
            fin = v[np.all(np.isfinite(v), axis=1)]
            metrics["monitor"][name] = {
                "peak_abs": np.abs(fin).max(axis=0).tolist() if len(fin) else [],
                "min_abs": np.abs(fin).min(axis=0).tolist() if len(fin) else [],
                "final_abs": np.abs(fin[-1]).tolist() if len(fin) else [],
            }
    for b in blocks:
        if b.positive_definite:
            out[f"eig_{b.name}"] = PMonitor(b.offset, b.rows).eig(z)
    return out


# ----------------------------------------------------------------------------- the generated loop

#: The scenario integration methods whose loop also generates ``loop_jac`` (implicit ones).
IMPLICIT_METHODS = ("Radau", "BDF", "rosenbrock")


def case_loop(setup: ScenarioSetup, case: ControllerCase):
    """The case's closed loop as SymbolicFunctions (:func:`modelgen.codegen.loop.
    closed_loop_functions`), wired once per case; with ``loop_jac`` when the scenario's method
    is implicit."""
    if case._loop is None:
        from modelgen.codegen.loop import closed_loop_functions

        method = setup.scenario.section("simulation").get("method")
        case._loop = closed_loop_functions(setup.scenario, case.controller,
                                           jacobian=method in IMPLICIT_METHODS)  # fmt: skip
    return case._loop


def case_signals(setup: ScenarioSetup, case: ControllerCase
                 ) -> Callable[[float, np.ndarray], dict[str, np.ndarray]]:  # fmt: skip
    """The controller's signals by argument name at (t, z) of the case's loop: the loop's
    ``loop_signals`` (one output per role the controller reads) evaluated by CasADi, what a
    harness around the controller's own ``*_step`` feeds it."""
    from modelgen.codegen.loop import closed_loop_functions

    roles = tuple(dict.fromkeys(role for _, role in case.signal_roles))
    fn = closed_loop_functions(setup.scenario, case.controller, signals=roles).signals
    ev, p = ReferenceBackend([fn]), loop_parameters(setup, case)
    params = (p,) if p.size else ()  # the loop's arguments: (t, z, p), p only when it has some
    cuts = np.cumsum([0, *(len(o.exprs) for o in fn.outputs)])

    def at(t: float, z: np.ndarray) -> dict[str, np.ndarray]:
        flat = ev(fn.name, np.array([t], dtype=float), np.asarray(z, dtype=float), *params)
        by_role = {r: flat[cuts[k] : cuts[k + 1]] for k, r in enumerate(roles)}
        return {name: by_role[role] for name, role in case.signal_roles}

    return at


def loop_parameters(setup: ScenarioSetup, case: ControllerCase, p: np.ndarray | None = None,
                    knobs: tuple[float, float] = (1.0, 0.0)) -> np.ndarray:  # fmt: skip
    """The loop's parameter vector: the plant's (``p``, default the scenario's), the design's
    run-time parameters, the disturbance knobs (amplitude, phase; 1 and 0: the scenario's)."""
    L = case_loop(setup, case).layout
    plant = setup.p if p is None else np.asarray(p, dtype=float)
    parts = [np.asarray(plant, dtype=float).reshape(-1)] if L.n_plant_parameters else []
    parts += [np.asarray(case.params[name], dtype=float).reshape(-1)[:size]
              for name, _, size in L.parameters]  # fmt: skip
    if L.knobs is not None:
        parts.append(np.asarray(knobs, dtype=float))
    return np.concatenate(parts) if parts else np.zeros(0)


def loop_initial_state(setup: ScenarioSetup, case: ControllerCase,
                       x0: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """z0 of the case's loop: the plant's initial state (``x0``, default the case's or the
    scenario's), the reference model's, each block's initial value."""
    L = case_loop(setup, case).layout
    x0 = (setup.x0 if case.x0 is None else case.x0) if x0 is None else x0
    parts = [np.asarray(x0, dtype=float)]
    if L.n_reference:
        parts.append(np.asarray(setup.xr0, dtype=float))
    parts += [np.asarray(case.init[b.name], dtype=float).reshape(-1) for b in L.blocks]
    return np.concatenate(parts)


def loop_module_name(case: ControllerCase) -> str:
    """The generated loop module of a case (``<controller module>_loop``)."""
    from modelgen.codegen.loop.module import loop_module_name as name

    return name(case.module)


def loop_files(setup: ScenarioSetup, case: ControllerCase) -> dict[str, str]:
    """The rendered files of the case's loop module (header, source, numpy module, driver),
    from the build cache when its inputs are unchanged."""
    from modelgen.codegen.loop.module import cached_loop_files

    origin = f"the closed loop of {case.recipe.origin}"
    return cached_loop_files(case_loop(setup, case), loop_module_name(case), origin)


def compiled_loop(setup: ScenarioSetup, case: ControllerCase, workdir: Path, compiler: str = "gcc"):
    """The case's loop module compiled (strict flags) and loaded:
    :class:`~modelgen.codegen.loop.runtime.CompiledLoop`."""
    from modelgen.codegen.loop.runtime import compile_loop

    name = loop_module_name(case)
    return compile_loop(loop_files(setup, case), name, case_loop(setup, case),
                        Path(workdir) / name, compiler=compiler)  # fmt: skip


# ----------------------------------------------------------------------------- loop backends


class LoopBackend:
    """Evaluates one case's loop functions (``loop_rhs``, ``loop_outputs``) at the loop
    parameters ``p`` by one path; ``label`` names it in checks (a generated one: the name of
    its code backend). Subclasses give :meth:`rhs` (one point) and :meth:`outputs` (many
    samples); a generated one also :meth:`open`."""

    label = ""
    #: whether fixed-step runs go through the backend's own generated driver (the C one)
    #: rather than RK4 stepped from Python over :meth:`rhs`
    driver = False

    @classmethod
    def open(cls, setup: ScenarioSetup, case: ControllerCase, workdir: Path,
             compiler: str | None) -> LoopBackend | None:  # fmt: skip
        """The case's generated loop in this backend, written under ``workdir`` and loaded;
        None when it cannot run here (the C one without a compiler)."""
        raise NotImplementedError

    def __init__(self, loop, p: np.ndarray) -> None:
        self.loop = loop
        self.p = np.ascontiguousarray(p, dtype=float)

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """dz/dt at (t, z)."""
        raise NotImplementedError

    def outputs(self, t: np.ndarray, z: np.ndarray) -> dict[str, np.ndarray]:
        """Every loop output at the samples (t[k], z[k]), one row per sample, by name."""
        raise NotImplementedError

    def rhs_many(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        """dz/dt at the samples (t[k], z[k]), one row per sample."""
        return np.array([self.rhs(tk, zk) for tk, zk in zip(t, z, strict=True)])

    def outputs_at(self, t: float, z: np.ndarray) -> dict[str, np.ndarray]:
        """Every loop output at one point (t, z), by name."""
        return {k: v[0] for k, v in self.outputs(np.array([t]), np.asarray(z)[None, :]).items()}

    def _args(self, *first):
        return (*first, self.p) if self.p.size else first


class ReferenceLoop(LoopBackend):
    """The symbolic loop evaluated by CasADi (the SX graph of the SymbolicFunctions, CasADi's
    own virtual machine): no code of modelgen's generators runs, so it is the mathematics the
    generated loops are compared with."""

    label = "reference"

    def __init__(self, loop, p: np.ndarray) -> None:
        from modelgen.codegen.casadi import to_casadi

        super().__init__(loop, p)
        self._rhs_fn = to_casadi(loop.rhs)
        self._out_fn = to_casadi(loop.outputs)
        self._names = [o.name for o in loop.outputs.outputs]
        # the buffer interface: a call is ~25 us instead of ~100 us through numpy conversions
        self._t = np.zeros(1)
        self._z = np.zeros(loop.layout.n_z)
        self._zdot = np.zeros(loop.layout.n_z)
        buf, self._trigger = self._rhs_fn.buffer()
        for k, a in enumerate(self._args(self._t, self._z)):
            buf.set_arg(k, memoryview(a))
        buf.set_res(0, memoryview(self._zdot))
        self._buf = buf
        self._maps: dict[int, Any] = {}
        self._one = {o.name: np.zeros(o.size) for o in loop.outputs.outputs}
        obuf, self._out_trigger = self._out_fn.buffer()
        for k, a in enumerate(self._args(self._t, self._z)):
            obuf.set_arg(k, memoryview(a))
        for k, name in enumerate(self._names):
            obuf.set_res(k, memoryview(self._one[name]))
        self._obuf = obuf

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        self._t[0] = t
        self._z[:] = z
        self._trigger()
        return self._zdot.copy()

    def outputs(self, t: np.ndarray, z: np.ndarray) -> dict[str, np.ndarray]:
        n = len(t)
        if n == 0:
            return {name: np.zeros((0, o.size)) for name, o in
                    zip(self._names, self.loop.outputs.outputs, strict=True)}  # fmt: skip
        mapped = self._maps.get(n)
        if mapped is None:
            mapped = self._maps[n] = self._out_fn.map(n)
        args = [np.asarray(t, dtype=float)[None, :], np.asarray(z, dtype=float).T]
        if self.p.size:
            args.append(np.repeat(self.p[:, None], n, axis=1))
        res = mapped(*args)
        res = res if isinstance(res, (list, tuple)) else [res]
        return {name: np.array(r).T for name, r in zip(self._names, res, strict=True)}

    def rhs_many(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        n = len(t)
        key = (LOOP_RHS, n)
        mapped = self._maps.get(key)
        if mapped is None:
            mapped = self._maps[key] = self._rhs_fn.map(n)
        args = [np.asarray(t, dtype=float)[None, :], np.asarray(z, dtype=float).T]
        if self.p.size:
            args.append(np.repeat(self.p[:, None], n, axis=1))
        return np.array(mapped(*args)).T

    def outputs_at(self, t: float, z: np.ndarray) -> dict[str, np.ndarray]:
        self._t[0] = t
        self._z[:] = z
        self._out_trigger()
        return {name: v.copy() for name, v in self._one.items()}


#: The runner of each code backend that runs closed loops, by backend name
#: (:func:`register_loop_runner`); :func:`loop_backends` opens one per such backend.
LOOP_RUNNERS: dict[str, type[LoopBackend]] = {}


def register_loop_runner(runner: type[LoopBackend]) -> type[LoopBackend]:
    """Add ``runner`` to :data:`LOOP_RUNNERS` under its ``label``, the name of a registered
    code backend that declares ``loop``; a label already taken is refused, naming both."""
    from modelgen.codegen.backends import get_backend

    if not get_backend(runner.label).loop:
        raise ModelgenError(f"loop runner {runner.__qualname__}: backend {runner.label!r} "
                            "does not declare closed loops (its `loop` is False)")  # fmt: skip
    taken = LOOP_RUNNERS.get(runner.label)
    if taken is not None:
        raise ModelgenError(f"loop runner {runner.__module__}.{runner.__qualname__} for "
                            f"backend {runner.label!r}: already registered by "
                            f"{taken.__module__}.{taken.__qualname__}")  # fmt: skip
    LOOP_RUNNERS[runner.label] = runner
    return runner


@register_loop_runner
class NumpyLoop(LoopBackend):
    """The loop's generated numpy module (vectorised over the samples)."""

    label = "numpy"

    @classmethod
    def open(cls, setup: ScenarioSetup, case: ControllerCase, workdir: Path,
             compiler: str | None) -> NumpyLoop:  # fmt: skip
        """The case's loop module written to ``workdir/<module>/`` and imported."""
        from modelgen.codegen.backends.numpy import load_numpy_module

        name = loop_module_name(case)
        folder = Path(workdir) / name
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{name}.py").write_text(loop_files(setup, case)[f"{name}.py"])
        return cls(case_loop(setup, case), loop_parameters(setup, case),
                   load_numpy_module(folder / f"{name}.py"))  # fmt: skip

    def __init__(self, loop, p: np.ndarray, module) -> None:
        super().__init__(loop, p)
        self.module = module
        self._names = [o.name for o in loop.outputs.outputs]

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        return np.asarray(self.module.loop_rhs(*self._args(np.array([t]), z)), dtype=float)

    def rhs_many(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        out = self.module.loop_rhs(*self._args(np.asarray(t, dtype=float)[:, None], z))
        return np.asarray(out, dtype=float).reshape(len(t), -1)

    def outputs(self, t: np.ndarray, z: np.ndarray) -> dict[str, np.ndarray]:
        res = self.module.loop_outputs(*self._args(np.asarray(t, dtype=float)[:, None], z))
        res = res if isinstance(res, tuple) else (res,)
        return {name: np.asarray(r, dtype=float).reshape(len(t), -1)
                for name, r in zip(self._names, res, strict=True)}  # fmt: skip


@register_loop_runner
class CLoop(LoopBackend):
    """The loop's generated C (one shared library with its driver): :meth:`rhs` and
    :meth:`outputs` through ctypes, fixed-step runs entirely in the driver."""

    label = "c"
    driver = True

    @classmethod
    def open(cls, setup: ScenarioSetup, case: ControllerCase, workdir: Path,
             compiler: str | None) -> CLoop | None:  # fmt: skip
        """The case's loop compiled with ``compiler`` under ``workdir``; None without one."""
        if compiler is None:
            return None
        return cls(case_loop(setup, case), loop_parameters(setup, case),
                   compiled_loop(setup, case, workdir, compiler))  # fmt: skip

    def __init__(self, loop, p: np.ndarray, compiled) -> None:
        super().__init__(loop, p)
        self.compiled = compiled
        self._rhs_fn = compiled.functions[LOOP_RHS]
        self._out_fn = compiled.functions[LOOP_OUTPUTS]
        self._names = [o.name for o in loop.outputs.outputs]

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        status, (zdot,) = self._rhs_fn(*self._args(np.array([t]), z))
        return zdot if status == 0 else np.full(zdot.shape, np.nan)

    def outputs(self, t: np.ndarray, z: np.ndarray) -> dict[str, np.ndarray]:
        rows: dict[str, list] = {name: [] for name in self._names}
        for tk, zk in zip(t, z, strict=True):
            status, outs = self._out_fn(*self._args(np.array([tk]), zk))
            for name, o in zip(self._names, outs, strict=True):
                rows[name].append(o if status == 0 else np.full(o.shape, np.nan))
        return {name: np.array(v).reshape(len(t), -1) for name, v in rows.items()}


def loop_monitor(case: ControllerCase, backend: LoopBackend) -> MonitorSet | None:
    """The runs' monitor from the loop's layout: every positive definite block, and the
    smallest margin of the controller's ``domain`` function through ``backend``."""
    from modelgen.codegen.loop.wiring import DOMAIN_ROLE as DOMAIN

    L = backend.loop.layout
    blocks = tuple((b.name, PMonitor(b.offset, b.rows)) for b in L.blocks if b.positive_definite)
    domains = L.extra(DOMAIN)
    if not domains:
        return MonitorSet(blocks) if blocks else None
    name = domains[0]

    def margin(t: float, z: np.ndarray) -> float:
        with np.errstate(invalid="ignore"):
            return float(np.min(backend.outputs_at(t, z)[name]))

    return MonitorSet(blocks, margin, name)


def _samples(setup: ScenarioSetup, horizon: float, dt: float) -> np.ndarray:
    """The fixed-step sample times of a run over ``horizon`` (every ``horizon / dt /
    (samples - 1)`` steps, and the last): those of :func:`~modelgen.verify.simulate.
    integrate_rk4`."""
    steps = int(round(horizon / dt))
    every = max(1, int(round(horizon / dt / (setup.scenario.section("simulation")["samples"]
                                             - 1))))  # fmt: skip
    return np.array(sorted({0, *range(every, steps + 1, every), steps})) * dt


def simulate_loop(setup: ScenarioSetup, case: ControllerCase, backend: LoopBackend,
                  integrator: str = "ivp") -> Trajectory:  # fmt: skip
    """Simulate the case's loop through ``backend`` over the scenario horizon with solve_ivp
    (the scenario's method and tolerances), or with RK4 over ``[simulation] rk4_horizon``
    (default: the horizon); a backend with a ``driver`` (:class:`CLoop`) runs RK4 in it."""
    sim = setup.scenario.section("simulation")
    z0 = loop_initial_state(setup, case)
    mon = loop_monitor(case, backend)
    T = setup.scenario.horizon
    if integrator == "ivp":
        return integrate_ivp(backend.rhs, z0, T, method=sim["method"], rtol=sim["rtol"],
                             atol=sim["atol"], samples=sim["samples"], monitor=mon,
                             fallback_dt=sim["rk4_dt"])  # fmt: skip
    dt = sim["rk4_dt"]
    T = min(T, sim.get("rk4_horizon") or T)
    if backend.driver:
        return _driver_rk4(backend, z0, _samples(setup, T, dt), dt, mon)
    every = max(1, int(round(T / dt / (sim["samples"] - 1))))
    return integrate_rk4(backend.rhs, z0, T, dt, monitor=mon, sample_every=every)


#: The driver's stops by the verifier's names (a non-finite state: the integration failed).
_DRIVER_STATUS = {"non_finite": "integration_failed", "step_too_small": "integration_failed",
                  "step_budget": "integration_failed"}  # fmt: skip


def _driver_rk4(backend: CLoop, z0, t_out, dt: float, mon) -> Trajectory:
    run = backend.compiled.simulate(backend.p, z0, t_out, method="rk4", dt=dt, outputs=False)
    if run.status in ("singular_parameters", "bad_options"):
        raise ModelgenError(f"{backend.compiled.module}: the driver refused the run "
                            f"({run.status})")  # fmt: skip
    status = _DRIVER_STATUS.get(run.status, run.status)
    traj = Trajectory(run.t, run.z, status, method=f"RK4 dt={dt:g} (generated driver)",
                      nfev=run.stats["rhs_evals"])  # fmt: skip
    if status != "ok":
        traj.t_event = run.t_end
        traj.event = mon.detail(run.t_end, run.z[-1]) if mon is not None else {}
        if run.status == "non_finite":
            traj.message = f"non-finite {run.what} at t = {run.t_end:.6g} s"
    return traj


def loop_signals(setup: ScenarioSetup, case: ControllerCase, traj: Trajectory,
                 backend: LoopBackend) -> dict[str, Any]:  # fmt: skip
    """:func:`run_signals` of a run, the loop's outputs evaluated through ``backend``."""
    with np.errstate(all="ignore"):
        return run_signals(setup, case, traj, backend.outputs(traj.t, traj.z))


def loop_backends(setup: ScenarioSetup, case: ControllerCase, workdir: Path,
                  compiler: str | None) -> dict[str, LoopBackend]:  # fmt: skip
    """The case's loop by every path: the symbolic reference (CasADi) under its label, then
    each registered code backend that runs closed loops, in registry order, by its runner
    (:data:`LOOP_RUNNERS`; the C one only with a compiler). A loop backend without a runner
    is an error naming it, not a backend silently left unchecked."""
    from modelgen.codegen.backends import loop_backends as generated

    out: dict[str, LoopBackend] = {
        ReferenceLoop.label: ReferenceLoop(case_loop(setup, case), loop_parameters(setup, case))
    }
    for name in generated():
        runner = LOOP_RUNNERS.get(name)
        if runner is None:
            raise ModelgenError(f"backend {name!r} declares closed loops but no loop runner "
                                "is registered for it (register_loop_runner)")  # fmt: skip
        backend = runner.open(setup, case, workdir, compiler)
        if backend is not None:
            out[name] = backend
    return out


def simulate_driver(setup: ScenarioSetup, case: ControllerCase, backend: CLoop) -> Trajectory:
    """The case over the scenario horizon in the generated driver with the scenario's adaptive
    method (:data:`DRIVER_METHODS`) and tolerances, at ``samples`` evenly spaced times."""
    sim = setup.scenario.section("simulation")
    z0 = loop_initial_state(setup, case)
    t_out = np.linspace(0.0, setup.scenario.horizon, sim["samples"])
    run = backend.compiled.simulate(backend.p, z0, t_out, method=sim["method"],
                                    rtol=sim["rtol"], atol=sim["atol"],
                                    max_steps=sim.get("max_steps") or 0, outputs=False)  # fmt: skip
    if run.status in ("singular_parameters", "bad_options"):
        raise ModelgenError(f"{backend.compiled.module}: the driver refused the run "
                            f"({run.status})")  # fmt: skip
    status = _DRIVER_STATUS.get(run.status, run.status)
    stats = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in run.stats.items())
    traj = Trajectory(run.t, run.z, status, method=f"{sim['method']} (generated driver)",
                      nfev=run.stats["rhs_evals"], message=stats)  # fmt: skip
    if status != "ok":
        mon = loop_monitor(case, backend)
        traj.t_event = run.t_end
        traj.event = mon.detail(run.t_end, run.z[-1]) if mon is not None else {}
        if run.status != "ok" and run.what:
            traj.message = f"{run.status} ({run.what}) at t = {run.t_end:.6g} s; {stats}"
    return traj


def cvodes_trajectory(backend: ReferenceLoop, z0: np.ndarray, t_out: np.ndarray,
                      rtol: float, atol: float) -> Trajectory:  # fmt: skip
    """The symbolic loop integrated by CasADi's CVODES (BDF, its own step control and Newton
    solver on the SX graph: no code of modelgen's) at the sample times ``t_out``; a failure
    is status ``integration_failed`` with CVODES's message (the samples before it are lost:
    :func:`cvodes_reference` starts later instead)."""
    import casadi as ca

    f = backend._rhs_fn
    t = ca.SX.sym("t")
    z = ca.SX.sym("z", backend.loop.layout.n_z)
    ode = {"t": t, "x": z, "ode": f(*backend._args(t, z))}
    grid = [float(v) for v in t_out[1:]]
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 10**8}
    integ = ca.integrator("cvodes_loop", "cvodes", ode, float(t_out[0]), grid, opts)
    try:
        res = integ(x0=np.asarray(z0, dtype=float))
    except RuntimeError as err:
        why = str(err).strip().splitlines()[-1]
        return Trajectory(np.asarray(t_out)[:1], np.asarray(z0, dtype=float)[None, :],
                          "integration_failed", method="CVODES (CasADi)", message=why)
    zs = np.vstack([np.asarray(z0, dtype=float)[None, :], np.array(res["xf"]).T])
    fin = np.all(np.isfinite(zs), axis=1)
    last = len(zs) if fin.all() else int(np.argmin(fin))
    status = "ok" if fin.all() else "integration_failed"
    return Trajectory(np.asarray(t_out)[:last], zs[:last], status, method="CVODES (CasADi)")


#: The samples of a generated run a CVODES reference may start from, in order: where its
#: Jacobian is not finite at the start (a super-twisting differentiator started on its
#: measurement: d/de sqrt|e| at e = 0), it starts from the run's state a little later.
CVODES_STARTS = (0, 1, 2, 5, 10, 20, 50)


def cvodes_reference(backend: ReferenceLoop, run: Trajectory, rtol: float, atol: float
                     ) -> tuple[Trajectory, int]:  # fmt: skip
    """CVODES on the symbolic loop over the samples of the generated ``run``, from the first
    of :data:`CVODES_STARTS` at which it integrates to the end: the trajectory and that
    sample's index (0: from the run's initial state)."""
    ref = None
    for k in CVODES_STARTS:
        if k >= len(run.t) - 1:
            break
        ref = cvodes_trajectory(backend, run.z[k], run.t[k:], rtol, atol)
        if ref.status == "ok":
            return ref, k
    return ref, 0
