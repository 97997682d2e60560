"""Derive ``table.json`` with Sollya: ``python -m modelgen.codegen.fastmath.derive [--check]``.

Per piece, ``fpminimax`` picks float32 coefficients minimising the (relative or absolute)
error and ``supnorm`` returns a certified enclosure of that error, of which the upper end is
kept. The evaluation's rounding is bounded here, a priori, in exact rational arithmetic
(:func:`horner_bound`, unit roundoff ``u = 2**-24``, the variable exact and at most ``T`` in
size); a relative metric divides it by Sollya's certified lower bound of ``|f|`` on the piece.
``--check`` re-derives and exits 1 if the committed table differs; ``--rows N`` re-derives
only every N-th piece of each function (and its last one).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

from modelgen.codegen.fastmath import FUNCTIONS, TABLE_PATH, FastFunction

__all__ = ["derive_rows", "derive_table", "dump_table", "piece", "main"]

U = Fraction(1, 2**24)
#: An upper bound of ln 2 (0.693147180559945309...).
LN2_UP = Fraction(6931471805599454, 10**16)
LOG2E = 1.4426950408889634  # log2(e); its float32 rounding is what the C multiplies by
#: Covers the second-order terms of exp's reduction error (2**d - 1 <= ln2 * d * (1 + 1e-5)
#: for the d <= 1e-5 of the domain).
SECOND_ORDER = Fraction(100001, 100000)


def horner_bound(coeffs: list[Fraction], t_max: Fraction) -> Fraction:
    """The largest absolute rounding error of Horner's rule on ``coeffs`` (lowest degree
    first) in float32 at an exact ``|t| <= t_max``, step by step: with ``q`` the exact partial
    sum, ``Q`` its bound and ``E`` the error so far, a step ``fl(c + fl(t * q'))`` adds at most
    ``t E' + u t (Q' + E') + u (|c| + t (Q' + E') (1 + u))``. It is Higham's eq. 5.3 argument
    kept per step, which keeps the small high-order terms small."""
    q, e = abs(coeffs[-1]), Fraction(0)
    for c in reversed(coeffs[:-1]):
        prod = t_max * (q + e)
        e = t_max * e + U * prod + U * (abs(c) + prod * (1 + U))
        q = abs(c) + t_max * q
    return e


def piece(fn: FastFunction, j: int) -> tuple[str, str, str, Fraction]:
    """Row ``j`` of ``fn``: its interval in Sollya syntax, the function of the polynomial's
    variable ``x`` on it, the interval's start (Sollya syntax) and the largest |variable|."""
    if fn.kind == "binade":
        e = fn.lo_exp + j // fn.rows_per_binade
        i = j % fn.rows_per_binade
        start = f"({fn.rows_per_binade + i}*2^({e}-{int(math.log2(fn.rows_per_binade))}))"
        width = Fraction(2) ** e / fn.rows_per_binade
        expr = fn.sollya.replace("x", f"(x+{start})")
        return f"[0;{_sollya(width)}]", expr, start, width
    if fn.kind == "mantissa":
        b, i = divmod(j, fn.rows_per_binade)
        lo = Fraction(2) ** b * (1 + Fraction(i, fn.rows_per_binade))
        hi = lo + Fraction(2) ** b / fn.rows_per_binade
        return f"[{_sollya(lo)};{_sollya(hi)}]", fn.sollya, _sollya(lo), hi
    # w = 1 + v 2**-23 (the low bits v put under the exponent of 1.0), u = v 2**-25 = (w - 1)/4
    top = 1 + Fraction(2**fn.low_bits, 2**23)
    return f"[1;{_sollya(top)}]", f"2^({j}/{fn.rows}+(x-1)/4)", "1", top


def _sollya(q: Fraction) -> str:
    return f"({q.numerator}/{q.denominator})"


def _script(fn: FastFunction, rows: list[int]) -> str:
    monomials = ",".join(str(i) for i in range(fn.degree + 1))
    lines = ["prec=200!;", "display=hexadecimal!;", "verbosity=0!;"]
    for j in rows:
        interval, expr, _, _ = piece(fn, j)
        lines.append(
            f"I={interval}; f={expr}; p=fpminimax(f,[|{monomials}|],[|single...|],I,floating,"
            f"{fn.metric}); e=supnorm(p,f,I,{fn.metric},2^-20); m=inf(evaluate(abs(f),I));"
            f' print("row",{",".join(f"coeff(p,{i})" for i in range(fn.degree + 1))},sup(e),m);'
        )
    lines.append("quit;")
    return "\n".join(lines) + "\n"


def hex_fraction(text: str) -> Fraction:
    """A Sollya hexadecimal number (``-0x1.8p-3``, ``0x0p0``) as an exact fraction."""
    if text.strip() in ("0", "-0"):
        return Fraction(0)
    m = re.fullmatch(r"(-?)0x([0-9a-f]+)(?:\.([0-9a-f]*))?p([+-]?\d+)", text.strip())
    if m is None:
        raise ValueError(f"not a hexadecimal number: {text!r}")
    sign, whole, frac, exp = m.groups()
    frac = frac or ""
    value = Fraction(int(whole + frac, 16), 16 ** len(frac)) * Fraction(2) ** int(exp)
    return -value if sign else value


def derive_rows(fn: FastFunction, rows: list[int]) -> list[dict]:
    """Sollya's coefficients (C99 hex literals) and approximation bound of each row."""
    if shutil.which("sollya") is None:
        raise SystemExit("derive: needs Sollya (Debian package sollya)")
    proc = subprocess.run(["sollya", "--warnonstderr"], input=_script(fn, rows), text=True,
                          capture_output=True, check=False)  # fmt: skip
    out = [line.split()[1:] for line in proc.stdout.splitlines() if line.startswith("row")]
    if proc.returncode != 0 or len(out) != len(rows):
        raise SystemExit(f"derive: Sollya failed on {fn.name}: {proc.stderr[-2000:]}")
    result = []
    for j, fields in zip(rows, out, strict=True):
        coeffs = [_float32_hex(c) for c in fields[: fn.degree + 1]]
        approx, fmin = hex_fraction(fields[fn.degree + 1]), hex_fraction(fields[fn.degree + 2])
        result.append({"row": j, "c": coeffs, "approx": _up(approx),
                       "total": _up(_row_total(fn, j, coeffs, approx, fmin))})  # fmt: skip
    return result


def _float32_hex(text: str) -> str:
    value = hex_fraction(text)
    if float(value) != float(_f32(float(value))):
        raise SystemExit(f"derive: Sollya coefficient {text} is not a float32")
    return float(value).hex()


def _f32(v: float) -> float:
    import numpy as np

    return float(np.float32(v))


def _row_total(fn: FastFunction, j: int, coeffs: list[str], approx: Fraction,
               fmin: Fraction) -> Fraction:  # fmt: skip
    """Approximation plus evaluation rounding of row ``j``, in the function's metric."""
    horner = horner_bound([Fraction(float.fromhex(c)) for c in coeffs], piece(fn, j)[3])
    if fn.metric == "relative":
        return approx + horner / fmin
    return approx + horner


def _up(q: Fraction) -> float:
    """The smallest double at or above ``q``."""
    f = float(q)
    return f if Fraction(f) >= q else math.nextafter(f, math.inf)


def function_bound(fn: FastFunction, rows: list[dict]) -> dict:
    """``a + b*|x|``: the largest row total, and what the reduction and saturation add."""
    eta = max(Fraction(r["total"]) for r in rows)
    a, b = eta, Fraction(0)
    if fn.name == "tanh":
        # |x| < 2**-12 returns x (relative error <= x**2/3); |x| >= 9 returns +-1.
        a = max(a, Fraction(1, 3 * 2**24), Fraction(_tanh_tail(fn.cutoff)))
    elif fn.name == "sin":
        a = max(a, Fraction(1, 6 * 2**36))  # x - sin x <= |x|**3/6 below 2**-12
    elif fn.name == "cos":
        a = max(a, Fraction(1, 2**25))  # 1 - cos x <= x**2/2 below 2**-12
    elif fn.name == "exp":
        log2e = Fraction(_f32(LOG2E))
        delta = abs(log2e - Fraction(LOG2E)) + Fraction(1, 10**17) + U * log2e
        a = eta + LN2_UP * Fraction(1, 2**25) * SECOND_ORDER * (1 + eta)
        b = LN2_UP * delta * SECOND_ORDER * (1 + eta)
    return {"a": _up(a), "b": _up(b), "approx": max(r["approx"] for r in rows)}


def _tanh_tail(cutoff: float) -> float:
    """``1 - tanh(cutoff)``, rounded up (mpmath, 40 digits)."""
    import mpmath

    with mpmath.workdps(40):
        return _up(Fraction(str(1 - mpmath.tanh(cutoff))) * Fraction(1000001, 1000000))


def derive_table(stride: int = 1) -> dict:
    """Every function's rows (every ``stride``-th one and the last), bounds and spec."""
    out = {}
    for fn in FUNCTIONS:
        rows = sorted(set(range(0, fn.rows, stride)) | {fn.rows - 1})
        derived = derive_rows(fn, rows)
        out[fn.name] = {"spec": fn.to_dict(), "rows": derived,
                        "bound": function_bound(fn, derived)}  # fmt: skip
    return {"derived_by": "python -m modelgen.codegen.fastmath.derive", "functions": out}


def dump_table(table: dict) -> str:
    """The table as JSON with one row per line (a diff shows which pieces changed)."""
    out = ["{", f' "derived_by": {json.dumps(table["derived_by"])},']
    if "avr_cycles" in table:
        out.append(f' "avr_cycles": {json.dumps(table["avr_cycles"], sort_keys=True)},')
    out.append(' "functions": {')
    names = list(table["functions"])
    for n, name in enumerate(names):
        entry = table["functions"][name]
        rows = ",\n".join(f"    {json.dumps(r, sort_keys=True)}" for r in entry["rows"])
        out += [
            f"  {json.dumps(name)}: {{",
            f'   "bound": {json.dumps(entry["bound"], sort_keys=True)},',
            f'   "spec": {json.dumps(entry["spec"], sort_keys=True)},',
            f'   "rows": [\n{rows}\n   ]',
            "  }" + ("," if n + 1 < len(names) else ""),
        ]
    out += [" }", "}"]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the committed table")
    ap.add_argument("--rows", type=int, default=1, help="every N-th row only (with --check)")
    ap.add_argument("--out", type=Path, default=TABLE_PATH)
    args = ap.parse_args(argv)
    table = derive_table(args.rows)
    if not args.check:
        if args.out.is_file():  # the cycles bench/avr.py --record-fastmath measured
            old = json.loads(args.out.read_text())
            table.update({k: v for k, v in old.items() if k == "avr_cycles"})
        args.out.write_text(dump_table(table))
        return 0
    committed = json.loads(args.out.read_text())["functions"]
    bad = []
    for name, entry in table["functions"].items():
        old = {r["row"]: r for r in committed[name]["rows"]}
        bad += [f"{name} row {r['row']}" for r in entry["rows"] if old.get(r["row"]) != r]
        if args.rows == 1 and entry["bound"] != committed[name]["bound"]:
            bad.append(f"{name} bound")
    print("table up to date" if not bad else "table differs: " + ", ".join(bad[:10]))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
