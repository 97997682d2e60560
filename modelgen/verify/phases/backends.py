"""The backends phase: the plant, the reference and every case as symbolic, numpy and C code."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from modelgen.codegen.backends import loop_backends
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR
from modelgen.verify.checks import Check
from modelgen.verify.equivalence_phase import (
    committed_controllers,
    manifest_check,
    summarise,
)
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["Backends"]


class Backends:
    """Every case's controller module (the committed one, or one rendered here and checked like
    a committed one) and every simulated case's closed loop, generated once
    (:mod:`modelgen.codegen.loop`) and loaded every way: the symbolic loop on CasADi (the
    mathematics) and each registered backend that runs closed loops (the generated numpy
    module, the generated C with its driver). Leaves ``env.made["loops"]`` (``{case:
    {"reference" | backend name: LoopBackend}}``) for the simulation."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The checks of the modules the cases use (their files, up to date, or rendered and
        checked here)."""
        from modelgen.verify import closed_loop as cl

        env.say(f"{env.name}: generating controller code")
        srcdir = (
            env.report_dir / "generated" if env.report_dir else env.workdir / "scenario-src"
        ) / env.name
        srcdir.mkdir(parents=True, exist_ok=True)
        committed = committed_controllers(env.gen_dir)
        checks: list[Check] = []
        sources: dict[str, Path] = {}
        loops: dict[str, dict[str, Any]] = {}
        compiler = env.compilers[0] if env.compilers else None
        for case in setup.cases:
            if case.name in setup.skipped:
                continue
            if case.module not in sources:
                sources[case.module], more = _module_source(env, setup, case, srcdir, committed)
                checks += more
            if case.module in committed:
                checks.append(_module_matches(env, setup, case, committed[case.module]))
            src = sources[case.module]
            env.out["cases"][case.name]["source"] = {
                "module": src.name,
                "committed": case.module in committed,
                "path": str(src),
            }
            env.say(f"{env.name}: generating the closed loop of {case.name}")
            loops[case.name] = cl.loop_backends(setup, case, env.workdir / "loops", compiler)
            layout = cl.case_loop(setup, case).layout
            env.out["cases"][case.name]["loop"] = {
                "module": cl.loop_module_name(case),
                "z": list(layout.z_names),
                "p": list(layout.p_names),
            }
        env.made["loops"] = loops
        return checks


def _module_source(
    env: ScenarioEnv, setup, case, srcdir: Path, committed: dict
) -> tuple[Path, list[Check]]:
    """Where the case's generated module is: the committed one (its hash must match the
    case's functions) or one rendered here and checked against the symbolic reference."""
    from modelgen.codegen.controllers import CONTROLLERS_DIR, build_targets

    module, checks = case.module, []
    twin = None if module in committed else _committed_twin(setup, case, committed)
    if twin is not None:  # another scenario's committed module generates these functions
        setup.notes.append(
            f"{case.name}: runs committed module {twin} (the same functions, "
            "checked by the equivalence phase)"
        )
        module = twin
    if module in committed:
        bad = manifest_check(env.gen_dir, f"{CONTROLLERS_DIR}/{module}", committed[module])
        if not bad.passed:
            checks.append(env.check(f"{case.name}/module_files", bad.name, False, bad.detail))
        return env.gen_dir / CONTROLLERS_DIR / module, checks
    if case.spec.build and module in build_targets():
        checks.append(
            env.check(
                f"{case.name}/module_committed",
                f"committed {CONTROLLERS_DIR}/{module} present",
                False,
                f"{env.gen_dir} has no {CONTROLLERS_DIR}/{module} in its manifest "
                "although `modelgen build` generates it: the closed loops ran a "
                "copy rendered on the fly (run `modelgen build`)",
            )
        )
    src = srcdir / module
    checks += _render_module(env, setup, case, module, src)
    return src, checks


def _render_module(env: ScenarioEnv, setup, case, module: str, src: Path) -> list[Check]:
    """A case's module rendered into ``src`` and checked there: C and numpy against the
    symbolic reference and its ``*_step``, with the first compiler. It is not shipped (the
    build does not generate it) nor simulated (the case's closed loop is its generated loop):
    what the build ships is checked with every compiler and in float by the equivalence
    phase."""
    from modelgen.codegen.build import render_controller
    from modelgen.verify.equivalence import check_module
    from modelgen.verify.stepping import check_steps

    checks: list[Check] = []
    src.mkdir(parents=True, exist_ok=True)
    for rel, text in render_controller(case.recipe).files.items():
        (src / Path(rel).name).write_text(text)
    setup.notes.append(
        f"{case.name}: module {module} is not in the committed build; generated "
        f"into {src} and checked there"
    )
    res = check_module(
        src,
        module,
        case.functions,
        env.workdir / module,
        compilers=env.compilers[:1],
        backends=loop_backends(),
    )
    summarise(res, "controller", checks)
    env.report.setdefault("equivalence", []).extend(r.to_dict() for r in res)
    if case.controller.state_blocks:
        checks += check_steps(
            src,
            module,
            case.controller,
            case.functions,
            DEFAULT_INTEGRATOR,
            env.compilers[:1],
            env.workdir / module,
            f"{env.name}/{case.name}/step",
        )
    return checks


def _case_hash(setup, case, integrator: str) -> str:
    """The input hash a module generating this case has: its functions, and its step's
    integrator and fault policy (the scenario's ``[faults]`` numbers)."""
    from modelgen.codegen.controllers import module_input_hash

    policy = case.controller.fault_policy(setup.scenario.faults)
    return module_input_hash(case.functions, case.controller, integrator, policy)


def _committed_twin(setup, case, committed: dict) -> str | None:
    """A committed module whose input hash equals the case's functions' (an on-the-fly
    copy of it would be generated and checked again for nothing), else None."""
    for name, entry in sorted(committed.items()):
        integrator = entry.get("integrator", DEFAULT_INTEGRATOR)
        if entry.get("input_hash") == _case_hash(setup, case, integrator):
            return name
    return None


def _module_matches(env: ScenarioEnv, setup, case, entry: dict) -> Check:
    """A committed module serves a case only if it generates the case's functions."""
    from modelgen.codegen.controllers import CONTROLLERS_DIR

    integrator = entry.get("integrator", DEFAULT_INTEGRATOR)
    same = entry.get("input_hash") == _case_hash(setup, case, integrator)
    return env.check(
        f"{case.name}/module",
        f"{case.name}: committed module {CONTROLLERS_DIR}/{case.module} generates this case",
        same,
        "its input hash matches the case's functions"
        if same
        else "its input hash differs from the case's functions (run `modelgen build`; "
        "cases sharing a module must generate the same functions)",
    )
