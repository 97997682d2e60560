"""Fault policies and injected faults: what a controller does with a bad measurement.

**The policy** (:class:`FaultPolicy`, data on the Controller protocol: :meth:`Controller.
fault_policy <modelgen.controllers.base.Controller.fault_policy>`, the numbers from a scenario's
``[faults]`` table) is what every generated controller step, the firmware step and the loop
driver's sampled-data method do each sample (docs/security.md, "Faults"):

1. **validate** the sample: every signal entry finite; each *measured* entry (a signal of
   role plant state or plant output, named by its symbol) within its declared range
   ``[lo, hi]`` and, once a good reading exists, within its rate bound:
   ``|y - y_good| <= rate * dt * (missed + 1)``, with ``y_good`` the last good reading and
   ``missed`` the bad samples since. The allowance grows while a fault lasts, and the bound
   applies only while ``missed < hold_samples``: after that a finite reading within its range
   is taken again (a sensor that jumped for good, one released after being stuck, is
   believed rather than held against forever while the held output drives the vehicle away);
2. a sample that passes runs the law as without the policy; if it computes a non-finite output
   or new state (status 1), the state is not advanced and the sample counts as bad;
3. a **bad sample** returns the held output (the last good output, or the declared
   ``safe_output``; zeros before the first good sample) and leaves the internal states as they
   were: a NaN never reaches them (the fuzzy memberships, adaptive weights and observer states
   stay finite);
4. after more than ``hold_samples`` bad samples in a row the step returns :data:`FAULT_STATUS`
   (2) instead of 0, still with the held output; the first good sample ends the fault.

A stateless law (a PDC's ``*_control``) has no memory to hold an output in: its policy lives in
the loop around it (the loop driver's sampled-data method; a firmware must do the same).

**Injected faults** (:class:`FaultWindow`, the ``[faults] inject`` list): a window of samples
``start - dt/2 <= t_k < start + duration - dt/2`` in which a sensor reads NaN (``nan``), keeps
its last reading from before the window (``stuck``), reads ``factor`` times the truth
(``scale``), or an actuator delivers nothing (``drop``). The generated loops apply them
(templates); :func:`parse_faults` reads the table. A window's ``does_not_recover`` names the
cases in which the scenario documents that the loop does not recover from it (a finding,
checked as such: modelgen.verify.faults).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from modelgen.controllers.schema import (
    Integer,
    Names,
    Number,
    SchemaError,
    Text,
    Vector,
    validate_table,
)
from modelgen.errors import ModelgenError

__all__ = [
    "FAULT_STATUS",
    "FLAGS",
    "DEFAULT_HOLD_SAMPLES",
    "FAULT_KINDS",
    "SENSOR_FAULTS",
    "EntryLimits",
    "SignalLimits",
    "FaultPolicy",
    "FaultWindow",
    "FaultsTable",
    "parse_faults",
    "policy_for",
]

#: The status a step returns after more than ``hold_samples`` bad samples in a row.
FAULT_STATUS = 2
#: Why a sample was bad (bits of the fault memory's ``flags``): a non-finite input, a measured
#: entry outside its range, one beyond its rate bound, a non-finite computed value.
FLAGS = {"non_finite": 1, "range": 2, "rate": 4, "computed": 8}
#: ``hold_samples`` where a scenario declares none: 10 samples (0.2 s at thesis-6.6's 50 Hz).
DEFAULT_HOLD_SAMPLES = 10
#: The fault kinds a window injects, with their code in the generated loops.
FAULT_KINDS = {"nan": 1, "stuck": 2, "scale": 3, "drop": 4}
#: The kinds that act on a sensor (the rest act on an actuator).
SENSOR_FAULTS = ("nan", "stuck", "scale")


@dataclass(frozen=True)
class EntryLimits:
    """One measured entry: its name, range ``[lo, hi]`` and rate bound (infinite: none)."""

    name: str
    lo: float = -math.inf
    hi: float = math.inf
    rate: float = math.inf

    @property
    def has_range(self) -> bool:
        """Whether a range is declared (either end finite)."""
        return math.isfinite(self.lo) or math.isfinite(self.hi)

    @property
    def has_rate(self) -> bool:
        """Whether a rate bound is declared."""
        return math.isfinite(self.rate)


@dataclass(frozen=True)
class SignalLimits:
    """A measured signal (its argument name) and the limits of each of its entries."""

    signal: str
    entries: tuple[EntryLimits, ...]


@dataclass(frozen=True)
class FaultPolicy:
    """A step's fault policy (module docstring): the measured signals' limits, how many bad
    samples are held before :data:`FAULT_STATUS`, and the output a bad sample returns (None:
    the last good output). ``source`` says where the numbers come from."""

    measured: tuple[SignalLimits, ...]
    hold_samples: int = DEFAULT_HOLD_SAMPLES
    safe_output: tuple[float, ...] | None = None
    source: str = "the default policy (no [faults] table)"

    @property
    def entries(self) -> tuple[EntryLimits, ...]:
        """Every measured entry, in signal and storage order."""
        return tuple(e for s in self.measured for e in s.entries)

    @property
    def n_measured(self) -> int:
        """How many measured entries the step validates (the fault memory's ``good``)."""
        return len(self.entries)

    def to_dict(self) -> dict[str, Any]:
        """The policy as JSON data (infinite bounds as None)."""

        def num(v: float) -> float | None:
            return v if math.isfinite(v) else None

        return {
            "hold_samples": self.hold_samples,
            "safe_output": None if self.safe_output is None else list(self.safe_output),
            "measured": {
                s.signal: [
                    {"name": e.name, "lo": num(e.lo), "hi": num(e.hi), "rate": num(e.rate)}
                    for e in s.entries
                ]
                for s in self.measured
            },  # fmt: skip
            "source": self.source,
        }

    def content_hash(self) -> str:
        """SHA-256 of what the generated code depends on (all but ``source``)."""
        data = {k: v for k, v in self.to_dict().items() if k != "source"}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class FaultWindow:
    """One injected fault: its name, kind (:data:`FAULT_KINDS`), the sensor (a measured state)
    or actuator (an input or actuator name) it hits, its window (s) and a ``scale`` factor."""

    name: str
    kind: str
    signal: str
    start: float
    duration: float
    factor: float = 1.0
    #: the cases in which the scenario documents that the loop does not recover from this
    #: fault (a finding: the recovery check then passes when it does not recover)
    does_not_recover: tuple[str, ...] = ()

    @property
    def end(self) -> float:
        """When the fault clears (s)."""
        return self.start + self.duration

    @property
    def on_sensor(self) -> bool:
        """Whether it acts on a sensor (else on an actuator)."""
        return self.kind in SENSOR_FAULTS

    def samples(self, dt: float, n: int) -> tuple[int, int]:
        """The first sample in the window and the first after it, over ``n`` samples of
        ``dt`` (the generated loops' rule of the module docstring)."""
        first = max(0, math.ceil(self.start / dt - 0.5 - 1e-9))
        stop = max(first, math.ceil(self.end / dt - 0.5 - 1e-9))
        return min(first, n), min(stop, n)


@dataclass(frozen=True)
class FaultsTable:
    """A scenario's ``[faults]`` table: the policy's numbers (``ranges`` and ``rates`` by
    measured entry name), the injected faults, the cases they run on (None: every case) and
    the recovery rule (the tracked positions back within ``recovery_band`` of the fault-free
    run ``recovery_s`` after the fault clears, and staying there)."""

    hold_samples: int = DEFAULT_HOLD_SAMPLES
    safe_output: tuple[float, ...] | None = None
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    rates: Mapping[str, float] = field(default_factory=dict)
    inject: tuple[FaultWindow, ...] = ()
    cases: tuple[str, ...] | None = None
    recovery_band: float = 0.05
    recovery_s: float = 10.0

    def window(self, name: str) -> FaultWindow:
        """The injected fault called ``name``."""
        for w in self.inject:
            if w.name == name:
                return w
        raise ModelgenError(f"no injected fault {name!r}")


_TABLE = {
    "hold_samples": Integer(default=DEFAULT_HOLD_SAMPLES, minimum=0),
    "safe_output": Vector(),
    "cases": Names(),
    "recovery_band": Number(default=0.05, positive=True),
    "recovery_s": Number(default=10.0, positive=True),
}
_WINDOW = {
    "name": Text(required=True, max_len=60),
    "kind": Text(required=True, max_len=10),
    "signal": Text(required=True, max_len=60),
    "start": Number(required=True, nonnegative=True),
    "duration": Number(required=True, positive=True),
    "factor": Number(),
    "does_not_recover": Names(),
}


def _ranges(value: Any, where: str) -> dict[str, tuple[float, float]]:
    if not isinstance(value, dict):
        raise SchemaError(where, "expected a table of measured entry = [lo, hi]")
    out = {}
    for name, pair in value.items():
        lo, hi = Vector(length=2).parse(pair, f"{where} {name}")
        if not lo < hi:
            raise SchemaError(f"{where} {name}", f"expected lo < hi, got [{lo!r}, {hi!r}]")
        out[str(name)] = (lo, hi)
    return out


def _rates(value: Any, where: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise SchemaError(where, "expected a table of measured entry = rate bound")
    return {str(k): Number(positive=True).parse(v, f"{where} {k}") for k, v in value.items()}


def _windows(value: Any, where: str) -> tuple[FaultWindow, ...]:
    if not isinstance(value, list):
        raise SchemaError(where, "expected a list of tables")
    out: list[FaultWindow] = []
    for k, part in enumerate(value):
        at = f"{where}[{k + 1}]"
        w = validate_table(part, _WINDOW, at)
        if w["kind"] not in FAULT_KINDS:
            raise SchemaError(f"{at} kind", f"unknown fault kind {w['kind']!r} (known: "
                              f"{', '.join(FAULT_KINDS)})")  # fmt: skip
        if (w["factor"] is None) != (w["kind"] != "scale"):
            raise SchemaError(f"{at} factor", 'give factor for kind "scale" (and only there)')
        if any(o.name == w["name"] for o in out):
            raise SchemaError(f"{at} name", "two injected faults have this name")
        out.append(FaultWindow(w["name"], w["kind"], w["signal"], w["start"], w["duration"],
                               1.0 if w["factor"] is None else w["factor"],
                               tuple(w["does_not_recover"] or ())))  # fmt: skip
    return tuple(out)


def parse_faults(table: Any) -> FaultsTable:
    """A ``[faults]`` table read strictly (a SchemaError names the key)."""
    if not isinstance(table, dict):
        raise SchemaError("[faults]", "expected a table")
    rest = {k: v for k, v in table.items() if k not in ("range", "rate", "inject")}
    t = validate_table(rest, _TABLE, "[faults]", ignore=("range", "rate", "inject"))
    return FaultsTable(
        t["hold_samples"],
        None if t["safe_output"] is None else tuple(t["safe_output"]),
        _ranges(table.get("range", {}), "[faults] range"),
        _rates(table.get("rate", {}), "[faults] rate"),
        _windows(table.get("inject", []), "[faults] inject"),
        None if t["cases"] is None else tuple(t["cases"]),
        t["recovery_band"],
        t["recovery_s"],
    )


def policy_for(
    measured: Sequence[tuple[str, Sequence[str]]],
    n_output: int,
    table: FaultsTable | None,
    who: str,
    source: str = "",
) -> FaultPolicy:
    """The policy of a step whose measured signals are ``measured`` (argument name, entry
    names) and whose output has ``n_output`` entries, with ``table``'s numbers (None: the
    default policy). A range or rate naming no measured entry, or a safe output of the wrong
    length, is a ModelgenError naming ``who``."""
    if table is None:
        signals = tuple(SignalLimits(s, tuple(EntryLimits(n) for n in names))
                        for s, names in measured)  # fmt: skip
        return FaultPolicy(signals)
    known = [n for _, names in measured for n in names]
    for what, names in (("range", table.ranges), ("rate", table.rates)):
        bad = sorted(set(names) - set(known))
        if bad:
            raise ModelgenError(
                f"{who}: [faults] {what} names {bad[0]!r}, which it does not "
                f"measure (it measures {', '.join(known) or 'nothing'})"
            )
    if table.safe_output is not None and len(table.safe_output) != n_output:
        raise ModelgenError(f"{who}: [faults] safe_output has {len(table.safe_output)} "
                            f"entries, its output {n_output}")  # fmt: skip
    signals = []
    for s, names in measured:
        entries = []
        for n in names:
            lo, hi = table.ranges.get(n, (-math.inf, math.inf))
            entries.append(EntryLimits(n, lo, hi, table.rates.get(n, math.inf)))
        signals.append(SignalLimits(s, tuple(entries)))
    return FaultPolicy(tuple(signals), table.hold_samples, table.safe_output,
                       source or "the scenario's [faults] table")  # fmt: skip
