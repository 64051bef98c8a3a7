"""The navigation problem as a Gymnasium environment, registered as ``flowroute/Navigation-v0``.

Importing this module registers the id, so researchers can plug their own learners in::

    import gymnasium
    import app.domain.gym_env  # noqa: F401  (registers flowroute/Navigation-v0)

    env = gymnasium.make("flowroute/Navigation-v0", scenario="scenarios/paper-exp1.json", reward="energy")
    envs = gymnasium.make_vec("flowroute/Navigation-v0", num_envs=64, scenario=...)  # batched, not 64 copies

(``gymnasium.make("app.domain.gym_env:flowroute/Navigation-v0", ...)`` imports it for you.)
Nothing else in the app imports this module, so Gymnasium is only loaded by those who want it.

Observation: the position (x, y) in meters of the local frame, optionally followed by the
locally sensed flow (u, v) in m/s at the vessel's time (``observe_flow=True``), and on a
time-varying field by the vessel's time in s since the field's first time (``observe_time``,
on by default there). Episodes depart at uniformly random times in ``departure_window`` (field
s; default the field's first time); ``reset(options={"departure": t})`` fixes it. Actions: the 16 headings of
SPEC 1, times the vessel's ``speeds`` when it chooses among several (``World.actions``: heading ``a % 16``
at speed ``speeds[a // 16]``). Rewards: ``energy`` or ``lan`` (SPEC 1). ``info`` carries the step's ``effort`` and
``blocked``. An episode terminates on reaching the goal and is truncated after the
scenario's ``max_steps``. The dynamics are the compiled kernels of ``navigation``: the single
env calls ``step_one``, the vector env wraps one batched ``VectorEnv``.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from app.domain.errors import InvalidInput
from app.domain.experiments import Scenario, load_scenario
from app.domain.fields.base import FloatArray
from app.domain.navigation import kernels
from app.domain.navigation.environment import VectorEnv, step_one
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World

ENV_ID = "flowroute/Navigation-v0"

ScenarioLike = Scenario | str | PathLike[str]


def _scenario(scenario: ScenarioLike) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else load_scenario(Path(scenario))


def _reward(reward: Reward | str) -> Reward:
    return reward if isinstance(reward, Reward) else Reward.parse(reward)


def _window(world: World, departure_window: tuple[float, float] | None) -> tuple[float, float]:
    """The departure window (field s), checked; a single time when none is given."""
    lo, hi = departure_window or (world.start_time, world.start_time)
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
        raise InvalidInput("departure_window", "must be [start, end] with start <= end, both finite")
    return float(lo), float(hi)


def _observation_space(world: World, observe_flow: bool, times: tuple[float, float] | None) -> spaces.Box:
    """Position within the workspace; flow components within +-2 V_fm; ``times`` the time's range (s), if observed.

    V_fm is the maximum over a fine sample (SPEC 1), so the true maximum may exceed it by a
    hair; twice it (the bound ``r_obs`` also uses) leaves ample room.
    """
    b = world.bounds
    flow = 2.0 * world.v_fm
    low = [b.x_min, b.y_min] + ([-flow, -flow] if observe_flow else []) + ([times[0]] if times else [])
    high = [b.x_max, b.y_max] + ([flow, flow] if observe_flow else []) + ([times[1]] if times else [])
    return spaces.Box(np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32)


def _time_range(world: World, window: tuple[float, float], observe_time: bool | None) -> tuple[float, float] | None:
    """The observed time's range, s since the field's first time: the window plus one episode (None: not observed)."""
    observed = (not world.flow.is_static) if observe_time is None else observe_time
    if not observed:
        return None
    t0 = world.start_time
    return window[0] - t0, window[1] - t0 + world.max_steps * world.vessel.longest_dt


def _departure(window: tuple[float, float], state: NDArray[np.uint64]) -> float:
    """A departure uniform in the window, drawn from a start sampler's state (none drawn for a single time)."""
    lo, hi = window
    return lo if hi <= lo else lo + kernels.rng_next(state) * (hi - lo)


def _kernel_seed(rng: np.random.Generator) -> NDArray[np.uint64]:
    """A start-sampler state drawn from Gymnasium's seeded generator (so ``reset(seed=)`` rules)."""
    return kernels.seed_state(int(rng.integers(2**63)))


def _observe(world: World, positions: FloatArray, times: FloatArray, observe_flow: bool, observe_time: bool) -> NDArray[np.float32]:
    """(n, 2) positions at (n,) times s -> (n, 2|3|4|5) observations."""
    parts = [positions]
    if observe_flow:
        flow = world.flow
        if flow.is_static:
            parts.append(flow.velocity(positions))
        else:
            parts.append(np.vstack([flow.velocity(p[None], float(t)) for p, t in zip(positions, times, strict=True)]))
    if observe_time:
        parts.append((np.asarray(times, dtype=np.float64) - world.start_time)[:, None])
    return np.hstack(parts).astype(np.float32)


class NavigationEnv(gymnasium.Env[NDArray[Any], np.int64]):
    """One vessel in a scenario's world (SPEC 1). ``reset(options={"start": [x, y], "departure": t})`` fixes the start and time."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium's class attribute)

    def __init__(
        self,
        scenario: ScenarioLike,
        reward: Reward | str = Reward.ENERGY,
        observe_flow: bool = False,
        observe_time: bool | None = None,
        departure_window: tuple[float, float] | None = None,
    ) -> None:
        self.scenario = _scenario(scenario)
        self.world = self.scenario.world
        self.reward = _reward(reward)
        self.observe_flow = observe_flow
        self.window = _window(self.world, departure_window)
        times = _time_range(self.world, self.window, observe_time)
        self.observe_time = times is not None
        self.observation_space = _observation_space(self.world, observe_flow, times)
        self.action_space = spaces.Discrete(self.world.n_actions)
        self.position = np.zeros(2)
        self.t = 0
        self.elapsed = 0.0
        """s since departure: the clock of a vessel that chooses its speed per step."""
        self.departure = self.window[0]
        self._starts: NDArray[np.uint64] | None = None

    def _obs(self) -> NDArray[np.float32]:
        now = np.array([kernels.step_start(self.world.arrays.params, self.departure, self.t, self.elapsed)])
        return _observe(self.world, self.position[None], now, self.observe_flow, self.observe_time)[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None or self._starts is None:
            self._starts = _kernel_seed(self.np_random)
        if options and "start" in options:
            start = np.asarray(options["start"], dtype=np.float64)
            self.world.check_free("start", start)
            self.position = start.reshape(2).copy()
        else:
            a = self.world.arrays
            self.position = np.array(kernels.sample_start(a, self._starts))
        if options and "departure" in options:
            self.departure = self.world.check_departure(float(options["departure"]))
        else:
            self.departure = _departure(self.window, self._starts)
        self.t = 0
        self.elapsed = 0.0
        return self._obs(), {}

    def step(self, action: int | np.integer[Any]) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise InvalidInput("action", f"must be an integer action (heading x speed) in [0, {self.world.n_actions}), got {action!r}")
        here = (float(self.position[0]), float(self.position[1]))
        x, y, reward, effort, blocked, reached, done = step_one(
            self.world, here, int(action), self.t, self.reward, self.departure, self.elapsed
        )
        self.position = np.array([x, y])
        self.t += 1
        self.elapsed += self.world.vessel.step_length / float(self.world.actions.speed[int(action)])
        info = {"effort": float(effort), "blocked": bool(blocked)}
        return self._obs(), float(reward), bool(reached), bool(done and not reached), info


class NavigationVectorEnv(gymnasium.vector.VectorEnv[NDArray[Any], NDArray[np.int64], NDArray[Any]]):
    """``num_envs`` vessels stepped together by one batched ``VectorEnv`` (next-step autoreset).

    Sub-env ``i`` behaves exactly like ``NavigationEnv`` reset with ``seed + i``: each keeps its
    own start-sampler state, so batched and single runs agree. After an episode ends, the next
    ``step`` ignores that env's action and returns its new start with reward 0 (Gymnasium's
    ``AutoresetMode.NEXT_STEP``). ``reset(options={"starts": (n, 2), "departure": t})`` fixes the
    starts (and their departure).
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int,
        scenario: ScenarioLike,
        reward: Reward | str = Reward.ENERGY,
        observe_flow: bool = False,
        observe_time: bool | None = None,
        departure_window: tuple[float, float] | None = None,
    ) -> None:
        if num_envs < 1:
            raise InvalidInput("num_envs", "must be at least 1")
        self.scenario = _scenario(scenario)
        self.world = self.scenario.world
        self.reward = _reward(reward)
        self.observe_flow = observe_flow
        self.num_envs = num_envs
        self.window = _window(self.world, departure_window)
        times = _time_range(self.world, self.window, observe_time)
        self.observe_time = times is not None
        self.single_observation_space = _observation_space(self.world, observe_flow, times)
        self.single_action_space = spaces.Discrete(self.world.n_actions)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.env = VectorEnv(self.world, num_envs, self.reward)
        self._starts: NDArray[np.uint64] | None = None  # (n, 1) one sampler state per sub-env
        self._autoreset = np.zeros(num_envs, dtype=bool)

    def _seed(self, seed: int | list[int | None] | None) -> None:
        seeds = [None if seed is None else seed + i for i in range(self.num_envs)] if not isinstance(seed, list) else seed
        if len(seeds) != self.num_envs:
            raise InvalidInput("seed", f"expected {self.num_envs} seeds, got {len(seeds)}")
        self._starts = np.vstack([_kernel_seed(seeding.np_random(s)[0]) for s in seeds])

    def _new_starts(self, mask: NDArray[np.bool_]) -> None:
        assert self._starts is not None
        a = self.world.arrays
        for n in np.flatnonzero(mask):
            self.env.positions[n] = kernels.sample_start(a, self._starts[n])
            self.env.t0[n] = _departure(self.window, self._starts[n])
        self.env.t[mask] = 0
        self.env.elapsed[mask] = 0.0

    def _obs(self) -> NDArray[np.float32]:
        return _observe(self.world, self.env.positions, self.env.now, self.observe_flow, self.observe_time)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        if seed is not None or self._starts is None:
            self._seed(seed)
        if options and "starts" in options:
            starts = np.asarray(options["starts"], dtype=np.float64).reshape(self.num_envs, 2)
            self.world.check_all_free("starts", starts)
            self.env.place(starts, float(options.get("departure", self.window[0])))
        else:
            self._new_starts(np.ones(self.num_envs, dtype=bool))
        self._autoreset[:] = False
        return self._obs(), {}

    def step(
        self, actions: NDArray[np.int64]
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        actions = np.asarray(actions)
        integral = actions.shape == (self.num_envs,) and np.issubdtype(actions.dtype, np.integer)
        n_actions = self.world.n_actions
        if not integral or np.any((actions < 0) | (actions >= n_actions)):
            raise InvalidInput("actions", f"must be {self.num_envs} integer actions (heading x speed) in [0, {n_actions})")
        restarting = self._autoreset.copy()
        # Restarting envs are stepped too (one kernel call), then overwritten with their new start.
        res = self.env.step(actions.astype(np.int64))
        self._new_starts(restarting)
        live = ~restarting
        terminated = res.reached & live
        truncated = res.done & ~res.reached & live
        self._autoreset = terminated | truncated
        info = {
            "effort": np.where(live, res.efforts, 0.0),
            "_effort": live,
            "blocked": res.blocked & live,
            "_blocked": live,
        }
        return self._obs(), np.where(live, res.rewards, 0.0), terminated, truncated, info


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point=f"{__name__}:NavigationEnv", vector_entry_point=f"{__name__}:NavigationVectorEnv")
