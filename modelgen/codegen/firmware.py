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

import ctypes
import hashlib
import json
from pathlib import Path

import numpy as np
import sympy as sp

from modelgen.codegen.backends.c import CPrinter
from modelgen.codegen.templating import Code, render
from modelgen.controllers.sta import sta_rhs
from modelgen.controllers.sta_discrete import SLOPE_CONSTANT
from modelgen.model.thrusters import STOP_US

__all__ = [
    "FIRMWARE_DIR",
    "FIRMWARE_MODULE",
    "TEMPLATES",
    "render_firmware",
    "firmware_hash",
    "FirmwareLib",
    "compile_firmware",
]

#: Subfolder of the build output holding the firmware modules.
FIRMWARE_DIR = "firmware"
#: The chapter 6 firmware module.
FIRMWARE_MODULE = "thesis_6_6_pd"
_F32 = ctypes.c_float
TEMPLATES = ("c/firmware.h.jinja", "c/firmware.c.jinja", "c/firmware_main.c.jinja")
ORIGIN = ("the chapter 6 firmware pieces (modelgen.codegen.firmware: eq. 6.3 STA, eqs. 6.4-6.5 "
          "PD with dead-zone compensation)")  # fmt: skip


class _FirmwarePrinter(CPrinter):
    """Float C whose libm calls are cast back to the real type: avr-libc defines ``tanhf``,
    ``sqrtf``, ... as their double names (double is 32-bit there), so an uncast call would
    promote the surrounding float arithmetic to double (-Wdouble-promotion); on the host the
    cast is a no-op."""

    def _call(self, name: str, args) -> str:
        return f"({FIRMWARE_MODULE}_real){super()._call(name, args)}"

    def _print_Pow(self, expr):  # noqa: N802 (sympy dispatch name)
        text = super()._print_Pow(expr)
        # sqrtf is printed by the base class's power rule, not through _call
        return f"({FIRMWARE_MODULE}_real){text}" if text.startswith("sqrtf(") else text


def _sta_rhs_c() -> tuple[tuple[Code, ...], Code, Code]:
    """The two right-hand sides of eq. 6.3 as float C over y, g1, g2 and p->k1, p->k2, p->b:
    the shared subexpressions as ``s0, s1, ...`` declarations (the sigmoid is computed once:
    tanhf is ~3,400 cycles on the ATmega2560, docs/codegen.md), then d1 and d2 in them."""
    y, g1, g2, k1, k2, b = sp.symbols("y g1 g2 k1 k2 b", real=True)
    names = {y: "y", g1: "g1", g2: "g2", k1: "p->k1", k2: "p->k2", b: "p->b"}
    temps, (d1, d2) = sp.cse(list(sta_rhs(y, g1, g2, k1, k2, b)), order="canonical",
                             symbols=sp.numbered_symbols("s", real=True))  # fmt: skip
    names.update({t: t.name for t, _ in temps})
    printer = _FirmwarePrinter(names, precision="float", context="STA right-hand side")
    decls = tuple(Code(f"{t.name} = {printer.doprint(e)}") for t, e in temps)
    return decls, Code(printer.doprint(d1)), Code(printer.doprint(d2))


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
    temps, d1, d2 = _sta_rhs_c()
    return {
        "module": FIRMWARE_MODULE, "guard": FIRMWARE_MODULE.upper() + "_H",
        "real": f"{FIRMWARE_MODULE}_real",
        "banner": {"origin": ORIGIN, "input_hash": input_hash},
        "rhs": {"temps": temps, "d1": d1, "d2": d2}, "slope": Code(f"{SLOPE_CONSTANT!r}f"),
        "stop": int(STOP_US), "example": _example(),
    }  # fmt: skip


def firmware_hash() -> str:
    """The input hash of the firmware module: its printed right-hand side, constants and the
    example's numbers (main.c)."""
    temps, d1, d2 = _sta_rhs_c()
    example = json.dumps(_example(), sort_keys=True)
    text = f"{'|'.join(temps)}|{d1}|{d2}|{SLOPE_CONSTANT!r}|{STOP_US!r}|{example}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def render_firmware(templates=None) -> dict[str, str]:
    """``{path under the build output: text}`` of the firmware module (header, source,
    example ``main.c``)."""
    ctx = _context(firmware_hash())
    names = (f"{FIRMWARE_MODULE}.h", f"{FIRMWARE_MODULE}.c", "main.c")
    return {f"{FIRMWARE_DIR}/{FIRMWARE_MODULE}/{n}": render(t, {**ctx, "template": t}, templates)
            for n, t in zip(names, TEMPLATES, strict=True)}  # fmt: skip


# -- loading the compiled module (the verifier's replay and the tests) -------------------------
class StaParams(ctypes.Structure):
    """``*_sta_params_t``."""

    _fields_ = [("k1", _F32), ("k2", _F32), ("b", _F32), ("dt", _F32),
                ("substeps", ctypes.c_uint16)]  # fmt: skip


class Sta(ctypes.Structure):
    """``*_sta_t``."""

    _fields_ = [("gamma1", _F32), ("gamma2", _F32)]


class Esc(ctypes.Structure):
    """``*_esc_t``."""

    _fields_ = [("c1", _F32), ("c2", _F32), ("k_pos", _F32), ("k_neg", _F32),
                ("lo", ctypes.c_uint16), ("hi", ctypes.c_uint16)]  # fmt: skip

    @classmethod
    def of(cls, comp) -> Esc:
        """From a :class:`modelgen.model.thrusters.DeadZoneCompensation`."""
        lo, hi = comp.esc_range
        return cls(comp.c1, comp.c2, comp.k_pos, comp.k_neg, int(lo), int(hi))


class Params(ctypes.Structure):
    """``*_params_t``."""

    _fields_ = [("sta", StaParams * 2), ("esc", Esc * 2), ("kp", _F32 * 2), ("kd", _F32 * 2),
                ("share_x", _F32), ("on", ctypes.c_uint8 * 2)]  # fmt: skip

    @classmethod
    def of(cls, law) -> Params:
        """From a :class:`modelgen.controllers.pd_deadzone.SampledLaw`."""
        p = cls()
        for c in range(2):
            p.sta[c] = StaParams(law.k1, law.k2, law.b[c], law.dt, law.substeps[c])
            p.kp[c], p.kd[c] = law.kp[c], law.kd[c]
            p.on[c] = int("xz"[c] in law.axes)
        p.esc[0], p.esc[1] = Esc.of(law.comp_x), Esc.of(law.comp_z)
        p.share_x = law.share_x
        return p


class State(ctypes.Structure):
    """``*_state_t``."""

    _fields_ = [("sta", Sta * 2)]


class FirmwareLib:
    """The compiled firmware module (a shared library) with typed entry points."""

    def __init__(self, path: Path, module: str = FIRMWARE_MODULE) -> None:
        self.dll = ctypes.CDLL(str(path))
        sig = {
            "pulse": (ctypes.c_uint16, [ctypes.POINTER(Esc), _F32]),
            "sta_substeps": (ctypes.c_uint16, [_F32, _F32, _F32, _F32]),
            "sta_step": (None, [ctypes.POINTER(Sta), ctypes.POINTER(StaParams), _F32]),
            "init": (None, [ctypes.POINTER(State)]),
            "step": (None, [ctypes.POINTER(State), ctypes.POINTER(Params), _F32 * 2, _F32 * 2,
                            _F32 * 2, _F32 * 2, ctypes.c_uint16 * 3]),
        }  # fmt: skip
        for name, (res, args) in sig.items():
            fn = getattr(self.dll, f"{module}_{name}")
            fn.restype, fn.argtypes = res, args
            setattr(self, name, fn)

    def replay(self, law, meas, r, rd) -> tuple[np.ndarray, np.ndarray]:
        """Forces and pulses of ``*_step`` fed sample by sample with ``meas``, ``r``, ``rd``
        (one row per sample), from ``*_init``."""
        params, state = Params.of(law), State()
        self.init(ctypes.byref(state))
        force, pwm = (_F32 * 2)(), (ctypes.c_uint16 * 3)()
        forces, pulses = np.empty((len(meas), 2)), np.empty((len(meas), 3), dtype=np.int64)
        vec = _F32 * 2
        for k in range(len(meas)):
            self.step(ctypes.byref(state), ctypes.byref(params), vec(*meas[k]), vec(*r[k]),
                      vec(*rd[k]), force, pwm)  # fmt: skip
            forces[k], pulses[k] = force[:], pwm[:]
        return forces, pulses


def compile_firmware(source_dir: Path, workdir: Path, compiler: str = "gcc") -> FirmwareLib:
    """Compile ``source_dir/<module>.c`` strictly (float flags) and load it."""
    from modelgen.codegen.compile import compile_shared

    workdir.mkdir(parents=True, exist_ok=True)
    lib = workdir / f"lib{FIRMWARE_MODULE}_{compiler}.so"
    compile_shared([source_dir / f"{FIRMWARE_MODULE}.c"], lib, compiler=compiler,
                   include_dirs=[source_dir], precision="float")  # fmt: skip
    return FirmwareLib(lib)
