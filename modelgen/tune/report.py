"""``modelgen tune --report DIR`` and ``--write-scenario FILE``: the run's plots, its summary as
Markdown, and a scenario file with the tuned case.

- ``convergence.png``: per generation the best and the median robust training objective, the
  best so far, and the case's own value;
- ``trajectories.png``: the nominal closed loop (no variation drawn) of the case's own values
  and of the best point, states and controls overlaid;
- ``tune.md``: fields, objective and constraints at the start and at the best point on both
  sets, the history, the rules.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

from modelgen.errors import ModelgenError
from modelgen.tune.optimise import TuneResult, summary

__all__ = ["write_report", "scenario_text", "tuned_case_name", "check_scenario_target"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finite(v):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else math.nan


def _convergence(result: TuneResult, path: Path) -> None:
    plt = _plt()
    h = result.history
    g = [e["generation"] for e in h]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(g, [_finite(e["best"]) for e in h], "o-", label="generation best")
    ax.plot(g, [_finite(e["median"]) for e in h], "s--", label="generation median")
    ax.plot(g, [_finite(e["best_so_far"]) for e in h], "-", lw=2, label="best so far")
    ax.axhline(
        _finite(result.initial["train"]["objective"]),
        color="k",
        ls=":",
        label="the case's own values",
    )
    ax.set_xlabel("generation")
    ax.set_ylabel(f"Q-quantile of {result.spec.objective.text}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _trajectories(result: TuneResult, path: Path) -> None:
    from modelgen.tune.evaluate import trajectory

    plt = _plt()
    spec = result.spec
    runs = [
        ("initial", trajectory(spec, tuple(result.initial["fields"].values()))),
        ("tuned", trajectory(spec, tuple(result.best["fields"].values()))),
    ]
    names = runs[0][1]["states"] + runs[0][1]["inputs"]
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 1.8 * len(names)), sharex=True)
    for label, tr in runs:
        cols = [tr["x"][:, k] for k in range(tr["x"].shape[1])]
        cols += [tr["u"][:, k] for k in range(tr["u"].shape[1])]
        for ax, name, y in zip(axes, names, cols, strict=True):
            ax.plot(tr["t"], y, label=label, lw=1)
            ax.set_ylabel(name)
    for ax, name in zip(axes, names, strict=False):
        if name in runs[0][1]["reference"]:
            ax.plot(runs[0][1]["t"], runs[0][1]["reference"][name], "k--", lw=0.8,
                    label="reference")  # fmt: skip
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _markdown(out: dict[str, Any]) -> str:
    lines = [
        f"# modelgen tune: {out['scenario']} / {out['case']}",
        "",
        f"objective: `{out['objective']}`; constraints: "
        f"{', '.join(f'`{c}`' for c in out['constraints']) or 'none'}; robust: "
        f"{out['robust']['samples']} samples, quantile {out['robust']['quantile']}",
        "",
        f"{out['evaluations']} candidates, {out['runs']} closed loops, "
        f"{out['generations']} generations in {out['wall_s']:.1f} s; stop: {out['stop']}",
        "",
        "| field | lo | hi | scale | initial | best |",
        "|---|---|---|---|---|---|",
    ]
    for name, f in out["fields"].items():
        lines.append(
            f"| {name} | {f['lo']:g} | {f['hi']:g} | {f['scale']} | "
            f"{out['initial']['fields'][name]:.6g} | {out['best']['fields'][name]:.6g} |"
        )
    lines += [
        "",
        "| point | set | objective | constraints | infeasible samples |",
        "|---|---|---|---|---|",
    ]
    for point in ("initial", "best"):
        for s in ("train", "heldout"):
            j = out[point][s]
            lines.append(
                f"| {point} | {s} | {j['objective']} | {json.dumps(j['constraints'])} "
                f"| {j['infeasible']} |"
            )
    lines += [
        "",
        f"verdict: {out['verdict']}",
        "",
        "## History",
        "",
        "| generation | best | median | infeasible samples |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {e['generation']} | {e['best']} | {e['median']} | {e['infeasible']} |"
        for e in out["history"]
    ]
    lines += ["", "## Rules", "", *(f"- {r}" for r in out["rules"]), ""]
    return "\n".join(lines)


def write_report(result: TuneResult, folder: Path) -> None:
    """The report's files into ``folder`` (created)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    _convergence(result, folder / "convergence.png")
    _trajectories(result, folder / "trajectories.png")
    from modelgen.atomic import replace_text

    replace_text(folder / "tune.md", _markdown(summary(result)))


def tuned_case_name(case: str) -> str:
    """The name of the case ``--write-scenario`` adds."""
    return f"{case}_tuned"


def check_scenario_target(path: Path, scenario, case: str) -> None:
    """Refuse a ``--write-scenario`` target before the run: its stem must be a scenario name
    (the file's ``[scenario] name`` is set to it) and the tuned case must not exist yet."""
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", path.stem) or path.suffix != ".toml":
        raise ModelgenError(
            f"--write-scenario {str(path)!r}: expected NAME.toml (letters, digits, . _ -)"
        )
    if tuned_case_name(case) in scenario.controllers:
        raise ModelgenError(
            f"--write-scenario: {scenario.path.name} has a case {tuned_case_name(case)!r} already"
        )


def _toml(value) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(float(value))


def scenario_text(result: TuneResult, path: Path) -> str:
    """The original scenario file with its ``[scenario] name`` set to ``path``'s stem and a
    case ``<case>_tuned`` appended, ``like`` the case, with the tuned fields (a vector or
    matrix field in full)."""
    from modelgen.tune.evaluate import context
    from modelgen.tune.problem import with_fields

    spec = result.spec
    sc = context(spec).campaign.scenario
    text = sc.path.read_text()
    head = re.search(r"^\[scenario\][^\[]*?^name\s*=\s*\"[^\"]*\"", text, re.M | re.S)
    if head is None:
        raise ModelgenError(f"{sc.path.name}: no [scenario] name line to rename")
    named = re.sub(
        r"(^name\s*=\s*)\"[^\"]*\"", rf'\1"{path.stem}"', head.group(0), count=1, flags=re.M
    )
    text = text[: head.start()] + named + text[head.end() :]
    tuned = with_fields(sc, spec.case, spec.ranges, tuple(result.best["fields"].values()))
    fields = tuned.case(spec.case).fields
    out = summary(result)
    lines = [
        "",
        f"# modelgen tune: case {spec.case} tuned ({out['objective']}; "
        f"{spec.samples} samples, quantile {spec.quantile}; seed {spec.seed}; "
        f"{out['evaluations']} candidates): held-out objective "
        f"{out['best']['heldout']['objective']} against {out['initial']['heldout']['objective']}",
        "[[case]]",
        f'name = "{tuned_case_name(spec.case)}"',
        f'like = "{spec.case}"',
    ]
    for field in dict.fromkeys(r.field for r in spec.ranges):
        lines.append(f"{field} = {_toml(fields[field])}")
    return text.rstrip("\n") + "\n" + "\n".join(lines) + "\n"
