"""Scenarios with several references: the runs of a scenario's parts merged into its report.

A scenario file holds one reference and one parameter set. An experiment with several (appendix
D: a circular and a spiral reference, parameters as printed and corrected) is one *parent*
scenario plus *parts*: files whose ``[scenario] part_of`` names the parent. Each names its
reference (``reference_name``) and, when its parameters differ from the parent's, a ``variant``
label. ``modelgen verify --scenario PARENT`` runs the parts too. Each part keeps its own report
section and check ids. The parent's JSON section also gets the merged view:

* ``references``: the reference names, the parent's first, then the parts' (file name order);
* ``controllers``: ``{case: {reference: metrics}}``, runs without a variant;
* ``variants``: ``{variant: {"controllers": {case: {reference: metrics}}}}``;
* ``claims``: ``{claim id: {"text": ..., "runs": {label: {case: verdict}}}}``, from the cases'
  ``metrics["claims"]`` (label: the reference, plus ", <variant>" for a variant);
* ``singular_set``: the first case design report's ``singular_set``, if any.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from typing import Any

__all__ = ["parts_of", "with_parts", "merge_parts"]


def _header(name: str) -> dict[str, Any]:
    from modelgen.controllers.scenario import scenario_path
    from modelgen.errors import ModelgenError

    try:
        with open(scenario_path(name), "rb") as fh:
            return dict(tomllib.load(fh).get("scenario", {}))
    except (OSError, tomllib.TOMLDecodeError, ModelgenError):
        return {}  # load_scenario reports a bad file with its own one-line message


def parts_of(name: str) -> tuple[str, ...]:
    """The shipped scenarios whose ``part_of`` is ``name`` (sorted)."""
    from modelgen.controllers.scenario import scenario_names

    return tuple(n for n in scenario_names() if n != name and _header(n).get("part_of") == name)


def with_parts(names: Sequence[str]) -> list[str]:
    """``names`` with the parts of each (after it, each name once)."""
    out: list[str] = []
    for n in names:
        for m in (n, *([] if n.endswith(".toml") else parts_of(n))):
            if m not in out:
                out.append(m)
    return out


def _label(reference: str, variant: str) -> str:
    return f"{reference}, {variant}" if variant else reference


def _add_run(merged: dict[str, Any], section: dict[str, Any], reference: str, variant: str) -> None:
    by_case = section.get("controllers", {})
    target = merged["controllers"] if not variant else (
        merged["variants"].setdefault(variant, {"controllers": {}})["controllers"])  # fmt: skip
    for case, metrics in by_case.items():
        target.setdefault(case, {})[reference] = metrics
        for cid, claim in (metrics.get("claims") or {}).items():
            entry = merged["claims"].setdefault(cid, {"text": claim["text"], "runs": {}})
            runs = entry["runs"].setdefault(_label(reference, variant), {})
            runs[case] = {"verdict": claim["verdict"], "evidence": claim["evidence"]}
    if reference not in merged["references"]:
        merged["references"].append(reference)


def merge_parts(report: dict[str, Any]) -> None:
    """Give every parent scenario in ``report["scenarios"]`` the merged view of its parts'
    runs (module docstring); parents and parts that did not run are left as they are."""
    sections = report.get("scenarios", {})
    for parent, section in list(sections.items()):
        head = _header(parent)
        if not head.get("reference_name") or head.get("part_of"):
            continue
        merged: dict[str, Any] = {"references": [], "controllers": {}, "variants": {},
                                  "claims": {}}  # fmt: skip
        _add_run(merged, section, head["reference_name"], head.get("variant", ""))
        for part in parts_of(parent):
            if part in sections:
                h = _header(part)
                _add_run(merged, sections[part], h.get("reference_name") or part,
                         h.get("variant", ""))  # fmt: skip
        designs = [c.get("design", {}) for c in section.get("cases", {}).values()]
        singular = next((d["singular_set"] for d in designs if "singular_set" in d), None)
        if singular is not None:
            merged["singular_set"] = singular
        section.update(merged)
