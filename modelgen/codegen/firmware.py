"""Firmware modules of sampled-data laws, rendered from their kinds' templates
(``generated/firmware/<module>/``).

A shipped scenario whose ``[experiment]`` names a ``firmware_case`` ships that case's firmware.
The case's kind gives its sampled-data law through the Controller protocol
(:meth:`~modelgen.controllers.base.Controller.sampled_law`), and the law a
:class:`~modelgen.controllers.sampled.FirmwareSpec`: the templates, the expressions they print,
typed constants, the example ``main.c``'s numbers. This module prints and renders that, knowing
no kind and no scenario:

* the module is ``<scenario>_<spec.name>`` (today one: thesis-6.6's ``thesis_6_6_pd``, the
  discrete STA and the PD with dead-zone compensation of docs/thrusters.md);
* ``real="float"`` is what ``modelgen build`` ships (always float, whatever ``--precision``:
  the ATmega2560's avr-gcc double is 32-bit anyway); ``real="double"`` renders the header and
  source of the same templates and printed expressions in double, the build the sampled-data
  experiment compiles into its loop (:mod:`modelgen.codegen.loop.experiment`) so that it
  matches the numpy reference to rounding;
* all numbers are run-time parameters (``*_params_t``): the code holds only the constants.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import sympy as sp

from modelgen.codegen.backends.c import CPrinter
from modelgen.codegen.templating import Code, render
from modelgen.errors import ModelgenError

__all__ = [
    "FIRMWARE_DIR",
    "REALS",
    "FirmwareBuild",
    "firmware_builds",
    "firmware_build",
    "firmware_hash",
    "render_firmware",
    "render_firmware_module",
]

#: Subfolder of the build output holding the firmware modules.
FIRMWARE_DIR = "firmware"
#: The real types a firmware module renders in: its C type, literal suffix and header note.
REALS = {
    "float": ("float", "f", "float (the ATmega2560 firmware; avr-gcc's double is 32-bit too)"),
    "double": ("double", "", "double (the host build the sampled-data experiment runs in its "
               "loop; the firmware that ships is the float one)"),
}  # fmt: skip


@dataclass(frozen=True)
class FirmwareBuild:
    """One shipped firmware: its module name, the scenario and case it comes from, the case's
    sampled-data law and the example's description (``[experiment] firmware_about``)."""

    module: str
    scenario: str
    case: str
    law: Any
    about: str

    @property
    def spec(self):
        """The law's :class:`~modelgen.controllers.sampled.FirmwareSpec`."""
        return self.law.firmware()


def firmware_build(scenario) -> FirmwareBuild | None:
    """The firmware a scenario ships (its ``[experiment] firmware_case``), or None."""
    from modelgen.controllers.sampled import rig, sampled_law
    from modelgen.controllers.scenario import module_name

    e = scenario.section("experiment")
    if not e or not e.get("firmware_case"):
        return None
    law = sampled_law(scenario, scenario.case(e["firmware_case"]), rig(scenario))
    module = module_name(scenario.name, law.firmware().name)
    about = e.get("firmware_about") or f"{scenario.name} case {e['firmware_case']}"
    return FirmwareBuild(module, scenario.name, e["firmware_case"], law, about)


@lru_cache(maxsize=1)
def firmware_builds() -> tuple[FirmwareBuild, ...]:
    """Every shipped firmware, over the shipped scenarios (sorted by module)."""
    from modelgen.controllers.scenario import load_scenario, scenario_names

    out = {}
    for name in scenario_names():
        build = firmware_build(load_scenario(name))
        if build is not None:
            if build.module in out:
                raise ModelgenError(f"firmware module {build.module!r} is shipped twice")
            out[build.module] = build
    return tuple(out[m] for m in sorted(out))


class _FirmwarePrinter(CPrinter):
    """C whose libm calls are cast back to the real type: avr-libc defines ``tanhf``,
    ``sqrtf``, ... as their double names (double is 32-bit there), so an uncast call would
    promote the surrounding float arithmetic to double (-Wdouble-promotion); on the host the
    cast is a no-op."""

    def __init__(self, names, real: str, **kwargs) -> None:
        super().__init__(names, **kwargs)
        self._real = real

    def _call(self, name: str, args) -> str:
        return f"({self._real}){super()._call(name, args)}"

    def _print_Pow(self, expr):  # noqa: N802 (sympy dispatch name)
        text = super()._print_Pow(expr)
        # sqrt is printed by the base class's power rule, not through _call
        return f"({self._real}){text}" if text.startswith(("sqrt(", "sqrtf(")) else text


def _printed(spec, real: str, precision: str) -> dict[str, dict[str, Any]]:
    """Each of the spec's expressions as C: the shared subexpressions as declarations
    ``<prefix>0 = ...`` under ``temps``, then each output under its name."""
    out = {}
    for key, ex in spec.expressions.items():
        names = [e for _, e in ex.outputs]
        temps, outs = sp.cse(names, order="canonical",
                             symbols=sp.numbered_symbols(ex.temp_prefix, real=True))  # fmt: skip
        table = {**ex.names, **{t: t.name for t, _ in temps}}
        printer = _FirmwarePrinter(table, real, precision=precision, context=ex.context)
        entry: dict[str, Any] = {"temps": tuple(Code(f"{t.name} = {printer.doprint(e)}")
                                                for t, e in temps)}  # fmt: skip
        entry.update({n: Code(printer.doprint(e)) for (n, _), e in zip(ex.outputs, outs,
                                                                       strict=True)})  # fmt: skip
        out[key] = entry
    return out


def _literal(value: Any, suffix: str) -> Any:
    """A float as a real literal (``0.5f`` / ``0.5``), ints and text as they are, lists and
    tables by entry."""
    if isinstance(value, list | tuple):
        return [_literal(v, suffix) for v in value]
    if isinstance(value, dict):
        return {k: _literal(v, suffix) for k, v in value.items()}
    if isinstance(value, bool | int | str):
        return value
    text = repr(float(value))
    return Code(text + (suffix if "." in text or "e" in text else ".0" + suffix))


def _literal_dict(example: dict, suffix: str) -> dict:
    return {k: _literal(v, suffix) for k, v in example.items()}


def _context(build: FirmwareBuild, real_type: str, module: str) -> dict[str, Any]:
    """The templates' context without the banner's input hash."""
    spec = build.spec
    c_type, suffix, note = REALS[real_type]
    real = f"{module}_real"
    ctx: dict[str, Any] = {
        "module": module, "guard": module.upper() + "_H", "real": real, "c_type": c_type,
        "f": suffix, "real_note": note,
        "example": {"source": build.about, **_literal_dict(dict(spec.example), suffix)},
    }  # fmt: skip
    ctx.update(_printed(spec, real, c_type))
    for key, value, kind in spec.constants:
        ctx[key] = int(value) if kind == "int" else _literal(float(value), suffix)
    return ctx


def _hash(ctx: dict[str, Any], spec, example: bool = True) -> str:
    """The module's input hash: the printed expressions, the constants and, when the module
    has its example ``main.c``, the example's numbers."""
    parts: list[str] = []
    for key in spec.expressions:
        entry = ctx[key]
        parts += [*entry["temps"], *(entry[n] for n, _ in spec.expressions[key].outputs)]
    parts += [repr(value) for _, value, _ in spec.constants]
    if example:
        parts.append(json.dumps(ctx["example"], sort_keys=True))
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


def firmware_hash(build: FirmwareBuild, real: str = "float") -> str:
    """The input hash of a firmware module (its banner and the manifest's entry)."""
    return _hash(_context(build, real, build.module), build.spec, real == "float")


def render_firmware_module(build: FirmwareBuild, real: str = "float", module: str | None = None,
                           templates: Path | None = None) -> dict[str, str]:  # fmt: skip
    """``{file name: text}`` of one firmware module in real type ``real`` (named ``module``,
    default the build's): every template for float, the header and source for double."""
    if real not in REALS:
        raise ModelgenError(f"firmware real type must be one of {', '.join(REALS)}, got {real!r}")
    module = module or build.module
    spec = build.spec
    ctx = _context(build, real, module)
    # a double module has no main.c: its files, and so its hash, hold no case's numbers
    ctx["banner"] = {"origin": spec.origin, "input_hash": _hash(ctx, spec, real == "float")}
    out = {}
    for pattern, template in spec.templates:
        if real != "float" and "{module}" not in pattern:
            continue  # the example main.c is the shipped (float) build's
        out[pattern.format(module=module)] = render(template, {**ctx, "template": template},
                                                    templates)  # fmt: skip
    return out


def render_firmware(templates: Path | None = None) -> dict[str, str]:
    """``{path under the build output: text}`` of every shipped firmware module (float)."""
    out = {}
    for build in firmware_builds():
        for name, text in render_firmware_module(build, templates=templates).items():
            out[f"{FIRMWARE_DIR}/{build.module}/{name}"] = text
    return out
