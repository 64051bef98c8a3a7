"""The four learners: reproducibility, a corridor they must solve, the dueling head, policy files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.domain.algorithms.dqn import DQNConfig
from app.domain.algorithms.networks import QNetwork
from app.domain.algorithms.policy import NetworkPolicy, TabularPolicy, normalise, policy_from_bytes, policy_to_bytes
from app.domain.algorithms.progress import Progress, smooth
from app.domain.algorithms.training import Algorithm, make_config, train
from app.domain.errors import Cancelled, InvalidInput
from app.domain.fields import Bounds
from app.domain.navigation.paths import rollout
from app.domain.navigation.rewards import Reward
from app.domain.navigation.world import World

SMALL_DQN = {"learning_starts": 256, "num_envs": 16, "tau": 0.01}


def test_qlearning_solves_the_corridor(corridor_world: World) -> None:
    """Over 20 seeds, nearly every greedy route arrives, and every one that does goes round the wall.

    A greedy tabular policy can be left in a 2-cell loop by the last ulp of its training (fastmath
    code orders sums as it compiles), so one seed is a coin toss: 20 seeds measure the learner.
    """
    reached = 0
    for seed in range(20):
        result = train(corridor_world, Algorithm.QLEARNING, Reward.ENERGY, 6000, seed=seed, hyperparameters={"grid_x": 30, "grid_y": 12})
        assert result.goal_rate > 0.95, seed
        for p in rollout(corridor_world, result.policy, np.array([[3.0, 3.0], [5.0, 10.0]]), corridor_world.start_time):
            reached += p.reached
            # It must go round the wall (the wall spans x 14..16 below y = 8).
            assert not p.reached or p.points[:, 1].max() > 8.0, seed
    assert reached >= 36  # of 40 (measured: 40 on the kernels before 7d7a4c4, 38 after)


def test_sarsa_learns_the_corridor(corridor_world: World) -> None:
    """SARSA learns the epsilon-greedy behaviour's values: its exploring episodes reach the goal."""
    result = train(corridor_world, Algorithm.SARSA, Reward.ENERGY, 6000, seed=1, hyperparameters={"grid_x": 30, "grid_y": 12})
    assert result.goal_rate > 0.95
    assert result.log.reached[:300].mean() < 0.9  # it was learned, not given


@pytest.mark.parametrize("algorithm", [Algorithm.DQN, Algorithm.DUELING_DQN])
def test_dqn_solves_the_channel(channel_world: World, algorithm: Algorithm) -> None:
    torch.set_num_threads(1)
    result = train(channel_world, algorithm, Reward.ENERGY, 1000, seed=0, hyperparameters=SMALL_DQN)
    paths = rollout(channel_world, result.policy, np.array([[3.0, 3.0], [4.0, 1.0], [2.0, 5.0]]), channel_world.start_time)
    assert all(p.reached for p in paths)
    # Up the channel: about 20 steps of 1.5 m; a random walk would not arrive in 60.
    assert all(p.steps <= 30 for p in paths)
    assert result.goal_rate > 0.9


def test_same_seed_gives_same_tabular_policy(corridor_world: World) -> None:
    a = train(corridor_world, Algorithm.QLEARNING, Reward.ENERGY, 300, seed=5)
    b = train(corridor_world, Algorithm.QLEARNING, Reward.ENERGY, 300, seed=5)
    c = train(corridor_world, Algorithm.QLEARNING, Reward.ENERGY, 300, seed=6)
    assert isinstance(a.policy, TabularPolicy) and isinstance(b.policy, TabularPolicy) and isinstance(c.policy, TabularPolicy)
    assert np.array_equal(a.policy.q, b.policy.q)
    assert np.array_equal(a.log.returns, b.log.returns)
    assert not np.array_equal(a.policy.q, c.policy.q)


def test_same_seed_gives_same_network(corridor_world: World) -> None:
    torch.set_num_threads(1)
    runs = [train(corridor_world, Algorithm.DUELING_DQN, Reward.ENERGY, 60, seed=2, hyperparameters=SMALL_DQN) for _ in range(2)]
    pa, pb = (r.policy for r in runs)
    assert isinstance(pa, NetworkPolicy) and isinstance(pb, NetworkPolicy)
    for (wa, ba), (wb, bb) in zip(pa.layers, pb.layers, strict=True):
        assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    assert np.array_equal(runs[0].log.returns, runs[1].log.returns)


def test_dueling_advantages_have_zero_mean() -> None:
    torch.manual_seed(0)
    net = QNetwork(dueling=True)
    obs = torch.rand(256, 2) * 2 - 1
    adv = net.advantages(obs)
    assert torch.allclose(adv.mean(dim=1), torch.zeros(256), atol=1e-6)
    # And Q - V equals those advantages.
    h = net.body(obs)
    assert torch.allclose(net(obs) - net.value(h), adv, atol=1e-5)


@pytest.mark.parametrize("dueling", [False, True])
def test_network_policy_matches_torch_and_round_trips(dueling: bool) -> None:
    torch.manual_seed(1)
    net = QNetwork(dueling=dueling)
    bounds = Bounds(0, 120, 0, 100)
    policy = net.to_policy(bounds, {"algorithm": "dqn"})
    points = np.random.default_rng(0).uniform([0, 0], [120, 100], (300, 2))
    with torch.no_grad():
        expected = net(torch.from_numpy(normalise(bounds, points))).numpy()
    assert np.allclose(policy.q_values(points), expected, atol=1e-5)
    loaded = policy_from_bytes(policy_to_bytes(policy))
    assert isinstance(loaded, NetworkPolicy) and loaded.dueling == dueling
    assert np.array_equal(loaded.act(points), policy.act(points))


def test_tabular_policy_round_trips() -> None:
    q = np.random.default_rng(0).normal(size=(35, 35, 16))
    policy = TabularPolicy(q, Bounds(0, 120, 0, 100), {"algorithm": "qlearning"})
    loaded = policy_from_bytes(policy_to_bytes(policy))
    assert isinstance(loaded, TabularPolicy)
    assert np.array_equal(loaded.q, q) and loaded.meta["algorithm"] == "qlearning"
    # Cell (row j, column i) of (60, 50) on 35 x 35 over 120 x 100 m: i = 17, j = 17.
    assert loaded.act(np.array([[60.0, 50.0]]))[0] == int(np.argmax(q[17, 17]))


def test_garbage_is_not_a_policy() -> None:
    with pytest.raises(InvalidInput, match="policy"):
        policy_from_bytes(b"not a policy")


def test_callback_reports_progress_and_cancels(corridor_world: World) -> None:
    seen: list[Progress] = []

    def callback(p: Progress) -> bool:
        seen.append(p)
        return p.episodes_done < 1000

    with pytest.raises(Cancelled):
        train(corridor_world, Algorithm.QLEARNING, Reward.ENERGY, 5000, seed=0, callback=callback)
    assert [p.episodes_done for p in seen] == [500, 1000]
    assert seen[-1].episodes_total == 5000 and seen[-1].env_steps > 0


@pytest.mark.parametrize(
    ("algorithm", "overrides", "field"),
    [
        (Algorithm.QLEARNING, {"lr": 0.1}, "hyperparameters.lr"),
        (Algorithm.DQN, {"batch_size": 0}, "hyperparameters.batch_size"),
        (Algorithm.DQN, {"gamma": 1.5}, "hyperparameters.gamma"),
        (Algorithm.SARSA, {"alpha": "fast"}, "hyperparameters.alpha"),
        (Algorithm.DQN, {"num_envs": 2.5}, "hyperparameters.num_envs"),
    ],
)
def test_bad_hyperparameters_name_the_field(algorithm: Algorithm, overrides: dict[str, object], field: str) -> None:
    with pytest.raises(InvalidInput) as err:
        make_config(algorithm, overrides)
    assert err.value.field == field


def test_defaults_are_the_papers() -> None:
    tab = make_config(Algorithm.QLEARNING)
    assert (tab.grid_x, tab.grid_y, tab.alpha, tab.gamma, tab.epsilon) == (35, 35, 0.5, 0.99, 0.1)
    dqn = make_config(Algorithm.DQN)
    assert isinstance(dqn, DQNConfig)
    assert (dqn.hidden, dqn.n_hidden, dqn.lr, dqn.gamma, dqn.batch_size, dqn.tau, dqn.target_every) == (64, 2, 1e-3, 0.99, 128, 0.001, 5)


def test_unknown_algorithm_and_reward() -> None:
    with pytest.raises(InvalidInput, match="algorithm"):
        Algorithm.parse("ppo")
    with pytest.raises(InvalidInput, match="reward"):
        Reward.parse("speed")


def test_smooth_is_a_trailing_mean() -> None:
    values = np.arange(10.0)
    assert np.allclose(smooth(values, 3), [0, 0.5, 1, 2, 3, 4, 5, 6, 7, 8])


def test_auto_reward_scale_is_the_papers_on_the_paper_scenarios() -> None:
    from app.domain.algorithms.dqn import auto_reward_scale
    from app.domain.experiments import load_scenario
    from tests.conftest import SCENARIOS

    world = load_scenario(SCENARIOS / "paper-exp1.json").world
    assert auto_reward_scale(world, Reward.ENERGY) == pytest.approx(0.01)
    assert auto_reward_scale(world, Reward.LAN) == pytest.approx(0.01)
    # A 10x longer step (10x dt at the same speed) gets a 10x smaller scale.
    from app.domain.navigation.vessel import Vessel

    big = World(world.flow, world.goal, Vessel(step_length=30.0), goal_radius=3.0)
    assert auto_reward_scale(big, Reward.ENERGY) == pytest.approx(0.001)


def test_compiled_tabular_rollout_equals_stepwise(corridor_world: World) -> None:
    from app.domain.navigation.paths import stepwise_trace

    result = train(corridor_world, Algorithm.QLEARNING, Reward.ENERGY, 6000, seed=0, hyperparameters={"grid_x": 30, "grid_y": 12})
    policy = result.policy
    assert isinstance(policy, TabularPolicy)
    starts = np.random.default_rng(3).uniform([0.5, 0.5], [13.5, 11.5], (40, 2))
    fast = policy.greedy_trace(corridor_world, starts, corridor_world.start_time)
    slow = stepwise_trace(corridor_world, policy, starts, corridor_world.start_time)
    assert np.array_equal(fast.steps, slow.steps) and np.array_equal(fast.reached, slow.reached)
    assert np.array_equal(fast.moved, slow.moved)
    assert np.allclose(fast.effort, slow.effort)
    for n, s in enumerate(fast.steps):
        assert np.allclose(fast.points[n, : s + 1], slow.points[n, : s + 1])
    assert fast.reached.any() and (fast.steps > 1).all()
