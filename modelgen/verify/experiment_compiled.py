"""The sampled-data experiment on the compiled C loop, and the checks that tie it to its
independent paths.

* :class:`ExperimentBuilds`: a scenario's experiment C (:mod:`modelgen.codegen.loop.
  experiment`: the firmware step rendered in double, the loop module's ``loop_plant_rhs`` and
  ``loop_signals``, the instruments and the thruster chain in C), rendered and compiled once
  per distinct source and shared by the cases; :meth:`ExperimentBuilds.run` is one case's run
  as an :class:`~modelgen.verify.experiment.ExperimentRun`.
* :func:`compare_check` (``<case>/c_loop``): the C run against the Python reference loop
  (:func:`modelgen.verify.experiment.simulate`, which shares no generated code), sample by
  sample: the plant state, the law's state and command, the thrust to :data:`C_LOOP_TOL`
  (relative to each column's peak), the readings and the actuator commands exactly.
* :func:`firmware_checks` (``firmware/up_to_date``, ``<case>/firmware``): the shipped float
  firmware (``generated/firmware/``) compiled into the same harness replays each run (its
  readings and signals, its own state): commands to :data:`FIRMWARE_TOL`, actuator commands
  exactly the integer map of its own commands; and, as a note, the same float firmware closing
  the loop.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.controllers.base import Role
from modelgen.controllers.sampled import Rig, case_controller
from modelgen.errors import ModelgenError
from modelgen.verify.experiment import ExperimentRun, case_metrics, finish_run

__all__ = [
    "C_LOOP_TOL",
    "FIRMWARE_TOL",
    "ExperimentBuilds",
    "loop_vector",
    "compare_check",
    "compare_runs",
    "firmware_checks",
    "input_conditioning",
]

#: The C loop against the Python reference, relative to each column's peak over the run: both
#: compute in double, in the same order where it matters (docs/verification.md, thesis-6.6).
C_LOOP_TOL = 1e-9
#: The float firmware's commands against the double reference along a replayed run (relative
#: to max(1, |F|)): the contract of issue 14 ("to 1e-5 in float").
FIRMWARE_TOL = 1e-5


def loop_vector(layout, plant, controller, knobs: tuple[float, float] = (1.0, 0.0)) -> np.ndarray:
    """The loop's parameter vector: the plant's values, the controller's run-time parameters
    (unused by the plant, present for the prepared struct), the disturbance knobs (amplitude,
    phase; 1, 0: the scenario's disturbance)."""
    values = controller.parameter_values()
    parts = [np.asarray(plant, dtype=float).reshape(-1)]
    parts += [
        np.asarray(values[name], dtype=float).reshape(-1)[:size]
        for name, _, size in layout.parameters
    ]
    if layout.knobs is not None:
        parts.append(np.asarray(knobs, dtype=float))
    return np.concatenate(parts)


class ExperimentBuilds:
    """A scenario's compiled experiments, by source (see the module docstring); ``compilers``
    as the verifier found them (gcc first). Without one, :attr:`available` is False."""

    def __init__(self, scenario, rig_: Rig, workdir: Path, compilers) -> None:
        self.scenario, self.rig, self.workdir = scenario, rig_, Path(workdir)
        self.compiler = next((c for c in ("gcc", "clang") if c in compilers), None)
        self._libs: dict[str, Any] = {}
        self._cases: dict[tuple, Any] = {}

    @property
    def available(self) -> bool:
        """Whether a compiler is there to build the C loop."""
        return self.compiler is not None

    def describe(self) -> str:
        """Which loop runs the cases (the report and the checks say it)."""
        if not self.available:
            return "the Python reference loop (no C compiler found)"
        return f"the compiled C loop ({self.compiler}; firmware step in double)"

    def controller(self, spec):
        """The case's controller (its kind's, designed)."""
        return case_controller(self.scenario, spec)

    def compiled(self, spec, law, real: str = "double", firmware_dir: Path | None = None):
        """The case's experiment compiled (one library per distinct source); ``firmware_dir``
        holds firmware files that replace the rendered ones (the shipped float module)."""
        from modelgen.codegen.loop.experiment import experiment_loop, render_experiment
        from modelgen.codegen.loop.experiment_runtime import compile_experiment

        if not self.available:
            raise ModelgenError(f"{self.scenario.path.name}: no C compiler for the experiment")
        mine = (spec.name, real, str(firmware_dir))
        if mine in self._cases:
            return self._cases[mine]
        ctrl = self.controller(spec)
        loop = experiment_loop(self.scenario, ctrl, law)
        source = render_experiment(self.scenario, ctrl, law, self.rig.curve, real=real, loop=loop)
        if firmware_dir is not None:
            for ext in (".h", ".c"):
                name = source.firmware_module + ext
                source.files[name] = (Path(firmware_dir) / name).read_text()
        key = hashlib.sha256(
            "\0".join(f"{k}\0{v}" for k, v in sorted(source.files.items())).encode()
        ).hexdigest()[:16]
        if key not in self._libs:
            self._libs[key] = compile_experiment(source, self.workdir / key, compiler=self.compiler)
        self._cases[mine] = (self._libs[key], loop, ctrl)
        return self._cases[mine]

    def run(
        self,
        spec,
        law,
        x0,
        *,
        seed: int | None = None,
        params=None,
        real: str = "double",
        firmware_dir: Path | None = None,
        faults=(),
    ) -> ExperimentRun:
        """One case's run on the C loop: noise seed ``seed`` (default the rig's), plant
        parameters ``params`` (default the scenario's), injected ``faults``
        (:class:`~modelgen.controllers.faults.FaultWindow` s on the law's measured states and
        actuators)."""
        from modelgen.codegen.loop.experiment_runtime import ExperimentRig, fault_windows

        lib, loop, ctrl = self.compiled(spec, law, real, firmware_dir)
        model = self.scenario.model()
        plant = self.scenario.parameter_vector(model) if params is None else params
        p = loop_vector(loop.layout, plant, ctrl)
        out = lib.simulate(
            ExperimentRig.of(self.rig, law.measured),
            p,
            law.firmware_values(),
            x0,
            self.rig.seed if seed is None else seed,
            faults=fault_windows(faults, law.measured, law.actuators),
        )
        return run_of(self.scenario, law, lib.source, out, self.rig.dt)


def _status(out, names: tuple[str, ...]) -> str:
    if out.status == "non_finite":
        return f"non-finite plant state {names[out.index]} at t = {out.t_end:.3g} s"
    return out.status


def run_of(scenario, law, source, out, dt: float) -> ExperimentRun:
    """An :class:`ExperimentRun` from a C run's rows (:class:`~modelgen.codegen.loop.
    experiment_runtime.ExperimentRows`)."""
    rows = out.rows
    n = out.n_written
    sig = {Role(name): rows["sig"][:, o : o + size] for name, o, size in source.signals}
    names = tuple(s.name for s in scenario.model().states)
    return finish_run(
        scenario,
        law,
        np.arange(n) * dt,
        rows["x"],
        rows["xdot"],
        sig,
        rows["meas"],
        rows["ctrl"],
        rows["cmd"],
        rows["act"],
        rows["thrust"],
        _status(out, names),
    )


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| relative to each column's peak |b| (columns that stay at 0: absolute)."""
    if a.size == 0:
        return 0.0
    scale = np.max(np.abs(b), axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return float(np.max(np.abs(a - b) / scale))


def _differ(a: np.ndarray, b: np.ndarray) -> int:
    """Entries that differ, NaN equal to NaN (a sensor fault's readings)."""
    return int(np.count_nonzero(~((a == b) | (np.isnan(a) & np.isnan(b)))))


def compare_runs(run: ExperimentRun, ref: ExperimentRun, dt: float) -> tuple[bool, str, dict]:
    """The C run against the Python reference run (module docstring): (passed, detail, the
    numbers for the report)."""
    same_n = len(run.t) == len(ref.t)
    m = min(len(run.t), len(ref.t))
    dev = {
        k: _rel(getattr(run, k)[:m], getattr(ref, k)[:m]) for k in ("x", "ctrl", "force", "thrust")
    }
    meas_diff = _differ(run.meas[:m], ref.meas[:m].astype(float))
    act_diff = int(np.count_nonzero(run.pulses[:m] != ref.pulses[:m]))
    ok = (
        same_n
        and run.status == ref.status
        and max(dev.values()) <= C_LOOP_TOL
        and meas_diff == 0
        and act_diff == 0
    )
    detail = (
        f"compiled C loop vs the Python reference loop over {m} samples "
        f"({m * dt:.4g} s; status {run.status} / {ref.status}): max relative "
        f"deviation of the plant state {dev['x']:.2e}, the law's state {dev['ctrl']:.2e}, its "
        f"command {dev['force']:.2e}, the thrust {dev['thrust']:.2e} (tol {C_LOOP_TOL:g}); "
        f"readings equal in {run.meas[:m].size - meas_diff} of {run.meas[:m].size}, actuator "
        f"commands equal in {run.pulses[:m].size - act_diff} of {run.pulses[:m].size}"
    )
    numbers = {"deviation": dev, "readings_differing": meas_diff, "commands_differing": act_diff}
    return ok, detail, numbers


def compare_check(env, out: dict, name: str, run: ExperimentRun, ref: ExperimentRun, builds):
    """``<case>/c_loop``: the C run against the Python reference run (module docstring)."""
    if not builds.available:
        env.report.setdefault("not_checked", []).append(
            f"{env.name} {name}: C loop against the reference loop (no C compiler)"
        )
        return []
    ok, detail, numbers = compare_runs(run, ref, builds.rig.dt)
    out["c_loop"][name] = {"passed": ok, "detail": detail, **numbers}
    return [env.check(f"{name}/c_loop", f"{name}: C loop against the reference loop", ok, detail)]


def _signals(run: ExperimentRun, source) -> np.ndarray:
    """The signal rows the firmware step read, in the driver's order."""
    by_role = {Role.REFERENCE.value: run.r, Role.REFERENCE_DOT.value: run.rd}
    return np.concatenate([by_role[name] for name, _, _ in source.signals], axis=1)


def input_conditioning(law, run: ExperimentRun) -> float:
    """How far the double reference law's commands move when only its inputs (measurements and
    signals) are rounded to float: the floor of any float firmware's deviation on this run
    (relative to max(1, |F|), as :data:`FIRMWARE_TOL`). The implicit sign-form STA, whose
    estimate is a difference quotient of the readings inside its band, has the largest."""
    by_role = {Role.REFERENCE: run.r, Role.REFERENCE_DOT: run.rd}
    f32 = lambda v: np.asarray(v, dtype=np.float32).astype(float)  # noqa: E731
    # the run's own commands are the law's on the exact inputs (the C loop matches the
    # reference loop to C_LOOP_TOL): only the rounded-input pass is stepped here
    state, fb = law.init(), np.empty_like(run.force)
    for k in range(len(run.t)):
        state, fb[k], _ = law.step(state, f32(run.meas[k]),
                                   *(f32(by_role[r][k]) for r in law.signals))  # fmt: skip
    return float(np.max(np.abs(run.force - fb) / np.maximum(1.0, np.abs(run.force))))


def _replay(lib, law, run: ExperimentRun, builds) -> tuple[bool, str, dict]:
    """One run replayed through the float firmware: (passed, detail, numbers)."""
    from modelgen.codegen.loop.experiment_runtime import ExperimentRig

    rig_ = ExperimentRig.of(builds.rig, law.measured, len(run.t))
    p = np.zeros(lib.source.n_p)
    got = lib.replay(rig_, p, law.firmware_values(), run.meas, _signals(run, lib.source))
    forces, pulses = got["cmd"], got["act"].astype(np.int64)
    dev = float(np.max(np.abs(forces - run.force) / np.maximum(1.0, np.abs(run.force))))
    own = law.actuator_commands(forces.astype(np.float32), np.float32)
    exact = bool(np.array_equal(pulses, own))
    diff = np.abs(pulses - run.pulses)
    # the contract, unless the law itself moves more under float-rounded inputs: then twice
    # that floor (rounding inside the firmware's arithmetic adds about as much again)
    floor = input_conditioning(law, run)
    tol = max(FIRMWARE_TOL, 2.0 * floor)
    ok = dev <= tol and exact and int(diff.max()) <= 1
    detail = (
        f"max force deviation {dev:.2e} (tol {tol:.3g}: max({FIRMWARE_TOL:g}, 2 x the double "
        f"law's own deviation under float-rounded inputs, {floor:.2e})); pulses "
        f"{'equal' if exact else 'NOT equal'} to the integer map of the firmware's "
        f"forces; {int(np.count_nonzero(diff))} of {diff.size} differ from the double "
        f"reference's (by at most {int(diff.max())} us: a half-microsecond tie)"
    )
    return ok, detail, {"deviation": dev, "input_floor": floor, "tolerance": tol,
                        "pulses_differing": int(np.count_nonzero(diff))}  # fmt: skip


def _stale(env) -> list[str]:
    from modelgen.codegen.firmware import render_firmware

    gen = Path(env.gen_dir)
    return [
        rel
        for rel, text in render_firmware().items()
        if not (gen / rel).is_file() or (gen / rel).read_text() != text
    ]


def _in_loop(builds, spec, law, run: ExperimentRun, fw_dir: Path, x0) -> dict[str, Any]:
    """The shipped float firmware closing the loop (a note, not a check): how far its run
    goes from the double one."""
    flt = builds.run(spec, law, x0, real="float", firmware_dir=fw_dir)
    m = min(len(flt.t), len(run.t))
    changed = np.flatnonzero(np.any(flt.pulses[:m] != run.pulses[:m], axis=1))
    mf, md = case_metrics(flt, builds.rig, law), case_metrics(run, builds.rig, law)
    return {
        "samples_with_other_pulses": int(changed.size),
        "first_at_s": float(flt.t[changed[0]]) if changed.size else None,
        "rms_error": {a: [md[f"rms_error_{a}"], mf[f"rms_error_{a}"]] for a in law.active},
    }


def firmware_checks(scenario, env, rig_: Rig, runs: dict, laws: dict, out: dict, builds) -> list:
    """Every case's run replayed through the shipped firmware (module docstring)."""
    from modelgen.codegen.firmware import FIRMWARE_DIR, firmware_build

    build = firmware_build(scenario)
    if build is None:
        return []
    fw_dir = Path(env.gen_dir) / FIRMWARE_DIR / build.module
    if not builds.available or not (fw_dir / f"{build.module}.c").is_file():
        why = "no C compiler found" if not builds.available else f"{fw_dir} missing"
        env.report.setdefault("not_checked", []).append(f"{scenario.name} firmware replay ({why})")
        return []
    stale = _stale(env)
    checks = [
        env.check(
            "firmware/up_to_date",
            "generated firmware up to date",
            not stale,
            f"stale: {', '.join(stale)} (run modelgen build)"
            if stale
            else f"{FIRMWARE_DIR}/{build.module} matches what modelgen build renders",
        )
    ]
    out["firmware"] = {}
    if stale:  # the shipped files are not what the scenario's law renders: nothing to replay
        env.report.setdefault("not_checked", []).append(
            f"{scenario.name} firmware replay (the generated firmware is stale)"
        )
        return checks
    for spec in scenario.cases:
        law, run = laws[spec.name], runs[spec.name]
        lib, _, _ = builds.compiled(spec, law, "float", fw_dir)
        ok, detail, numbers = _replay(lib, law, run, builds)
        x0 = np.array(spec.x0) if spec.x0 is not None else scenario.x0
        out["firmware"][spec.name] = {
            "passed": ok,
            "detail": detail,
            **numbers,
            "in_loop": _in_loop(builds, spec, law, run, fw_dir, x0),
        }
        checks.append(
            env.check(
                f"{spec.name}/firmware", f"{spec.name}: generated firmware replay", ok, detail
            )
        )
    return checks
