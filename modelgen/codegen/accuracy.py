"""The precision report of a float build: every output entry's float error, entry by entry.

For each generated function of a float module and each entry of its outputs, the float C code
(compiled once per module on the host, :data:`COMPILE_FLAGS` and the strict flags) is compared
with the double code (the module's numpy functions in float64, which run the same straight-line
programs) at the same inputs: :data:`SAMPLES` points of a box, drawn with the fixed seed
:data:`SEED` and rounded to float, so the difference is the float evaluation's error and not the
rounding of the inputs, and a rebuild gives the same numbers. Per entry:

* ``magnitude``: the largest |value| of the entry over the box (the double code's);
* ``max_error``: the largest |float - double| over the box;
* ``ulps``: ``max_error`` in units in the last place of a float of that magnitude;
* ``relative``: ``max_error / magnitude`` (0 for an entry that is 0 in both codes over the
  whole box, null where only the float code is nonzero there);
* ``bits_lost``: ``log2(ulps)``, from 0 (within one ulp) to 24 (float keeps 24 significand bits:
  from 24 on, no digit is right at the scale of the entry's own values; ``ulps`` and
  ``relative`` say by how much). An entry that is not finite in float where it is in double
  loses all 24. An entry whose exact value is 0 but which the double code computes as rounding
  noise (a sum that cancels exactly) has that noise as its magnitude, so it loses all 24 too:
  the float value is noise of a larger size.

An entry that loses more than :data:`LOSS_BITS` is named by ``modelgen build``; the
double code's own error (about 2^-53 of the terms it sums) bounds what can be seen.

The box. A model's states, inputs and disturbances are sampled in the ranges of the model
file's optional ``[ranges]`` table, the others in :data:`DEFAULT_RANGE`, at the model's own
parameter values (its default set, fixed); a model without a complete set is not measured
(the report says so). The states that a scenario's verified runs visit are not used: getting
them means designing the scenario's controller (LMI, Riccati) and simulating its closed loop,
which ``modelgen build`` does not do (it builds controllers with ``design=False``). A
controller's arguments are sampled within :data:`CONTROLLER_SPREAD` of the example values of
its ``main.c``.
"""

from __future__ import annotations

import functools
import math
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.codegen.function import SymbolicFunction
from modelgen.errors import ModelgenError

__all__ = ["SAMPLES", "SEED", "LOSS_BITS", "SIGNIFICAND_BITS", "DEFAULT_RANGE",
           "CONTROLLER_SPREAD", "COMPILE_FLAGS", "Box", "model_box", "controller_box",
           "measure_module", "not_measured", "accuracy_key", "entry_statistics", "lossy_entries",
           "summary_line", "entry_line", "check_report", "check_tolerance",
           "PrecisionToleranceError"]  # fmt: skip

#: Points per module: enough for the worst case of a smooth function over a box to show, few
#: enough that the measurement stays a small part of a float build (one compile per module).
SAMPLES = 256
#: The sampling seed (fixed: a rebuild gives byte-identical reports).
SEED = 35
#: An entry that loses more than this many of float's 24 significand bits is named on stderr.
LOSS_BITS = 12.0
#: Significand bits of an IEEE single (the float build's real).
SIGNIFICAND_BITS = 24
#: The range of a state, input or disturbance that no ``[ranges]`` entry gives (SI units; for
#: angles +-57 degrees, away from the pitch singularity of the Euler-angle kinematics).
DEFAULT_RANGE = (-1.0, 1.0)
#: A controller argument is sampled in [v - s|v|, v + s|v|] around its example value v
#: (in [-s, s] where v = 0).
CONTROLLER_SPREAD = 0.25
#: The host compiler's flags of the measured float code: FMA contraction off, so that a host
#: that fuses (aarch64) measures the same arithmetic as one that does not (x86-64); -O0 because
#: IEEE arithmetic without -ffast-math gives the same results at every optimisation level (the
#: catalog's reports are identical at -O0 and -O2) and compiles 3-5 times faster (the 5.7
#: neuro-fuzzy controller: 0.34 s against 1.6 s), which is most of what the report costs.
COMPILE_FLAGS = ("-O0", "-ffp-contract=off")
#: The host compiler the float code is measured with.
HOST_COMPILER = "cc"
_FLT_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class Box:
    """Where a module is sampled: per argument the low and high ends of each entry (sampled
    uniformly) or its fixed values, and how the box was chosen (``source``, for the report)."""

    low: dict[str, np.ndarray]
    high: dict[str, np.ndarray]
    fixed: dict[str, np.ndarray]
    source: str
    ranges: dict[str, list[float]]

    def sample(self, names: Sequence[str], n: int = SAMPLES, seed: int = SEED
               ) -> dict[str, np.ndarray]:  # fmt: skip
        """``n`` points (``{arg: (n, size)}``) for the arguments ``names``, in that order from one
        generator, rounded to float (both codes see the same float inputs)."""
        rng = np.random.default_rng(seed)
        out = {}
        for name in names:
            if name in self.fixed:
                values = np.broadcast_to(self.fixed[name], (n, self.fixed[name].size))
            else:
                lo, hi = self.low[name], self.high[name]
                values = lo + (hi - lo) * rng.random((n, lo.size))
            out[name] = np.asarray(values, dtype=np.float32).astype(np.float64)
        return out

    def as_dict(self) -> dict:
        """The box as the manifest records it: its source and the ranges a file gave."""
        return {"source": self.source, "ranges": self.ranges}


def model_box(model, functions: Sequence[SymbolicFunction], values: Sequence[float] | None,
              values_source: str) -> Box | None:  # fmt: skip
    """The box of a model's functions (see the module docstring); None when the model has
    parameters and ``values`` (in ``model.parameters`` order) is None."""
    if model.parameters and values is None:
        return None
    given = {name: (low, high) for name, low, high in model.ranges}
    low, high, fixed = {}, {}, {}
    for arg in functions[0].inputs:
        if arg.name == "p":
            fixed["p"] = np.array(values, dtype=float)
            continue
        bounds = [given.get(s.name, DEFAULT_RANGE) for s in arg.flat]
        low[arg.name] = np.array([b[0] for b in bounds])
        high[arg.name] = np.array([b[1] for b in bounds])
    where = f"the [ranges] of {model.default_parameter_set}" if given else "the default box"
    lo, hi = DEFAULT_RANGE
    source = (f"{where}, every other state, input and disturbance in [{lo:g}, {hi:g}]"
              + (f"; parameters: {values_source}" if model.parameters else ""))  # fmt: skip
    return Box(low, high, fixed, source, {k: [v[0], v[1]] for k, v in given.items()})


def controller_box(examples: Mapping[str, Sequence[float]]) -> Box:
    """A controller's box: each argument entry within :data:`CONTROLLER_SPREAD` of its example
    value (the values its ``main.c`` calls it with)."""
    low, high = {}, {}
    s = CONTROLLER_SPREAD
    for name, vals in examples.items():
        v = np.asarray(vals, dtype=float)
        half = np.where(v == 0, s, s * np.abs(v))
        low[name], high[name] = v - half, v + half
    return Box(low, high, {}, f"within {s:.0%} of main.c's example inputs (+-{s:g} at zeros)", {})


@functools.cache
def _compiler() -> tuple[str, str] | None:
    """(path, first line of ``--version``) of the host compiler, or None when it is missing."""
    exe = shutil.which(HOST_COMPILER)
    if exe is None:
        return None
    proc = subprocess.run([exe, "--version"], capture_output=True, text=True)
    return exe, (proc.stdout.splitlines() or [""])[0]


def _fastmath_sources(folder: Path, module: str) -> list[str]:
    """A fast-math module's ``modelgen_fastmath.c`` (with its header) written into ``folder``:
    its report then measures the certified functions it calls (none for other modules)."""
    from modelgen.codegen.fastmath.render import FASTMATH_MODULE, render_fastmath

    if f'#include "{FASTMATH_MODULE}.h"' not in (folder / f"{module}.c").read_text():
        return []
    for name, text in render_fastmath().items():
        (folder / name).write_text(text)
    return [f"{FASTMATH_MODULE}.c"]


def accuracy_key() -> list:
    """What a measured report depends on besides the module (for the build cache's keys)."""
    return [SAMPLES, SEED, LOSS_BITS, list(COMPILE_FLAGS), list(_compiler() or ())]


def not_measured(reason: str) -> dict:
    """The report of a module that could not be measured, saying why."""
    return {"measured": False, "reason": reason}


def _entry_labels(fn: SymbolicFunction) -> tuple[list[str], list[str]]:
    """``out[k]`` of every stored entry of every output, and its element name: the output's
    own, ``row i, column j`` of a matrix, "" for an unnamed vector entry."""
    from modelgen.codegen.function import Layout, storage_positions

    labels, names = [], []
    for o in fn.outputs:
        labels += [f"{o.name}[{k}]" for k in range(o.size)]
        if o.element_names:
            names += list(o.element_names)
        elif o.layout is not Layout.VECTOR:
            names += [f"row {i}, column {j}" for i, j in storage_positions(o.shape, o.layout)]
        else:
            names += [""] * o.size
    return labels, names


def _float_outputs(lib, fn: SymbolicFunction, points: dict[str, np.ndarray], n: int
                   ) -> np.ndarray:  # fmt: skip
    """The float C function at every point, as float64, entries of all outputs side by side.

    The ctypes function is called directly on rows of contiguous float arrays: the parameters
    are fixed over the box, so the prepared struct is filled once (``CFunction`` would prepare
    it at every call, and convert every argument again)."""
    import ctypes

    from modelgen.codegen.compile import PREPARE_FROM

    ins = []
    for a in fn.inputs:
        values = np.ascontiguousarray(points[a.name], dtype=np.float32)
        if a.name == PREPARE_FROM and lib.prepare is not None:
            _, struct = lib.prepare(np.ascontiguousarray(values[0]))
            values = struct[np.newaxis, :]  # the same row for every point
        ins.append(values)
    outs = [np.zeros((n, o.size), dtype=np.float32) for o in fn.outputs]
    ptr = ctypes.POINTER(ctypes.c_float)
    c_function = lib[fn.name].c_function
    for k in range(n):
        rows = [x[k if len(x) > 1 else 0] for x in ins] + [o[k] for o in outs]
        c_function(*(r.ctypes.data_as(ptr) for r in rows))
    return np.concatenate(outs, axis=1).astype(np.float64)


def _double_outputs(mod, fn: SymbolicFunction, points: dict[str, np.ndarray], n: int
                    ) -> np.ndarray:  # fmt: skip
    """The double code (the numpy module, float64) at every point, as one batch."""
    with np.errstate(all="ignore"):
        got = getattr(mod, fn.name)(*(points[a.name] for a in fn.inputs))
    outs = got if isinstance(got, tuple) else (got,)
    return np.concatenate([np.asarray(o, dtype=np.float64).reshape(n, -1) for o in outs], axis=1)


def _round(v: float) -> float:
    return float(f"{v:.3g}")


def entry_statistics(flt: np.ndarray, ref: np.ndarray) -> dict[str, list]:
    """Per entry (columns of ``(points, entries)`` arrays): magnitude, max error, ulps, relative
    error, bits lost and non-finite count, over the points where the double code is finite."""
    valid = np.isfinite(ref)
    bad = valid & ~np.isfinite(flt)
    both = valid & ~bad
    err = np.where(both, np.abs(np.where(both, flt, 0.0) - np.where(both, ref, 0.0)), 0.0)
    max_err = err.max(axis=0, initial=0.0)
    mag = np.where(valid, np.abs(np.where(valid, ref, 0.0)), 0.0).max(axis=0, initial=0.0)
    # the spacing of floats at the magnitude (the smallest subnormal at 0): one ulp there
    ulp = np.spacing(np.minimum(mag, _FLT_MAX).astype(np.float32)).astype(np.float64)
    ulps = max_err / ulp
    non_finite = bad.sum(axis=0)
    bits = np.where(non_finite > 0, SIGNIFICAND_BITS,
                    np.minimum(np.log2(np.maximum(ulps, 1.0)), SIGNIFICAND_BITS))  # fmt: skip
    return {
        "magnitude": [_round(v) for v in mag],
        "max_error": [_round(v) for v in max_err],
        "ulps": [_round(v) for v in ulps],
        "relative": [
            _round(e / m) if m > 0 else (0.0 if e == 0 else None)
            for e, m in zip(max_err, mag, strict=True)
        ],  # fmt: skip
        "bits_lost": [round(float(b), 1) for b in bits],
        "non_finite": [int(c) for c in non_finite],
    }


def _function_report(lib, mod, fn: SymbolicFunction, points: dict[str, np.ndarray], n: int
                     ) -> dict:  # fmt: skip
    flt = _float_outputs(lib, fn, points, n)
    ref = _double_outputs(mod, fn, points, n)
    labels, names = _entry_labels(fn)
    stats = entry_statistics(flt, ref)
    # the most bits lost, ties (all 24 lost) broken by the larger error in ulps
    order = [(b, n, u) for b, n, u in zip(stats["bits_lost"], stats["non_finite"], stats["ulps"],
                                            strict=True)]  # fmt: skip
    worst = max(range(len(order)), key=lambda k: order[k]) if labels else 0
    report = {"entries": labels, **({"element_names": names} if any(names) else {}), **stats,
              "skipped_points": int((~np.isfinite(ref)).any(axis=1).sum())}  # fmt: skip
    report["worst"] = (
        {"entry": labels[worst], "bits_lost": stats["bits_lost"][worst]} if labels else None
    )
    return report


def measure_module(module: str, files: Mapping[str, str], functions: Sequence[SymbolicFunction],
                   box: Box) -> dict:  # fmt: skip
    """The precision report of one float module: ``files`` are its rendered files (any paths;
    the ``.c``, ``.h`` and ``.py`` of ``module`` are used), ``functions`` the SymbolicFunctions
    its C and numpy functions were generated from (taking ``p``, not the prepared struct).
    Without a host compiler the report says it was not measured."""
    from modelgen.codegen.backends.numpy import load_numpy_module
    from modelgen.codegen.compile import compile_c_module

    compiler = _compiler()
    if compiler is None:
        return not_measured(f"no host C compiler ({HOST_COMPILER}) to run the float code")
    with tempfile.TemporaryDirectory(prefix="modelgen-accuracy-") as tmp:
        folder = Path(tmp)
        for rel, text in files.items():
            if Path(rel).name in (f"{module}.c", f"{module}.h", f"{module}.py"):
                (folder / Path(rel).name).write_text(text)
        lib = compile_c_module(folder, module, functions, folder / "build",
                               compiler=HOST_COMPILER, precision="float",
                               extra_flags=COMPILE_FLAGS,
                               extra_sources=_fastmath_sources(folder, module))  # fmt: skip
        if "p" in box.fixed and lib.prepare is not None:
            status, _ = lib.prepare(box.fixed["p"].astype(np.float32))
            if status:
                return not_measured("the float prepare returns 1 at the parameter values "
                                    "(a singular set in float)")  # fmt: skip
        name = f"modelgen_accuracy_{module}"
        try:
            mod = load_numpy_module(folder / f"{module}.py", name)
            names = list(dict.fromkeys(a.name for fn in functions for a in fn.inputs))
            points = box.sample(names)
            reports = {fn.name: _function_report(lib, mod, fn, points, SAMPLES)
                       for fn in functions}  # fmt: skip
        finally:
            sys.modules.pop(name, None)
    return _module_report(reports, box)


def _module_report(reports: dict[str, dict], box: Box) -> dict:
    """The module's report: how it was measured, every function's, the worst entry."""
    worst = None
    for fname, rep in reports.items():
        w = rep["worst"]
        if w is not None and (worst is None or w["bits_lost"] > worst["bits_lost"]):
            worst = {"function": fname, **w}
    return {
        "measured": True,
        "reference": "the double code: the module's numpy functions in float64 at the same "
        "float-rounded inputs",  # fmt: skip
        "compile_flags": list(COMPILE_FLAGS),
        "samples": SAMPLES,
        "seed": SEED,
        "box": box.as_dict(),
        "loss_threshold_bits": LOSS_BITS,
        "functions": reports,
        "worst": worst,
    }


def lossy_entries(report: dict, bits: float) -> list[dict]:
    """The entries of a module's report that lose more than ``bits`` bits, worst first: each
    ``{function, entry, name, bits_lost, max_error, magnitude}``."""
    found = []
    for fname, rep in (report.get("functions") or {}).items():
        names = rep.get("element_names") or [""] * len(rep["entries"])
        for k, label in enumerate(rep["entries"]):
            if rep["bits_lost"][k] > bits:
                found.append({"function": fname, "entry": label, "name": names[k],
                              "bits_lost": rep["bits_lost"][k], "max_error": rep["max_error"][k],
                              "magnitude": rep["magnitude"][k],
                              "non_finite": rep["non_finite"][k]})  # fmt: skip
    return sorted(found, key=lambda e: -e["bits_lost"])


def _digits(bits_lost: float) -> float:
    return max(0.0, (SIGNIFICAND_BITS - bits_lost) * math.log10(2))


def summary_line(module: str, report: dict) -> str:
    """One line on a module's report: entries, how many lose more than the threshold, the worst
    entry and the decimal digits it keeps."""
    if not report.get("measured"):
        return f"{module}: float accuracy not measured: {report.get('reason', '')}"
    total = sum(len(r["entries"]) for r in report["functions"].values())
    lossy = lossy_entries(report, report["loss_threshold_bits"])
    w = report["worst"]
    if w is None:
        return f"{module}: float accuracy: no computed entries"
    rep = report["functions"][w["function"]]
    k = rep["entries"].index(w["entry"])
    name = (rep.get("element_names") or [""] * (k + 1))[k]
    label = f"{w['function']} {w['entry']}" + (f" ({name})" if name else "")
    return (
        f"{module}: float accuracy over {report['samples']} samples: {len(lossy)} of "
        f"{total} entries lose more than {report['loss_threshold_bits']:g} bits; worst "
        f"{label}: {w['bits_lost']:g} bits lost, {_digits(w['bits_lost']):.1f} digits kept"
    )


def _label(e: dict) -> str:
    return f"{e['function']} {e['entry']}" + (f" ({e['name']})" if e["name"] else "")


def entry_line(module: str, e: dict) -> str:
    """The stderr line naming one lossy entry (an item of :func:`lossy_entries`)."""
    if e["non_finite"]:
        return (f"{module} {_label(e)} is not finite in float at {e['non_finite']} sample(s) "
                "where the double code is")  # fmt: skip
    return (f"{module} {_label(e)} loses {e['bits_lost']:g} of {SIGNIFICAND_BITS} bits in "
            f"float: max error {e['max_error']:.3g} against a magnitude of {e['magnitude']:.3g} "
            "over the box")  # fmt: skip


class PrecisionToleranceError(ModelgenError):
    """``--precision-tolerance``: an entry loses more bits than allowed (or a module could not
    be measured); ``accuracy`` holds the reports, so that the entries can be named."""

    def __init__(self, message: str, accuracy: dict[str, dict]) -> None:
        super().__init__(message)
        self.accuracy = accuracy


def check_tolerance(accuracy: Mapping[str, dict], bits: float) -> None:
    """Raise :class:`PrecisionToleranceError` when an entry of any report loses more than
    ``bits`` bits, or a module's report says it was not measured (nothing could be checked)."""
    lossy = [(m, e) for m, rep in accuracy.items() for e in lossy_entries(rep, bits)]
    unmeasured = [m for m, rep in accuracy.items() if not rep.get("measured")]
    where = f"--precision-tolerance {bits:g}"
    if unmeasured:
        reason = accuracy[unmeasured[0]].get("reason", "")
        raise PrecisionToleranceError(f"{where}: {unmeasured[0]} cannot be checked, its float "
                                      f"accuracy was not measured ({reason}); nothing was "
                                      "written", dict(accuracy))  # fmt: skip
    if lossy:
        module, worst = max(lossy, key=lambda me: me[1]["bits_lost"])
        raise PrecisionToleranceError(f"{where}: {len(lossy)} float output entr"
                                      f"{'y loses' if len(lossy) == 1 else 'ies lose'} more "
                                      f"than {bits:g} bits, the worst {module} {_label(worst)} "
                                      f"({worst['bits_lost']:g} bits); nothing was written",
                                      dict(accuracy))  # fmt: skip


def check_report(report: dict, module: str) -> None:
    """Refuse a report that is not strict JSON data (a NaN or infinity would be a bug here)."""
    import json

    try:
        json.dumps(report, allow_nan=False)
    except ValueError as err:
        raise ModelgenError(f"{module}: the accuracy report is not finite: {err}") from None
