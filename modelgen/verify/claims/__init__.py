"""Claim types by registry: one module per type (settling, metric, compare, robustness).

Importing this package registers the built-in types and the ``[claims]`` parser with the
scenario format, so a scenario's claim parts are validated through their types' schemas.
A plug-in file (``--plugin``) registers its own with :func:`register_claim`.
"""

import importlib

from modelgen.controllers.scenario import register_claims_parser
from modelgen.verify.claims.registry import (
    ClaimEvidence,
    ClaimType,
    claim_type,
    claim_types,
    parse_claims,
    register_claim,
)
from modelgen.verify.claims.settling import ABOUT_FACTOR
from modelgen.verify.claims.verdict import (
    campaign_parts,
    claim_verdict,
    judged_parts,
    never_metrics,
)

__all__ = [
    "ABOUT_FACTOR",
    "ClaimEvidence",
    "ClaimType",
    "campaign_parts",
    "claim_type",
    "claim_types",
    "claim_verdict",
    "judged_parts",
    "never_metrics",
    "parse_claims",
    "register_claim",
    "BUILT_IN",
]

#: The built-in claim types, in the order a verdict reads them (plug-ins' come after).
BUILT_IN = ("settling", "metric", "compare", "robustness")
for _name in BUILT_IN:
    importlib.import_module(f"{__name__}.{_name}")
register_claims_parser(parse_claims)
