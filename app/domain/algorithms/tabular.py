"""SARSA and Q-learning (paper eqs. 5-6) on a grid discretisation of the position.

The whole episode loop is compiled; the two methods differ in one line, the TD target.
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

CHUNK_EPISODES = 500  # episodes per compiled call, between progress reports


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

    def __post_init__(self) -> None:
        if not (2 <= self.grid_x <= 1000 and 2 <= self.grid_y <= 1000):
            raise InvalidInput("hyperparameters.grid_x", "grid sizes must be between 2 and 1000")
        for name, lo, hi in (("alpha", 0, 1), ("gamma", 0, 1), ("epsilon", 0, 1)):
            value = getattr(self, name)
            if not (lo < value <= hi) and not (name == "epsilon" and value == 0):
                raise InvalidInput(f"hyperparameters.{name}", f"must be in ({lo}, {hi}]")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@njit(cache=True, inline="always")
def _choose(q, s, epsilon, rng):  # type: ignore[no-untyped-def]
    """Epsilon-greedy; ties go to the lowest heading index."""
    if k.rng_next(rng) < epsilon:
        return min(int(k.rng_next(rng) * q.shape[1]), q.shape[1] - 1)
    best = 0
    for a in range(1, q.shape[1]):
        if q[s, a] > q[s, best]:
            best = a
    return best


@njit(cache=True)
def _run_episodes(
    vort,
    grid,
    ggeom,
    obst,
    ogeom,
    params,
    dirs,
    q,
    nxc,
    nyc,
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
    max_steps = int(params[k.P_MAX_STEPS])
    for e in range(first, first + count):
        x, y = k.sample_start(obst, ogeom, params, rng)
        s = k.grid_cell(params, nxc, nyc, x, y)
        a = _choose(q, s, epsilon, rng)
        total = 0.0
        n = 0
        hit = False
        for t in range(max_steps):
            x2, y2, r, _effort, _blocked, rch, done = k.env_step(vort, grid, ggeom, obst, ogeom, params, dirs, x, y, a, t, reward_kind)
            s2 = k.grid_cell(params, nxc, nyc, x2, y2)
            a2 = _choose(q, s2, epsilon, rng)
            if done:
                td_target = r
            elif sarsa:
                td_target = r + gamma * q[s2, a2]  # eq. (5): the action actually taken next
            else:
                td_target = r + gamma * np.max(q[s2])  # eq. (6): the greedy action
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


def train_tabular(
    world: World,
    reward: Reward,
    episodes: int,
    seed: int,
    sarsa: bool,
    config: TabularConfig | None = None,
    callback: ProgressCallback | None = None,
) -> TrainResult:
    """Train SARSA (``sarsa=True``) or Q-learning from random starts; seeded and reproducible."""
    cfg = config or TabularConfig()
    a = world.arrays
    q = np.zeros((cfg.grid_y * cfg.grid_x, 16))
    rng = k.seed_state(seed)
    log = EpisodeLog(episodes)
    start = time.perf_counter()
    while log.done < episodes:
        count = min(CHUNK_EPISODES, episodes - log.done)
        _run_episodes(
            *a,
            q,
            cfg.grid_x,
            cfg.grid_y,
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
    meta = {"algorithm": "sarsa" if sarsa else "qlearning", "reward": reward.value, "hyperparameters": cfg.to_dict()}
    policy = TabularPolicy(q.reshape(cfg.grid_y, cfg.grid_x, 16), world.bounds, meta)
    return TrainResult(policy, log, time.perf_counter() - start)
