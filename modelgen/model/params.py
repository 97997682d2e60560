"""Named parameter sets (TOML data files with units) and the physical sanity checks on them."""

from __future__ import annotations

import difflib
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from modelgen.errors import ModelgenError
from modelgen.model import sources
from modelgen.model.fossen import (
    CROSS_TERM_NAMES,
    QUADRATIC_CROSS_NAMES,
    QUADRATIC_DAMPING_NAMES,
    SNAME_PARAMETER_NAMES,
)
from modelgen.model.model import Model
from modelgen.model.sources import split_model_reference
from modelgen.model.toml_reader import toml_key_lines
from modelgen.model.validate import (
    MAX_TEXT_CHARS,
    MAX_UNIT_CHARS,
    InvalidValue,
    check_keys,
    check_number,
    check_text,
)

#: Every parameter name of Fossen's model (SNAME notation): a set may give any of them.  The
#: cross and quadratic cross terms are there for vehicle files, whose reduced models drop some.
FOSSEN_PARAMETER_NAMES = (
    *SNAME_PARAMETER_NAMES, *QUADRATIC_DAMPING_NAMES, *CROSS_TERM_NAMES, *QUADRATIC_CROSS_NAMES,
)  # fmt: skip
PARAMS_DIR = Path(__file__).resolve().parent / "params"

_ALLOWED_TOP = {"name", "source", "parameters", "documented_unphysical"}
_ALLOWED_ENTRY = {"value", "unit", "printed_unit", "printed_as", "note"}

#: Effective inertias (rigid body plus added mass) that must be positive: (label, body, added).
EFFECTIVE_INERTIAS = (
    ("m - X_udot", "m", "X_udot"),
    ("m - Y_vdot", "m", "Y_vdot"),
    ("m - Z_wdot", "m", "Z_wdot"),
    ("Ix - K_pdot", "Ix", "K_pdot"),
    ("Iy - M_qdot", "Iy", "M_qdot"),
    ("Iz - N_rdot", "Iz", "N_rdot"),
)
#: Damping derivatives: a passive hull dissipates energy, so each is <= 0 (SNAME sign convention).
DAMPING_DERIVATIVES = ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r", "X_uu", "Y_vv", "Z_ww", "K_pp",
                       "M_qq", "N_rr")  # fmt: skip


class PhysicalityWarning(UserWarning):
    """A documented thesis parameter set is loaded although it fails a physical check."""


@dataclass(frozen=True)
class ParameterSet:
    """Parameter values by SNAME name, with units and where they come from."""

    name: str
    source: str
    values: dict[str, float]
    units: dict[str, str]
    notes: dict[str, str] = field(default_factory=dict)
    documented_unphysical: dict[str, str] = field(default_factory=dict)
    path: Path | None = None
    #: Names the set may give that a model need not have (a vehicle file's fin coefficients).
    optional: frozenset[str] = frozenset()
    #: Where each value is written: name -> (line, dotted TOML key); line 0 when unknown.
    lines: dict[str, tuple[int, str]] = field(default_factory=dict)

    def where(self, name: str) -> str:
        """``file:line: key`` of the value ``name`` (what one-line errors start with), as far as
        the set knows it: without a file, the set's name."""
        line, key = self.lines.get(name, (0, f"parameters.{name}"))
        if self.path is None:
            return f"parameter set {self.name!r}: {key}"
        return f"{self.path}:{line}: {key}" if line else f"{self.path}: {key}"

    def vector_for(self, model: Model) -> list[float]:
        """The values in the order of ``model.parameters``; every parameter must be given, and
        every name the set gives must be the model's or an SNAME name of Fossen's model (a
        shipped set serves several catalog models)."""
        known = {s.name for s in model.parameters} | set(FOSSEN_PARAMETER_NAMES) | self.optional
        unknown = [k for k in self.values if k not in known]
        if unknown:
            close = difflib.get_close_matches(unknown[0], sorted(known), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ModelgenError(
                f"parameter set {self.name!r} gives a value for {unknown[0]!r}{hint}, which is "
                f"not a parameter of model {model.name!r}"
            )
        missing = [s.name for s in model.parameters if s.name not in self.values]
        if missing:
            raise ModelgenError(
                f"parameter set {self.name!r} gives no value for {', '.join(missing)} "
                f"(needed by model {model.name!r})"
            )
        self._check_units(model)
        return [self.values[s.name] for s in model.parameters]

    def _check_units(self, model: Model) -> None:
        """Where both the set and the model give a unit, they must agree (as written, spaces
        collapsed): a value in grams for a model in kilograms is refused, not rescaled."""
        wanted = model.unit_map
        for s in model.parameters:
            given, need = (" ".join(u.get(s.name, "").split()) for u in (self.units, wanted))
            if given and need and given != need:
                raise ModelgenError(
                    f"parameter set {self.name!r} gives {s.name} in {given!r}, but model "
                    f"{model.name!r} has it in {need!r}; convert the value and its unit"
                )


def parameter_set_names() -> tuple[str, ...]:
    """The names of the shipped parameter sets."""
    return tuple(sorted(p.stem for p in PARAMS_DIR.glob("*.toml")))


def physical_violations(values: dict[str, float]) -> dict[str, str]:
    """The physical checks a set fails, by quantity, with the offending numbers."""
    out: dict[str, str] = {}
    for label, body, added in EFFECTIVE_INERTIAS:
        if body in values and added in values:
            eff = values[body] - values[added]
            if eff <= 0:
                out[label] = f"{label} = {values[body]:g} - {values[added]:g} = {eff:g} must be > 0"
    if "m" in values and values["m"] <= 0:
        out["m"] = f"mass m = {values['m']:g} must be > 0"
    for name in DAMPING_DERIVATIVES:
        if values.get(name, 0.0) > 0:
            out[name] = (
                f"damping derivative {name} = {values[name]:g} must be <= 0 "
                "(it would inject energy)"
            )
    for name in ("W", "B"):
        if values.get(name, 0.0) < 0:
            out[name] = f"{name} = {values[name]:g} must be >= 0"
    return out


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ModelgenError(f"{path}: invalid TOML: {err}") from None
    except UnicodeDecodeError as err:
        raise ModelgenError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except OSError as err:
        raise ModelgenError(f"{path}: cannot read parameter file: {err}") from None


def _at(path: Path, *key: str) -> str:
    """``path:line`` of ``key`` in the set's file (else of its nearest parent), or ``path``:
    where an error message starts. Read again only for the error."""
    try:
        lines = toml_key_lines(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        lines = {}
    for depth in range(len(key), 0, -1):
        if key[:depth] in lines:
            return f"{path}:{lines[key[:depth]]}"
    return str(path)


def _entry(name: str, entry: object) -> tuple[float, str, str | None]:
    """One ``[parameters]`` entry: (value, unit, note), through the shared checks."""
    if isinstance(entry, int | float) and not isinstance(entry, bool):
        entry = {"value": entry}
    if not isinstance(entry, dict) or "value" not in entry:
        raise InvalidValue("needs a numeric 'value'")
    check_keys(entry, sorted(_ALLOWED_ENTRY), "key")
    for key in ("printed_unit", "printed_as"):
        if key in entry:
            check_text(entry[key], MAX_UNIT_CHARS)
    note = check_text(entry["note"]) if "note" in entry else None
    return check_number(entry["value"]), check_text(entry.get("unit", ""), MAX_UNIT_CHARS), note


def _parse(path: Path) -> ParameterSet:
    """A parameter-set file: finite numbers, known keys and printable text (:mod:`.validate`)."""
    data = _read_toml(path)
    try:
        check_keys(data, sorted(_ALLOWED_TOP), "top-level key")
    except InvalidValue as err:
        bad = next(k for k in data if k not in _ALLOWED_TOP)
        raise ModelgenError(f"{_at(path, bad)}: {err}") from None
    entries = data.get("parameters")
    if not isinstance(entries, dict) or not entries:
        where = _at(path, "parameters") if "parameters" in data else str(path)
        raise ModelgenError(f"{where}: a [parameters] table with at least one entry is required")
    values: dict[str, float] = {}
    units: dict[str, str] = {}
    notes: dict[str, str] = {}
    for name, entry in entries.items():
        try:
            values[name], units[name], note = _entry(name, entry)
        except InvalidValue as err:
            raise ModelgenError(f"{_at(path, 'parameters', name)}: parameters.{name}: {err}"
                                ) from None  # fmt: skip
        if note is not None:
            notes[name] = note
    documented = data.get("documented_unphysical", {})
    if not isinstance(documented, dict):
        raise ModelgenError(f"{_at(path, 'documented_unphysical')}: documented_unphysical must "
                            "be a table")  # fmt: skip
    texts = {"name": (data.get("name", path.stem),), "source": (data.get("source", str(path)),),
             **{f"documented_unphysical.{k}": (v,) for k, v in documented.items()}}  # fmt: skip
    for key, (value,) in texts.items():
        try:
            check_text(value, 10 * len(str(path)) + 500 if key == "source" else MAX_TEXT_CHARS)
        except InvalidValue as err:
            raise ModelgenError(f"{_at(path, *key.split('.', 1))}: {key}: {err}") from None
    name, source = texts["name"][0], texts["source"][0]
    documented = {str(k): v for k, v in documented.items()}
    found = toml_key_lines(path.read_text(encoding="utf-8"))
    lines = {n: (found.get(("parameters", n), 0), f"parameters.{n}") for n in values}
    return ParameterSet(name=name, source=source, values=values, units=units, notes=notes,
                        documented_unphysical=documented, path=path, lines=lines)  # fmt: skip


def _is_file(path: Path) -> bool:
    """``path.is_file()``, False also for a name the OS refuses (too long, NUL byte)."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def load_parameter_set(name_or_path: str | Path, allow_unphysical: bool = False) -> ParameterSet:
    """A shipped set by name (``thesis-5.7``, ``thesis-appD``) or a user's TOML file
    (``FILE.toml#MODEL``: a vehicle file's values for that model, its overrides applied).

    Shipped thesis sets are reproduced exactly as printed: what they fail is documented in
    ``docs/errata.md`` and reported as a :class:`PhysicalityWarning`.  A user's set that fails a
    physical check is an error unless ``allow_unphysical`` (then it warns).
    """
    text = str(name_or_path)
    if not text.strip():
        raise ModelgenError("the parameter set name is empty")
    text, model = split_model_reference(text)  # FILE.toml#MODEL: a vehicle model's own values
    shipped = PARAMS_DIR / f"{text}.toml"
    if "/" not in text and _is_file(shipped):
        path = shipped
    elif text.endswith(".toml"):
        path = Path(text)
        if not _is_file(path):
            raise ModelgenError(f"parameter file {text!r} does not exist")
    else:
        raise ModelgenError(
            f"unknown parameter set {text!r}; known sets: {', '.join(parameter_set_names())} "
            "(or give a path to a .toml file)"
        )
    # a model file's own values come from its model source; anything else is a set file
    pset = sources.parameter_set(path, model, allow_unphysical)
    if pset is None and model is not None:
        raise ModelgenError(f"{path}: not a vehicle file, so '#{model}' names no model in it")
    if pset is None:
        pset = _parse(path)
    is_shipped = path.parent == PARAMS_DIR
    if is_shipped and pset.documented_unphysical:
        listed = "; ".join(f"{k}: {v}" for k, v in pset.documented_unphysical.items())
        warnings.warn(
            f"parameter set {pset.name!r} is reproduced as printed but is unphysical ({listed}); "
            "see docs/errata.md",
            PhysicalityWarning,
            stacklevel=2,
        )
    # A documented key may cover several quantities: "X_u, Y_v, Z_w, N_r".
    covered = {part.strip() for key in pset.documented_unphysical for part in key.split(",")}
    violations = {
        k: v for k, v in physical_violations(pset.values).items()
        if not (is_shipped and k in covered)
    }  # fmt: skip
    if violations:
        detail = "; ".join(violations.values())
        if not allow_unphysical:
            # the file and the line of the first offending value (an added mass for an
            # effective inertia), where the file has it
            first = next(iter(violations))
            added = {label: a for label, _, a in EFFECTIVE_INERTIAS}.get(first, first)
            raise ModelgenError(
                f"{_at(path, 'parameters', added)}: parameter set {pset.name!r} is unphysical: "
                f"{detail} (pass --allow-unphysical to use it anyway)"
            )
        warnings.warn(f"parameter set {pset.name!r} is unphysical: {detail}", PhysicalityWarning,
                      stacklevel=2)  # fmt: skip
    return pset


def parameters_for(
    model: Model, params: str | Path | None = None, allow_unphysical: bool = False
) -> dict[str, float | None]:
    """Values for ``model.parameters`` in order: from ``params`` or the model's default set.

    Without either, the values are None (the model stays symbolic in them).  An explicitly chosen
    set must give every parameter.
    """
    if params is None and model.default_parameter_set is None:
        return {s.name: None for s in model.parameters}
    pset = load_parameter_set(model.default_parameter_set if params is None else params,
                              allow_unphysical)  # fmt: skip
    return dict(zip((s.name for s in model.parameters), pset.vector_for(model), strict=True))
