"""The PD law of the chapter 6 experiments (eqs. 6.4-6.5) with STA velocities: case kind
``pd_deadzone``.

    X = K_p,x Delta_x + K_d,x d/dt Delta_x,      Z = K_p,z Delta_z + K_d,z d/dt Delta_z,

with Delta = r - p (p the measured position) and d/dt Delta = r' - gamma2 (the STA's
derivative estimate of the measured position, eq. 6.3, k1 = c, k2 = 1.5 c^(1/2), section
6.6.1). The thesis prints K_p in both terms of eqs. 6.4-6.5; the derivative gain is K_d (its
own gain lists print K_d; errata E33).

The symbolic controller below is the continuous-time law (forces, STA state blocks): what the
Controller protocol generates and checks. The experiments ran it sampled, through the thruster
chain (:mod:`modelgen.model.thrusters`: dead-zone compensation c1, c2, saturation, integer
pulse widths): :meth:`PDDeadZone.sampled_law` gives that law (:class:`SampledLaw`, a
:class:`~modelgen.controllers.sampled.SampledDataLaw`): its firmware (``templates/c/
firmware*.jinja``, rendered by :mod:`modelgen.codegen.firmware`), its numpy reference step, its
thrusters and their allocation, which the sampled-data experiment (:mod:`modelgen.verify.
experiment`) runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from modelgen.controllers.base import ArgSpec, Controller, Role, Signal, signal_vector
from modelgen.controllers.faults import FaultPolicy, policy_for
from modelgen.controllers.registry import register_kind
from modelgen.controllers.sampled import FirmwareExpressions, FirmwareSpec, SampledDataLaw
from modelgen.controllers.schema import Choice, Number
from modelgen.controllers.sta import sigmoid_slope, sta_block, sta_rhs
from modelgen.controllers.sta_discrete import SLOPE_CONSTANT, DiscreteSta, sta_step, substeps
from modelgen.controllers.sta_implicit import (
    DISCRETISATIONS,
    FORMS,
    NEWTON_STEPS,
    implicit_step,
    method_code,
)
from modelgen.errors import ModelgenError
from modelgen.model.thrusters import STOP_US, DeadZoneCompensation

__all__ = ["PDDeadZone", "sta_gains", "AXES", "COMMANDS", "PULSE_US_PER_M", "MEASURED",
           "THRUSTERS", "ALLOCATION", "FIRMWARE_ORIGIN", "STATE_FIELDS", "FirmwareState",
           "SampledLaw"]  # fmt: skip

#: Which PD loops run: x alone, z alone (section 6.6.1) or both (6.6.2).
AXES = ("x", "z", "xz")
#: What the PD's output is (docs/thrusters.md, errata E34): a force in N (the model's input,
#: section 6.3), through the secant gains of the curve, X shared by port and starboard; or a
#: pulse offset in us per cm of error ("the controller provides a duty cycle in
#: microseconds", section 6.6.1), the same pulse to both horizontal thrusters (fig. 6.24).
COMMANDS = ("force", "pulse")
#: us of pulse per metre of PD output in the ``pulse`` reading (Delta in cm: 1 us per cm).
PULSE_US_PER_M = 100.0
#: The measured positions, one STA channel each: x by the camera, z by the pressure sensor.
MEASURED = ("x", "z")
#: The thrusters (section 6.1): port and starboard give X, the vertical one Z.
THRUSTERS = ("port", "starboard", "vertical")
#: Their allocation: X = T_port + T_starboard, Z = T_vertical (:func:`~modelgen.model.
#: thrusters.body_forces`).
ALLOCATION = ((1.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def sta_gains(c: float) -> tuple[float, float]:
    """(k1, k2) = (c, 1.5 c^(1/2)) (section 6.6.1)."""
    return c, 1.5 * math.sqrt(c)


@register_kind
class PDDeadZone(Controller):
    """PD on the x, z positions with STA velocities; forces through the thruster chain."""

    kind = "pd_deadzone"
    fields = {
        "axes": Choice(required=True, choices=AXES),
        "kp_x": Number(required=True),
        "kd_x": Number(required=True),
        "kp_z": Number(required=True),
        "kd_z": Number(required=True),
        "c1_x": Number(required=True),
        "c2_x": Number(required=True),
        "c1_z": Number(required=True),
        "c2_z": Number(required=True),
        "sta_c": Number(required=True, positive=True),
        "command": Choice(default="force", choices=COMMANDS),
        # the firmware's STA update (docs/thrusters.md, "Implicit STA"): today's explicit RK4
        # with sub-steps, or the implicit Euler update of modelgen.controllers.sta_implicit
        "sta_discretisation": Choice(default="explicit", choices=DISCRETISATIONS),
        "sta_form": Choice(default="sigmoid", choices=FORMS),
    }
    structural = ()

    def __init__(self, name: str, model, fields: dict | None, resolution: dict | None) -> None:
        self.name, self.values = name, fields
        by = {s.name: s for s in model.states}
        missing = [s for s in ("x", "z", "xdot", "zdot") if s not in by]
        if missing or model.n_inputs != 2:
            raise ValueError(
                "pd_deadzone needs states x, z, xdot, zdot and inputs X, Z "
                f"(auv_lateral_2dof); missing {missing or 'the two inputs'}"
            )
        self.states = tuple(model.states)
        self.pos = (by["x"], by["z"])
        self.r = sp.ImmutableMatrix(sp.symbols("x_ref z_ref", real=True))
        self.rd = sp.ImmutableMatrix(sp.symbols("x_ref_dot z_ref_dot", real=True))
        self.gamma = sp.symbols("gamma1_x gamma2_x gamma1_z gamma2_z", real=True)
        self.sta_k = sp.symbols("k1_x k2_x b_x k1_z k2_z b_z", real=True)
        self.k = sp.symbols("kp_x kd_x kp_z kd_z", real=True)
        self.resolution = resolution or {"x": 1e-3, "z": 1e-3}

    @classmethod
    def from_case(cls, name, fields, context, design=True):
        if fields:
            try:
                method_code(
                    fields.get("sta_discretisation", "explicit"), fields.get("sta_form", "sigmoid")
                )
            except ValueError as err:
                raise ModelgenError(f"sta_form: {err}") from None
        return cls(name, context.model, fields if design else None, None)

    @property
    def signals(self):
        return (
            signal_vector("x", self.states, Role.PLANT_STATE, "plant state"),
            Signal(ArgSpec("r", self.r, "vector", "reference positions x, z"), Role.REFERENCE),
            Signal(ArgSpec("rd", self.rd, "vector", "their derivatives"), Role.REFERENCE_DOT),
        )

    @property
    def parameters(self):
        return (
            ArgSpec("k", sp.ImmutableMatrix(self.k), "vector", "K_p,x, K_d,x, K_p,z, K_d,z"),
            ArgSpec("sta_k", sp.ImmutableMatrix(self.sta_k), "vector", "k1, k2, b per channel"),
        )

    @property
    def state_blocks(self):
        return (sta_block("sta", self.pos, self.gamma, self.sta_k),)

    @property
    def output(self):
        kp_x, kd_x, kp_z, kd_z = self.k
        g2 = (self.gamma[1], self.gamma[3])
        force = [
            kp * (self.r[c] - self.pos[c]) + kd * (self.rd[c] - g2[c])  # eqs. 6.4-6.5, E33
            for c, (kp, kd) in enumerate(((kp_x, kd_x), (kp_z, kd_z)))
        ]
        return ArgSpec("u", sp.ImmutableMatrix(force), "vector", "forces X, Z (N)")

    def parameter_values(self):
        v = self.values
        k1, k2 = sta_gains(v["sta_c"])
        bx, bz = (sigmoid_slope(self.resolution[a]) for a in ("x", "z"))
        return {
            "k": [v["kp_x"], v["kd_x"], v["kp_z"], v["kd_z"]],
            "sta_k": [k1, k2, bx, k1, k2, bz],
        }

    def initial_state(self):
        return {"sta": [0.0, 0.0, 0.0, 0.0]}  # section 6.5: zero initial conditions

    def sampled_law(self, rig) -> SampledLaw:
        """The firmware's law on ``rig``: each channel's b from its instrument's resolution
        (:func:`~modelgen.controllers.sta.sigmoid_slope`), the compensation on its curve."""
        if self.values is None:
            raise ModelgenError(f"{self.name}: the sampled law needs the case's fields")
        b = tuple(sigmoid_slope(rig.instrument(a).resolution) for a in MEASURED)
        policy = policy_for([("meas", MEASURED)], len(AXES[-1]), rig.faults,
                            f"case {self.name}")  # fmt: skip
        return SampledLaw.from_fields(self.values, b, rig.dt, rig.curve, policy)


#: The firmware banner's provenance.
FIRMWARE_ORIGIN = ("the chapter 6 firmware pieces (modelgen.codegen.firmware: eq. 6.3 STA, "
                   "eqs. 6.4-6.5 PD with dead-zone compensation)")  # fmt: skip
_FIRMWARE_TEMPLATES = (("{module}.h", "c/firmware.h.jinja"), ("{module}.c", "c/firmware.c.jinja"),
                       ("main.c", "c/firmware_main.c.jinja"))  # fmt: skip


def _firmware_fields() -> tuple[tuple[str, str], ...]:
    """``*_params_t`` of templates/c/firmware.h.jinja, member by member."""
    out: list[tuple[str, str]] = []
    for c in range(2):
        out += [(f"sta[{c}].{m}", "real") for m in ("k1", "k2", "b", "dt")]
        out += [(f"sta[{c}].substeps", "uint16_t"), (f"sta[{c}].method", "uint8_t")]
    for c in range(2):
        out += [(f"esc[{c}].{m}", "real") for m in ("c1", "c2", "k_pos", "k_neg")]
        out += [(f"esc[{c}].lo", "uint16_t"), (f"esc[{c}].hi", "uint16_t")]
    out += [(f"{g}[{c}]", "real") for g in ("kp", "kd") for c in range(2)]
    out += [("share_x", "real"), ("on[0]", "uint8_t"), ("on[1]", "uint8_t")]
    out += [(f"fault.{m}[{c}]", "real") for m in ("lo", "hi", "rate", "safe") for c in range(2)]
    return (*out, ("fault.hold", "uint16_t"), ("fault.use_safe", "uint8_t"))


#: The firmware state the experiment records (``*_state_t`` members): each STA channel, then
#: each channel's bad samples in a row (the fault policy's memory).
STATE_FIELDS = ("sta[0].gamma1", "sta[0].gamma2", "sta[1].gamma1", "sta[1].gamma2",
                "fault.missed[0]", "fault.missed[1]")  # fmt: skip


def _sta_expressions() -> FirmwareExpressions:
    """Eq. 6.3's right-hand side over y, g1, g2 and the channel's parameters ``p->``."""
    y, g1, g2, k1, k2, b = sp.symbols("y g1 g2 k1 k2 b", real=True)
    d1, d2 = sta_rhs(y, g1, g2, k1, k2, b)
    names = {y: "y", g1: "g1", g2: "g2", k1: "p->k1", k2: "p->k2", b: "p->b"}
    return FirmwareExpressions((("d1", d1), ("d2", d2)), names, "s", "STA right-hand side")


@dataclass
class FirmwareState:
    """The firmware's ``*_state_t`` in numpy: the STA channels (``gamma``, rows (gamma1,
    gamma2) per channel) and the fault policy's memory per channel (the last good reading and
    force, bad samples in a row, why the last was bad, whether a good reading exists); the
    last step's status."""

    gamma: np.ndarray
    good: np.ndarray = field(default_factory=lambda: np.zeros(2))
    held: np.ndarray = field(default_factory=lambda: np.zeros(2))
    missed: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    flags: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    have: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=bool))
    status: int = 0


def _channel_flags(law: SampledLaw, st: FirmwareState, meas, r, rd) -> np.ndarray:
    """Per channel, why its reading is bad (templates/c/firmware.c.jinja's order of checks)."""
    p = law.policy_values()
    lo, hi, rate = p["lo"], p["hi"], p["rate"]
    flags = np.where(np.isfinite(meas) & np.isfinite(r) & np.isfinite(rd), 0, 1)
    with np.errstate(invalid="ignore"):
        flags |= np.where((lo < hi) & ((meas < lo) | (meas > hi)), 2, 0)
        elapsed = law.dt * (st.missed + 1)
        jump = np.abs(meas - st.good) > rate * elapsed
        flags |= np.where(st.have & (rate > 0) & (st.missed < p["hold"]) & jump, 4, 0)
    return flags


@dataclass(frozen=True)
class SampledLaw(SampledDataLaw):
    """The firmware's sample step (numpy reference of ``*_step``, templates/c/firmware.c.jinja):
    the STA of each channel stepped with the held measurement, the PD forces of eqs. 6.4-6.5
    (E33), and the pulses [port, starboard, vertical] through the dead-zone compensation
    (port and starboard share X). An axis that is off commands no force and 1500 us."""

    axes: str
    kp: tuple[float, float]
    kd: tuple[float, float]
    k1: float
    k2: float
    b: tuple[float, float]
    dt: float
    comp_x: DeadZoneCompensation
    comp_z: DeadZoneCompensation
    share_x: float = 0.5
    command: str = "force"
    policy: FaultPolicy | None = None
    discretisation: str = "explicit"
    form: str = "sigmoid"

    @classmethod
    def from_fields(cls, fields: dict, b: tuple[float, float], dt: float, curve,
                    policy: FaultPolicy | None = None) -> SampledLaw:  # fmt: skip
        """The law of a ``pd_deadzone`` case's fields at loop period ``dt`` on a thruster
        ``curve`` (the ``command`` reading picks the compensation's gains and X's share), with
        the fault policy ``policy`` of its channels (None: the default policy)."""
        k1, k2 = sta_gains(fields["sta_c"])
        kp = (fields["kp_x"], fields["kp_z"])
        kd = (fields["kd_x"], fields["kd_z"])
        comps = []
        for axis in "xz":
            comp = DeadZoneCompensation.for_curve(curve, fields[f"c1_{axis}"], fields[f"c2_{axis}"])
            if fields["command"] == "pulse":
                k = 1.0 / PULSE_US_PER_M
                comp = DeadZoneCompensation(comp.c1, comp.c2, k, k, comp.esc_range)
            comps.append(comp)
        share = 0.5 if fields["command"] == "force" else 1.0
        return cls(fields["axes"], kp, kd, k1, k2, tuple(b), dt, comps[0], comps[1], share,
                   fields["command"], policy, fields.get("sta_discretisation", "explicit"),
                   fields.get("sta_form", "sigmoid"))  # fmt: skip

    # -- declared structure (SampledDataLaw) ------------------------------------------------
    measured = MEASURED
    signals = (Role.REFERENCE, Role.REFERENCE_DOT)
    actuators = THRUSTERS
    drives = (0, 0, 1)
    allocation = ALLOCATION

    @property
    def active(self) -> tuple[str, ...]:
        """The axes whose PD loop is on."""
        return tuple(a for a in MEASURED if a in self.axes)

    @property
    def substeps(self) -> tuple[int, int]:
        """RK4 sub-steps per sample of each channel (:func:`substeps`; 1, unused, for the
        implicit update, which has none)."""
        if self.discretisation == "implicit":
            return (1, 1)
        return tuple(substeps(self.k1, self.k2, b, self.dt) for b in self.b)

    @property
    def method(self) -> int:
        """The firmware's ``sta[c].method`` (:data:`~modelgen.controllers.sta_implicit.
        METHODS`)."""
        return method_code(self.discretisation, self.form)

    @property
    def estimator(self) -> DiscreteSta:
        """The two STA channels; gamma2 of channel c is entry 2 c + 1 of :meth:`record`."""
        return DiscreteSta(self.k1, self.k2, self.b, self.substeps, ("xdot", "zdot"), (1, 3),
                           self.discretisation, self.form)  # fmt: skip

    # -- the fault policy -------------------------------------------------------------------
    @property
    def fault_policy(self) -> FaultPolicy:
        """The firmware step's policy per channel (the default one when none was given)."""
        return self.policy or policy_for([("meas", MEASURED)], 2, None, "pd_deadzone")

    def policy_values(self) -> dict[str, np.ndarray]:
        """The firmware's ``*_fault_params_t`` per channel: ``lo``, ``hi`` (0, 0: no range),
        ``rate`` (0: no bound), ``safe``, ``hold`` and ``use_safe``."""
        pol = self.fault_policy
        lim = pol.entries
        # a declared range has both ends (a [faults] range is [lo, hi]); an absent one is 0, 0
        out = {
            "lo": np.array([e.lo if e.has_range else 0.0 for e in lim]),
            "hi": np.array([e.hi if e.has_range else 0.0 for e in lim]),
            "rate": np.array([e.rate if e.has_rate else 0.0 for e in lim]),
            "safe": np.array(pol.safe_output if pol.safe_output is not None else (0.0, 0.0)),
        }
        return {**out, "hold": pol.hold_samples, "use_safe": pol.safe_output is not None}

    # -- the numpy reference ----------------------------------------------------------------
    def init(self) -> FirmwareState:
        """Both STA channels at zero (section 6.5), the fault memory empty."""
        return FirmwareState(np.zeros((2, 2)))

    def step(self, state, meas: np.ndarray, r: np.ndarray, rd: np.ndarray):
        """(state, forces [X, Z], pulses [port, starboard, vertical]) after one sample, each
        channel under the fault policy (templates/c/firmware.h.jinja); ``state.status`` the
        step's status. A bare gamma array (rows (gamma1, gamma2)) is a state with an empty
        fault memory, and gamma alone comes back."""
        st = state if isinstance(state, FirmwareState) else FirmwareState(np.asarray(state))
        meas, r, rd = (np.asarray(v, dtype=float) for v in (meas, r, rd))
        flags = _channel_flags(self, st, meas, r, rd)
        with np.errstate(invalid="ignore", over="ignore"):
            gamma, force = self._law(st.gamma, meas, r, rd)
        ok = (flags == 0) & np.all(np.isfinite(gamma), axis=1) & np.isfinite(force)
        flags = np.where(flags != 0, flags, np.where(ok, 0, 8))
        p = self.policy_values()
        force = np.where(ok, force, p["safe"] if p["use_safe"] else st.held)
        missed = np.where(ok, 0, np.minimum(st.missed + 1, 65535))
        new = FirmwareState(np.where(ok[:, None], gamma, st.gamma), np.where(ok, meas, st.good),
                            np.where(ok, force, st.held), missed, flags, st.have | ok,
                            2 if np.any(missed > p["hold"]) else 0)  # fmt: skip
        on = np.array(["x" in self.axes, "z" in self.axes])
        px = self.comp_x.pulse(self.share_x * force[0]) if on[0] else int(STOP_US)
        pz = self.comp_z.pulse(force[1]) if on[1] else int(STOP_US)
        pulses = np.array([px, px, pz], dtype=np.int64)
        return (new if isinstance(state, FirmwareState) else new.gamma), force, pulses

    def _law(self, gamma: np.ndarray, meas, r, rd) -> tuple[np.ndarray, np.ndarray]:
        """Both channels' new STA state and PD force, as if every reading were good."""
        if self.discretisation == "implicit":
            gamma = implicit_step(gamma, meas, self.k1, self.k2, np.array(self.b), self.dt,
                                  self.form)  # fmt: skip
            return gamma, self._force(gamma, meas, r, rd)
        n = self.substeps
        if n[0] == n[1]:  # both channels in one call: the same elementwise arithmetic, faster
            gamma = sta_step(gamma, meas, self.k1, self.k2, np.array(self.b), self.dt, n[0])
        else:
            gamma = np.array([sta_step(gamma[c], meas[c], self.k1, self.k2, self.b[c], self.dt,
                                       n[c]) for c in range(2)])  # fmt: skip
        return gamma, self._force(gamma, meas, r, rd)

    def _force(self, gamma: np.ndarray, meas, r, rd) -> np.ndarray:
        """The PD forces of eqs. 6.4-6.5 (E33) on the new STA state; 0 on an axis that is off."""
        on = np.array(["x" in self.axes, "z" in self.axes])
        return np.where(
            on, np.multiply(self.kp, r - meas) + np.multiply(self.kd, rd - gamma[:, 1]), 0.0
        )

    def record(self, state) -> np.ndarray:
        """[gamma1_x, gamma2_x, gamma1_z, gamma2_z, missed_x, missed_z] (:data:`STATE_FIELDS`;
        a bare gamma array: no sample missed)."""
        if not isinstance(state, FirmwareState):
            state = FirmwareState(np.asarray(state))
        return np.concatenate([np.asarray(state.gamma, dtype=float).reshape(-1),
                               np.asarray(state.missed, dtype=float)])  # fmt: skip

    def actuator_commands(self, force: np.ndarray, dtype=np.float64) -> np.ndarray:
        """The pulses of forces ``force`` (rows [X, Z]) in ``dtype`` arithmetic, 1500 us on an
        axis that is off."""
        f = np.asarray(force)
        px = self.comp_x.pulse(dtype(self.share_x) * f[..., 0].astype(dtype), dtype)
        pz = self.comp_z.pulse(f[..., 1].astype(dtype), dtype)
        out = np.stack([px, px, pz], axis=-1)
        on = np.array(["x" in self.axes] * 2 + ["z" in self.axes])
        return np.where(on, out, int(STOP_US))

    def saturated(self, force: np.ndarray) -> np.ndarray:
        """Per thruster, whether its compensated pulse lies beyond the ESC range."""
        f = np.asarray(force, dtype=float)
        sx = self.comp_x.saturated(self.share_x * f[..., 0])
        return np.stack([sx, sx, self.comp_z.saturated(f[..., 1])], axis=-1)

    # -- generated code and report ----------------------------------------------------------
    def firmware(self) -> FirmwareSpec:
        """The chapter 6 firmware module ``<scenario>_pd`` (templates/c/firmware*.jinja)."""
        return FirmwareSpec(
            "pd", FIRMWARE_ORIGIN, _FIRMWARE_TEMPLATES, {"rhs": _sta_expressions()},
            (("slope", SLOPE_CONSTANT, "real"), ("stop", STOP_US, "int"),
             ("newton", NEWTON_STEPS, "int")), self._example(),
            _firmware_fields(), STATE_FIELDS, 2, (2, 2), 2, 3,
        )  # fmt: skip

    def _example(self) -> dict:
        """main.c's numbers: this law's (the ESC map of the x channel for both loops)."""
        c = self.comp_x
        return {
            "dt": self.dt, "k1": self.k1, "k2": self.k2, "b": list(self.b), "k_pos": c.k_pos,
            "k_neg": c.k_neg, "lo": int(c.esc_range[0]), "hi": int(c.esc_range[1]),
            "c": [c.c1, c.c2, self.comp_z.c1, self.comp_z.c2], "kp": list(self.kp),
            "kd": list(self.kd), "fault": self._fault_example(), "method": self.method,
        }  # fmt: skip

    def _fault_example(self) -> dict:
        """main.c's fault policy: this law's numbers (floats become real literals)."""
        p = self.policy_values()
        return {"lo": [float(v) for v in p["lo"]], "hi": [float(v) for v in p["hi"]],
                "rate": [float(v) for v in p["rate"]], "safe": [float(v) for v in p["safe"]],
                "hold": int(p["hold"]), "use_safe": int(p["use_safe"])}  # fmt: skip

    def firmware_values(self) -> tuple[float, ...]:
        """``*_params_t``'s values in :func:`_firmware_fields` order."""
        out: list[float] = []
        for c in range(2):
            out += [self.k1, self.k2, self.b[c], self.dt, float(self.substeps[c]), self.method]
        for comp in (self.comp_x, self.comp_z):
            out += [comp.c1, comp.c2, comp.k_pos, comp.k_neg, *comp.esc_range]
        out += [*self.kp, *self.kd, self.share_x, "x" in self.axes, "z" in self.axes]
        p = self.policy_values()
        out += [*p["lo"], *p["hi"], *p["rate"], *p["safe"], p["hold"], p["use_safe"]]
        return tuple(float(v) for v in out)

    def report(self) -> dict:
        """The case's axes and command reading."""
        return {"axes": self.axes, "command": self.command,
                "sta_discretisation": self.discretisation, "sta_form": self.form}  # fmt: skip
