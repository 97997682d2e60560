"""The equivalence phase: generated models and controllers against their symbolic references."""

from __future__ import annotations

import json
from collections.abc import Collection, Sequence
from pathlib import Path

from modelgen.codegen.backends import get_backend, written_backends
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR
from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.options import Progress

__all__ = [
    "DEFAULT_COMPILERS",
    "available_compilers",
    "summarise",
    "verify_generated",
    "build_missing",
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


def checkable_backends(
    folder: Path, module: str, functions: Sequence[str], not_checked: list[str]
) -> tuple[str, ...]:
    """The backends written for ``module`` that this machine can run. One whose tool is missing
    (Octave, for the ``.m`` files) is listed as "not checked", as a missing default compiler
    is: a plain ``modelgen verify`` does not demand every backend's tool."""
    runnable = []
    for name in written_backends(folder, module, functions):
        tool = get_backend(name).tool
        reason = tool.missing() if tool is not None else None
        if reason is None:
            runnable.append(name)
        elif (note := f"generated {name} code: {reason}") not in not_checked:
            not_checked.append(note)
    return tuple(runnable)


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
    only: Collection[str] | None = None,
) -> None:
    """The generated models of ``gen_dir``'s manifest (those named in ``only``, when given):
    their files, up to date, C and numpy against the symbolic reference (one of
    ``references`` by name, the catalog's model, or the file the manifest records), and a
    float build rendered in memory."""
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
        if only is not None and name not in only:
            continue
        say(f"equivalence: {name}")
        _verify_model(
            gen_dir, workdir, name, entry, named, compilers, float_builds, checks, results_json,
            report.setdefault("not_checked", []),
        )


def build_missing(specs: Sequence[str], references: Sequence, gen_dir: Path, workdir: Path,
                  say: Progress) -> tuple[Path | None, set[str]]:  # fmt: skip
    """Build the named models (``specs``, the ``--model`` arguments, and their loaded
    ``references``) that ``gen_dir``'s manifest does not hold into a folder of ``workdir``, as
    ``modelgen build --model`` would: that folder (None when nothing was missing) and the
    names built. Without ``specs`` (a caller that loaded the references itself) nothing is
    built: a missing one is then a failed check of :func:`verify_generated`."""
    from modelgen.codegen.build import BuildOptions, run_build
    from modelgen.codegen.manifest import read_manifest

    if not specs:
        return None, set()
    present = set((read_manifest(gen_dir) or {}).get("models", {}))
    missing = [(spec, ref.name) for spec, ref in zip(specs, references, strict=True)
               if ref.name not in present]  # fmt: skip
    if not missing:
        return None, set()
    out = workdir / "built"
    names = sorted({name for _, name in missing})
    say(f"building {', '.join(names)} (not in {gen_dir})")
    run_build(BuildOptions(out_dir=out, models=tuple(spec for spec, _ in missing), jobs=1),
              lambda model, stage: say(f"building {model}: {stage}"))  # fmt: skip
    return out, set(names)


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
    and a failed check, when there is none) and whether the generated code is up to date.
    The reference is the one named with ``--model``, else the catalog's, else the file the
    manifest's ``source`` records (:func:`_source_reference`)."""
    from modelgen.model.catalog import get_model, model_names

    # 1. the files are those the manifest lists (a hand edit changes the hash)
    checks.append(manifest_check(gen_dir, name, entry))
    if name in named:
        model = named[name]
    elif name in model_names():
        model = get_model(name)
    else:
        model = _source_reference(gen_dir, name, entry, checks)
        if model is None:
            return None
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


def _source_reference(gen_dir: Path, name: str, entry: dict, checks: list[Check]):
    """The model ``name`` of the spec or vehicle file the manifest entry records (``source``,
    ``source_sha256``: :func:`~modelgen.codegen.manifest.source_entry`), with a check that the
    file is the one it was built from; None and a failed check when there is no such file."""
    import hashlib

    from modelgen.codegen.manifest import source_path
    from modelgen.model.catalog import load_model
    from modelgen.model.vehicle import is_vehicle_file

    cid, label = f"generated/{name}/reference", f"generated {name}: symbolic reference"
    path = source_path(gen_dir, entry)
    if path is None or not path.is_file():
        why = ("its manifest entry names no source file" if path is None
               else f"its source {entry['source']!r} (relative to {gen_dir}) is not a file")
        checks.append(Check(cid, label, False, f"model {name!r} is not in the catalog and {why}:"
                            " give its spec or vehicle file with --model FILE.toml[#MODEL]"))
        return None
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    same = digest == entry.get("source_sha256")
    checks.append(Check(f"generated/{name}/source", f"generated {name}: source file", same,
                        f"{path}: " + ("the file it was built from" if same else
                                       "changed since the build (its SHA-256 differs): "
                                       "run `modelgen build` again")))
    spec = f"{path}#{name}" if is_vehicle_file(path) else str(path)
    try:
        return load_model(spec)
    except ModelgenError as err:
        checks.append(Check(cid, label, False, f"{path}: {err}"))
        return None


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
    not_checked: list[str],
) -> None:
    """One generated model of the manifest (see :func:`verify_generated`)."""
    from modelgen.codegen.backends.c import CConfig
    from modelgen.codegen.build import render_model
    from modelgen.codegen.standard import model_functions, standard_function_names
    from modelgen.verify.equivalence import check_module

    model = _model_reference(gen_dir, name, entry, named, checks)
    if model is None:
        return
    precision = entry.get("precision", "double")
    fns = model_functions(model, standard_function_names(model))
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
        backends=checkable_backends(gen_dir / name, name, [f.name for f in fns], not_checked),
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
            gen_dir, workdir, name, entry, compilers, float_builds, checks, results_json,
            report.setdefault("not_checked", []),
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
    not_checked: list[str],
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
        backends=checkable_backends(src, name, [f.name for f in fns], not_checked),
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
