"""`modelgen build`: the public entry points, :func:`run_build` and :func:`check_build`.

The build is split into its jobs:

- :mod:`modelgen.codegen.plan`: :class:`BuildOptions` and :func:`plan_build`, the whole output
  tree computed in memory (the folder's layout is described there);
- :mod:`modelgen.codegen.render`: one module's files (:func:`render_model`,
  :func:`render_controller`, both through :func:`~modelgen.codegen.render.render_module`);
- :mod:`modelgen.codegen.cache`: the content-hash cache and the hashes that key it;
- :mod:`modelgen.codegen.manifest`: ``manifest.json`` and the comparison behind ``--check``;
- :mod:`modelgen.codegen.outdir`: the output folder's ownership and its atomic swap
  (:func:`~modelgen.codegen.outdir.write_tree`).

If nothing differs from the folder on disk, nothing is written; a failure before the swap
leaves the previous folder untouched.
"""

from __future__ import annotations

from pathlib import Path

from modelgen.codegen import outdir
from modelgen.codegen.accuracy import check_tolerance
from modelgen.codegen.cache import default_cache_dir
from modelgen.codegen.manifest import MANIFEST, stale_files
from modelgen.codegen.outdir import BuildResult, write_tree
from modelgen.codegen.plan import BuildOptions, Progress, plan_build
from modelgen.codegen.render import (
    ModelOutput,
    bake_parameters,
    bake_values,
    baked_name,
    integrator_context,
    render_controller,
    render_controller_module,
    render_functions,
    render_model,
    render_module,
)
from modelgen.resources import repository_root

__all__ = [
    "BuildOptions",
    "BuildResult",
    "ModelOutput",
    "MANIFEST",
    "render_module",
    "render_model",
    "bake_parameters",
    "bake_values",
    "baked_name",
    "render_controller",
    "render_functions",
    "render_controller_module",
    "plan_build",
    "run_build",
    "check_build",
    "stale_files",
    "write_tree",
    "integrator_context",
    "default_out_dir",
    "default_cache_dir",
]


def default_out_dir() -> Path:
    """``generated/`` at the repository root, or ``./generated`` when installed from a wheel."""
    root = repository_root()
    return (root / "generated") if root is not None else Path.cwd() / "generated"


def check_build(options: BuildOptions, progress: Progress | None = None) -> list[str]:
    """Regenerate in memory and list the stale files in ``options.out_dir`` (empty: up to date)."""
    outdir.check_target(Path(options.out_dir))
    tree, _ = plan_build(options, progress)
    return stale_files(tree, options.out_dir)


def run_build(options: BuildOptions, progress: Progress | None = None) -> BuildResult:
    """Build into ``options.out_dir`` atomically (:func:`~modelgen.codegen.outdir.write_tree`),
    only if the folder is modelgen's (:func:`.outdir.claim`), one build at a time
    (:func:`.outdir.lock`). A float build that breaks ``options.precision_tolerance`` raises
    :class:`~modelgen.codegen.accuracy.PrecisionToleranceError` before writing anything."""
    out_dir = Path(options.out_dir)
    outdir.check_target(out_dir)
    with outdir.lock(out_dir):
        outdir.claim(out_dir)
        result = BuildResult(out_dir)
        tree, result.cached = plan_build(options, progress, result.seconds, result.accuracy)
        if options.precision_tolerance is not None:
            check_tolerance(result.accuracy, options.precision_tolerance)
        return write_tree(tree, out_dir, result)
