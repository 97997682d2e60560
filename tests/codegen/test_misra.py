"""MISRA C 2012 over generated/: cppcheck's add-on finds nothing beyond the checked-in baseline,
and every rule in the baseline is a justified deviation listed in docs/codegen.md.

The baseline keys each module folder by its hash: a folder whose C changed (or a new one) is
re-checked, the others keep their recorded findings (same text, same cppcheck: same findings),
and one small folder is re-checked on every run so that the tool itself always runs.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from modelgen.codegen.embedded import (
    cppcheck_version,
    folder_hash,
    misra_findings,
    module_folders,
    new_findings,
)

ROOT = Path(__file__).resolve().parents[2]
GENERATED = ROOT / "generated"
BASELINE = Path(__file__).parent / "data" / "misra_baseline.json"
ALWAYS = "auv_lateral_2dof"  # re-checked every run: small (about a second)


def _cppcheck() -> str:
    exe = shutil.which("cppcheck")
    if exe is None:
        pytest.skip("cppcheck is not installed (.ci/run installs Debian's cppcheck)")
    return exe


def _baseline() -> dict:
    return json.loads(BASELINE.read_text())


def test_no_new_misra_finding_in_generated():
    baseline = _baseline()
    same_tool = cppcheck_version(_cppcheck()) == baseline["cppcheck"]
    folders = module_folders(GENERATED)
    recheck = [
        d
        for d in folders
        if not same_tool
        or d.name == ALWAYS
        or baseline["folders"].get(str(d.relative_to(GENERATED))) != folder_hash(d)
    ]
    current = misra_findings(GENERATED, sorted(p for d in recheck for p in d.glob("*.c")))
    assert new_findings(baseline, current) == []
    if same_tool:  # the module source checked on every run reproduces its findings exactly
        source = f"{ALWAYS}/{ALWAYS}.c"  # (main.c's rule 8.6 needs the other programs in view)
        assert current[source] == baseline["files"][source] != {}


def test_every_deviation_is_justified_in_one_line_and_documented():
    baseline = _baseline()
    docs = (ROOT / "docs" / "codegen.md").read_text()
    totals: dict[str, int] = {}
    for rules in baseline["files"].values():
        for rule, count in rules.items():
            totals[rule] = totals.get(rule, 0) + count
    assert set(totals) == set(baseline["rules"])
    for rule, why in baseline["rules"].items():
        assert why and "\n" not in why and not why.startswith("UNJUSTIFIED"), rule
        row = re.search(rf"^\| {re.escape(rule)} \| (\d+) \|", docs, re.M)
        assert row is not None, f"docs/codegen.md has no row for rule {rule}"
        assert int(row.group(1)) == totals[rule], f"docs/codegen.md: rule {rule}'s count"


def test_a_new_finding_fails_the_check(tmp_path):
    _cppcheck()
    probe = tmp_path / "probe" / "probe.c"
    probe.parent.mkdir()
    probe.write_text((Path(__file__).parent / "data" / "misra_probe.c").read_text())
    current = misra_findings(tmp_path, [probe])
    assert current["probe/probe.c"].get("15.1") == 1
    lines = new_findings({"files": {}}, current)
    assert any("probe/probe.c: misra-c2012-15.1" in line for line in lines)
    allowed = {"files": {"probe/probe.c": current["probe/probe.c"]}}
    assert new_findings(allowed, current) == []
