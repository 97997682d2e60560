"""`modelgen sweep --store DIR` killed with SIGKILL after some chunks finished: the rerun computes
only the missing chunks, and its summary and table equal an uninterrupted run's bit for bit.

The campaign is the plug-in recipe's toy (a filtered PD, cheap to design) on its compiled C
driver, in the command's own process (``--workers 0``), six chunks of twenty samples. The kill
comes as soon as two chunks are in the store. A Dask worker killed mid-campaign is
``tests/verify/test_sweep.py::test_a_chunk_whose_worker_is_killed_is_retried_counted_and_gives_
the_same_rows``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TOY = Path(__file__).parent / "toy"
CHUNKS = 6
#: The summary's wall-time fields, the only ones a rerun may change.
TIMING = ("seconds", "samples_per_second")

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def _args(store: Path, out: Path) -> list[str]:
    return ["sweep", str(TOY / "toy-pd.toml"), "--plugin", str(TOY / "filtered_pd.py"),
            "--case", "pd", "--samples", str(20 * CHUNKS), "--chunk", "20", "--vary-x0",
            "x=+-0.1", "--vary-disturbance", "amplitude=+-50%", "--seed", "35", "--backend", "c",
            "--workers", "0", "--store", str(store), "--json", str(out / "summary.json"),
            "--table", str(out / "table.csv"), "--format", "csv"]  # fmt: skip


def _stored(store: Path) -> dict[str, tuple[int, int, bytes]]:
    """Each stored chunk's inode, modification time and content, by file name."""
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted(store.glob("*/chunk-*.json"))}  # fmt: skip


def _without_timing(summary_file: Path) -> dict:
    out = json.loads(summary_file.read_text())
    assert all(out.pop(k) is not None for k in TIMING)
    return out


def _kill_after_two_chunks(cmd: list[str], store: Path) -> None:
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while len(list(store.glob("*/chunk-*.json"))) < 2:
            assert proc.poll() is None, "the campaign ended before two chunks were stored"
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait() == -signal.SIGKILL
    finally:
        proc.kill()


def test_a_killed_campaign_reruns_only_its_missing_chunks_and_gives_the_same_summary(tmp_path):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    for d in (whole, killed):
        d.mkdir()
    # uninterrupted, in a process of its own as the killed run and its rerun are: a plug-in
    # kind loaded into this pytest worker by an earlier test file was seen missing once here
    r = subprocess.run([sys.executable, "-m", "modelgen", *_args(whole / "store", whole)],
                       capture_output=True, text=True, env=os.environ)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    cmd = [sys.executable, "-m", "modelgen", *_args(killed / "store", killed)]
    _kill_after_two_chunks(cmd, killed / "store")
    before = _stored(killed / "store")
    assert 2 <= len(before) < CHUNKS and not (killed / "summary.json").exists()

    rerun = subprocess.run(cmd, capture_output=True, text=True, env=os.environ)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    line = f"{len(before)} chunk(s) loaded from {killed / 'store'}, {CHUNKS - len(before)} run"
    assert line in rerun.stderr
    after = _stored(killed / "store")
    assert len(after) == CHUNKS and all(after[n] == v for n, v in before.items())
    assert _without_timing(killed / "summary.json") == _without_timing(whole / "summary.json")
    assert (killed / "table.csv").read_bytes() == (whole / "table.csv").read_bytes()
    assert sorted(p.name for p in (killed / "store").glob("*/chunk-*.json")) == sorted(
        p.name for p in (whole / "store").glob("*/chunk-*.json")
    )
