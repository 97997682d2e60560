"""The verification report: ``report.json``, ``report.md`` and PNG plots (figures 3.3-3.5 style)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_report", "markdown", "scenario_plots", "json_safe"]


def json_safe(obj: Any) -> Any:
    """JSON-safe copy: numpy -> lists/floats, inf/nan -> strings."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def write_report(report: dict[str, Any], out_dir: Path) -> None:
    """Write report.json and report.md into ``out_dir``."""
    from modelgen.atomic import replace_text

    out_dir.mkdir(parents=True, exist_ok=True)
    # whole or not at all: a run killed while writing leaves the previous report
    replace_text(out_dir / "report.json", json.dumps(json_safe(report), indent=2) + "\n")
    replace_text(out_dir / "report.md", markdown(report))


def _f(v: Any, digits: int = 4) -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def markdown(report: dict[str, Any]) -> str:
    """A readable summary: verdict, failed checks, per-scenario tables, every check."""
    checks = report.get("checks", [])
    failed = [c for c in checks if not c["passed"]]
    lines = ["# modelgen verify report", ""]
    lines.append(
        f"**{'PASSED' if report.get('passed') else 'FAILED'}**: "
        f"{len(checks) - len(failed)} of {len(checks)} checks passed "
        f"({_f(report.get('timing', {}).get('total_s'), 3)} s)."
    )
    lines.append("")
    if failed:
        lines += ["## Failed checks", ""]
        lines += [f"- **{c['name']}**: {c['detail']}" for c in failed]
        lines.append("")
    for name, sc in report.get("scenarios", {}).items():
        lines += _scenario_lines(name, sc)
    for what in report.get("not_checked", []):
        lines.append(f"- not checked: {what}")
    lines += ["## All checks", ""]
    lines += [f"- [{'x' if c['passed'] else ' '}] {c['name']}: {c['detail']}" for c in checks]
    timing = report.get("timing", {})
    if timing:
        lines += ["", "## Timing", ""]
        lines += [f"- {k}: {v:.2f}" for k, v in timing.items()]
    return "\n".join(lines) + "\n"


def _scenario_lines(name: str, sc: dict[str, Any]) -> list[str]:
    lines = [f"## Scenario {name}", ""]
    if "claim" in sc:
        lines += [f"**Thesis claim verdict:** {sc['claim']['verdict']}", ""]
    if sc.get("references"):  # a scenario with parts (modelgen.verify.parts)
        lines += [
            f"References: {', '.join(sc['references'])}",
            "",
            "| claim | run | case | verdict |",
            "|---|---|---|---|",
        ]
        for claim in sc.get("claims", {}).values():
            for run, by_case in claim.get("runs", {}).items():
                lines += [
                    f"| {claim['text']} | {run} | {cn} | {v['verdict']} |"
                    for cn, v in by_case.items()
                ]
        lines.append("")
    cases = sc.get("cases", {})
    ran = {cn: c["metrics"] for cn, c in cases.items() if "metrics" in c}
    if ran:
        lines += [
            "| case | kind | status | settling (2 %) s | settling (claim states) s | IAE | "
            "final error | control energy | max ||K|| | codegen deviation |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for cn, m in ran.items():
            dev = ", ".join(f"{k} {v:.1e}" for k, v in m.get("codegen_deviation", {}).items())
            status = m["status"] + (
                f" at t = {_f(m['t_event'])} s" if m.get("t_event") is not None else ""
            )
            lines.append(
                f"| {cn} | {cases[cn]['kind']} | {status} | {_f(m.get('settling_time_s'))} | "
                f"{_f(m.get('settling_time_claim_states_s'))} | {_f(m.get('iae'))} | "
                f"{_f(m.get('final_error'))} | {_f(m.get('control_energy'))} | "
                f"{_f(m.get('max_gain_norm'))} | {dev} |"
            )
        lines.append("")
    for cn, c in cases.items():
        if "skipped" in c:
            lines.append(f"- {cn}: not simulated ({c['skipped']})")
        gains = c.get("design", {}).get("gains")
        if gains:
            lines.append(
                f"- {cn} gains: "
                + "; ".join(
                    f"K_{i + 1} = {np.round(np.array(k), 4).tolist()}" for i, k in enumerate(gains)
                )
            )
    if sc.get("faults", {}).get("cases"):  # injected faults (modelgen.verify.faults)
        from modelgen.verify.faults import faults_markdown

        lines += faults_markdown(sc["faults"])
    for note in sc.get("notes", []):
        lines.append(f"- note: {note}")
    if sc.get("plots"):
        lines.append("")
        lines += [f"![{Path(p).stem}]({p})" for p in sc["plots"]]
    lines.append("")
    return lines


def _control_and_error_plots(name: str, signals: dict[str, Any], out_dir: Path, plt) -> list[str]:
    """The control signals u(t) of every case, and the tracking error norm of the cases that
    track the reference (finite samples only)."""
    ran = {cn: sig for cn, sig in signals.items() if len(sig["t"]) > 1}
    if not ran:
        return []
    fig, (au, ae) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for cn, sig in ran.items():
        for k in range(sig["u"].shape[1]):
            au.plot(sig["t"], sig["u"][:, k], label=f"{cn}: u{k + 1}")
        err = sig["x"] - sig["xr"]
        cols = np.all(np.isfinite(sig["xr"]), axis=0)
        if cols.any() and "iae" in sig["metrics"]:
            ae.semilogy(sig["t"], np.linalg.norm(err[:, cols], axis=1) + 1e-300, label=cn)
    au.set_ylabel("u(t)")
    au.legend(fontsize=7, ncol=2)
    ae.set_ylabel("||x - x_ref||")
    ae.set_xlabel("t [s]")
    if ae.lines:
        ae.legend(fontsize=7)
    fig.suptitle(f"{name}: control signals and tracking error")
    fig.tight_layout()
    p = f"{name}-control.png"
    fig.savefig(out_dir / p, dpi=80)
    plt.close(fig)
    return [p]


def _estimate_plots(
    name: str, names: list[str], signals: dict[str, Any], out_dir: Path, plt
) -> list[str]:
    """For each case with an observer (a state block ``xhat``): states against estimates."""
    paths = []
    for cn, sig in signals.items():
        xh = sig.get("blocks", {}).get("xhat")
        if xh is None or len(sig["t"]) < 2:
            continue
        fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.2 * len(names)), sharex=True)
        for k, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(sig["t"], sig["x"][:, k], label=names[k])
            ax.plot(sig["t"], xh[:, k], "--", label=f"{names[k]} estimate")
            ax.set_ylabel(names[k])
            ax.legend(fontsize=8, loc="upper right")
        np.atleast_1d(axes)[-1].set_xlabel("t [s]")
        fig.suptitle(f"{name}: {cn}, states and their estimates")
        fig.tight_layout()
        p = f"{name}-estimates-{cn}.png"
        fig.savefig(out_dir / p, dpi=80)
        plt.close(fig)
        paths.append(p)
    return paths


def _sta_plots(
    name: str, own: set[str], names: list[str], signals: dict[str, Any], out_dir: Path, plt
) -> list[str]:
    """For each case with super-twisting differentiators (a state block ``sta`` of (gamma1,
    gamma2) per channel, channel i measuring state i of a second-order model) not in ``own``
    (the cases whose kind draws figures of its own): the velocity estimates gamma2 against
    the plant's velocities (Figs. 6.17-6.18)."""
    paths = []
    half = len(names) // 2
    for cn, sig in signals.items():
        g = sig.get("blocks", {}).get("sta")
        if g is None or len(sig["t"]) < 2 or cn in own:
            continue
        ch = g.shape[1] // 2
        fig, axes = plt.subplots(ch, 1, figsize=(8, 2.2 * ch), sharex=True)
        for i, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(sig["t"], sig["x"][:, half + i], label=names[half + i])
            ax.plot(sig["t"], g[:, 2 * i + 1], "--", label=f"{names[half + i]} (STA)")
            ax.set_ylabel(names[half + i])
            ax.legend(fontsize=8, loc="upper right")
        np.atleast_1d(axes)[-1].set_xlabel("t [s]")
        fig.suptitle(f"{name}: {cn}, STA velocity estimates")
        fig.tight_layout()
        p = f"{name}-sta-{cn}.png"
        fig.savefig(out_dir / p, dpi=80)
        plt.close(fig)
        paths.append(p)
    return paths


def _draw_paths(ax, axes: list[str], ix: list[int], ran: dict[str, Any]) -> float:
    """Draw on ``ax`` (a 2-D axes for ``axes`` x, z; a 3-D one for x, y, z) the reference
    and every case's path, depth down; a diverging run is cut (gaps where it leaves the box).
    Returns the clipping limit: 3 x the reference's largest coordinate (at least 3 m)."""
    ref = next(iter(ran.values()))["xr"][:, ix]
    if np.all(np.isfinite(ref)):
        ax.plot(*ref.T, "k--", label="reference")
    lim = 3.0 * max(1.0, float(np.abs(ref[np.isfinite(ref)]).max(initial=1.0)))
    for cn, sig in ran.items():
        p = sig["x"][:, ix]
        inside = np.all(np.isfinite(p) & (np.abs(p) <= lim), axis=1)
        ax.plot(*np.where(inside[:, None], p, np.nan).T, label=cn)  # gaps where clipped
    setters = (ax.set_xlabel, ax.set_ylabel, getattr(ax, "set_zlabel", None))
    for setter, v in zip(setters, axes, strict=False):
        setter(f"{v} [m]" + (" (down)" if v == "z" else ""))
    (ax.invert_zaxis if len(axes) == 3 else ax.invert_yaxis)()
    ax.legend(fontsize=7)
    return lim


def _path_plot(
    name: str, names: list[str], signals: dict[str, Any], out_dir: Path, plt
) -> list[str]:
    """The path of every case against the reference: in 3-D for a model with states x, y, z;
    in the x-z plane for one with x, z and no y (the lateral vehicle, Fig. 6.13)."""
    axes = [v for v in ("x", "y", "z") if v in names]
    ran = {cn: sig for cn, sig in signals.items() if len(sig["t"]) > 10}
    if axes not in (["x", "y", "z"], ["x", "z"]) or not ran:
        return []
    if len(axes) == 3:
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
    else:
        fig, ax = plt.subplots(figsize=(8, 4))
    lim = _draw_paths(ax, axes, [names.index(v) for v in axes], ran)
    plane = "" if len(axes) == 3 else "-".join(axes) + " "
    ax.set_title(f"{name}: {plane}path (clipped at {lim:g} m)")
    fig.tight_layout()
    out = f"{name}-path.png"
    fig.savefig(out_dir / out, dpi=80)
    plt.close(fig)
    return [out]


def _weight_plots(name: str, setup, signals: dict[str, Any], out_dir: Path, plt) -> list[str]:
    """Norms over time of the learned weights of controllers that have them (their
    ``weight_norms`` method: label -> series), e.g. ||W^[j]||_F of chapter 5 (Fig. 5.8)."""
    paths = []
    for case in setup.cases:
        sig = signals.get(case.name)
        norms = getattr(case.controller, "weight_norms", None)
        if sig is None or norms is None or len(sig["t"]) < 2:
            continue
        series = norms(sig["blocks"])
        fig, (ai, ax) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        xh = sig["blocks"].get("xhat")
        if xh is not None:  # an identifier's error ||x - xhat|| (Fig. 5.6, top)
            ai.semilogy(sig["t"], np.linalg.norm(sig["x"] - xh, axis=1) + 1e-300)
        ai.set_ylabel("||x - xhat||")
        for label, v in series.items():
            ax.plot(sig["t"], v, label=label)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("Frobenius norm")
        ax.legend(fontsize=7, ncol=4)
        ai.set_title(f"{name}: {case.name}, identification error and learned weights")
        fig.tight_layout()
        out = f"{name}-weights-{case.name}.png"
        fig.savefig(out_dir / out, dpi=80)
        plt.close(fig)
        paths.append(out)
    return paths


def kind_figures(setup, signals: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """Each simulated case's own figures as data (:meth:`Controller.figures`), by case name;
    cases whose kind draws none are left out."""
    specs = {}
    for case in setup.cases:
        sig = signals.get(case.name)
        if sig is not None and len(sig["t"]) >= 2:
            specs[case.name] = case.controller.figures(sig)
    return {cn: figs for cn, figs in specs.items() if figs}


def _kind_figures(
    name: str, specs: dict[str, list[dict[str, Any]]], out_dir: Path, plt
) -> list[str]:
    """Draw the figures the controller kinds describe (:func:`kind_figures`), e.g. appendix
    D's figs. 8.1-8.5; one PNG per figure and case."""
    paths = []
    for cn, figs in specs.items():
        for spec in figs:
            panels = spec["panels"]
            fig, axes = plt.subplots(
                len(panels),
                1,
                figsize=(8, 2.4 * len(panels) + 0.6),
                sharex=len(panels) > 1,
                squeeze=False,
            )
            for ax, panel in zip(axes[:, 0], panels, strict=True):
                for label, xs, ys, style in panel["series"]:
                    ax.plot(xs, ys, style, label=label)
                ax.set_ylabel(panel["ylabel"])
                if len(panel["series"]) > 1:
                    ax.legend(fontsize=7, loc="upper right")
            axes[-1, 0].set_xlabel(spec.get("xlabel", "t [s]"))
            fig.suptitle(f"{name}: {cn}, {spec['title']}")
            fig.tight_layout()
            p = f"{name}-{spec['file']}-{cn}.png"
            fig.savefig(out_dir / p, dpi=80)
            plt.close(fig)
            paths.append(p)
    return paths


def scenario_plots(name: str, setup, signals: dict[str, Any], out_dir: Path) -> list[str]:
    """States vs reference per case, ||K(t)|| (cases with a gain function), the eigenvalues of
    every monitored state block; returns relative PNG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    names = [s.name for s in setup.model.states]
    paths = []
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.6 * len(names)), sharex=True)
    ref_done = False
    for cn, sig in signals.items():
        for k, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(sig["t"], sig["x"][:, k], label=cn)
            if not ref_done and len(sig["t"]) > 10:
                ax.plot(sig["t"], sig["xr"][:, k], "k--", label="reference")
            ax.set_ylabel(names[k])
        if len(sig["t"]) > 10:
            ref_done = True
    np.atleast_1d(axes)[0].legend(fontsize=8, loc="upper right")
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle(f"{name}: states against the reference")
    fig.tight_layout()
    p = f"{name}-states.png"
    fig.savefig(out_dir / p, dpi=90)
    plt.close(fig)
    paths.append(p)

    for cn, sig in signals.items():  # one figure per controller: each state vs its reference
        fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.2 * len(names)), sharex=True)
        for k, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(sig["t"], sig["xr"][:, k], "k--", label="reference")
            ax.plot(sig["t"], sig["x"][:, k], label=cn)
            ax.set_ylabel(names[k])
        np.atleast_1d(axes)[0].legend(fontsize=8, loc="upper right")
        np.atleast_1d(axes)[-1].set_xlabel("t [s]")
        fig.suptitle(f"{name}: {cn}")
        fig.tight_layout()
        p = f"{name}-states-{cn}.png"
        fig.savefig(out_dir / p, dpi=80)
        plt.close(fig)
        paths.append(p)

    paths += _estimate_plots(name, names, signals, out_dir, plt)
    paths += _path_plot(name, names, signals, out_dir, plt)
    own = kind_figures(setup, signals)
    paths += _sta_plots(name, set(own), names, signals, out_dir, plt)
    paths += _weight_plots(name, setup, signals, out_dir, plt)
    paths += _kind_figures(name, own, out_dir, plt)
    paths += _control_and_error_plots(name, signals, out_dir, plt)
    gains = {cn: sig for cn, sig in signals.items() if len(sig["gain_norm"])}
    if gains:
        fig, ax = plt.subplots(figsize=(8, 3))
        for cn, sig in gains.items():
            ax.plot(sig["t"], sig["gain_norm"], label=cn)
            for g, norms in list(sig.get("gain_norms", {}).items())[1:]:
                ax.plot(sig["t"], norms, "--", label=f"{cn}: ||{g}||")
        ax.set_yscale("log")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("||K(t)||_2 (dashed: other gains)")
        ax.legend(fontsize=8)
        ax.set_title(f"{name}: gain norm")
        fig.tight_layout()
        p = f"{name}-gain.png"
        fig.savefig(out_dir / p, dpi=90)
        plt.close(fig)
        paths.append(p)

    blocks = sorted({k[4:] for sig in signals.values() for k in sig if k.startswith("eig_")})
    for block in blocks:  # one figure per monitored block name, one panel per case
        have = {cn: sig for cn, sig in signals.items() if f"eig_{block}" in sig}
        fig, axes = plt.subplots(len(have), 1, figsize=(8, 3 * len(have)))
        for ax, (cn, sig) in zip(np.atleast_1d(axes), have.items(), strict=True):
            ax.plot(sig["t"], sig[f"eig_{block}"])
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_title(f"{cn}: eigenvalues of {block}(t)")
            ax.set_xlabel("t [s]")
        fig.tight_layout()
        p = f"{name}-eig{block}.png"
        fig.savefig(out_dir / p, dpi=90)
        plt.close(fig)
        paths.append(p)
    return paths
