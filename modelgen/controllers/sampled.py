"""The sampled-data capability of the Controller protocol: a law stepped once per loop sample.

A kind whose law runs sampled, through instruments and an actuator chain (thesis section 6.6:
the PD with dead-zone compensation and a discrete STA on a 50 Hz loop), returns a
:class:`SampledDataLaw` from :meth:`Controller.sampled_law
<modelgen.controllers.base.Controller.sampled_law>` for a :class:`Rig` (the ``[experiment]``
section: loop rate, instruments, link delay, thruster curve). The law carries everything the
experiment loop and the firmware generator read, so that neither knows the kind:

* its **signals**: the plant states the instruments measure (``measured``, in channel order),
  the loop roles it reads besides them (``signals``), the loops that are on (``active``);
* its **actuator chain**: the actuators it commands, the command entry that drives each, the
  allocation of their thrusts to the plant's inputs;
* its **numpy reference** step (``init``, ``step``, ``record``), the independent path the
  generated step is compared with, and the integer map of a command to actuator commands;
* its **firmware** (:class:`FirmwareSpec`): templates, the expressions and constants they
  print, the example's numbers, and the step's ABI, which the generic experiment harness
  (``templates/c/experiment.c.jinja``) calls;
* its **estimator** (the discrete STA, :class:`~modelgen.controllers.sta_discrete.DiscreteSta`)
  for the report's convergence and chattering, or None;
* its **fault policy** (:attr:`SampledDataLaw.fault_policy`): what its firmware step does with a
  bad reading, with the numbers of the scenario's ``[faults]`` table (:attr:`Rig.faults`).

:func:`rig` reads a scenario's ``[experiment]`` section into a :class:`Rig`;
:func:`sampled_law` asks a case's kind for its law on that rig (a one-line error when the kind
has none).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from modelgen.controllers.base import Role
from modelgen.controllers.faults import FaultPolicy, FaultsTable
from modelgen.controllers.sta import sigmoid_slope
from modelgen.errors import ModelgenError
from modelgen.model.instruments import Instrument, LinkDelay, camera_x, pressure_depth
from modelgen.model.thrusters import T100_CURVE, ThrusterCurve, load_curve

__all__ = [
    "Rig",
    "rig",
    "FirmwareExpressions",
    "FirmwareSpec",
    "SampledDataLaw",
    "case_controller",
    "sampled_law",
]


@dataclass(frozen=True)
class Rig:
    """The experiment's fixed parts: loop period, horizon, plant sub-steps, link delay, noise
    seed, the camera (x) and the pressure sensor (depth z), the thruster curve, the time
    from which "near zero" is read, and the scenario's ``[faults]`` table (the fault policy's
    numbers for the law's step, the injected faults; None without one)."""

    dt: float
    horizon: float
    plant_substeps: int
    delay: LinkDelay
    seed: int
    camera: Instrument
    depth: Instrument
    curve: ThrusterCurve
    near_zero_from: float
    faults: FaultsTable | None = None

    @property
    def channels(self) -> tuple[tuple[str, Instrument], ...]:
        """(plant state, instrument) per measured channel: the camera sees x along the tank,
        the pressure sensor gives the depth z (section 6.1)."""
        return (("x", self.camera), ("z", self.depth))

    def sampling(self) -> tuple[tuple[str, Instrument, float], ...]:
        """(plant state, instrument, rate) per channel as the loop samples it: a new reading
        when floor(t rate + 1e-9) changes, every sample for rate 0. The camera runs at its
        frame rate; the pressure sensor gives a fresh depth every sample (its 9.04 ms
        conversion at OSR 4096 is shorter than the loop period, docs/thrusters.md)."""
        return (("x", self.camera, self.camera.rate_hz), ("z", self.depth, 0.0))

    def instrument(self, state: str) -> Instrument:
        """The instrument that measures plant state ``state``."""
        for name, inst in self.channels:
            if name == state:
                return inst
        have = ", ".join(n for n, _ in self.channels)
        raise ModelgenError(f"the rig measures {have}, not {state!r}")

    @property
    def b(self) -> tuple[float, float]:
        """The STA's sigmoid slope per channel (x, z): s(resolution) = 0.99."""
        return sigmoid_slope(self.camera.resolution), sigmoid_slope(self.depth.resolution)

    @property
    def n_samples(self) -> int:
        """Loop samples over the horizon: t_k = k dt, k = 0 .. n - 1."""
        return int(round(self.horizon / self.dt)) + 1


def _curve(name: str, scenario_dir: Path) -> ThrusterCurve:
    if name == "t100":
        return load_curve(T100_CURVE)
    path = Path(name)
    return load_curve(path if path.is_absolute() else scenario_dir / path)


def rig(scenario) -> Rig:
    """The rig of a scenario's ``[experiment]`` section."""
    e = scenario.section("experiment")
    if not e:
        raise ModelgenError(f"{scenario.path.name}: no [experiment] section")
    cam = camera_x(e["camera_fps"], e["camera_span_m"], e["camera_pixels"], e["camera_jitter_px"])
    depth = pressure_depth(e["pressure_rms_mbar"], e["pressure_step_mbar"])
    return Rig(
        1.0 / e["loop_hz"], scenario.horizon, e["plant_substeps"],
        LinkDelay(e["link_delay_samples"]), e["seed"], cam, depth,
        _curve(e["thruster_curve"], scenario.path.parent), e["near_zero_from_s"],
        scenario.faults,
    )  # fmt: skip


@dataclass(frozen=True)
class FirmwareExpressions:
    """Expressions a firmware template prints: ``outputs`` as (name, expression), each
    symbol printed as ``names[symbol]``, their shared subexpressions as declarations
    ``<temp_prefix>0 = ...`` (printed once: a libm call costs thousands of cycles on an AVR)."""

    outputs: tuple[tuple[str, sp.Expr], ...]
    names: Mapping[sp.Symbol, str]
    temp_prefix: str = "s"
    context: str = ""


@dataclass(frozen=True)
class FirmwareSpec:
    """A sampled law's firmware module, as data the generic generator renders
    (:mod:`modelgen.codegen.firmware`) and the experiment harness calls.

    * ``name``: the module is ``<scenario>_<name>``; ``origin``: the banner's provenance;
    * ``templates``: (file name, template), ``{module}`` in a file name is the module's name;
    * ``expressions``: printed as C by the generator, by key; ``constants``: (key, value,
      ``"real"`` or ``"int"``) the templates print as literals of that type; ``example``: the
      example ``main.c``'s numbers (floats become real literals, ints stay ints);
    * the step's ABI: ``<module>_<init>(&state)``, ``<module>_<step>(&state, &params, meas,
      <one array per signal>, command, actuators)``; ``fields`` are the ``*_params_t``
      entries (C member path, C type: ``"real"``, ``"uint16_t"``, ``"uint8_t"``) in
      :meth:`SampledDataLaw.firmware_values` order, ``state_fields`` the ``*_state_t``
      entries :meth:`SampledDataLaw.record` returns, ``sizes`` the lengths of meas, each
      signal, command and actuators; ``actuator_type`` the actuator commands' C type.
    """

    name: str
    origin: str
    templates: tuple[tuple[str, str], ...]
    expressions: Mapping[str, FirmwareExpressions]
    constants: tuple[tuple[str, float, str], ...]
    example: Mapping[str, Any]
    fields: tuple[tuple[str, str], ...]
    state_fields: tuple[str, ...]
    n_meas: int
    signal_sizes: tuple[int, ...]
    n_command: int
    n_actuators: int
    actuator_type: str = "uint16_t"
    init: str = "init"
    step: str = "step"


class SampledDataLaw(ABC):
    """A kind's sampled-data law (module docstring). Every law sets ``dt``, the loop period
    it was made for; the thrust its actuator commands give is the rig's (:attr:`Rig.curve`)."""

    dt: float

    # -- declared structure -----------------------------------------------------------------
    @property
    @abstractmethod
    def measured(self) -> tuple[str, ...]:
        """The plant states the instruments read, in the step's channel order."""

    @property
    @abstractmethod
    def active(self) -> tuple[str, ...]:
        """The measured states whose loop is on (the run is judged on these)."""

    @property
    @abstractmethod
    def signals(self) -> tuple[Role, ...]:
        """The loop signals the step reads after the measurements, in argument order."""

    @property
    @abstractmethod
    def actuators(self) -> tuple[str, ...]:
        """The actuators' names, in the order of the step's actuator commands."""

    @property
    @abstractmethod
    def drives(self) -> tuple[int, ...]:
        """Per actuator, the command entry that drives it."""

    @property
    @abstractmethod
    def allocation(self) -> tuple[tuple[float, ...], ...]:
        """Plant input i = sum_a allocation[i][a] * thrust_a."""

    @property
    def estimator(self) -> Any:
        """The law's derivative estimator (a :class:`~modelgen.controllers.sta_discrete.
        DiscreteSta`), or None."""
        return None

    @property
    def fault_policy(self) -> FaultPolicy | None:
        """The fault policy of the law's firmware step (:mod:`modelgen.controllers.faults`;
        its numbers are among :meth:`firmware_values`), or None for a step without one. The
        recorded state fields ``fault.missed[c]`` are then each measured channel's bad samples
        in a row (:attr:`FirmwareSpec.state_fields`)."""
        return None

    # -- the numpy reference ----------------------------------------------------------------
    @abstractmethod
    def init(self) -> np.ndarray:
        """The law's state before the first sample."""

    @abstractmethod
    def step(self, state: np.ndarray, meas: np.ndarray, *signals: np.ndarray):
        """One sample: (state, command, actuator commands as integers)."""

    @abstractmethod
    def record(self, state: np.ndarray) -> np.ndarray:
        """The state as the flat entries of :attr:`FirmwareSpec.state_fields`."""

    @abstractmethod
    def actuator_commands(self, command: np.ndarray, dtype=np.float64) -> np.ndarray:
        """The integer actuator commands of commands ``command`` (rows ``[..., n_command]``),
        computed in ``dtype`` (float32: the firmware's own arithmetic)."""

    @abstractmethod
    def saturated(self, command: np.ndarray) -> np.ndarray:
        """Per actuator, whether command ``command`` lies beyond its range (rows)."""

    # -- generated code and report ----------------------------------------------------------
    @abstractmethod
    def firmware(self) -> FirmwareSpec:
        """The law's firmware module (:class:`FirmwareSpec`)."""

    @abstractmethod
    def firmware_values(self) -> tuple[float, ...]:
        """The values of :attr:`FirmwareSpec.fields`, in order."""

    def report(self) -> dict[str, Any]:
        """Facts about the law for the JSON report."""
        return {}


def case_controller(scenario, spec, design: bool = True):
    """The controller of case ``spec`` (a :class:`~modelgen.controllers.scenario.CaseSpec`)
    of ``scenario``, from its kind (errors name the file and the case)."""
    from modelgen.controllers.registry import case_kind

    try:
        return case_kind(spec.kind).from_case(
            spec.name, spec.fields, scenario.design_context(), design=design
        )
    except ModelgenError as err:
        raise ModelgenError(f"{scenario.path.name}: [[case]] {spec.name}: {err}") from None


def sampled_law(scenario, spec, rig_: Rig) -> SampledDataLaw:
    """The sampled-data law of case ``spec`` on ``rig_``; a one-line error when its kind has
    none."""
    law = case_controller(scenario, spec).sampled_law(rig_)
    if law is None:
        raise ModelgenError(
            f"{scenario.path.name}: [[case]] {spec.name}: kind {spec.kind!r} has no "
            "sampled-data law: an [experiment] scenario needs one (Controller.sampled_law)"
        )
    return law
