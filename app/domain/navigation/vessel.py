"""The holonomic vessel of paper III-A: 16 headings, fixed step length, and one ground speed or a
set of them to choose from per step, within an optional through-water limit (SPEC 1)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from app.domain.errors import InvalidInput
from app.domain.fields.base import FloatArray

N_HEADINGS = 16
MAX_SPEEDS = 8
"""Ground speeds a vessel may choose from: they ride in the kernels' scalar parameters."""


def headings(n: int = N_HEADINGS) -> FloatArray:
    """Unit vectors (n, 2) of ``theta_k = 2 pi k / n``."""
    theta = 2 * np.pi * np.arange(n) / n
    return np.column_stack([np.cos(theta), np.sin(theta)])


class Actions(NamedTuple):
    """What each action index means: heading index ``k`` (``theta = 2 pi k / 16``) and ground speed m/s.

    Action ``a`` is heading ``a % 16`` at speed ``speeds[a // 16]``: with one speed the actions are the 16 headings.
    """

    heading: NDArray[np.int64]
    speed: FloatArray

    @property
    def n(self) -> int:
        return int(self.heading.shape[0])


@dataclass(frozen=True)
class Vessel:
    """Ground ``speed`` m/s, ``step_length`` m per action, drag model ``kappa``, ``beta``; optionally the
    ground ``speeds`` it may choose per step (default: ``speed`` alone) and ``max_through_water`` m/s.

    A step at speed ``v`` lasts ``step_length / v`` s; the thrust is ``v_still = v_net - v_f``, and a step
    is feasible only when ``||v_still|| <= max_through_water`` at every sample of its effort integral.
    """

    speed: float = 1.0
    step_length: float = 3.0
    kappa: float = 1.0
    beta: float = 2.0
    speeds: tuple[float, ...] = ()
    max_through_water: float | None = None

    def __post_init__(self) -> None:
        for name in ("speed", "step_length", "kappa", "beta"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise InvalidInput(f"vessel.{name}", "must be a positive finite number")
        if self.speeds:
            object.__setattr__(self, "speeds", tuple(float(v) for v in self.speeds))
            if len(self.speeds) > MAX_SPEEDS:
                raise InvalidInput("vessel.speeds", f"at most {MAX_SPEEDS} speeds")
            if not all(math.isfinite(v) and v > 0 for v in self.speeds):
                raise InvalidInput("vessel.speeds", "must be positive finite numbers")
            if len(set(self.speeds)) != len(self.speeds):
                raise InvalidInput("vessel.speeds", "must not repeat a speed")
            if self.speed not in self.speeds:
                raise InvalidInput("vessel.speed", "must be one of vessel.speeds")
        limit = self.max_through_water
        if limit is not None and (not math.isfinite(limit) or limit <= 0):
            raise InvalidInput("vessel.max_through_water", "must be a positive finite number (m/s)")

    @property
    def speed_set(self) -> tuple[float, ...]:
        """The ground speeds the vessel chooses from, in action order (``(speed,)`` without ``speeds``)."""
        return self.speeds or (self.speed,)

    @property
    def max_speed(self) -> float:
        return max(self.speed_set)

    @cached_property
    def actions(self) -> Actions:
        """Every action's heading and speed (headings x speeds; see ``Actions``)."""
        n = len(self.speed_set)
        return Actions(
            np.tile(np.arange(N_HEADINGS, dtype=np.int64), n), np.repeat(np.asarray(self.speed_set, dtype=np.float64), N_HEADINGS)
        )

    @property
    def n_actions(self) -> int:
        return N_HEADINGS * len(self.speed_set)

    @property
    def dt(self) -> float:
        """Seconds of a step at ``speed``."""
        return self.step_length / self.speed

    @property
    def longest_dt(self) -> float:
        """Seconds of a step at the slowest speed: what bounds an episode's duration."""
        return self.step_length / min(self.speed_set)

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"speed": self.speed, "step_length": self.step_length, "kappa": self.kappa, "beta": self.beta}
        if self.speeds:
            out["speeds"] = list(self.speeds)
        if self.max_through_water is not None:
            out["max_through_water"] = self.max_through_water
        return out


def default_step_length(shorter_side: float) -> float:
    """3 % of the workspace's shorter side: the paper's 3 m on 120 x 100 m (SPEC 1)."""
    return 0.03 * shorter_side
