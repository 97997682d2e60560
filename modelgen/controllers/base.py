"""The Controller protocol: what a controller declares, so codegen and verify assume no names.

A controller is a class with a scenario *case kind* (``kind``), the schema of its design inputs
(``fields``) and, per instance:

* its **signals**, what it reads every sample, each with a :class:`Role` (the plant state, the
  reference, its derivatives...), so a closed loop knows what to feed it without knowing the
  argument names;
* its **run-time parameters** (design numbers such as gains or constants, kept out of the
  generated code so that a re-design needs no regeneration), with their values from the design;
* its **internal state** as named :class:`StateBlock` s, each with a layout (vector, row-major
  matrix, packed symmetric), an initial value and a derivative expression;
* its **output law** and any extra functions it wants generated (weights, gains...);
* its **fault policy** (:meth:`Controller.fault_policy`): what its generated step does with a
  bad measurement (:mod:`modelgen.controllers.faults`);
* optionally its **sampled-data law** (:meth:`Controller.sampled_law`): the step a firmware
  runs every loop sample through instruments and actuators (:mod:`modelgen.controllers.sampled`).

From these, :meth:`Controller.functions` forms the generated functions: the output law
(:data:`CONTROL_FUNCTION`), one right-hand side per state block (:func:`derivative_function`)
and the extras. Code generation builds ``*_state_t``, ``*_params_t``, ``*_init`` and ``*_step``
from the same declarations; the verifier builds closed loops and reads the checks a controller
judges its own runs by (:meth:`Controller.checks`).

The layer below code generation describes functions as plain data (:class:`ArgSpec`,
:class:`FunctionSpec`); ``modelgen.codegen.controllers`` turns them into the codegen IR.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np
import sympy as sp

from modelgen.controllers.faults import FaultPolicy, policy_for
from modelgen.controllers.schema import Field
from modelgen.errors import ModelgenError

__all__ = [
    "LAYOUTS",
    "CONTROL_FUNCTION",
    "GAIN_ROLE",
    "DOMAIN_ROLE",
    "MONITOR_ROLE",
    "MEASURED_ROLES",
    "ArgSpec",
    "FunctionSpec",
    "Role",
    "Signal",
    "StateBlock",
    "CaseCheck",
    "CaseRun",
    "DesignContext",
    "LMIStep",
    "Controller",
    "derivative_function",
    "initial_value_field",
    "signal_vector",
    "packed_values",
]

#: The layouts of an argument: n x 1, row-major r x c, packed upper triangle (row by row).
LAYOUTS = ("vector", "matrix", "symmetric")

#: The generated function that computes the controller's output.
CONTROL_FUNCTION = "control"

#: The role of an extra function whose output is a gain matrix (its norm is a run metric).
GAIN_ROLE = "gain"

#: The role of an extra function whose outputs are margins that must stay positive: where the
#: controller's definitions exist (e.g. the fixed point of an implicit gain). A simulation stops
#: when one crosses zero and reports it as a finding (status ``left_domain``).
DOMAIN_ROLE = "domain"
#: The role of an extra function whose outputs the verifier records along a run (peak and final
#: absolute value of each entry, in the run's metrics under ``monitor``).
MONITOR_ROLE = "monitor"


def derivative_function(block: str) -> str:
    """The name of the generated right-hand side of state block ``block``."""
    return f"rhs_{block}"


def initial_value_field(block: str) -> str:
    """The field of ``*_params_t`` (and key of the numpy ``params``) holding the initial value
    of state block ``block``."""
    return f"{block}0"


@dataclass(frozen=True)
class ArgSpec:
    """One argument: a matrix of symbols (inputs) or expressions (outputs) with a layout
    (one of :data:`LAYOUTS`)."""

    name: str
    matrix: sp.ImmutableMatrix
    layout: str
    doc: str = ""

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ModelgenError(
                f"argument {self.name!r}: unknown layout {self.layout!r} "
                f"(known: {', '.join(LAYOUTS)})"
            )

    @property
    def size(self) -> int:
        """Stored entries (the packed triangle for a symmetric argument)."""
        n = self.matrix.rows
        return (
            n * (n + 1) // 2 if self.layout == "symmetric" else self.matrix.rows * self.matrix.cols
        )

    def stored(self, M: sp.MatrixBase | None = None) -> list:
        """The entries of ``M`` (default: this argument's matrix) in storage order."""
        M = self.matrix if M is None else M
        if self.layout == "symmetric":
            return [M[i, j] for i in range(M.rows) for j in range(i, M.cols)]
        return list(sp.Matrix(M))


@dataclass(frozen=True)
class FunctionSpec:
    """A function ``outputs = F(inputs)``; ``intermediates`` are ordered ``(symbol, expr)``
    definitions (e.g. the T-S weights alpha_i) that the outputs use by symbol. ``role`` tags an
    extra function the verifier evaluates along a run (``"gain"``: a gain matrix whose norm is
    a metric)."""

    name: str
    inputs: tuple[ArgSpec, ...]
    outputs: tuple[ArgSpec, ...]
    doc: str = ""
    intermediates: tuple[tuple[sp.Symbol, sp.Expr], ...] = field(default=())
    role: str = ""


class Role(StrEnum):
    """What a signal is, so that a closed loop can supply it."""

    PLANT_STATE = "plant_state"
    PLANT_OUTPUT = "plant_output"
    REFERENCE = "reference"
    REFERENCE_DOT = "reference_dot"
    REFERENCE_DDOT = "reference_ddot"
    #: the time t (a 1-vector), for open-loop inputs and time-varying laws; held over a step
    TIME = "time"
    REFERENCE_DDDOT = "reference_dddot"


#: The roles of the signals a fault policy validates as measurements (range and rate); the
#: other signals (the reference, the time) are checked to be finite only.
MEASURED_ROLES = (Role.PLANT_STATE, Role.PLANT_OUTPUT)


@dataclass(frozen=True)
class Signal:
    """An input read every sample: its argument and its :class:`Role`."""

    arg: ArgSpec
    role: Role


@dataclass(frozen=True)
class StateBlock:
    """One block of internal state: its symbols (``arg``), the derivative expression (same
    shape as the symbols) and whether the simulation monitors it for positive definiteness
    (a Riccati solution)."""

    arg: ArgSpec
    derivative: sp.ImmutableMatrix
    positive_definite: bool = False
    derivative_doc: str = ""

    def __post_init__(self) -> None:
        d = sp.ImmutableMatrix(self.derivative)
        object.__setattr__(self, "derivative", d)
        if d.shape != self.arg.matrix.shape:
            raise ModelgenError(
                f"state block {self.arg.name!r}: derivative has shape {d.shape}, "
                f"the block has shape {self.arg.matrix.shape}"
            )
        if self.arg.layout == "symmetric" and d != d.T:
            raise ModelgenError(
                f"state block {self.arg.name!r}: a symmetric block needs a symmetric derivative"
            )
        if self.positive_definite and self.arg.layout != "symmetric":
            raise ModelgenError(
                f"state block {self.arg.name!r}: only a symmetric block can be "
                "monitored for positive definiteness"
            )

    @property
    def name(self) -> str:
        """The block's name (its field in ``*_state_t``)."""
        return self.arg.name

    @property
    def size(self) -> int:
        """Stored entries."""
        return self.arg.size


@dataclass(frozen=True)
class CaseCheck:
    """A controller's verdict on one of its runs: a stable id suffix, pass/fail, prose."""

    id: str
    passed: bool
    detail: str
    title: str = ""


@dataclass
class CaseRun:
    """One simulated run of a case, as the verifier hands it to :meth:`Controller.checks`.

    ``metrics`` holds the tracking metrics (``final_error``, ``settling_time_s``, ...), the
    ``status`` (``ok``, ``finite_escape``, ``lost_positive_definiteness``,
    ``integration_failed``), ``t_event`` and, per monitored block B, ``min_eig_B`` /
    ``max_eig_B``; ``event`` the values at a stopping event; ``initial_error`` is
    ||x(0) - x_ref(0)||. ``samples`` holds the sampled run: ``t``, ``x`` (plant state), ``xr``
    (reference), ``u`` and each state block by name (storage layout), one row per sample.
    """

    metrics: dict[str, Any]
    event: dict[str, Any]
    initial_error: float
    samples: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class LMIStep:
    """A case's LMI gain design run on its own (``modelgen lmi pdc``): the result as JSON
    data, whether every LMI problem was feasible, and ``describe()``, the lines that tell it
    on a terminal (Rich markup; formed only when shown)."""

    data: dict[str, Any]
    feasible: bool
    describe: Callable[[], tuple[str, ...]]


class DesignContext:
    """What a case's design may read: the plant model (parameters resolved), the T-S model,
    the reference and initial state, the other cases' fields, and a shared cache.

    ``fuzzy`` is a callable giving the scenario's T-S model (None when the scenario names none);
    ``case_fields(name)`` gives another case's validated fields; ``reference_t`` is the
    reference as functions of t (a :class:`~modelgen.controllers.signals.TimeSignal`, None for
    a reference ODE).
    """

    def __init__(
        self,
        *,
        model: Any,
        parameter_values: Mapping[str, float] | None = None,
        fuzzy: Callable[[], Any] | None = None,
        source: str = "",
        reference_states: Sequence[sp.Symbol] | None = None,
        reference_rhs: Sequence[sp.Expr] | None = None,
        x0: np.ndarray | None = None,
        xr0: np.ndarray | None = None,
        case_fields: Callable[[str], dict[str, Any]] | None = None,
        progress: Callable[[str], None] | None = None,
        case_x0: Callable[[str], np.ndarray] | None = None,
        reference_t: Any = None,
    ) -> None:
        self.model = model
        self.parameter_values = dict(parameter_values or {})
        self._fuzzy = fuzzy
        self.source = source
        self.reference_states = tuple(reference_states) if reference_states else None
        self.reference_rhs = tuple(reference_rhs) if reference_rhs else None
        self.x0, self.xr0 = x0, xr0
        self.reference_t = reference_t
        self._case_fields = case_fields
        self._case_x0 = case_x0
        self.say = progress or (lambda _m: None)
        self._cache: dict[Any, Any] = {}

    @property
    def ts_model(self):
        """The scenario's T-S model; a ModelgenError when the scenario names none."""
        if self._fuzzy is None:
            raise ModelgenError(
                f"{self.source}: this case needs a T-S model: give [scenario] fuzzy_model"
            )
        return self.cached(("ts",), self._fuzzy)

    def case_fields(self, name: str) -> dict[str, Any]:
        """The validated fields of case ``name`` of the same scenario."""
        if self._case_fields is None:
            raise ModelgenError(f"{self.source}: no other cases to read {name!r} from")
        return self._case_fields(name)

    def case_x0(self, name: str) -> np.ndarray | None:
        """The plant initial state of case ``name`` (its own ``x0``, else the scenario's)."""
        if self._case_x0 is None:
            return self.x0
        return self._case_x0(name)

    def cached(self, key: Any, compute: Callable[[], Any]) -> Any:
        """``compute()`` once per key per scenario (designs shared between cases)."""
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]


def signal_vector(name: str, symbols: Sequence[sp.Symbol], role: Role, what: str) -> Signal:
    """A vector signal whose doc lists its entries: ``what: a, b, c``."""
    syms = list(symbols)
    return Signal(
        ArgSpec(
            name, sp.ImmutableMatrix(syms), "vector", f"{what}: " + ", ".join(s.name for s in syms)
        ),
        role,
    )


def _ramp(n: int, start: float, step: float) -> list[float]:
    return [start + step * k for k in range(n)]


#: Names the generated ``*_step`` uses itself: no argument may take them (nor the stage
#: arrays' ``k<n>_*`` and ``y_*``).
RESERVED_ARGUMENTS = frozenset({"state", "params", "dt", "i", "status"})
_STAGE_NAME = re.compile(r"(k\d+|y)_")


def packed_values(M: np.ndarray, layout: str) -> np.ndarray:
    """A numeric matrix in an argument's storage order (packed upper triangle if symmetric)."""
    M = np.asarray(M, dtype=float)
    if layout == "symmetric":
        n = M.shape[0]
        return np.array([M[i, j] for i in range(n) for j in range(i, n)])
    return M.reshape(-1)


class Controller(ABC):
    """A controller as a scenario case kind (see the module docstring).

    Subclasses set ``kind``, ``fields`` (the schema of their case table), ``structural``
    (the fields that change the generated code: recorded in the manifest so a generated
    module can be re-derived without a design), implement :meth:`from_case` and the declared
    structure, and may add :meth:`extra_functions`, :meth:`checks` and :meth:`report`.
    """

    kind: ClassVar[str]
    fields: ClassVar[Mapping[str, Field]] = {}
    structural: ClassVar[tuple[str, ...]] = ()
    needs_fuzzy_model: ClassVar[bool] = False

    name: str
    description: str = ""

    @classmethod
    @abstractmethod
    def from_case(
        cls, name: str, fields: dict[str, Any], context: DesignContext, design: bool = True
    ) -> Controller:
        """The controller of one case. With ``design=False`` only the structure is needed (no
        design numbers are computed; :meth:`parameter_values` may then raise)."""

    # -- declared structure -----------------------------------------------------------------
    @property
    @abstractmethod
    def signals(self) -> tuple[Signal, ...]:
        """What the controller reads every sample, in argument order."""

    @property
    def parameters(self) -> tuple[ArgSpec, ...]:
        """Run-time design inputs (constant over a run), in argument order."""
        return ()

    @property
    def state_blocks(self) -> tuple[StateBlock, ...]:
        """The internal state, in ``*_state_t`` order."""
        return ()

    @property
    @abstractmethod
    def output(self) -> ArgSpec:
        """The output law: the control input as an expression of signals, state, parameters."""

    @property
    def intermediates(self) -> tuple[tuple[sp.Symbol, sp.Expr], ...]:
        """Ordered ``(symbol, expr)`` definitions shared by the generated functions."""
        return ()

    @property
    def output_doc(self) -> str:
        """The docstring of the generated output law."""
        return f"The control law of {self.name}."

    def extra_functions(self) -> tuple[FunctionSpec, ...]:
        """More functions to generate (weights, gains, ...)."""
        return ()

    # -- numbers from the design ------------------------------------------------------------
    def parameter_values(self) -> dict[str, np.ndarray]:
        """The run-time parameters' values in storage order, by argument name."""
        return {}

    def initial_state(self) -> dict[str, np.ndarray]:
        """Each state block's initial value in storage order, by block name."""
        return {}

    def structure(self) -> dict[str, Any]:
        """What determines the generated code besides the model and T-S model (JSON-ready)."""
        return {}

    def example_inputs(self) -> dict[str, list[float]]:
        """Illustrative values of every argument for the generated example ``main.c`` (not a
        design): signals by role, the identity for a symmetric block, a ramp otherwise.
        Kinds override entries with values that make sense for them."""
        ramps = {
            Role.PLANT_STATE: (0.1, 0.05),
            Role.PLANT_OUTPUT: (0.1, 0.05),
            Role.REFERENCE: (0.0, 0.0),
            Role.REFERENCE_DOT: (2.0, -1.0),
            Role.REFERENCE_DDOT: (0.0, 0.0),
            Role.TIME: (0.5, 0.0),
            Role.REFERENCE_DDDOT: (0.0, 0.0),
        }
        out = {s.arg.name: _ramp(s.arg.size, *ramps[s.role]) for s in self.signals}
        for b in self.state_blocks:
            n = b.arg.matrix.rows
            out[b.name] = (
                [1.0 if i == j else 0.0 for i in range(n) for j in range(i, n)]
                if b.arg.layout == "symmetric"
                else [0.0] * b.size
            )
        out.update({a.name: _ramp(a.size, 0.5, 0.25) for a in self.parameters})
        return out

    # -- verification hooks ------------------------------------------------------------------
    def checks(self, run: CaseRun) -> list[CaseCheck]:
        """Kind-specific verdicts on a simulated run (default: the run finished)."""
        ok = run.metrics["status"] == "ok"
        return [
            CaseCheck(
                "simulated",
                ok,
                f"status {run.metrics['status']}; final ||Delta|| = "
                f"{run.metrics['final_error']:.4g}, IAE {run.metrics['iae']:.4g}",
                "simulated over the horizon",
            )
        ]

    def report(self) -> dict[str, Any]:
        """Kind-specific design facts for the JSON report."""
        return {}

    #: False for a case that does not track the reference (an observer run open loop): its
    #: runs get no tracking metrics and no settling claims.
    tracks_reference: ClassVar[bool] = True

    #: The metrics of :meth:`run_metrics` (a key, or the key of a table of them, one per
    #: channel) that are None when they never came within the horizon, such as a convergence
    #: time: a claim reads them as infinite, not as missing.
    never_metrics: ClassVar[tuple[str, ...]] = ()

    @property
    def step_point_scale(self) -> float:
        """The scale of the random positive definite blocks the step check starts from (their
        eigenvalues lie in [n, 2 n] times it): a controller defined only for small blocks
        (a domain function) lowers it."""
        return 1.0

    def run_metrics(self, run: CaseRun) -> dict[str, Any]:
        """Kind-specific metrics of a simulated run (merged into ``run.metrics`` before
        :meth:`checks`), e.g. an observer's estimation error."""
        return {}

    def scenario_entries(self, run: CaseRun | None) -> dict[str, Any]:
        """Entries this case adds at the top level of its scenario's JSON section (a report
        contract such as ``observer`` or ``printed_gains``); ``run`` is None when the case
        was not simulated. Two cases may not add the same key."""
        return {}

    def figures(self, sig: dict[str, Any]) -> list[dict[str, Any]]:
        """The kind's own report figures of one run, as data the verifier's report draws: a
        list of ``{file, title, xlabel?, panels: [{ylabel, series: [(label, x, y, style)]}]}``.
        ``sig``: the run's samples (``t``, ``x``, ``xr``, ``u``, ``blocks``, ``monitor``).
        Default: none (the report's generic plots only); a case that draws its own gets no
        generic STA plot."""
        return []

    def not_runnable(self) -> str | None:
        """Why this case cannot be simulated (e.g. its LMIs are infeasible), or None."""
        return None

    #: Whether the kind designs gains from LMIs, a step ``modelgen lmi pdc`` runs on its own
    #: (:meth:`lmi_step`).
    lmi_design: ClassVar[bool] = False

    @classmethod
    def lmi_step(
        cls,
        scenario: Any,
        spec: Any,
        title: str,
        *,
        decay_rate: float | None = None,
        relaxation: str | None = None,
        gain_bound: float | None = None,
    ) -> LMIStep | None:
        """The LMI gain design of case ``spec`` of ``scenario`` run on its own, with the
        command line's overrides (None: the case's own values); ``title`` is the scenario as
        the command line named it. None when this case's gains are not designed from LMIs
        (default: no kind's are)."""
        return None

    def design_checks(self) -> list[CaseCheck]:
        """Verdicts on the design itself (e.g. an LMI certificate), before any simulation."""
        return []

    # -- the fault policy ---------------------------------------------------------------------
    def fault_policy(self, table: Any = None) -> FaultPolicy:
        """The fault policy of this controller's generated step (:mod:`modelgen.controllers.
        faults`): its plant-state and plant-output signals are the measurements, each entry
        named by its symbol, with the numbers of ``table`` (a scenario's ``[faults]``, a
        :class:`~modelgen.controllers.faults.FaultsTable`; None: the default policy). A kind
        may override it (e.g. to measure fewer entries)."""
        measured = [(s.arg.name, [getattr(e, "name", str(e)) for e in s.arg.stored()])
                    for s in self.signals if s.role in MEASURED_ROLES]  # fmt: skip
        return policy_for(measured, self.output.size, table, f"controller {self.name}")

    # -- a sampled-data law (optional) --------------------------------------------------------
    def sampled_law(self, rig: Any) -> Any:
        """The kind's law as stepped once per loop sample on an experiment rig (a
        :class:`~modelgen.controllers.sampled.Rig`): a :class:`~modelgen.controllers.sampled.
        SampledDataLaw` with its firmware, its numpy reference and its actuator chain; None
        (the default) for a kind that has only the continuous law."""
        return None

    # -- the generated functions (final) ------------------------------------------------------
    def arguments(self) -> tuple[ArgSpec, ...]:
        """Every input of the generated functions: signals, state blocks, parameters."""
        return (
            *(s.arg for s in self.signals),
            *(b.arg for b in self.state_blocks),
            *self.parameters,
        )

    def functions(self) -> tuple[FunctionSpec, ...]:
        """The output law, one right-hand side per state block, and the extra functions."""
        ins = self.arguments()
        names = [a.name for a in ins]
        if len(set(names)) != len(names):
            raise ModelgenError(f"controller {self.name}: argument names repeat: {names}")
        bad = [
            nm
            for nm in names
            if nm in RESERVED_ARGUMENTS or not nm.isidentifier() or _STAGE_NAME.match(nm)
        ]
        if bad:
            raise ModelgenError(
                f"controller {self.name}: argument name {bad[0]!r} is reserved "
                f"or not an identifier (reserved: "
                f"{', '.join(sorted(RESERVED_ARGUMENTS))}, k<n>_*, y_*)"
            )
        initial = {initial_value_field(b.name) for b in self.state_blocks}
        clash = sorted(initial & {a.name for a in self.parameters})
        if clash:
            raise ModelgenError(
                f"controller {self.name}: parameter {clash[0]!r} takes the name of a state "
                "block's initial value"
            )
        inter = self.intermediates
        fns = [FunctionSpec(CONTROL_FUNCTION, ins, (self.output,), self.output_doc, inter)]
        for b in self.state_blocks:
            fns.append(
                FunctionSpec(
                    derivative_function(b.name),
                    ins,
                    (
                        ArgSpec(
                            f"d{b.name}",
                            b.derivative,
                            b.arg.layout,
                            f"d{b.name}/dt, same layout as {b.name}",
                        ),
                    ),
                    b.derivative_doc or f"Right-hand side of the internal state {b.name}.",
                    inter,
                )
            )
        out = (*fns, *self.extra_functions())
        # a function name becomes a C identifier and is printed inside the example main.c's
        # string literals: it must be an identifier, and each one once
        names = [f.name for f in out]
        bad = [nm for nm in names if not nm.isidentifier() or names.count(nm) > 1]
        if bad:
            raise ModelgenError(
                f"controller {self.name}: function name {bad[0]!r} is not an identifier or repeats"
            )
        return out
