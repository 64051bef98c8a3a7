"""PQN: its lambda-return target by hand, reproducibility, the LayerNorm policy file, the real CLI."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from app.domain.algorithms.dqn_config import PQNConfig
from app.domain.algorithms.networks import QNetwork
from app.domain.algorithms.policy import NetworkPolicy, normalise, policy_from_bytes, policy_to_bytes
from app.domain.algorithms.pqn import BestGreedy, lambda_returns
from app.domain.algorithms.training import Algorithm, make_config, train
from app.domain.errors import InvalidInput
from app.domain.fields import Bounds
from app.domain.navigation.environment import VectorEnv
from app.domain.navigation.paths import rollout
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World
from tests.conftest import SCENARIOS

SMALL_PQN = {"num_envs": 32, "rollout_steps": 4, "minibatches": 2, "threads": 1}


def test_lambda_returns_on_a_two_state_chain() -> None:
    """Two states with max Q(s0) = 1 and max Q(s1) = 2; gamma 0.9, lambda 0.5; worked by hand.

    Vessel 0 goes s0 -(r 1)-> s1 -(r 0)-> s0 -(r 2)-> s1, never done:
      G2 = 2 + 0.9 * 2 = 3.8
      G1 = 0 + 0.9 * (0.5 * V(s0) + 0.5 * G2) = 0.9 * (0.5 + 1.9) = 2.16
      G0 = 1 + 0.9 * (0.5 * V(s1) + 0.5 * G1) = 1 + 0.9 * (1 + 1.08) = 2.872
    Vessel 1 goes s1 -(r -1)-> s0 -(r 5, done)-> [new start s1] -(r 0)-> s0:
      G2 = 0 + 0.9 * 1 = 0.9
      G1 = 5 (terminal: neither V(s1) nor G2 leaks across the episode's end)
      G0 = -1 + 0.9 * (0.5 * 1 + 0.5 * 5) = 1.7
    """
    v0, v1 = 1.0, 2.0
    rewards = torch.tensor([[1.0, -1.0], [0.0, 5.0], [2.0, 0.0]])
    dones = torch.tensor([[0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    next_values = torch.tensor([[v1, v0], [v0, v1], [v1, v0]])
    got = lambda_returns(rewards, dones, next_values, gamma=0.9, td_lambda=0.5)
    assert torch.allclose(got, torch.tensor([[2.872, 1.7], [2.16, 5.0], [3.8, 0.9]]))
    # lambda 0 is one-step Q-learning: r + gamma * max Q(s'); lambda 1 the discounted return to the bootstrap.
    one_step = lambda_returns(rewards, dones, next_values, gamma=0.9, td_lambda=0.0)
    assert torch.allclose(one_step, rewards + 0.9 * (1 - dones) * next_values)
    monte_carlo = lambda_returns(rewards, dones, next_values, gamma=0.9, td_lambda=1.0)
    assert monte_carlo[0, 0].item() == pytest.approx(1 + 0.9 * (0 + 0.9 * (2 + 0.9 * v1)))
    assert monte_carlo[0, 1].item() == pytest.approx(-1 + 0.9 * 5)
    # Watkins's cut: vessel 0 explored at step 1, so step 0's target stops there: 1 + 0.9 * V(s1) = 2.8.
    cut = torch.tensor([[0.0, 0.5], [0.5, 0.5], [0.5, 0.5]])
    watkins = lambda_returns(rewards, dones, next_values, gamma=0.9, td_lambda=cut)
    assert torch.allclose(watkins, torch.tensor([[2.8, 1.7], [2.16, 5.0], [3.8, 0.9]]))


def test_same_seed_gives_same_policy(corridor_world: World) -> None:
    torch.set_num_threads(1)
    runs = [train(corridor_world, Algorithm.PQN, Reward.ENERGY, 80, seed=s, hyperparameters=SMALL_PQN) for s in (4, 4, 5)]
    pa, pb, pc = (r.policy for r in runs)
    assert isinstance(pa, NetworkPolicy) and isinstance(pb, NetworkPolicy) and isinstance(pc, NetworkPolicy)
    assert pa.meta["algorithm"] == "pqn" and len(pa.norms) == 2
    for (wa, ba), (wb, bb) in zip(pa.layers + pa.norms, pb.layers + pb.norms, strict=True):
        assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    assert np.array_equal(runs[0].log.returns, runs[1].log.returns)
    assert not np.array_equal(pa.layers[0][0], pc.layers[0][0])


def test_layer_norm_policy_matches_torch_and_round_trips() -> None:
    torch.manual_seed(1)
    net = QNetwork(16, 64, 2, dueling=False, n_inputs=2, layer_norm=True)
    with torch.no_grad():  # gains and offsets away from their initial 1 and 0, so the file must carry them
        for m in net.body:
            if isinstance(m, torch.nn.LayerNorm):
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.3, 0.3)
    bounds = Bounds(0, 10, 0, 5)
    pos = np.array([[1.0, 1.0], [9.0, 4.0], [5.0, 2.5]])
    expected = net(torch.from_numpy(normalise(bounds, pos))).detach().double().numpy()
    policy = policy_from_bytes(policy_to_bytes(net.to_policy(bounds, {"algorithm": "pqn"})))
    assert isinstance(policy, NetworkPolicy) and len(policy.norms) == 2
    np.testing.assert_allclose(policy.q_values(pos), expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"td_lambda": 1.5}, "hyperparameters.td_lambda"),
        ({"num_envs": 0}, "hyperparameters.num_envs"),
        ({"tau": 0.1}, "hyperparameters.tau"),
    ],
)
def test_bad_pqn_hyperparameters_name_the_field(overrides: dict[str, object], field: str) -> None:
    with pytest.raises(InvalidInput) as exc:
        make_config(Algorithm.PQN, overrides)
    assert exc.value.field == field


def test_pqn_solves_the_channel(channel_world: World) -> None:
    torch.set_num_threads(1)
    result = train(
        channel_world, Algorithm.PQN, Reward.ENERGY, 1500, seed=0, hyperparameters={"num_envs": 64, "rollout_steps": 8, "threads": 1}
    )
    paths = rollout(channel_world, result.policy, np.array([[3.0, 3.0], [4.0, 1.0], [2.0, 5.0]]), channel_world.start_time)
    assert all(p.reached for p in paths)
    assert all(p.steps <= 30 for p in paths)  # up the channel: about 20 steps of 1.5 m


def test_cli_trains_and_routes_with_pqn(tmp_path: Path) -> None:
    """The real console script: a tiny PQN run writes a policy that ``route`` follows from the scenario's starts."""
    out = tmp_path / "pqn.npz"
    cli = [sys.executable, "-m", "app.cli"]
    exp1 = str(SCENARIOS / "paper-exp1.json")
    hyper = json.dumps(SMALL_PQN)
    run = subprocess.run([*cli, "train", exp1, "--algorithm", "pqn", "--episodes", "60", "--hyperparameters", hyper, "--out", str(out)],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["algorithm"] == "pqn" and summary["episodes"] == 60
    assert summary["hyperparameters"]["num_envs"] == 32 and summary["hyperparameters"]["layer_norm"] is True
    assert "ep/s" in run.stderr and "eta" in run.stderr  # the bar shows the measured rate and ETA
    run = subprocess.run([*cli, "route", str(out), "--scenario", exp1, "--json"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    routes = json.loads(run.stdout)["paths"]
    assert [r["start"] for r in routes] == [[10, 20], [12, 80], [20, 85], [80, 10]]
    assert all(len(r["points"]) == r["steps"] + 1 for r in routes)


class MemoryStore:
    """A ``CheckpointStore`` in memory."""

    def __init__(self) -> None:
        self.latest: bytes | None = None

    def load(self) -> bytes | None:
        return self.latest

    def save(self, data: bytes) -> None:
        self.latest = data


def test_a_run_resumes_from_its_checkpoint(corridor_world: World) -> None:
    """Checkpoints are read back by the weights-only loader, and a resumed run keeps the saved network and episode log."""
    store = MemoryStore()
    hyper = {**SMALL_PQN, "checkpoint_every_s": 1e-6}  # a checkpoint after every update, the last one after the final update
    first = train(corridor_world, Algorithm.PQN, Reward.ENERGY, 60, seed=1, hyperparameters=hyper, checkpoint=store)
    assert store.latest is not None
    again = train(corridor_world, Algorithm.PQN, Reward.ENERGY, 60, seed=1, hyperparameters=hyper, checkpoint=store)
    pa, pb = first.policy, again.policy
    assert isinstance(pa, NetworkPolicy) and isinstance(pb, NetworkPolicy) and pb.meta["resumed"] == 1
    for (wa, ba), (wb, bb) in zip(pa.layers + pa.norms, pb.layers + pb.norms, strict=True):
        assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    assert np.array_equal(first.log.returns, again.log.returns)


def test_a_checkpoint_whose_kept_network_does_not_fit_is_refused_before_training(corridor_world: World) -> None:
    store = MemoryStore()
    hyper = {**SMALL_PQN, "checkpoint_every_s": 1e-6}
    train(corridor_world, Algorithm.PQN, Reward.ENERGY, 60, seed=1, hyperparameters=hyper, checkpoint=store)
    assert store.latest is not None
    state = torch.load(io.BytesIO(store.latest), weights_only=False)
    assert state["select_state"] is not None  # the run had evaluated and kept a network
    state["select_state"] = {"body.0.weight": torch.zeros(3, 3)}  # another network's weights
    forged = io.BytesIO()
    torch.save(state, forged)
    store.latest = forged.getvalue()
    with pytest.raises(InvalidInput) as refused:
        train(corridor_world, Algorithm.PQN, Reward.ENERGY, 120, seed=1, hyperparameters=hyper, checkpoint=store)
    assert refused.value.field == "checkpoint" and "select_state" in str(refused.value)


def constant_network(world: World, action: int) -> QNetwork:
    """A network whose greedy action is ``action`` everywhere (its output layer is a bias alone)."""
    net = QNetwork(world.n_actions, 8, 1, n_inputs=2, layer_norm=True)
    with torch.no_grad():
        last = net.body[-1]
        last.weight.zero_()
        last.bias.zero_()
        last.bias[action] = 1.0
    return net


def greedy_return(world: World, starts: np.ndarray, departures: np.ndarray, act: Any) -> float:
    """Mean return of vessels from ``starts`` acting ``act(positions)`` until each arrives or times out (stepped here)."""
    env = VectorEnv(world, len(starts), Reward.ENERGY, 0, None)
    env.place(starts, float(departures[0]))
    env.t0[:] = departures
    total, alive = np.zeros(len(starts)), np.ones(len(starts), dtype=bool)
    for _ in range(world.max_steps):
        res = env.step(act(env.positions.copy()))
        total += np.where(alive, res.rewards, 0.0)
        alive &= ~res.done
        if not alive.any():
            break
    return float(total.mean())


def test_the_run_keeps_the_network_whose_greedy_routes_return_most(channel_world: World) -> None:
    select = BestGreedy(channel_world, Reward.ENERGY, PQNConfig(select_starts=16), seed=3, window=None)
    east, west = constant_network(channel_world, 0), constant_network(channel_world, 8)  # heading 0: down the channel
    want = {a: greedy_return(channel_world, select.starts, select.departures, lambda p, a=a: np.full(len(p), a)) for a in (0, 8)}
    assert want[0] > want[8]
    for progress, net in ((0.3, west), (0.4, east), (0.5, west)):
        select.evaluate(net, None, progress)
    assert select.best == pytest.approx(want[0])
    assert select.state is not None
    for name, value in east.state_dict().items():
        assert torch.equal(select.state[name], value)


def test_selection_leaves_training_alone_and_exports_no_worse_than_the_last_network(corridor_world: World) -> None:
    torch.set_num_threads(1)
    last = train(corridor_world, Algorithm.PQN, Reward.ENERGY, 120, seed=2, hyperparameters={**SMALL_PQN, "select_every": 0})
    best = train(
        corridor_world, Algorithm.PQN, Reward.ENERGY, 120, seed=2, hyperparameters={**SMALL_PQN, "select_every": 0.1, "select_from": 0.2}
    )
    assert np.array_equal(last.log.returns, best.log.returns)  # the evaluations draw from their own generator
    probe = BestGreedy(corridor_world, Reward.ENERGY, PQNConfig(), seed=2, window=None)  # the run's evaluation starts
    scores = [greedy_return(corridor_world, probe.starts, probe.departures, r.policy.act) for r in (last, best)]
    assert scores[1] >= scores[0] - 1e-9
