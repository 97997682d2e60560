"""Firmware pieces of the chapter 6 vehicle: the discrete STA and the PD with dead-zone
compensation, as float C for the ATmega2560 (``generated/firmware/<module>/``).

The module (:data:`FIRMWARE_MODULE`) has

* ``*_sta_init`` / ``*_sta_step``: one STA channel (eq. 6.3) integrated over a sample with the
  measurement held, RK4 in ``substeps`` equal sub-steps; ``*_sta_substeps`` is the documented
  rule n = ceil(dt max(sqrt(k2 b / 2), k1 sqrt(b) C)) of
  :mod:`modelgen.controllers.sta_discrete`; the right-hand side is printed from the symbolic
  definition (:func:`modelgen.controllers.sta.sta_rhs`);
* ``*_pulse``: a force (or pulse offset) -> the integer ESC pulse: dead-zone compensation,
  saturation, rounding half up (:class:`modelgen.model.thrusters.DeadZoneCompensation`);
* ``*_init`` / ``*_step``: the sample step of the whole law (two STA channels, the PD of eqs.
  6.4-6.5 with K_d (E33), the pulses [port, starboard, vertical]):
  :class:`modelgen.controllers.pd_deadzone.SampledLaw` is its numpy reference.

The real type is float whatever the build's precision (the ATmega2560's avr-gcc double is
32-bit anyway). All numbers are run-time parameters (``*_params_t``): the code holds none.
"""

from __future__ import annotations

import hashlib

import sympy as sp

from modelgen.codegen.printers import CPrinter
from modelgen.codegen.templating import Code, render
from modelgen.controllers.sta import sta_rhs
from modelgen.controllers.sta_discrete import SLOPE_CONSTANT
from modelgen.model.thrusters import STOP_US

__all__ = ["FIRMWARE_DIR", "FIRMWARE_MODULE", "TEMPLATES", "render_firmware", "firmware_hash"]

#: Subfolder of the build output holding the firmware modules.
FIRMWARE_DIR = "firmware"
#: The chapter 6 firmware module.
FIRMWARE_MODULE = "thesis_6_6_pd"
TEMPLATES = ("c/firmware.h.jinja", "c/firmware.c.jinja", "c/firmware_main.c.jinja")
ORIGIN = ("the chapter 6 firmware pieces (modelgen.codegen.firmware: eq. 6.3 STA, eqs. 6.4-6.5 "
          "PD with dead-zone compensation)")  # fmt: skip


def _sta_rhs_c() -> tuple[Code, Code]:
    """The two right-hand sides of eq. 6.3 as float C over y, g1, g2 and p->k1, p->k2, p->b."""
    y, g1, g2, k1, k2, b = sp.symbols("y g1 g2 k1 k2 b", real=True)
    names = {y: "y", g1: "g1", g2: "g2", k1: "p->k1", k2: "p->k2", b: "p->b"}
    printer = CPrinter(names, precision="float", context="STA right-hand side")
    return tuple(Code(printer.doprint(e)) for e in sta_rhs(y, g1, g2, k1, k2, b))


def _f(v: float) -> Code:
    text = repr(float(v))
    return Code(text + ("f" if "." in text or "e" in text else ".0f"))


def _example() -> dict:
    """main.c's numbers: thesis-6.6's 2-D case (section 6.6.2, the force reading) on the T100
    curve, the STA's b from the default instruments (modelgen.model.instruments)."""
    from modelgen.controllers.pd_deadzone import sta_gains
    from modelgen.controllers.scenario import load_scenario
    from modelgen.controllers.sta import sigmoid_slope
    from modelgen.model.instruments import camera_x, pressure_depth
    from modelgen.model.thrusters import t100_curve

    sc = load_scenario("thesis-6.6")
    f, e = sc.case("pd_2d").fields, sc.section("experiment")
    k1, k2 = sta_gains(f["sta_c"])
    curve = t100_curve()
    k_pos, k_neg = curve.slopes()
    lo, hi = curve.esc_range
    b = (sigmoid_slope(camera_x().resolution), sigmoid_slope(pressure_depth().resolution))
    return {
        "source": "thesis-6.6 case pd_2d (section 6.6.2) on the T100 curve",
        "dt": _f(1.0 / e["loop_hz"]), "k1": _f(k1), "k2": _f(k2), "b": [_f(v) for v in b],
        "k_pos": _f(k_pos), "k_neg": _f(k_neg), "lo": int(lo), "hi": int(hi),
        "c": [_f(f[k]) for k in ("c1_x", "c2_x", "c1_z", "c2_z")],
        "kp": [_f(f["kp_x"]), _f(f["kp_z"])], "kd": [_f(f["kd_x"]), _f(f["kd_z"])],
    }  # fmt: skip


def _context(input_hash: str) -> dict:
    d1, d2 = _sta_rhs_c()
    return {
        "module": FIRMWARE_MODULE, "guard": FIRMWARE_MODULE.upper() + "_H",
        "real": f"{FIRMWARE_MODULE}_real",
        "banner": {"origin": ORIGIN, "input_hash": input_hash},
        "rhs": {"d1": d1, "d2": d2}, "slope": Code(f"{SLOPE_CONSTANT!r}f"),
        "stop": int(STOP_US), "example": _example(),
    }  # fmt: skip


def firmware_hash() -> str:
    """The input hash of the firmware module: its printed right-hand side and constants."""
    d1, d2 = _sta_rhs_c()
    return hashlib.sha256(f"{d1}|{d2}|{SLOPE_CONSTANT!r}|{STOP_US!r}".encode()).hexdigest()[:16]


def render_firmware(templates=None) -> dict[str, str]:
    """``{path under the build output: text}`` of the firmware module (header, source,
    example ``main.c``)."""
    ctx = _context(firmware_hash())
    names = (f"{FIRMWARE_MODULE}.h", f"{FIRMWARE_MODULE}.c", "main.c")
    return {f"{FIRMWARE_DIR}/{FIRMWARE_MODULE}/{n}": render(t, {**ctx, "template": t}, templates)
            for n, t in zip(names, TEMPLATES, strict=True)}  # fmt: skip
