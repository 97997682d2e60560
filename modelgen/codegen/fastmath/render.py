"""``modelgen_fastmath.h/.c`` rendered from the committed table (no Sollya needed)."""

from __future__ import annotations

import math
import struct
from pathlib import Path

from modelgen.codegen.fastmath import FUNCTIONS, load_table
from modelgen.codegen.templating import Code, render

__all__ = [
    "FASTMATH_MODULE",
    "FASTMATH_FILES",
    "TEMPLATES",
    "render_fastmath",
    "c_float",
    "bound_text",
]

TEMPLATES = {"modelgen_fastmath.h": "fastmath/modelgen_fastmath.h.jinja",
             "modelgen_fastmath.c": "fastmath/modelgen_fastmath.c.jinja"}  # fmt: skip
FASTMATH_FILES = tuple(TEMPLATES)
#: The files' stem: a fast-math build's fragments compile it as one more module.
FASTMATH_MODULE = "modelgen_fastmath"


def c_float(value: float) -> Code:
    """A float32 value as an exact C99 hexadecimal float literal (``0x1.8p-1f``)."""
    v = struct.unpack("<f", struct.pack("<f", value))[0]
    if v != value:
        raise ValueError(f"{value!r} is not a float32")
    text = v.hex()  # 0x1.8000000000000p-1
    mant, exp = text.split("p")
    mant = mant.rstrip("0").rstrip(".") if "." in mant else mant
    return Code(f"{mant}p{exp}f")


def bound_text(value: float) -> Code:
    """``value`` with four significant digits, rounded up (a bound printed is still a bound)."""
    text = f"{value:.3e}"
    if float(text) < value:
        mant, exp = text.split("e")
        text = f"{float(mant) + 0.001:.3f}e{exp}"
    return Code(text)


def _bits(value: float) -> int:
    return struct.unpack("<I", struct.pack("<f", value))[0]


def _hash(table: dict) -> str:
    """The first 16 hex digits of the SHA-256 of the table's canonical JSON (the input hash)."""
    import hashlib
    import json

    text = json.dumps(table, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _layout(f) -> dict:
    """The integer constants of a table's indexing (see the template's comments)."""
    if f.kind == "binade":
        shift = 23 - int(math.log2(f.rows_per_binade))
        lo = _bits(2.0**f.lo_exp)
        return {"name": f.name, "shift": shift, "first": lo >> shift, "degree": f.degree,
                "high_mask": Code(f"0x{(0xFFFFFFFF << shift) & 0xFFFFFFFF:08X}ul"),
                "lo_bits": Code(f"0x{lo:08X}ul"), "cut_bits": Code(f"0x{_bits(f.cutoff):08X}ul"),
                "lo_exp": f.lo_exp}  # fmt: skip
    if f.kind == "mantissa":
        # the index's mantissa bits are read from bits 8..23, a 16-bit value
        # and shifted straight into the row's byte offset (a row's size is a power of 2)
        shift = 23 - int(math.log2(f.rows_per_binade))
        row_bytes = 4 * (f.degree + 1)
        assert row_bytes & (row_bytes - 1) == 0, f.name
        return {"offset_shift": shift - 8 - int(math.log2(row_bytes)), "row_bytes": row_bytes,
                "per": f.rows_per_binade, "degree": f.degree}  # fmt: skip
    return {"index_shift": f.low_bits - 16, "low_bits": f.low_bits,
            "low_mask": Code(f"0x{(1 << f.low_bits) - 1:X}"), "degree": f.degree}  # fmt: skip


def _comment(e: dict) -> list[str]:
    """The function's comment in the header: domain, bound, saturation, cycles; wrapped."""
    import textwrap

    text = [f"{e['name']}: {e['math']} on {e['domain_text']}; {e['rows']} pieces of degree "
            f"{e['degree']}.",
            f"Total {e['metric']} error, rounding included: <= {e['a']} + {e['b']}*|x| "
            f"(Sollya's approximation bound alone: {e['approx']}).",
            f"Outside the domain: {e['saturation']}."]  # fmt: skip
    if e["cycles"]:
        text.append(f"ATmega2560 (bench/avr.py on simavr, {e['compiler']}): at most "
                    f"{e['cycles']} cycles over the bench's arguments (at x = {e['cycles_at']});"
                    f" avr-libc's {e['libm']}: {e['avr_libc']}.")  # fmt: skip
    return [line for para in text for line in textwrap.wrap(para, 92)]


def _entry(f, entry: dict, cycles: dict) -> dict:
    lo, hi = f.domain
    return {
        "name": f.name, "NAME": f.name.upper(), "metric": f.metric,
        "math": "exp(x) = 2^(x log2(e))" if f.kind == "exp2" else f.sollya,
        "degree": f.degree, "rows": f.rows, "saturation": f.saturation,
        "domain_text": f"[{lo:.9g}, {hi:.9g}]" if f.kind != "mantissa"
        else f"|x| in [{lo:.9g}, {hi:.9g}]",
        "a": bound_text(entry["bound"]["a"]), "b": bound_text(entry["bound"]["b"]),
        "approx": bound_text(entry["bound"]["approx"]),
        "table": [[c_float(float.fromhex(c)) for c in r["c"]] for r in entry["rows"]],
        "cycles": cycles.get(f.name, {}).get("cycles"),
        "cycles_at": cycles.get(f.name, {}).get("x"),
        "avr_libc": cycles.get(f.name, {}).get("avr_libc"),
        "compiler": cycles.get(f.name, {}).get("compiler"),
        "libm": "1.0f / x" if f.name == "recip" else f"{f.name}f",
    }  # fmt: skip


def render_fastmath(templates: str | Path | None = None, table: dict | None = None
                    ) -> dict[str, str]:  # fmt: skip
    """``{file name: text}`` of the two files, from ``table`` (default: the committed one,
    :data:`~modelgen.codegen.fastmath.TABLE_PATH`)."""
    table = load_table() if table is None else table
    cycles = table.get("avr_cycles", {})
    functions = [_entry(f, table["functions"][f.name], cycles) for f in FUNCTIONS]
    for e in functions:
        e["comment"] = _comment(e)
    ctx = {
        "functions": functions,
        **{f.name: _layout(f) for f in FUNCTIONS},
        "binade": [_layout(f) for f in FUNCTIONS if f.kind == "binade"],
        "degrees": sorted({f.degree for f in FUNCTIONS}),
        "c": {"log2e": c_float(_f32(1.4426950408889634)), "two_pi": c_float(_f32(2 * math.pi)),
              "inv_2pi": c_float(_f32(1 / (2 * math.pi))),
              "wrap_bits": Code(f"0x{_bits(65536.0):08X}ul")},
        "table_path": "modelgen/codegen/fastmath/table.json",
        "input_hash": _hash(table),
    }  # fmt: skip
    return {name: render(t, {**ctx, "template": t}, templates) for name, t in TEMPLATES.items()}


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]
