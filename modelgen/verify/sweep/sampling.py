"""What a campaign varies (``--vary``, ``--vary-x0``) and the seeded draw of each sample.

A variation is ``NAME=SPREAD`` (a plant parameter, an initial state, or a disturbance knob of
:data:`DISTURBANCE_KNOBS`) with SPREAD one of

- ``+-20%``: uniform in [nominal (1 - 0.2), nominal (1 + 0.2)] (relative; a nominal of 0 gives
  no spread, which is refused as a variation that varies nothing);
- ``+-0.5``: uniform in [nominal - 0.5, nominal + 0.5] (absolute);
- ``uniform(a,b)``: uniform in [a, b];
- ``normal(mu,sigma)``: Gaussian.

Determinism rule: sample ``i`` of seed ``S`` draws its values from
``numpy.random.default_rng(SeedSequence(S, spawn_key=(i,)))``, one value per variation in the
order the options were given (parameters first, then initial states, then the disturbance). A
sample's values depend on (S, i, the variations) only, never on the chunking or the worker that
runs it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from modelgen.errors import ModelgenError

__all__ = [
    "Variation",
    "parse_variation",
    "current_variations",
    "draw",
    "unphysical_reason",
    "DISTRIBUTIONS",
    "DISTURBANCE_KNOBS",
]

#: What ``--vary-disturbance`` varies, with its nominal value: ``amplitude`` scales every entry
#: of the scenario's disturbance d(t), ``phase`` shifts it in time (seconds: d(t + phase); the
#: disturbance is any expression in t, so a shift is the one phase every expression has).
DISTURBANCE_KNOBS = {"amplitude": 1.0, "phase": 0.0}

#: The spreads a variation may have (see the module docstring).
DISTRIBUTIONS = ("relative", "absolute", "uniform", "normal")

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_FORMS = (
    ("relative", re.compile(rf"^\+-({_NUMBER})%$")),
    ("absolute", re.compile(rf"^\+-({_NUMBER})$")),
    ("uniform", re.compile(rf"^uniform\(\s*({_NUMBER})\s*,\s*({_NUMBER})\s*\)$")),
    ("normal", re.compile(rf"^normal\(\s*({_NUMBER})\s*,\s*({_NUMBER})\s*\)$")),
)


@dataclass(frozen=True)
class Variation:
    """One varied quantity: ``target`` ("param", "x0" or "d", the disturbance's
    :data:`DISTURBANCE_KNOBS`), its name, nominal value and spread."""

    target: str
    name: str
    nominal: float
    distribution: str
    a: float
    b: float = 0.0

    @property
    def column(self) -> str:
        """The per-sample table's column: ``param:NAME``, ``x0:NAME`` or ``d:KNOB``."""
        return f"{self.target}:{self.name}"

    def sample(self, rng: np.random.Generator) -> float:
        """One draw from ``rng``."""
        if self.distribution == "relative":
            return float(self.nominal * (1.0 + rng.uniform(-self.a, self.a)))
        if self.distribution == "absolute":
            return float(self.nominal + rng.uniform(-self.a, self.a))
        if self.distribution == "uniform":
            return float(rng.uniform(self.a, self.b))
        return float(rng.normal(self.a, self.b))

    def describe(self) -> str:
        """The spread as the user wrote it (for the summary)."""
        return {
            "relative": f"+-{100 * self.a:g}% of {self.nominal:g}",
            "absolute": f"{self.nominal:g} +- {self.a:g}",
            "uniform": f"uniform({self.a:g}, {self.b:g})",
            "normal": f"normal({self.a:g}, {self.b:g})",
        }[self.distribution]


def parse_variation(text: str, target: str, nominal: dict[str, float], what: str) -> Variation:
    """``NAME=SPREAD`` against the known names (``nominal``: name -> nominal value);
    ``what`` names them in errors ("parameter of model m", "state of model m")."""
    option = {"param": "--vary", "x0": "--vary-x0", "d": "--vary-disturbance"}[target]
    name, sep, spread = text.partition("=")
    name, spread = name.strip(), spread.replace(" ", "")
    if not sep or not name or not spread:
        raise ModelgenError(
            f"{option} {text!r}: expected NAME=SPREAD (e.g. {option} "
            "NAME=+-20%, NAME=+-0.5, NAME=uniform(a,b), NAME=normal(mu,sigma))"
        )
    if name not in nominal:
        known = ", ".join(sorted(nominal)) or "none"
        raise ModelgenError(f"{option} {text!r}: unknown {what} {name!r} (known: {known})")
    for dist, pattern in _FORMS:
        m = pattern.match(spread)
        if m is None:
            continue
        vals = [float(g) for g in m.groups()]
        if not all(math.isfinite(v) for v in vals):
            raise ModelgenError(f"{option} {text!r}: the spread must be finite")
        a = vals[0] / 100.0 if dist == "relative" else vals[0]
        b = vals[1] if len(vals) > 1 else 0.0
        if dist in ("relative", "absolute") and a <= 0:
            raise ModelgenError(f"{option} {text!r}: the spread must be > 0")
        if dist == "relative" and nominal[name] == 0.0:
            raise ModelgenError(
                f"{option} {text!r}: a relative spread of a nominal 0 varies "
                "nothing (give an absolute one, +-VALUE)"
            )
        if dist == "uniform" and not a < b:
            raise ModelgenError(f"{option} {text!r}: uniform(a,b) needs a < b")
        if dist == "normal" and b <= 0:
            raise ModelgenError(f"{option} {text!r}: normal(mu,sigma) needs sigma > 0")
        return Variation(target, name, float(nominal[name]), dist, a, b)
    raise ModelgenError(
        f"{option} {text!r}: unknown spread {spread!r} (give +-P%, +-VALUE, "
        "uniform(a,b) or normal(mu,sigma))"
    )


#: ``--vary-current`` quantity -> (the plant parameter it varies, its factor to SI): the speed
#: in m/s, the direction in degrees (toward which the water flows), as ``--current`` takes them.
CURRENT_QUANTITIES = {"speed": ("V_c", 1.0), "direction": ("beta_c", math.pi / 180.0)}


def current_variations(items: tuple[str, ...]) -> tuple[str, ...]:
    """``--vary-current speed=SPREAD`` / ``direction=SPREAD`` (degrees) as ``--vary`` texts on
    V_c and beta_c: a relative spread stays, the numbers of the others are scaled to SI."""
    out = []
    for text in items:
        name, sep, spread = text.partition("=")
        name, spread = name.strip(), spread.replace(" ", "")
        if name not in CURRENT_QUANTITIES or not sep or not spread:
            raise ModelgenError(f"--vary-current {text!r}: expected speed=SPREAD (m/s) or "
                                "direction=SPREAD (degrees)")  # fmt: skip
        parameter, factor = CURRENT_QUANTITIES[name]
        for dist, pattern in _FORMS:
            m = pattern.match(spread)
            if m is None or dist == "relative" or factor == 1.0:
                continue
            scaled = [repr(float(g) * factor) for g in m.groups()]
            spread = f"+-{scaled[0]}" if dist == "absolute" else f"{dist}({','.join(scaled)})"
            break
        out.append(f"{parameter}={spread}")
    return tuple(out)


def draw(variations: tuple[Variation, ...], seed: int, index: int) -> tuple[float, ...]:
    """The varied values of sample ``index`` (see the determinism rule of the module)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))
    return tuple(v.sample(rng) for v in variations)


def unphysical_reason(values: dict[str, float], nominal_violations: set[str]) -> str | None:
    """The model layer's physical checks a sampled parameter set fails that the nominal set
    passes (the same rule as a scenario's parameter override), as one reason (``unphysical
    QUANTITY``, the quantities sorted), or None."""
    from modelgen.model.params import physical_violations

    new = sorted(k for k in physical_violations(values) if k not in nominal_violations)
    return "unphysical " + ", ".join(new) if new else None
