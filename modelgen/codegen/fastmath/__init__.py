"""Certified float32 elementary functions: their specifications, the committed table, the C.

Each function is a piecewise minimax polynomial whose coefficients (float32) Sollya chose with
``fpminimax`` and whose real-number error on each piece Sollya bounded with ``supnorm``
(:mod:`modelgen.codegen.fastmath.derive` runs it; ``table.json`` holds the result, so a build
needs no Sollya). The pieces are indexed by integer operations on the argument's bits, so the
range reduction costs no float operation:

- ``binade`` (tanh, sin, cos): ``|x|`` in ``[2**lo_exp, cutoff)``, each binade cut into
  ``rows_per_binade`` equal pieces; on the piece starting at ``a`` the polynomial is in
  ``t = |x| - a`` (exact: ``a`` and ``|x|`` share a binade).
- ``mantissa`` (sqrt, reciprocal): the argument's mantissa ``m`` in ``binades`` binades from 1
  (``[1, 4)`` for sqrt, whose exponent is halved; ``[1, 2)`` for the reciprocal), the polynomial
  in ``m`` itself; the exponent is put back by integer addition.
- ``exp2`` (exp): ``y = x * log2(e)`` in float, split exactly in fixed point into
  ``k + f``, ``f`` in ``[0, 1)`` (Q25); the top bits of ``f`` pick the piece, the low
  ``low_bits`` bits ``v``, put under the exponent of 1.0, give the polynomial's exact variable
  ``w = 1 + v 2**-23``; ``2**k`` is integer addition.

A function's total error, rounding included, is bounded by ``a + b*|x|`` (``b`` is non-zero
only for exp, whose rounding of ``x * log2(e)`` grows with ``x``): the approximation error
Sollya certified, plus an a-priori bound of the float evaluation (Higham, *Accuracy and
Stability of Numerical Algorithms*, 2nd ed., eq. 5.3, for Horner's rule), plus the reduction's
own error. The exhaustive check (``templates/fastmath/check.c.jinja``) compares every float32
input of the domain with that bound.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

__all__ = ["FastFunction", "FUNCTIONS", "TABLE_PATH", "load_table", "spec"]

TABLE_PATH = Path(__file__).resolve().parent / "table.json"


@dataclass(frozen=True)
class FastFunction:
    """One approximated function: its piecewise layout, polynomial degree and error metric.

    ``sollya`` is the function in Sollya's syntax of ``x``; ``metric`` is ``relative`` or
    ``absolute`` (sin and cos, whose zeros make a relative error meaningless); ``domain`` the
    certified interval of the argument (outside it the C saturates as ``saturation`` says)."""

    name: str
    kind: str
    sollya: str
    metric: str
    degree: int
    domain: tuple[float, float]
    saturation: str
    lo_exp: int = 0
    cutoff: float = 0.0
    rows_per_binade: int = 1
    binades: int = 1
    low_bits: int = 0
    rows: int = 0

    def to_dict(self) -> dict:
        """The specification as the table stores it (its rows are derived from it)."""
        return asdict(self)


def _binade_rows(lo_exp: int, cutoff: float, per: int) -> int:
    """Pieces from ``2**lo_exp`` to the piece holding ``cutoff`` (exclusive end)."""
    import math

    top = math.floor(math.log2(cutoff))
    width = 2.0**top / per
    return (top - lo_exp) * per + math.ceil((cutoff - 2.0**top) / width)


def _functions() -> tuple[FastFunction, ...]:
    binade = dict(kind="binade", lo_exp=-12, rows_per_binade=16)
    return (
        FastFunction("tanh", sollya="tanh(x)", metric="relative", degree=2,
                     domain=(-9.0, 9.0), saturation="+-1 beyond |x| >= 9 (no flag: the "
                     "error of the saturation is inside the bound)", cutoff=9.0,
                     rows=_binade_rows(-12, 9.0, 64), **{**binade, "rows_per_binade": 64}),
        FastFunction("exp", kind="exp2", sollya="2^x", metric="relative", degree=2,
                     domain=(-87.0, 88.0), saturation="x log2(e) >= 127 (x >= 88.03): FLT_MAX "
                     "and MODELGEN_FM_OVERFLOW; x log2(e) < -126 (x < -87.34): 0 and "
                     "MODELGEN_FM_DOMAIN",
                     rows=64, low_bits=19),
        FastFunction("sin", sollya="sin(x)", metric="absolute", degree=4, domain=(-4.0, 4.0),
                     saturation="|x| >= 4: reduced by x - 2*pi*round(x/(2*pi)) in float, "
                     "uncertified, MODELGEN_FM_DOMAIN", cutoff=4.0,
                     rows=_binade_rows(-12, 4.0, 16), **binade),
        FastFunction("cos", sollya="cos(x)", metric="absolute", degree=4, domain=(-4.0, 4.0),
                     saturation="as sin", cutoff=4.0, rows=_binade_rows(-12, 4.0, 16),
                     **binade),
        FastFunction("sqrt", kind="mantissa", sollya="sqrt(x)", metric="relative", degree=1,
                     domain=(2.0**-126, 3.4028234663852886e38), saturation="x < 0, NaN: 0 "
                     "and MODELGEN_FM_DOMAIN; 0 and subnormals: 0; +inf: FLT_MAX and "
                     "MODELGEN_FM_DOMAIN", rows_per_binade=1024, binades=2, rows=2048),
        FastFunction("recip", kind="mantissa", sollya="1/x", metric="relative", degree=1,
                     domain=(2.0**-126, 2.0**126), saturation="|x| < 2**-126 (0 included): "
                     "+-FLT_MAX and MODELGEN_FM_DOMAIN; |x| > 2**126: +-0 and "
                     "MODELGEN_FM_DOMAIN", rows_per_binade=2048, binades=1, rows=2048),
    )  # fmt: skip


FUNCTIONS: tuple[FastFunction, ...] = _functions()


def spec(name: str) -> FastFunction:
    """The specification of the function ``name`` (``tanh``, ``exp``, ...)."""
    return next(f for f in FUNCTIONS if f.name == name)


@lru_cache(maxsize=1)
def load_table(path: Path = TABLE_PATH) -> dict:
    """The committed table: per function its specification, coefficient rows (float32 as C99
    hex literals), per-row certified approximation bounds and the total bound ``a + b*|x|``."""
    return json.loads(Path(path).read_text())
