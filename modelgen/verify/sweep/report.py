"""`modelgen sweep --report DIR`: the campaign's plots and its summary as Markdown.

- ``envelope.png``: per tracked state, the reference and the median and 5-95 % band of the plant
  state over the first :data:`ENVELOPE_SAMPLES` samples by index that were simulated (re-run in
  this process from their seeds: the same samples, the same numbers; a sample that stopped
  counts until it stopped);
- ``histograms.png``: each metric over the samples that reached the horizon;
- ``sensitivity.png``: each metric against each varied value;
- ``failure_map.png``: every sample at its varied values (the first two; one against the sample
  index), coloured by outcome (reached the horizon, each finding, skipped).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.verify.sweep.campaign import (
    RULES,
    CampaignResult,
    chunk_trajectories,
    metric_columns,
    summary,
)

__all__ = ["ENVELOPE_SAMPLES", "write_report"]

#: Samples (the first ones by index) the trajectory envelope is drawn from.
ENVELOPE_SAMPLES = 200


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _envelope(result: CampaignResult, out: Path) -> str:
    plt = _plt()
    spec = result.campaign.spec
    setup, ran, s = chunk_trajectories(spec, 0, min(spec.samples, ENVELOPE_SAMPLES))
    names = list(setup.scenario.tracked_states(np.array([st.name for st in setup.model.states])))
    fig, axes = plt.subplots(
        len(names), 1, figsize=(7, 2.2 * len(names)), sharex=True, squeeze=False
    )
    if s is not None:
        x = setup.scenario.tracked_states(s.x)
        with np.errstate(invalid="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN after every stop
                lo, med, hi = np.nanpercentile(x, [5, 50, 95], axis=1)
        for k, name in enumerate(names):
            ax = axes[k, 0]
            ax.fill_between(s.t, lo[:, k], hi[:, k], alpha=0.3, label="5-95 %")
            ax.plot(s.t, med[:, k], label="median")
            ax.plot(s.t, s.xr[:, 0, k], "k--", lw=1, label="reference")
            ax.set_ylabel(name)
        axes[0, 0].legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{result.campaign.scenario.name}/{spec.case}: {len(ran)} samples", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "envelope.png", dpi=80)
    plt.close(fig)
    return "envelope.png"


def _ok_values(rows, name) -> np.ndarray:
    v = np.array([r[name] for r in rows if not r["skipped"] and r["riccati"] == "ok"])
    return v[np.isfinite(v)] if len(v) else v


def _histograms(result: CampaignResult, out: Path, metrics: list[str]) -> str:
    plt = _plt()
    cols = 3
    nrows = max(1, math.ceil(len(metrics) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(9, 2.4 * nrows), squeeze=False)
    for k, name in enumerate(metrics):
        ax = axes[k // cols, k % cols]
        v = _ok_values(result.rows, name)
        if len(v):
            ax.hist(v, bins=30)
        else:
            ax.text(0.5, 0.5, "no finite value", ha="center", transform=ax.transAxes)
        ax.set_title(name, fontsize=8)
    for k in range(len(metrics), nrows * cols):
        axes[k // cols, k % cols].axis("off")
    fig.tight_layout()
    fig.savefig(out / "histograms.png", dpi=80)
    plt.close(fig)
    return "histograms.png"


def _sensitivity(result: CampaignResult, out: Path, metrics: list[str]) -> str:
    plt = _plt()
    varied = [v.column for v in result.campaign.variations]
    fig, axes = plt.subplots(
        len(metrics), len(varied), squeeze=False, figsize=(3 * len(varied) + 1, 1.9 * len(metrics))
    )
    ok = [r for r in result.rows if not r["skipped"] and r["riccati"] == "ok"]
    for i, name in enumerate(metrics):
        y = np.array([r[name] for r in ok], dtype=float)
        for j, col in enumerate(varied):
            ax = axes[i, j]
            ax.scatter([r[col] for r in ok], y, s=3)
            if i == len(metrics) - 1:
                ax.set_xlabel(col, fontsize=8)
            if j == 0:
                ax.set_ylabel(name, fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "sensitivity.png", dpi=70)
    plt.close(fig)
    return "sensitivity.png"


def _outcome(r: dict[str, Any]) -> str:
    return f"skipped: {r['skipped']}" if r["skipped"] else r["riccati"]


def _failure_map(result: CampaignResult, out: Path) -> str:
    plt = _plt()
    varied = [v.column for v in result.campaign.variations]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    xs = varied[0]
    ys = varied[1] if len(varied) > 1 else "sample"
    for label in sorted({_outcome(r) for r in result.rows}):
        sel = [r for r in result.rows if _outcome(r) == label]
        ax.scatter([r[xs] for r in sel], [r[ys] for r in sel], s=5, label=f"{label} ({len(sel)})")
    ax.set_xlabel(xs)
    ax.set_ylabel(ys)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(out / "failure_map.png", dpi=80)
    plt.close(fig)
    return "failure_map.png"


def write_report(result: CampaignResult, out_dir: Path) -> list[str]:
    """Write the four plots and ``sweep.md`` into ``out_dir``; the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = metric_columns(result.rows, result.campaign)
    files = [
        _envelope(result, out),
        _histograms(result, out, metrics),
        _sensitivity(result, out, metrics),
        _failure_map(result, out),
    ]
    s = summary(result)
    lines = [
        f"# Sweep {s['scenario']}/{s['case']}",
        "",
        f"{s['completed']} of {s['samples']} samples simulated in {s['seconds']:.1f} s "
        f"({result.backend}); skipped: {s['skipped'] or 'none'}; status: {s['riccati']}.",
        "",
        "| metric | p5 | p50 | p95 | max |",
        "|---|---|---|---|---|",
    ]
    for name, q in s["metrics"].items():
        cells = ["-" if v is None else f"{v:.4g}" for v in q.values()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Varied: " + ", ".join(f"{v.column} {v.describe()}" for v in result.campaign.variations),
        "",
        "Rules:",
        *[f"- {r}" for r in RULES],
        "",
        *[f"![{f}]({f})" for f in files],
        "",
    ]
    (out / "sweep.md").write_text("\n".join(lines))
    return [*files, "sweep.md"]
