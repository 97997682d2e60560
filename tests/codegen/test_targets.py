"""Cross targets: every generated file compiles for the ATmega2560 and the Cortex-M4F, warning-free,
and meets the embedded profile there and on the host (no heap or stdio symbol; a float build
on the Cortex-M4F needs no double soft-float routine).

The compilers come from Debian's gcc-avr and gcc-arm-none-eabi (``.ci/run`` installs them); a
test whose compiler is missing is skipped naming the package. Each generated source is compiled
once per target and real type (the ``objects`` fixture) and every check reads those objects.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.codegen.embedded import forbidden_symbols, soft_double_symbols, undefined_symbols
from modelgen.codegen.targets import TARGETS, WARNING_FLAGS

#: every cross target of the registry (a new one is tested with no edit here)
CROSS = tuple(name for name, t in TARGETS.items() if t.cross)
PROBE = Path(__file__).parent / "data" / "embedded_probe.c"


def test_the_registry_has_the_host_and_a_cross_target():
    """The parametrisations above read the registry: an empty one would test nothing."""
    assert CROSS and set(TARGETS) - set(CROSS)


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


@pytest.fixture(scope="module")
def objects(builds, tmp_path_factory):
    """``objects(target, precision)``: ``{source relative to the build: object}`` of every
    generated source but the example main.c files, each compiled once (warning-free)."""
    cache: dict = {}

    def get(target: str, precision: str) -> dict[Path, Path]:
        if (target, precision) not in cache:
            _require(target)
            work = tmp_path_factory.mktemp(f"obj-{target}-{precision}")
            out = {}
            for src in _sources(builds[precision]):
                rel = src.relative_to(builds[precision])
                out[rel] = work / f"{'_'.join(rel.parts[:-1])}_{src.stem}.o"
                _compile(target, src, out[rel])
            cache[target, precision] = out
        return cache[target, precision]

    return get


def _nm(target: str) -> str:
    nm = shutil.which(TARGETS[target].nm())
    if nm is None:
        pytest.skip(f"{TARGETS[target].nm()} is not installed (.ci/run installs "
                    f"{TARGETS[target].packages})")  # fmt: skip
    return nm


@pytest.mark.parametrize("target", CROSS)
@pytest.mark.parametrize("precision", ["float", "double"])
def test_every_generated_file_cross_compiles(builds, objects, target, precision):
    """Models and controllers, both real types (a double build on the Cortex-M4F is legal C,
    only slower), under -Wall -Wextra -Werror -Wdouble-promotion."""
    sources = objects(target, precision)
    assert any("controllers" in p.parts for p in sources) and len(sources) >= 8
    assert all(obj.stat().st_size > 0 for obj in sources.values())


@pytest.mark.parametrize("target", tuple(TARGETS))
@pytest.mark.parametrize("precision", ["float", "double"])
def test_no_object_needs_the_heap_or_stdio(objects, target, precision):
    """Embedded profile: no malloc/free/printf/stdio symbol among any object's undefined
    symbols (nm -u); the example main.c files print by design and are not compiled here."""
    nm = _nm(target)
    found = {str(rel): bad for rel, obj in objects(target, precision).items()
             if (bad := forbidden_symbols(undefined_symbols(nm, obj)))}  # fmt: skip
    assert found == {}


def test_float_build_on_the_cortex_m4f_needs_no_double_routine(objects):
    """Embedded profile: every float object runs on the single-precision FPU alone: no
    __aeabi_d*/__*df3 soft-float routine and no double math.h function (sin for sinf)."""
    nm = _nm("cortex-m4f")
    found = {str(rel): bad for rel, obj in objects("cortex-m4f", "float").items()
             if (bad := soft_double_symbols(undefined_symbols(nm, obj)))}  # fmt: skip
    assert found == {}


def test_profile_checks_name_what_they_forbid(tmp_path):
    """The checks above can fail: a probe with malloc, printf and a double expression in a
    float function, compiled for the Cortex-M4F, shows each symbol they look for."""
    nm = _nm("cortex-m4f")
    obj = tmp_path / "probe.o"
    cmd = [_require("cortex-m4f"), "-std=c99", *TARGETS["cortex-m4f"].flags, "-c", str(PROBE),
           "-o", str(obj)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True)
    symbols = undefined_symbols(nm, obj)
    assert set(forbidden_symbols(symbols)) >= {"malloc", "free", "printf"}
    soft = soft_double_symbols(symbols)
    assert "sin" in soft and any(s.startswith("__aeabi_d") for s in soft), symbols


def test_double_build_on_avr_is_the_float_build(objects):
    """avr-gcc's double is 32 bits and avr-libc's sinf is sin: the two builds give the same
    machine code, function by function (the objects' code sections are identical)."""
    objdump = shutil.which("avr-objdump")
    floats, doubles = objects("atmega2560", "float"), objects("atmega2560", "double")
    if objdump is None:
        pytest.skip("avr-objdump is not installed (.ci/run installs binutils-avr)")
    assert floats.keys() == doubles.keys()
    for rel in floats:
        code = {}
        for precision, obj in (("float", floats[rel]), ("double", doubles[rel])):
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
