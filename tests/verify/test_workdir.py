"""The scratch folder of a verify run: locked while its run lives, removed by the next run when
a killed run left it."""

from __future__ import annotations

import fcntl
import os
import tempfile

import pytest

from modelgen.verify import workdir


@pytest.fixture
def tmpdir_(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    return tmp_path


def _folder(root, name, lock=True):
    folder = root / name
    (folder / "job-0").mkdir(parents=True)
    (folder / "job-0" / "lib.so").write_bytes(b"compiled")
    if lock:
        (folder / workdir.LOCK).write_bytes(b"")
    return folder


def test_a_runs_folder_is_locked_while_it_runs_and_gone_after(tmpdir_):
    with workdir.work_folder() as work:
        assert work.parent == tmpdir_ and work.name.startswith(workdir.PREFIX)
        assert sorted(os.listdir(work)) == [workdir.LOCK]
        assert workdir.stale_folders() == []  # its lock is held
    assert not work.exists()


def test_the_folders_of_killed_runs_go_with_the_next_run_and_nothing_else(tmpdir_):
    killed = _folder(tmpdir_, f"{workdir.PREFIX}k1ll3d_0")
    live = _folder(tmpdir_, f"{workdir.PREFIX}alive000")
    unlocked = [
        _folder(tmpdir_, f"{workdir.PREFIX}nolock00", lock=False),  # being set up, or older
        _folder(tmpdir_, f"{workdir.PREFIX}toolongname"),
        _folder(tmpdir_, "modelgen-fuzz-abcdefgh"),
    ]
    fd = os.open(live / workdir.LOCK, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # as its run holds it
        assert workdir.stale_folders() == [killed]
        with workdir.work_folder() as work:
            assert not killed.exists() and live.is_dir() and all(p.is_dir() for p in unlocked)
        assert sorted(p.name for p in tmpdir_.iterdir()) == sorted(
            [live.name, *(p.name for p in unlocked)]
        )
        assert not work.exists()
    finally:
        os.close(fd)
