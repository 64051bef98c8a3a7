"""DQN / Dueling DQN hyperparameters, importable without torch (the API and CLI validate them cheaply)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from app.domain.errors import InvalidInput
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World


def check_positive(config: Any, names: tuple[str, ...]) -> None:
    """Each of ``names`` must be positive (422 naming the first that is not)."""
    for name in names:
        if not getattr(config, name) > 0:
            raise InvalidInput(f"hyperparameters.{name}", "must be positive")


def check_run_keys(config: Any) -> None:
    """The keys every network learner's run has: ``reward_scale``, ``threads``, ``checkpoint_every_s``."""
    if config.reward_scale is not None and not config.reward_scale > 0:
        raise InvalidInput("hyperparameters.reward_scale", "must be positive (or null for automatic)")
    if config.threads < 0:
        raise InvalidInput("hyperparameters.threads", "must be 0 (torch's default) or a positive count")
    if not config.checkpoint_every_s > 0:
        raise InvalidInput("hyperparameters.checkpoint_every_s", "must be positive")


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
        check_positive(self, positive)
        if not (0 < self.gamma <= 1):
            raise InvalidInput("hyperparameters.gamma", "must be in (0, 1]")
        if not (0 <= self.epsilon <= 1):
            raise InvalidInput("hyperparameters.epsilon", "must be in [0, 1]")
        check_run_keys(self)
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


@dataclass(frozen=True)
class PQNConfig:
    """PQN (parallelised Q-learning, Gallici et al. 2024): the DQN family's network, trained online.

    Many vessels step together; every ``rollout_steps`` batched steps their transitions give
    lambda-returns bootstrapped from the same network (no target network, no replay buffer),
    and ``epochs`` passes over them in ``minibatches`` take the gradient steps. LayerNorm in
    the hidden layers is what keeps such online targets stable.
    """

    hidden: int = 64
    """Neurons per hidden layer (the paper's DQN shape)."""
    n_hidden: int = 2
    """Hidden layers."""
    layer_norm: bool = True
    """LayerNorm after each hidden linear layer, before its ReLU."""
    dueling: bool = False
    """Dueling head (``V + A - mean A``) instead of a plain linear output."""
    lr: float = 1e-3
    """Adam learning rate."""
    lr_decay: bool = True
    """The learning rate falls linearly to 0 over the episodes.

    Measured on Exp 1 (20,000 episodes, seeds 0-9): mean effort_ratio 1.124 (per seed
    1.044-1.262) with the decay, 1.184 (1.055-1.430) at a constant rate.
    """
    gamma: float = 0.99
    """Discount factor."""
    td_lambda: float = 0.65
    """Lambda of the lambda-returns (0: one-step Q-learning targets, 1: Monte-Carlo returns)."""
    cut_traces: bool = True
    """Watkins's Q(lambda): a return stops following the rollout where it took an exploring action.

    Without the cut (Peng's Q(lambda), PQN's own choice) the targets mix in the epsilon-greedy
    behaviour's value. Measured on Exp 1 (20,000 episodes, seed 0, epsilon 0.1): routes at
    1.10-1.32 x the optimum without the cut (mean 1.26), 1.00-1.10 x with it (mean 1.06).
    """
    num_envs: int = 128
    """Vessels stepped together (one kernel call and one network pass per step)."""
    rollout_steps: int = 8
    """Batched steps per rollout, between updates."""
    epochs: int = 4
    """Passes over each rollout's transitions."""
    minibatches: int = 4
    """Minibatches per pass."""
    epsilon_start: float = 0.1
    """Exploration rate at the first episode.

    Default: the paper's constant 0.1. Measured on Exp 1 (20,000 episodes, seed 0): a decay from
    1.0 to 0.05 over the first quarter of the episodes gave routes at 1.11-1.34 x the optimum,
    the constant 0.1 at 1.00-1.10 x.
    """
    epsilon_end: float = 0.1
    """Exploration rate after the decay."""
    epsilon_decay: float = 0.25
    """Share of the episodes over which epsilon falls linearly from start to end."""
    reward_scale: float | None = None
    """Rewards are multiplied by this for the network; None = ``auto_reward_scale``."""
    huber: bool = True
    """Huber loss (robust to the large blocked-step and timeout penalties) instead of the squared error.

    Measured on Exp 1 (3,000 episodes, seed 0): with the squared error the goal rate rose and
    collapsed again (0.99, then 0.52); with Huber it stayed at 0.98-1.0 from episode 1,500 on.
    """
    grad_clip: float = 10.0
    """Gradient norm clip."""
    select_every: float = 0.02
    """Share of the episodes between greedy evaluations from ``select_from`` on; 0: the last network is the policy.

    Online targets keep moving the greedy routes until the last update: from ``select_from`` of the
    episodes on, every ``select_every`` of them (and at the end) the greedy policy runs from
    ``select_starts`` fixed random starts (and departures), and the run exports the network whose
    greedy return (the training reward, no planner) was best.
    """
    select_from: float = 0.25
    """Share of the episodes done before the first greedy evaluation."""
    select_starts: int = 64
    """Starts of each greedy evaluation (drawn once per run from the training starts' distribution)."""
    threads: int = 0
    """Torch intra-op threads for this run; 0 keeps torch's default (one per core)."""
    checkpoint_every_s: float = 60.0
    """Seconds between checkpoints when the run has a checkpoint store (and on SIGTERM)."""

    def __post_init__(self) -> None:
        positive = ("hidden", "n_hidden", "lr", "num_envs", "rollout_steps", "epochs", "minibatches", "select_starts")
        check_positive(self, positive)
        if self.minibatches > self.num_envs * self.rollout_steps:
            raise InvalidInput("hyperparameters.minibatches", "must be at most num_envs * rollout_steps")
        if not (0 < self.gamma <= 1):
            raise InvalidInput("hyperparameters.gamma", "must be in (0, 1]")
        for name in ("td_lambda", "epsilon_start", "epsilon_end", "epsilon_decay", "select_every", "select_from"):
            if not (0 <= getattr(self, name) <= 1):
                raise InvalidInput(f"hyperparameters.{name}", "must be in [0, 1]")
        check_run_keys(self)
        if not self.grad_clip > 0:
            raise InvalidInput("hyperparameters.grad_clip", "must be positive")

    def epsilon(self, progress: float) -> float:
        """Exploration rate when ``progress`` (0..1) of the episodes are done."""
        if self.epsilon_decay <= 0:
            return self.epsilon_end
        f = min(1.0, progress / self.epsilon_decay)
        return self.epsilon_start + f * (self.epsilon_end - self.epsilon_start)

    def to_dict(self) -> dict[str, object]:
        return asdict(self)
