"""A controller step's fault policy as generated code: the templates' data, the memory's layout.

The policy itself is the controllers layer's (:mod:`modelgen.controllers.faults`, docs/
security.md "Faults"); here it becomes what ``templates/c/source.c.jinja``,
``templates/c/header.h.jinja`` and ``templates/numpy/module.py.jinja`` print: the measured
entries with their bounds as literals of the real type (an infinite bound is no check at all:
no code), the hold count, the safe output. The numbers are compiled in (the policy is part of
the module, like its integrator): ``*_params_t`` keeps its members, so a caller that fills it
member by member is unchanged.

The policy's memory is ``*_fault_t``, the last member of ``*_state_t`` (set by ``*_init``):
:func:`fault_struct` gives its ctypes layout, for callers that own a ``*_state_t`` from Python.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

from modelgen.codegen.templating import Code
from modelgen.controllers.faults import FAULT_STATUS, FLAGS
from modelgen.errors import ModelgenError

__all__ = ["policy_context", "fault_struct", "state_struct", "real_literal"]

#: The largest finite float: a bound of a float build beyond it would not be one.
_FLT_MAX = 3.4028234663852886e38


def real_literal(value: float, suffix: str) -> Code:
    """A finite number as a C literal of the real type (``0.5f``, ``2.0``)."""
    text = repr(float(value))
    return Code(text + suffix if ("." in text or "e" in text) else f"{text}.0{suffix}")


def _bound(value: float, suffix: str, what: str) -> Code | None:
    """A policy bound as a literal, or None for an infinite one (no check)."""
    if not math.isfinite(value):
        return None
    if suffix == "f" and abs(value) > _FLT_MAX:
        raise ModelgenError(f"fault policy: {what} = {value!r} is beyond the range of float")
    return real_literal(value, suffix)


def policy_context(ctrl, policy, suffix: str) -> dict[str, Any]:
    """The template data of a controller's step policy: ``checks`` (one per measured entry:
    its signal, index, slot in the memory's ``good``, name and bounds), the signals checked to
    be finite, the hold count, the safe output (None: hold the last good one), the flag
    values and the fault status."""
    by_signal = {s.signal: s for s in policy.measured}
    checks: list[dict[str, Any]] = []
    for s in ctrl.signals:
        limits = by_signal.get(s.arg.name)
        for i, e in enumerate(limits.entries if limits is not None else ()):
            where = f"{s.arg.name}[{i}] ({e.name})"
            bounds = {"lo": (e.lo, "lower bound"), "hi": (e.hi, "upper bound"),
                      "rate": (e.rate, "rate bound")}  # fmt: skip
            check = {"signal": s.arg.name, "index": i, "good": len(checks), "name": e.name}
            for key, (v, what) in bounds.items():
                check[key] = _bound(v, suffix, f"the {what} of {where}")
                check[f"{key}_py"] = _bound(v, "", f"the {what} of {where}")  # numpy: float64
            checks.append(check)
    safe = policy.safe_output
    return {
        "checks": checks,
        "n_good": max(1, len(checks)),  # a C array has at least one entry
        "n_out": ctrl.output.size,
        "signals": [{"name": s.arg.name, "size": s.arg.size} for s in ctrl.signals],
        "measured": [s.signal for s in policy.measured],
        "hold": policy.hold_samples,
        "safe": None if safe is None else [_bound(v, suffix, "safe_output") for v in safe],
        "safe_py": None if safe is None else [_bound(v, "", "safe_output") for v in safe],
        "source": policy.source,
        "flags": dict(FLAGS),
        "status": FAULT_STATUS,
        "suffix": suffix,
    }


def fault_struct(real: type, n_good: int, n_out: int) -> type[ctypes.Structure]:
    """The ctypes layout of a module's ``*_fault_t`` (``real``: ``ctypes.c_double`` or
    ``c_float``; ``n_good`` the measured entries, at least 1; ``n_out`` the output's size)."""
    fields = [
        ("good", real * max(1, n_good)),
        ("held", real * n_out),
        ("missed", ctypes.c_ulong),
        ("flags", ctypes.c_uint),
        ("have", ctypes.c_int),
    ]
    return type("Fault", (ctypes.Structure,), {"_fields_": fields})


def state_struct(ctrl, real: type) -> type[ctypes.Structure]:
    """The ctypes layout of a controller module's ``*_state_t``: its state blocks in order,
    then the fault memory (its size depends on the structure only, not on the policy's
    numbers)."""
    fault = fault_struct(real, ctrl.fault_policy().n_measured, ctrl.output.size)
    fields = [(b.name, real * b.size) for b in ctrl.state_blocks] + [("fault", fault)]
    return type("State", (ctypes.Structure,), {"_fields_": fields})
