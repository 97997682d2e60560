"""The backends phase: the plant, the reference and every case as symbolic, numpy and C code."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from modelgen.codegen.integrators import DEFAULT_INTEGRATOR
from modelgen.verify.checks import Check
from modelgen.verify.equivalence_phase import (
    committed_controllers,
    float_build_check,
    manifest_check,
    summarise,
)
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["Backends"]


class Backends:
    """The plant, the reference generator and every case in three forms: the symbolic
    reference, generated numpy, generated C. Leaves ``env.made["plants"]`` (``reference``,
    ``numpy``, ``c`` and ``references``, the reference generator's) and
    ``env.made["backends"]`` (``{form: {case: backend}}``) for the simulation."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The checks of the code rendered here (reference generator, uncommitted modules) and
        of the committed modules the cases run."""
        from modelgen.verify import closed_loop as cl

        env.say(f"{env.name}: generating controller code")
        srcdir = (
            env.report_dir / "generated" if env.report_dir else env.workdir / "scenario-src"
        ) / env.name
        srcdir.mkdir(parents=True, exist_ok=True)
        plants = _plant_backends(env, setup, srcdir)
        references, checks = _reference_backends(env, setup, srcdir)
        plants["references"] = references
        committed = committed_controllers(env.gen_dir)
        backends: dict[str, dict[str, Any]] = {"reference": {}, "numpy": {}, "c": {}}
        loaded: dict[str, tuple[Any, Any, Path]] = {}
        for case in setup.cases:
            if case.name in setup.skipped:
                continue
            if case.module not in loaded:
                loaded[case.module], more = _load_module(env, setup, case, srcdir, committed)
                checks += more
            npb, cb, src = loaded[case.module]
            if case.module in committed:
                checks.append(_module_matches(env, case, committed[case.module]))
            env.out["cases"][case.name]["source"] = {
                "module": src.name,
                "committed": case.module in committed,
                "path": str(src),
            }
            backends["reference"][case.name] = cl.ReferenceBackend(case.functions)
            backends["numpy"][case.name] = npb
            if cb is not None:
                backends["c"][case.name] = cb
        env.made["plants"], env.made["backends"] = plants, backends
        return checks


def _load_module(
    env: ScenarioEnv, setup, case, srcdir: Path, committed: dict
) -> tuple[tuple[Any, Any, Path], list[Check]]:
    """A case's module as (numpy backend, C backend or None, its folder), and the checks of
    finding it."""
    from modelgen.codegen.backends.numpy import load_numpy_module
    from modelgen.codegen.compile import compile_c_module
    from modelgen.verify import closed_loop as cl

    src, checks = _module_source(env, setup, case, srcdir, committed)
    name = src.name  # the module's folder: its own, or a committed twin's
    npb = cl.NumpyBackend(load_numpy_module(src / f"{name}.py"))
    cb = None
    if env.compilers:
        cb = cl.CBackend(
            compile_c_module(
                src, name, case.functions, env.workdir / "sim" / name, compiler=env.compilers[0]
            )
        )
    return (npb, cb, src), checks


def _plant_backends(env: ScenarioEnv, setup, srcdir: Path) -> dict[str, Any]:
    """The plant's reference, numpy and (with a compiler) C backends: the committed module,
    else one rendered here."""
    from modelgen.codegen.backends.numpy import load_numpy_module
    from modelgen.codegen.build import render_model
    from modelgen.codegen.compile import compile_c_module
    from modelgen.codegen.standard import model_functions
    from modelgen.verify import closed_loop as cl

    model = setup.model
    # the output function only where the model measures something (controllers may read y)
    plant_fns = model_functions(model, ("rhs", "output") if model.outputs else ("rhs",))
    plant_dir = env.gen_dir / model.name
    if not (plant_dir / f"{model.name}.c").is_file():
        plant_dir = srcdir / "plant"
        plant_dir.mkdir(parents=True, exist_ok=True)
        for rel, text in render_model(model).files.items():
            (plant_dir / Path(rel).name).write_text(text)
        setup.notes.append(f"plant code rendered on the fly (no {model.name} in {env.gen_dir})")
    plants = {
        "reference": cl.ReferenceBackend(plant_fns),
        "numpy": cl.NumpyBackend(load_numpy_module(plant_dir / f"{model.name}.py")),
    }
    if env.compilers:
        plants["c"] = cl.CBackend(
            compile_c_module(
                plant_dir, model.name, plant_fns, env.workdir / "plant", compiler=env.compilers[0]
            )
        )
    return plants


def _reference_backends(
    env: ScenarioEnv, setup, srcdir: Path
) -> tuple[dict[str, Any], list[Check]]:
    """The scenario's reference generator (x_ref' = s(x_ref), or r(t) with its derivatives)
    generated like everything else, checked against its symbolic definition; the closed loops
    of generated code run it."""
    from modelgen.codegen.backends.numpy import load_numpy_module
    from modelgen.codegen.build import render_functions
    from modelgen.codegen.compile import compile_c_module
    from modelgen.controllers.scenario import module_name
    from modelgen.verify import closed_loop as cl
    from modelgen.verify.equivalence import check_module

    fns = setup.reference.functions
    module = module_name(env.name, "reference")
    src = srcdir / module
    src.mkdir(parents=True, exist_ok=True)
    origin = f"the reference of scenario {env.name}"
    for fname, text in render_functions(module, fns, origin).items():
        (src / fname).write_text(text)
    checks: list[Check] = []
    res = check_module(
        src,
        module,
        fns,
        env.workdir / module,
        compilers=env.compilers,
        numpy_module=src / f"{module}.py",
    )
    summarise(res, "reference", checks)
    env.report.setdefault("equivalence", []).extend(r.to_dict() for r in res)
    out: dict[str, Any] = {"numpy": cl.NumpyBackend(load_numpy_module(src / f"{module}.py"))}
    if env.compilers:
        out["c"] = cl.CBackend(
            compile_c_module(
                src, module, fns, env.workdir / "sim" / module, compiler=env.compilers[0]
            )
        )
    return out, checks


def _module_source(
    env: ScenarioEnv, setup, case, srcdir: Path, committed: dict
) -> tuple[Path, list[Check]]:
    """Where the case's generated module is: the committed one (its hash must match the
    case's functions) or one rendered here and checked against the symbolic reference."""
    from modelgen.codegen.controllers import CONTROLLERS_DIR, build_targets

    module, checks = case.module, []
    twin = None if module in committed else _committed_twin(case, committed)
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
    """A case's module rendered into ``src`` and checked there like a committed one: C and
    numpy against the symbolic reference, its ``*_step``, its float build."""
    from modelgen.codegen.backends.c import CConfig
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
        compilers=env.compilers,
        numpy_module=src / f"{module}.py",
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
            env.compilers,
            env.workdir / module,
            f"{env.name}/{case.name}/step",
        )
    if env.float_builds and env.compilers:
        float_build_check(
            render_controller(case.recipe, CConfig(precision="float")).files,
            env.workdir / "float-src" / module,
            module,
            case.functions,
            env.workdir / "float" / module,
            env.compilers,
            "controller float build",
            checks,
            env.report["equivalence"],
        )
    return checks


def _committed_twin(case, committed: dict) -> str | None:
    """A committed module whose input hash equals the case's functions' (an on-the-fly
    copy of it would be generated and checked again for nothing), else None."""
    from modelgen.codegen.controllers import module_input_hash

    for name, entry in sorted(committed.items()):
        integrator = entry.get("integrator", DEFAULT_INTEGRATOR)
        if entry.get("input_hash") == module_input_hash(
            case.functions, case.controller, integrator
        ):
            return name
    return None


def _module_matches(env: ScenarioEnv, case, entry: dict) -> Check:
    """A committed module serves a case only if it generates the case's functions."""
    from modelgen.codegen.controllers import CONTROLLERS_DIR, module_input_hash

    integrator = entry.get("integrator", DEFAULT_INTEGRATOR)
    same = entry.get("input_hash") == module_input_hash(case.functions, case.controller, integrator)
    return env.check(
        f"{case.name}/module",
        f"{case.name}: committed module {CONTROLLERS_DIR}/{case.module} generates this case",
        same,
        "its input hash matches the case's functions"
        if same
        else "its input hash differs from the case's functions (run `modelgen build`; "
        "cases sharing a module must generate the same functions)",
    )
