"""The domain's exception tree.

FlowRouteError
├── InvalidInput      a user-supplied value is unusable; names the field and the reason
├── Cancelled         a training run was stopped by its progress callback, or route work by its cancel flag
└── Interrupted       a training run stopped on SIGTERM (after saving its checkpoint, if it has a store)
"""

from __future__ import annotations

from enum import StrEnum
from typing import Self


class FlowRouteError(Exception):
    """Base of every error the domain raises on purpose."""


class InvalidInput(FlowRouteError):
    """A value given by the user cannot be used: ``field`` names it, ``reason`` says why."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class Cancelled(FlowRouteError):
    """Training was cancelled through its callback, or route work through its ``CancelFlag``, before it finished."""


class Interrupted(FlowRouteError):
    """The process was asked to stop (SIGTERM) during training; a retry resumes from the checkpoint."""


class Choice(StrEnum):
    """A closed set of names a user picks from (algorithm, reward, strategy, format): ``parse``
    turns an unknown name into an ``InvalidInput`` naming the field and every choice."""

    @classmethod
    def field_name(cls) -> str:
        return cls.__name__.lower()

    @classmethod
    def parse(cls, value: str) -> Self:
        try:
            return cls(value)
        except ValueError:
            choices = ", ".join(c.value for c in cls)
            raise InvalidInput(cls.field_name(), f"unknown {cls.field_name()} {value!r}; choose one of {choices}") from None
