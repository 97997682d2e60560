"""A non-editable install carries what the tool needs: templates, parameter sets, scenarios."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from modelgen.codegen.build import BuildOptions, run_build

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(ROOT)],
        check=True, capture_output=True,
    )  # fmt: skip
    (path,) = out.glob("modelgen-*.whl")
    return path


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("site")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
         str(wheel)],
        check=True, capture_output=True,
    )  # fmt: skip
    return target


def test_wheel_ships_data_files(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "modelgen/model/params/thesis-5.7.toml" in names
    assert "modelgen/model/params/thesis-appD.toml" in names
    assert "modelgen/model/thruster_curves/t100.csv" in names
    assert any(n.startswith("modelgen/_data/templates/c/") for n in names)
    assert any(n.startswith("modelgen/_data/templates/numpy/") for n in names)
    assert any(n.startswith("modelgen/_data/scenarios/") and n.endswith(".toml") for n in names)


def run_installed(installed: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(installed)}
    return subprocess.run(
        [sys.executable, "-m", "modelgen", *args], cwd=cwd, env=env, capture_output=True, text=True
    )


def test_installed_package_runs_outside_the_checkout(installed, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(installed)}
    where = subprocess.run(
        [sys.executable, "-c", "import modelgen; print(modelgen.__file__)"],
        cwd=tmp_path, env=env, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert where.startswith(str(installed)), "the test must exercise the installed copy"
    listed = run_installed(installed, tmp_path, "list")
    assert listed.returncode == 0 and "auv_earth_4dof" in listed.stdout
    shown = run_installed(installed, tmp_path, "show", "auv_lateral_2dof", "--json")
    assert shown.returncode == 0, shown.stderr


def test_installed_build_finds_its_templates(installed, tmp_path, monkeypatch):
    """The installed copy's output equals the checkout's, byte for byte."""
    monkeypatch.setenv("MODELGEN_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "gen"
    built = run_installed(
        installed, tmp_path, "build", "--out", str(out), "--model", "auv_body_3dof"
    )
    assert built.returncode == 0, built.stderr
    ref = tmp_path / "ref"
    run_build(BuildOptions(out_dir=ref, models=("auv_body_3dof",), use_cache=False))
    files = sorted(p.relative_to(out) for p in (out / "auv_body_3dof").rglob("*") if p.is_file())
    assert files, "the build wrote nothing"
    for rel in files:
        assert (out / rel).read_bytes() == (ref / rel).read_bytes(), rel
