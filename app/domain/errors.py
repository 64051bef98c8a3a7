"""The domain's exception tree.

FlowRouteError
├── InvalidInput      a user-supplied value is unusable; names the field and the reason
└── Cancelled         a training run was stopped by its progress callback
"""

from __future__ import annotations


class FlowRouteError(Exception):
    """Base of every error the domain raises on purpose."""


class InvalidInput(FlowRouteError):
    """A value given by the user cannot be used: ``field`` names it, ``reason`` says why."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class Cancelled(FlowRouteError):
    """Training was cancelled through its callback before it finished."""
