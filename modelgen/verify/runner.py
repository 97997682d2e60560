"""`modelgen verify`: function equivalence of everything generated, then the scenarios.

Every result is a *check* ``{"name", "passed", "detail"}``; the run passes only if every check
passes. Findings the thesis' method produces (the as-printed RDE leaving the positive definite
cone, a claim that does not hold) are checks whose expected outcome is to be *reported*: they
pass when the finding is established and documented, and fail when the machinery could not
establish it (integration failure, solver error, missing compiler...).
"""

from __future__ import annotations

import math
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.codegen.integrators import DEFAULT_INTEGRATOR
from modelgen.controllers.scenario import CLAIM_TYPES
from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.claims import ABOUT_FACTOR, claim_verdict
from modelgen.verify.equivalence_phase import (
    DEFAULT_COMPILERS,
    available_compilers,
    committed_controllers,
    float_build_check,
    manifest_check,
    summarise,
    verify_controllers,
    verify_generated,
)
from modelgen.verify.options import Progress, VerifyOptions

__all__ = ["Check", "VerifyOptions", "run_verify", "claim_verdict", "DEFAULT_COMPILERS",
           "ABOUT_FACTOR"]


# ----------------------------------------------------------------------------- scenarios


def _deviation(a, b) -> tuple[float, str]:
    """max over common samples of ||z_a - z_b||_inf / max(1, ||z_b||_inf)."""
    if a.status != b.status:
        return math.inf, f"statuses differ ({a.status} vs {b.status})"
    k = min(len(a.t), len(b.t))
    if k == 0 or not np.allclose(a.t[:k], b.t[:k]):
        return math.inf, "sample times differ"
    za, zb = a.z[:k], b.z[:k]
    # a run that breaks down ends in non-finite samples: compare the finite ones, and say so
    fin_a, fin_b = np.all(np.isfinite(za), axis=1), np.all(np.isfinite(zb), axis=1)
    if not np.array_equal(fin_a, fin_b):
        return math.inf, "non-finite at different samples"
    fin = fin_a
    za, zb = za[fin], zb[fin]
    scale = np.maximum(1.0, np.abs(zb).max(axis=1))
    dev = float(np.max(np.abs(za - zb).max(axis=1) / scale))
    dropped = int((~fin).sum())
    return dev, f"{len(za)} samples" + (f" ({dropped} non-finite on both sides, up to "
                                        f"t = {a.t[k - 1]:.4g} s)" if dropped else "")


@dataclass
class _Env:
    """What every phase of one scenario shares."""

    name: str
    workdir: Path
    gen_dir: Path
    compilers: list[str]
    float_builds: bool
    report: dict
    say: Progress
    report_dir: Path | None
    robustness: bool = False

    def check(self, suffix: str, title: str, passed: bool, detail: str) -> Check:
        """A scenario check ``<scenario>/<suffix>``."""
        return Check(f"{self.name}/{suffix}", f"{self.name}: {title}", bool(passed), detail)


def _phase_local_models(env: _Env, setup, out: dict) -> list[Check]:
    """The T-S model against the printed local matrices of ``[local_models]``."""
    sc = setup.scenario
    if not sc.local_A:
        return []
    ts = setup.ts
    loc = ts.numeric_locals()
    out["local_models"] = {"A": loc["A"].tolist(), "B": loc["B"].tolist(),
                           "rules": ts.rule_base.n_rules,
                           "mapping": [int(i) + 1 for i in ts.rule_base.mapping]}
    dA = max(float(np.abs(a - p).max()) for a, p in zip(loc["A"], sc.local_A, strict=False))
    dB = max(float(np.abs(b - p).max()) for b, p in zip(loc["B"], sc.local_B, strict=False))
    same = len(loc["A"]) == len(sc.local_A) and dA < 1e-12 and dB < 1e-12
    return [env.check("local_models", "local models reproduce the printed A^i, B^i", same,
                      f"{len(loc['A'])} local models from the analysis layer's T-S model "
                      f"({ts.rule_base.n_rules} rules); max |dA| = {dA:.1e}, "
                      f"max |dB| = {dB:.1e}")]


def _phase_designs(env: _Env, setup, out: dict) -> list[Check]:
    """Each case's design facts (report) and the verdicts on its design."""
    checks = []
    for case in setup.cases:
        entry = out["cases"].setdefault(case.name, {"kind": case.kind})
        entry["design"] = case.controller.report()
        entry["structure"] = case.controller.structure()
        if case.name in setup.skipped:
            entry["skipped"] = setup.skipped[case.name]
        for c in case.controller.design_checks():
            checks.append(env.check(f"{case.name}/{c.id}", f"{case.name}: {c.title or c.id}",
                                    c.passed, c.detail))
    return checks


def _plant_backends(env: _Env, setup, srcdir: Path) -> dict[str, Any]:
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
    plants = {"reference": cl.ReferenceBackend(plant_fns),
              "numpy": cl.NumpyBackend(load_numpy_module(plant_dir / f"{model.name}.py"))}
    if env.compilers:
        plants["c"] = cl.CBackend(compile_c_module(plant_dir, model.name, plant_fns,
                                                   env.workdir / "plant",
                                                   compiler=env.compilers[0]))
    return plants


def _reference_backends(env: _Env, setup, srcdir: Path) -> tuple[dict[str, Any], list[Check]]:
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
    res = check_module(src, module, fns, env.workdir / module, compilers=env.compilers,
                       numpy_module=src / f"{module}.py")
    summarise(res, "reference", checks)
    env.report.setdefault("equivalence", []).extend(r.to_dict() for r in res)
    out: dict[str, Any] = {"numpy": cl.NumpyBackend(load_numpy_module(src / f"{module}.py"))}
    if env.compilers:
        out["c"] = cl.CBackend(compile_c_module(src, module, fns, env.workdir / "sim" / module,
                                                compiler=env.compilers[0]))
    return out, checks


def _module_source(env: _Env, setup, case, srcdir: Path, committed: dict
                   ) -> tuple[Path, list[Check]]:
    """Where the case's generated module is: the committed one (its hash must match the
    case's functions) or one rendered here and checked against the symbolic reference."""
    from modelgen.codegen.backends.c import CConfig
    from modelgen.codegen.build import render_controller
    from modelgen.codegen.controllers import CONTROLLERS_DIR, build_targets
    from modelgen.verify.equivalence import check_module
    from modelgen.verify.stepping import check_steps

    module, checks = case.module, []
    stateful = bool(case.controller.state_blocks)
    twin = None if module in committed else _committed_twin(case, committed)
    if twin is not None:  # another scenario's committed module generates these functions
        setup.notes.append(f"{case.name}: runs committed module {twin} (the same functions, "
                           "checked by the equivalence phase)")
        module = twin
    if module in committed:
        bad = manifest_check(env.gen_dir, f"{CONTROLLERS_DIR}/{module}", committed[module])
        if not bad.passed:
            checks.append(env.check(f"{case.name}/module_files", bad.name, False, bad.detail))
        return env.gen_dir / CONTROLLERS_DIR / module, checks
    if case.spec.build and module in build_targets():
        checks.append(env.check(f"{case.name}/module_committed", f"committed {CONTROLLERS_DIR}/"
                                f"{module} present", False,
                                f"{env.gen_dir} has no {CONTROLLERS_DIR}/{module} in its manifest "
                                "although `modelgen build` generates it: the closed loops ran a "
                                "copy rendered on the fly (run `modelgen build`)"))
    src = srcdir / module
    src.mkdir(parents=True, exist_ok=True)
    for rel, text in render_controller(case.recipe).files.items():
        (src / Path(rel).name).write_text(text)
    setup.notes.append(f"{case.name}: module {module} is not in the committed build; generated "
                       f"into {src} and checked there")
    res = check_module(src, module, case.functions, env.workdir / module,
                       compilers=env.compilers, numpy_module=src / f"{module}.py")
    summarise(res, "controller", checks)
    env.report.setdefault("equivalence", []).extend(r.to_dict() for r in res)
    if stateful:
        checks += check_steps(src, module, case.controller, case.functions, DEFAULT_INTEGRATOR,
                              env.compilers, env.workdir / module,
                              f"{env.name}/{case.name}/step")
    if env.float_builds and env.compilers:
        float_build_check(render_controller(case.recipe, CConfig(precision="float")).files,
                           env.workdir / "float-src" / module, module, case.functions,
                           env.workdir / "float" / module, env.compilers,
                           "controller float build", checks, env.report["equivalence"])
    return src, checks


def _committed_twin(case, committed: dict) -> str | None:
    """A committed module whose input hash equals the case's functions' (an on-the-fly
    copy of it would be generated and checked again for nothing), else None."""
    from modelgen.codegen.controllers import module_input_hash

    for name, entry in sorted(committed.items()):
        integrator = entry.get("integrator", DEFAULT_INTEGRATOR)
        if entry.get("input_hash") == module_input_hash(case.functions, case.controller,
                                                        integrator):
            return name
    return None


def _module_matches(env: _Env, case, entry: dict) -> Check:
    """A committed module serves a case only if it generates the case's functions."""
    from modelgen.codegen.controllers import CONTROLLERS_DIR, module_input_hash

    integrator = entry.get("integrator", DEFAULT_INTEGRATOR)
    same = entry.get("input_hash") == module_input_hash(case.functions, case.controller,
                                                        integrator)
    return env.check(f"{case.name}/module", f"{case.name}: committed module {CONTROLLERS_DIR}/"
                     f"{case.module} generates this case", same,
                     "its input hash matches the case's functions" if same else
                     "its input hash differs from the case's functions (run `modelgen build`; "
                     "cases sharing a module must generate the same functions)")


def _phase_backends(env: _Env, setup, out: dict) -> tuple[dict, dict, list[Check]]:
    """The plant, the reference generator and every case in three forms: the symbolic
    reference, generated numpy, generated C."""
    from modelgen.codegen.backends.numpy import load_numpy_module
    from modelgen.codegen.compile import compile_c_module
    from modelgen.verify import closed_loop as cl

    env.say(f"{env.name}: generating controller code")
    srcdir = (env.report_dir / "generated" if env.report_dir else
              env.workdir / "scenario-src") / env.name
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
            src, more = _module_source(env, setup, case, srcdir, committed)
            checks += more
            name = src.name  # the module's folder: its own, or a committed twin's
            npb = cl.NumpyBackend(load_numpy_module(src / f"{name}.py"))
            cb = None
            if env.compilers:
                cb = cl.CBackend(compile_c_module(src, name, case.functions,
                                                  env.workdir / "sim" / name,
                                                  compiler=env.compilers[0]))
            loaded[case.module] = (npb, cb, src)
        npb, cb, src = loaded[case.module]
        if case.module in committed:
            checks.append(_module_matches(env, case, committed[case.module]))
        out["cases"][case.name]["source"] = {"module": src.name,
                                             "committed": case.module in committed,
                                             "path": str(src)}
        backends["reference"][case.name] = cl.ReferenceBackend(case.functions)
        backends["numpy"][case.name] = npb
        if cb is not None:
            backends["c"][case.name] = cb
    return plants, backends, checks


def _phase_simulate(env: _Env, setup, plants, backends, out: dict
                    ) -> tuple[dict[str, Any], list[Check]]:
    """Each case: the reference closed loop (solve_ivp) for its metrics and its own checks,
    and the generated code's closed loops against the reference on identical RK4 steps."""
    from modelgen.controllers.base import CaseRun
    from modelgen.verify import closed_loop as cl

    sc = setup.scenario
    tol = sc.section("checks")["codegen_deviation_tol"]
    signals: dict[str, Any] = {}
    checks: list[Check] = []
    for case in setup.cases:
        if case.name in setup.skipped:
            _add_entries(out, case, None)
            continue
        env.say(f"{env.name}: simulating {case.name}")
        ref = backends["reference"][case.name]
        traj = cl.simulate(setup, case, plants["reference"], ref, "ivp")
        sig = cl.evaluate_signals(setup, case, traj, ref, plants["reference"])
        signals[case.name] = sig
        metrics = dict(sig["metrics"], status=traj.status, t_event=traj.t_event,
                       integrator=traj.to_dict())
        for b in case.controller.state_blocks:
            if f"eig_{b.name}" in sig:
                e = sig[f"eig_{b.name}"]
                finite = np.isfinite(e[:, 0])
                metrics[f"min_eig_{b.name}"] = float(e[finite, 0].min()) if finite.any() else None
                metrics[f"max_eig_{b.name}"] = float(e[finite, -1].max()) if finite.any() else None
        rk_ref = cl.simulate(setup, case, plants["reference"], ref, "rk4")
        devs = {}
        for label in ("numpy", "c"):
            if case.name not in backends[label]:
                continue
            rk = cl.simulate(setup, case, plants[label], backends[label][case.name], "rk4",
                             plants["references"][label])
            dev, how = _deviation(rk, rk_ref)
            devs[label] = dev
            ok, extra = dev <= tol, ""
            growth = _growth(setup, rk_ref)
            if not ok and growth > DIVERGENCE_FACTOR:
                local = _local_deviation(setup, case, plants, backends, label, rk_ref)
                ok = local <= tol
                extra = (f"; the closed loop diverges (||x|| grows {growth:.3g}-fold), so "
                         f"rounding differences grow with it: at every sample of the symbolic "
                         f"RK4 run the generated right-hand side agrees to {local:.2e}")
            checks.append(env.check(
                f"{case.name}/codegen_{label}", f"{case.name} closed loop, generated {label} vs "
                f"symbolic reference", ok,
                f"max relative state deviation {dev:.2e} (tolerance {tol:.0e}) over {how} of RK4 "
                f"dt={sc.section('simulation')['rk4_dt']:g}, status {rk.status}{extra}"))
        metrics["codegen_deviation"] = devs
        if not env.compilers:
            env.report.setdefault("not_checked", []).append(
                f"{env.name}/{case.name}: closed loop with generated C (no C compiler)")
        x0 = setup.x0 if case.x0 is None else case.x0
        samples = {"t": sig["t"], "x": sig["x"], "xr": sig["xr"], "u": sig["u"], **sig["blocks"]}
        e0 = float(np.linalg.norm(sc.tracked_states(x0) - setup.xr0))
        run = CaseRun(metrics, traj.event, e0, samples)
        metrics.update(case.controller.run_metrics(run))
        out["cases"][case.name]["metrics"] = metrics
        if case.controller.tracks_reference:
            out.setdefault("controllers", {})[case.name] = metrics
        _add_entries(out, case, run)
        for c in case.controller.checks(run):
            checks.append(env.check(f"{case.name}/{c.id}", f"{case.name}: {c.title or c.id}",
                                    c.passed, c.detail))
    return signals, checks


#: A closed loop whose state norm grows more than this factor over its run diverges: its
#: generated-code check then also accepts agreement of the right-hand side at every sample.
DIVERGENCE_FACTOR = 100.0


def _growth(setup, traj) -> float:
    """max_k ||x_k|| / max(1, ||x_0||) over the finite samples of a run."""
    n = setup.model.n_states
    x = traj.z[:, :n]
    norms = np.linalg.norm(x[np.all(np.isfinite(x), axis=1)], axis=1)
    return float(norms.max() / max(1.0, norms[0])) if len(norms) else 0.0


def _local_deviation(setup, case, plants, backends, label: str, traj) -> float:
    """max over the finite samples of ``traj`` of the generated closed-loop right-hand side
    against the symbolic one at the same (t, z), relative to max(1, |f|)."""
    from modelgen.verify import closed_loop as cl

    f_gen = cl.closed_loop(setup, case, plants[label], backends[label][case.name],
                           plants["references"][label])[0]
    f_ref = cl.closed_loop(setup, case, plants["reference"], backends["reference"][case.name])[0]
    worst = 0.0
    for t, z in zip(traj.t, traj.z, strict=True):
        if not np.all(np.isfinite(z)):
            continue
        a, b = f_gen(t, z), f_ref(t, z)
        worst = max(worst, float(np.max(np.abs(a - b)) / max(1.0, float(np.abs(b).max()))))
    return worst


def _add_entries(out: dict, case, run) -> None:
    """A case's top-level entries of its scenario's report (a JSON contract)."""
    for key, value in case.controller.scenario_entries(run).items():
        if key in ("cases", "controllers", "claim", "claims", "notes", "seconds", "plots",
                   "local_models"):
            raise ModelgenError(f"case {case.name}: report entry {key!r} is reserved")
        if key in out:
            raise ModelgenError(f"case {case.name}: report entry {key!r} is already taken")
        out[key] = value


def _phase_claims(env: _Env, setup, out: dict) -> list[Check]:
    """The scenario's settling-time claims, read on the cases' metrics."""
    claims = setup.scenario.section("claims")
    if not any(claims.get(kind) for kind in CLAIM_TYPES):
        return []
    metrics = {n: c["metrics"] for n, c in out["cases"].items() if "metrics" in c}
    out["claim"] = claim_verdict(claims, metrics, setup.skipped)
    out["claims"] = out["claim"]  # the name of the chapter 4+ report contracts
    return [env.check("claim", "thesis claim verdict recorded", out["claim"]["established"],
                      out["claim"]["verdict"])]


def _robustness_part(part: dict, scenario, say: Progress) -> dict[str, Any]:
    """Run one robustness claim's campaign (in this process) and judge it: the fraction of
    the samples that ran whose metric is within the bound (a NaN metric, e.g. a run that broke
    down, is outside) against the claim's ``fraction``; unphysical samples are left out and
    counted."""
    from modelgen.verify.sweep.campaign import SweepSpec, run_campaign, summary

    spec = SweepSpec(str(scenario.path), part["case"], part["samples"], part["seed"],
                     tuple(part["vary"] or ()), tuple(part["vary_x0"] or ()),
                     vary_disturbance=tuple(part["vary_disturbance"] or ()))  # fmt: skip
    say(f"{scenario.name}: robustness campaign for {part['case']} ({part['samples']} samples)")
    res = run_campaign(spec)
    ran = [r for r in res.rows if not r["skipped"]]
    metric = part["metric"]
    if ran and metric not in ran[0]:
        raise ModelgenError(f"[claims] robustness: case {part['case']} has no metric {metric!r} "
                            f"(known: {', '.join(k for k in ran[0] if k not in ('sample',))})")
    below = part["below"] is not None
    lim = part["below"] if below else part["above"]
    vals = np.array([float(r[metric]) for r in ran], dtype=float)
    with np.errstate(invalid="ignore"):
        inside = (vals <= lim) if below else (vals >= lim)
    share = float(inside.mean()) if len(vals) else 0.0
    holds = bool(len(vals)) and share >= part["fraction"]
    reading = f"{metric} {'<=' if below else '>='} {lim:g} for >= {part['fraction']:.0%}"
    status = Counter(r["riccati"] for r in ran)
    ends = [float(r["t_end"]) for r in ran if r["riccati"] != "ok" and "t_end" in r]
    evidence = (f"{int(inside.sum())} of {len(vals)} samples ({share:.1%}) have {metric} "
                f"{'<=' if below else '>='} {lim:g}; status {dict(sorted(status.items()))}"
                + (f" (runs end at t = {min(ends):.3g} .. {max(ends):.3g} s)" if ends else "")
                + f"; {len(res.rows) - len(ran)} unphysical skipped; varied: "
                + ", ".join([*spec.vary, *spec.vary_x0, *spec.vary_disturbance]))
    return {"text": part["text"], "case": part["case"], "holds": holds, "reading": reading,
            "evidence": evidence, "summary": summary(res), "backend": res.backend}


def _phase_robustness(env: _Env, setup, out: dict) -> list[Check]:
    """The scenario's robustness claims: run with ``--robustness``, else listed as not
    checked (they are campaigns, kept out of the default run's time)."""
    from modelgen.controllers.scenario import ROBUSTNESS_CLAIMS

    parts = setup.scenario.section("claims").get(ROBUSTNESS_CLAIMS) or []
    if not parts:
        return []
    if not env.robustness:
        out["robustness"] = [{"text": p["text"], "case": p["case"], "holds": None,
                              "evidence": "NOT CHECKED (run modelgen verify --robustness)"}
                             for p in parts]  # fmt: skip
        env.report.setdefault("not_checked", []).extend(
            f"{env.name}: robustness claim '{p['text']}' (modelgen verify --robustness)"
            for p in parts)
        return []
    out["robustness"] = [_robustness_part(p, setup.scenario, env.say) for p in parts]
    verdicts = "; ".join(f"'{r['text']}': {'holds' if r['holds'] else 'does not hold'} "
                         f"({r['evidence']})" for r in out["robustness"])  # fmt: skip
    return [env.check("robustness", "robustness claims checked (verdicts recorded)", True,
                      verdicts)]


def _run_scenario(name: str, workdir: Path, gen_dir: Path, compilers: list[str],
                  float_builds: bool, checks: list[Check], report: dict, say: Progress,
                  report_dir: Path | None, robustness: bool = False) -> None:
    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify import closed_loop as cl

    t0 = time.perf_counter()
    sc = load_scenario(name)
    env = _Env(sc.name, workdir, gen_dir, compilers, float_builds, report, say, report_dir,
               robustness)
    if sc.section("experiment"):  # a sampled-data experiment (thesis-6.6)
        _run_experiment(sc, env, checks, say, report_dir, t0)
        return
    say(f"{sc.name}: design")
    setup = cl.build_setup(sc, progress=lambda m: say(f"{sc.name}: {m}"))
    out: dict[str, Any] = {"cases": {}}
    report["scenarios"][sc.name] = out
    checks += _phase_local_models(env, setup, out)
    checks += _phase_designs(env, setup, out)
    plants, backends, more = _phase_backends(env, setup, out)
    checks += more
    signals, more = _phase_simulate(env, setup, plants, backends, out)
    checks += more
    checks += _phase_claims(env, setup, out)
    checks += _phase_robustness(env, setup, out)
    out["notes"] = setup.notes + [n for c in out["cases"].values()
                                  for n in c.get("design", {}).get("notes", [])]
    out["seconds"] = time.perf_counter() - t0
    if report_dir is not None:
        from modelgen.verify.report import scenario_plots

        out["plots"] = scenario_plots(sc.name, setup, signals, report_dir)


def _run_experiment(sc, env: _Env, checks: list[Check], say: Progress,
                    report_dir: Path | None, t0: float) -> None:
    """A scenario with an ``[experiment]`` section: modelgen.verify.experiment's loop."""
    from modelgen.verify import experiment

    out: dict[str, Any] = {"cases": {}, "notes": []}
    env.report["scenarios"][sc.name] = out
    more, runs = experiment.run_scenario(sc, env, say)
    checks += more
    out["seconds"] = time.perf_counter() - t0
    if report_dir is not None:
        out["plots"] = experiment.plots(sc.name, runs, report_dir, out.get("sta_table"))


# ----------------------------------------------------------------------------- entry point


def _label(name: str) -> str:
    """A scenario's check prefix: its name, or a .toml file's stem."""
    return Path(name).stem if name.endswith(".toml") else name


def _crash(err: Exception) -> str:
    """``Type: message (file:line)`` of an unexpected exception, for a failed check."""
    import traceback

    where = traceback.extract_tb(err.__traceback__)[-1]
    return f"{type(err).__name__}: {err} ({Path(where.filename).name}:{where.lineno})"


def _preflight(names: Sequence[str], say: Progress) -> None:
    """Load every scenario and form every case's structure before anything is run or
    written: a bad file, kind, field, parameter set, reference expression or state block is a
    ModelgenError naming the file and the case."""
    from modelgen.codegen.controllers import ControllerRecipe, controller_functions
    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify.closed_loop import recipe_source

    for n in names:
        sc = load_scenario(n)
        for spec in sc.cases:
            say(f"{sc.name}: structure of {spec.name}")
            try:
                controller_functions(ControllerRecipe(recipe_source(sc), spec.name))
            except ModelgenError as err:
                text = str(err)
                raise ModelgenError(text if text.startswith(sc.path.name) else
                                    f"{sc.path.name}: [[case]] {spec.name}: {text}") from None


def _run_job(kind: str, name: str | None, options: VerifyOptions, gen_dir: Path, work: Path,
             compilers: list[str], say: Progress) -> tuple[list[Check], dict, dict]:
    """One independent job of a verify run, the equivalence phase or one scenario: its checks,
    its part of the report and its timing. A crash is a failed check, reported."""
    checks: list[Check] = []
    report: dict[str, Any] = {"scenarios": {}, "equivalence": []}
    t = time.perf_counter()
    if kind == "equivalence":
        generated = partial(verify_generated, references=options.references)
        for label, phase in (("verify_generated", generated),
                             ("verify_controllers", verify_controllers)):
            try:
                phase(gen_dir, work, compilers, options.float_builds, checks, report, say)
            except Exception as err:  # noqa: BLE001 - a crash is a failed check, reported
                checks.append(Check(label, label, False, f"could not run: {_crash(err)}"))
        return checks, report, {"equivalence_s": time.perf_counter() - t}
    try:
        _run_scenario(name, work, gen_dir, compilers, options.float_builds, checks, report, say,
                      options.report_dir, options.robustness)
    except ModelgenError as err:
        checks.append(Check(f"{_label(name)}/scenario", f"{name}: scenario", False, str(err)))
    except Exception as err:  # noqa: BLE001 - a crash is a failed check, reported
        checks.append(Check(f"{_label(name)}/scenario", f"{name}: scenario", False,
                            f"could not run: {_crash(err)}"))
    return checks, report, {f"scenario {name}_s": time.perf_counter() - t}


def _worker_job(kind: str, name: str | None, options: VerifyOptions, gen_dir: Path, work: Path,
                compilers: list[str]) -> tuple[list[Check], dict, dict]:
    """:func:`_run_job` in a worker process: its own work folder, the plug-ins loaded again
    (a spawned process starts with the built-in kinds only), no progress display."""
    from modelgen.controllers.registry import load_plugin

    for plugin in options.plugins:
        load_plugin(plugin)
    work.mkdir(parents=True, exist_ok=True)
    return _run_job(kind, name, options, gen_dir, work, compilers, lambda _m: None)


def _run_jobs_in_parallel(jobs: list[tuple[str, str | None]], options: VerifyOptions,
                          gen_dir: Path, work: Path, compilers: list[str], say: Progress):
    """The jobs on ``options.jobs`` worker processes (:func:`modelgen.parallel.run_in_processes`:
    spawned, results in the jobs' order, so the report and the check list do not depend on
    which finished first)."""
    from modelgen.parallel import run_in_processes

    calls = [(_worker_job, (kind, arg, options, gen_dir, work / f"job-{k}", compilers))
             for k, (kind, arg) in enumerate(jobs)]  # fmt: skip
    return run_in_processes(calls, options.jobs, [arg or kind for kind, arg in jobs], say)


def _merge_report(report: dict[str, Any], part: dict[str, Any]) -> None:
    """One job's part of the report into the whole (scenarios by name, lists extended)."""
    for key, value in part.items():
        if key == "scenarios":
            report["scenarios"].update(value)
        elif isinstance(value, list):
            have = report.setdefault(key, [])
            have += [v for v in value if key != "not_checked" or v not in have]
        else:
            report[key] = value


def run_verify(options: VerifyOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Run the verification and return the JSON report (also written when report_dir is set)."""
    from modelgen.codegen.build import default_out_dir
    from modelgen.controllers.scenario import scenario_names
    from modelgen.verify.parts import merge_parts, with_parts

    say = progress or (lambda _m: None)
    t0 = time.perf_counter()
    checks: list[Check] = []
    report: dict[str, Any] = {"passed": False, "checks": [], "scenarios": {}, "equivalence": []}
    gen_dir = Path(options.generated_dir) if options.generated_dir else default_out_dir()
    names = options.scenarios if options.scenarios is not None else scenario_names()
    names = with_parts(names)  # a scenario's parts run with it (modelgen.verify.parts)
    known = scenario_names()
    for n in names:
        if not n.endswith(".toml") and n not in known:
            raise ModelgenError(f"unknown scenario {n!r} (known: {', '.join(known) or 'none'})")
    if not options.skip_scenarios:
        _preflight(names, say)
    if options.report_dir is not None:
        options.report_dir.mkdir(parents=True, exist_ok=True)
    timing: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="modelgen-verify-") as tmp:
        work = Path(tmp)
        not_checked: list[str] = report.setdefault("not_checked", [])
        compilers = available_compilers(options.compilers, checks, not_checked)
        jobs = ([("equivalence", None)] if not options.skip_equivalence else []) + \
            ([("scenario", n) for n in names] if not options.skip_scenarios else [])
        if options.jobs > 1 and len(jobs) > 1:
            results = _run_jobs_in_parallel(jobs, options, gen_dir, work, compilers, say)
        else:
            results = (_run_job(kind, arg, options, gen_dir, work, compilers, say)
                       for kind, arg in jobs)
        for more_checks, part, seconds in results:
            checks += more_checks
            _merge_report(report, part)
            timing.update(seconds)
    merge_parts(report)
    timing["total_s"] = time.perf_counter() - t0
    report["checks"] = [c.to_dict() for c in checks]
    report["passed"] = bool(checks) and all(c.passed for c in checks)
    report["timing"] = timing
    report["generated_dir"] = str(gen_dir)
    if options.report_dir is not None:
        from modelgen.verify.report import write_report

        write_report(report, options.report_dir)
    return report
