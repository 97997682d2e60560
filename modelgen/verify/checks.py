"""The verifier's unit of result: a check with a stable identifier."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Check"]


@dataclass
class Check:
    """One verification result: a stable identifier (``<scenario>/<case>/tracks``; tests
    and the JSON report key on it), its prose title, the verdict and the detail."""

    id: str
    name: str
    passed: bool
    detail: str

    def to_dict(self) -> dict[str, Any]:
        """The JSON form ``{"id", "name", "passed", "detail"}`` of the report's checks."""
        return {
            "id": self.id,
            "name": self.name,
            "passed": bool(self.passed),
            "detail": self.detail,
        }
