"""PQN: the DQN family's network trained online on hundreds of vessels at once (Gallici et al. 2024).

The paper's DQN takes one gradient step per batched environment step from a replay buffer and
chases a target network. Here ``num_envs`` vessels step together (one kernel call, one network
pass per step), and every ``rollout_steps`` steps their transitions are turned into
lambda-returns bootstrapped from the online network itself:

    G_t = r_t + gamma * (1 - done_t) * ((1 - lambda) * max_a Q(s_{t+1}, a) + lambda * G_{t+1})

with ``G`` after the rollout's last step bootstrapped from ``max_a Q`` alone. ``epochs`` passes
over the rollout in ``minibatches`` fit ``Q(s_t, a_t)`` to ``G_t``; LayerNorm in the hidden
layers keeps these online targets stable without a target network. Epsilon falls linearly
from ``epsilon_start`` to ``epsilon_end`` over the first ``epsilon_decay`` of the episodes.

Episodes end on arrival or timeout (both terminal, as in the paper's DQN: the timeout's
``r_goal`` closes the return). The inputs, the network's shape, the rewards and the exported
policy are the DQNs' (``policy.NetworkPolicy``, with its LayerNorm layers); on a time-varying
field the network has the time input and episodes depart at random times in the window, as
there.
"""

from __future__ import annotations

import io
import time

import numpy as np
import torch
import torch.nn.functional as F

from app.domain.algorithms.checkpoint_state import read_checkpoint, restore, resume_generators
from app.domain.algorithms.dqn import CheckpointStore, SigtermFlag, network_clock, pick_device
from app.domain.algorithms.dqn_config import PQNConfig, auto_reward_scale
from app.domain.algorithms.networks import QNetwork
from app.domain.algorithms.policy import network_input
from app.domain.algorithms.progress import EpisodeLog, ProgressCallback, TrainResult
from app.domain.errors import Interrupted, InvalidInput
from app.domain.navigation.environment import VectorEnv
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World

REPORT_EVERY_S = 0.5
CHECKPOINT_KEYS = ("q_network", "optimizer", "done", "returns", "reached", "steps", "rng", "generator", "resumes", "time_input")
SELECT_SEED = 7_919
"""The greedy evaluations' starts come from ``seed + SELECT_SEED``: the training's own draws stay as they were."""

__all__ = ["PQNConfig", "lambda_returns", "train_pqn"]


def lambda_returns(
    rewards: torch.Tensor, dones: torch.Tensor, next_values: torch.Tensor, gamma: float, td_lambda: float | torch.Tensor
) -> torch.Tensor:
    """Lambda-returns (T, n) of a rollout: ``rewards`` and ``dones`` (T, n) of steps 0..T-1, and
    ``next_values`` (T, n) ``max_a Q(s_{t+1}, a)`` of the state each step led to (ignored where done).

    ``td_lambda``: one lambda, or (T, n) per step: the weight that step t's target gives the
    return from step t + 1 on (Watkins's Q(lambda) sets it to 0 where step t + 1 explored).
    """
    lam = torch.as_tensor(td_lambda, dtype=rewards.dtype).expand_as(rewards)
    returns = torch.empty_like(rewards)
    following = next_values[-1]
    for t in range(rewards.shape[0] - 1, -1, -1):
        bootstrap = next_values[t] if t == rewards.shape[0] - 1 else (1.0 - lam[t]) * next_values[t] + lam[t] * following
        following = rewards[t] + gamma * (1.0 - dones[t]) * bootstrap
        returns[t] = following
    return returns


class BestGreedy:
    """The run's best network by its greedy return from fixed starts (``PQNConfig.select_every``).

    The starts (and departures, on a field that changes in time) are drawn once, as training
    draws its own; each evaluation runs every vessel greedily until it arrives or times out and
    scores the network by their mean return, the reward training maximises (no planner)."""

    def __init__(self, world: World, reward: Reward, cfg: PQNConfig, seed: int, window: tuple[float, float] | None) -> None:
        self.env = VectorEnv(world, cfg.select_starts, reward, seed + SELECT_SEED, window)
        self.starts = self.env.reset()
        self.departures = self.env.t0.copy()
        self.every = cfg.select_every
        self.next = cfg.select_from
        self.best = -np.inf
        self.state: dict[str, torch.Tensor] | None = None

    def due(self, progress: float) -> bool:
        return self.every > 0 and progress >= self.next

    def evaluate(self, q_network: QNetwork, clock: tuple[float, float] | None, progress: float) -> None:
        """Score ``q_network`` and keep its weights when it is the best so far; the next look is ``every`` later."""
        while self.next <= progress:
            self.next += self.every
        env, bounds = self.env, self.env.world.bounds
        env.place(self.starts, float(self.departures[0]))
        env.t0[:] = self.departures
        device = next(q_network.parameters()).device
        total = np.zeros(len(self.starts))
        alive = np.ones(len(self.starts), dtype=bool)
        positions = self.starts.copy()
        with torch.no_grad():
            while alive.any():
                obs = torch.from_numpy(network_input(bounds, positions, env.now, clock)).to(device)
                res = env.step(q_network(obs).argmax(dim=1).cpu().numpy())
                total += np.where(alive, res.rewards, 0.0)
                alive &= ~res.done
                positions = env.positions.copy()
        score = float(total.mean())
        if score > self.best:
            self.best = score
            self.state = {name: value.detach().clone() for name, value in q_network.state_dict().items()}

    def checkpoint(self) -> dict[str, object]:
        return {"select_best": self.best, "select_next": self.next, "select_state": self.state}

    def resume(self, state: dict[str, object], q_network: QNetwork) -> None:
        """Take a checkpoint's kept network and scores back; ``InvalidInput("checkpoint", ...)`` when that network is not
        one of ``q_network``'s shape or the scores are not numbers (the checkpoint is data from a file)."""
        kept = state.get("select_state")
        if kept is None:
            return
        current = q_network.state_dict()
        fits = (
            isinstance(kept, dict)
            and kept.keys() == current.keys()
            and all(isinstance(kept[name], torch.Tensor) and kept[name].shape == value.shape for name, value in current.items())
        )
        scores = [state.get("select_best"), state.get("select_next")]
        if not fits or not all(isinstance(x, float | int) and not isinstance(x, bool) for x in scores):
            raise InvalidInput("checkpoint", "its select_state (the best greedy network kept) does not fit this run's network")
        self.best, self.next = float(scores[0]), float(scores[1])  # type: ignore[arg-type]
        self.state = kept  # type: ignore[assignment]


def train_pqn(
    world: World,
    reward: Reward,
    episodes: int,
    seed: int,
    config: PQNConfig | None = None,
    callback: ProgressCallback | None = None,
    device: str = "cpu",
    checkpoint: CheckpointStore | None = None,
    departure_window: tuple[float, float] | None = None,
) -> TrainResult:
    """Train PQN until ``episodes`` episodes have finished; reproducible by ``seed`` (on one device and thread count).

    A run given a ``CheckpointStore`` saves its network, optimiser, episode log and generators
    every ``checkpoint_every_s`` s and on SIGTERM (then raises ``Interrupted``), and resumes
    from a checkpoint it finds; episodes in flight are started afresh.
    """
    cfg = config or PQNConfig()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    dev = pick_device(device)
    torch.manual_seed(seed)
    gen = torch.Generator(device="cpu")
    gen.manual_seed(seed)
    rng = np.random.default_rng(seed)
    saved = checkpoint.load() if checkpoint is not None else None
    state = read_checkpoint(saved, CHECKPOINT_KEYS) if saved is not None else {}
    clock = state["time_input"] if saved is not None else network_clock(world, departure_window)
    clock = None if clock is None else (float(clock[0]), float(clock[1]))
    n_inputs = 2 if clock is None else 3
    actions_n = world.n_actions  # headings x speeds: the world's action table
    q_network = QNetwork(actions_n, cfg.hidden, cfg.n_hidden, cfg.dueling, n_inputs, cfg.layer_norm).to(dev)
    # One fused kernel for the whole step: a third less CPU per update than the per-tensor loop (measured, batch 256).
    optimizer = torch.optim.Adam(q_network.parameters(), lr=cfg.lr, fused=True)
    params = list(q_network.parameters())
    reward_scale = cfg.reward_scale if cfg.reward_scale is not None else auto_reward_scale(world, reward)
    log = EpisodeLog(episodes)
    resumes, env_seed = 0, seed
    if saved is not None:
        restore(q_network, state["q_network"], "q_network")
        restore(optimizer, state["optimizer"], "optimizer")
        log.resume(state)
        resumes, env_seed = resume_generators(state, rng, gen, seed)

    window = None if world.flow.is_static else departure_window
    select = BestGreedy(world, reward, cfg, seed, window)
    if saved is not None:
        select.resume(state, q_network)

    def save_checkpoint() -> None:
        assert checkpoint is not None
        out = io.BytesIO()
        torch.save(
            {
                "q_network": q_network.state_dict(), "optimizer": optimizer.state_dict(), "done": log.done,
                "returns": log.returns[: log.done].copy(), "reached": log.reached[: log.done].copy(),
                "steps": log.steps[: log.done].copy(), "rng": rng.bit_generator.state, "generator": gen.get_state(),
                "resumes": resumes, "time_input": clock, **select.checkpoint(),
            },
            out,
        )  # fmt: skip
        checkpoint.save(out.getvalue())

    n, steps = cfg.num_envs, cfg.rollout_steps
    env = VectorEnv(world, n, reward, env_seed, window)
    bounds = world.bounds
    positions = env.reset()
    obs = torch.from_numpy(network_input(bounds, positions, env.now, clock)).to(dev)
    with torch.no_grad():
        q_values = q_network(obs)
    ep_return = np.zeros(n)
    obs_buf = torch.zeros((steps, n, n_inputs), device=dev)
    act_buf = torch.zeros((steps, n), dtype=torch.int64, device=dev)
    rew_buf = torch.zeros((steps, n), device=dev)
    done_buf = torch.zeros((steps, n), device=dev)
    next_buf = torch.zeros((steps, n), device=dev)
    greedy_buf = torch.zeros((steps, n), dtype=torch.bool, device=dev)
    batch = n * steps
    minibatch = batch // cfg.minibatches
    start = time.perf_counter()
    last_report = last_checkpoint = start
    with SigtermFlag() as sigterm:
        while log.done < episodes:
            q_network.eval()
            for t in range(steps):
                greedy = q_values.argmax(dim=1).cpu().numpy()
                explore = rng.random(n) < cfg.epsilon(log.done / episodes)
                actions = np.where(explore, rng.integers(0, actions_n, n), greedy)
                greedy_buf[t] = torch.from_numpy(actions == greedy).to(dev)
                res = env.step(actions)
                ep_return += res.rewards
                for i in np.flatnonzero(res.done):
                    if log.done < episodes:
                        log.returns[log.done] = ep_return[i]
                        log.reached[log.done] = res.reached[i]
                        log.steps[log.done] = env.t[i]
                        log.done += 1
                ep_return[res.done] = 0.0
                # A finished vessel's next state is its new start; its done flag drops that bootstrap.
                positions = env.reset_done(res.done)
                obs_buf[t] = obs
                act_buf[t] = torch.from_numpy(actions).to(dev)
                rew_buf[t] = torch.from_numpy(res.rewards * reward_scale).to(dev)
                done_buf[t] = torch.from_numpy(res.done.astype(np.float32)).to(dev)
                obs = torch.from_numpy(network_input(bounds, positions, env.now, clock)).to(dev)
                with torch.no_grad():
                    q_values = q_network(obs)
                next_buf[t] = q_values.max(dim=1).values
            lam: float | torch.Tensor = cfg.td_lambda
            if cfg.cut_traces:  # step t's trace goes on only where step t + 1 acted greedily
                lam = cfg.td_lambda * torch.cat([greedy_buf[1:], torch.ones_like(greedy_buf[:1])]).float()
            targets = lambda_returns(rew_buf, done_buf, next_buf, cfg.gamma, lam).reshape(-1)
            flat_obs, flat_act = obs_buf.reshape(batch, n_inputs), act_buf.reshape(-1)
            q_network.train()
            if cfg.lr_decay:
                for group in optimizer.param_groups:
                    group["lr"] = cfg.lr * max(0.0, 1.0 - log.done / episodes)
            for _ in range(cfg.epochs):
                order = torch.randperm(batch, generator=gen).to(dev)
                for m in range(cfg.minibatches):
                    idx = order[m * minibatch : (m + 1) * minibatch]
                    q_sa = q_network(flat_obs[idx]).gather(1, flat_act[idx, None]).squeeze(1)
                    loss = F.smooth_l1_loss(q_sa, targets[idx]) if cfg.huber else 0.5 * F.mse_loss(q_sa, targets[idx])
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
                    optimizer.step()
            with torch.no_grad():
                q_values = q_network(obs)
            if select.due(log.done / episodes):
                select.evaluate(q_network, clock, log.done / episodes)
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
    if cfg.select_every > 0:
        select.evaluate(q_network, clock, 1.0)  # the last network competes too
        assert select.state is not None
        q_network.load_state_dict(select.state)
    meta: dict[str, object] = {
        "algorithm": "pqn",
        "reward": reward.value,
        "hyperparameters": {**cfg.to_dict(), "reward_scale": reward_scale},
    }
    if clock is not None:
        meta["time_input"] = {"origin": clock[0], "span": clock[1]}
    if departure_window is not None and not world.flow.is_static:
        meta["departure_window"] = [float(departure_window[0]), float(departure_window[1])]
    if resumes:
        meta["resumed"] = resumes
    return TrainResult(q_network.to_policy(bounds, meta), log, time.perf_counter() - start)
