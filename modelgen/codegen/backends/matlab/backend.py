"""The MATLAB/Octave backend's registry entry (:class:`MatlabBackend`) and its evaluator: the
``.m`` functions of a module run in Octave, one process per check batch."""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from modelgen.codegen.backends import BackendConfig, Evaluator, ModuleRequest, Tool
from modelgen.codegen.backends.matlab.generate import generate_matlab, matlab_name
from modelgen.codegen.backends.matlab.printer import MATLAB_FUNCTIONS, MatlabPrinter, escape_matlab
from modelgen.codegen.function import Layout
from modelgen.codegen.templating import Code, render
from modelgen.errors import ModelgenError

__all__ = ["MATLAB_BACKEND", "MatlabBackend", "OctaveEvaluator", "OCTAVE"]

CHECK_TEMPLATE = "matlab/check.m.jinja"
#: The interpreter the verifier runs the ``.m`` functions in.
OCTAVE = Tool("octave-cli", "octave")
#: Seconds one batch may take in Octave before the check fails.
OCTAVE_TIMEOUT = 600


def _string(text: str) -> Code:
    """``text`` as a single-quoted MATLAB string literal (quotes doubled; a control character,
    which cannot be written in one, refused)."""
    if any(ord(c) < 32 for c in text):
        raise ModelgenError(f"cannot write {text!r} as a MATLAB string")
    return Code("'" + text.replace("'", "''") + "'")


def _matrix(columns: Sequence[np.ndarray]) -> Code:
    """The points' values of one input as a MATLAB matrix literal, one column per point."""
    rows = np.asarray([np.asarray(c, dtype=float).reshape(-1) for c in columns]).T
    return Code("[" + "; ".join(" ".join(repr(float(v)) for v in row) for row in rows) + "]")


class OctaveEvaluator:
    """The ``.m`` functions of one module, evaluated in one ``octave-cli`` run per
    :meth:`run`: each function called once with all its points as columns (the vectorised
    call a user makes), so a batch costs one interpreter start."""

    def __init__(self, source_dir: Path, module: str, functions: Sequence, workdir: Path,
                 templates: Path | None = None) -> None:  # fmt: skip
        self._dir, self._module, self._workdir = Path(source_dir), module, Path(workdir)
        self._functions = {f.name: f for f in functions}
        self._templates = templates

    def run(self, calls: Mapping[str, Sequence[Sequence]]) -> dict[str, list]:
        """Every call of every function, by function name (see the protocol)."""
        self._workdir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=self._workdir, prefix="octave-") as tmp:
            out = Path(tmp) / "results.txt"
            script = Path(tmp) / "check_driver.m"
            script.write_text(self._driver(calls, out))
            proc = subprocess.run([OCTAVE.command, "--no-init-file", "--no-site-file",
                                   "--quiet", "--no-history", str(script)],
                                  capture_output=True, text=True,
                                  timeout=OCTAVE_TIMEOUT, check=False)  # fmt: skip
            if proc.returncode != 0 or not out.is_file():
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
                raise ModelgenError(f"octave-cli exited with {proc.returncode}: {tail[0]}")
            return self._parse(out.read_text(), calls)

    def _driver(self, calls: Mapping[str, Sequence[Sequence]], out: Path) -> str:
        ctx = []
        for key, (fn_name, batch) in enumerate(calls.items()):
            fn = self._functions[fn_name]
            if not batch:
                continue
            ctx.append({
                "key": key, "n": len(batch),
                "function": matlab_name(self._module, fn_name),
                "args": [{"name": a.name, "value": _matrix([args[i] for args in batch])}
                         for i, a in enumerate(fn.inputs)],
                "outputs": [{"name": o.name, "matrix": o.layout is Layout.MATRIX}
                            for o in fn.outputs],
            })  # fmt: skip
        return render(CHECK_TEMPLATE, {"module": self._module, "template": CHECK_TEMPLATE,
                                       "source_dir": _string(str(self._dir.resolve())),
                                       "out": _string(str(out)), "calls": ctx},
                      self._templates)  # fmt: skip

    def _parse(self, text: str, calls: Mapping[str, Sequence[Sequence]]) -> dict[str, list]:
        names = list(calls)
        lines = iter(text.splitlines())
        results: dict[str, list] = {n: [] for n in names}
        for line in lines:
            tag, key, *rest = line.split(" ", 2)
            name = names[int(key)]
            n, fn = len(calls[name]), self._functions[name]
            if tag == "error":
                err = ModelgenError(f"Octave: {rest[0] if rest else 'error'}")
                results[name] = [err] * n
                continue
            status = np.array(next(lines).split(), dtype=float)
            outs = [np.array(next(lines).split(), dtype=float).reshape(n, o.size)
                    for o in fn.outputs]  # fmt: skip
            results[name] = [(int(status[k]), tuple(o[k] for o in outs)) for k in range(n)]
        missing = [n for n in names if calls[n] and not results[n]]
        if missing:
            raise ModelgenError(f"Octave returned nothing for {missing[0]!r}")
        return results


class MatlabBackend:
    """MATLAB/Octave: one vectorised ``<module>_<function>.m`` per function (with a help
    block documenting its arguments as the C header does), checked in Octave."""

    name = "matlab"
    title = "vectorised MATLAB/Octave functions, one .m file per function"
    config_class = BackendConfig
    printer = MatlabPrinter
    functions = MATLAB_FUNCTIONS
    template_folder = "matlab"
    language = "matlab"
    suffixes = (".m",)
    escaper = staticmethod(escape_matlab)
    generation_tool = None
    tool = OCTAVE
    loop = False

    def generate(self, request: ModuleRequest) -> dict[str, str]:
        """The module's ``.m`` files (``<module>_prepare.m`` with prepared parameters)."""
        r = request
        return generate_matlab(r.name, r.programs, kind=r.kind, origin=r.origin,
                               input_hash=r.input_hash, templates=r.templates,
                               prepared=r.prepared)  # fmt: skip

    def files(self, module: str, functions: Sequence[str]) -> tuple[str, ...]:
        """``<module>_<function>.m`` of each function."""
        return tuple(f"{matlab_name(module, f)}.m" for f in functions)

    def load(self, source_dir: Path, module: str, functions: Sequence, workdir: Path, *,
             precision: str, compilers: Sequence[str]) -> dict[str, Evaluator | str]:  # fmt: skip
        """Octave's evaluator of the module (MATLAB computes in double: a float check is not
        this backend's; a missing ``octave-cli`` is the label's reason, naming its package)."""
        if precision != "double":
            return {self.name: f"the {self.name} backend computes in double, not {precision}"}
        reason = OCTAVE.missing()
        if reason is not None:
            return {self.name: f"{reason}: not checked"}
        return {self.name: OctaveEvaluator(source_dir, module, functions, workdir / self.name)}


MATLAB_BACKEND = MatlabBackend()
