"""DQN / Dueling DQN hyperparameters, importable without torch (the API and CLI validate them cheaply)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from app.domain.errors import InvalidInput
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World


@dataclass(frozen=True)
class DQNConfig:
    """Paper IV hyperparameters for DQN / Dueling DQN, plus the batching choices."""

    hidden: int = 64
    """Neurons per hidden layer."""
    n_hidden: int = 2
    """Hidden layers."""
    lr: float = 1e-3
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount factor."""
    batch_size: int = 128
    """Minibatch size."""
    buffer_size: int = 100_000
    """Replay buffer capacity (transitions)."""
    tau: float = 0.001
    """Soft target update rate, applied every ``target_every`` environment steps."""
    target_every: int = 5
    """The paper's C, counted in environment steps (it takes one gradient step per env step).

    With ``num_envs`` vessels per gradient step, each update stands for ``num_envs /
    updates_per_step`` environment steps, so it applies the compounded rate
    ``1 - (1 - tau) ** (num_envs / (updates_per_step * target_every))``: the target network
    tracks the online one at the paper's pace per environment step.
    """
    epsilon: float = 0.1
    """Exploration rate (epsilon-greedy)."""
    num_envs: int = 32
    """Vessels stepped together per iteration."""
    updates_per_step: int = 1
    """Gradient steps per batched environment step."""
    learning_starts: int = 1_000
    """Transitions collected before the first update."""
    reward_scale: float | None = None
    """Rewards are multiplied by this for the network; None = ``auto_reward_scale`` (0.01 on the paper's scenarios)."""
    double: bool = False
    """Use the online network to pick the next action (Double DQN)."""
    huber: bool = True
    """Huber loss (robust to the large blocked-step and timeout penalties) instead of eq. 7's square."""
    grad_clip: float = 10.0
    """Gradient norm clip."""
    threads: int = 0
    """Torch intra-op threads for this run; 0 keeps torch's default (one per core)."""
    checkpoint_every_s: float = 60.0
    """Seconds between checkpoints when the run has a checkpoint store (and on SIGTERM)."""

    def __post_init__(self) -> None:
        positive = ("hidden", "n_hidden", "lr", "batch_size", "buffer_size", "tau", "target_every", "num_envs", "updates_per_step")
        for name in positive:
            if not getattr(self, name) > 0:
                raise InvalidInput(f"hyperparameters.{name}", "must be positive")
        if not (0 < self.gamma <= 1):
            raise InvalidInput("hyperparameters.gamma", "must be in (0, 1]")
        if not (0 <= self.epsilon <= 1):
            raise InvalidInput("hyperparameters.epsilon", "must be in [0, 1]")
        if self.reward_scale is not None and not self.reward_scale > 0:
            raise InvalidInput("hyperparameters.reward_scale", "must be positive (or null for automatic)")
        if self.threads < 0:
            raise InvalidInput("hyperparameters.threads", "must be 0 (torch's default) or a positive count")
        if not self.checkpoint_every_s > 0:
            raise InvalidInput("hyperparameters.checkpoint_every_s", "must be positive")
        if self.tau > 1:
            raise InvalidInput("hyperparameters.tau", "must be at most 1")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def auto_reward_scale(world: World, reward: Reward) -> float:
    """Bring a problem's rewards to the paper scenarios' scale, where 0.01 keeps Q-values near 1.

    The energy reward is in effort units: one still-water step costs ``kappa V^beta dt`` (3 on
    the paper's 3 m steps at 1 m/s, about 16,700 on a 1/12 degree CMEMS region). The ``lan``
    reward is in meters of distance to the goal, so it scales with the step length (3 m there).
    """
    v = world.vessel
    if reward is Reward.ENERGY:
        return 0.03 / (v.kappa * v.speed**v.beta * v.dt)
    return 0.03 / v.step_length
