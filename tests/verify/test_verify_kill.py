"""`modelgen verify --jobs 2` killed with SIGKILL mid-run: nothing outside its report folder
changes, no process of it is left running, and the rerun passes.

"Outside" is everything the run reads or could write besides its report folder: the
repository's tracked files, the ``--generated`` folder, the scenario and plug-in files, the
working folder, the build cache and the temporary directory (``$TMPDIR``), the last two private
to the test. Two exceptions are allowed. The build cache may gain entries (a verify caches the
scenarios' closed loops there), each complete: an entry is written whole and renamed into
place, and one already there never changes. The killed run's own scratch folder (compiled
objects) stays in the temporary directory, holding nothing else, and the rerun removes it
(:mod:`modelgen.verify.workdir`). The run is small: a one-model ``--generated`` folder and
a short version of the plug-in recipe's toy scenario, so that its two jobs (the equivalence
phase, the scenario) run side by side on the two workers.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from modelgen.codegen.build import BuildOptions, run_build
from modelgen.verify import workdir

TOY = Path(__file__).parent / "toy"
ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def _short_toy(folder: Path) -> Path:
    """toy-pd.toml over 0.2 s with its first case only."""
    text = (TOY / "toy-pd.toml").read_text()
    text = text.replace("horizon = 2.0", "horizon = 0.2").replace("samples = 401", "samples = 41")
    folder.mkdir()
    path = folder / "toy-pd.toml"
    path.write_text(text[: text.index("[[case]]", text.index("[[case]]") + 1)])
    return path


def _digest(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}  # fmt: skip


def _tracked() -> dict[str, str]:
    """The repository's tracked files and their contents (empty outside a git checkout)."""
    if not (ROOT / ".git").exists() or shutil.which("git") is None:
        return {}
    names = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True)
    files = [ROOT / n for n in names.stdout.decode().split("\0") if n]
    return {str(f): hashlib.sha256(f.read_bytes()).hexdigest() for f in files if f.is_file()}


def _outside(tmp: Path, *skip: Path) -> dict:
    return {p.name: _digest(p) for p in sorted(tmp.iterdir()) if p not in skip}


def _cache_only_grew(cache: Path, before: dict[str, str]) -> bool:
    """Every entry of ``before`` unchanged, every new one a complete JSON entry (a ``.``
    temporary file of a write the kill interrupted is never read: ignored)."""
    after = _digest(cache)
    new = [cache / n for n in set(after) - set(before) if not n.startswith(".")]
    return all(after.get(n) == d for n, d in before.items()) and all(
        isinstance(json.loads(p.read_text()), dict) for p in new
    )


def _wait_for_both_jobs(proc: subprocess.Popen, tmpdir: Path) -> list[psutil.Process]:
    """Wait until both workers run their jobs (each made its job's folder); the run's
    processes then, the workers among them."""
    me = psutil.Process(proc.pid)
    for _ in range(1200):
        jobs = list(tmpdir.glob(f"{workdir.PREFIX}*/job-*"))
        workers = [p for p in me.children() if "spawn_main" in " ".join(p.cmdline())]
        if len(jobs) == 2 and len(workers) == 2:
            return me.children(recursive=True)
        assert proc.poll() is None, "verify ended before it was killed"
        time.sleep(0.05)
    raise AssertionError("the two jobs did not start")


def test_verify_killed_mid_run_changes_nothing_outside_its_report_and_the_rerun_passes(tmp_path):
    tmpdir, report, cwd = tmp_path / "tmpdir", tmp_path / "report", tmp_path / "cwd"
    cache = tmp_path / "cache"
    for d in (tmpdir, cwd, cache):
        d.mkdir()
    env = {**os.environ, "TMPDIR": str(tmpdir), "MODELGEN_CACHE_DIR": str(cache)}
    gen = tmp_path / "generated"
    run_build(BuildOptions(out_dir=gen, models=("auv_lateral_2dof",), use_cache=False))
    scenario = _short_toy(tmp_path / "inputs")
    plugin = shutil.copy(TOY / "filtered_pd.py", scenario.parent)
    cmd = [sys.executable, "-m", "modelgen", "verify", "--jobs", "2", "--generated", str(gen),
           "--scenario", str(scenario), "--plugin", str(plugin), "--no-float", "--compiler",
           "gcc", "--report", str(report)]  # fmt: skip
    skip = (report, tmpdir, cache)
    before, tracked, cached = _outside(tmp_path, *skip), _tracked(), _digest(cache)
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        processes = _wait_for_both_jobs(proc, tmpdir)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait() == -signal.SIGKILL
        _, alive = psutil.wait_procs(processes, timeout=30)
        assert alive == []  # the workers died with it
    finally:
        proc.kill()
    assert _outside(tmp_path, *skip) == before and _tracked() == tracked
    assert _cache_only_grew(cache, cached)
    left = list(tmpdir.iterdir())
    assert len(left) == 1 and workdir.stale_folders(tmpdir) == left

    again = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-3000:]
    assert json.loads((report / "report.json").read_text())["passed"] is True
    assert list(tmpdir.iterdir()) == []  # the killed run's folder went with the rerun
    assert _outside(tmp_path, *skip) == before and _tracked() == tracked
    assert _cache_only_grew(cache, cached)
