"""The vectorised environment: many vessels stepped at once (leading axis = vessels).

Like Gymnasium's vector environments, arrays carry a leading ``num_envs`` axis and resets are
explicit: ``step`` returns the true next positions, ``reset_done`` draws new starts for the
vessels whose episode ended.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.domain.fields.base import FloatArray
from app.domain.navigation import kernels as k
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World


@dataclass(frozen=True)
class StepResult:
    """Outcome of one step for every vessel; ``done = reached | timeout``."""

    positions: FloatArray  # (n, 2) m
    rewards: FloatArray  # (n,)
    efforts: FloatArray  # (n,) effort of the step (SPEC 1)
    blocked: NDArray[np.bool_]
    reached: NDArray[np.bool_]
    done: NDArray[np.bool_]


def step_one(world: World, position: tuple[float, float], action: int, t: int, reward: Reward) -> tuple[float, ...]:
    """One vessel, one step: (x', y', reward, effort, blocked, reached, done). For clarity and tests."""
    a = world.arrays
    return tuple(k.env_step(*a, float(position[0]), float(position[1]), int(action), int(t), reward.kernel_code))


class VectorEnv:
    """``num_envs`` vessels in one world, each with its own episode clock."""

    def __init__(self, world: World, num_envs: int, reward: Reward = Reward.ENERGY, seed: int = 0) -> None:
        self.world = world
        self.num_envs = num_envs
        self.reward = reward
        self._rng = k.seed_state(seed)
        self.positions = np.zeros((num_envs, 2))
        self.t = np.zeros(num_envs, dtype=np.int64)
        self._out = (
            np.zeros((num_envs, 2)),
            np.zeros(num_envs),
            np.zeros(num_envs),
            np.zeros(num_envs, dtype=np.bool_),
            np.zeros(num_envs, dtype=np.bool_),
            np.zeros(num_envs, dtype=np.bool_),
        )

    def reset(self, positions: FloatArray | None = None) -> FloatArray:
        """Start every vessel at ``positions`` (n, 2), or at random free starts."""
        if positions is None:
            self.reset_done(np.ones(self.num_envs, dtype=bool))
        else:
            self.positions[:] = positions
            self.t[:] = 0
        return self.positions.copy()

    def reset_done(self, mask: NDArray[np.bool_]) -> FloatArray:
        """New random starts for the vessels in ``mask``; returns all current positions."""
        a = self.world.arrays
        for n in np.flatnonzero(mask):
            self.positions[n] = k.sample_start(a.obst, a.ogeom, a.params, self._rng)
            self.t[n] = 0
        return self.positions.copy()

    def step(self, actions: NDArray[np.int64]) -> StepResult:
        a = self.world.arrays
        xy, rew, eff, blk, rch, done = self._out
        k.vec_step(*a, self.positions, np.asarray(actions, dtype=np.int64), self.t, self.reward.kernel_code, xy, rew, eff, blk, rch, done)
        self.positions[:] = xy
        self.t += 1
        return StepResult(xy.copy(), rew.copy(), eff.copy(), blk.copy(), rch.copy(), done.copy())
