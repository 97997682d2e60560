"""The equivalence phase: generated models and controllers against their symbolic references."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from modelgen.codegen.integrators import DEFAULT_INTEGRATOR
from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.options import Progress

__all__ = [
    "DEFAULT_COMPILERS",
    "available_compilers",
    "summarise",
    "verify_generated",
    "float_build_check",
    "manifest_check",
    "committed_controllers",
    "verify_controllers",
]

DEFAULT_COMPILERS = ("gcc", "clang")


def available_compilers(
    names: Sequence[str] | None, checks: list[Check], not_checked: list[str]
) -> list[str]:
    """The compilers found. A default one that is missing is listed as "not checked"; a
    missing compiler the user named, or none found at all, is a failed check."""
    from modelgen.codegen.compile import find_compiler

    explicit = names is not None
    found = []
    for cc in names if explicit else DEFAULT_COMPILERS:
        if find_compiler(cc) is not None:
            found.append(cc)
        elif explicit:
            checks.append(
                Check(
                    f"compiler/{cc}",
                    f"compiler {cc}",
                    False,
                    f"C compiler {cc!r} (named with --compiler) not found on this "
                    "machine: generated C not checked with it",
                )
            )
        else:
            not_checked.append(f"generated C with {cc} (compiler not found)")
    if not found and not explicit:
        checks.append(
            Check(
                "compiler/any",
                "a C compiler",
                False,
                f"none of {', '.join(DEFAULT_COMPILERS)} found: generated C not checked at all",
            )
        )
    return found


def summarise(results, label: str, checks: list[Check]) -> None:
    """One check per (module, function, implementation) result."""
    for r in results:
        name = f"equivalence {label} {r.module}.{r.function} [{r.implementation}, {r.precision}]"
        cid = (
            f"equivalence/{label.replace(' ', '_')}/{r.module}.{r.function}/"
            f"{r.implementation}/{r.precision}"
        )
        if r.message:
            checks.append(Check(cid, name, False, r.message))
            continue
        detail = (
            f"worst scaled error {r.worst_error:.2e} <= {r.tolerance:.0e} over {r.points} "
            f"output-points"
            if r.passed
            else f"worst scaled error {r.worst_error:.2e} > {r.tolerance:.0e}"
        )
        if r.worst_input:
            detail += (
                f" (raw {r.worst_raw_error:.2e}, kappa {r.worst_condition:.3g}, output "
                f"{r.worst_output}, at {json.dumps(r.worst_input)})"
            )
        if r.singular_points:
            detail += f"; {r.singular_points} singular point(s) skipped"
        checks.append(Check(cid, name, r.passed, detail))


def verify_generated(
    gen_dir: Path,
    workdir: Path,
    compilers: list[str],
    float_builds: bool,
    checks: list[Check],
    report: dict,
    say: Progress,
    references: Sequence = (),
) -> None:
    """The generated models of ``gen_dir``'s manifest: their files, up to date, C and numpy
    against the symbolic reference (the catalog's model, or one of ``references`` by name),
    and a float build rendered in memory."""
    from modelgen.codegen.build import MANIFEST

    manifest_path = gen_dir / MANIFEST
    models = _manifest_models(gen_dir, manifest_path, checks)
    if models is None:
        return
    named = {m.name: m for m in references}
    for name in sorted(set(named) - set(models)):
        checks.append(
            Check(
                f"generated/{name}/present",
                f"generated {name}: present",
                False,
                f"--model {name} is not among the generated models of {manifest_path}",
            )
        )
    results_json = report.setdefault("equivalence", [])
    for name, entry in sorted(models.items()):
        say(f"equivalence: {name}")
        _verify_model(
            gen_dir, workdir, name, entry, named, compilers, float_builds, checks, results_json
        )


def _manifest_models(gen_dir: Path, manifest_path: Path, checks: list[Check]) -> dict | None:
    """The manifest's ``models`` with the "generated code present" check; None when there is
    no readable manifest."""
    from modelgen.codegen.build import MANIFEST

    if not manifest_path.is_file():
        checks.append(
            Check(
                "generated/present",
                "generated code present",
                False,
                f"no {MANIFEST} in {gen_dir}: nothing generated to verify (run `modelgen build`)",
            )
        )
        return None
    try:
        manifest = json.loads(manifest_path.read_text())
    except ValueError as err:
        checks.append(
            Check(
                "generated/present",
                "generated code present",
                False,
                f"{manifest_path}: invalid JSON ({err})",
            )
        )
        return None
    models = manifest.get("models", {})
    checks.append(
        Check(
            "generated/present",
            "generated code present",
            bool(models),
            f"{len(models)} model(s) in {manifest_path}",
        )
    )
    return models


def _model_reference(gen_dir: Path, name: str, entry: dict, named: dict, checks: list[Check]):
    """A generated model's files against the manifest, then its symbolic reference (None,
    and a failed check, when there is none) and whether the generated code is up to date."""
    from modelgen.model.catalog import get_model, model_names

    # 1. the files are those the manifest lists (a hand edit changes the hash)
    checks.append(manifest_check(gen_dir, name, entry))
    if name not in named and name not in model_names():
        checks.append(
            Check(
                f"generated/{name}/reference",
                f"generated {name}: symbolic reference",
                False,
                f"model {name!r} is not in the catalog: give its spec or vehicle "
                "file with --model FILE.toml[#MODEL] to check it against its "
                "symbolic reference",
            )
        )
        return None
    model = named[name] if name in named else get_model(name)
    if entry.get("input_hash") != model.content_hash:
        checks.append(
            Check(
                f"generated/{name}/up_to_date",
                f"generated {name}: up to date",
                False,
                "input hash in the manifest differs from the model's "
                "content hash: generated/ is stale (run `modelgen build`)",
            )
        )
    return model


def _verify_model(
    gen_dir: Path,
    workdir: Path,
    name: str,
    entry: dict,
    named: dict,
    compilers: list[str],
    float_builds: bool,
    checks: list[Check],
    results_json: list,
) -> None:
    """One generated model of the manifest (see :func:`verify_generated`)."""
    from modelgen.codegen.backends.c import CConfig
    from modelgen.codegen.build import render_model
    from modelgen.codegen.standard import STANDARD_FUNCTIONS, model_functions
    from modelgen.verify.equivalence import check_module

    model = _model_reference(gen_dir, name, entry, named, checks)
    if model is None:
        return
    precision = entry.get("precision", "double")
    names = [f for f in STANDARD_FUNCTIONS if f != "rhs_jac_u" or model.inputs]
    fns = model_functions(model, names)
    pvals = _parameter_values(model)
    res = check_module(
        gen_dir / name,
        name,
        fns,
        workdir / "generated" / name,
        model=model,
        precision=precision,
        compilers=compilers,
        parameter_values=pvals,
        numpy_module=gen_dir / name / f"{name}.py",
    )
    summarise(res, "generated", checks)
    results_json += [r.to_dict() for r in res]
    if float_builds and precision == "double" and compilers:
        float_build_check(
            render_model(model, CConfig(precision="float")).files,
            workdir / "float" / name,
            name,
            fns,
            workdir / "float-build" / name,
            compilers,
            "float build",
            checks,
            results_json,
            model=model,
            parameter_values=pvals,
        )


def float_build_check(
    files: dict[str, str],
    fdir: Path,
    module: str,
    fns,
    workdir: Path,
    compilers: list[str],
    label: str,
    checks: list[Check],
    results_json: list,
    **reference,
) -> None:
    """Write the C files of a float rendering into ``fdir`` and check them with the first
    compiler (float builds exist only as C; their numpy twin is the double module)."""
    from modelgen.verify.equivalence import check_module

    fdir.mkdir(parents=True, exist_ok=True)
    for rel, text in files.items():
        if rel.endswith((".c", ".h")):
            (fdir / Path(rel).name).write_text(text)
    res = check_module(
        fdir, module, fns, workdir, precision="float", compilers=compilers[:1], **reference
    )
    summarise(res, label, checks)
    results_json += [r.to_dict() for r in res]


def manifest_check(gen_dir: Path, name: str, entry: dict) -> Check:
    """The files of one manifest entry exist and carry the manifest's SHA-256."""
    import hashlib

    bad = []
    for rel, sha in entry.get("files", {}).items():
        path = gen_dir / rel
        if not path.is_file():
            bad.append(f"{rel} missing")
        elif hashlib.sha256(path.read_bytes()).hexdigest() != sha:
            bad.append(f"{rel} differs from the manifest hash (edited by hand?)")
    return Check(
        f"generated/{name}/files",
        f"generated {name}: files match manifest",
        not bad,
        "; ".join(bad) or f"{len(entry.get('files', {}))} files",
    )


def committed_controllers(gen_dir: Path) -> dict[str, dict]:
    """The ``controllers`` section of ``gen_dir/manifest.json`` (empty when absent)."""
    from modelgen.codegen.build import MANIFEST

    try:
        return dict(json.loads((gen_dir / MANIFEST).read_text()).get("controllers", {}))
    except (OSError, ValueError, AttributeError):
        return {}


def verify_controllers(
    gen_dir: Path,
    workdir: Path,
    compilers: list[str],
    float_builds: bool,
    checks: list[Check],
    report: dict,
    say: Progress,
) -> None:
    """The committed controller modules: manifest hashes, up to date, C and numpy against the
    symbolic reference (double, and a float build rendered in memory), and their ``*_step``."""
    results_json = report.setdefault("equivalence", [])
    for name, entry in sorted(committed_controllers(gen_dir).items()):
        say(f"equivalence: controller {name}")
        _verify_controller(
            gen_dir, workdir, name, entry, compilers, float_builds, checks, results_json
        )


def _controller_reference(name: str, entry: dict, label: str, checks: list[Check]):
    """The recipe and functions a committed controller's manifest entry names; None (and a
    failed check) when its recipe is unusable."""
    from modelgen.codegen.controllers import controller_functions, recipe_for

    try:
        recipe = recipe_for(**entry.get("recipe", {}))
        if recipe.module != name:
            raise ModelgenError(f"it names module {recipe.module!r}")
        return recipe, controller_functions(recipe)
    except (ModelgenError, TypeError) as err:
        checks.append(
            Check(
                f"generated/{label}/reference",
                f"generated {label}: symbolic reference",
                False,
                f"manifest recipe {entry.get('recipe')!r} unusable: {err}",
            )
        )
        return None


def _up_to_date(entry: dict, label: str, recipe, fns, ctrl, integrator: str) -> Check:
    """A committed controller's manifest input hash against its functions' and its step's
    integrator and fault policy (the recipe's scenario's ``[faults]`` numbers)."""
    from modelgen.codegen.controllers import module_input_hash, recipe_policy

    policy = recipe_policy(recipe)
    fresh = entry.get("input_hash") == module_input_hash(fns, ctrl, integrator, policy)
    return Check(
        f"generated/{label}/up_to_date",
        f"generated {label}: up to date",
        fresh,
        "input hash matches the controller's functions"
        if fresh
        else "input hash in the manifest differs from the controller's functions:"
        " generated/ is stale (run `modelgen build`)",
    )


def _verify_controller(
    gen_dir: Path,
    workdir: Path,
    name: str,
    entry: dict,
    compilers: list[str],
    float_builds: bool,
    checks: list[Check],
    results_json: list,
) -> None:
    """One committed controller module (see :func:`verify_controllers`)."""
    from modelgen.codegen.controllers import CONTROLLERS_DIR, controller_structure
    from modelgen.verify.equivalence import check_module
    from modelgen.verify.stepping import check_steps

    label = f"{CONTROLLERS_DIR}/{name}"
    checks.append(manifest_check(gen_dir, label, entry))
    cid = f"generated/{label}"
    reference = _controller_reference(name, entry, label, checks)
    if reference is None:
        return
    recipe, fns = reference
    integrator = entry.get("integrator", DEFAULT_INTEGRATOR)
    ctrl = controller_structure(recipe)
    checks.append(_up_to_date(entry, label, recipe, fns, ctrl, integrator))
    precision = entry.get("precision", "double")
    src = gen_dir / CONTROLLERS_DIR / name
    res = check_module(
        src,
        name,
        fns,
        workdir / "generated" / CONTROLLERS_DIR / name,
        precision=precision,
        compilers=compilers,
        numpy_module=src / f"{name}.py",
    )
    summarise(res, "generated controller", checks)
    results_json += [r.to_dict() for r in res]
    if ctrl.state_blocks:
        checks += check_steps(
            src,
            name,
            ctrl,
            fns,
            integrator,
            compilers,
            workdir / "generated" / CONTROLLERS_DIR / name,
            f"{cid}/step",
            precision,
        )
    if float_builds and precision == "double" and compilers:
        _controller_float_build(recipe, integrator, name, fns, workdir, compilers, checks,
                                results_json)  # fmt: skip


def _controller_float_build(recipe, integrator: str, name: str, fns, workdir: Path,
                            compilers: list[str], checks: list[Check],
                            results_json: list) -> None:  # fmt: skip
    """A committed controller's float build, rendered in memory and checked."""
    from modelgen.codegen.backends.c import CConfig
    from modelgen.codegen.build import render_controller
    from modelgen.codegen.controllers import CONTROLLERS_DIR

    float_config = CConfig(precision="float", integrator=integrator)
    float_build_check(
        render_controller(recipe, float_config).files,
        workdir / "float" / CONTROLLERS_DIR / name,
        name,
        fns,
        workdir / "float-build" / CONTROLLERS_DIR / name,
        compilers,
        "controller float build",
        checks,
        results_json,
    )


def _parameter_values(model) -> dict[str, float] | None:
    if not model.parameters or not model.default_parameter_set:
        return None
    import warnings

    from modelgen.model.params import load_parameter_set

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        values = load_parameter_set(model.default_parameter_set).values
    return {str(k): float(v) for k, v in values.items()}
