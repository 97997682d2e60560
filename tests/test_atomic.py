"""Files replaced whole (modelgen.atomic): the previous file or the new one, never half."""

from __future__ import annotations

import os

import pytest

from modelgen.atomic import replace_bytes, replace_text


def test_the_file_is_replaced_and_nothing_else_stays(tmp_path):
    path = tmp_path / "report.json"
    path.write_text("old")
    replace_text(path, '{"passed": true}\n')
    assert path.read_text() == '{"passed": true}\n' and os.listdir(tmp_path) == ["report.json"]


def test_a_write_that_fails_before_the_rename_leaves_the_previous_file(tmp_path, monkeypatch):
    # as a kill between the write and the rename would: the target is never half written
    path = tmp_path / "report.json"
    path.write_text("previous")

    def refuse(*_args):
        raise OSError("no space left on device")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError, match="no space"):
        replace_text(path, "x" * 100_000)
    assert path.read_text() == "previous" and os.listdir(tmp_path) == ["report.json"]


def test_bytes_are_replaced_whole_too(tmp_path):
    # a plot or a Parquet table: binary, replaced the same way
    path = tmp_path / "run.png"
    path.write_bytes(b"old")
    replace_bytes(path, b"\x89PNG\r\n\x1a\n\x00")
    assert path.read_bytes() == b"\x89PNG\r\n\x1a\n\x00" and os.listdir(tmp_path) == ["run.png"]
