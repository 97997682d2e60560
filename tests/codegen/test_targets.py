"""Cross targets: every generated file compiles for the ATmega2560 and the Cortex-M4F, warning-free.

The compilers come from Debian's gcc-avr and gcc-arm-none-eabi (``.ci/run`` installs them); a
test whose compiler is missing is skipped naming the package.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.codegen.targets import TARGETS, WARNING_FLAGS

CROSS = ("atmega2560", "cortex-m4f")


def _require(target: str) -> str:
    t = TARGETS[target]
    exe = shutil.which(t.compiler)
    if exe is None:
        pytest.skip(f"{t.compiler} is not installed (.ci/run installs {t.packages})")
    return exe


def _sources(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.c") if p.name != "main.c")


def _compile(target: str, source: Path, obj: Path) -> None:
    cmd = [_require(target), *WARNING_FLAGS, *TARGETS[target].flags, f"-I{source.parent}",
           "-c", str(source), "-o", str(obj)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, f"{target}: {source.name}\n{proc.stderr}"


@pytest.mark.parametrize("target", CROSS)
@pytest.mark.parametrize("precision", ["float", "double"])
def test_every_generated_file_cross_compiles(builds, target, precision, tmp_path):
    """Models and controllers, both real types (a double build on the Cortex-M4F is legal C,
    only slower), under -Wall -Wextra -Werror -Wdouble-promotion."""
    sources = _sources(builds[precision])
    assert any("controllers" in p.parts for p in sources) and len(sources) >= 8
    for src in sources:
        _compile(target, src, tmp_path / f"{src.stem}.o")


def test_double_build_on_avr_is_the_float_build(builds, tmp_path):
    """avr-gcc's double is 32 bits and avr-libc's sinf is sin: the two builds give the same
    machine code, function by function (the objects' code sections are identical)."""
    objdump = shutil.which("avr-objdump")
    _require("atmega2560")
    if objdump is None:
        pytest.skip("avr-objdump is not installed (.ci/run installs binutils-avr)")
    for src in _sources(builds["float"]):
        rel = src.relative_to(builds["float"])
        code = {}
        for precision in ("float", "double"):
            obj = tmp_path / f"{src.stem}_{precision}.o"
            _compile("atmega2560", builds[precision] / rel, obj)
            dump = subprocess.run([objdump, "-d", str(obj)], capture_output=True, text=True,
                                  check=True).stdout  # fmt: skip
            code[precision] = dump.split("\n", 3)[3]  # past the file name line
        assert code["float"] == code["double"], rel


def _cli(tmp_path, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "MODELGEN_CACHE_DIR": str(tmp_path / "cache"), **(env or {})}
    return subprocess.run([sys.executable, "-m", "modelgen", *args], capture_output=True,
                          text=True, env=env)  # fmt: skip


def test_target_build_records_flash_and_stack(tmp_path):
    """`build --target atmega2560`: float code, the target in the header and the build
    fragments, each function's flash and stack in the manifest, and --check passes."""
    _require("atmega2560")
    out = tmp_path / "gen"
    args = ("build", "--out", str(out), "--model", "auv_lateral_2dof", "--target", "atmega2560")
    proc = _cli(tmp_path, *args)
    assert proc.returncode == 0, proc.stderr
    header = (out / "auv_lateral_2dof" / "auv_lateral_2dof.h").read_text()
    assert "typedef float auv_lateral_2dof_real;" in header
    assert "Target: atmega2560" in header
    assert "MODELGEN_TARGET_CFLAGS := -mmcu=atmega2560 -Os" in (out / "modelgen.mk").read_text()
    assert "-mmcu=atmega2560" in (out / "modelgen.cmake").read_text()
    manifest = json.loads((out / "manifest.json").read_text())
    sizes = manifest["sizes"]["auv_lateral_2dof"]
    assert set(sizes) == {"prepare", "rhs", "rhs_jac_x", "rhs_jac_u", "output"}
    assert all(s["flash"] > 0 and s["stack"] >= 0 for s in sizes.values())
    assert sizes["prepare"]["flash"] > sizes["output"]["flash"]  # it divides: soft-float calls
    assert _cli(tmp_path, *args, "--check").returncode == 0


def test_target_bad_input(tmp_path):
    """An unknown target is a usage error; a cross compiler that is missing is named in one
    line (exit 1), and nothing is written."""
    proc = _cli(tmp_path, "build", "--out", str(tmp_path / "gen"), "--target", "pdp11")
    assert proc.returncode == 2 and "pdp11" in proc.stderr
    bare = tmp_path / "bin"
    bare.mkdir()
    (bare / "python").symlink_to(sys.executable)  # a PATH with no compilers at all
    proc = _cli(tmp_path, "build", "--out", str(tmp_path / "gen"), "--model", "auv_lateral_2dof",
                "--target", "cortex-m4f", env={"PATH": str(bare)})  # fmt: skip
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert proc.returncode == 1 and len(errors) == 1, proc.stderr
    assert "arm-none-eabi-gcc" in errors[0] and "not installed" in errors[0]
    assert "Traceback" not in proc.stderr and not (tmp_path / "gen").exists()
