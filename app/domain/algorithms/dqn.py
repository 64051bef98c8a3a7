"""DQN and Dueling DQN (paper III-D) over batched environments.

Each iteration steps ``num_envs`` vessels at once, stores their transitions in the replay
buffer and takes ``updates_per_step`` gradient steps; the target network follows by a soft
update (``tau``) every ``target_every`` updates (the paper's C).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from app.domain.algorithms.networks import QNetwork
from app.domain.algorithms.policy import normalise
from app.domain.algorithms.progress import EpisodeLog, ProgressCallback, TrainResult
from app.domain.errors import InvalidInput
from app.domain.navigation.environment import VectorEnv
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World

REPORT_EVERY_S = 0.5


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
        if self.tau > 1:
            raise InvalidInput("hyperparameters.tau", "must be at most 1")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


class ReplayBuffer:
    """A ring buffer of (obs, action, reward, next_obs, done) as torch tensors."""

    def __init__(self, capacity: int, device: torch.device) -> None:
        self.capacity = capacity
        self.obs = torch.zeros((capacity, 2), device=device)
        self.next_obs = torch.zeros((capacity, 2), device=device)
        self.actions = torch.zeros(capacity, dtype=torch.int64, device=device)
        self.rewards = torch.zeros(capacity, device=device)
        self.dones = torch.zeros(capacity, device=device)
        self.size = 0
        self._pos = 0
        self.device = device

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray, dones: np.ndarray) -> None:
        n = obs.shape[0]
        idx = (self._pos + np.arange(n)) % self.capacity
        t = torch.as_tensor(idx, device=self.device)
        self.obs[t] = torch.as_tensor(obs, device=self.device)
        self.next_obs[t] = torch.as_tensor(next_obs, device=self.device)
        self.actions[t] = torch.as_tensor(actions, device=self.device)
        self.rewards[t] = torch.as_tensor(rewards, dtype=torch.float32, device=self.device)
        self.dones[t] = torch.as_tensor(dones, dtype=torch.float32, device=self.device)
        self._pos = (self._pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch: int, generator: torch.Generator) -> tuple[torch.Tensor, ...]:
        idx = torch.randint(0, self.size, (batch,), generator=generator, device=self.device)
        return self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.dones[idx]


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


def pick_device(name: str = "auto") -> torch.device:
    """CUDA when asked for (or ``auto`` and available), else the CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def train_dqn(
    world: World,
    reward: Reward,
    episodes: int,
    seed: int,
    dueling: bool,
    config: DQNConfig | None = None,
    callback: ProgressCallback | None = None,
    device: str = "cpu",
) -> TrainResult:
    """Train DQN (or Dueling DQN) until ``episodes`` episodes have finished."""
    cfg = config or DQNConfig()
    dev = pick_device(device)
    torch.manual_seed(seed)
    gen = torch.Generator(device=dev)
    gen.manual_seed(seed)
    rng = np.random.default_rng(seed)
    q_network = QNetwork(16, cfg.hidden, cfg.n_hidden, dueling).to(dev)
    target_network = QNetwork(16, cfg.hidden, cfg.n_hidden, dueling).to(dev)
    target_network.load_state_dict(q_network.state_dict())
    optimizer = torch.optim.Adam(q_network.parameters(), lr=cfg.lr)
    online_params: list[torch.Tensor] = list(q_network.parameters())
    reward_scale = cfg.reward_scale if cfg.reward_scale is not None else auto_reward_scale(world, reward)
    tau_per_update = 1.0 - (1.0 - cfg.tau) ** (cfg.num_envs / (cfg.updates_per_step * cfg.target_every))
    target_params: list[torch.Tensor] = list(target_network.parameters())
    buffer = ReplayBuffer(cfg.buffer_size, dev)
    env = VectorEnv(world, cfg.num_envs, reward, seed)
    bounds = world.bounds
    positions = env.reset()
    ep_return = np.zeros(cfg.num_envs)
    log = EpisodeLog(episodes)
    start = time.perf_counter()
    last_report = start
    while log.done < episodes:
        obs = normalise(bounds, positions)
        with torch.no_grad():
            greedy = q_network(torch.from_numpy(obs).to(dev)).argmax(dim=1).cpu().numpy()
        explore = rng.random(cfg.num_envs) < cfg.epsilon
        actions = np.where(explore, rng.integers(0, 16, cfg.num_envs), greedy)
        res = env.step(actions)
        buffer.add(obs, actions, res.rewards * reward_scale, normalise(bounds, res.positions), res.done)
        ep_return += res.rewards
        for n in np.flatnonzero(res.done):
            if log.done < episodes:
                log.returns[log.done] = ep_return[n]
                log.reached[log.done] = res.reached[n]
                log.steps[log.done] = env.t[n]
                log.done += 1
        ep_return[res.done] = 0.0
        positions = env.reset_done(res.done)
        if buffer.size >= max(cfg.learning_starts, cfg.batch_size):
            for _ in range(cfg.updates_per_step):
                b_obs, b_act, b_rew, b_next, b_done = buffer.sample(cfg.batch_size, gen)
                with torch.no_grad():
                    next_target = target_network(b_next)
                    if cfg.double:
                        next_act = q_network(b_next).argmax(dim=1, keepdim=True)
                        next_q = next_target.gather(1, next_act).squeeze(1)
                    else:
                        next_q = next_target.max(dim=1).values
                    td_target = b_rew + cfg.gamma * (1.0 - b_done) * next_q
                q_sa = q_network(b_obs).gather(1, b_act[:, None]).squeeze(1)
                loss = F.smooth_l1_loss(q_sa, td_target) if cfg.huber else F.mse_loss(q_sa, td_target)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(online_params, cfg.grad_clip)
                optimizer.step()
                with torch.no_grad():
                    torch._foreach_lerp_(target_params, online_params, tau_per_update)
        now = time.perf_counter()
        if now - last_report >= REPORT_EVERY_S:
            last_report = now
            log.report(callback)
    log.report(callback)
    algorithm = "dueling_dqn" if dueling else "dqn"
    meta: dict[str, object] = {
        "algorithm": algorithm,
        "reward": reward.value,
        "hyperparameters": {**cfg.to_dict(), "reward_scale": reward_scale},
    }
    policy = q_network.to_policy(bounds, meta)
    return TrainResult(policy, log, time.perf_counter() - start)
