"""SARSA and Q-learning (paper eqs. 5-6) on a grid discretisation of the position (and time).

The whole episode loop is compiled; the two methods differ in one line, the TD target. On a
time-varying field the state gains a time-bin axis (``time_bins`` bins over the departure
window plus one episode), and every episode departs at a random time in the window.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from app.domain.algorithms.policy import TabularPolicy
from app.domain.algorithms.progress import EpisodeLog, ProgressCallback, TrainResult
from app.domain.errors import InvalidInput
from app.domain.navigation import kernels as k
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World

CHUNK_EPISODES = 500
"""Episodes per compiled call at most: the progress reports of short episodes stay as frequent as they were."""
CHUNK_STEPS = 100_000
"""Vessel steps one compiled call may take (episodes x ``max_steps``) between two progress reports (where
progress is written and a cancel heard): 500 episodes of ``max_steps`` 20,000 were 10M steps, tens of seconds."""


def chunk_episodes(max_steps: int) -> int:
    """Episodes per compiled call: 500 at the default 200 steps and for shorter episodes (as always), fewer
    for longer ones (same results)."""
    return max(1, min(CHUNK_EPISODES, CHUNK_STEPS // max(1, max_steps)))


@dataclass(frozen=True)
class TabularConfig:
    """Paper IV hyperparameters for the tabular methods."""

    grid_x: int = 35
    """Cells along x of the state discretisation."""
    grid_y: int = 35
    """Cells along y."""
    alpha: float = 0.5
    """Learning rate."""
    gamma: float = 0.99
    """Discount factor."""
    epsilon: float = 0.1
    """Exploration rate of the epsilon-greedy behaviour policy."""
    time_bins: int = 1
    """Bins of the time axis of the state (1: position only; more only matter on time-varying fields)."""

    def __post_init__(self) -> None:
        if not (2 <= self.grid_x <= 1000 and 2 <= self.grid_y <= 1000):
            raise InvalidInput("hyperparameters.grid_x", "grid sizes must be between 2 and 1000")
        if not 1 <= self.time_bins <= 256:
            raise InvalidInput("hyperparameters.time_bins", "must be between 1 and 256")
        for name, lo, hi in (("alpha", 0, 1), ("gamma", 0, 1), ("epsilon", 0, 1)):
            value = getattr(self, name)
            if not (lo < value <= hi) and not (name == "epsilon" and value == 0):
                raise InvalidInput(f"hyperparameters.{name}", f"must be in ({lo}, {hi}]")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@njit(cache=True, nogil=True, inline="always")
def _choose(q, s, epsilon, rng):  # type: ignore[no-untyped-def]
    """Epsilon-greedy; ties go to the lowest heading index."""
    if k.rng_next(rng) < epsilon:
        return min(int(k.rng_next(rng) * q.shape[1]), q.shape[1] - 1)
    best = 0
    for a in range(1, q.shape[1]):
        if q[s, a] > q[s, best]:
            best = a
    return best


@njit(cache=True, nogil=True, inline="always")
def _row_max(q, s):  # type: ignore[no-untyped-def]
    """max_a q[s, a] without a row view."""
    best = q[s, 0]
    for a in range(1, q.shape[1]):
        if q[s, a] > best:
            best = q[s, a]
    return best


@njit(cache=True, nogil=True, **k.NO_REFCOUNT)
def _run_episodes(
    w,
    q,
    nxc,
    nyc,
    bins,
    window_start,
    window_length,
    alpha,
    gamma,
    epsilon,
    sarsa,
    reward_kind,
    rng,
    returns,
    reached,
    steps,
    first,
    count,
):  # type: ignore[no-untyped-def]
    """``count`` episodes from random starts, departing at random in [window_start, window_start + window_length] s;
    ``bins`` the state's ``TimeBins``."""
    params = w.params
    max_steps = int(params[k.P_MAX_STEPS])
    for e in range(first, first + count):
        x, y = k.sample_start(w, rng)
        t0 = window_start + (k.rng_next(rng) * window_length if window_length > 0.0 else 0.0)
        s = k.state_index(params, bins, nxc, nyc, x, y, t0)
        a = _choose(q, s, epsilon, rng)
        total = 0.0
        n = 0
        hit = False
        elapsed = 0.0
        for t in range(max_steps):
            x2, y2, r, _effort, _blocked, rch, done = k.env_step_at(w, x, y, a, t, k.step_start(params, t0, t, elapsed), reward_kind)
            elapsed += k.action_seconds(w, a)
            s2 = k.state_index(params, bins, nxc, nyc, x2, y2, k.step_start(params, t0, t + 1, elapsed))
            a2 = _choose(q, s2, epsilon, rng)
            if done:
                td_target = r
            elif sarsa:
                td_target = r + gamma * q[s2, a2]  # eq. (5): the action actually taken next
            else:
                td_target = r + gamma * _row_max(q, s2)  # eq. (6): the greedy action
            q[s, a] += alpha * (td_target - q[s, a])
            total += r
            n += 1
            if done:
                hit = rch
                break
            x, y, s, a = x2, y2, s2, a2
        returns[e] = total
        reached[e] = hit
        steps[e] = n


def departure_span(world: World, departure_window: tuple[float, float] | None) -> tuple[float, float]:
    """(first departure, window length) s of training episodes: the window, or the field's first time alone."""
    lo, hi = departure_window or (world.start_time, world.start_time)
    return lo, hi - lo


def time_bins(world: World, count: int, departure_window: tuple[float, float] | None) -> k.TimeBins:
    """The time axis of a tabular state: ``count`` bins over the departure window plus one full episode."""
    lo, length = departure_span(world, departure_window)
    span = length + world.max_steps * world.vessel.longest_dt
    return k.TimeBins(lo, span / count, count)


def train_tabular(
    world: World,
    reward: Reward,
    episodes: int,
    seed: int,
    sarsa: bool,
    config: TabularConfig | None = None,
    callback: ProgressCallback | None = None,
    departure_window: tuple[float, float] | None = None,
) -> TrainResult:
    """Train SARSA (``sarsa=True``) or Q-learning from random starts (and departures in the window); seeded."""
    cfg = config or TabularConfig()
    a = world.arrays
    bins = time_bins(world, cfg.time_bins, departure_window)
    window_start, window_length = departure_span(world, departure_window)
    q = np.zeros((cfg.time_bins * cfg.grid_y * cfg.grid_x, world.n_actions))
    rng = k.seed_state(seed)
    log = EpisodeLog(episodes)
    start = time.perf_counter()
    while log.done < episodes:
        count = min(chunk_episodes(world.max_steps), episodes - log.done)
        _run_episodes(
            a,
            q,
            cfg.grid_x,
            cfg.grid_y,
            bins,
            window_start,
            window_length,
            cfg.alpha,
            cfg.gamma,
            cfg.epsilon,
            sarsa,
            reward.kernel_code,
            rng,
            log.returns,
            log.reached,
            log.steps,
            log.done,
            count,
        )
        log.done += count
        log.report(callback)
    meta: dict[str, object] = {"algorithm": "sarsa" if sarsa else "qlearning", "reward": reward.value, "hyperparameters": cfg.to_dict()}
    if cfg.time_bins > 1:
        meta["time_bins"] = {"origin": float(bins.origin), "width": float(bins.width)}
        policy = TabularPolicy(q.reshape(cfg.time_bins, cfg.grid_y, cfg.grid_x, world.n_actions), world.bounds, meta)
    else:
        policy = TabularPolicy(q.reshape(cfg.grid_y, cfg.grid_x, world.n_actions), world.bounds, meta)
    return TrainResult(policy, log, time.perf_counter() - start)
