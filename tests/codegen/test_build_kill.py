"""`modelgen build` killed with SIGKILL at 50 random moments: the output folder holds the complete
old build or the complete new one, and `build --check` says which.

Two builds of one model and one controller alternate in one folder: double (A) and float (B),
so every file but the Python modules differs. Each round kills the build of the other one at a
seeded random moment within the build's measured duration; the folder must then equal the known
good tree of A or of B byte for byte, and `build --check` must pass for that one and fail for
the other. The builds run warm (the build cache filled, modelgen imported) in children forked
by :mod:`tests.forkserver`, so a build takes tens of milliseconds, nearly all of them in the
build itself: fifty kills cost a few seconds.
"""

from __future__ import annotations

import os
import random
import statistics
from pathlib import Path

import pytest

from modelgen.codegen import outdir
from tests.forkserver import ForkServer

KILLS = 50
SEED = 35
MODULES = ["--model", "auv_lateral_2dof", "--jobs", "1"]
PRECISION = {"A": "double", "B": "float"}

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork()")


def _argv(which: str, out: Path, check: bool = False) -> list[str]:
    return ["build", *MODULES, "--precision", PRECISION[which], "--out", str(out),
            *(["--check"] if check else [])]  # fmt: skip


def _tree(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}  # fmt: skip


def _which(tree: dict[str, bytes], good: dict[str, dict[str, bytes]]) -> str:
    """ "A" or "B", the known good tree the folder equals; else the test fails naming what
    differs from the nearer one."""
    for name, known in good.items():
        if tree == known:
            return name
    near = min(good.values(), key=lambda k: len(set(k) ^ set(tree)))
    odd = sorted(set(near) ^ set(tree)) + sorted(r for r in near if tree.get(r, near[r]) != near[r])
    raise AssertionError(f"the folder is neither build: it differs from both, e.g. in {odd[:5]}")


@pytest.fixture
def server(tmp_path):
    env = {**os.environ, "MODELGEN_CACHE_DIR": str(tmp_path / "cache"), "OPENBLAS_NUM_THREADS": "1"}
    with ForkServer(env, tmp_path / "server.log") as srv:
        warm = tmp_path / "warm"  # fills the cache: each build after it only renders a tree
        exits = srv.warm(_argv("A", warm), _argv("B", warm), _argv("A", warm, check=True))
        assert exits == [0, 0, 1], (tmp_path / "server.log").read_text()
        yield srv


def test_a_build_killed_at_50_random_moments_leaves_the_old_or_the_new_build(server, tmp_path):
    out, log = tmp_path / "k" / "out", tmp_path / "build.log"
    good = {}
    for which in ("A", "B"):
        assert server.run(_argv(which, out), log).exit == 0, log.read_text()
        good[which] = _tree(out)
    assert good["A"] != good["B"]
    durations = [server.run(_argv(w, out), log).seconds for w in "ABAB"]
    duration = statistics.median(durations)  # the folder holds B again
    rng = random.Random(SEED)
    state, outcomes = "B", {"killed, old kept": 0, "killed, new in place": 0, "finished": 0}
    for _ in range(KILLS):
        new = "A" if state == "B" else "B"
        end = server.run(_argv(new, out), log, kill_after=rng.uniform(0.0, duration))
        now = _which(_tree(out), good)
        logs = [tmp_path / f"check-{w}.log" for w in good]
        ends = server.run_all([_argv(w, out, check=True) for w in good], logs)
        checks = {w: e.exit for w, e in zip(good, ends, strict=True)}
        assert checks == {w: 0 if w == now else 1 for w in good}, [p.read_text() for p in logs]
        if not end.killed:
            assert (end.exit, now) == (0, new), log.read_text()
        outcomes["finished" if not end.killed else
                 "killed, new in place" if now == new else "killed, old kept"] += 1  # fmt: skip
        state = now
    # every kill landing before the build wrote anything would prove nothing
    assert outcomes["killed, old kept"] and outcomes["killed, new in place"] + outcomes["finished"]
    # a complete build removes what the killed ones left beside the folder
    assert server.run(_argv("A" if state == "B" else "B", out), log).exit == 0
    assert outdir.leftovers(out) == [] and sorted(os.listdir(out.parent)) == [".out.lock", "out"]
    print(f"{KILLS} kills over {duration * 1e3:.0f} ms builds: {outcomes}")
