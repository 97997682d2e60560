"""The ``--faults SPEC`` of ``modelgen pil``: link, sensor and MCU faults (docs/pil.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from modelgen.errors import ModelgenError

__all__ = ["LinkFaults", "parse_faults"]

_RATES = ("drop", "corrupt")
_SENSOR = ("stuck", "dead")


@dataclass(frozen=True)
class LinkFaults:
    """The faults of one run: per-byte drop and corruption rates (both directions), sensor
    faults (kind, sensor, from time s), the host late by ``late_s`` from ``late_from_s``, a
    brown-out reset at ``brownout_s`` (None: none of it). ``spec`` is the text it came from."""

    spec: str = ""
    drop: float = 0.0
    corrupt: float = 0.0
    sensors: tuple[tuple[str, str, float], ...] = field(default_factory=tuple)
    late_s: float = 0.0
    late_from_s: float | None = None
    brownout_s: float | None = None

    def as_dict(self) -> dict:
        """The faults as the JSON report gives them."""
        return {"spec": self.spec, "drop": self.drop, "corrupt": self.corrupt,
                "sensors": [{"kind": k, "sensor": s, "from_s": t} for k, s, t in self.sensors],
                "late_s": self.late_s, "late_from_s": self.late_from_s,
                "brownout_s": self.brownout_s}  # fmt: skip


def _number(text: str, item: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0.0:
        raise ModelgenError(f"--faults: {item!r}: {what} must be a number >= 0, got {text!r}")
    return value


def parse_faults(spec: str | None) -> LinkFaults:
    """``drop=RATE,corrupt=RATE,stuck=SENSOR@T,dead=SENSOR@T,late=DELAY_S@T,brownout=T`` (any
    subset, each at most once); a spec that does not parse is a one-line ModelgenError."""
    if not spec:
        return LinkFaults()
    out: dict = {"spec": spec, "sensors": []}
    seen = set()
    for item in spec.split(","):
        key, eq, value = item.strip().partition("=")
        if not eq or not value:
            raise ModelgenError(f"--faults: {item!r} is not KEY=VALUE")
        if key in seen and key not in _SENSOR:
            raise ModelgenError(f"--faults: {key!r} is given twice")
        seen.add(key)
        if key in _RATES:
            rate = _number(value, item, "the rate")
            if rate > 1.0:
                raise ModelgenError(f"--faults: {item!r}: the rate must be at most 1")
            out[key] = rate
        elif key in _SENSOR or key == "late":
            what, at, when = value.partition("@")
            if not at or not what:
                raise ModelgenError(f"--faults: {item!r} needs {key}=VALUE@T")
            t = _number(when, item, "the time T")
            if key == "late":
                out["late_s"], out["late_from_s"] = _number(what, item, "the delay"), t
            else:
                out["sensors"].append((key, what, t))
        elif key == "brownout":
            out["brownout_s"] = _number(value, item, "the time")
        else:
            raise ModelgenError(f"--faults: unknown fault {key!r} (drop, corrupt, stuck, dead, "
                                "late, brownout)")  # fmt: skip
    out["sensors"] = tuple(out["sensors"])
    return LinkFaults(**out)
