"""Verification scenarios: a strict TOML format and its loader.

A scenario file (``verify/scenarios/NAME.toml``) describes one closed-loop comparison. Every
section and key is checked: an unknown key, a missing field or a value of the wrong type or shape
raises :class:`ModelgenError` naming the file and the field (``thesis-3.5.toml: [rde] alpha: ...``).

Sections (``*`` = required):

``[scenario]``\\*  name\\*, description\\*, model\\* (catalog name), fuzzy_model\\* (a T-S model
    name of :data:`modelgen.controllers.FUZZY_MODELS`), horizon\\* (s), source (free text).
``[plant]``\\*  x0\\* (one value per model state), disturbance (constant, default zeros).
``[reference_model]``\\*  states\\* (names), rhs\\* (expressions over those names), x0\\*.
``[local_models]``\\*  A\\* (list of n x n matrices), B\\* (one n x m matrix or a list): the
    printed matrices, checked against the T-S model the analysis layer builds.
``[rde]``  lambda (Lambda_i = lambda_i I, four values), A2, Q2, R2 (diagonals, eq. 3.26),
    alpha ("rule" or a number), f1 ("rule" or a number), p0_factor (P(0) = p0_factor * P2).
``[lmi]``  relaxation ("tanaka-wang" | "tuan2001"), gain_bound ("thesis" or a number),
    decay_rate ("max" or a number), feedforward (add v = B+ s(x_ref) to the PDC law; default
    false, the thesis' printed PDC form).
``[thesis_pdc]``  K (list of m x n matrices as printed), printed_sign ("+" or "-"),
    feedforward (as in ``[lmi]``).
``[simulation]``  method (solve_ivp method), rtol, atol, rk4_dt, samples.
``[checks]``  settling_band and final_error_tol (fractions of the initial error norm),
    codegen_deviation_tol (generated vs symbolic closed loop, relative).
``[claims]``  rde_settling_s, lmi_settling_s, states (names the claim is read on).
``controllers``  list of controller names to run (top-level key).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError
from modelgen.resources import scenarios_dir

__all__ = [
    "Scenario",
    "CONTROLLERS",
    "load_scenario",
    "scenario_names",
    "scenario_path",
]

CONTROLLERS = ("rde_as_printed", "rde_stable", "lmi_pdc", "thesis_pdc")

_NUM = (int, float)

# key -> (kind, required, default). kinds: str, num, strlist, vec, mat, mats, num|str, ...
_SCHEMA: dict[str, dict[str, tuple[str, bool, Any]]] = {
    "scenario": {
        "name": ("str", True, None),
        "description": ("str", True, None),
        "model": ("str", True, None),
        "fuzzy_model": ("str", True, None),
        "horizon": ("pos", True, None),
        "source": ("str", False, ""),
    },
    "plant": {
        "x0": ("vec", True, None),
        "disturbance": ("vec", False, None),
    },
    "reference_model": {
        "states": ("strlist", True, None),
        "rhs": ("strlist", True, None),
        "x0": ("vec", True, None),
    },
    "local_models": {
        "A": ("mats", True, None),
        "B": ("mat_or_mats", True, None),
    },
    "rde": {
        "lambda": ("vec", False, [1.0, 1.0, 1.0, 1.0]),
        "A2": ("vec", False, None),
        "Q2": ("vec", False, None),
        "R2": ("vec", False, None),
        "alpha": ("rule_or_num", False, "rule"),
        "f1": ("rule_or_num", False, "rule"),
        "p0_factor": ("pos", False, 2.0),
    },
    "lmi": {
        "relaxation": ("str", False, "tanaka-wang"),
        "gain_bound": ("thesis_or_num", False, "thesis"),
        "decay_rate": ("max_or_num", False, "max"),
        "feedforward": ("bool", False, False),
    },
    "thesis_pdc": {
        "K": ("mats", True, None),
        "printed_sign": ("str", False, "+"),
        "feedforward": ("bool", False, False),
    },
    "simulation": {
        "method": ("str", False, "LSODA"),
        "rtol": ("pos", False, 1e-8),
        "atol": ("pos", False, 1e-10),
        "rk4_dt": ("pos", False, 1e-3),
        "samples": ("int", False, 2001),
    },
    "checks": {
        "settling_band": ("pos", False, 0.02),
        "final_error_tol": ("pos", False, 0.1),
        "codegen_deviation_tol": ("pos", False, 1e-6),
    },
    "claims": {
        "rde_settling_s": ("pos", False, None),
        "lmi_settling_s": ("pos", False, None),
        "states": ("strlist", False, None),
    },
}
# solve_ivp's method names (scipy keeps its table private); checked at load time so a typo names
# the file and field instead of failing the simulation later.
_IVP_METHODS = ("RK23", "RK45", "DOP853", "Radau", "BDF", "LSODA")
_REQUIRED_SECTIONS = ("scenario", "plant", "reference_model", "local_models")
_TOP_LEVEL = {"controllers"}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``data`` holds every section with defaults filled in."""

    name: str
    path: Path
    data: dict[str, dict[str, Any]]
    controllers: tuple[str, ...]
    local_A: tuple[np.ndarray, ...] = field(repr=False)
    local_B: tuple[np.ndarray, ...] = field(repr=False)

    def section(self, name: str) -> dict[str, Any]:
        """One section with defaults filled in (empty dict values for absent optional ones)."""
        return self.data.get(name, {})

    @property
    def model_name(self) -> str:
        """The catalog model the scenario controls."""
        return self.data["scenario"]["model"]

    @property
    def horizon(self) -> float:
        """The simulation horizon in seconds."""
        return float(self.data["scenario"]["horizon"])


def scenario_names() -> tuple[str, ...]:
    """Names of the scenarios shipped in ``verify/scenarios/`` (sorted)."""
    return tuple(sorted(p.stem for p in scenarios_dir().glob("*.toml")))


def scenario_path(name_or_path: str | Path) -> Path:
    """The file of a shipped scenario name, or the given path when it ends in ``.toml``."""
    text = str(name_or_path)
    if text.endswith(".toml"):
        path = Path(text)
        if not path.is_file():
            raise ModelgenError(f"scenario file {text!r} does not exist")
        return path
    path = scenarios_dir() / f"{text}.toml"
    if not path.is_file():
        known = ", ".join(scenario_names()) or "none"
        raise ModelgenError(f"unknown scenario {text!r} (known: {known})")
    return path


def _err(path: Path, where: str, msg: str) -> ModelgenError:
    return ModelgenError(f"{path.name}: {where}: {msg}")


def _matrix(value: Any, path: Path, where: str) -> np.ndarray:
    if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
        raise _err(path, where, "expected a matrix (a list of rows)")
    widths = {len(r) for r in value}
    if len(widths) != 1 or 0 in widths:
        raise _err(path, where, "matrix rows have different lengths")
    for r in value:
        for x in r:
            if isinstance(x, bool) or not isinstance(x, _NUM):
                raise _err(path, where, f"matrix entry {x!r} is not a number")
    return np.array(value, dtype=float)


def _value(kind: str, value: Any, path: Path, where: str) -> Any:
    if kind == "str":
        if not isinstance(value, str):
            raise _err(path, where, f"expected a string, got {value!r}")
        return value
    if kind in ("num", "pos"):
        if isinstance(value, bool) or not isinstance(value, _NUM):
            raise _err(path, where, f"expected a number, got {value!r}")
        if kind == "pos" and not value > 0:
            raise _err(path, where, f"expected a positive number, got {value!r}")
        return float(value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise _err(path, where, f"expected true or false, got {value!r}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or value < 2:
            raise _err(path, where, f"expected an integer >= 2, got {value!r}")
        return value
    if kind == "strlist":
        if not isinstance(value, list) or not value or not all(isinstance(s, str) for s in value):
            raise _err(path, where, "expected a non-empty list of strings")
        return list(value)
    if kind == "vec":
        if not isinstance(value, list) or not value:
            raise _err(path, where, "expected a non-empty list of numbers")
        for x in value:
            if isinstance(x, bool) or not isinstance(x, _NUM):
                raise _err(path, where, f"entry {x!r} is not a number")
        return [float(x) for x in value]
    if kind == "mats":
        if not isinstance(value, list) or not value:
            raise _err(path, where, "expected a non-empty list of matrices")
        return [_matrix(m, path, f"{where}[{k + 1}]") for k, m in enumerate(value)]
    if kind == "mat_or_mats":
        if isinstance(value, list) and value and isinstance(value[0], list) and value[0] and \
                isinstance(value[0][0], list):
            return _value("mats", value, path, where)
        return [_matrix(value, path, where)]
    if kind in ("rule_or_num", "thesis_or_num", "max_or_num"):
        word = kind.split("_")[0]
        if value == word:
            return value
        if isinstance(value, bool) or not isinstance(value, _NUM) or value < 0:
            raise _err(path, where, f"expected {word!r} or a non-negative number, got {value!r}")
        return float(value)
    raise AssertionError(kind)  # pragma: no cover


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and strictly validate a scenario by shipped name or path."""
    path = scenario_path(name_or_path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ModelgenError(f"{path.name}: invalid TOML: {err}") from None
    except OSError as err:
        raise ModelgenError(f"{path.name}: cannot read: {err}") from None
    data: dict[str, dict[str, Any]] = {}
    for key in raw:
        if key not in _SCHEMA and key not in _TOP_LEVEL:
            raise _err(path, f"[{key}]", f"unknown section (known: {', '.join(_SCHEMA)}, "
                                           "controllers)")
    for sec in _REQUIRED_SECTIONS:
        if sec not in raw:
            raise _err(path, f"[{sec}]", "missing section")
    for sec, schema in _SCHEMA.items():
        if sec not in raw:
            continue
        table = raw[sec]
        if not isinstance(table, dict):
            raise _err(path, f"[{sec}]", "expected a table")
        for key in table:
            if key not in schema:
                raise _err(path, f"[{sec}] {key}",
                           f"unknown key (known: {', '.join(schema)})")
        out: dict[str, Any] = {}
        for key, (kind, required, default) in schema.items():
            if key in table:
                out[key] = _value(kind, table[key], path, f"[{sec}] {key}")
            elif required:
                raise _err(path, f"[{sec}] {key}", "missing field")
            else:
                out[key] = default
        data[sec] = out
    for sec, schema in _SCHEMA.items():
        if sec not in data:
            if any(req for _, req, _ in schema.values()):
                data[sec] = {}
            else:
                data[sec] = {k: d for k, (_, _, d) in schema.items()}

    controllers = raw.get("controllers", list(CONTROLLERS))
    if not isinstance(controllers, list) or not all(isinstance(c, str) for c in controllers):
        raise _err(path, "controllers", "expected a list of controller names")
    for c in controllers:
        if c not in CONTROLLERS:
            raise _err(path, "controllers", f"unknown controller {c!r} (known: "
                                            f"{', '.join(CONTROLLERS)})")
    if "thesis_pdc" in controllers and "K" not in raw.get("thesis_pdc", {}):
        raise _err(path, "[thesis_pdc] K", "missing field (controller thesis_pdc is listed)")

    name = data["scenario"]["name"]
    if name != path.stem:
        raise _err(path, "[scenario] name", f"{name!r} does not match the file name {path.stem!r}")
    _check_shapes(path, data)
    lm = data["local_models"]
    A = tuple(lm["A"])
    B = tuple(lm["B"]) if len(lm["B"]) > 1 else tuple(lm["B"]) * len(A)
    return Scenario(name, path, data, tuple(controllers), A, B)


def _check_shapes(path: Path, data: dict[str, dict[str, Any]]) -> None:
    from modelgen.model.catalog import get_model, model_names

    model_name = data["scenario"]["model"]
    if model_name not in model_names():
        raise _err(path, "[scenario] model", f"unknown model {model_name!r} (known: "
                                             f"{', '.join(model_names())})")
    from modelgen.controllers import FUZZY_MODELS

    fuzzy = data["scenario"]["fuzzy_model"]
    if fuzzy not in FUZZY_MODELS:
        raise _err(path, "[scenario] fuzzy_model", f"unknown fuzzy model {fuzzy!r} (known: "
                                                   f"{', '.join(FUZZY_MODELS)})")
    model = get_model(model_name)
    n, m = model.n_states, model.n_inputs
    plant = data["plant"]
    if len(plant["x0"]) != n:
        raise _err(path, "[plant] x0", f"has {len(plant['x0'])} entries, model {model_name} "
                                       f"has {n} states")
    if plant.get("disturbance") is not None and len(plant["disturbance"]) != \
            model.n_disturbances:
        raise _err(path, "[plant] disturbance", f"expected {model.n_disturbances} entries")
    ref = data["reference_model"]
    for key in ("states", "rhs", "x0"):
        if len(ref[key]) != n:
            raise _err(path, f"[reference_model] {key}", f"expected {n} entries (one per state)")
    lm = data["local_models"]
    for k, A in enumerate(lm["A"]):
        if A.shape != (n, n):
            raise _err(path, f"[local_models] A[{k + 1}]", f"shape {A.shape}, expected {(n, n)}")
    if len(lm["B"]) not in (1, len(lm["A"])):
        raise _err(path, "[local_models] B", f"give one B or {len(lm['A'])}")
    for k, B in enumerate(lm["B"]):
        if B.shape != (n, m):
            raise _err(path, f"[local_models] B[{k + 1}]", f"shape {B.shape}, expected {(n, m)}")
    r = len(lm["A"])
    tp = data.get("thesis_pdc", {})
    if tp.get("K") is not None:
        if len(tp["K"]) != r:
            raise _err(path, "[thesis_pdc] K", f"{len(tp['K'])} gains for {r} local models")
        for k, K in enumerate(tp["K"]):
            if K.shape != (m, n):
                raise _err(path, f"[thesis_pdc] K[{k + 1}]", f"shape {K.shape}, "
                                                             f"expected {(m, n)}")
        if tp["printed_sign"] not in ("+", "-"):
            raise _err(path, "[thesis_pdc] printed_sign", "expected '+' or '-'")
    rde = data["rde"]
    if len(rde["lambda"]) != 4:
        raise _err(path, "[rde] lambda", "expected four values (Lambda_1..Lambda_4)")
    for key in ("A2", "Q2", "R2"):
        if rde.get(key) is not None and len(rde[key]) != n:
            raise _err(path, f"[rde] {key}", f"expected {n} diagonal entries")
    if data["simulation"]["method"] not in _IVP_METHODS:
        raise _err(path, "[simulation] method", f"unknown solve_ivp method "
                                                f"{data['simulation']['method']!r} (known: "
                                                f"{', '.join(_IVP_METHODS)})")
    if data["lmi"]["relaxation"] not in ("tanaka-wang", "tuan2001"):
        raise _err(path, "[lmi] relaxation", "expected 'tanaka-wang' or 'tuan2001'")
    claims = data["claims"]
    if claims.get("states"):
        names = [str(s) for s in model.states]
        for s in claims["states"]:
            if s not in names:
                raise _err(path, "[claims] states", f"unknown state {s!r} (model states: "
                                                    f"{', '.join(names)})")
