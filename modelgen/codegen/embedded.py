"""The embedded profile of generated C: no heap, no stdio, no double soft float, MISRA baseline.

What an embedded user asks of a generated module beyond compiling warning-free (docs/codegen.md,
"Embedded profile"):

* no object needs ``malloc``/``free`` or any stdio symbol (``nm -u``; the example ``main.c``
  files print by design and are not checked);
* a float build for the Cortex-M4F needs no double soft-float routine (``__aeabi_d*``,
  ``__adddf3``, ...) and no double ``math.h`` function: every operation stays on the
  single-precision FPU;
* cppcheck's MISRA C 2012 add-on finds nothing beyond a checked-in baseline of justified
  deviations (counts per file and rule, so a moved line is not a new finding), keyed by each
  module folder's hash so that CI re-checks only what changed.

Run ``python -m modelgen.codegen.embedded --update GENERATED BASELINE`` to rewrite the baseline
after a deliberate change (then justify any new rule in the baseline and in docs/codegen.md).
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

from modelgen.errors import ModelgenError

__all__ = ["HEAP_AND_STDIO", "DOUBLE_LIBM", "undefined_symbols", "forbidden_symbols",
           "soft_double_symbols", "misra_findings", "misra_baseline", "new_findings",
           "cppcheck_version", "folder_hash", "module_folders"]  # fmt: skip

#: Heap and stdio: an object naming one of these cannot run where there is neither.
HEAP_AND_STDIO = frozenset({
    "malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign",
    "printf", "fprintf", "sprintf", "snprintf", "vprintf", "vfprintf", "vsprintf", "vsnprintf",
    "puts", "fputs", "putchar", "fputc", "putc", "fwrite", "fread", "fopen", "fclose", "fflush",
    "scanf", "fscanf", "sscanf", "getchar", "fgets", "gets", "perror", "setvbuf",
    "stdout", "stderr", "stdin", "_impure_ptr", "__iob", "_IO_putc", "__printf_chk",
    "__fprintf_chk", "__sprintf_chk", "__snprintf_chk",
})  # fmt: skip

#: The double functions of math.h whose float forms (``sinf``, ...) a float build calls.
DOUBLE_LIBM = frozenset({
    "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log",
    "log10", "log1p", "expm1", "pow", "sqrt", "cbrt", "hypot", "fabs", "floor", "ceil", "round",
    "trunc", "fmod", "fmin", "fmax", "copysign", "erf", "erfc",
})  # fmt: skip

# libgcc's double routines (__adddf3, __muldf3, __extendsfdf2, __fixdfsi, __floatsidf, ...)
# and the ARM EABI names for them (__aeabi_dadd, __aeabi_f2d, __aeabi_d2f, __aeabi_dcmplt, ...)
_SOFT_DOUBLE = re.compile(r"^__aeabi_(d\w*|\w*2d|\w*d2\w*)$|^__\w*df\d?$|^__\w*df\w*\d$")


def undefined_symbols(nm: str, obj: Path) -> list[str]:
    """The undefined symbols of ``obj`` (``nm -u``), sorted."""
    out = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True, check=True).stdout
    return sorted({line.split()[-1] for line in out.splitlines() if line.strip()})


def forbidden_symbols(symbols: list[str]) -> list[str]:
    """The heap and stdio symbols among ``symbols``."""
    return [s for s in symbols if s in HEAP_AND_STDIO]


def soft_double_symbols(symbols: list[str]) -> list[str]:
    """The double soft-float routines and double math.h functions among ``symbols``."""
    return [s for s in symbols if _SOFT_DOUBLE.match(s) or s in DOUBLE_LIBM]


# ----------------------------------------------------------------------------- MISRA C 2012


def cppcheck_version(cppcheck: str) -> str:
    """``Cppcheck 2.10`` and the like (the findings are a function of it)."""
    return subprocess.run([cppcheck, "--version"], capture_output=True, text=True,
                          check=True).stdout.strip()  # fmt: skip


def _require_cppcheck() -> str:
    exe = shutil.which("cppcheck")
    if exe is None:
        raise ModelgenError("cppcheck is not installed (Debian: apt-get install cppcheck)")
    return exe


def misra_findings(root: Path, files: list[Path]) -> dict[str, dict[str, int]]:
    """``{file relative to root: {rule: count}}`` of cppcheck's MISRA C 2012 add-on on
    ``files`` (each checked with the headers of its own folder)."""
    if not files:
        return {}
    cppcheck = _require_cppcheck()
    out: dict[str, Counter] = {str(f.relative_to(root)): Counter() for f in files}
    with tempfile.TemporaryDirectory(prefix="modelgen-misra-") as tmp:
        cmd = [cppcheck, "--addon=misra", "--std=c99", "--quiet", f"--cppcheck-build-dir={tmp}",
               "--template={file}\t{id}", *(str(f) for f in files)]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
    if proc.returncode != 0:
        raise ModelgenError(f"cppcheck failed: {(proc.stderr.strip().splitlines() or [''])[0]}")
    for line in proc.stderr.splitlines():
        path, _, rule = line.partition("\t")
        if rule.startswith("misra-c2012-"):
            rel = str(Path(path).resolve().relative_to(root.resolve()))
            out.setdefault(rel, Counter())[rule.removeprefix("misra-c2012-")] += 1
    return {k: dict(sorted(v.items())) for k, v in sorted(out.items())}


def folder_hash(folder: Path) -> str:
    """The SHA-256 of a module folder's C sources and headers (names and text): unchanged
    text under the same cppcheck, unchanged findings."""
    h = hashlib.sha256()
    for f in sorted(p for p in folder.iterdir() if p.suffix in (".c", ".h")):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def module_folders(root: Path) -> list[Path]:
    """Every folder under ``root`` holding generated C (the MISRA check's scope)."""
    return sorted({p.parent for p in root.rglob("*.c")})


def misra_baseline(root: Path, version: str, reasons: dict[str, str]) -> dict:
    """The baseline document over every module folder under ``root``: the cppcheck version,
    each folder's hash, each file's findings by rule, and the one-line justification of every
    rule (``reasons``; a rule without one says so)."""
    folders = module_folders(root)
    findings = misra_findings(root, sorted(p for d in folders for p in d.glob("*.c")))
    rules = sorted({r for f in findings.values() for r in f}, key=_rule_key)
    return {
        "cppcheck": version,
        "rules": {r: reasons.get(r, "UNJUSTIFIED: write the reason") for r in rules},
        "folders": {str(d.relative_to(root)): folder_hash(d) for d in folders},
        "files": {k: v for k, v in findings.items() if v},
    }


def _rule_key(rule: str) -> tuple[int, ...]:
    return tuple(int(p) for p in rule.split("."))


def new_findings(baseline: dict, current: dict[str, dict[str, int]]) -> list[str]:
    """Each (file, rule) with more findings than the baseline allows, as one line."""
    lines = []
    for rel, rules in current.items():
        allowed = baseline["files"].get(rel, {})
        for rule, count in rules.items():
            if count > allowed.get(rule, 0):
                lines.append(f"{rel}: misra-c2012-{rule}: {count} finding(s), baseline "
                             f"{allowed.get(rule, 0)}")  # fmt: skip
    return lines


def _main(argv: list[str]) -> int:
    if len(argv) != 3 or argv[0] != "--update":
        print(
            "usage: python -m modelgen.codegen.embedded --update GENERATED BASELINE.json",
            file=sys.stderr,
        )
        return 2
    root, path = Path(argv[1]).resolve(), Path(argv[2])
    old = json.loads(path.read_text()) if path.exists() else {"rules": {}}
    doc = misra_baseline(root, cppcheck_version(_require_cppcheck()), old["rules"])
    path.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
    unjustified = [r for r, why in doc["rules"].items() if why.startswith("UNJUSTIFIED")]
    print(f"{path}: {len(doc['folders'])} folders, rules {', '.join(doc['rules'])}"
          + (f"; justify {', '.join(unjustified)}" if unjustified else ""))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
