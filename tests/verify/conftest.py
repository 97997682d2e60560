"""Shared helpers of the verify tests: short variants of the shipped thesis-3.5 scenario."""

from __future__ import annotations

import re
from pathlib import Path

from modelgen.resources import scenarios_dir


def scenario_variant(tmp_path: Path, cases: list[str], horizon: float) -> Path:
    """thesis-3.5 with only ``cases`` over ``horizon`` seconds and without its settling
    claims, written as ``tmp_path/thesis-3.5.toml``. A case another one copies with ``like``
    is kept too."""
    text = (scenarios_dir() / "thesis-3.5.toml").read_text()
    head, *chunks = re.split(r"(?m)^\[\[case\]\]", text)
    names = [re.search(r'(?m)^name = "(\w+)"', c).group(1) for c in chunks]
    keep = set(cases)
    for name, chunk in zip(names, chunks, strict=True):
        like = re.search(r'(?m)^like = "(\w+)"', chunk)
        if name in keep and like:
            keep.add(like.group(1))
    head = head.replace("horizon = 10.0", f"horizon = {horizon!r}")
    head = re.sub(r"(?ms)^settling = \[.*?^\]\n", "", head)
    body = "".join("[[case]]" + c for n, c in zip(names, chunks, strict=True) if n in keep)
    path = tmp_path / "thesis-3.5.toml"
    path.write_text(head + body)
    return path
