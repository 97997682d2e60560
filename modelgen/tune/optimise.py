"""CMA-ES over the ranges: a generation's candidates as Dask tasks, checkpointed after every
generation, the best point judged again on a held-out seed set.

Rules (``modelgen tune`` prints them):

- The optimiser searches each range on [0, 1] (linear, or log with ``,log``), from the case's
  own values, with CMA-ES's step 0.25 of that scale, its default population
  4 + floor(3 ln n) and seed ``--seed + 1`` (cma reads seed 0 as "from the clock").
- A sample is infeasible when its run does not reach the horizon (it diverged, left its
  domain, the design failed) or its objective is not finite; its objective counts as +inf.
- A candidate's robust objective and each constraint are the Q-quantile over its samples
  (numpy's ``inverted_cdf``: a sample value, so an infeasible tail stays inf).
- A candidate is feasible when its robust objective is finite and every constraint holds.
  CMA-ES ranks candidates only: a generation's infeasible ones rank after its feasible ones,
  by their count of infeasible samples, then of samples breaking a constraint, then by their
  finite constraint excess, then by their objective, then by how long their samples ran
  (diverging candidates are told apart by how far they get).
- The best point is the feasible candidate of lowest training objective (the first one
  among equals); without one, the case's own values stay the best.
- ``generations = budget // population``; ``evaluations = generations * population``.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError
from modelgen.tune.evaluate import context, evaluate
from modelgen.tune.problem import TuneSpec, check_ranges

__all__ = ["RULES", "SIGMA0", "TuneResult", "population", "score", "run_tune", "summary"]

#: CMA-ES's initial step on each range's [0, 1] scale.
SIGMA0 = 0.25

RULES = (
    "CMA-ES on each range's [0, 1] scale (log with ,log), from the case's values, step "
    f"{SIGMA0}, population 4 + floor(3 ln n), cma seed = --seed + 1",
    "infeasible sample: did not reach the horizon (diverged, left its domain, not designed) "
    "or a non-finite objective; it counts as +inf",
    "robust objective and constraints: the Q-quantile over the samples (inverted_cdf)",
    "feasible candidate: finite robust objective and every constraint holding; infeasible "
    "ones rank after a generation's feasible ones (by infeasible samples, samples breaking a "
    "constraint, finite excess, objective, the longer their samples ran)",
    "best point: the feasible candidate of lowest training objective; held-out judged after",
)


def population(n: int) -> int:
    """CMA-ES's default population for ``n`` decision variables."""
    return 4 + int(3 * math.log(n))


def _quantile(values: list[float], q: float) -> float:
    if not values:
        return math.inf
    return float(np.quantile(np.array(values, dtype=float), q, method="inverted_cdf"))


def _value(expr, row: dict[str, Any]) -> float:
    if row.get("status") != "ok":
        return math.inf
    v = expr(row)
    return v if math.isfinite(v) else math.inf


def score(spec: TuneSpec, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A candidate's robust judgement on its rows: objective, constraints (quantiles), the
    infeasible and the skipped (unphysical) samples, whether it is feasible, and for the
    ranking of infeasible candidates the samples that break a constraint and the finite
    excess of the constraints' quantiles over their limits."""
    ran = [r for r in rows if not r.get("skipped")]
    obj = [_value(spec.objective, r) for r in ran]
    per = [[_value(c.expr, r) for r in ran] for c in spec.constraints]
    cons = {c.text: _quantile(v, spec.quantile) for c, v in zip(spec.constraints, per, strict=True)}
    objective = _quantile(obj, spec.quantile)
    over = [max(0.0, v - c.limit) for c, v in zip(spec.constraints, cons.values(), strict=True)]
    return {
        "objective": objective,
        "constraints": cons,
        "infeasible": sum(not math.isfinite(v) for v in obj),
        "skipped": len(rows) - len(ran),
        "feasible": math.isfinite(objective) and not any(over),
        "violations": sum(
            not v <= c.limit for c, vs in zip(spec.constraints, per, strict=True) for v in vs
        ),
        "excess": sum(e for e in over if math.isfinite(e)),
        # how far the samples got (s): among candidates whose runs all stop, longer is better
        "survived": sum(float(r.get("t_end") or 0.0) for r in ran),
    }


def _fitness(scores: list[dict[str, Any]]) -> list[float]:
    """Values CMA-ES ranks by (module docstring): the objective of a feasible candidate; after
    the worst feasible one, the infeasible ones in the order of their infeasible samples, their
    samples breaking a constraint, their finite constraint excess, their objective, then the
    longer their samples ran (equal keys, equal values)."""
    worst = max([s["objective"] for s in scores if s["feasible"]], default=0.0)
    keys = [(s["infeasible"], s["violations"], s["excess"], s["objective"], -s["survived"])
            for s in scores]  # fmt: skip
    order = sorted({k for k, s in zip(keys, scores, strict=True) if not s["feasible"]})
    return [
        s["objective"] if s["feasible"] else worst + 1.0 + order.index(k)
        for k, s in zip(keys, scores, strict=True)
    ]


@dataclass
class TuneResult:
    """A finished run: its judgements and history, what it cost."""

    spec: TuneSpec
    initial: dict[str, Any]
    best: dict[str, Any]
    history: list[dict[str, Any]]
    evaluations: int
    runs: int
    generations: int
    wall_s: float
    population: int
    stop: str
    resumed_from: int = 0
    notes: list[str] = field(default_factory=list)


def _key(spec: TuneSpec, scenario_hash: str) -> str:
    """The run's checkpoint key: everything but the budget (a larger budget continues it)."""
    ident = {k: v for k, v in asdict(spec).items() if k not in ("budget", "scenario")}
    ident["scenario"] = scenario_hash
    return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _save(path: Path, state: dict[str, Any]) -> None:
    """The checkpoint: what every generation told CMA-ES and what it found (JSON; Python's
    Infinity for a non-finite objective), replaced whole."""
    from modelgen.atomic import replace_text

    path.parent.mkdir(parents=True, exist_ok=True)
    keep = {k: state[k] for k in ("generation", "history", "best", "runs", "told")}
    replace_text(path, json.dumps(keep))  # a run killed while saving keeps the previous one


def _load(path: Path) -> dict[str, Any] | None:
    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # a damaged checkpoint: the run starts again
    if state.get("best") is not None:
        state["best"] = (tuple(state["best"][0]), state["best"][1])
    return state


def _optimiser(spec: TuneSpec, x0: list[float], pop: int, told: list):
    """CMA-ES at the start, then fed the generations ``told`` again (the same asks, the same
    tells: the state an uninterrupted run has; no evaluation repeated); and the random state
    it draws from, kept apart from numpy's global one."""
    import cma

    saved = np.random.get_state()
    u0 = [r.to_unit(v) for r, v in zip(spec.ranges, x0, strict=True)]
    es = cma.CMAEvolutionStrategy(u0, SIGMA0, {"bounds": [0, 1], "seed": spec.seed + 1,
                                               "popsize": pop, "verbose": -9})  # fmt: skip
    for X, fitness in told:
        es.ask()
        es.tell([np.array(x, dtype=float) for x in X], fitness)
        es.stop()
    rng = np.random.get_state()
    np.random.set_state(saved)
    return es, rng


@dataclass(frozen=True)
class _Refused:
    message: str


def _task(spec: TuneSpec, values: tuple[float, ...], start: int, stop: int):
    """One candidate's samples as a Dask task (a ModelgenError returned, not retried)."""
    try:
        return evaluate(spec, values, start, stop)
    except ModelgenError as err:
        return _Refused(str(err))


def _generation(spec: TuneSpec, client, candidates: list[tuple[float, ...]]):
    """The training rows of each candidate, on the Dask ``client`` or in this process."""
    n = spec.samples
    if client is None:
        return [evaluate(spec, v, 0, n) for v in candidates]
    futures = [client.submit(_task, spec, v, 0, n, pure=False, retries=2) for v in candidates]
    try:
        out = client.gather(futures)
    finally:
        for f in futures:
            f.release()
    for rows in out:
        if isinstance(rows, _Refused):
            raise ModelgenError(rows.message)
    return out


def _judged(spec: TuneSpec, values, train: dict[str, Any], heldout: dict[str, Any]):
    keep = ("objective", "constraints", "infeasible", "feasible")
    fields = {r.name: float(v) for r, v in zip(spec.ranges, values, strict=True)}
    return {"fields": fields, "train": {k: train[k] for k in keep},
            "heldout": {k: heldout[k] for k in keep}}  # fmt: skip


def check_metrics(spec: TuneSpec, rows: list[dict[str, Any]]) -> None:
    """Refuse an objective or constraint naming a metric the case's runs do not report."""
    fixed = {"sample", "skipped", "status", "event", "t_end"}
    # a run that stopped early has its metric columns too (NaN): a case whose own values
    # diverge can be tuned; only one that cannot be designed or simulated at all names none
    ran = [r for r in rows if r.get("status") not in (None, "", "not_designed")]
    known = sorted({k for r in ran for k in r} - fixed)
    if not known:
        reason = next((r["event"] for r in rows if r.get("status") == "not_designed"), "")
        raise ModelgenError(f"case {spec.case}: its own values run no sample: there is no "
                            f"metric to judge{': ' + reason if reason else ''}")  # fmt: skip
    exprs = [("--objective", spec.objective)] + [("--constraint", c.expr) for c in spec.constraints]
    for option, expr in exprs:
        for name in expr.names:
            if name not in known:
                raise ModelgenError(f"{option} {expr.text!r}: unknown metric {name!r} "
                                    f"(case {spec.case} reports: {', '.join(known)})")  # fmt: skip


Progress = Callable[[int, int], None]


def prepare(spec: TuneSpec) -> tuple[list[float], int, int, list[dict[str, Any]], float]:
    """Everything checked before a run starts (nothing written): the case's values of the
    ranges, the population, the generations, the initial point's training rows, the seconds
    this took (part of the run's wall time)."""
    t0 = time.perf_counter()
    ctx = context(spec)
    x0 = check_ranges(ctx.campaign.scenario.case(spec.case).fields, spec.ranges, spec.case)
    pop = population(len(spec.ranges))
    if spec.budget < pop:
        raise ModelgenError(f"--budget {spec.budget} is below one generation ({pop} candidates "
                            f"for {len(spec.ranges)} range(s))")  # fmt: skip
    rows = evaluate(spec, tuple(x0), 0, spec.samples)
    check_metrics(spec, rows)
    return x0, pop, spec.budget // pop, rows, time.perf_counter() - t0


def run_tune(spec: TuneSpec, *, client=None, store: Path | None = None,
             progress: Progress | None = None, after_generation=None,
             prepared=None) -> TuneResult:  # fmt: skip
    """The whole run (module docstring); resumed from ``store``'s checkpoint of the same run
    when there is one. ``after_generation(g)`` is called once each generation is saved."""
    x0, pop, generations, init_rows, before = prepared or prepare(spec)
    t0 = time.perf_counter() - before
    ctx = context(spec)
    path = Path(store) / f"{_key(spec, ctx.campaign.scenario_hash)}.json" if store else None
    state = _load(path) if path is not None and path.is_file() else None
    if state is None:
        state = {"generation": 0, "history": [], "best": None, "runs": 0, "told": []}
    resumed = state["generation"]
    state["es"], state["rng"] = _optimiser(spec, x0, pop, state["told"])
    init = score(spec, init_rows)
    say = progress or (lambda _d, _t: None)
    stop = "budget"
    while state["generation"] < generations:
        state = _step(spec, client, state)
        ended = state["es"].stop()  # as the replay of a resumed run calls it
        if path is not None:
            _save(path, state)
        say(state["generation"], generations)
        if after_generation is not None:
            after_generation(state["generation"])
        if ended:
            stop = "cma: " + ", ".join(map(str, ended))
            break
    return _finish(spec, state, init, pop, stop, resumed, t0)


def _step(spec: TuneSpec, client, state: dict[str, Any]) -> dict[str, Any]:
    """One generation: ask (the optimiser's random state kept apart from numpy's global one),
    evaluate, tell, record."""
    es = state["es"]
    saved = np.random.get_state()
    np.random.set_state(state["rng"])
    X = [np.clip(np.asarray(x, dtype=float), 0.0, 1.0) for x in es.ask()]
    state["rng"] = np.random.get_state()
    np.random.set_state(saved)
    cands = [tuple(r.from_unit(u) for r, u in zip(spec.ranges, x, strict=True)) for x in X]
    scores = [score(spec, rows) for rows in _generation(spec, client, cands)]
    saved = np.random.get_state()
    np.random.set_state(state["rng"])
    fitness = _fitness(scores)
    es.tell(X, fitness)
    state["rng"] = np.random.get_state()
    state["told"].append([[x.tolist() for x in X], fitness])
    np.random.set_state(saved)
    best = state["best"]
    for v, s in zip(cands, scores, strict=True):
        if s["feasible"] and (best is None or s["objective"] < best[1]["objective"]):
            best = (v, s)
    objs = [s["objective"] for s in scores]
    state["history"].append({
        "generation": state["generation"] + 1,
        "best": min(objs), "median": _quantile(objs, 0.5),
        "best_so_far": best[1]["objective"] if best else None,
        "infeasible": sum(s["infeasible"] for s in scores),
        "infeasible_candidates": sum(not s["feasible"] for s in scores),
    })  # fmt: skip
    state.update(best=best, generation=state["generation"] + 1,
                 runs=state["runs"] + len(cands) * spec.samples)  # fmt: skip
    return state


def _finish(spec, state, init, pop, stop, resumed, t0) -> TuneResult:
    """Judge the initial and the best point on the held-out set too."""
    x0 = tuple(check_ranges(context(spec).campaign.scenario.case(spec.case).fields,
                            spec.ranges, spec.case))  # fmt: skip
    n = spec.samples
    init_held = score(spec, evaluate(spec, x0, n, 2 * n))
    notes = _horizon_note(spec)
    if state["best"] is None:
        notes.append("no feasible candidate: the best point is the case's own values")
        best_v, best_train = x0, init
    else:
        best_v, best_train = state["best"]
    best_held = score(spec, evaluate(spec, best_v, n, 2 * n))
    done = state["generation"]
    return TuneResult(spec, _judged(spec, x0, init, init_held),
                      _judged(spec, best_v, best_train, best_held), state["history"],
                      done * pop, state["runs"] + 3 * n, done, time.perf_counter() - t0, pop,
                      stop, resumed, notes)  # fmt: skip


def _horizon_note(spec: TuneSpec) -> list[str]:
    """Say so when the generic loop runs a shorter horizon than the scenario's (``[simulation]
    rk4_horizon``, as in modelgen sweep): the metrics judge that part of the run only."""
    ctx = context(spec)
    sc = ctx.campaign.scenario
    short = sc.section("simulation").get("rk4_horizon")
    if ctx.experiment or not short or short >= sc.horizon:
        return []
    return [f"the loop runs [simulation] rk4_horizon = {short:g} s of the {sc.horizon:g} s "
            "horizon (as modelgen sweep): the metrics judge that part of the run only"]  # fmt: skip


def verdict(result: TuneResult) -> str:
    """Whether the best point beats the initial one on the held-out set, and on training."""
    i, b = result.initial, result.best
    train = b["train"]["objective"] < i["train"]["objective"]
    held = b["heldout"]["objective"] < i["heldout"]["objective"]
    if held and train:
        return "better on both sets"
    if train:
        return "better on the training set only: a win that does not carry to the held-out set"
    if held:
        return "better on the held-out set only"
    return "not better than the case's own values on either set"


def summary(result: TuneResult) -> dict[str, Any]:
    """The JSON of ``--json`` (the issue's contract, then ``population``, ``robust``,
    ``stop``, ``verdict``, ``resumed_from``, ``rules``, ``notes``)."""
    from modelgen.tune.evaluate import RULES as EVAL_RULES
    from modelgen.verify.report import json_safe

    s = result.spec
    c = context(s).campaign
    return json_safe({
        "scenario": c.scenario.name, "case": s.case, "seed": s.seed,
        "evaluations": result.evaluations, "runs": result.runs,
        "generations": result.generations, "wall_s": result.wall_s,
        "fields": {r.name: {"lo": r.lo, "hi": r.hi, "scale": "log" if r.log else "linear"}
                   for r in s.ranges},
        "objective": s.objective.text,
        "constraints": [k.text for k in s.constraints],
        "initial": result.initial, "best": result.best, "history": result.history,
        "population": result.population,
        "robust": {"samples": s.samples, "quantile": s.quantile, "vary": list(s.vary),
                   "vary_x0": list(s.vary_x0), "vary_disturbance": list(s.vary_disturbance)},
        "stop": result.stop, "verdict": verdict(result), "resumed_from": result.resumed_from,
        "rules": list(EVAL_RULES) + list(RULES), "notes": result.notes,
    })  # fmt: skip
