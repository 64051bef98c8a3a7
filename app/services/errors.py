"""Service errors, beside the domain's (``app.domain.errors``):

FlowRouteError
├── InvalidInput   (domain) a value cannot be used -> 422
├── NotFound       no such field, job or batch -> 404
└── Conflict       the resource is not in a state that allows the request -> 409
"""

from __future__ import annotations

from app.domain.errors import FlowRouteError


class NotFound(FlowRouteError):
    """No ``kind`` with this id exists."""

    def __init__(self, kind: str, ident: str) -> None:
        super().__init__(f"{kind} {ident!r} not found")
        self.kind = kind
        self.ident = ident


class Conflict(FlowRouteError):
    """The request is valid but the resource's state forbids it (e.g. paths of an unfinished job)."""
