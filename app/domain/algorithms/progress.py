"""Training progress, the callback that reports it (and may cancel), and a run's outcome."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.domain.errors import Cancelled


@dataclass(frozen=True)
class Progress:
    """A snapshot sent to the callback between chunks of episodes."""

    episodes_done: int
    episodes_total: int
    env_steps: int
    smoothed_return: float
    goal_rate: float
    wall_seconds: float


ProgressCallback = Callable[[Progress], bool | None]
"""Called every chunk of episodes; return ``False`` to cancel (raises ``Cancelled``)."""


def smooth(values: NDArray[np.float64], window: int = 100) -> NDArray[np.float64]:
    """Trailing moving average (the first values average what exists so far)."""
    if values.size == 0:
        return values.astype(np.float64)
    c = np.cumsum(np.insert(values.astype(np.float64), 0, 0.0))
    idx = np.arange(1, values.size + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


@dataclass
class EpisodeLog:
    """Per-episode records of a training run, filled chunk by chunk."""

    episodes: int
    returns: NDArray[np.float64] = field(init=False)
    reached: NDArray[np.bool_] = field(init=False)
    steps: NDArray[np.int64] = field(init=False)
    done: int = 0
    started: float = field(default_factory=time.perf_counter)

    def __post_init__(self) -> None:
        self.returns = np.zeros(self.episodes)
        self.reached = np.zeros(self.episodes, dtype=bool)
        self.steps = np.zeros(self.episodes, dtype=np.int64)

    @property
    def env_steps(self) -> int:
        return int(self.steps[: self.done].sum())

    def report(self, callback: ProgressCallback | None) -> None:
        """Send progress to ``callback``; raise ``Cancelled`` if it says stop."""
        if callback is None:
            return
        recent = slice(max(0, self.done - 100), self.done)
        progress = Progress(
            episodes_done=self.done,
            episodes_total=self.episodes,
            env_steps=self.env_steps,
            smoothed_return=float(self.returns[recent].mean()) if self.done else 0.0,
            goal_rate=float(self.reached[recent].mean()) if self.done else 0.0,
            wall_seconds=time.perf_counter() - self.started,
        )
        if callback(progress) is False:
            raise Cancelled(f"cancelled after {self.done} of {self.episodes} episodes")


@dataclass
class TrainResult:
    """What a training run produced: the policy and its learning record."""

    policy: Any
    log: EpisodeLog
    wall_seconds: float

    @property
    def final_return(self) -> float:
        """Mean return over the last 10 % of episodes (at least one)."""
        n = max(1, self.log.episodes // 10)
        return float(self.log.returns[-n:].mean())

    @property
    def goal_rate(self) -> float:
        """Share of the last 10 % of episodes that reached the goal."""
        n = max(1, self.log.episodes // 10)
        return float(self.log.reached[-n:].mean())
