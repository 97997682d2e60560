"""A campaign: resolve what varies, cut the samples into chunks, run them, summarise.

Rules (the choices the issue leaves open; ``modelgen sweep`` prints them):

- The controller is designed and initialised once, at the scenario's nominal values; only the
  plant (its parameters, its initial state) varies. That is the robustness question: one
  controller, many vehicles.
- A sample is skipped as unphysical when its parameter set fails a check of the model layer
  that the nominal set passes (:func:`~modelgen.verify.sweep.sampling.unphysical_reason`);
  it is counted by reason, never clamped.
- A sample is *completed* when it was simulated; its metrics count in the percentiles only when
  it ran to the horizon (``riccati`` status ``ok``); the others are counted by status.
- Percentiles are sample values (numpy's ``inverted_cdf``), so a settling time that never comes
  (inf) stays inf instead of being interpolated.
- ``samples_per_second`` is completed samples over the campaign's wall time.
- Every sample runs the case's generated closed loop (:data:`LOOP`); a scenario with an
  ``[experiment]`` section is refused (its cases run in the sampled-data experiment loop).
- A chunk whose worker dies is run again by Dask; the summary counts the retried chunks.
- Chunk ``[a, b)`` holds samples a..b-1. Finished chunks are stored as JSON in the store folder
  under the campaign's key (scenario file, case, seed, variations, chunk size); a rerun with
  the same key loads them instead of running them again.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.codegen.backends import loop_backends
from modelgen.errors import ModelgenError
from modelgen.verify.sweep.sampling import (
    DISTURBANCE_KNOBS,
    Variation,
    draw,
    parse_variation,
    unphysical_reason,
)

__all__ = [
    "MAX_SAMPLES",
    "DEFAULT_CHUNK",
    "SweepSpec",
    "Campaign",
    "CampaignResult",
    "resolve",
    "run_chunk",
    "run_campaign",
    "choose_backend",
    "BACKENDS",
    "summary",
    "write_table",
    "write_columns",
    "RULES",
    "LOOP",
    "EXPERIMENT_LOOP",
]

#: The largest campaign run without ``--force`` (a typo of a few zeros should not occupy a
#: cluster for a day).
MAX_SAMPLES = 100_000

#: Samples per chunk (one Dask task) unless ``--chunk`` says otherwise.
DEFAULT_CHUNK = 250

#: The execution backends of the generated loop: the registered code backends that run loops
#: (:func:`~modelgen.codegen.backends.loop_backends`: its compiled C driver, its numpy module,
#: vectorised), or the first that works here (C when a compiler is found).
BACKENDS = ("auto", *loop_backends())

#: The loop every sample runs (the summary's ``loop``): the case's closed loop generated once
#: (:mod:`modelgen.codegen.loop`), sampled-data as on the vehicle, without a scenario's
#: ``[experiment]`` parts (instruments, link delay, thruster chain); a scenario with those runs
#: :data:`EXPERIMENT_LOOP` instead.
LOOP = "sampled-data (generic)"
#: The loop of an ``[experiment]`` scenario's samples (:mod:`modelgen.verify.sweep.experiment`).
EXPERIMENT_LOOP = "sampled-data experiment (instruments, link delay, firmware, thruster chain)"

#: The rules of the module docstring, one line each, as the CLI reports them.
RULES = (
    "controller designed and initialised at the nominal values; only the plant varies",
    "unphysical = fails a model-layer parameter check the nominal set passes; skipped, counted",
    "percentiles over samples that reached the horizon; p5/p50/p95 are sample values "
    "(inverted_cdf); never settling = inf",
    "sample i draws from SeedSequence(seed, spawn_key=(i,)): independent of chunks and workers",
    "each sample is the case's generated sampled-data loop: controller blocks stepped every "
    "rk4_dt with the build's tableau, plant and reference by one RK4 step with u held "
    "(zero-order hold)",
    "an [experiment] scenario: each sample is its sampled-data loop (instruments, link delay, "
    "firmware step, thruster chain), its noise seeded from SeedSequence(seed, spawn_key=(i, 1))",
)


@dataclass(frozen=True)
class SweepSpec:
    """What the user asked for (picklable: this is what each Dask task receives)."""

    scenario: str
    case: str
    samples: int
    seed: int = 0
    vary: tuple[str, ...] = ()
    vary_x0: tuple[str, ...] = ()
    chunk: int = DEFAULT_CHUNK
    force: bool = False
    backend: str = "auto"  # "auto", "c" or "numpy"; see choose_backend
    vary_disturbance: tuple[str, ...] = ()
    plugins: tuple[str, ...] = ()  # plug-in files defining case kinds (absolute paths)


@dataclass(frozen=True)
class Campaign:
    """A resolved spec: the scenario, its variations, nominal values and the campaign key."""

    spec: SweepSpec
    scenario: Any
    variations: tuple[Variation, ...]
    params: dict[str, float]
    param_order: tuple[str, ...]
    x0: np.ndarray
    states: tuple[str, ...]
    key: str
    scenario_hash: str


@dataclass
class CampaignResult:
    """The per-sample rows (sorted by sample), the wall time and how many chunks were
    loaded from the store."""

    campaign: Campaign
    rows: list[dict[str, Any]]
    seconds: float
    chunks_run: int = 0
    chunks_loaded: int = 0
    notes: list[str] = field(default_factory=list)
    backend: str = ""  # the backend that ran, and why (choose_backend)
    retried: dict[str, int] = field(default_factory=dict)  # chunk "a-b" -> extra attempts


def resolve(spec: SweepSpec, nominal_ok: bool = False) -> Campaign:
    """Check the spec against its scenario and case (one-line ModelgenErrors). ``nominal_ok``:
    a spec where nothing varies is every sample at the nominal values (``modelgen tune``
    without a robust set), not an error."""
    from modelgen.controllers.scenario import load_scenario

    if spec.samples < 1:
        raise ModelgenError(f"--samples must be >= 1, got {spec.samples}")
    if spec.samples > MAX_SAMPLES and not spec.force:
        raise ModelgenError(
            f"--samples {spec.samples} is more than {MAX_SAMPLES}: give --force "
            "to run a campaign that large"
        )
    if spec.chunk < 1:
        raise ModelgenError(f"--chunk must be >= 1, got {spec.chunk}")
    if spec.backend not in BACKENDS:
        raise ModelgenError(f"--backend must be one of {', '.join(BACKENDS)}, got {spec.backend!r}")
    if spec.seed < 0:
        raise ModelgenError(f"--seed must be >= 0, got {spec.seed}")
    plugins = _load_plugins(spec.plugins)
    sc = load_scenario(spec.scenario)
    case = sc.case(spec.case)
    model = sc.model()
    params = dict(sc.parameter_values)
    x0 = np.array(case.x0 if case.x0 is not None else sc.x0, dtype=float)
    states = tuple(s.name for s in model.states)
    what_p = f"parameter of model {model.name}" + ("" if params else " (it has none)")
    variations = [parse_variation(v, "param", params, what_p) for v in spec.vary]
    variations += [
        parse_variation(v, "x0", dict(zip(states, x0, strict=True)), f"state of model {model.name}")
        for v in spec.vary_x0
    ]
    variations += [_disturbance_variation(v, sc) for v in spec.vary_disturbance]
    if not variations and not nominal_ok:
        raise ModelgenError(
            "nothing varies: give --vary NAME=SPREAD, --vary-x0 STATE=SPREAD "
            "or --vary-disturbance amplitude|phase=SPREAD"
        )
    seen = Counter(v.column for v in variations)
    twice = [c for c, k in seen.items() if k > 1]
    if twice:
        raise ModelgenError(f"varied twice: {', '.join(twice)}")
    digest = hashlib.sha256(Path(sc.path).read_bytes()).hexdigest()
    ident = {
        "scenario": digest,
        "case": spec.case,
        "seed": spec.seed,
        "variations": [asdict(v) for v in variations],
        "chunk": spec.chunk,
        "backend": spec.backend,
        "loop": EXPERIMENT_LOOP if sc.section("experiment") else LOOP,
        "rows": 2,  # the rows' format: 2 has the event column
        **({"plugins": plugins} if plugins else {}),
    }
    key = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]
    return Campaign(
        spec,
        sc,
        tuple(variations),
        params,
        tuple(s.name for s in model.parameters),
        x0,
        states,
        key,
        digest,
    )


_PLUGINS: dict[str, str] = {}


def _load_plugins(paths: tuple[str, ...]) -> list[str]:
    """Load each plug-in file once per process (every worker resolves the spec); the
    content hashes of the files, for the campaign key."""
    from modelgen.controllers.registry import load_plugin

    digests = []
    for path in paths:
        key = str(Path(path).resolve())
        if key not in _PLUGINS:
            load_plugin(key)
            _PLUGINS[key] = hashlib.sha256(Path(key).read_bytes()).hexdigest()
        digests.append(_PLUGINS[key])
    return digests


def _disturbance_variation(text: str, scenario) -> Variation:
    """A ``--vary-disturbance`` knob, refused where it cannot change the disturbance."""
    import sympy as sp

    v = parse_variation(text, "d", DISTURBANCE_KNOBS, "disturbance knob")
    exprs = list(scenario.disturbance.exprs) if scenario.disturbance is not None else []
    if all(sp.sympify(e) == 0 for e in exprs):
        raise ModelgenError(
            f"--vary-disturbance {text!r}: the disturbance of "
            f"{scenario.path.name} is zero: nothing to vary"
        )
    if v.name == "phase" and not any(sp.sympify(e).free_symbols for e in exprs):
        raise ModelgenError(
            f"--vary-disturbance {text!r}: the disturbance of "
            f"{scenario.path.name} is constant: a phase changes nothing"
        )
    return v


def choose_backend(spec: SweepSpec) -> tuple[SweepSpec, str]:
    """The spec with a concrete backend, and why: ``auto`` is C when a compiler is found
    (:func:`~modelgen.verify.sweep.batch.find_driver_compiler`), else numpy. Both run the same
    generated loop (:data:`LOOP`); any case, any disturbance."""
    from modelgen.verify.sweep.batch import DRIVER_COMPILERS, find_driver_compiler

    campaign = resolve(spec)
    if campaign.scenario.section("experiment"):  # swept as its sampled-data loop, never generic
        from modelgen.verify.sweep.experiment import experiment_backend

        return experiment_backend(spec)
    if spec.backend == "numpy":
        return spec, "numpy (asked for)"
    cc = find_driver_compiler()
    if cc is None:
        if spec.backend == "c":
            raise ModelgenError(
                f"{campaign.scenario.name}: case {spec.case}: --backend c: its loop cannot be "
                f"compiled: no C compiler ({', '.join(DRIVER_COMPILERS)}) on this machine"
            )
        return replace(spec, backend="numpy"), "numpy (no C compiler found)"
    return replace(spec, backend="c"), f"c ({cc})"


def _sample(
    campaign: Campaign, nominal_bad: set[str], index: int
) -> tuple[dict[str, float], np.ndarray, dict[str, float], str | None]:
    """Sample ``index``: its varied values by column, x0, parameter set, skip reason."""
    values = draw(campaign.variations, campaign.spec.seed, index)
    params, x0 = dict(campaign.params), campaign.x0.copy()
    knobs = dict(DISTURBANCE_KNOBS)
    for v, value in zip(campaign.variations, values, strict=True):
        if v.target == "param":
            params[v.name] = value
        elif v.target == "d":
            knobs[v.name] = value
        else:
            x0[campaign.states.index(v.name)] = value
    reason = (
        unphysical_reason(params, nominal_bad)
        if any(v.target == "param" for v in campaign.variations)
        else None
    )
    if reason is None and not np.all(np.isfinite(x0)):
        reason = "non-finite initial state"
    cols = {v.column: value for v, value in zip(campaign.variations, values, strict=True)}
    return cols, x0, {**params, **{f"d:{k}": val for k, val in knobs.items()}}, reason


def _nominal_bad(campaign: Campaign) -> set[str]:
    from modelgen.model.params import physical_violations

    return set(physical_violations(campaign.params))


def skip_reasons(campaign: Campaign) -> list[str | None]:
    """The skip reason of every sample (None: it runs), drawn without simulating."""
    bad = _nominal_bad(campaign)
    return [_sample(campaign, bad, i)[3] for i in range(campaign.spec.samples)]


# ----------------------------------------------------------------------------- one chunk

_CONTEXT: dict[tuple, Any] = {}
_LOCK = threading.Lock()


def _context(campaign: Campaign, designed=None):
    """The designed case and its loop runner (compiled or imported), once per process and
    scenario file content (Dask workers run many chunks; threads of one worker share it). A
    case that cannot run is remembered too, so that every chunk fails at once with its line.
    ``designed``: a ScenarioSetup of the same scenario file whose cases are designed already
    (the verifier's), used instead of designing the case again."""
    from modelgen.verify.closed_loop import build_setup
    from modelgen.verify.sweep.batch import load_runner

    spec = campaign.spec
    key = (str(campaign.scenario.path), spec.case, campaign.scenario_hash, spec.backend)
    with _LOCK:
        if key not in _CONTEXT:
            try:
                setup = designed
                if setup is None or all(c.name != spec.case for c in setup.cases):
                    setup = build_setup(campaign.scenario, only=[spec.case])
                if spec.case in setup.skipped:
                    raise ModelgenError(f"{campaign.scenario.name}: case {spec.case} cannot be "
                                        f"simulated: {setup.skipped[spec.case]}")  # fmt: skip
                case = next(c for c in setup.cases if c.name == spec.case)
                _CONTEXT[key] = load_runner(setup, case, spec.backend)
            except ModelgenError as err:
                _CONTEXT[key] = err
        found = _CONTEXT[key]
    if isinstance(found, ModelgenError):
        raise ModelgenError(str(found))
    return found


def _simulate_chunk(spec: SweepSpec, start: int, stop: int):
    """The rows of samples start..stop-1 before simulation, which of them run, and what the
    loop recorded for those (None when none runs)."""
    if spec.backend not in ("c", "numpy"):
        raise ModelgenError("a chunk needs a concrete backend (see choose_backend)")
    campaign = resolve(spec)
    runner = _context(campaign)
    bad = _nominal_bad(campaign)
    rows, runnable, x0s, ps, knobs = [], [], [], [], []
    for i in range(start, stop):
        cols, x0, params, reason = _sample(campaign, bad, i)
        rows.append({"sample": i, **cols, "skipped": reason or "", "riccati": ""})
        if reason is None:
            runnable.append(len(rows) - 1)
            x0s.append(x0)
            ps.append([params[n] for n in campaign.param_order])
            knobs.append([params[f"d:{k}"] for k in DISTURBANCE_KNOBS])
    sampled = None
    if runnable:
        p = np.array(ps, dtype=float) if campaign.param_order else None
        sampled = runner.run(np.array(x0s), p, np.array(knobs, dtype=float))
    return runner.setup, runner.case, rows, runnable, sampled


def draw_samples(campaign: Campaign, start: int, stop: int) -> list[tuple]:
    """Samples start..stop-1 drawn without simulating: ``(index, columns, x0, parameters,
    skip reason)`` each (the sweep's chunks and ``modelgen tune``'s candidates draw alike)."""
    bad = _nominal_bad(campaign)
    return [(i, *_sample(campaign, bad, i)) for i in range(start, stop)]


def run_chunk(spec: SweepSpec, start: int, stop: int) -> list[dict[str, Any]]:
    """Samples start..stop-1 of the campaign: one batch run of the runnable ones, a row each
    (``sample``, the varied values, ``skipped`` reason or "", ``riccati`` status, metrics)."""
    from modelgen.verify.sweep.batch import sampled_rows
    from modelgen.verify.sweep.experiment import is_experiment, run_experiment_chunk

    campaign = resolve(spec)
    if is_experiment(campaign.scenario):
        return run_experiment_chunk(campaign, draw_samples(campaign, start, stop))
    setup, case, rows, runnable, sampled = _simulate_chunk(spec, start, stop)
    if sampled is not None:
        for k, res in zip(runnable, sampled_rows(setup, case, sampled), strict=True):
            status = res.pop("status")
            rows[k].update(riccati=status, **res)
    return rows


def chunk_trajectories(spec: SweepSpec, start: int, stop: int):
    """What the backend records for samples start..stop-1 (the report's envelope): the
    setup, the sample indices that ran, and the :class:`~modelgen.verify.sweep.batch.Sampled`
    (None when none ran)."""
    from modelgen.verify.sweep.experiment import is_experiment

    if is_experiment(resolve(spec).scenario):
        raise ModelgenError("--report: an [experiment] campaign draws no trajectory envelope "
                            "yet (--json and --table hold its metrics)")  # fmt: skip
    setup, _, rows, runnable, sampled = _simulate_chunk(spec, start, stop)
    return setup, [rows[k]["sample"] for k in runnable], sampled


# ----------------------------------------------------------------------------- the store


class ChunkStore:
    """Finished chunks of one campaign, ``<root>/<key>/chunk-<start>-<stop>.json``, written
    atomically (a rename), so a chunk is either there whole or not at all."""

    def __init__(self, root: Path, key: str) -> None:
        self.dir = Path(root) / key

    def _path(self, start: int, stop: int) -> Path:
        return self.dir / f"chunk-{start:09d}-{stop:09d}.json"

    def load(self, start: int, stop: int) -> list[dict[str, Any]] | None:
        """The rows of a stored chunk, or None."""
        path = self._path(start, stop)
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text(), parse_constant=float)
        except (OSError, ValueError):
            return None  # a damaged chunk is run again

    def save(self, start: int, stop: int, rows: list[dict[str, Any]]) -> None:
        """Store a finished chunk."""
        self.dir.mkdir(parents=True, exist_ok=True)
        path = self._path(start, stop)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(rows))  # Python's JSON keeps inf/nan as Infinity/NaN
        os.replace(tmp, path)


# ----------------------------------------------------------------------------- running


Progress = Callable[[int, int], None]


def chunks(samples: int, size: int) -> list[tuple[int, int]]:
    """The chunks [a, b) of a campaign."""
    return [(a, min(a + size, samples)) for a in range(0, samples, size)]


def run_campaign(
    spec: SweepSpec,
    *,
    client=None,
    store: Path | None = None,
    progress: Progress | None = None,
    designed=None,
) -> CampaignResult:
    """Run every chunk not in the store: on the Dask ``client`` (chunks as tasks, retried
    when a worker dies), or in this process when ``client`` is None. An ``auto`` backend is
    made concrete here (:func:`choose_backend`), so every worker runs the same one.
    ``designed``: the scenario's setup with its cases designed (the verifier's): this
    process's chunks use its case instead of designing it again."""
    spec, backend = choose_backend(spec)
    campaign = resolve(spec)
    if designed is not None and client is None:
        _context(campaign, designed)
    reasons = skip_reasons(campaign)
    if all(r is not None for r in reasons):
        common = Counter(reasons).most_common(1)[0][0]
        raise ModelgenError(
            f"every one of the {spec.samples} samples is unphysical (most "
            f"often: {common}): narrow the spread"
        )
    t0 = time.perf_counter()
    st = ChunkStore(store, campaign.key) if store is not None else None
    results: dict[int, list[dict[str, Any]]] = {}
    todo = []
    for a, b in chunks(spec.samples, spec.chunk):
        rows = st.load(a, b) if st is not None else None
        if rows is not None:
            results[a] = rows
        else:
            todo.append((a, b))
    done = sum(len(r) for r in results.values())
    say = progress or (lambda _d, _t: None)
    say(done, spec.samples)

    def finished(a: int, b: int, rows: list[dict[str, Any]]) -> None:
        nonlocal done
        results[a] = rows
        if st is not None:
            st.save(a, b, rows)
        done += len(rows)
        say(done, spec.samples)

    retried: dict[str, int] = {}
    if client is None:
        for a, b in todo:
            finished(a, b, run_chunk(spec, a, b))
    else:
        retried = _run_dask(client, spec, todo, finished)
    rows = [r for a in sorted(results) for r in results[a]]
    return CampaignResult(
        campaign,
        rows,
        time.perf_counter() - t0,
        len(todo),
        len(results) - len(todo),
        backend=backend,
        retried=retried,
    )


@dataclass(frozen=True)
class _Refused:
    """A chunk's one-line ModelgenError, returned instead of raised: Dask retries a task that
    raises, and bad input fails the same way every time."""

    message: str


def _chunk_task(spec: SweepSpec, start: int, stop: int):
    """A chunk as a Dask task: its rows, or the ModelgenError that refused it."""
    try:
        return run_chunk(spec, start, stop)
    except ModelgenError as err:
        return _Refused(str(err))


#: Retries of a chunk task that raises (a worker that dies is Dask's own rescheduling, up to
#: ``distributed.scheduler.allowed-failures`` deaths).
TASK_RETRIES = 2


def _attempts(keys: list[str], retries: int):
    """A scheduler-side function (a closure, so pickled by value: the scheduler need not
    import modelgen) giving per task key how many workers died running it (the scheduler's
    ``suspicious`` count) and how many of its ``retries`` on an exception it used."""

    def attempts(dask_scheduler=None) -> dict[str, tuple[int, int]]:
        out = {}
        for key in keys:
            ts = dask_scheduler.tasks.get(key)
            if ts is not None:
                left = getattr(ts, "retries", retries) or 0
                out[key] = (int(getattr(ts, "suspicious", 0) or 0), retries - int(left))
        return out

    return attempts


def _run_dask(client, spec: SweepSpec, todo, finished) -> dict[str, int]:
    """Run the chunks ``todo`` as Dask tasks; the chunks that needed more than one attempt
    (``"a-b"``: the extra attempts: a dead worker or a retried exception)."""
    from distributed import as_completed

    futures = {}
    for a, b in todo:
        fut = client.submit(_chunk_task, spec, a, b, pure=False, retries=TASK_RETRIES,
                            key=f"modelgen-sweep-{a}-{b}-{time.monotonic_ns()}")  # fmt: skip
        futures[fut] = (a, b)
    try:
        for fut in as_completed(futures):
            a, b = futures[fut]
            try:
                rows = fut.result()
            except Exception as err:  # a task that failed on every retry, or lost its worker
                raise ModelgenError(
                    f"chunk [{a}, {b}) failed: {type(err).__name__}: {_one_line(err)}"
                ) from None
            if isinstance(rows, _Refused):
                raise ModelgenError(rows.message)
            finished(a, b, rows)
        found = client.run_on_scheduler(_attempts([f.key for f in futures], TASK_RETRIES))
        extra = {f"{a}-{b}": sum(found.get(f.key, (0, 0))) for f, (a, b) in futures.items()}
        return {chunk: n for chunk, n in extra.items() if n}
    finally:
        for fut in futures:
            fut.release()


# ----------------------------------------------------------------------------- summary


def _percentiles(values: np.ndarray) -> dict[str, float | None]:
    if not len(values):
        return {"p5": None, "p50": None, "p95": None, "max": None}
    q = np.percentile(values, [5, 50, 95], method="inverted_cdf")
    return {"p5": float(q[0]), "p50": float(q[1]), "p95": float(q[2]), "max": float(np.max(values))}


def metric_columns(rows: list[dict[str, Any]], campaign: Campaign) -> list[str]:
    """The metric columns of the rows (everything after the fixed and the varied ones)."""
    fixed = {"sample", "skipped", "riccati", "t_end", "event",
             *(v.column for v in campaign.variations)}  # fmt: skip
    out: list[str] = []
    for r in rows:
        for k in r:
            if k not in fixed and k not in out:
                out.append(k)
    return out


def summary(result: CampaignResult) -> dict[str, Any]:
    """The summary of the issue: scenario, case, samples, completed, skipped by reason, metric
    percentiles, runs by Riccati status, seconds, samples per second; then the loop that ran
    (:data:`LOOP`), the backend, the stopped runs by status and event (``"integration_failed:
    w"``), the chunks that were retried and their extra attempts."""
    rows, c = result.rows, result.campaign
    ran = [r for r in rows if not r["skipped"]]
    ok = [r for r in ran if r["riccati"] == "ok"]
    metrics = {
        name: _percentiles(np.array([r[name] for r in ok if not math.isnan(r[name])]))
        for name in metric_columns(rows, c)
    }
    return {
        "scenario": c.scenario.name,
        "case": c.spec.case,
        "samples": len(rows),
        "completed": len(ran),
        "skipped": dict(sorted(Counter(r["skipped"] for r in rows if r["skipped"]).items())),
        "metrics": metrics,
        "riccati": dict(sorted(Counter(r["riccati"] for r in ran).items())),
        "seconds": result.seconds,
        "samples_per_second": len(ran) / result.seconds if result.seconds > 0 else None,
        "loop": EXPERIMENT_LOOP if c.scenario.section("experiment") else LOOP,
        "backend": result.backend,
        "events": _events(ran),
        "chunks_retried": len(result.retried),
        "retries": sum(result.retried.values()),
    }


def _events(ran: list[dict[str, Any]]) -> dict[str, int]:
    """The samples that stopped, by status and what stopped them: ``"left_domain: m[0]"``."""
    stopped = Counter(f"{r['riccati']}: {r['event']}" for r in ran if r["riccati"] != "ok")
    return dict(sorted(stopped.items()))


def write_table(result: CampaignResult, path: Path, fmt: str = "parquet") -> None:
    """The per-sample table as Parquet (the campaign's seed, variations and rules in its
    metadata) or CSV (:func:`write_columns`); columns: sample, the varied values
    (``param:NAME``, ``x0:NAME``), skipped (reason or empty), riccati (run status or empty),
    t_end, event (what stopped the run: a block, a domain margin, a state entry; or empty),
    the metrics."""
    c = result.campaign
    cols = [
        "sample",
        *(v.column for v in c.variations),
        "skipped",
        "riccati",
        "t_end",
        "event",
        *metric_columns(result.rows, c),
    ]
    data = {k: [r.get(k) for r in result.rows] for k in cols}
    for k in cols:
        if k not in ("sample", "skipped", "riccati", "event"):
            data[k] = [math.nan if v is None else float(v) for v in data[k]]
    meta = {
        "scenario": c.scenario.name,
        "case": c.spec.case,
        "seed": str(c.spec.seed),
        "variations": json.dumps({v.column: v.describe() for v in c.variations}),
        "rules": json.dumps(list(RULES)),
        "loop": EXPERIMENT_LOOP if c.scenario.section("experiment") else LOOP,
    }
    write_columns(data, meta, path, fmt)


def write_columns(data: dict[str, list], meta: dict[str, str], path: Path,
                  fmt: str = "parquet") -> None:  # fmt: skip
    """A table of named columns as Parquet (``meta`` in its schema metadata) or CSV, replacing
    ``path`` whole (:func:`~modelgen.atomic.replace_bytes`: a killed run leaves the old file)."""
    import pyarrow as pa

    from modelgen.atomic import replace_bytes

    table = pa.table(data).replace_schema_metadata(meta)
    sink = pa.BufferOutputStream()
    if fmt == "csv":
        import pyarrow.csv as pcsv

        pcsv.write_csv(table, sink)
    else:
        import pyarrow.parquet as pq

        pq.write_table(table, sink)
    replace_bytes(path, sink.getvalue().to_pybytes())


class dask_client:  # noqa: N801 (a context manager, used as a function)
    """A Dask client on the cluster at ``scheduler``, or on a new LocalCluster of
    ``workers`` single-threaded worker processes (default: this machine's cores); closed on
    exit. An unreachable scheduler is a one-line ModelgenError."""

    def __init__(
        self, scheduler: str | None = None, workers: int | None = None, timeout: float = 10.0
    ) -> None:
        self.scheduler, self.workers, self.timeout = scheduler, workers, timeout
        self.cluster = self.client = None

    def __enter__(self):
        import logging

        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout=self.timeout)
            except (OSError, TimeoutError, ValueError) as err:
                raise ModelgenError(
                    f"--scheduler {self.scheduler!r}: cannot reach the Dask "
                    f"scheduler ({_one_line(err)})"
                ) from None
            return self.client
        n = self.workers or os.cpu_count() or 1
        self.cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        self.client = Client(self.cluster)
        return self.client

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__
