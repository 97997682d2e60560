"""Fuzz harnesses for the generated C: every function of a module, and a controller's steps.

A :class:`FuzzTarget` is one generated module (a catalog model, a spec or vehicle model, a
controller of a scenario case) described by its functions' declared arguments; the harness is
rendered from it by ``templates/fuzz/harness.c.jinja`` (the input format is in that template's
banner). One harness, two builds:

* ``"fuzz"``: clang's libFuzzer with AddressSanitizer and UBSan (``-fsanitize=fuzzer,...``),
  run for a fixed number of executions over a corpus folder (:func:`run_fuzzer`);
* ``"replay"``: any C compiler with the two sanitizers and a ``main`` that runs every operation
  on edge values and seeded random inputs, then every file it is given (:func:`replay`).

A failure is a crash, a sanitizer report, or a function breaking its status contract: a status
other than 0 or 1, or status 0 with a non-finite output (for ``*_step``, a non-finite output or
state). Seed inputs (:func:`seed_inputs`) start a corpus at the example values of the
module's ``main.c`` and, for a controller, at its design (:func:`controller_design`: slow, it
solves the design's LMIs).
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import struct
import subprocess
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from modelgen.codegen.compile import FLOAT_FLAGS, PREPARE_FROM, STRICT_FLAGS
from modelgen.codegen.function import SymbolicFunction
from modelgen.codegen.prepared import PREPARE_FUNCTION
from modelgen.codegen.templating import render
from modelgen.errors import ModelgenError

__all__ = [
    "HARNESS_TEMPLATE",
    "MAX_STEPS",
    "FuzzTarget",
    "FuzzRun",
    "model_target",
    "controller_target",
    "loop_target",
    "render_harness",
    "HarnessBuild",
    "build_harness",
    "targets_in_build",
    "controller_design",
    "libfuzzer_missing",
    "run_fuzzer",
    "merge_corpus",
    "replay",
    "replay_module",
    "fuzz_module",
    "write_seeds",
    "encode_input",
    "seed_inputs",
]

HARNESS_TEMPLATE = "fuzz/harness.c.jinja"
#: The empty fuzz target that tells whether a compiler links libFuzzer with the sanitizers.
PROBE_TEMPLATE = "fuzz/probe.c.jinja"
#: The longest sequence of ``*_step`` calls one input drives.
MAX_STEPS = 1000
#: The replay build's seeded random inputs per operation and parameter source, and their
#: largest length in bytes (past the two header bytes).
RANDOM_INPUTS = 16
RANDOM_BYTES = 96
#: dt of a controller's steps when the input does not give it (the example main.c's).
DEFAULT_DT = 0.001
SANITIZERS = ("address", "undefined")
#: Every sanitizer report is fatal; frames stay readable in the report.
SANITIZE_FLAGS = ("-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g", "-O1")
#: libFuzzer's own limits: the longest input (a controller's design parameters as raw reals
#: fit), seconds for one input (a sequence of steps under the sanitizers), memory.
MAX_LEN = 4096
INPUT_TIMEOUT_S = 60
RSS_LIMIT_MB = 2048
#: The tag byte of a raw real in an input (``templates/fuzz/harness.c.jinja``).
RAW_TAG = 0xFF
#: The example main.c's ramps (start, step) of a model's inputs; others (p) 1.5, 0.25.
_EXAMPLE_RAMPS = {"x": (0.1, 0.05), "u": (1.0, 0.5), "d": (0.0, 0.0)}


@dataclass(frozen=True)
class FuzzTarget:
    """One generated module as the harness sees it.

    ``folder`` is the module's folder inside a build (``auv_earth_4dof``,
    ``controllers/thesis_3_5_rde_stable``); ``defaults`` holds the values an input takes
    when it does not give its own parameters (by input name, and by initial-value field for a
    controller's state blocks); ``examples`` the example ``main.c``'s value of every input (the
    seed inputs start there); ``prepared_entries`` is the size of the prepared struct's ``k``
    (None: the module has no ``*_prepare``); ``stateful`` is the template data of a
    controller's state, ``*_init`` and ``*_step`` (None without state blocks); ``recipe`` a
    controller's scenario and case.
    """

    module: str
    folder: str
    kind: str
    origin: str
    input_hash: str
    functions: tuple[SymbolicFunction, ...]
    defaults: Mapping[str, tuple[float, ...]]
    examples: Mapping[str, tuple[float, ...]]
    defaults_source: str = ""
    prepared_entries: int | None = None
    stateful: dict | None = None
    recipe: tuple[str, str] | None = None

    @property
    def operations(self) -> tuple[str, ...]:
        """What byte 0 of an input selects: each function, then ``step`` (with state)."""
        return tuple(f.name for f in self.functions) + (("step",) if self.stateful else ())


@dataclass(frozen=True)
class FuzzRun:
    """What one libFuzzer run did: executions, inputs it found that reach new code or values,
    wall seconds, on a failure its one-line reason and the input that shows it (else None),
    and how many inputs a merge added to the corpus."""

    module: str
    executions: int
    new_inputs: int
    seconds: float
    failure: str | None = None
    artifact: Path | None = None
    merged: int = 0


# -- targets ---------------------------------------------------------------------------------
def model_target(model) -> FuzzTarget:
    """The harness target of a model's module: its standard functions after ``*_prepare``, the
    parameters by default from the model's own set (none: every input gives them)."""
    from modelgen.codegen.prepared import prepare_functions
    from modelgen.codegen.render import _default_parameters, _example_values, _model_functions

    functions = tuple(_model_functions(model))
    prepared = prepare_functions(functions)
    source, values = _default_parameters(model)
    defaults = {PREPARE_FROM: tuple(float(v) for v in values)} if values else {}
    examples = {
        a.name: tuple(
            float(v) for v in _example_values(a.size, *_EXAMPLE_RAMPS.get(a.name, (1.5, 0.25)))
        )
        for a in functions[0].inputs
    }
    examples.update(defaults)
    return FuzzTarget(
        module=model.name,
        folder=model.name,
        kind="model",
        origin=f"model {model.name}",
        input_hash=model.content_hash,
        functions=functions,
        defaults=defaults,
        examples=examples,
        defaults_source=f"the parameter set {source}" if source else "",
        prepared_entries=None if prepared is None else prepared[0].n_entries,
    )


def controller_target(recipe, integrator: str) -> FuzzTarget:
    """The harness target of a controller module (a :class:`ControllerRecipe`) whose
    ``*_step`` uses ``integrator``: its functions, its steps, the illustrative values of its
    example ``main.c`` as the default parameters and initial states."""
    from modelgen.codegen.controllers import (
        CONTROLLERS_DIR,
        controller_functions,
        controller_structure,
        module_input_hash,
        recipe_policy,
    )
    from modelgen.codegen.integrators import tableau
    from modelgen.codegen.render import _stateful_context
    from modelgen.controllers.base import initial_value_field

    ctrl = controller_structure(recipe)
    functions = controller_functions(recipe)
    method = tableau(integrator)
    policy = recipe_policy(recipe)  # the scenario's [faults] numbers, as the build's
    examples = ctrl.example_inputs()
    defaults = {a.name: tuple(map(float, examples[a.name])) for a in ctrl.parameters}
    defaults.update(
        {
            initial_value_field(b.name): tuple(map(float, examples[b.name]))
            for b in ctrl.state_blocks
        }
    )
    return FuzzTarget(
        module=recipe.module,
        folder=f"{CONTROLLERS_DIR}/{recipe.module}",
        kind="controller",
        origin=recipe.origin,
        input_hash=module_input_hash(functions, ctrl, method.name, policy),
        functions=functions,
        defaults=defaults,
        examples={**{k: tuple(map(float, v)) for k, v in examples.items()}, **defaults},
        defaults_source="the example main.c's illustrative values",
        stateful=_stateful_context(ctrl, method, "", policy),
        recipe=(recipe.scenario, recipe.case),
    )


def loop_target(loop, name: str, p: Sequence[float], z0: Sequence[float], origin: str
                ) -> FuzzTarget:  # fmt: skip
    """The harness target of a closed loop's module (``modelgen.codegen.loop.render_loop``, in
    folder ``name`` of a build folder): every loop function after ``*_prepare``, the loop
    parameters ``p`` by default, the seeds at t = 0, z0 and u = 0 (the held input of
    ``loop_plant_rhs``)."""
    from modelgen.codegen.controllers import functions_hash
    from modelgen.codegen.prepared import prepare_functions

    functions = tuple(loop.functions)
    prepared = prepare_functions(functions)
    defaults = {PREPARE_FROM: tuple(map(float, p))} if len(p) else {}
    examples = {a.name: (0.0,) * a.size for fn in functions for a in fn.inputs}
    examples.update({"z": tuple(map(float, z0)), **defaults})
    return FuzzTarget(
        module=name,
        folder=name,
        kind="loop",
        origin=origin,
        input_hash=functions_hash(functions),
        functions=functions,
        defaults=defaults,
        examples=examples,
        defaults_source="the case's loop parameters" if defaults else "",
        prepared_entries=None if prepared is None else prepared[0].n_entries,
    )


# -- the harness -----------------------------------------------------------------------------
def _literal(value: float, suffix: str) -> str:
    text = repr(float(value))
    return text + suffix if "e" in text or "." in text else f"{text}.0{suffix}"


def _call_context(target: FuzzTarget, fn: SymbolicFunction) -> dict:
    prepared = target.prepared_entries is not None and PREPARE_FROM in [a.name for a in fn.inputs]
    inputs = [
        {"name": a.name, "size": a.size, "default": a.name in target.defaults} for a in fn.inputs
    ]
    return {
        "name": fn.name,
        "c_name": f"{target.module}_{fn.name}",
        "inputs": inputs,
        "outputs": [{"name": o.name, "size": o.size} for o in fn.outputs],
        "prepared": prepared,
        "uses_own": any(a["default"] for a in inputs),
    }


def _used_defaults(target: FuzzTarget, calls: list[dict], suffix: str) -> list[dict]:
    """The default arrays the harness reads (an unused ``static const`` is a warning)."""
    used = {a["name"] for c in calls for a in c["inputs"] if a["default"]}
    if target.stateful:
        used |= {p["name"] for p in target.stateful["params"]}
        used |= {b["initial"] for b in target.stateful["blocks"]}
    return [
        {"name": n, "size": len(v), "literals": [_literal(x, suffix) for x in v]}
        for n, v in target.defaults.items()
        if n in used
    ]


def render_harness(
    target: FuzzTarget, precision: str = "double", templates: Path | None = None
) -> str:
    """The C source of ``target``'s harness (``<module>_fuzz.c``) for a ``precision`` build."""
    if precision not in ("double", "float"):
        raise ModelgenError(f"precision must be 'double' or 'float', got {precision!r}")
    suffix = "f" if precision == "float" else ""
    calls = [_call_context(target, fn) for fn in target.functions]
    prepare = None
    if target.prepared_entries is not None:
        prepare = {
            "c_name": f"{target.module}_{PREPARE_FUNCTION}",
            "arg": PREPARE_FROM,
            "struct": f"{target.module}_params_t",
            "n_k": target.prepared_entries,
        }
    stateful = None
    if target.stateful:
        stateful = {**target.stateful, "dt": _literal(DEFAULT_DT, suffix)}
    own = sorted(
        {a["name"] for c in calls for a in c["inputs"] if a["default"]}
        | ({p["name"] for p in target.stateful["params"]} if target.stateful else set())
    )
    return render(
        HARNESS_TEMPLATE,
        {
            "module": target.module,
            "template": HARNESS_TEMPLATE,
            "banner": {"origin": target.origin, "input_hash": target.input_hash},
            "real": f"{target.module}_real",
            "real_type": precision,
            "real_bytes": 4 if precision == "float" else 8,
            "bits_type": "uint32_t" if precision == "float" else "uint64_t",
            "calls": calls,
            "n_ops": len(target.operations),
            "prepare": prepare,
            "stateful": stateful,
            "max_steps": MAX_STEPS,
            "own": own,
            "defaults": _used_defaults(target, calls, suffix),
            "defaults_source": target.defaults_source,
            "random_inputs": RANDOM_INPUTS,
            "random_bytes": RANDOM_BYTES,
        },
        templates,
    )


# -- building and running --------------------------------------------------------------------
def _compiler(name: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        raise ModelgenError(f"C compiler {name!r} not found (Debian: apt-get install {name})")
    return exe


@lru_cache(maxsize=4)
def libfuzzer_missing(compiler: str = "clang") -> str | None:
    """Why ``compiler`` cannot link a libFuzzer harness with the sanitizers (None: it can)."""
    if shutil.which(compiler) is None:
        return f"{compiler} is not installed (Debian: apt-get install clang)"
    with tempfile.TemporaryDirectory(prefix="modelgen-fuzz-") as tmp:
        src = Path(tmp) / "probe.c"
        src.write_text(render(PROBE_TEMPLATE, {}))
        proc = subprocess.run(
            [
                compiler,
                f"-fsanitize=fuzzer,{','.join(SANITIZERS)}",
                str(src),
                "-o",
                str(Path(tmp) / "probe"),
            ],
            capture_output=True,
            text=True,
        )
    if proc.returncode != 0:
        return (
            f"{compiler} cannot link libFuzzer with the sanitizers (Debian: the "
            f"libclang-rt-<version>-dev package): {' '.join(proc.stderr.split())[:200]}"
        )
    return None


@dataclass(frozen=True)
class HarnessBuild:
    """The executables of one module's harness: ``replay`` (its own ``main``) and ``fuzz``
    (libFuzzer's; None when built without it)."""

    module: str
    replay: Path
    fuzz: Path | None


def _run_compiler(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ModelgenError(
            f"{Path(cmd[0]).name} failed on {what}: {' '.join(proc.stderr.split())[:2000]}"
        )


def build_harness(
    target: FuzzTarget,
    build_dir: Path,
    workdir: Path,
    *,
    precision: str = "double",
    compiler: str = "clang",
    fuzzer: bool = True,
    defines: Sequence[str] = (),
    templates: Path | None = None,
) -> HarnessBuild:
    """Write ``target``'s harness into ``workdir`` and build it against the module in
    ``build_dir`` (a ``modelgen build`` folder), at the strict flags with AddressSanitizer and
    UBSan. The module's source is compiled once (with libFuzzer's coverage instrumentation when
    ``fuzzer``: clang only) and linked into the replay build and, with ``fuzzer``, into the
    libFuzzer build. ``defines`` go to every compilation as ``-D`` (``MODELGEN_NO_STATUS_CHECK``:
    the harness's self-test)."""
    src_dir = Path(build_dir) / target.folder
    if not (src_dir / f"{target.module}.c").is_file():
        raise ModelgenError(f"{src_dir}: no {target.module}.c (run modelgen build)")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    harness = workdir / f"{target.module}_fuzz.c"
    harness.write_text(render_harness(target, precision, templates))
    cc = _compiler(compiler)
    base = [
        *STRICT_FLAGS,
        *(FLOAT_FLAGS if precision == "float" else ()),
        *SANITIZE_FLAGS,
        *(f"-D{d}" for d in defines),
        f"-I{src_dir}",
    ]
    plain = f"-fsanitize={','.join(SANITIZERS)}"
    module_obj = workdir / f"{target.module}.o"
    coverage = f"-fsanitize=fuzzer-no-link,{','.join(SANITIZERS)}" if fuzzer else plain
    _run_compiler(
        [cc, *base, coverage, "-c", str(src_dir / f"{target.module}.c"), "-o", str(module_obj)],
        f"{target.module}.c",
    )
    exes = {}
    for mode, sanitize, extra in (
        ("replay", plain, ["-DMODELGEN_FUZZ_REPLAY"]),
        ("fuzz", f"-fsanitize=fuzzer,{','.join(SANITIZERS)}", []),
    ):
        if mode == "fuzz" and not fuzzer:
            continue
        exe = workdir / f"{target.module}_{mode}"
        _run_compiler(
            [cc, *base, sanitize, *extra, str(harness), str(module_obj), "-o", str(exe), "-lm"],
            f"the {mode} build of {harness.name}",
        )
        exes[mode] = exe
    return HarnessBuild(target.module, exes["replay"], exes.get("fuzz"))


#: The environment of a harness run: every sanitizer report ends the run, leaks included.
SANITIZER_ENV = {
    "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:halt_on_error=1",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
}


def _failure_line(log: str) -> str:
    """The one line that says why a run failed: the harness's contract message, else the
    sanitizer's summary, else libFuzzer's."""
    for pattern in (
        r"^modelgen fuzz: .*$",
        r"^.*runtime error: .*$",
        r"^SUMMARY: .*$",
        r"^==\d+== ?ERROR: .*$",
    ):
        found = re.search(pattern, log, re.M)
        if found:
            return found.group(0).strip()
    lines = [line for line in log.splitlines() if line.strip()]
    return lines[-1].strip() if lines else "no output"


def _stat(log: str, name: str) -> int:
    found = re.search(rf"^stat::{name}:\s+(\d+)", log, re.M)
    return int(found.group(1)) if found else 0


def run_fuzzer(
    exe: Path,
    module: str,
    corpus: Sequence[Path],
    workdir: Path,
    *,
    runs: int | None = None,
    seconds: float | None = None,
    seed: int = 1,
) -> FuzzRun:
    """Run the libFuzzer harness ``exe`` for ``runs`` executions (or ``seconds``) from the
    inputs in the ``corpus`` folders (read only: new inputs go to ``workdir/new``), with a
    fixed ``seed`` so that a run repeats. A failure's input is kept in ``workdir/artifacts``."""
    if (runs is None) == (seconds is None):
        raise ModelgenError("give the fuzzer exactly one of runs and seconds")
    workdir = Path(workdir)
    new, artifacts = workdir / "new", workdir / "artifacts"
    for d in (new, artifacts):
        d.mkdir(parents=True, exist_ok=True)
    limit = f"-runs={runs}" if runs is not None else f"-max_total_time={max(1, round(seconds))}"
    cmd = [
        str(exe),
        limit,
        f"-seed={seed}",
        f"-max_len={MAX_LEN}",
        f"-timeout={INPUT_TIMEOUT_S}",
        f"-rss_limit_mb={RSS_LIMIT_MB}",
        "-print_final_stats=1",
        f"-artifact_prefix={artifacts}/",
        str(new),
        *(str(c) for c in corpus if Path(c).is_dir()),
    ]
    start = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env())
    elapsed = time.monotonic() - start
    found = sorted(artifacts.iterdir())
    failed = proc.returncode != 0 or bool(found)
    return FuzzRun(
        module,
        _stat(proc.stderr, "number_of_executed_units"),
        _stat(proc.stderr, "new_units_added"),
        elapsed,
        _failure_line(proc.stderr) if failed else None,
        found[0] if found else None,
    )


def _env() -> dict[str, str]:
    return {**os.environ, **SANITIZER_ENV}


def merge_corpus(exe: Path, corpus: Path, new: Sequence[Path]) -> int:
    """Add to ``corpus`` the inputs of the ``new`` folders that reach code or values the
    corpus does not (libFuzzer's ``-merge=1``); returns how many it added."""
    corpus = Path(corpus)
    corpus.mkdir(parents=True, exist_ok=True)
    before = sum(1 for _ in corpus.iterdir())
    proc = subprocess.run(
        [str(exe), "-merge=1", f"-max_len={MAX_LEN}", str(corpus), *(str(d) for d in new)],
        capture_output=True,
        text=True,
        env=_env(),
    )
    if proc.returncode != 0:
        raise ModelgenError(f"merging into {corpus} failed: {_failure_line(proc.stderr)}")
    return sum(1 for _ in corpus.iterdir()) - before


def replay(
    exe: Path, inputs: Sequence[Path] = (), builtin: bool = True
) -> subprocess.CompletedProcess:
    """Run a replay build on its built-in inputs (unless not ``builtin``) and the files
    ``inputs``."""
    flag = [] if builtin else ["--no-builtin"]
    return subprocess.run(
        [str(exe), *flag, *(str(p) for p in inputs)], capture_output=True, text=True, env=_env()
    )


def write_seeds(folder: Path, seeds: Mapping[str, bytes]) -> Path:
    """Write ``seeds`` (file name -> input) into ``folder``; returns it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in seeds.items():
        (folder / name).write_bytes(data)
    return folder


def fuzz_module(
    build: HarnessBuild,
    workdir: Path,
    seeds: Mapping[str, bytes],
    *,
    corpus: Path | None = None,
    runs: int | None = None,
    seconds: float | None = None,
    merge: bool = False,
    seed: int = 1,
) -> FuzzRun:
    """One module's campaign: libFuzzer from ``seeds`` and the ``corpus`` folder (read only),
    for ``runs`` executions or ``seconds``; with ``merge`` (and no failure), the inputs that
    reach new code or values are then added to ``corpus``."""
    if build.fuzz is None:
        raise ModelgenError(f"{build.module}: built without libFuzzer")
    seeds_dir = write_seeds(Path(workdir) / "seeds", seeds)
    dirs = [seeds_dir, *([corpus] if corpus is not None else [])]
    run = run_fuzzer(build.fuzz, build.module, dirs, workdir, runs=runs, seconds=seconds, seed=seed)
    if merge and corpus is not None and run.failure is None:
        added = merge_corpus(build.fuzz, corpus, [seeds_dir, Path(workdir) / "new"])
        run = dataclasses.replace(run, merged=added)
    return run


def replay_module(
    build: HarnessBuild, inputs: Sequence[Path] = (), builtin: bool = True
) -> str | None:
    """Run ``build``'s replay on its built-in inputs (unless not ``builtin``) and on
    ``inputs`` (files, or folders of them): None when every one kept the contract, else the
    one-line reason."""
    files = []
    for p in map(Path, inputs):
        files += sorted(f for f in p.iterdir() if f.is_file()) if p.is_dir() else [p]
    proc = replay(build.replay, files, builtin)
    if proc.returncode == 0 and "modelgen fuzz:" not in proc.stderr:
        return None
    return _failure_line(proc.stderr)


# -- inputs ----------------------------------------------------------------------------------
def encode_input(
    op: int,
    reals: Sequence[float],
    *,
    own: bool = True,
    steps: int | None = None,
    precision: str = "double",
) -> bytes:
    """The bytes of one harness input: operation ``op``, parameters from the input
    (``own``), for a sequence of ``steps`` steps its count, then each real raw (tag 255)."""
    out = bytearray([op % 256, 1 if own else 0])
    if steps is not None:
        count = (steps - 1) % MAX_STEPS
        out += bytes([count >> 8, count & 0xFF])
    code = "<f" if precision == "float" else "<d"
    for v in reals:
        out += bytes([RAW_TAG]) + struct.pack(code, float(v))
    return bytes(out)


def _take(values: Mapping[str, Sequence[float]], name: str, size: int) -> list[float]:
    """``values[name]``, which must have the argument's ``size`` entries."""
    got = list(values[name])
    if len(got) != size:
        raise ModelgenError(f"seed value {name!r} has {len(got)} entries, the argument {size}")
    return got


def _step_reals(target: FuzzTarget, values: Mapping[str, Sequence[float]], dt: float) -> list:
    """A step sequence's reals: the parameters, the initial states, dt, one measurement."""
    st = target.stateful
    reals = [v for p in st["params"] for v in _take(values, p["name"], p["size"])]
    reals += [v for b in st["blocks"] for v in _take(values, b["initial"], b["size"])]
    return reals + [dt] + [v for s in st["signals"] for v in _take(values, s["name"], s["size"])]


def seed_inputs(
    target: FuzzTarget,
    precision: str = "double",
    design: Mapping[str, Sequence[float]] | None = None,
    dt: float = DEFAULT_DT,
) -> dict[str, bytes]:
    """Inputs to start a corpus from, by file name: every operation at the example main.c's
    values (``example-<op>``) and, given a controller's ``design`` (:func:`controller_design`:
    its parameters and initial states by field), at the design with steps of ``dt``
    (``design-<op>``). A step sequence is the longest, on a constant measurement."""
    sets = {"example": dict(target.examples)}
    if design is not None:
        # a block starts at its initial value: the function calls take it as the block too
        blocks = {b["initial"]: b["name"] for b in (target.stateful or {}).get("blocks", ())}
        sets["design"] = {
            **target.examples,
            **design,
            **{blocks[k]: v for k, v in design.items() if k in blocks},
        }
    out = {}
    for label, values in sets.items():
        for op, name in enumerate(target.operations):
            if name == "step":
                data = encode_input(
                    op, _step_reals(target, values, dt), steps=MAX_STEPS, precision=precision
                )
            else:
                fn = target.functions[op]
                reals = [v for a in fn.inputs for v in _take(values, a.name, a.size)]
                data = encode_input(op, reals, precision=precision)
            out[f"{label}-{name}"] = data
    return out


def controller_design(recipe) -> tuple[dict[str, tuple[float, ...]], float]:
    """A controller's design values by field (its parameters, and its blocks' initial values
    under their initial-value fields) and its scenario's fixed step: slow (the design solves
    its LMIs or Riccati equations)."""
    from modelgen.codegen.controllers import designed_controller, recipe_scenario
    from modelgen.controllers.base import initial_value_field

    ctrl = designed_controller(recipe)

    def flat(v) -> tuple[float, ...]:  # a matrix block's initial value comes as a matrix
        return tuple(float(x) for x in np.asarray(v, dtype=float).reshape(-1))

    values = {k: flat(v) for k, v in ctrl.parameter_values().items()}
    values.update({initial_value_field(k): flat(v) for k, v in ctrl.initial_state().items()})
    dt = float(recipe_scenario(recipe).section("simulation").get("rk4_dt", DEFAULT_DT))
    return values, dt


# -- the modules of a build ------------------------------------------------------------------
def targets_in_build(
    build_dir: Path, models: Sequence | None = None, controllers: Sequence[str] | None = None
) -> list[tuple[FuzzTarget, str]]:
    """The harness targets of a ``modelgen build`` folder with each module's real type:
    ``models`` (Model objects; None: every catalog model the manifest lists) and the
    controller modules named ``controllers`` (None: every one it lists). A module the
    manifest does not list, or whose functions changed since it was generated, is refused."""
    from modelgen.codegen.controllers import recipe_for
    from modelgen.codegen.manifest import MANIFEST, read_manifest
    from modelgen.model.catalog import get_model, model_names

    manifest = read_manifest(Path(build_dir))
    if manifest is None:
        raise ModelgenError(f"{build_dir}: no readable {MANIFEST} (run modelgen build)")
    listed_models, listed_ctrls = manifest.get("models", {}), manifest.get("controllers", {})
    if models is None:
        foreign = [m for m in listed_models if m not in model_names()]
        if foreign:
            raise ModelgenError(
                f"{build_dir}: model {foreign[0]!r} is not a catalog model; "
                "name its spec or vehicle file with --model"
            )
        models = [get_model(m) for m in listed_models]
    out = []
    for model in models:
        out.append(_checked(model_target(model), listed_models, build_dir))
    for name in listed_ctrls if controllers is None else controllers:
        entry = listed_ctrls.get(name)
        if entry is None or "recipe" not in entry:
            raise ModelgenError(
                f"{build_dir}: no controller module {name!r} in its manifest "
                f"(it has {', '.join(listed_ctrls) or 'none'})"
            )
        recipe = recipe_for(entry["recipe"]["scenario"], entry["recipe"]["case"])
        target = controller_target(recipe, entry.get("integrator", "rk4"))
        out.append(_checked(target, listed_ctrls, build_dir))
    return out


def _checked(
    target: FuzzTarget, listed: Mapping[str, dict], build_dir: Path
) -> tuple[FuzzTarget, str]:
    entry = listed.get(target.module)
    if entry is None:
        raise ModelgenError(
            f"{build_dir}: its manifest lists no module {target.module!r} (run modelgen build)"
        )
    if entry.get("input_hash") != target.input_hash:
        raise ModelgenError(
            f"{build_dir}/{target.folder} was generated from other functions "
            f"than {target.module} has now: run modelgen build"
        )
    return target, entry.get("precision", "double")
