"""Named parameter sets (TOML data files with units) and the physical sanity checks on them."""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from modelgen.errors import ModelgenError
from modelgen.model.model import Model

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

    def vector_for(self, model: Model) -> list[float]:
        """The values in the order of ``model.parameters``; every parameter must be given."""
        missing = [s.name for s in model.parameters if s.name not in self.values]
        if missing:
            raise ModelgenError(
                f"parameter set {self.name!r} gives no value for {', '.join(missing)} "
                f"(needed by model {model.name!r})"
            )
        return [self.values[s.name] for s in model.parameters]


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


def _parse(path: Path) -> ParameterSet:
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ModelgenError(f"{path}: invalid TOML: {err}") from None
    unknown = set(data) - _ALLOWED_TOP
    if unknown:
        raise ModelgenError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}")
    entries = data.get("parameters")
    if not isinstance(entries, dict) or not entries:
        raise ModelgenError(f"{path}: a [parameters] table with at least one entry is required")
    values: dict[str, float] = {}
    units: dict[str, str] = {}
    notes: dict[str, str] = {}
    for name, entry in entries.items():
        if isinstance(entry, int | float) and not isinstance(entry, bool):
            entry = {"value": entry}
        if not isinstance(entry, dict) or "value" not in entry:
            raise ModelgenError(f"{path}: parameters.{name} needs a numeric 'value'")
        bad = set(entry) - _ALLOWED_ENTRY
        if bad:
            raise ModelgenError(
                f"{path}: parameters.{name}: unknown key(s) {', '.join(sorted(bad))}"
            )
        value = entry["value"]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ModelgenError(f"{path}: parameters.{name}.value must be a number, got {value!r}")
        values[name] = float(value)
        units[name] = str(entry.get("unit", ""))
        if "note" in entry:
            notes[name] = str(entry["note"])
    documented = data.get("documented_unphysical", {})
    if not isinstance(documented, dict):
        raise ModelgenError(f"{path}: documented_unphysical must be a table")
    return ParameterSet(
        name=str(data.get("name", path.stem)),
        source=str(data.get("source", str(path))),
        values=values,
        units=units,
        notes=notes,
        documented_unphysical={str(k): str(v) for k, v in documented.items()},
        path=path,
    )


def load_parameter_set(name_or_path: str | Path, allow_unphysical: bool = False) -> ParameterSet:
    """A shipped set by name (``thesis-5.7``, ``thesis-appD``) or a user's TOML file.

    Shipped thesis sets are reproduced exactly as printed: what they fail is documented in
    ``docs/errata.md`` and reported as a :class:`PhysicalityWarning`.  A user's set that fails a
    physical check is an error unless ``allow_unphysical`` (then it warns).
    """
    text = str(name_or_path)
    shipped = PARAMS_DIR / f"{text}.toml"
    if shipped.is_file():
        path = shipped
    elif text.endswith(".toml"):
        path = Path(text)
        if not path.is_file():
            raise ModelgenError(f"parameter file {text!r} does not exist")
    else:
        raise ModelgenError(
            f"unknown parameter set {text!r}; known sets: {', '.join(parameter_set_names())} "
            "(or give a path to a .toml file)"
        )
    from modelgen.model.spec import is_model_spec, spec_parameter_set  # spec imports params
    from modelgen.model.vehicle import is_vehicle_file, read_vehicle

    if is_vehicle_file(path):
        pset = read_vehicle(path, allow_unphysical).parameter_set()
    else:
        pset = spec_parameter_set(path) if is_model_spec(path) else _parse(path)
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
            raise ModelgenError(
                f"parameter set {pset.name!r} is unphysical: {detail} (pass --allow-unphysical "
                "to use it anyway)"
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
    pset = load_parameter_set(params or model.default_parameter_set, allow_unphysical)
    return dict(zip((s.name for s in model.parameters), pset.vector_for(model), strict=True))
