"""DQN and Dueling DQN (paper III-D) over batched environments.

Each iteration steps ``num_envs`` vessels at once, stores their transitions in the replay
buffer and takes ``updates_per_step`` gradient steps; the target network follows by a soft
update (``tau``) every ``target_every`` updates (the paper's C).

A run given a ``CheckpointStore`` saves its whole learning state (networks, optimiser, replay
buffer, episode log, random generators) every ``checkpoint_every_s`` seconds and when the
process gets SIGTERM, and a run that finds a checkpoint in its store resumes from it: a job
retried on another worker loses at most that interval of work. Episodes in flight at the
checkpoint are not saved; the resumed run starts them afresh.

On a time-varying field the network gets a third input, the vessel's time normalised to
[-1, 1] over the departure window plus one episode's horizon (``network_clock``), and every
episode departs at a uniformly random time in the window. On a static field nothing changes:
position-only input, the field's first time.
"""

from __future__ import annotations

import io
import signal
import threading
import time
from typing import Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F

from app.domain.algorithms.checkpoint_state import read_checkpoint, restore, resume_generators
from app.domain.algorithms.dqn_config import DQNConfig, auto_reward_scale
from app.domain.algorithms.networks import QNetwork
from app.domain.algorithms.policy import network_input
from app.domain.algorithms.progress import EpisodeLog, ProgressCallback, TrainResult
from app.domain.errors import Interrupted
from app.domain.navigation.environment import VectorEnv
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World

REPORT_EVERY_S = 0.5

__all__ = ["CheckpointStore", "DQNConfig", "auto_reward_scale", "train_dqn"]


class CheckpointStore(Protocol):
    """Where a run keeps its latest checkpoint: any worker that retries the job must reach it."""

    def load(self) -> bytes | None:
        """The latest checkpoint, or None when the run starts from scratch."""

    def save(self, data: bytes) -> None:
        """Replace the latest checkpoint."""


class ReplayBuffer:
    """A ring buffer of (obs, action, reward, next_obs, done) as torch tensors; ``n_inputs`` numbers per obs."""

    def __init__(self, capacity: int, device: torch.device, n_inputs: int = 2) -> None:
        self.capacity = capacity
        self.obs = torch.zeros((capacity, n_inputs), device=device)
        self.next_obs = torch.zeros((capacity, n_inputs), device=device)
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

    def state(self) -> dict[str, Any]:
        n = self.size
        return {
            "obs": self.obs[:n].cpu(), "next_obs": self.next_obs[:n].cpu(), "actions": self.actions[:n].cpu(),
            "rewards": self.rewards[:n].cpu(), "dones": self.dones[:n].cpu(), "pos": self._pos,
        }  # fmt: skip

    def load_state(self, state: dict[str, Any]) -> None:
        n = min(int(state["obs"].shape[0]), self.capacity)
        for name in ("obs", "next_obs", "actions", "rewards", "dones"):
            getattr(self, name)[:n] = state[name][:n].to(self.device)
        self.size = n
        self._pos = int(state["pos"]) % self.capacity

    def sample(self, batch: int, generator: torch.Generator) -> tuple[torch.Tensor, ...]:
        idx = torch.randint(0, self.size, (batch,), generator=generator, device=self.device)
        return self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.dones[idx]


def pick_device(name: str = "auto") -> torch.device:
    """CUDA when asked for (or ``auto`` and available), else the CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def network_clock(world: World, departure_window: tuple[float, float] | None) -> tuple[float, float] | None:
    """(origin, span) s of the time input: the departure window plus one full episode, or None on a static field.

    Every time an episode can see lies in it, so training uses all of [-1, 1]. The field's own
    snapshot span would not do: an analytic drifting field has one reference time, and voyages
    run past a gridded field's last snapshot. Tabular time bins cover the same span.
    """
    if world.flow.is_static:
        return None
    lo, hi = departure_window or (world.start_time, world.start_time)
    return float(lo), float(hi - lo) + world.max_steps * world.vessel.longest_dt


class SigtermFlag:
    """Sets ``raised`` on SIGTERM while installed (main thread only: elsewhere signals cannot be caught)."""

    def __init__(self) -> None:
        self.raised = False
        self._previous: Any = None
        self._installed = False

    def __enter__(self) -> SigtermFlag:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._handle)
            self._installed = True
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.raised = True

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGTERM, self._previous)


def train_dqn(
    world: World,
    reward: Reward,
    episodes: int,
    seed: int,
    dueling: bool,
    config: DQNConfig | None = None,
    callback: ProgressCallback | None = None,
    device: str = "cpu",
    checkpoint: CheckpointStore | None = None,
    departure_window: tuple[float, float] | None = None,
) -> TrainResult:
    """Train DQN (or Dueling DQN) until ``episodes`` episodes have finished.

    Episodes depart in ``departure_window`` (s) on a time-varying field; a static field ignores
    it (time changes nothing there, and its runs stay exactly as they were). A resumed run keeps
    its checkpoint's time input. Raises ``Interrupted`` after saving a checkpoint when SIGTERM
    arrives during the run.
    """
    cfg = config or DQNConfig()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    dev = pick_device(device)
    torch.manual_seed(seed)
    gen = torch.Generator(device=dev)
    gen.manual_seed(seed)
    rng = np.random.default_rng(seed)
    saved = checkpoint.load() if checkpoint is not None else None
    state = read_checkpoint(saved, ("q_network", "target_network", "optimizer", "buffer", "done", "returns", "reached", "steps", "rng", "generator", "resumes")) if saved is not None else {}
    # A checkpoint from before time inputs has no "time_input": its network is position-only.
    clock = state.get("time_input") if saved is not None else network_clock(world, departure_window)
    clock = None if clock is None else (float(clock[0]), float(clock[1]))
    n_inputs = 2 if clock is None else 3
    q_network = QNetwork(world.n_actions, cfg.hidden, cfg.n_hidden, dueling, n_inputs).to(dev)
    target_network = QNetwork(world.n_actions, cfg.hidden, cfg.n_hidden, dueling, n_inputs).to(dev)
    target_network.load_state_dict(q_network.state_dict())
    optimizer = torch.optim.Adam(q_network.parameters(), lr=cfg.lr)
    online_params: list[torch.Tensor] = list(q_network.parameters())
    reward_scale = cfg.reward_scale if cfg.reward_scale is not None else auto_reward_scale(world, reward)
    tau_per_update = 1.0 - (1.0 - cfg.tau) ** (cfg.num_envs / (cfg.updates_per_step * cfg.target_every))
    target_params: list[torch.Tensor] = list(target_network.parameters())
    buffer = ReplayBuffer(cfg.buffer_size, dev, n_inputs)
    log = EpisodeLog(episodes)
    resumes, env_seed = 0, seed
    if saved is not None:
        restore(q_network, state["q_network"], "q_network")
        restore(target_network, state["target_network"], "target_network")
        restore(optimizer, state["optimizer"], "optimizer")
        buffer.load_state(state["buffer"])
        log.resume(state)
        resumes, env_seed = resume_generators(state, rng, gen, seed)

    def save_checkpoint() -> None:
        assert checkpoint is not None
        out = io.BytesIO()
        torch.save(
            {
                "q_network": q_network.state_dict(), "target_network": target_network.state_dict(),
                "optimizer": optimizer.state_dict(), "buffer": buffer.state(), "done": log.done,
                "returns": log.returns[: log.done].copy(), "reached": log.reached[: log.done].copy(),
                "steps": log.steps[: log.done].copy(), "rng": rng.bit_generator.state,
                "generator": gen.get_state(), "resumes": resumes, "time_input": clock,
            },
            out,
        )  # fmt: skip
        checkpoint.save(out.getvalue())

    env = VectorEnv(world, cfg.num_envs, reward, env_seed, None if world.flow.is_static else departure_window)
    bounds = world.bounds
    positions = env.reset()
    ep_return = np.zeros(cfg.num_envs)
    start = time.perf_counter()
    last_report = start
    last_checkpoint = start
    with SigtermFlag() as sigterm:
        while log.done < episodes:
            obs = network_input(bounds, positions, env.now, clock)
            with torch.no_grad():
                greedy = q_network(torch.from_numpy(obs).to(dev)).argmax(dim=1).cpu().numpy()
            explore = rng.random(cfg.num_envs) < cfg.epsilon
            actions = np.where(explore, rng.integers(0, world.n_actions, cfg.num_envs), greedy)
            res = env.step(actions)
            buffer.add(obs, actions, res.rewards * reward_scale, network_input(bounds, res.positions, env.now, clock), res.done)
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
            if checkpoint is not None and (sigterm.raised or now - last_checkpoint >= cfg.checkpoint_every_s):
                last_checkpoint = now
                save_checkpoint()
            if sigterm.raised:
                raise Interrupted(f"SIGTERM after {log.done} of {episodes} episodes" + ("; checkpoint saved" if checkpoint else ""))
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
    if clock is not None:
        meta["time_input"] = {"origin": clock[0], "span": clock[1]}
    if departure_window is not None and not world.flow.is_static:
        meta["departure_window"] = [float(departure_window[0]), float(departure_window[1])]
    if resumes:
        meta["resumed"] = resumes
    policy = q_network.to_policy(bounds, meta)
    return TrainResult(policy, log, time.perf_counter() - start)
