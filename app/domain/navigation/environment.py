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


def step_one(
    world: World, position: tuple[float, float], action: int, t: int, reward: Reward, departure: float, elapsed: float = 0.0
) -> tuple[float, ...]:
    """One vessel, one step (step index ``t`` of a voyage from ``departure`` s, ``elapsed`` s into it when the
    vessel chooses speeds): (x', y', reward, effort, blocked, reached, done)."""
    t0 = world.check_departure(departure)
    a = world.arrays
    now = k.step_start(a.params, t0, int(t), float(elapsed))
    return tuple(k.env_step_at(a, float(position[0]), float(position[1]), int(action), int(t), now, reward.kernel_code))


class VectorEnv:
    """``num_envs`` vessels in one world, each with its own episode clock and departure time ``t0`` s.

    Random resets draw the departure uniformly in ``departure_window`` (default: the field's first time).
    """

    def __init__(
        self,
        world: World,
        num_envs: int,
        reward: Reward = Reward.ENERGY,
        seed: int = 0,
        departure_window: tuple[float, float] | None = None,
    ) -> None:
        self.world = world
        self.num_envs = num_envs
        self.reward = reward
        self._rng = k.seed_state(seed)
        self.positions = np.zeros((num_envs, 2))
        self.t = np.zeros(num_envs, dtype=np.int64)
        self.elapsed = np.zeros(num_envs)
        """Seconds since each vessel departed (the clock of a vessel that chooses its speed per step)."""
        self.window = departure_window or (world.start_time, world.start_time)
        self.t0 = np.full(num_envs, float(self.window[0]))
        self._out = (
            np.zeros((num_envs, 2)),
            np.zeros(num_envs),
            np.zeros(num_envs),
            np.zeros(num_envs, dtype=np.bool_),
            np.zeros(num_envs, dtype=np.bool_),
            np.zeros(num_envs, dtype=np.bool_),
        )

    def reset(self) -> FloatArray:
        """Start every vessel at a random free start and departure (training's episodes)."""
        return self.reset_done(np.ones(self.num_envs, dtype=bool))

    def place(self, positions: FloatArray, departure: float) -> FloatArray:
        """Start every vessel at ``positions`` (n, 2) departing at ``departure`` s (a rollout's starts)."""
        self.positions[:] = positions
        self.t[:] = 0
        self.elapsed[:] = 0.0
        self.t0[:] = self.world.check_departure(departure)
        return self.positions.copy()

    def reset_done(self, mask: NDArray[np.bool_]) -> FloatArray:
        """New random starts for the vessels in ``mask``; returns all current positions."""
        a = self.world.arrays
        lo, hi = self.window
        for n in np.flatnonzero(mask):
            self.positions[n] = k.sample_start(a, self._rng)
            self.t[n] = 0
            self.elapsed[n] = 0.0
            self.t0[n] = lo if hi <= lo else lo + k.rng_next(self._rng) * (hi - lo)
        return self.positions.copy()

    @property
    def now(self) -> FloatArray:
        """Each vessel's current time (s)."""
        if len(self.world.vessel.speed_set) > 1:
            return self.t0 + self.elapsed
        return self.t0 + self.t * self.world.vessel.dt

    def step(self, actions: NDArray[np.int64]) -> StepResult:
        a = self.world.arrays
        xy, rew, eff, blk, rch, done = self._out
        actions = np.asarray(actions, dtype=np.int64)
        k.vec_step(a, self.positions, actions, self.t, self.t0, self.elapsed, self.reward.kernel_code, xy, rew, eff, blk, rch, done)
        self.positions[:] = xy
        self.t += 1
        return StepResult(xy.copy(), rew.copy(), eff.copy(), blk.copy(), rch.copy(), done.copy())
