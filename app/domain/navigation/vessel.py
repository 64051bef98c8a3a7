"""The holonomic vessel of paper III-A: 16 headings, fixed step length and ground speed."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.domain.errors import InvalidInput
from app.domain.fields.base import FloatArray

N_HEADINGS = 16


def headings(n: int = N_HEADINGS) -> FloatArray:
    """Unit vectors (n, 2) of ``theta_k = 2 pi k / n``."""
    theta = 2 * np.pi * np.arange(n) / n
    return np.column_stack([np.cos(theta), np.sin(theta)])


@dataclass(frozen=True)
class Vessel:
    """Ground ``speed`` m/s, ``step_length`` m per action, drag model ``kappa``, ``beta``.

    A step lasts ``dt = step_length / speed`` s; the thrust is ``v_still = v_net - v_f``.
    """

    speed: float = 1.0
    step_length: float = 3.0
    kappa: float = 1.0
    beta: float = 2.0

    def __post_init__(self) -> None:
        for name in ("speed", "step_length", "kappa", "beta"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise InvalidInput(f"vessel.{name}", "must be a positive finite number")

    @property
    def dt(self) -> float:
        return self.step_length / self.speed

    def to_dict(self) -> dict[str, float]:
        return {"speed": self.speed, "step_length": self.step_length, "kappa": self.kappa, "beta": self.beta}


def default_step_length(shorter_side: float) -> float:
    """3 % of the workspace's shorter side: the paper's 3 m on 120 x 100 m (SPEC 1)."""
    return 0.03 * shorter_side
