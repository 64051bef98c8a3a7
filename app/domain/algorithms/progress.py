"""Training progress, the callback that reports it (and may cancel), and a run's outcome.

Speed is measured, not assumed: ``episodes_per_second`` and the environment steps per second
over the last ``RATE_WINDOW_S`` seconds of reports, and ``eta_seconds`` = the episodes left
times the mean length of the last ``RECENT_EPISODES`` episodes over that step rate. Episodes
shorten as a learner improves (200 steps each while it wanders, tens once it arrives), so an
ETA from the average episode rate since the start would overstate the time left many times over.
"""

from __future__ import annotations

import time
from collections import deque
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
    episodes_per_second: float | None
    """Episodes finished per second over the last ``RATE_WINDOW_S`` s (None before any time has passed)."""
    eta_seconds: float | None
    """Seconds left at the recent step rate and episode length (None until an episode has finished)."""


ProgressCallback = Callable[[Progress], bool | None]
"""Called every chunk of episodes; return ``False`` to cancel (raises ``Cancelled``)."""

RATE_WINDOW_S = 10.0
RECENT_EPISODES = 100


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
    marks: deque[tuple[float, int, int]] = field(init=False)
    """(time, episodes done, env steps) at recent reports, the oldest at most ``RATE_WINDOW_S`` before the latest but one."""

    def __post_init__(self) -> None:
        self.returns = np.zeros(self.episodes)
        self.reached = np.zeros(self.episodes, dtype=bool)
        self.steps = np.zeros(self.episodes, dtype=np.int64)
        self.marks = deque()

    def resume(self, state: dict[str, Any]) -> None:
        """Take a checkpoint's finished episodes (``done``, ``returns``, ``reached``, ``steps``) and measure
        speed from now on."""
        self.done = min(int(state["done"]), self.episodes)
        for name in ("returns", "reached", "steps"):
            getattr(self, name)[: self.done] = state[name][: self.done]
        self.measure_from_here()

    def measure_from_here(self) -> None:
        """Measure speed from now on: a resumed run's restored episodes took none of this run's time."""
        self.marks = deque([(time.perf_counter(), self.done, self.env_steps)])

    def rates(self, now: float) -> tuple[float | None, float | None]:
        """(episodes/s, seconds left) measured over the recent reports; records this one."""
        if not self.marks:
            self.marks.append((self.started, 0, 0))
        steps = self.env_steps
        self.marks.append((now, self.done, steps))
        while len(self.marks) > 2 and now - self.marks[1][0] >= RATE_WINDOW_S:
            self.marks.popleft()
        t0, done0, steps0 = self.marks[0]
        if now <= t0:
            return None, None
        episodes_per_second = (self.done - done0) / (now - t0)
        steps_per_second = (steps - steps0) / (now - t0)
        if self.done >= self.episodes:
            return episodes_per_second, 0.0
        if self.done == 0 or steps_per_second <= 0:
            return episodes_per_second, None
        recent_length = float(self.steps[max(0, self.done - RECENT_EPISODES) : self.done].mean())
        return episodes_per_second, (self.episodes - self.done) * recent_length / steps_per_second

    @property
    def env_steps(self) -> int:
        return int(self.steps[: self.done].sum())

    def report(self, callback: ProgressCallback | None) -> None:
        """Send progress to ``callback``; raise ``Cancelled`` if it says stop."""
        if callback is None:
            return
        recent = slice(max(0, self.done - RECENT_EPISODES), self.done)
        now = time.perf_counter()
        episodes_per_second, eta_seconds = self.rates(now)
        progress = Progress(
            episodes_done=self.done,
            episodes_total=self.episodes,
            env_steps=self.env_steps,
            smoothed_return=float(self.returns[recent].mean()) if self.done else 0.0,
            goal_rate=float(self.reached[recent].mean()) if self.done else 0.0,
            wall_seconds=now - self.started,
            episodes_per_second=episodes_per_second,
            eta_seconds=eta_seconds,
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
