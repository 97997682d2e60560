"""The build plan: every module's files rendered (or read from the cache) into one tree in memory.

The output folder (``generated/`` by default) holds, per model ``M``::

    M/M.h  M/M.c      C99 header and source (the standard functions, see codegen.standard)
    M/M.py            the numpy module
    M/M_<f>.m         the MATLAB/Octave functions, one file per function (and M_prepare.m)
    M/main.c          an example calling every function

per controller module ``C`` of :func:`modelgen.codegen.controllers.build_targets`
(only in a whole build; a ``--model`` build keeps the controllers already in the folder)::

    controllers/C/C.h  controllers/C/C.c  controllers/C/C.py  controllers/C/main.c
    controllers/C/C_<f>.m

the firmware modules (:mod:`modelgen.codegen.firmware`), and at the top ``modelgen.cmake`` and
``modelgen.mk`` (build fragments listing the sources), ``modelgen_fastmath.h/.c`` (the
certified elementary functions, :mod:`modelgen.codegen.fastmath`) and ``manifest.json``
(:mod:`modelgen.codegen.manifest`). Each module file is a registered backend's
(:data:`~modelgen.codegen.backends.BACKENDS`; ``--backend`` picks some). No generated file
except the manifest contains a version or a timestamp, so equal inputs give byte-identical
files. The cache is
:mod:`modelgen.codegen.cache`; the tree is written by :func:`modelgen.codegen.outdir.write_tree`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from modelgen import __version__
from modelgen.codegen import outdir
from modelgen.codegen.accuracy import check_report
from modelgen.codegen.backends import get_backend, resolve_backends
from modelgen.codegen.backends.c import CConfig
from modelgen.codegen.backends.c.backend import C_BACKEND
from modelgen.codegen.cache import (
    Cache,
    controller_layer_hash,
    default_cache_dir,
    generator_hash,
    model_layer_hash,
    sha,
    versions,
)
from modelgen.codegen.controllers import CONTROLLERS_DIR, ControllerRecipe, build_targets
from modelgen.codegen.fastmath.render import FASTMATH_MODULE
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR
from modelgen.codegen.manifest import (
    MANIFEST,
    keep_previous,
    manifest_bytes,
    module_entry,
    read_manifest,
    source_entry,
)
from modelgen.codegen.render import (
    ModelOutput,
    bake_parameters,
    render_controller,
    render_model,
)
from modelgen.codegen.targets import DEFAULT_TARGET, measure_module
from modelgen.codegen.templating import render, templates_hash
from modelgen.errors import ModelgenError

__all__ = ["BuildOptions", "Progress", "plan_build", "resolve_models", "build_template_folders"]

CMAKE_TEMPLATE = "c/modelgen.cmake.jinja"
MAKE_TEMPLATE = "c/modelgen.mk.jinja"


def build_template_folders(backends: Sequence[str]) -> tuple[str, ...]:
    """The template folders a build with these backends renders its modules from (its
    manifest's templates hash): each backend's own (the C one also holds the fragments)."""
    return tuple(get_backend(n).template_folder for n in backends)


Progress = Callable[[str, str], None]  # (model, stage) -> None


@dataclass(frozen=True)
class BuildOptions:
    """What to build. ``models`` holds catalog names or spec paths (empty: the whole catalog).

    ``controllers`` holds controller module names of
    :func:`~modelgen.codegen.controllers.build_targets`; None means all of them in a whole
    build (no ``models``) and none in a partial one (which keeps those already in the folder).
    ``integrator`` is the fixed-step method of every controller's ``*_step``
    (:mod:`modelgen.codegen.integrators`). ``bake_params`` (a parameter set's name or file)
    folds that set into each model as constants, written as ``<model>_<set>/`` (the
    :func:`baked_name`) beside the runtime-parameter models, which stay in the folder; it
    builds no controllers (``allow_unphysical`` as for every parameter set). ``target``
    (:mod:`modelgen.codegen.targets`): a cross target's build is compiled with its compiler
    and the manifest records each function's flash and stack. ``jobs``: modules rendered on
    that many worker processes (those the cache does not hold; the files do not depend on it);
    ``plugins``: the controller plug-in files the workers load (the caller has loaded them).
    ``combine_coefficients``: see :class:`~modelgen.codegen.backends.c.CConfig`.
    ``precision_tolerance``: a float build fails (before anything is written) when an output
    entry loses more than this many bits (:mod:`modelgen.codegen.accuracy`). ``backends``:
    the :data:`~modelgen.codegen.backends.BACKENDS` whose files each module gets (empty:
    every one whose generation needs no tool); the build fragments and the firmware are C's,
    written only with the ``c`` backend. ``fast_math``: the error budget of a float build's
    call sites (:mod:`modelgen.codegen.fastmath.budget`; the models' functions only).
    """

    out_dir: Path
    models: tuple[str, ...] = ()
    controllers: tuple[str, ...] | None = None
    precision: str = "double"
    templates: Path | None = None
    use_cache: bool = True
    cache_dir: Path | None = None
    integrator: str = DEFAULT_INTEGRATOR
    bake_params: str | None = None
    allow_unphysical: bool = False
    target: str = DEFAULT_TARGET
    jobs: int = 1
    plugins: tuple[str, ...] = ()
    combine_coefficients: bool = False
    precision_tolerance: float | None = None
    backends: tuple[str, ...] = ()
    fast_math: float | None = None

    def backend_names(self) -> tuple[str, ...]:
        """The backends this build writes, in registry order (unknown ones refused)."""
        return resolve_backends(self.backends)

    def c_config(self) -> CConfig:
        """The C backend's configuration of every module of this build (refused when invalid:
        an unknown precision, target or integrator)."""
        return CConfig(
            precision=self.precision,
            target=self.target,
            integrator=self.integrator,
            parameters="prepared" if self.bake_params is None else "baked",
            combine_coefficients=self.combine_coefficients,
            fast_math=self.fast_math,
        )


def resolve_models(models: Sequence[str]) -> list[str]:
    """The requested catalog names and spec paths, checked, without repeats (none: all)."""
    from modelgen.model.catalog import model_file, model_names

    if not models:
        return list(model_names())
    known = set(model_names())
    for m in models:
        path = model_file(m)
        if path is None and m not in known:
            raise ModelgenError(f"unknown model {m!r}; known models: {', '.join(model_names())}")
        if path is not None and not path.is_file():
            raise ModelgenError(f"spec file {str(path)!r} does not exist")
    return list(dict.fromkeys(models))


@dataclass(frozen=True)
class _Context:
    """What every module of one build shares: its options and C configuration, the cache and
    the hashes that key it."""

    options: BuildOptions
    config: CConfig
    backends: tuple[str, ...]
    cache: Cache
    tmpl_hash: str
    gen_hash: str
    progress: Progress | None
    #: a float build measures its precision; what the report depends on keys the cache
    accuracy_key: list | None = None

    @property
    def measure(self) -> bool:
        return self.accuracy_key is not None

    def keyed(self, parts: list) -> str:
        """The cache key of ``parts``, with the precision report's dependencies when measured
        (a double build's keys stay as they were)."""
        parts = [*parts, list(self.backends)]
        return sha(json.dumps(parts + ([self.accuracy_key] if self.measure else [])))

    def cached(self, kind: str, key: str) -> ModelOutput | None:
        hit = self.cache.get(kind, key)
        if hit is None:
            return None
        return ModelOutput(hit["name"], hit["input_hash"], hit["files"], hit["functions"], True,
                           hit.get("accuracy"))  # fmt: skip

    def store(self, kind: str, key: str, out: ModelOutput) -> ModelOutput:
        entry = {"name": out.name, "input_hash": out.input_hash, "files": out.files,
                 "functions": out.functions}  # fmt: skip
        if out.accuracy is not None:
            entry["accuracy"] = out.accuracy
        self.cache.put(kind, key, entry)
        return out


def _bake_key(options: BuildOptions) -> list | None:
    """The baked set's values, not its name, key the cache (a user's file may change); its
    warning, if any, comes once, from the baking."""
    if options.bake_params is None:
        return None
    import warnings

    from modelgen.model.params import PhysicalityWarning, load_parameter_set

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicalityWarning)
        pset = load_parameter_set(options.bake_params, options.allow_unphysical)
    return [options.bake_params, options.allow_unphysical, repr(pset)]


def _model_output(spec: str, ctx: _Context, model_hash: str, lookup_only: bool = False
                  ) -> ModelOutput | None:  # fmt: skip
    """One model's files: from the cache when its recipe and output keys hit, else derived
    (and baked) and rendered (``lookup_only``: None instead)."""
    from modelgen.model.catalog import load_model, model_file

    options, tools = ctx.options, versions()
    path = model_file(spec)
    # A file's content, not its name, keys the cache; "#model" picks one of a vehicle's models.
    source = spec if path is None else sha(path.read_bytes())
    if path is not None and str(path) != spec:
        source = json.dumps([source, spec])
    recipe_key = sha(json.dumps([source, model_hash, tools["sympy"], __version__,
                                 _bake_key(options)]))  # fmt: skip

    def output_key(content_hash: str) -> str:
        # The recipe key too: the example main.c holds the model's parameter values.
        return ctx.keyed([content_hash, recipe_key, ctx.gen_hash, ctx.tmpl_hash,
                          ctx.config.key(), tools["sympy"], __version__])  # fmt: skip

    recipe = ctx.cache.get("recipe", recipe_key)
    if recipe is not None:
        hit = ctx.cached("output", output_key(recipe["input_hash"]))
        if hit is not None or lookup_only:
            return hit
    if lookup_only:
        return None
    if ctx.progress:
        ctx.progress(spec, "deriving")
    model = load_model(spec)
    if options.bake_params is not None:
        if ctx.config.real_bytes == 4:
            _check_baked_values(model, options)
        model = bake_parameters(model, options.bake_params, options.allow_unphysical)
    ctx.cache.put("recipe", recipe_key, {"input_hash": model.content_hash})
    key = output_key(model.content_hash)
    hit = ctx.cached("output", key)
    if hit is not None:
        return hit
    if ctx.progress:
        ctx.progress(spec, "generating")
    return ctx.store("output", key,
                     render_model(model, ctx.config, options.templates, ctx.measure,
                                  ctx.backends))  # fmt: skip


def _check_baked_values(model, options: BuildOptions) -> None:
    """The set a 32-bit build bakes in must be floats: an error names the value's file and line
    (:mod:`modelgen.codegen.floatrange`)."""
    import warnings

    from modelgen.codegen.floatrange import check_values
    from modelgen.model.params import PhysicalityWarning, load_parameter_set

    with warnings.catch_warnings():  # its warning comes once, from the baking
        warnings.simplefilter("ignore", PhysicalityWarning)
        pset = load_parameter_set(options.bake_params, options.allow_unphysical)
    values = {s.name: pset.values[s.name] for s in model.parameters if s.name in pset.values}
    check_values(model.name, values, pset.where)


def _controller_output(recipe: ControllerRecipe, ctx: _Context, layer_hash: str,
                       lookup_only: bool = False) -> ModelOutput | None:  # fmt: skip
    """One controller module's files, from the cache or rendered (``lookup_only``: None)."""
    key = ctx.keyed([recipe.module, recipe.to_dict(), recipe.scenario_hash(), layer_hash,
                     ctx.gen_hash, ctx.tmpl_hash, ctx.config.key(), versions()["sympy"],
                     __version__])  # fmt: skip
    hit = ctx.cached("controller", key)
    if hit is not None or lookup_only:
        return hit
    if ctx.progress:
        ctx.progress(recipe.module, "generating")
    return ctx.store(
        "controller", key,
        render_controller(recipe, ctx.config, ctx.options.templates, ctx.measure, ctx.backends),
    )  # fmt: skip


def _wanted_controllers(options: BuildOptions, targets: dict) -> tuple[str, ...]:
    """The controller modules to render: all in a whole build, none in a partial one (unless
    named); an unknown one is an error listing the known ones."""
    wanted = options.controllers
    if wanted is None:
        wanted = () if options.models or options.bake_params is not None else tuple(targets)
    for module in wanted:
        if module not in targets:
            raise ModelgenError(
                f"unknown controller {module!r}; known controllers: " + ", ".join(targets)
            )
    return tuple(dict.fromkeys(wanted))


_Outputs = dict[str, ModelOutput]


def _module_output(kind: str, arg: str, ctx: _Context, layer_hash: str, targets: dict,
                   lookup_only: bool = False) -> ModelOutput | None:  # fmt: skip
    """A model's (``kind`` "model", ``arg`` its spec) or a controller module's output."""
    if kind == "model":
        return _model_output(arg, ctx, layer_hash, lookup_only)
    return _controller_output(targets[arg], ctx, layer_hash, lookup_only)


def _worker_module(kind: str, arg: str, options: BuildOptions, layer_hash: str
                   ) -> tuple[ModelOutput, float]:  # fmt: skip
    """:func:`_module_output` in a worker process (spawned: the plug-ins loaded again, its own
    context, no progress display), with its seconds."""
    import time

    from modelgen.controllers.registry import load_plugin

    for plugin in options.plugins:
        load_plugin(plugin)
    t0 = time.perf_counter()
    out = _module_output(kind, arg, _context(options, None), layer_hash,
                         build_targets() if kind == "controller" else {})  # fmt: skip
    return out, time.perf_counter() - t0


def _render_jobs(jobs: list[tuple[str, str, str]], ctx: _Context, targets: dict,
                 seconds: dict | None) -> list[ModelOutput]:  # fmt: skip
    """Every job's output, in the jobs' order: the cache's first (looked up here), then the
    others on ``options.jobs`` processes (controller modules submitted first: the longest) or,
    with one job or one process, here, one after the other."""
    import time

    from modelgen.parallel import run_in_processes

    results: dict[int, ModelOutput] = {}
    for k, (kind, arg, layer) in enumerate(jobs):
        hit = _module_output(kind, arg, ctx, layer, targets, lookup_only=True)
        if hit is not None:
            results[k] = hit
    todo = sorted((k for k in range(len(jobs)) if k not in results),
                  key=lambda k: jobs[k][0] != "controller")  # fmt: skip
    workers = min(ctx.options.jobs, len(todo))
    if workers > 1:
        say = (lambda m: ctx.progress("build", m)) if ctx.progress else None
        calls = [(_worker_module, (jobs[k][0], jobs[k][1], ctx.options, jobs[k][2]))
                 for k in todo]  # fmt: skip
        done = run_in_processes(calls, workers, [jobs[k][1] for k in todo], say)
        for k, (out, secs) in zip(todo, done, strict=True):
            results[k] = out
            if seconds is not None:
                seconds[_label(*jobs[k][:2], out)] = secs
        return [results[k] for k in range(len(jobs))]
    for k in sorted(todo):
        t0 = time.perf_counter()
        kind, arg, layer = jobs[k]
        results[k] = _module_output(kind, arg, ctx, layer, targets)
        if seconds is not None:
            seconds[_label(kind, arg, results[k])] = time.perf_counter() - t0
        if ctx.progress:
            ctx.progress(arg, "done")
    return [results[k] for k in range(len(jobs))]


def _label(kind: str, arg: str, out: ModelOutput) -> str:
    return out.name if kind == "model" else f"{CONTROLLERS_DIR}/{arg}"


def _render_all(options: BuildOptions, ctx: _Context, seconds: dict | None
                ) -> tuple[_Outputs, _Outputs, list[str], dict, dict[str, str]]:  # fmt: skip
    """Every requested model and controller module, the names of those from the cache, the
    controllers' recipes (:func:`~modelgen.codegen.controllers.build_targets`) and each
    model's spec as requested (a catalog name or a file), by model name."""
    specs = resolve_models(options.models)
    # Controllers are part of a whole build; a partial build (--model) keeps the ones on disk.
    targets = build_targets()
    wanted = _wanted_controllers(options, targets)
    model_hash = model_layer_hash()
    layer_hash = controller_layer_hash() if wanted else ""
    jobs = [("model", spec, model_hash) for spec in specs] + [
        ("controller", module, layer_hash) for module in wanted
    ]
    outs = _render_jobs(jobs, ctx, targets, seconds)
    outputs: dict[str, ModelOutput] = {}
    ctrl_outputs: dict[str, ModelOutput] = {}
    specs: dict[str, str] = {}
    cached = []
    for (kind, arg, _), out in zip(jobs, outs, strict=True):
        if kind == "controller":
            ctrl_outputs[arg] = out
        elif out.name in outputs:
            raise ModelgenError(f"two of the requested models are named {out.name!r}")
        else:
            outputs[out.name], specs[out.name] = out, arg
        if out.from_cache:
            cached.append(_label(kind, arg, out))
    return outputs, ctrl_outputs, cached, targets, specs


def _context(options: BuildOptions, progress: Progress | None) -> _Context:
    """The shared context of one build's modules (see :class:`_Context`)."""
    from modelgen.codegen.accuracy import accuracy_key

    cache = Cache((options.cache_dir or default_cache_dir()) if options.use_cache else None)
    backends = options.backend_names()
    tmpl_hash = templates_hash(options.templates, build_template_folders(backends))
    config = options.c_config()
    measured = accuracy_key() if config.precision == "float" else None
    return _Context(options, config, backends, cache, tmpl_hash, generator_hash(), progress,
                    measured)  # fmt: skip


def plan_build(
    options: BuildOptions,
    progress: Progress | None = None,
    seconds: dict | None = None,
    accuracy: dict | None = None,
) -> tuple[dict[str, bytes], list[str]]:
    """The complete output tree in memory, ``{relative path: bytes}``, and the cached models;
    ``accuracy`` (a float build) receives the precision report of every module rendered (or
    read from the cache) in this build, by module name."""
    ctx = _context(options, progress)
    config, tmpl_hash = ctx.config, ctx.tmpl_hash
    outputs, ctrl_outputs, cached, targets, specs = _render_all(options, ctx, seconds)

    tree: dict[str, bytes] = {}
    manifest_models: dict[str, dict] = {}
    manifest_ctrls: dict[str, dict] = {}
    # A partial build (--model) keeps the other models (and the controllers) in the folder.
    partial = options.models or options.controllers is not None or options.bake_params
    previous = read_manifest(options.out_dir) if partial else None
    if previous:
        keep_previous(previous.get("models", {}), outputs, options.out_dir, tree, manifest_models)
        keep_previous(previous.get("controllers", {}), ctrl_outputs, options.out_dir, tree,
                      manifest_ctrls)  # fmt: skip
    for done, section in ((outputs, manifest_models), (ctrl_outputs, manifest_ctrls)):
        for name, out in done.items():
            files = {rel: text.encode() for rel, text in out.files.items()}
            tree.update(files)
            section[name] = module_entry(out, options.precision, tmpl_hash, files)
            if out.accuracy is not None:
                check_report(out.accuracy, name)
                section[name]["accuracy"] = out.accuracy
                if accuracy is not None:
                    accuracy[name] = out.accuracy
            if section is manifest_ctrls:
                section[name]["recipe"] = targets[name].to_dict()
                section[name]["integrator"] = options.integrator
            else:
                section[name].update(source_entry(specs[name], options.out_dir))
    with_c = C_BACKEND.name in ctx.backends  # the fragments, firmware and sizes are C's
    manifest_fw = _firmware(options, bool(partial), previous, tree) if with_c else {}
    models, ctrls = sorted(manifest_models), sorted(manifest_ctrls)
    modules = ([{"dir": m, "name": m} for m in models]
               + [{"dir": f"{CONTROLLERS_DIR}/{c}", "name": c} for c in ctrls])  # fmt: skip
    target = config.platform
    # A fast-math build's functions call modelgen_fastmath.c: the fragments compile it too.
    fast = [{"dir": ".", "name": FASTMATH_MODULE}] if options.fast_math is not None else []
    top = _fragments(options, models, ctrls, modules + fast) if with_c else {}
    if with_c:
        top.update(_fastmath(options, bool(partial)))
    for rel, text in top.items():
        tree[rel] = text.encode()
    manifest = {
        "generator": "modelgen build",
        "tools": versions(),
        "models": {m: manifest_models[m] for m in models},
        "controllers": {c: manifest_ctrls[c] for c in ctrls},
        **({"firmware": manifest_fw} if manifest_fw else {}),
        "files": {rel: sha(tree[rel]) for rel in sorted(top)},
        "target": {"name": target.name, "compiler": target.compiler, "flags": list(target.flags)},
    }
    if target.cross and with_c:
        manifest["sizes"] = _measure_sizes(target, tree, modules, options.precision)
    tree[MANIFEST] = manifest_bytes(manifest)
    tree[outdir.MARKER] = outdir.marker_bytes()
    return tree, cached


def _fragments(options: BuildOptions, models: list[str], ctrls: list[str],
               modules: list[dict]) -> dict[str, str]:  # fmt: skip
    """``modelgen.cmake`` and ``modelgen.mk``: the sources of every module and the target's
    compiler and flags."""
    target = options.c_config().platform
    ctx = {"models": models, "controllers": ctrls, "modules": modules,
           "target": {"name": target.name, "cc": target.compiler,
                      "flags": " ".join(target.flags) if target.cross else ""}}  # fmt: skip
    return {
        "modelgen.cmake": render(
            CMAKE_TEMPLATE, {**ctx, "template": CMAKE_TEMPLATE}, options.templates
        ),  # fmt: skip
        "modelgen.mk": render(
            MAKE_TEMPLATE, {**ctx, "template": MAKE_TEMPLATE}, options.templates
        ),  # fmt: skip
    }


def _fastmath(options: BuildOptions, partial: bool) -> dict[str, str]:
    """``modelgen_fastmath.h/.c`` (:mod:`modelgen.codegen.fastmath`, from the committed table):
    a whole build renders them, a partial one keeps those on disk (a fast-math build, whose
    functions call them, renders them always)."""
    from modelgen.codegen.fastmath.render import FASTMATH_FILES, render_fastmath

    if partial and options.fast_math is None:
        paths = [Path(options.out_dir) / name for name in FASTMATH_FILES]
        return {p.name: p.read_text() for p in paths if p.is_file()}
    return render_fastmath(options.templates)


def _firmware(options: BuildOptions, partial: bool, previous: dict | None,
              tree: dict[str, bytes]) -> dict:  # fmt: skip
    """The firmware modules (:mod:`modelgen.codegen.firmware`, always float) into ``tree``: a
    whole build renders them, a partial one keeps those on disk. Returns their manifest."""
    from modelgen.codegen.firmware import FIRMWARE_DIR, firmware_builds, firmware_hash

    if partial:
        kept = (previous or {}).get("firmware", {})
        for entry in kept.values():
            for rel in entry.get("files", {}):
                path = options.out_dir / rel
                if path.is_file():
                    tree[rel] = path.read_bytes()
        return kept
    from modelgen.codegen.firmware import render_firmware_module

    out = {}
    for build in firmware_builds():
        rendered = render_firmware_module(build, templates=options.templates)
        files = {f"{FIRMWARE_DIR}/{build.module}/{name}": text.encode()
                 for name, text in rendered.items()}  # fmt: skip
        tree.update(files)
        out[build.module] = {
            "input_hash": firmware_hash(build),
            "precision": "float",
            "files": {rel: sha(d) for rel, d in sorted(files.items())},
        }
    return out


def _measure_sizes(target, tree: dict[str, bytes], modules: list[dict], precision: str
                   ) -> dict[str, dict]:  # fmt: skip
    """Flash and stack per function of every module, compiled for a cross target (they depend
    on the compiler's version, so ``--check`` leaves them out, as the tool versions)."""
    import tempfile

    sizes = {}
    header = f"{FASTMATH_MODULE}.h"
    with tempfile.TemporaryDirectory(prefix="modelgen-target-") as tmp:
        if header in tree:  # a fast-math module includes it from the folder's top
            (Path(tmp) / header).write_bytes(tree[header])
        for m in modules:
            folder = Path(tmp) / m["dir"]
            folder.mkdir(parents=True, exist_ok=True)
            for ext in (".c", ".h"):
                rel = f"{m['dir']}/{m['name']}{ext}"
                (folder / f"{m['name']}{ext}").write_bytes(tree[rel])
            sizes[m["name"]] = measure_module(target, folder, m["name"], precision,
                                              include_dirs=(Path(tmp),))  # fmt: skip
    return sizes
