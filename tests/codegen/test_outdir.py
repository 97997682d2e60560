"""Ownership of the output folder: only modelgen's own folder is replaced, only listed files go."""

from __future__ import annotations

import json
import os
import stat
import threading
import time
from pathlib import Path

import pytest

from modelgen.codegen import outdir
from modelgen.codegen.build import BuildOptions, check_build, run_build
from modelgen.errors import ModelgenError

MODEL = ("auv_lateral_2dof",)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MODELGEN_CACHE_DIR", str(tmp_path / "modelgen-cache"))


def build(out: Path, models=MODEL, **kw):
    return run_build(BuildOptions(out_dir=out, models=models, **kw))


def test_a_build_marks_its_folder_with_tool_and_format(tmp_path):
    build(tmp_path / "gen")
    marker = json.loads((tmp_path / "gen" / outdir.MARKER).read_text())
    assert marker == {"tool": "modelgen", "format": outdir.MARKER_FORMAT}
    assert check_build(BuildOptions(out_dir=tmp_path / "gen", models=MODEL)) == []


def test_a_foreign_folder_with_a_manifest_is_refused_and_kept(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "manifest.json").write_text('{"my": "own manifest"}')
    (mine / "thesis.tex").write_text("keep me")
    with pytest.raises(ModelgenError, match=f"refusing to replace '{mine}'.*no valid"):
        build(mine)
    assert (mine / "thesis.tex").read_text() == "keep me"


def test_a_file_the_manifest_does_not_list_is_refused_and_kept(tmp_path):
    out = tmp_path / "gen"
    build(out)
    (out / MODEL[0] / "main.o").write_bytes(b"object")
    with pytest.raises(ModelgenError, match=f"'{out}'.*does not list, e.g. '{MODEL[0]}/main.o'"):
        build(out, precision="float")
    assert (out / MODEL[0] / "main.o").read_bytes() == b"object"


def test_a_marker_of_another_format_is_refused(tmp_path):
    out = tmp_path / "gen"
    build(out)
    (out / outdir.MARKER).write_text('{"tool": "modelgen", "format": 99}')
    with pytest.raises(ModelgenError, match="no valid .modelgen-output marker"):
        build(out, precision="float")


def test_a_folder_of_a_modelgen_before_the_marker_is_replaced_if_it_holds_only_its_files(
    tmp_path,
):
    out = tmp_path / "gen"
    build(out)
    (out / outdir.MARKER).unlink()
    build(out, precision="float")
    assert (out / outdir.MARKER).is_file()


def test_python_byte_code_of_the_generated_modules_does_not_block_a_rebuild(tmp_path):
    out = tmp_path / "gen"
    build(out)
    (out / MODEL[0] / "__pycache__").mkdir()
    (out / MODEL[0] / "__pycache__" / "m.cpython-311.pyc").write_bytes(b"")
    build(out, precision="float")
    assert "typedef float" in (out / MODEL[0] / f"{MODEL[0]}.h").read_text()


@pytest.mark.parametrize("check", [False, True])
def test_the_root_is_refused_before_any_work(check):
    run = check_build if check else run_build
    with pytest.raises(ModelgenError, match="'/'.*file system root"):
        run(BuildOptions(out_dir=Path("/"), models=("no_such_model",)))


def test_permissions_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        build(tmp_path / "gen")
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "gen").stat().st_mode)
    assert mode == 0o755
    assert stat.S_IMODE((tmp_path / "gen" / "manifest.json").stat().st_mode) == 0o644


def test_a_second_build_waits_for_the_lock_of_the_first(tmp_path):
    out = tmp_path / "gen"
    build(out)
    with outdir.lock(out):  # as a first build would hold it
        second = threading.Thread(target=build, args=(out, ("auv_body_3dof",)))
        second.start()
        time.sleep(0.5)
        assert second.is_alive() and not (out / "auv_body_3dof").exists()
    second.join()
    assert (out / "auv_body_3dof").is_dir()


def test_concurrent_partial_builds_into_one_folder_lose_no_model(tmp_path):
    out = tmp_path / "gen"
    build(out)
    threads = [threading.Thread(target=build, args=(out, (m,)))
               for m in ("auv_body_3dof", "auv_earth_4dof")]  # fmt: skip
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["models"]) == {MODEL[0], "auv_body_3dof", "auv_earth_4dof"}


def _leftover(parent: Path, name: str, files: dict[str, bytes]) -> Path:
    """A folder as a build killed midway leaves it beside the output."""
    folder = parent / name
    folder.mkdir()
    for rel, data in files.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)
    return folder


def test_what_killed_builds_left_beside_the_folder_goes_with_the_next_build(tmp_path):
    out = tmp_path / "gen"
    build(out)
    marker = {outdir.MARKER: outdir.marker_bytes()}
    partial = {**marker, f"{MODEL[0]}/{MODEL[0]}.c": b"/* half a file"}
    ours = [
        _leftover(tmp_path, ".gen.tmp-a1b2c3d_", partial),  # killed while writing
        _leftover(tmp_path, ".gen.tmp-00000000", {}),  # killed right after mkdtemp
        _leftover(tmp_path, ".gen.old-4242", marker),  # killed removing the previous build
    ]
    theirs = [
        _leftover(tmp_path, ".gen.tmp-zzzzzzzz", {"notes.txt": b"no marker: not ours"}),
        _leftover(tmp_path, ".gen.tmp-toolongname", marker),
        _leftover(tmp_path, ".other.tmp-a1b2c3d_", marker),
        _leftover(tmp_path, "gen.tmp-a1b2c3d_", marker),
    ]
    assert outdir.leftovers(out) == sorted(ours)
    result = build(out)  # nothing to write: the leftovers go all the same
    assert result.written == [] and result.removed == []
    assert [p for p in ours if p.exists()] == [] and all(p.is_dir() for p in theirs)
    assert (theirs[0] / "notes.txt").read_bytes() == b"no marker: not ours"


def test_a_previous_build_parked_by_the_fallback_swap_comes_back_when_the_folder_is_gone(
    tmp_path,
):
    # killed between the two renames of the swap without renameat2: the folder is missing and
    # the complete previous build sits in .gen.old-PID; the next build puts it back first
    out = tmp_path / "gen"
    build(out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    os.rename(out, tmp_path / ".gen.old-4242")
    result = build(out)
    assert result.written == [] and not (tmp_path / ".gen.old-4242").exists()
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
