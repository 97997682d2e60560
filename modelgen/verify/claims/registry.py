"""The registry of claim types: a ``[claims]`` list's schema, checks and judge, by name.

A claim type is one module (``modelgen/verify/claims/<type>.py``, or a plug-in file given with
``--plugin``) that calls :func:`register_claim`. Scenario parsing validates each part of a
``[claims] <type>`` list through the registered schema (:func:`parse_claims`, which verify
registers with the scenario format); the verdict reads it with the registered judge.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from modelgen.controllers.schema import Field, SchemaError, validate_table
from modelgen.errors import ModelgenError
from modelgen.plugins import PLUGIN_REGISTRIES

__all__ = [
    "ClaimEvidence",
    "ClaimType",
    "register_claim",
    "claim_types",
    "claim_type",
    "parse_claims",
]


@dataclass(frozen=True)
class ClaimEvidence:
    """What a judge reads: the simulated cases' metrics by case name, why the others were not
    simulated (``skipped``), the metrics whose None means "never came" (``never``) and the
    ``[claims] states`` the claims are read on (None: all states)."""

    metrics: Mapping[str, dict]
    skipped: Mapping[str, str]
    never: frozenset[str]
    states: Sequence[str] | None


#: A judge: one validated part and the evidence -> (holds, prose); holds is None when the
#: part could not be checked (a named case not simulated, a metric missing).
Judge = Callable[[dict, ClaimEvidence], tuple[bool | None, str]]


def _named_cases(part: dict) -> list[str]:
    return list(part["cases"])


@dataclass(frozen=True)
class ClaimType:
    """One registered claim type (see :func:`register_claim`)."""

    name: str
    schema: Mapping[str, Field]
    judge: Callable[..., Any]
    check: Callable[[dict, str], None] | None = None
    cases: Callable[[dict], list[str]] = _named_cases
    cases_key: str = "cases"
    campaign: bool = False


_TYPES: dict[str, ClaimType] = {}


def register_claim(
    name: str,
    schema: Mapping[str, Field],
    judge: Callable[..., Any],
    *,
    check: Callable[[dict, str], None] | None = None,
    cases: Callable[[dict], list[str]] = _named_cases,
    cases_key: str = "cases",
    campaign: bool = False,
) -> ClaimType:
    """Register the claim type ``name``: the ``[[claims.<name>]]`` parts of a scenario.

    ``schema``: the fields of one part (a ``text`` field is required: the verdict quotes it);
    ``judge(part, evidence)`` returns ``(holds, prose)`` (:data:`Judge`), or, for a
    ``campaign`` type (run apart, on request: ``modelgen verify --robustness``),
    ``judge(part, scenario, say, designed)`` returns the part's verdict entry. ``check(part,
    where)`` raises a :class:`SchemaError` for what the schema alone cannot say (exactly one of
    two bounds); ``cases(part)`` lists the cases a part names (each must be a ``[[case]]``),
    ``cases_key`` the field an unknown case is reported on. A name already taken by another
    module is refused, naming both.
    """
    if not name.isidentifier():
        raise ModelgenError(f"claim type {name!r}: the name must be an identifier")
    if "text" not in schema or not schema["text"].required:
        raise ModelgenError(f"claim type {name!r}: its schema needs a required 'text' field")
    if name == "states":
        raise ModelgenError("claim type 'states': the name is [claims]' own key")
    module = getattr(judge, "__module__", "?")
    other = _TYPES.get(name)
    if other is not None and other.judge.__module__ != module:
        raise ModelgenError(
            f"claim type {name!r} is registered twice ({other.judge.__module__} and {module})"
        )
    entry = ClaimType(name, dict(schema), judge, check, cases, cases_key, campaign)
    _TYPES[name] = entry
    return entry


# a plug-in file that registers only claim types is a plug-in (modelgen.plugins)
PLUGIN_REGISTRIES.append(lambda module: any(t.judge.__module__ == module for t in _TYPES.values()))


def claim_types() -> dict[str, ClaimType]:
    """Every registered claim type (built-in ones first, then plug-ins'), by name."""
    return dict(_TYPES)


def claim_type(name: str) -> ClaimType:
    """The claim type ``name``; a ModelgenError listing the known ones."""
    if name not in _TYPES:
        raise ModelgenError(f"unknown claim type {name!r} (known: {', '.join(_TYPES)})")
    return _TYPES[name]


def parse_claims(lists: dict[str, Any], cases: set[str]) -> dict[str, list[dict]]:
    """The claim lists of a ``[claims]`` table (every key but ``states``), each part validated
    through its type's schema and check, every case it names one of ``cases``; a registered
    type the scenario does not use is an empty list."""
    for key in lists:
        if key not in _TYPES:
            known = ", ".join(["states", *_TYPES])
            raise SchemaError(f"[claims] {key}", f"unknown key (known: {known})")
    out: dict[str, list[dict]] = {}
    for name, kind in _TYPES.items():
        parts = lists.get(name, [])
        if not isinstance(parts, list):
            raise SchemaError(f"[claims] {name}", "expected a list of tables")
        out[name] = [_part(kind, part, f"[claims] {name}[{k + 1}]", cases)
                     for k, part in enumerate(parts)]  # fmt: skip
    return out


def _part(kind: ClaimType, part: Any, where: str, cases: set[str]) -> dict:
    claim = validate_table(part, kind.schema, where)
    if kind.check is not None:
        kind.check(claim, where)
    for c in kind.cases(claim):
        if c not in cases:
            raise SchemaError(f"{where} {kind.cases_key}", f"no case {c!r}")
    return claim


def exactly_one(claim: dict, where: str, first: str, second: str) -> None:
    """A SchemaError unless exactly one of the fields ``first`` and ``second`` is given."""
    if (claim[first] is None) == (claim[second] is None):
        raise SchemaError(where, f"give exactly one of {first} and {second}")
