"""`modelgen verify`: function equivalence of everything generated, then the scenarios.

Every result is a *check* ``{"name", "passed", "detail"}``; the run passes only if every check
passes. Findings the thesis' method produces (the as-printed RDE leaving the positive definite
cone, a claim that does not hold) are checks whose expected outcome is to be *reported*: they
pass when the finding is established and documented, and fail when the machinery could not
establish it (integration failure, solver error, missing compiler...).
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError

__all__ = ["Check", "VerifyOptions", "run_verify", "claim_verdict", "DEFAULT_COMPILERS",
           "ABOUT_FACTOR"]

DEFAULT_COMPILERS = ("gcc", "clang")

#: "about T s" in a settling-time claim is read as "within ABOUT_FACTOR * T". A modelgen reading
#: of the word, not derived from the thesis; on thesis-3.5 the verdict does not depend on it (the
#: well-posed RDE never enters the 2 % band within the horizon).
ABOUT_FACTOR = 1.25


@dataclass
class Check:
    """One verification result."""

    name: str
    passed: bool
    detail: str

    def to_dict(self) -> dict[str, Any]:
        """The JSON form ``{"name", "passed", "detail"}`` of the report's ``checks`` list."""
        return {"name": self.name, "passed": bool(self.passed), "detail": self.detail}


@dataclass
class VerifyOptions:
    """What to verify and where to write the report."""

    scenarios: tuple[str, ...] | None = None  # None: every shipped scenario
    generated_dir: Path | None = None  # None: the repository's generated/
    report_dir: Path | None = None
    compilers: tuple[str, ...] = DEFAULT_COMPILERS
    float_builds: bool = True
    skip_equivalence: bool = False
    skip_scenarios: bool = False


Progress = Callable[[str], None]


def _settles(v: float | None) -> str:
    return "never settles within the horizon" if v is None else f"settles at {v:.3g} s"


def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None:
        return "never"
    return f"{v:.{digits}g}"


# ----------------------------------------------------------------------------- equivalence


def _available_compilers(names: Sequence[str], checks: list[Check]) -> list[str]:
    from modelgen.codegen.compile import find_compiler

    found = []
    for cc in names:
        if find_compiler(cc) is None:
            checks.append(Check(f"compiler {cc}", False,
                                f"C compiler {cc!r} not found on this machine: generated C not "
                                f"checked with it"))
        else:
            found.append(cc)
    return found


def _summarise(results, label: str, checks: list[Check]) -> None:
    """One check per (module, function, implementation) result."""
    for r in results:
        name = f"equivalence {label} {r.module}.{r.function} [{r.implementation}, {r.precision}]"
        if r.message:
            checks.append(Check(name, False, r.message))
            continue
        detail = (f"worst scaled error {r.worst_error:.2e} <= {r.tolerance:.0e} over {r.points} "
                  f"output-points" if r.passed else
                  f"worst scaled error {r.worst_error:.2e} > {r.tolerance:.0e}")
        if r.worst_input:
            detail += (f" (raw {r.worst_raw_error:.2e}, kappa {r.worst_condition:.3g}, output "
                       f"{r.worst_output}, at {json.dumps(r.worst_input)})")
        if r.singular_points:
            detail += f"; {r.singular_points} singular point(s) skipped"
        checks.append(Check(name, r.passed, detail))


def _verify_generated(gen_dir: Path, workdir: Path, compilers: list[str], float_builds: bool,
                      checks: list[Check], report: dict, say: Progress) -> None:
    from modelgen.codegen.build import MANIFEST, render_model
    from modelgen.codegen.standard import STANDARD_FUNCTIONS, model_functions
    from modelgen.model.catalog import get_model, model_names
    from modelgen.verify.equivalence import check_module

    manifest_path = gen_dir / MANIFEST
    if not manifest_path.is_file():
        checks.append(Check("generated code present", False,
                            f"no {MANIFEST} in {gen_dir}: nothing generated to verify (run "
                            "`modelgen build`)"))
        return
    try:
        manifest = json.loads(manifest_path.read_text())
    except ValueError as err:
        checks.append(Check("generated code present", False, f"{manifest_path}: invalid JSON "
                            f"({err})"))
        return
    models = manifest.get("models", {})
    checks.append(Check("generated code present", bool(models),
                        f"{len(models)} model(s) in {manifest_path}"))
    results_json = report.setdefault("equivalence", [])
    for name, entry in sorted(models.items()):
        say(f"equivalence: {name}")
        # 1. the files are those the manifest lists (a hand edit changes the hash)
        checks.append(_manifest_check(gen_dir, name, entry))
        if name not in model_names():
            checks.append(Check(f"generated {name}: symbolic reference", False,
                                f"model {name!r} is not in the catalog: its generated code "
                                "cannot be checked against a symbolic reference"))
            continue
        model = get_model(name)
        if entry.get("input_hash") != model.content_hash:
            checks.append(Check(f"generated {name}: up to date", False,
                                "input hash in the manifest differs from the model's "
                                "content hash: generated/ is stale (run `modelgen build`)"))
        precision = entry.get("precision", "double")
        names = [f for f in STANDARD_FUNCTIONS if f != "rhs_jac_u" or model.inputs]
        fns = model_functions(model, names)
        pvals = _parameter_values(model)
        res = check_module(gen_dir / name, name, fns, workdir / "generated" / name, model=model,
                           precision=precision, compilers=compilers, parameter_values=pvals,
                           numpy_module=gen_dir / name / f"{name}.py")
        _summarise(res, "generated", checks)
        results_json += [r.to_dict() for r in res]
        if float_builds and precision == "double" and compilers:
            _float_build_check(render_model(model, "float").files, workdir / "float" / name,
                               name, fns, workdir / "float-build" / name, compilers,
                               "float build", checks, results_json, model=model,
                               parameter_values=pvals)


def _float_build_check(files: dict[str, str], fdir: Path, module: str, fns, workdir: Path,
                       compilers: list[str], label: str, checks: list[Check],
                       results_json: list, **reference) -> None:
    """Write the C files of a float rendering into ``fdir`` and check them with the first
    compiler (float builds exist only as C; their numpy twin is the double module)."""
    from modelgen.verify.equivalence import check_module

    fdir.mkdir(parents=True, exist_ok=True)
    for rel, text in files.items():
        if rel.endswith((".c", ".h")):
            (fdir / Path(rel).name).write_text(text)
    res = check_module(fdir, module, fns, workdir, precision="float", compilers=compilers[:1],
                       **reference)
    _summarise(res, label, checks)
    results_json += [r.to_dict() for r in res]


def _manifest_check(gen_dir: Path, name: str, entry: dict) -> Check:
    """The files of one manifest entry exist and carry the manifest's SHA-256."""
    import hashlib

    bad = []
    for rel, sha in entry.get("files", {}).items():
        path = gen_dir / rel
        if not path.is_file():
            bad.append(f"{rel} missing")
        elif hashlib.sha256(path.read_bytes()).hexdigest() != sha:
            bad.append(f"{rel} differs from the manifest hash (edited by hand?)")
    return Check(f"generated {name}: files match manifest", not bad,
                 "; ".join(bad) or f"{len(entry.get('files', {}))} files")


def committed_controllers(gen_dir: Path) -> dict[str, dict]:
    """The ``controllers`` section of ``gen_dir/manifest.json`` (empty when absent)."""
    from modelgen.codegen.build import MANIFEST

    try:
        return dict(json.loads((gen_dir / MANIFEST).read_text()).get("controllers", {}))
    except (OSError, ValueError, AttributeError):
        return {}


def _verify_controllers(gen_dir: Path, workdir: Path, compilers: list[str], float_builds: bool,
                        checks: list[Check], report: dict, say: Progress) -> None:
    """The committed controller modules: manifest hashes, up to date, C and numpy against the
    symbolic reference (double, and a float build rendered in memory)."""
    from modelgen.codegen.build import render_controller
    from modelgen.codegen.controllers import (
        CONTROLLERS_DIR,
        controller_functions,
        functions_hash,
        recipe_for,
    )
    from modelgen.verify.equivalence import check_module

    results_json = report.setdefault("equivalence", [])
    for name, entry in sorted(committed_controllers(gen_dir).items()):
        say(f"equivalence: controller {name}")
        label = f"{CONTROLLERS_DIR}/{name}"
        checks.append(_manifest_check(gen_dir, label, entry))
        try:
            recipe = recipe_for(**entry.get("recipe", {}))
        except (ModelgenError, TypeError) as err:
            checks.append(Check(f"generated {label}: symbolic reference", False,
                                f"manifest recipe {entry.get('recipe')!r} unusable: {err}"))
            continue
        if recipe.module != name:
            checks.append(Check(f"generated {label}: symbolic reference", False,
                                f"manifest recipe names module {recipe.module!r}"))
            continue
        fns = controller_functions(recipe)
        fresh = entry.get("input_hash") == functions_hash(fns)
        checks.append(Check(f"generated {label}: up to date", fresh,
                            "input hash matches the controller's functions" if fresh else
                            "input hash in the manifest differs from the controller's functions:"
                            " generated/ is stale (run `modelgen build`)"))
        precision = entry.get("precision", "double")
        src = gen_dir / CONTROLLERS_DIR / name
        res = check_module(src, name, fns, workdir / "generated" / CONTROLLERS_DIR / name,
                           precision=precision, compilers=compilers,
                           numpy_module=src / f"{name}.py")
        _summarise(res, "generated controller", checks)
        results_json += [r.to_dict() for r in res]
        if float_builds and precision == "double" and compilers:
            _float_build_check(render_controller(recipe, "float").files,
                               workdir / "float" / CONTROLLERS_DIR / name, name, fns,
                               workdir / "float-build" / CONTROLLERS_DIR / name, compilers,
                               "controller float build", checks, results_json)


def _parameter_values(model) -> dict[str, float] | None:
    if not model.parameters or not model.default_parameter_set:
        return None
    import warnings

    from modelgen.model.params import load_parameter_set

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        values = load_parameter_set(model.default_parameter_set).values
    return {str(k): float(v) for k, v in values.items()}


# ----------------------------------------------------------------------------- scenarios


def _deviation(a, b) -> tuple[float, str]:
    """max over common samples of ||z_a - z_b||_inf / max(1, ||z_b||_inf)."""
    if a.status != b.status:
        return math.inf, f"statuses differ ({a.status} vs {b.status})"
    k = min(len(a.t), len(b.t))
    if k == 0 or not np.allclose(a.t[:k], b.t[:k]):
        return math.inf, "sample times differ"
    za, zb = a.z[:k], b.z[:k]
    scale = np.maximum(1.0, np.abs(zb).max(axis=1))
    dev = float(np.max(np.abs(za - zb).max(axis=1) / scale))
    return dev, f"{k} samples"


def _run_scenario(name: str, workdir: Path, gen_dir: Path, compilers: list[str],
                  float_builds: bool, checks: list[Check], report: dict, say: Progress,
                  report_dir: Path | None) -> None:
    from modelgen.codegen.build import render_controller, render_model
    from modelgen.codegen.compile import compile_c_module
    from modelgen.codegen.controllers import CONTROLLER_MODULES, CONTROLLERS_DIR
    from modelgen.codegen.numpy import load_numpy_module
    from modelgen.codegen.standard import model_functions
    from modelgen.controllers import pdc
    from modelgen.verify import closed_loop as cl
    from modelgen.verify.equivalence import check_module
    from modelgen.verify.scenario import load_scenario

    t0 = time.perf_counter()
    sc = load_scenario(name)
    name = sc.name
    say(f"{name}: design")
    setup = cl.build_setup(sc, progress=lambda m: say(f"{name}: {m}"))
    model = setup.model
    out: dict[str, Any] = {}
    report["scenarios"][name] = out
    pref = f"{name}:"

    # -- the T-S model against the printed local matrices
    loc = setup.ts.numeric_locals()
    out["local_models"] = {"A": loc["A"].tolist(), "B": loc["B"].tolist(),
                           "rules": setup.ts.rule_base.n_rules,
                           "mapping": [int(i) + 1 for i in setup.ts.rule_base.mapping]}
    dA = max(float(np.abs(a - p).max()) for a, p in zip(loc["A"], sc.local_A, strict=False))
    dB = max(float(np.abs(b - p).max()) for b, p in zip(loc["B"], sc.local_B, strict=False))
    same = len(loc["A"]) == len(sc.local_A) and dA < 1e-12 and dB < 1e-12
    checks.append(Check(f"{pref} local models reproduce the printed A^i, B^i", same,
                        f"{len(loc['A'])} local models from the analysis layer's T-S model "
                        f"({setup.ts.rule_base.n_rules} rules); max |dA| = {dA:.1e}, "
                        f"max |dB| = {dB:.1e}"))

    # -- LMIs
    lmi = setup.lmi
    if "lmi_pdc" in lmi:
        res = lmi["lmi_pdc"]
        out["lmi_pdc"] = {"status": res.status, "gains": None if res.gains is None else
                          [g.tolist() for g in res.gains],
                          "lyapunov": None if res.lyapunov is None else res.lyapunov.tolist(),
                          "decay_rate": res.decay_rate, "solve_time_s": res.solve_time_s,
                          "solver": res.solver, "relaxation": res.relaxation,
                          "gain_bound": res.gain_bound, "max_eigenvalue": res.max_eigenvalue,
                          "solves": res.solves}
        stab = None
        if res.feasible:
            stab = max(float(np.linalg.eigvals(A - B @ K).real.max())
                       for A, B, K in zip(loc["A"], loc["B"], res.gains, strict=True))
        checks.append(Check(
            f"{pref} LMI PDC gains certified and stabilising", bool(res.feasible and stab < 0),
            f"{res.relaxation} conditions, {res.solver} {res.status} in {res.solve_time_s:.2f} s "
            f"({res.solves} solves); decay rate {_fmt(res.decay_rate)} under ||K_i|| <= "
            f"{_fmt(res.gain_bound)}; worst LMI eigenvalue {_fmt(res.max_eigenvalue)} (numpy); "
            f"max Re eig(A_i - B_i K_i) = {_fmt(stab)}"))
    for other in ("lmi_pdc_tuan2001", "lmi_pdc_tanaka-wang"):
        if other in lmi and "lmi_pdc" in lmi:
            o, base = lmi[other], lmi["lmi_pdc"]
            out[other.replace("-", "_")] = {"status": o.status, "decay_rate": o.decay_rate,
                                            "solve_time_s": o.solve_time_s,
                                            "relaxation": o.relaxation}
            tw, tu = (base, o) if base.relaxation == "tanaka-wang" else (o, base)
            # Certified rates lie in [a, a*] per relaxation, a* the true optimum, and the
            # bisection stops with a* < a + tol max(1, a); a*_TW <= a*_Tuan (Tanaka-Wang's
            # conditions imply Tuan's) so tu >= tw - tol max(1, a) is the allowance.
            slack = pdc.DEFAULT_BISECTION_TOL * max(1.0, tu.decay_rate or 0.0)
            ok = tw.feasible and tu.feasible and tu.decay_rate >= tw.decay_rate - slack
            checks.append(Check(
                f"{pref} Tuan et al. (2001) relaxation at least as good as Tanaka-Wang", ok,
                f"max decay rate under the same gain bound: Tuan {_fmt(tu.decay_rate, 4)}, "
                f"Tanaka-Wang {_fmt(tw.decay_rate, 4)} (Tanaka-Wang's conditions imply Tuan's, "
                f"so Tuan's optimum cannot be lower, up to the bisection bracket {slack:.1e})"))
    if "thesis_gains_certified" in lmi:
        c, p = lmi["thesis_gains_certified"], lmi["thesis_gains_as_printed_sign"]
        out["thesis_gains"] = {"minus_convention": c.to_dict(), "plus_as_printed": p.to_dict()}
        answered = c.status in ("feasible", "infeasible") and p.status in ("feasible",
                                                                           "infeasible")
        checks.append(Check(
            f"{pref} printed K_i certified by a common P (finding)", answered,
            f"with u = -K Delta: {c.status}" + (f", certified decay rate {c.decay_rate:.4g}"
                                                  if c.feasible else "")
            + f"; with the printed tau = +K Delta: {p.status}"))

    # -- RDE design
    if setup.design is not None:
        out["rde_design"] = setup.design.to_dict()
        rde_case = next((c for c in setup.cases if c.kind == "rde"), None)
        if rde_case is not None:  # Lemma 4's eq. 3.23 at the initial state (a finding)
            x_pts = np.column_stack([setup.x0, setup.xr0])
            out["rde_design"]["lemma4_eq_3_23"] = rde_case.controller.lemma4_diagnostics(x_pts)

    # -- code generation of every controller, and of the plant
    say(f"{name}: generating controller code")
    srcdir = (report_dir / "generated" if report_dir else workdir / "scenario-src") / name
    srcdir.mkdir(parents=True, exist_ok=True)
    plant_fns = model_functions(model, ("rhs",))
    plant_dir = gen_dir / model.name
    if not (plant_dir / f"{model.name}.c").is_file():
        plant_dir = srcdir / "plant"
        plant_dir.mkdir(parents=True, exist_ok=True)
        for rel, text in render_model(model).files.items():
            (plant_dir / Path(rel).name).write_text(text)
        setup.notes.append(f"plant code rendered on the fly (no {model.name} in {gen_dir})")
    backends: dict[str, dict[str, Any]] = {"reference": {}, "numpy": {}, "c": {}}
    plants = {"reference": cl.ReferenceBackend(plant_fns),
              "numpy": cl.NumpyBackend(load_numpy_module(plant_dir / f"{model.name}.py"))}
    if compilers:
        plants["c"] = cl.CBackend(compile_c_module(plant_dir, model.name, plant_fns,
                                                   workdir / "plant", compiler=compilers[0]))
    committed = committed_controllers(gen_dir)
    loaded: dict[str, tuple[Any, Any]] = {}  # module -> (numpy backend, C backend or None)
    for case in setup.cases:
        module = case.module
        if module not in loaded:
            if module in committed:
                # the committed files themselves (their equivalence is checked with generated/)
                src = gen_dir / CONTROLLERS_DIR / module
                bad = _manifest_check(gen_dir, f"{CONTROLLERS_DIR}/{module}", committed[module])
                if not bad.passed:
                    checks.append(Check(f"{pref} {bad.name}", False, bad.detail))
            else:
                # not part of the build (e.g. the as-printed RDE): generated here, and checked
                if module in CONTROLLER_MODULES:  # ... but the build ships this one
                    checks.append(Check(
                        f"{pref} committed {CONTROLLERS_DIR}/{module} present", False,
                        f"{gen_dir} has no {CONTROLLERS_DIR}/{module} in its manifest although "
                        "`modelgen build` generates it: the closed loops ran a copy rendered on "
                        "the fly (run `modelgen build`)"))
                src = srcdir / module
                src.mkdir(parents=True, exist_ok=True)
                for rel, text in render_controller(case.recipe).files.items():
                    (src / Path(rel).name).write_text(text)
                setup.notes.append(f"{case.name}: module {module} is not in the committed "
                                   f"build; generated into {src} and checked there")
                res = check_module(src, module, case.functions, workdir / module,
                                   compilers=compilers, numpy_module=src / f"{module}.py")
                _summarise(res, "controller", checks)
                report.setdefault("equivalence", []).extend(r.to_dict() for r in res)
                if float_builds and compilers:
                    _float_build_check(render_controller(case.recipe, "float").files,
                                       workdir / "float-src" / module, module, case.functions,
                                       workdir / "float" / module, compilers,
                                       "controller float build", checks, report["equivalence"])
            npb = cl.NumpyBackend(load_numpy_module(src / f"{module}.py"))
            cb = None
            if compilers:
                cb = cl.CBackend(compile_c_module(src, module, case.functions,
                                                  workdir / "sim" / module,
                                                  compiler=compilers[0]))
            loaded[module] = (npb, cb)
        npb, cb = loaded[module]
        out.setdefault("controller_sources", {})[case.name] = {
            "module": module, "committed": module in committed,
            "path": str(gen_dir / CONTROLLERS_DIR / module if module in committed
                        else srcdir / module)}
        backends["reference"][case.name] = cl.ReferenceBackend(case.functions)
        backends["numpy"][case.name] = npb
        if cb is not None:
            backends["c"][case.name] = cb

    # -- simulations: the reference (solve_ivp) for metrics, RK4 for code-level deviation
    tol = sc.section("checks")["codegen_deviation_tol"]
    controllers_out: dict[str, Any] = {}
    out["controllers"] = controllers_out
    signals: dict[str, Any] = {}
    for case in setup.cases:
        say(f"{name}: simulating {case.name}")
        ref = backends["reference"][case.name]
        traj = cl.simulate(setup, case, plants["reference"], ref, "ivp")
        sig = cl.evaluate_signals(setup, case, traj, ref)
        signals[case.name] = sig
        metrics = dict(sig["metrics"])
        metrics["status"] = traj.status
        metrics["t_event"] = traj.t_event
        metrics["integrator"] = traj.to_dict()
        if "eig_P" in sig:
            e = sig["eig_P"]
            metrics["min_eig_P"] = float(np.nanmin(e[:, 0]))
            metrics["max_eig_P"] = float(np.nanmax(e[:, -1]))
        controllers_out[case.name] = metrics
        # code-level comparison on identical RK4 steps
        rk_ref = cl.simulate(setup, case, plants["reference"], ref, "rk4")
        devs = {}
        for label in ("numpy", "c"):
            if case.name not in backends[label]:
                continue
            rk = cl.simulate(setup, case, plants[label], backends[label][case.name], "rk4")
            dev, how = _deviation(rk, rk_ref)
            devs[label] = dev
            checks.append(Check(
                f"{pref} {case.name} closed loop, generated {label} vs symbolic reference",
                dev <= tol, f"max relative state deviation {dev:.2e} (tolerance {tol:.0e}) over "
                f"{how} of RK4 dt={sc.section('simulation')['rk4_dt']:g}, status "
                f"{rk.status}"))
        metrics["codegen_deviation"] = devs
        if not compilers:
            checks.append(Check(f"{pref} {case.name} closed loop with generated C", False,
                                "no C compiler: not checked"))

    # -- findings and checks per controller
    if "rde_as_printed" in controllers_out:
        m = controllers_out["rde_as_printed"]
        out["rde_as_printed"] = {"status": m["status"], "t_event": m["t_event"],
                                 "event": m["integrator"]["event"]}
        established = m["status"] in ("ok", "finite_escape", "lost_positive_definiteness")
        ev = m["integrator"]["event"]
        detail = (f"eq. 3.27 as printed from {setup.design.p0_rule}: "
                  + ("P stays positive definite and bounded over the horizon"
                     if m["status"] == "ok" else
                     f"{m['status'].replace('_', ' ')} at t = {m['t_event']:.4g} s "
                     f"(eig P = {[round(v, 6) for v in ev.get('eig_P', [])]})"))
        checks.append(Check(f"{pref} as-printed RDE behaviour reported (finding)", established,
                            detail))
    if "rde_stable" in controllers_out:
        m = controllers_out["rde_stable"]
        case = next(c for c in setup.cases if c.name == "rde_stable")
        bound = case.controller.forward_flow_bound()
        ok = m["status"] == "ok" and m["min_eig_P"] > 0 and m["max_eig_P"] <= bound * (1 + 1e-9)
        checks.append(Check(f"{pref} well-posed RDE keeps P positive definite and bounded", ok,
                            f"status {m['status']}; eig P in [{m['min_eig_P']:.4g}, "
                            f"{m['max_eig_P']:.4g}], a-priori bound {bound:.4g}"))
        frac = sc.section("checks")["final_error_tol"]
        e0 = float(np.linalg.norm(setup.x0 - setup.xr0))
        checks.append(Check(
            f"{pref} well-posed RDE tracks the reference", m["final_error"] <= frac * e0,
            f"final ||Delta|| = {m['final_error']:.4g} vs {frac:g} * ||Delta(0)|| = "
            f"{frac * e0:.4g} ([checks] final_error_tol: a threshold chosen after seeing the "
            f"first simulation, not derived from Theorem 2, whose eq. 3.20 only bounds the "
            f"limsup); IAE {m['iae']:.4g}; all states, 2 % band: "
            f"{_settles(m['settling_time_s'])}"))
    for nm in ("lmi_pdc", "thesis_pdc"):
        if nm in controllers_out:
            m = controllers_out[nm]
            checks.append(Check(f"{pref} {nm} simulated", m["status"] == "ok",
                                f"final ||Delta|| = {m['final_error']:.4g}, IAE {m['iae']:.4g},"
                                f" all states, 2 % band: {_settles(m['settling_time_s'])}"))

    # -- the thesis' claim
    claims = sc.section("claims")
    if claims.get("rde_settling_s") or claims.get("lmi_settling_s"):
        out["claim"] = claim_verdict(claims, controllers_out)
        checks.append(Check(f"{pref} claim 'RDE ~{claims.get('rde_settling_s')} s vs LMI > "
                            f"{claims.get('lmi_settling_s')} s' verdict recorded",
                            out["claim"]["established"], out["claim"]["verdict"]))
    out["notes"] = setup.notes + (list(setup.design.notes) if setup.design else [])
    out["seconds"] = time.perf_counter() - t0
    if report_dir is not None:
        from modelgen.verify.report import scenario_plots

        out["plots"] = scenario_plots(name, setup, signals, report_dir)


def claim_verdict(claims: dict, ctrl: dict) -> dict[str, Any]:
    """The verdict on a scenario's settling-time claim from the controllers' metrics.

    The RDE half holds when the well-posed RDE settles (2 % band, on the claim's states) within
    :data:`ABOUT_FACTOR` x the claimed time (modelgen's reading of "about"); the LMI half when
    every PDC controller needs more than the claimed time (or never settles). ``established`` is
    False, and the verdict says ``NOT CHECKED``, when a claimed half has no simulated controller
    to be read on: verification reports what it could not check instead of passing it.
    """
    key = "settling_time_claim_states_s" if claims.get("states") else "settling_time_s"
    states = ", ".join(claims.get("states") or ["all states"])
    rde = ctrl.get("rde_stable", {}).get(key) if "rde_stable" in ctrl else None
    rde_printed = ctrl.get("rde_as_printed", {})
    lmis = {k: ctrl[k].get(key) for k in ("lmi_pdc", "thesis_pdc") if k in ctrl}
    parts = []
    rde_ok = None
    if claims.get("rde_settling_s") and "rde_stable" in ctrl:
        lim = claims["rde_settling_s"]
        rde_ok = rde is not None and rde <= lim * ABOUT_FACTOR
        parts.append(f"well-posed RDE ({states}, 2 % band) {_settles(rde)}: "
                     + ("consistent with" if rde_ok else "does not support")
                     + f" 'about {lim:g} s' (read as <= {ABOUT_FACTOR:g} x {lim:g} s)")
        if rde_printed:
            parts.append(f"the as-printed RDE cannot be run past t = "
                         f"{_fmt(rde_printed.get('t_event'))} s ({rde_printed.get('status')})")
    lmi_ok = None
    if claims.get("lmi_settling_s") and lmis:
        lim = claims["lmi_settling_s"]
        lmi_ok = all(v is None or v > lim for v in lmis.values())
        parts.append("; ".join(f"{k} {_settles(v)}" for k, v in lmis.items())
                     + (": consistent with" if lmi_ok else ": contradicts")
                     + f" 'more than {lim:g} s'")
    bands = {k: ctrl[k].get("settling_claim_states_by_band_s") for k in ctrl
             if k != "rde_as_printed" and ctrl[k].get("settling_claim_states_by_band_s")}
    if bands:
        parts.append("looser bands (settling time in s per band): " + "; ".join(
            f"{k} " + ", ".join(f"{b} {_fmt(v)}" for b, v in bb.items())
            for k, bb in bands.items()))
    finals = {k: ctrl[k].get("final_error") for k in ctrl if k != "rde_as_printed"}
    if finals:
        parts.append("final ||Delta||: " + ", ".join(f"{k} {_fmt(v)}" for k, v in
                                                      finals.items()))
    unchecked = [half for half, key, ok in (("RDE", "rde_settling_s", rde_ok),
                                            ("LMI", "lmi_settling_s", lmi_ok))
                 if claims.get(key) and ok is None]
    if unchecked:
        overall = (f"NOT CHECKED (no simulated controller for the {' and '.join(unchecked)} "
                   "half of the claim)")
    elif rde_ok is not False and lmi_ok is not False:
        overall = "CONFIRMED"
    elif rde_ok is False and lmi_ok:
        overall = "NOT CONFIRMED (the LMI half holds, the RDE half does not)"
    elif rde_ok and lmi_ok is False:
        overall = "NOT CONFIRMED (the RDE half holds, the LMI half does not)"
    else:
        overall = "REFUTED"
    return {"verdict": f"{overall}: " + "; ".join(parts), "overall": overall,
            "rde_settling_s": rde, "lmi_settling_s": lmis, "states": claims.get("states"),
            "settling_by_band_s": bands, "final_error": finals,
            "established": not unchecked}


# ----------------------------------------------------------------------------- entry point


def _crash(err: Exception) -> str:
    """``Type: message (file:line)`` of an unexpected exception, for a failed check."""
    import traceback

    where = traceback.extract_tb(err.__traceback__)[-1]
    return f"{type(err).__name__}: {err} ({Path(where.filename).name}:{where.lineno})"


def run_verify(options: VerifyOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Run the verification and return the JSON report (also written when report_dir is set)."""
    from modelgen.codegen.build import default_out_dir
    from modelgen.verify.scenario import scenario_names

    say = progress or (lambda _m: None)
    t0 = time.perf_counter()
    checks: list[Check] = []
    report: dict[str, Any] = {"passed": False, "checks": [], "scenarios": {}, "equivalence": []}
    gen_dir = Path(options.generated_dir) if options.generated_dir else default_out_dir()
    names = options.scenarios if options.scenarios is not None else scenario_names()
    known = scenario_names()
    for n in names:
        if not n.endswith(".toml") and n not in known:
            raise ModelgenError(f"unknown scenario {n!r} (known: {', '.join(known) or 'none'})")
    if options.report_dir is not None:
        options.report_dir.mkdir(parents=True, exist_ok=True)
    timing: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="modelgen-verify-") as tmp:
        work = Path(tmp)
        compilers = _available_compilers(options.compilers, checks)
        if not options.skip_equivalence:
            t = time.perf_counter()
            for phase in (_verify_generated, _verify_controllers):
                try:
                    phase(gen_dir, work, compilers, options.float_builds, checks, report, say)
                except Exception as err:  # noqa: BLE001 - a crash is a failed check, reported
                    checks.append(Check(f"{phase.__name__.lstrip('_')}", False,
                                        f"could not run: {_crash(err)}"))
            timing["equivalence_s"] = time.perf_counter() - t
        if not options.skip_scenarios:
            for n in names:
                t = time.perf_counter()
                try:
                    _run_scenario(n, work, gen_dir, compilers, options.float_builds, checks,
                                  report, say, options.report_dir)
                except ModelgenError as err:
                    checks.append(Check(f"{n}: scenario", False, str(err)))
                except Exception as err:  # noqa: BLE001 - a crash is a failed check, reported
                    checks.append(Check(f"{n}: scenario", False, f"could not run: {_crash(err)}"))
                timing[f"scenario {n}_s"] = time.perf_counter() - t
    timing["total_s"] = time.perf_counter() - t0
    report["checks"] = [c.to_dict() for c in checks]
    report["passed"] = bool(checks) and all(c.passed for c in checks)
    report["timing"] = timing
    report["generated_dir"] = str(gen_dir)
    if options.report_dir is not None:
        from modelgen.verify.report import write_report

        write_report(report, options.report_dir)
    return report
