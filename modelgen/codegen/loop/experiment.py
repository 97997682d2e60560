"""The sampled-data experiment as generated C: a kind's firmware step inside the closed loop.

:func:`render_experiment` renders, for one case of a scenario with an ``[experiment]``:

* the loop module's plant and signals (:func:`~modelgen.codegen.loop.wiring.
  closed_loop_functions` with ``signals`` = the law's roles): ``loop_plant_rhs(t, z, u, p)``
  (the plant and reference model with the input held: the one plant definition every loop
  renders) and ``loop_signals(t, z, p)`` (the reference and its derivatives the step reads);
* the firmware module (:func:`~modelgen.codegen.firmware.render_firmware_module`), in double
  by default (the same templates and printed expressions as the shipped float module) or in
  float (the shipped module's arithmetic);
* the experiment driver from ``templates/c/experiment.{h,c}.jinja``: the instruments with the
  seeded generator of :mod:`modelgen.model.noise`, the link delay, the firmware step, the
  curve table and allocation of the law's actuators, RK4 sub-steps of the plant, and the
  injected faults (sensor and actuator windows as data, ``*_simulate_faults``; the fault
  policy is the firmware's own).

The driver knows no kind: the law (:class:`~modelgen.controllers.sampled.SampledDataLaw`)
gives the measured states, the signal roles, the firmware's ABI (its parameter members, its
recorded state, its sizes) and the allocation as data. Compile and call it with
:mod:`modelgen.codegen.loop.experiment_runtime`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from modelgen.codegen.backends.c import DEFAULT_CONFIG
from modelgen.codegen.backends.c.backend import C_BACKEND
from modelgen.codegen.controllers import functions_hash
from modelgen.codegen.firmware import FirmwareBuild, render_firmware_module
from modelgen.codegen.loop.wiring import LoopFunctions, closed_loop_functions
from modelgen.codegen.names import check_module_name
from modelgen.codegen.render import _model_programs, render_module
from modelgen.codegen.templating import Code, render
from modelgen.controllers.faults import FAULT_KINDS

__all__ = [
    "EXPERIMENT_HEADER_TEMPLATE",
    "EXPERIMENT_SOURCE_TEMPLATE",
    "ExperimentSource",
    "experiment_loop",
    "experiment_modules",
    "render_experiment",
]

EXPERIMENT_HEADER_TEMPLATE = "c/experiment.h.jinja"
EXPERIMENT_SOURCE_TEMPLATE = "c/experiment.c.jinja"
_C_TYPES = {"real": "fw_real", "uint16_t": "uint16_t", "uint8_t": "uint8_t"}


@dataclass(frozen=True)
class ExperimentSource:
    """The rendered C of one experiment: files by bare name, the three module names, the
    firmware's real type and the sizes the driver's arrays have (``signals``: (role, offset,
    size) inside a row of the signals)."""

    module: str
    loop_module: str
    firmware_module: str
    real: str
    files: dict[str, str]
    n_z: int
    n_plant: int
    n_p: int
    n_fw: int
    n_meas: int
    n_sig: int
    n_cmd: int
    n_act: int
    n_ctrl: int
    signals: tuple[tuple[str, int, int], ...]

    @property
    def sources(self) -> tuple[str, ...]:
        """The C files to compile, by bare name."""
        return (f"{self.module}.c", f"{self.loop_module}.c", f"{self.firmware_module}.c")


def experiment_modules(scenario_name: str, law, real: str = "double") -> tuple[str, str, str]:
    """(experiment, loop, firmware) module names of a scenario's law: ``<scenario>_<fw>`` and
    its ``_experiment``, ``_experiment_loop``; a double firmware is ``<module>_f64``."""
    from modelgen.controllers.scenario import module_name

    fw = module_name(scenario_name, law.firmware().name)
    return f"{fw}_experiment", f"{fw}_experiment_loop", fw if real == "float" else f"{fw}_f64"


def experiment_loop(scenario, controller, law) -> LoopFunctions:
    """The case's loop with ``loop_signals`` for the law's roles."""
    return closed_loop_functions(scenario, controller, signals=law.signals)


def _loop_files(loop: LoopFunctions, name: str, origin: str, templates) -> tuple[dict, bool]:
    """The loop module with the plant and the signals only (the controller's continuous parts
    are not run here); whether its functions take a prepared struct."""
    functions = [loop.plant_rhs, loop.signals]
    prepared, programs = _model_programs(name, functions)
    L = loop.layout
    defines = [
        ("N_Z", L.n_z),
        ("N_P", L.n_p),
        ("N_STATES", L.n_states),
        ("N_REFERENCE", L.n_reference),
        ("N_INPUTS", L.n_inputs),
    ]
    out = render_module(
        "loop",
        name,
        programs,
        config=DEFAULT_CONFIG,
        origin=origin,
        input_hash=functions_hash(functions),
        templates=templates,
        defines=defines,
        prepared=prepared,
        backends=(C_BACKEND.name,),
    )
    files = {k: v for k, v in out.files.items() if k.endswith((".c", ".h"))}
    return files, prepared is not None


def _allocation(law) -> list[Code]:
    """Each plant input as C over ``thr[a]``: the nonzero terms left to right, a unit
    coefficient unwritten (the reference loop adds them in the same order)."""
    rows = []
    for coeffs in law.allocation:
        terms = [
            f"thr[{a}]" if c == 1.0 else f"{float(c)!r} * thr[{a}]"
            for a, c in enumerate(coeffs)
            if c != 0.0
        ]
        rows.append(Code(" + ".join(terms) if terms else "0.0"))
    return rows


def _driver_context(loop: LoopFunctions, law, curve, names, has_prm: bool) -> dict:
    """What the driver templates print (see templates/c/experiment.h.jinja)."""
    module, loop_module, fw = names
    spec, L = law.firmware(), loop.layout
    offsets, k = [], 0
    for out in loop.signals.outputs:
        offsets.append({"name": out.name, "offset": k, "size": out.size})
        k += out.size
    measured = [L.z_names.index(s) for s in law.measured]
    return {
        "module": module,
        "MOD": Code(module.upper()),
        "loop_module": loop_module,
        "fw": fw,
        "step": spec.step,
        "init": spec.init,
        "fw_act_type": Code(spec.actuator_type),
        "n_z": L.n_z,
        "n_plant": L.n_states + L.n_reference,
        "n_p": L.n_p,
        "has_p": L.n_p > 0,
        "has_prm": has_prm,
        "n_inputs": L.n_inputs,
        "n_fw": len(spec.fields),
        "n_meas": spec.n_meas,
        "n_sig": k,
        "n_cmd": spec.n_command,
        "n_act": spec.n_actuators,
        "n_ctrl": len(spec.state_fields),
        "measured": measured,
        "signals": offsets,
        "signal_names": [o["name"] for o in offsets],
        "fields": [{"path": Code(p), "ctype": Code(_C_TYPES[t])} for p, t in spec.fields],
        "field_paths": [p for p, _ in spec.fields],
        "state_fields": [Code(p) for p in spec.state_fields],
        "curve_x": [Code(repr(float(v))) for v in curve.pulse_us],
        "curve_y": [Code(repr(float(v))) for v in curve.thrust_n],
        "allocation": _allocation(law),
        "fault_kinds": dict(FAULT_KINDS),
    }


def render_experiment(
    scenario,
    controller,
    law,
    curve,
    *,
    real: str = "double",
    origin: str = "",
    templates: Path | None = None,
    loop: LoopFunctions | None = None,
) -> ExperimentSource:
    """Every C file of the experiment of ``controller`` (a case of ``scenario``) with its
    sampled law ``law`` and the rig's thruster ``curve`` (see the module docstring);
    ``loop``: the case's :func:`experiment_loop`, when already wired."""
    names = experiment_modules(scenario.name, law, real)
    for n in names:
        check_module_name(n)
    module, loop_module, fw = names
    loop = loop or experiment_loop(scenario, controller, law)
    origin = origin or f"the sampled-data experiment of scenario {scenario.name}"
    files, has_prm = _loop_files(loop, loop_module, f"the loop of {origin}", templates)
    build = FirmwareBuild(fw, scenario.name, controller.name, law, "")
    files.update(render_firmware_module(build, real, fw, templates))
    ctx = _driver_context(loop, law, curve, names, has_prm)
    spec = law.firmware()
    ctx["banner"] = {
        "origin": origin,
        "input_hash": functions_hash([loop.plant_rhs, loop.signals])[:16],
    }
    for suffix, template in (
        (".h", EXPERIMENT_HEADER_TEMPLATE),
        (".c", EXPERIMENT_SOURCE_TEMPLATE),
    ):
        files[module + suffix] = render(template, {**ctx, "template": template}, templates)
    return ExperimentSource(
        module,
        loop_module,
        fw,
        real,
        files,
        ctx["n_z"],
        ctx["n_plant"],
        ctx["n_p"],
        ctx["n_fw"],
        spec.n_meas,
        ctx["n_sig"],
        spec.n_command,
        spec.n_actuators,
        ctx["n_ctrl"],
        tuple((o["name"], o["offset"], o["size"]) for o in ctx["signals"]),
    )
