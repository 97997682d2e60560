"""The closed loop of a scenario case as SymbolicFunctions: plant, controller, reference, d(t).

This is the one place where a closed loop is wired. Everything is connected by *role*
(:class:`~modelgen.controllers.base.Role`), from the Controller protocol alone (its signals,
state blocks, run-time parameters, output law and role-tagged extra functions), never by a
kind's argument names. The loop is a function of three flat inputs:

* ``t``: the time (a 1-vector);
* ``z``: the loop state, ``[x, x_ref (a reference ODE only), block_1, block_2, ...]``: the
  plant state, the reference model's state, the controller's state blocks in declaration
  order, each in its storage layout;
* ``p``: the loop parameters, ``[plant parameters, controller parameters..., knobs]``: the
  plant model's parameters (in the model's order), every run-time parameter argument of the
  controller (storage order), and, for a scenario with a disturbance, the campaign knobs
  ``d_amplitude`` and ``d_phase`` (d(t) = amplitude * d_scenario(t + phase); 1 and 0 are the
  scenario's own disturbance), and, on request (``disturbance_inputs``), one entry per model
  disturbance added to d(t): a disturbance from outside the loop (an FMU's input), held as a
  parameter wherever the caller holds it. The plant's and the controller's parameters are
  separate entries even where the controller copies the model's, so a campaign can vary the
  plant alone.

:func:`closed_loop_functions` returns :class:`LoopFunctions`:

* ``rhs`` (``loop_rhs(t, z, p) -> zdot``): the continuous loop, u = the output law;
* ``outputs`` (``loop_outputs(t, z, p) -> u, y, xr, <extras>``): the control input, the plant
  output (when the model has one), the reference value and every ``gain``, ``domain`` and
  ``monitor`` function of the controller (the run metrics, events and report read them);
* ``plant_rhs`` (``loop_plant_rhs(t, z, u, p) -> [xdot, xrdot]``) and ``controller_rhs``
  (``loop_controller_rhs(t, z, p) -> block derivatives``): the two halves, for the
  sampled-data loop, where the controller's step holds its signals over a sample;
* ``jac`` (``loop_jac(t, z, p) -> d zdot / d z``, dense row-major), on request, for implicit
  integrators;
* ``signals`` (``loop_signals(t, z, p) -> one output per role``), on request: the values of
  the given signal roles (the reference and its derivatives, the plant output...), for a
  sampled-data law whose step reads them at each sample (:mod:`~modelgen.codegen.loop.
  experiment`).

The signals a controller reads are intermediates of the loop (``_mgloop_*``): the plant
output h(x), the reference and its derivatives (s(x_ref) and J_s s for a reference ODE, the
exact time derivatives for functions of t); u and d(t) likewise, so the plant's rhs and the
controller's expressions stay as compact as they are alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import sympy as sp

from modelgen.codegen.derivatives import chain_jacobian
from modelgen.codegen.function import (
    INTERMEDIATE_PREFIX,
    Argument,
    Layout,
    Output,
    SymbolicFunction,
)
from modelgen.codegen.names import LOOP_OUTPUTS, LOOP_RHS
from modelgen.controllers.base import (
    DOMAIN_ROLE,
    GAIN_ROLE,
    MONITOR_ROLE,
    ArgSpec,
    Controller,
    Role,
)
from modelgen.controllers.signals import TIME
from modelgen.errors import ModelgenError

__all__ = [
    "LOOP_RHS",
    "LOOP_OUTPUTS",
    "LOOP_PLANT_RHS",
    "LOOP_CONTROLLER_RHS",
    "LOOP_JAC",
    "LOOP_SIGNALS",
    "EXTRA_ROLES",
    "LoopBlock",
    "LoopLayout",
    "LoopFunctions",
    "closed_loop_functions",
]

LOOP_PLANT_RHS = "loop_plant_rhs"
LOOP_CONTROLLER_RHS = "loop_controller_rhs"
LOOP_JAC = "loop_jac"
LOOP_SIGNALS = "loop_signals"

#: The roles of the controller's extra functions that the loop's outputs carry.
EXTRA_ROLES = (GAIN_ROLE, DOMAIN_ROLE, MONITOR_ROLE)
#: Output names the loop uses itself (an extra function may not take them).
_RESERVED_OUTPUTS = ("u", "y", "xr")
#: The disturbance knobs of a campaign, in ``p`` after the controller's parameters.
KNOBS = ("d_amplitude", "d_phase")
_PREFIX = f"{INTERMEDIATE_PREFIX}loop"


@dataclass(frozen=True)
class LoopBlock:
    """A controller state block inside ``z``: ``z[offset : offset + size]``, its layout and
    matrix rows (the n of a packed symmetric block), and whether the loop monitors it for
    positive definiteness."""

    name: str
    offset: int
    size: int
    layout: str
    rows: int
    positive_definite: bool


@dataclass(frozen=True)
class LoopLayout:
    """Where everything sits in ``z``, ``p`` and the outputs of the loop functions.

    ``parameters`` lists ``(name, offset, size)`` of the controller's run-time parameter
    arguments inside ``p`` (after the ``n_plant_parameters`` plant entries); ``knobs`` the
    offset of the disturbance knobs (None without a disturbance); ``extras`` the ``(function,
    role, size)`` of the outputs after ``u``, ``y`` and ``xr``; ``disturbance_inputs`` the
    offset of the external disturbance's entries in ``p`` (one per model disturbance, the
    last entries; None unless requested)."""

    n_states: int
    n_reference: int
    blocks: tuple[LoopBlock, ...]
    n_plant_parameters: int
    parameters: tuple[tuple[str, int, int], ...]
    knobs: int | None
    n_inputs: int
    n_outputs: int
    n_xr: int
    extras: tuple[tuple[str, str, int], ...]
    z_names: tuple[str, ...]
    p_names: tuple[str, ...]
    disturbance_inputs: int | None = None

    @property
    def n_z(self) -> int:
        """Entries of the loop state."""
        return len(self.z_names)

    @property
    def n_p(self) -> int:
        """Entries of the loop parameter vector."""
        return len(self.p_names)

    def block(self, name: str) -> LoopBlock:
        """The state block called ``name``."""
        return next(b for b in self.blocks if b.name == name)

    def extra(self, role: str) -> tuple[str, ...]:
        """The extra outputs of one role, in order."""
        return tuple(name for name, r, _ in self.extras if r == role)


@dataclass(frozen=True)
class LoopFunctions:
    """The loop's SymbolicFunctions (see the module docstring) and its :class:`LoopLayout`."""

    rhs: SymbolicFunction
    outputs: SymbolicFunction
    plant_rhs: SymbolicFunction
    controller_rhs: SymbolicFunction | None
    jac: SymbolicFunction | None
    layout: LoopLayout
    signals: SymbolicFunction | None = None

    @property
    def functions(self) -> tuple[SymbolicFunction, ...]:
        """Every function of the loop, in module order."""
        fns = (self.rhs, self.outputs, self.plant_rhs, self.controller_rhs, self.jac,
               self.signals)  # fmt: skip
        return tuple(f for f in fns if f is not None)


def _entry(vector: str, k: int) -> sp.Symbol:
    """Entry ``k`` of a loop input: every plant and controller symbol is replaced by these, so
    no other symbol can share their names (identifiers, so that lambdify need not rename)."""
    return sp.Symbol(f"{vector}_{k}", real=True)


def _stored(arg: ArgSpec, M: sp.MatrixBase | None = None) -> list:
    return list(arg.stored(M))


class _Wiring:
    """The loop's symbols and the intermediates that feed the controller its signals.

    Two substitutions are kept apart: the plant's (model states and parameters to ``z`` and
    ``p``) and the controller's (its signals, blocks and parameters), because a controller may
    hold its own copy of the model's parameters under the same symbols."""

    def __init__(self, scenario, controller: Controller, disturbance_inputs: bool = False) -> None:
        self.scenario, self.ctrl = scenario, controller
        self.external = disturbance_inputs
        self.model = scenario.model()
        self.ode = scenario.reference_t is None
        # a controller may build its declarations anew on each access: take them once
        self.signals = tuple(controller.signals)
        self.state_blocks = tuple(controller.state_blocks)
        self.ctrl_parameters = tuple(controller.parameters)
        self.ctrl_intermediates = tuple(controller.intermediates)
        self.intermediates: list[tuple[sp.Symbol, sp.Expr]] = []
        self.plant_subs: dict[sp.Symbol, sp.Expr] = {}
        self.ctrl_subs: dict[sp.Symbol, sp.Expr] = {}
        self._counter = 0
        self._roles: dict[Role, list[sp.Expr]] = {}
        self._z_layout()
        self._p_layout()

    # -- the inputs ---------------------------------------------------------------------------
    def _z_layout(self) -> None:
        m = self.model
        names = [s.name for s in m.states]
        self.x = [_entry("z", k) for k in range(m.n_states)]
        self.plant_subs.update(zip(m.states, self.x, strict=True))
        self.xr: list[sp.Symbol] = []
        if self.ode:
            start = len(self.x)
            states = self.scenario.reference_states
            self.xr = [_entry("z", start + k) for k in range(len(states))]
            names += [s.name for s in states]
        self.blocks: list[LoopBlock] = []
        block_syms: list[sp.Symbol] = []
        offset = len(self.x) + len(self.xr)
        for b in self.state_blocks:
            own = _stored(b.arg)
            syms = [_entry("z", offset + k) for k in range(len(own))]
            self.ctrl_subs.update(zip(own, syms, strict=True))
            block_syms += syms
            rows = b.arg.matrix.rows
            self.blocks.append(
                LoopBlock(b.name, offset, len(own), b.arg.layout, rows, b.positive_definite)
            )
            names += [f"{b.name}[{k}]" for k in range(len(own))]
            offset += len(own)
        self.z = [*self.x, *self.xr, *block_syms]
        self.z_names = tuple(names)

    def _p_layout(self) -> None:
        m = self.model
        self.p: list[sp.Symbol] = []
        names: list[str] = []

        def take(own: Sequence[sp.Symbol], label: Sequence[str], subs: dict) -> int:
            start = len(self.p)
            fresh = [_entry("p", start + k) for k in range(len(own))]
            subs.update(zip(own, fresh, strict=True))
            self.p += fresh
            names.extend(label)
            return start

        take(m.parameters, [s.name for s in m.parameters], self.plant_subs)
        self.parameters = []
        for a in self.ctrl_parameters:
            own = _stored(a)
            start = take(own, [f"{a.name}[{k}]" for k in range(len(own))], self.ctrl_subs)
            self.parameters.append((a.name, start, len(own)))
        dist = self.scenario.disturbance
        self.knobs = None
        if dist is not None and len(dist) and any(e != 0 for e in dist.exprs):
            self.knobs = len(self.p)
            self.amplitude, self.phase = (_entry("p", self.knobs + k)
                                          for k in range(2))  # fmt: skip
            self.p += [self.amplitude, self.phase]
            names += list(KNOBS)
        self.d_inputs = None
        if self.external and m.n_disturbances:
            self.d_inputs = len(self.p)
            self.d_in = [_entry("p", self.d_inputs + k) for k in range(m.n_disturbances)]
            self.p += self.d_in
            names += [s.name for s in m.disturbances]
        self.p_names = tuple(names)

    # -- the signals --------------------------------------------------------------------------
    def define(self, tag: str, expr: sp.Expr, force: bool = False) -> sp.Expr:
        """``expr`` as a loop intermediate (an atom stays as it is unless ``force``)."""
        if expr.is_Atom and not force:
            return expr
        sym = sp.Symbol(f"{_PREFIX}_{tag}{self._counter}", real=True)
        self._counter += 1
        self.intermediates.append((sym, expr))
        return sym

    def plant(self, exprs) -> list[sp.Expr]:
        """Plant expressions (in x, p and, where given, u and d) in the loop's symbols."""
        return [sp.sympify(e).xreplace(self.plant_subs) for e in exprs]

    def disturbance(self) -> list[sp.Expr]:
        """d(t) for the plant: ``amplitude * d(t + phase)``, or zeros; plus the external
        disturbance's entries of ``p`` when requested."""
        m = self.model
        if self.knobs is None:
            return list(self.d_in) if self.d_inputs is not None else [sp.S.Zero] * m.n_disturbances
        exprs = [sp.sympify(e) for e in self.scenario.disturbance.exprs]
        if len(exprs) != m.n_disturbances:
            raise ModelgenError(
                f"{self.scenario.path.name}: the disturbance has {len(exprs)} entries, the "
                f"model {m.n_disturbances}"
            )
        shifted = {TIME: TIME + self.phase}
        d = [self.amplitude * e.xreplace(shifted) for e in exprs]
        if self.d_inputs is not None:
            d = [e + w for e, w in zip(d, self.d_in, strict=True)]
        return [self.define("d", e) for e in d]

    def reference(self, order: int) -> list[sp.Expr]:
        """The reference's ``order``-th time derivative in the loop's symbols."""
        if not self.ode:
            return [self.define("r", sp.sympify(e))
                    for e in self.scenario.reference_t.derivative(order)]  # fmt: skip
        if order == 0:
            return list(self.xr)
        states = list(self.scenario.reference_states)
        s = sp.Matrix(list(self.scenario.reference_rhs))
        if order == 1:
            vals = list(s)
        elif order == 2:
            vals = list(s.jacobian(states) * s)
        else:
            raise ModelgenError(
                f"{self.scenario.path.name}: a reference ODE gives derivatives up to the "
                "second: a controller reading the third needs [reference] x(t)"
            )
        to_z = dict(zip(states, self.xr, strict=True))
        return [self.define("r", v.xreplace(to_z)) for v in vals]

    def role_values(self, role: Role) -> list[sp.Expr]:
        """The value of a signal of ``role``, entry by entry (defined once per loop)."""
        if role not in self._roles:
            self._roles[role] = self._role_values(role)
        return self._roles[role]

    def _role_values(self, role: Role) -> list[sp.Expr]:
        if role is Role.PLANT_STATE:
            return list(self.x)
        if role is Role.TIME:
            return [TIME]
        if role is Role.PLANT_OUTPUT:
            # h does not depend on u or d (the loop has no algebraic part)
            zeros = {s: 0 for s in (*self.model.inputs, *self.model.disturbances)}
            return [self.define("y", e) for e in self.plant(list(self.model.h.xreplace(zeros)))]
        order = {Role.REFERENCE: 0, Role.REFERENCE_DOT: 1, Role.REFERENCE_DDOT: 2,
                 Role.REFERENCE_DDDOT: 3}[role]  # fmt: skip
        return self.reference(order)

    def feed_signals(self) -> None:
        """Map every signal symbol of the controller to the value of its role."""
        for sig in self.signals:
            values, own = self.role_values(sig.role), _stored(sig.arg)
            if len(values) != len(own):
                raise ModelgenError(
                    f"controller {self.ctrl.name}: signal {sig.arg.name!r} ({sig.role}) has "
                    f"{len(own)} entries, the loop gives {len(values)}"
                )
            self.ctrl_subs.update(zip(own, values, strict=True))

    def controller(self, e: sp.Expr) -> sp.Expr:
        """A controller expression in the loop's symbols."""
        return sp.sympify(e).xreplace(self.ctrl_subs)

    def controller_intermediates(self, defs, tag: str) -> None:
        """Controller definitions, renamed into the loop's reserved names."""
        for s, e in defs:
            sym = sp.Symbol(f"{_PREFIX}_{tag}_{s.name}", real=True)
            self.intermediates.append((sym, self.controller(e)))
            self.ctrl_subs[s] = sym

    def control(self) -> list[sp.Symbol]:
        """u as loop intermediates (the output law; always symbols, so that the plant's
        half can hold them as inputs)."""
        return [self.define("u", self.controller(e), force=True)
                for e in _stored(self.ctrl.output)]  # fmt: skip


def _argument(name: str, symbols: Sequence[sp.Symbol], doc: str) -> Argument:
    return Argument.vector(name, list(symbols), doc)


def _extras(w: _Wiring) -> list[tuple[str, str, list[sp.Expr]]]:
    """The role-tagged extra functions as ``(name, role, outputs)``; their own definitions
    (beyond the controller's shared ones) become loop intermediates."""
    out = []
    shared = {s for s, _ in w.ctrl_intermediates}
    for f in w.ctrl.extra_functions():
        if f.role not in EXTRA_ROLES:
            continue
        if f.name in _RESERVED_OUTPUTS:
            raise ModelgenError(f"controller {w.ctrl.name}: extra function {f.name!r} takes a "
                                "name the loop's outputs use")  # fmt: skip
        w.controller_intermediates([(s, e) for s, e in f.intermediates if s not in shared],
                                   f"x_{f.name}")  # fmt: skip
        out.append((f.name, f.role, [w.controller(e) for o in f.outputs for e in _stored(o)]))
    return out


def closed_loop_functions(
    scenario,
    controller: Controller,
    *,
    jacobian: bool = False,
    signals: Sequence[Role] = (),
    disturbance_inputs: bool = False,
) -> LoopFunctions:
    """The closed loop of ``controller`` (a case of ``scenario``) as SymbolicFunctions (see the
    module docstring). ``jacobian`` adds ``loop_jac``, ``signals`` (roles) ``loop_signals``,
    ``disturbance_inputs`` an external disturbance as the last entries of ``p``. Raises
    ModelgenError, naming the controller, when a signal's role cannot be fed or sizes
    disagree."""
    w = _Wiring(scenario, controller, disturbance_inputs)
    m = w.model
    w.feed_signals()
    w.controller_intermediates(w.ctrl_intermediates, "c")
    u = w.control()
    d = w.disturbance()
    to_plant = {**dict(zip(m.inputs, u, strict=True)), **dict(zip(m.disturbances, d, strict=True))}
    xdot = w.plant([e.xreplace(to_plant) for e in m.rhs])
    xrdot = []
    if w.ode:
        to_z = dict(zip(scenario.reference_states, w.xr, strict=True))
        xrdot = [sp.sympify(e).xreplace(to_z) for e in scenario.reference_rhs]
    blocks = [w.controller(e) for b in w.state_blocks for e in _stored(b.arg, b.derivative)]
    base = tuple(w.intermediates)  # what the loop's right-hand side reads
    t_arg = _argument("t", [TIME], "time")
    z_arg = _argument("z", w.z, "loop state: " + ", ".join(w.z_names))
    p_arg = _argument("p", w.p, "loop parameters: " + ", ".join(w.p_names)) if w.p else None
    inputs = (t_arg, z_arg, p_arg) if p_arg is not None else (t_arg, z_arg)
    name = controller.name
    zdot = Output("zdot", sp.ImmutableMatrix([*xdot, *xrdot, *blocks]), doc="dz/dt")
    rhs = SymbolicFunction(LOOP_RHS, inputs, (zdot,), f"The closed loop of {name}: dz/dt.", base)
    outputs, extras, n_xr = _outputs(w, inputs, u)
    plant_rhs = _plant_rhs(w, inputs, xdot, xrdot, u, d)
    ctrl_rhs = None
    if blocks:
        ctrl_rhs = SymbolicFunction(
            LOOP_CONTROLLER_RHS, inputs,
            (Output("cdot", sp.ImmutableMatrix(blocks), doc="controller block derivatives"),),
            f"The controller state blocks' derivatives of {name}.", base,
        )  # fmt: skip
    jac = _jacobian(rhs, w) if jacobian else None
    sig = _signals(w, inputs, signals) if signals else None
    layout = LoopLayout(
        n_states=m.n_states, n_reference=len(w.xr), blocks=tuple(w.blocks),
        n_plant_parameters=len(m.parameters), parameters=tuple(w.parameters), knobs=w.knobs,
        n_inputs=m.n_inputs, n_outputs=m.n_outputs, n_xr=n_xr, extras=extras,
        z_names=w.z_names, p_names=w.p_names, disturbance_inputs=w.d_inputs,
    )  # fmt: skip
    return LoopFunctions(rhs, outputs, plant_rhs, ctrl_rhs, jac, layout, sig)


def _signals(w: _Wiring, inputs, roles: Sequence[Role]) -> SymbolicFunction:
    """``loop_signals(t, z, p)``: one output per role (named by it), the value the loop feeds
    a signal of that role."""
    roles = tuple(Role(r) for r in roles)
    if len(set(roles)) != len(roles):
        raise ModelgenError(f"controller {w.ctrl.name}: loop_signals asks a role twice: "
                            f"{', '.join(roles)}")  # fmt: skip
    outs = tuple(Output(r.value, sp.ImmutableMatrix(w.role_values(r)), doc=f"the {r.value}")
                 for r in roles)  # fmt: skip
    return SymbolicFunction(LOOP_SIGNALS, inputs, outs, "The loop's signals by role, "
                            f"as the controller of {w.ctrl.name} reads them.",
                            tuple(w.intermediates))  # fmt: skip


def _outputs(w: _Wiring, inputs, u) -> tuple[SymbolicFunction, tuple, int]:
    """``loop_outputs``: u, y (when the model measures something), the reference value and
    the extras; with the layout's ``extras`` and the reference's size."""
    m = w.model
    outs = [Output("u", sp.ImmutableMatrix(u), doc="control input")]
    if m.n_outputs:
        outs.append(Output("y", sp.ImmutableMatrix(w.role_values(Role.PLANT_OUTPUT)),
                           doc="plant output"))  # fmt: skip
    xr = w.role_values(Role.REFERENCE)
    if xr:  # an open loop (:mod:`~modelgen.codegen.loop.open_loop`) has no reference
        outs.append(Output("xr", sp.ImmutableMatrix(xr), doc="reference"))
    extras = _extras(w)
    for fname, role, vals in extras:
        outs.append(Output(fname, sp.ImmutableMatrix(vals), doc=f"{role} function {fname}"))
    fn = SymbolicFunction(LOOP_OUTPUTS, inputs, tuple(outs),
                          f"The outputs of the closed loop of {w.ctrl.name}.",
                          tuple(w.intermediates))  # fmt: skip
    return fn, tuple((f, r, len(v)) for f, r, v in extras), len(xr)


def _plant_rhs(w: _Wiring, inputs, xdot, xrdot, u, d) -> SymbolicFunction:
    """``loop_plant_rhs(t, z, u, p)``: the plant (and reference model) with u an input."""
    m = w.model
    u_in = [_entry("u", j) for j in range(m.n_inputs)]
    held = dict(zip(u, u_in, strict=True))
    dist = [(s, e) for s, e in w.intermediates if s in set(d)]
    exprs = [e.xreplace(held) for e in xdot] + list(xrdot)
    args = (*inputs[:2], _argument("u", u_in, "control input, held"), *inputs[2:])
    out = Output("dz", sp.ImmutableMatrix(exprs), doc="d[x, x_ref]/dt")
    # only the disturbance's definitions: the plant reads nothing else of the loop's
    return SymbolicFunction(LOOP_PLANT_RHS, args, (out,), "The plant and reference model "
                            "with the control input held.", tuple(dist))  # fmt: skip


def _almost_everywhere(e: sp.Expr) -> sp.Expr:
    """A derivative's distributions as the functions they equal almost everywhere (the
    derivative of |x| or of a min/max: Heaviside(x) = (1 + sign(x)) / 2, DiracDelta = 0), which
    every backend prints; an implicit integrator's Jacobian needs no more."""
    if not e.has(sp.Heaviside, sp.DiracDelta):
        return e
    e = e.replace(sp.DiracDelta, lambda *args: sp.S.Zero)
    return e.replace(sp.Heaviside, lambda x, *args: (1 + sp.sign(x)) / 2)


def _jacobian(rhs: SymbolicFunction, w: _Wiring) -> SymbolicFunction:
    """``loop_jac(t, z, p)``: d zdot / d z through the loop's intermediates."""
    (out,) = rhs.outputs
    inter, J = chain_jacobian(list(rhs.intermediates), list(out.flat), w.z, tag="loopj")
    inter = [(s, _almost_everywhere(e)) for s, e in inter]
    J = J.applyfunc(_almost_everywhere)
    return SymbolicFunction(
        LOOP_JAC,
        rhs.inputs,
        (Output("J", J, Layout.MATRIX, "d zdot / d z, row-major"),),
        "The Jacobian of the closed loop's right-hand side with respect to z.",
        tuple(inter),
    )
